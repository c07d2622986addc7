"""Matplotlib figures for the notebooks: trajectories, error CDFs, training curves, image pairs, ablation bars.

Every function returns a :class:`matplotlib.figure.Figure` made through ``pyplot`` (so ``plt.show()`` at the end of
a notebook cell displays it and closes it) and never calls ``plt.show()`` itself; all of them work under the
non-interactive ``Agg`` backend. Close figures you do not display (``plt.close(fig)``).

Inputs are torch tensors or array-likes; a prediction dict is what :func:`rgsiam.evaluate.predict` returns
(``x_pred`` (N, 3), ``q_pred`` (N, 4), ``x`` (N, 3), ``q`` (N, 4)).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.figure import Figure

from rgsiam.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from rgsiam.evaluate import mean_std
from rgsiam.geometry import position_error, quat_to_matrix, rotation_error_deg

__all__ = [
    "to_numpy", "unnormalize", "trajectory_3d", "trajectory_topdown",
    "error_cdf", "training_curves", "pair_grid", "relative_motion", "average_error_bars", "draw_camera", "camera_figure",
    "margin_figure",
]


def to_numpy(a) -> np.ndarray:
    """A float64 numpy array of a tensor or array-like."""
    if isinstance(a, torch.Tensor):
        return a.detach().cpu().double().numpy()
    return np.asarray(a, dtype=np.float64)


def _positions(pred: Mapping) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(pred, Mapping) or "x_pred" not in pred or "x" not in pred:
        raise ValueError("expected a prediction dict with 'x_pred' (N, 3) and 'x' (N, 3) (see evaluate.predict)")
    xp, x = to_numpy(pred["x_pred"]), to_numpy(pred["x"])
    if xp.ndim != 2 or xp.shape[1] != 3 or xp.shape != x.shape or len(x) == 0:
        raise ValueError(f"x_pred and x must both be (N, 3) with N > 0, got {xp.shape} and {x.shape}")
    return xp, x


def _plot_ground_truth(ax, pred: Mapping, pts: np.ndarray) -> None:
    """The ground truth ``pts`` ``(N, 2 or 3)`` as one line per sequence (``pred["seq"]``; one line without it),
    so that it never jumps from the end of one sequence to the start of the next; one legend entry."""
    seq = to_numpy(pred["seq"]).reshape(-1) if "seq" in pred else np.zeros(len(pts))
    for j, part in enumerate(np.split(np.arange(len(pts)), np.flatnonzero(np.diff(seq) != 0) + 1)):
        ax.plot(*pts[part].T, color="tab:blue", lw=1.2, label="_nolegend_" if j else "ground truth")


def _line_indices(n: int, max_lines: int | None) -> np.ndarray:
    if max_lines is None or n <= max_lines:
        return np.arange(n)
    return np.linspace(0, n - 1, max_lines).round().astype(int)


def trajectory_3d(pred: Mapping, error_lines: bool = True, max_lines: int | None = 300,
                  title: str | None = None) -> Figure:
    """Ground-truth (one line per sequence) and predicted (dots) camera centres in 3-D, with grey lines joining
    each prediction to its ground truth (at most ``max_lines`` of them, evenly spaced)."""
    xp, x = _positions(pred)
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    _plot_ground_truth(ax, pred, x)
    ax.scatter(*xp.T, color="tab:red", s=6, label="predicted")
    if error_lines:
        for i in _line_indices(len(x), max_lines):
            ax.plot(*np.stack([x[i], xp[i]]).T, color="0.6", lw=0.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    pts = np.vstack([x, xp[np.isfinite(xp).all(axis=1)]])
    pad = 0.05 * max(np.ptp(pts, axis=0).max(), 1e-6)
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
    ax.set_box_aspect(hi - lo)  # one metre is as long on every axis: a flat room looks flat
    from matplotlib.ticker import MaxNLocator

    for axis, r in zip((ax.xaxis, ax.yaxis, ax.zaxis), (hi - lo) / (hi - lo).max()):
        axis.set_major_locator(MaxNLocator(nbins=max(1, round(8 * r))))  # a short axis gets fewer ticks
    ax.legend(loc="upper left")
    ax.set_title(title or "Trajectory (3-D)")
    return fig


def _plane(x: np.ndarray, dims: Sequence[int] | None) -> tuple[int, int]:
    if dims is None:  # the two axes along which the ground truth spreads most: top-down for a room or a street
        # walked at eye height (z up or y down); a trajectory that climbs more than it spans gets a side view
        order = np.argsort(-x.std(axis=0), kind="stable")
        return tuple(sorted(order[:2].tolist()))
    if len(dims) != 2 or not all(d in (0, 1, 2) for d in dims) or dims[0] == dims[1]:
        raise ValueError(f"dims must be two different axes among 0, 1, 2, got {dims}")
    return int(dims[0]), int(dims[1])


def trajectory_topdown(pred: Mapping, dims: Sequence[int] | None = None, error_lines: bool = True,
                       max_lines: int | None = 300, highlight: int | None = None, ax=None,
                       title: str | None = None) -> Figure:
    """Top-down view of ground truth and predictions on the plane of axes ``dims`` (default: the two axes of
    largest ground-truth spread), with error lines; the ground truth is one line per sequence (``pred["seq"]``,
    as :func:`rgsiam.evaluate.predict` gives it), never a jump between two. ``highlight`` marks one frame and
    prints its errors. The legend and that text sit to the right of the axes, so that they never hide a point
    (a new figure leaves room)."""
    xp, x = _positions(pred)
    a, b = _plane(x, dims)
    if ax is None:
        fig, ax = plt.subplots(figsize=(7.6, 5))
        fig.subplots_adjust(left=0.1, right=0.7)  # room on the right for the legend and the frame's errors
    else:
        fig = ax.figure
    if error_lines:
        idx = _line_indices(len(x), max_lines)
        segs = np.stack([x[idx][:, [a, b]], xp[idx][:, [a, b]]], axis=1)  # (L, 2, 2)
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.5, label="error"))
    _plot_ground_truth(ax, pred, x[:, [a, b]])
    ax.scatter(xp[:, a], xp[:, b], color="tab:red", s=6, label="predicted", zorder=3)
    if highlight is not None:
        if not 0 <= highlight < len(x):
            raise ValueError(f"highlight must be in [0, {len(x)}), got {highlight}")
        i = int(highlight)
        ax.plot(*np.stack([x[i, [a, b]], xp[i, [a, b]]]).T, color="k", lw=2)
        ax.scatter([x[i, a]], [x[i, b]], s=60, facecolors="none", edgecolors="tab:blue", lw=2, zorder=4)
        ax.scatter([xp[i, a]], [xp[i, b]], s=60, marker="x", color="k", zorder=4)
        msg = f"frame {i}: {np.linalg.norm(xp[i] - x[i]):.3f} m"
        if "q_pred" in pred and "q" in pred:
            msg += f", {float(rotation_error_deg(torch.as_tensor(pred['q_pred'][i]), torch.as_tensor(pred['q'][i]))):.2f}°"
        ax.text(1.03, 0.0, msg, transform=ax.transAxes, ha="left", va="bottom", fontsize="small")
    names = "xyz"
    ax.set_xlabel(f"{names[a]} (m)")
    ax.set_ylabel(f"{names[b]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    # outside the axes: inside, a legend can cover the very prediction that ``highlight`` marks
    ax.legend(loc="upper left", bbox_to_anchor=(1.03, 1.0), borderaxespad=0.0, fontsize="small")
    ax.set_title(title or "Trajectory (top-down)")
    return fig


def _errors_of(run) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(run, Mapping) and "pos" in run and "rot" in run:
        p, r = to_numpy(run["pos"]).reshape(-1), to_numpy(run["rot"]).reshape(-1)
    elif isinstance(run, Mapping) and "x_pred" in run:
        missing = [k for k in ("x", "q", "q_pred") if k not in run]
        if missing:
            raise ValueError(f"a prediction dict needs x_pred, q_pred, x and q; {', '.join(missing)} missing")
        p = to_numpy(position_error(torch.as_tensor(run["x_pred"]), torch.as_tensor(run["x"])))
        r = to_numpy(rotation_error_deg(torch.as_tensor(run["q_pred"]), torch.as_tensor(run["q"])))
    else:
        raise ValueError("a run must be a dict with 'pos' and 'rot' errors (evaluate.evaluate / pose_errors) "
                         "or a prediction dict (evaluate.predict)")
    if len(p) == 0 or p.shape != r.shape:
        raise ValueError(f"pos and rot must be non-empty and of equal length, got {p.shape} and {r.shape}")
    return np.where(np.isnan(p), np.inf, p), np.where(np.isnan(r), np.inf, r)  # NaN = failure, never dropped


def _right_edge(errors: Sequence[np.ndarray], limit: float | None) -> float:
    """The largest finite error of all ``errors``, or ``limit`` when larger (1.0 when nothing is finite)."""
    finite = [float(e[np.isfinite(e)].max()) for e in errors if np.isfinite(e).any()]
    return max(finite + [limit or 0.0]) or 1.0


def error_cdf(runs, thresholds: Sequence[tuple[float, float]] | None = ((0.25, 2.0), (0.5, 5.0)),
              max_pos: float | None = None, max_rot: float | None = None, title: str | None = None) -> Figure:
    """Cumulative distributions of position error (m) and orientation error (deg): the share of frames with an
    error at most the abscissa. ``runs`` is one run or a dict ``label -> run`` (a run: an :func:`evaluate`
    result, a :func:`pose_errors` dict or a prediction dict). NaN errors count as failures (the curve stays
    below 1). ``thresholds`` draws dotted guides."""
    if isinstance(runs, Mapping) and (("pos" in runs and "rot" in runs) or "x_pred" in runs):
        runs = {"run": runs}
    if not isinstance(runs, Mapping) or not runs:
        raise ValueError("runs must be a run dict or a non-empty dict label -> run")
    fig, (ax_p, ax_r) = plt.subplots(1, 2, figsize=(10, 3.8))
    errors = {label: _errors_of(run) for label, run in runs.items()}
    # every curve runs on, flat at its final share, to the largest error of any run (or the axis limit)
    right_p = _right_edge([p for p, _ in errors.values()], max_pos)
    right_r = _right_edge([r for _, r in errors.values()], max_rot)
    for label, (p, r) in errors.items():
        n = len(p)
        for ax, e, right in ((ax_p, p, right_p), (ax_r, r, right_r)):
            e = np.sort(e)
            f = e[np.isfinite(e)]
            ax.step(np.concatenate([[0.0], f, [right]]),
                    np.concatenate([[0.0], np.arange(1, len(f) + 1) / n, [len(f) / n]]), where="post",
                    label=f"{label} (median {np.median(e):.3g})")
    for d, a in thresholds or ():
        ax_p.axvline(d, color="0.7", ls=":")
        ax_r.axvline(a, color="0.7", ls=":")
    for ax, name, lim in ((ax_p, "position error (m)", max_pos), (ax_r, "orientation error (°)", max_rot)):
        ax.set_xlabel(name)
        ax.set_ylabel("share of frames")
        ax.set_ylim(0, 1.02)
        ax.set_xlim(left=0, right=lim)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", loc="lower right")
    fig.suptitle(title or "Cumulative error distribution")
    fig.tight_layout()
    return fig


def _series(records: Sequence[Mapping], x_key: str, key: str) -> tuple[list, list]:
    xs, ys = [], []
    for i, rec in enumerate(records):
        v = rec.get(key)
        if v is None:
            continue
        xs.append(rec.get(x_key, i))
        ys.append(float(v))
    return xs, ys


_TERM_COLORS = {"G": "tab:blue", "C": "tab:orange", "R": "tab:green"}


def _loss_panels(keys: Sequence[str]) -> dict[str, list[str]]:
    """Loss keys of a history split by unit: position parts (``L_?x``), orientation parts (``L_?q``) and the rest
    (``total``, the metric loss), each group in the order G, C, R, then the sum (``L_x``, ``L_q``)."""
    def order(k):  # L_Gx, L_Cx, L_Rx, then the sum L_x (and any other part by name)
        return ("GCR".find(k[2]) if len(k) == 4 and k[2] in "GCR" else 3, len(k) == 3, k)
    pos = sorted((k for k in keys if k.startswith("L_") and k.endswith("x")), key=order)
    ort = sorted((k for k in keys if k.startswith("L_") and k.endswith("q")), key=order)
    rest = [k for k in keys if k not in pos and k not in ort]
    return {"position losses (m)": pos, "orientation losses": ort, "total and metric loss": rest}


def _line_style(key: str) -> dict:
    """One colour per loss term (G, C, R), black and thick for a sum (L_x, L_q, total)."""
    if key in ("L_x", "L_q", "total"):
        return dict(color="k", lw=2)
    if key.startswith("L_") and len(key) == 4 and key[2] in _TERM_COLORS:
        return dict(color=_TERM_COLORS[key[2]], lw=1.2)
    return dict(color="tab:purple", lw=1.2)


def _set_loss_scale(ax, values: Sequence[float]) -> None:
    """Log scale when every value is positive; symlog when a hinge loss sits at 0 or the total is negative."""
    if values and all(v > 0 for v in values):
        ax.set_yscale("log")
    elif values:
        ax.set_yscale("symlog", linthresh=1e-3)


def _eval_epochs(evals: Sequence[Mapping]) -> list[Mapping]:
    """``evals`` with ``"epoch"`` as a fraction where a run stopped within an epoch (``max_steps``): its last
    evaluation then records the completed epochs, the same number as the evaluation before it, and is placed at
    ``step / steps_per_epoch`` instead (steps per epoch read from the evaluations at epoch ends)."""
    ends = [e["step"] / e["epoch"] for e in evals if e.get("epoch") and e.get("step")]
    if not ends:
        return list(evals)
    per_epoch = min(ends)  # an evaluation within an epoch has step >= epoch * steps_per_epoch
    return [dict(e, epoch=e["step"] / per_epoch) if e.get("step") else e for e in evals]


def _mark_failures(ax, xs: Sequence[float], ys: Sequence[float], color: str, what: str) -> None:
    """A triangle at the top edge for each infinite or NaN median (more than half the frames failed), which a
    line plot would silently leave out."""
    bad = [x for x, y in zip(xs, ys) if not np.isfinite(y)]
    if bad:
        from matplotlib.transforms import blended_transform_factory

        ax.plot(bad, [1.0] * len(bad), "^", color=color, clip_on=False, ms=8,
                transform=blended_transform_factory(ax.transData, ax.transAxes),
                label=f"{what} median infinite (most frames failed)")


def _eval_panel(ax_e, evals: Sequence[Mapping]) -> bool:
    """Median position (left axis) and orientation (twin right axis) errors of the evaluations over epochs;
    False if there is nothing to draw."""
    evals = _eval_epochs(evals)
    xs, ys = _series(evals, "epoch", "median_pos")
    if ys:
        ax_e.plot(xs, ys, "o-", color="tab:blue", label="median position (m)")
        _mark_failures(ax_e, xs, ys, "tab:blue", "position")
        ax_e.set_ylabel("median position error (m)", color="tab:blue")
    xs2, ys2 = _series(evals, "epoch", "median_rot")
    ax_r = None
    if ys2:
        ax_r = ax_e.twinx()
        ax_r.plot(xs2, ys2, "s--", color="tab:orange", label="median orientation (°)")
        _mark_failures(ax_r, xs2, ys2, "tab:orange", "orientation")
        ax_r.set_ylabel("median orientation error (°)", color="tab:orange")
    if ys or ys2:
        handles = ax_e.get_lines() + (ax_r.get_lines() if ax_r is not None else [])
        ax_e.legend(handles, [h.get_label() for h in handles], fontsize="small")
    return bool(ys or ys2)


def training_curves(history: Mapping, title: str | None = None) -> Figure:
    """Training curves from the trainer's history ``{"steps": [{"step", "epoch", "total", "L_Gx", ..., "s_x",
    "s_q", "lr"}], "evals": [{"epoch", "median_pos", "median_rot", ...}]}``, one panel per quantity so that each
    has a few distinguishable lines: position losses (``L_Gx, L_Cx, L_Rx`` and their sum ``L_x``, eq.
    ``loss_pos``), orientation losses (``L_Gq, L_Cq, L_Rq``, ``L_q``, eq. ``loss_ort``), the total (eq.
    ``final_loss``) with the metric loss, the learned weights ``s_x, s_q``, and the median errors of the
    evaluations over epochs (``rgsiam.train.fit`` records validation ones, ``"split": "val"``; a history
    without ``split`` is labelled a test-split diagnostic). Loss panels are log scale when all their values are positive (symlog otherwise). Missing keys and
    empty lists are tolerated (the panel says "no data").

    Axes order in ``fig.axes``: the three loss panels, the weights, the errors (and its twin axis when there are
    orientation errors)."""
    if not isinstance(history, Mapping):
        raise ValueError(f"history must be a dict with 'steps' and/or 'evals', got {type(history).__name__}")
    steps, evals = list(history.get("steps") or []), list(history.get("evals") or [])
    fig, axd = plt.subplot_mosaic([["pos", "ort", "tot"], ["s", "err", "err"]], figsize=(14, 7.2))
    keys = list(dict.fromkeys(k for s in steps for k in s if k == "total" or k.startswith("L_")))
    for ax, (name, group) in zip((axd["pos"], axd["ort"], axd["tot"]), _loss_panels(keys).items()):
        values = []
        for k in group:
            xs, ys = _series(steps, "step", k)
            ax.plot(xs, ys, label=k, marker="." if len(xs) < 2 else None, **_line_style(k))
            values += ys
        _set_loss_scale(ax, values)
        ax.set_title(name)
    for k, color in (("s_x", "tab:blue"), ("s_q", "tab:orange")):
        xs, ys = _series(steps, "step", k)
        if ys:
            axd["s"].plot(xs, ys, label=k, color=color, marker="." if len(xs) < 2 else None)
    axd["s"].set_title("learned weights s_x, s_q (eq. final_loss)")
    has_evals = _eval_panel(axd["err"], evals)
    split = {e.get("split", "test") for e in evals}
    axd["err"].set_title("median errors (no evaluations)" if not evals else "validation median errors"
                         if split == {"val"} else f"{'/'.join(sorted(split))}-split median errors (diagnostic)")
    for key, ax in axd.items():
        ax.set_xlabel("epoch" if key == "err" else "step")
        if not (has_evals if key == "err" else ax.lines):
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="0.5")
            continue
        ax.grid(alpha=0.3)
        if key != "err":
            ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def unnormalize(img, mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD,
                normalized: bool | str = "auto") -> np.ndarray:
    """A displayable ``(H, W, 3)`` array in [0, 1] of an image ``(3, H, W)`` (or ``(1, H, W)``, ``(H, W)``).
    ``normalized="auto"`` undoes the ImageNet normalisation when values fall outside [0, 1]."""
    a = to_numpy(img)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[0] not in (1, 3):
        raise ValueError(f"image must be (3, H, W), (1, H, W) or (H, W), got {a.shape}")
    if normalized == "auto":
        normalized = bool(a.min() < -1e-3 or a.max() > 1 + 1e-3)
    if normalized and a.shape[0] == 3:
        a = a * np.asarray(std)[:, None, None] + np.asarray(mean)[:, None, None]
    if a.shape[0] == 1:
        a = np.repeat(a, 3, axis=0)
    return np.clip(a.transpose(1, 2, 0), 0.0, 1.0)


def relative_motion(item: Mapping) -> tuple[float, float]:
    """(||x_rel|| m, angle of q_rel deg) of a PairDataset item (eq. e:rel_pos, e:rel_ort)."""
    x_rel, q_rel = torch.as_tensor(item["x_rel"]).double(), torch.as_tensor(item["q_rel"]).double()
    ident = torch.zeros_like(q_rel)
    ident[..., 0] = 1.0
    return float(x_rel.norm()), float(rotation_error_deg(q_rel, ident))


def pair_grid(pair_dataset, n: int = 6, indices: Sequence[int] | None = None, cols: int = 3,
              title: str | None = None) -> Figure:
    """A grid of ``n`` image pairs (current | reference side by side) from a PairDataset, each titled with the
    pair's relative distance in metres and degrees. ``indices`` defaults to ``n`` evenly spaced pairs."""
    N = len(pair_dataset)
    if N == 0:
        raise ValueError("pair_grid: the dataset is empty")
    if indices is None:
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        indices = np.linspace(0, N - 1, min(n, N)).round().astype(int).tolist()
    indices = [int(i) for i in indices]
    if not indices or any(not 0 <= i < N for i in indices):
        raise ValueError(f"indices must be non-empty and in [0, {N}), got {indices}")
    cols = max(1, min(cols, len(indices)))
    rows = -(-len(indices) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 1.6 * rows + 0.6), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, i in zip(axes.flat, indices):
        item = pair_dataset[i]
        if "image_ref" not in item:
            raise ValueError("pair_grid needs PairDataset items with 'image' and 'image_ref'")
        cur, ref = unnormalize(item["image"]), unnormalize(item["image_ref"])
        if cur.shape[0] != ref.shape[0]:
            raise ValueError(f"current and reference images differ in height: {cur.shape} vs {ref.shape}")
        gap = np.ones((cur.shape[0], max(2, cur.shape[1] // 30), 3))
        ax.imshow(np.concatenate([cur, gap, ref], axis=1))
        d, a = relative_motion(item)
        ref_i = item.get("ref_index", "?")
        ax.set_title(f"{i} -> {int(ref_i) if not isinstance(ref_i, str) else ref_i}: {d:.3f} m, {a:.1f}°",
                     fontsize="small")
    fig.suptitle(title or "Pairs: current | reference")
    fig.tight_layout()
    return fig


def average_error_bars(configs: Mapping[str, object], paper: Mapping[str, object] | None = None,
                       labels: tuple[str, str] = ("ours", "paper"), title: str | None = None) -> Figure:
    """Bar chart of average (median) errors per configuration, as in the paper's loss-analysis figures
    (fig:Loss_Pos:7Scene, fig:Rel_Pos:*, fig:Metr_Pos:*, fig:Ref_Pos:*): position (m) left, orientation (deg)
    right. ``configs`` maps name -> ``(pos, rot)`` or ``(pos_seeds, rot_seeds)`` (bar = mean, error bar = std over
    seeds); ``paper`` optionally maps the same names to the paper's ``(pos, rot)`` (e.g. the Average entries of
    ``evaluate.PAPER_RESULTS[...]``), drawn beside ours."""
    if not configs:
        raise ValueError("average_error_bars: no configurations")
    names = list(configs)
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 1.4 * len(names) + 3), 3.8))
    width = 0.4 if paper else 0.7
    xs = np.arange(len(names))
    for j, (ax, unit) in enumerate(zip(axes, ("average median position error (m)", "average median orientation error (°)"))):
        mean, std = [], []
        for n in names:
            v = configs[n]
            if not isinstance(v, (Sequence, np.ndarray)) or len(v) != 2:
                raise ValueError(f"configs[{n!r}] must be (pos, rot) or (pos_seeds, rot_seeds), got {v!r}")
            m, sd = mean_std(np.atleast_1d(to_numpy(v[j])))
            mean.append(m)
            std.append(sd)
        off = -width / 2 if paper else 0.0
        ax.bar(xs + off, mean, width, yerr=std if any(std) else None, capsize=3, label=labels[0])
        if paper:
            pv = [paper[n][j] if n in paper and paper[n][j] is not None else np.nan for n in names]
            ax.bar(xs + width / 2, pv, width, label=labels[1], color="0.6")
        ax.set_xticks(xs, names, rotation=20 if len(names) > 4 else 0)
        ax.set_ylabel(unit)
        ax.grid(axis="y", alpha=0.3)
        if paper:
            ax.legend(fontsize="small")
    fig.suptitle(title or "Average errors per configuration")
    fig.tight_layout()
    return fig


def draw_camera(ax, x, q, scale: float = 1.0, color: str = "k", aspect: float = 4 / 3, focal: float = 1.0,
                axes: bool = True) -> list:
    """Draw a camera frustum on a 3-D axes ``ax``: centre ``x`` (3,), orientation ``q`` (4,) (w, x, y, z) taken as
    camera-to-world (rgsiam's convention for every dataset; the Cambridge loader conjugates the file's WPQR).
    The camera looks along its +z axis with +x right and +y down (pinhole convention); ``scale`` sets the
    frustum depth. With ``axes`` the camera's x, y, z axes are drawn in red, green, blue. Returns the artists."""
    x = to_numpy(x).reshape(-1)
    q = torch.as_tensor(q, dtype=torch.float64).reshape(-1)
    if x.shape != (3,) or q.shape != (4,):
        raise ValueError(f"draw_camera needs x (3,) and q (4,), got {x.shape} and {tuple(q.shape)}")
    if not hasattr(ax, "plot3D"):
        raise ValueError("draw_camera needs a 3-D axes (fig.add_subplot(projection='3d'))")
    R = to_numpy(quat_to_matrix(q))
    w, h = 0.5 * aspect * scale / focal, 0.5 * scale / focal
    corners = np.array([[-w, -h, scale], [w, -h, scale], [w, h, scale], [-w, h, scale]]) @ R.T + x
    artists = []
    for c in corners:
        artists += ax.plot(*np.stack([x, c]).T, color=color, lw=1)
    artists += ax.plot(*np.vstack([corners, corners[:1]]).T, color=color, lw=1.5)
    top = (corners[0] + corners[1]) / 2 - R[:, 1] * 0.25 * scale  # a tick above the image's top edge ("up")
    artists += ax.plot(*np.stack([corners[0], top, corners[1]]).T, color=color, lw=1)
    if axes:
        for k, col in enumerate(("tab:red", "tab:green", "tab:blue")):
            artists += ax.plot(*np.stack([x, x + R[:, k] * 0.6 * scale]).T, color=col, lw=2)
    return artists


def camera_figure(q, x=None, scale: float = 1.0, title: str | None = None) -> Figure:
    """A 3-D figure of one camera (:func:`draw_camera`) with the world axes, for the orientation explorer."""
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    x = np.zeros(3) if x is None else to_numpy(x).reshape(-1)
    for k, col in enumerate(("tab:red", "tab:green", "tab:blue")):
        e = np.zeros(3)
        e[k] = 1.4 * scale
        ax.plot(*np.stack([np.zeros(3), e]).T, color=col, lw=0.8, ls="--")
    draw_camera(ax, x, q, scale=scale)
    lim = 1.5 * scale + np.abs(x).max()
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(-lim, lim), xlabel="x", ylabel="y", zlabel="z")
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(title or "camera (dashed: world axes)")
    return fig


def margin_figure(alpha: float = 10.0, d_x: float = 0.1, d_q: float = 0.05, d_max: float | None = None) -> Figure:
    """The MDLoss hinge of one pair (eq. e:metric_distance_loss): ``max(d_x + alpha d_q - d, 0)^2`` against the
    feature distance ``d``, with the adaptive margin ``m = d_x + alpha d_q`` marked."""
    if min(alpha, d_x, d_q) < 0:
        raise ValueError(f"alpha, d_x and d_q must be >= 0, got {alpha}, {d_x}, {d_q}")
    m = d_x + alpha * d_q
    d_max = d_max if d_max is not None else max(2.0 * m, 1.0)
    d = np.linspace(0.0, d_max, 400)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(d, np.maximum(m - d, 0.0) ** 2, lw=2)
    ax.axvline(m, color="tab:red", ls="--", label=f"margin d_x + α d_q = {m:.3f}")
    ax.set_xlabel("feature distance d = ||f - f_ref||")
    ax.set_ylabel("per-pair loss max(d_x + α d_q - d, 0)²")
    ax.set_title(f"MDLoss hinge (α = {alpha:g}, d_x = {d_x:g} m, d_q = {d_q:g})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig
