"""Does a synthetic scene make the paper's questions meaningful? Three checks, no training:

- the mean-pose baseline (:func:`mean_pose_rows`): the error of always answering the training set's mean pose,
  the number every trained configuration has to beat;
- perceptual aliasing (:func:`aliased_pair`): the most alike pair of training frames taken far apart;
- paired-image similarity (:func:`similarity_rows`, the paper's tab:dataset_details and fig:Sim): the average
  GIST distance of Next and Random pairs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch

from .suite import PAPER_SCENES, SCENES

__all__ = ["mean_pose_rows", "ALIAS_MIN_DISTANCE", "aliased_pair", "aliasing_figure", "similarity_rows",
           "similarity_markdown", "similarity_figure"]


def _scene(kind: str, size: str, scene_params: dict | None):
    """The synthetic scene a run of scene ``kind`` and ``scene_size`` ``size`` with ``Config.scene_params=scene_params``
    trains on (as :func:`rgsiam.build.synthetic_scene` builds it from the Config)."""
    from .data import SyntheticScene

    return SyntheticScene(kind=kind, size=size, **(scene_params or {}))


def _tagged(row: dict, scene_params: dict | None) -> dict:
    """``row`` with the scene overrides it was computed on, when there are any (so that a suite run with other
    ``scene_params`` recomputes it; rows of the preset's scene stay as they were)."""
    return {**row, "scene_params": dict(scene_params)} if scene_params else row


def mean_pose_rows(scenes: Sequence[str] = ("indoor", "outdoor"), size: str = "cpu", root=None,
                   scene_params: dict | None = None, val_sequences: Sequence[int] | None = None) -> dict:
    """Per synthetic scene: median test errors of always answering the mean pose of the frames the runs train on
    (rgsiam.evaluate.mean_pose_baseline), the number every trained configuration has to beat. The mean is over
    the training part, as the runs get it from ``rgsiam.build.build_splits``: the official train split without
    the validation sequences ``val_sequences`` (``Config.val_sequences``: ``None`` = the scene's default, the
    highest training sequence). ``scene_params``: the runs' ``Config.scene_params``, so that the baseline is of
    the scene they trained on. Each row records the ``val_sequences`` asked for and the ``held_out`` ones."""
    from .build import build_splits
    from .config import Config
    from .evaluate import mean_pose_baseline

    rows = {}
    for kind in scenes:
        cfg = Config(data="synthetic", scene=kind, scene_size=size, scene_params=dict(scene_params or {}),
                     root=None if root is None else str(root), val_sequences=val_sequences)
        splits = build_splits(cfg)  # renders the scene when missing
        pos, rot = mean_pose_baseline(splits.train, splits.test)
        asked = None if cfg.val_sequences is None else list(cfg.val_sequences)
        rows[kind] = _tagged({"size": size, "median_pos": pos, "median_rot": rot, "val_sequences": asked,
                              "held_out": list(splits.val_sequences)}, scene_params)
    return rows


# the smallest camera-centre distance (m) for a pair of frames to count as "distant" in each scene
ALIAS_MIN_DISTANCE = {"indoor": 1.5, "outdoor": 15.0}


def aliased_pair(kind: str, size: str = "cpu", root=None, stride: int | None = None,
                 min_distance: float | None = None, progress: bool = False, scene_params: dict | None = None) -> dict:
    """The most similar pair of training frames (smallest GIST distance, rgsiam.gist) among pairs whose camera
    centres are at least ``min_distance`` metres apart (default :data:`ALIAS_MIN_DISTANCE`), over every
    ``stride``-th training frame (default: about 500 frames). Also returns the median GIST distance of neighbours
    in that subsample (frames ``stride`` apart in one sequence), to read the pair's distance against. Indices are
    into the training split; ``scene_params`` as in :func:`mean_pose_rows`."""
    from .geometry import position_error, rotation_error_deg
    from .gist import dataset_gist

    min_distance = ALIAS_MIN_DISTANCE[kind] if min_distance is None else float(min_distance)
    if not min_distance > 0:  # at 0 a frame would be its own look-alike
        raise ValueError(f"min_distance must be > 0 metres, got {min_distance}")
    scene = _scene(kind, size, scene_params)
    scene.ensure(root)
    train = scene.dataset("train", root=root)
    stride = max(1, len(train) // 500) if stride is None else int(stride)
    idx = list(range(0, len(train), stride))
    g = dataset_gist(torch.utils.data.Subset(train, idx), progress=progress)  # (M, 512)
    x = torch.as_tensor(train.x)[idx].float()
    q = torch.as_tensor(train.q)[idx].float()
    d_gist = torch.cdist(g.double(), g.double())
    d_pos = position_error(x[:, None], x[None])
    far = d_pos >= min_distance
    if not bool(far.any()):
        raise ValueError(f"no two training frames of the {kind} scene are {min_distance} m apart")
    a, b = divmod(int(torch.where(far, d_gist, torch.inf).argmin()), len(idx))
    # neighbours in the subsample (same sequence): frames `stride` apart
    seq = torch.as_tensor(train.seq)[idx]
    same = seq[1:] == seq[:-1]
    if not bool(same.any()):
        raise ValueError(f"stride {stride} leaves no two frames of one sequence in the subsample: choose a stride "
                         "below the sequences' length")
    nxt = torch.linalg.vector_norm(g[1:] - g[:-1], dim=-1)[same]
    row = {"scene": kind, "size": size, "stride": stride, "min_distance": min_distance,
           "i": idx[a], "j": idx[b], "gist_distance": float(d_gist[a, b]),
           "position_distance": float(d_pos[a, b]), "rotation_distance": float(rotation_error_deg(q[a], q[b])),
           "next_median_gist": float(nxt.median()), "all_median_gist": float(d_gist[far].median()),
           "paths": [Path(train.paths[idx[a]]).as_posix(), Path(train.paths[idx[b]]).as_posix()]}
    return _tagged(row, scene_params)


def aliasing_figure(rec: dict, root=None):
    """The two frames of :func:`aliased_pair` side by side with their poses' distance and the GIST distances."""
    import matplotlib.pyplot as plt

    train = _scene(rec["scene"], rec["size"], rec.get("scene_params")).dataset("train", root=root)
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.0))
    for ax, k in zip(axes, (rec["i"], rec["j"])):
        item = train[k]
        ax.imshow(item["image"].permute(1, 2, 0).clamp(0, 1).numpy())
        x = [round(float(v), 2) for v in item["x"]]
        ax.set_title(f"train frame {k}: x = {x}", fontsize="small")
        ax.axis("off")
    fig.suptitle(f"Perceptual aliasing, {SCENES[rec['scene']][0]}: {rec['position_distance']:.2f} m and "
                 f"{rec['rotation_distance']:.0f}° apart, GIST distance {rec['gist_distance']:.3f}\n"
                 f"(median GIST distance of frames {rec['stride']} apart {rec['next_median_gist']:.3f}, of all pairs "
                 f">= {rec['min_distance']:g} m apart {rec['all_median_gist']:.3f})", fontsize="small")
    fig.tight_layout()
    return fig


def _extent(x: torch.Tensor) -> tuple[float, float]:
    """The two largest side lengths (m) of the axis-aligned box around the camera positions."""
    side = (x.max(0).values - x.min(0).values).sort(descending=True).values
    return float(side[0]), float(side[1])


def similarity_rows(scenes: Sequence[str] = ("indoor", "outdoor"), size: str = "cpu", root=None, seed: int = 0,
                    progress: bool = False, scene_params: dict | None = None) -> list[dict]:
    """Per synthetic scene: train/test counts, spatial extent of the training cameras, and the average GIST
    distance of Next and Random pairs over the training split (rgsiam.gist.pair_similarity); ``scene_params``
    as in :func:`mean_pose_rows`."""
    from .gist import pair_similarity

    rows = []
    for kind in scenes:
        scene = _scene(kind, size, scene_params)
        scene.ensure(root)
        train, test = scene.dataset("train", root=root), scene.dataset("test", root=root)
        rows.append(_tagged({
            "scene": kind, "size": size, "train": len(train), "test": len(test),
            "extent": list(_extent(torch.as_tensor(train.x))),
            "next": pair_similarity(train, "next", seed=seed, progress=progress),
            "random": pair_similarity(train, "random", seed=seed, progress=progress),
        }, scene_params))
    return rows


def similarity_markdown(rows: Sequence[dict]) -> str:
    """:func:`similarity_rows`' rows as a markdown table in the layout of tab:dataset_details, beside the
    paper's rows."""
    from .evaluate import PAPER_RESULTS, to_markdown

    header = ["Scene", "Training", "Testing", "Spatial extent (m)", "Next", "Random"]
    ours = [[SCENES[r["scene"]][0] if r["scene"] in SCENES else r["scene"], str(r["train"]), str(r["test"]),
             f"{r['extent'][0]:.1f} x {r['extent'][1]:.1f}", f"{r['next']:.4f}", f"{r['random']:.4f}"] for r in rows]
    d = PAPER_RESULTS["tab:dataset_details"]
    paper = [[f"{s} (paper)", str(d["Training"][s]), str(d["Testing"][s]),
              f"{d['Spatial scope(m)'][s][0]:g} x {d['Spatial scope(m)'][s][1]:g}", f"{d['Next'][s]:.4f}",
              f"{d['Random'][s]:.4f}"] for s in d["Training"]]
    return (to_markdown([header] + ours) + "\n\nThe paper's tab:dataset_details (real scenes; reference):\n\n"
            + to_markdown([header] + paper))


def similarity_figure(rows: Sequence[dict]):
    """The paper's fig:Sim: average GIST distance of Next and Random pairs, per synthetic scene of ``rows``
    (:func:`similarity_rows`) beside the paper's averages over the real scenes of each dataset family (its
    tab:dataset_details; a reference: other images)."""
    import matplotlib.pyplot as plt
    import numpy as np

    from .evaluate import PAPER_RESULTS

    d = PAPER_RESULTS["tab:dataset_details"]
    groups = [(SCENES[r["scene"]][0].replace(" (", "\n("), r["next"], r["random"]) for r in rows]
    for kind in dict.fromkeys(r["scene"] for r in rows):
        names = PAPER_SCENES[kind]
        groups.append((f"{SCENES[kind][2]} average\n(paper)", float(np.mean([d["Next"][n] for n in names])),
                       float(np.mean([d["Random"][n] for n in names]))))
    fig, ax = plt.subplots(figsize=(1.9 * len(groups) + 1.5, 3.4))
    pos = np.arange(len(groups))
    for off, j, label, color in ((-0.2, 1, "Next pairs", "tab:blue"), (0.2, 2, "Random pairs", "tab:orange")):
        vals = [g[j] for g in groups]
        bars = ax.bar(pos + off, vals, width=0.38, label=label, color=color)
        ax.bar_label(bars, fmt="%.3f", fontsize="x-small")
    ax.set_ylim(0, 1.25 * max(max(g[1], g[2]) for g in groups))  # room for the labels and the legend
    ax.set_xticks(pos, [g[0] for g in groups], fontsize="small")
    ax.set(ylabel="average GIST distance of a pair", title="Paired-image similarity (fig:Sim): lower = more alike")
    ax.legend(fontsize="small")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig
