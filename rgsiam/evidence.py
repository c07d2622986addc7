"""What a finished run says about the paper's mechanism, from its data (``docs/design.md``, Experiments).

The ablation tables say *whether* relative geometry lowers the error; this module records *how* each run
trained, so that a reversed or a null result can be explained from data, not guessed:

- the look-alike test frames (:func:`rgsiam.evaluate.lookalike_frames`), where eq. ``e:metric_distance_loss`` says
  MDLoss should help: their median errors beside the median over all test frames;
- the shares of L_Gx, L_Cx and L_Rx in L_x (eq. ``loss_pos``) over training: how much of the position loss the
  relative terms are;
- the share of steps on which the metric loss is non-zero (MDLoss's hinge ``max(d_x + alpha d_q - d, 0)``, or the
  Siamese / triplet loss): whether the term acts at all;
- on the test Next pairs of the final model, the feature distance ``d = ||f - f_ref||`` against the MDLoss margin
  ``d_x + alpha d_q``: whether the features respect the geometry the paper asks of them.

:func:`compact_history` turns a run's per-step history into per-epoch means, small enough to commit.
"""

from __future__ import annotations

import statistics

import torch

from .losses import metric_margin

__all__ = ["lookalike_mask", "lookalike_kind", "loss_shares", "active_share", "feature_margins", "compact_history", "run_evidence"]

_MASKS: dict = {}  # caller's key of (data, scene, split) -> look-alike mask; the mask depends on the data only


def lookalike_mask(kind: str, train, test, key) -> torch.Tensor:
    """``(M,)`` bool: the look-alike frames of ``test`` against the training part ``train`` (GIST at
    :data:`rgsiam.evaluate.LOOKALIKE_GIST_SIZE` px, :data:`rgsiam.evaluate.LOOKALIKE_THRESHOLDS` of ``kind``),
    memoised per ``key`` because it depends on the images and poses only. ``key`` must name the data exactly
    (dataset, root, scene, its parameters and the validation split, as :func:`run_evidence` builds it): two
    scenes with equal frame counts must not share a mask. ``None`` computes the mask without memoising it."""
    from . import evaluate as E
    from .gist import image_gist

    if key is None or key not in _MASKS:
        feats = (image_gist(test, size=E.LOOKALIKE_GIST_SIZE), image_gist(train, size=E.LOOKALIKE_GIST_SIZE))
        max_pos, max_rot = E.LOOKALIKE_THRESHOLDS[kind]
        mask = E.lookalike_frames(feats[0], feats[1], test.x, test.q, train.x, train.q, max_pos, max_rot)["mask"]
        if key is None:
            return mask
        _MASKS[key] = mask
    return _MASKS[key]


def lookalike_kind(cfg) -> str:
    """``"indoor"`` or ``"outdoor"``, the :data:`rgsiam.evaluate.LOOKALIKE_THRESHOLDS` of a run's data: the
    synthetic scene's own kind, 7-Scenes indoor, Cambridge Landmarks outdoor."""
    if cfg.data == "synthetic":
        return cfg.scene
    return {"7scenes": "indoor", "cambridge": "outdoor"}[cfg.data]


def loss_shares(steps: list[dict]) -> dict[str, float]:
    """Mean over the logged steps of ``L_Gx / L_x``, ``L_Cx / L_x``, ``L_Rx / L_x`` (eq. ``loss_pos``; the terms a
    run does not have are left out). ``{}`` for an empty history."""
    out = {}
    for part in ("L_Gx", "L_Cx", "L_Rx"):
        vals = [s[part] / s["L_x"] for s in steps if part in s and s.get("L_x", 0) > 0]
        if vals:
            out[part] = statistics.fmean(vals)
    return out


def active_share(steps: list[dict]) -> float | None:
    """Share of the logged steps with ``L_metric > 0`` (``None`` without a metric term)."""
    vals = [s["L_metric"] for s in steps if "L_metric" in s]
    return sum(v > 0 for v in vals) / len(vals) if vals else None


@torch.no_grad()
def _features(model, dataset, batch_size: int = 128) -> torch.Tensor:
    """``(N, D)`` backbone features of ``dataset``'s images (eval mode; the training mode is restored)."""
    from torch.utils.data import DataLoader

    from .evaluate import _collate, restore_modes, training_modes

    modes = training_modes(model)
    model.eval()
    device = next(model.parameters()).device
    try:
        feats = [model(b["image"].to(device)).feat.float().cpu()
                 for b in DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=_collate)]
    finally:
        restore_modes(modes)
    return torch.cat(feats)


def feature_margins(model, test, alpha: float) -> dict[str, float]:
    """On the Next pairs of ``test`` (each frame and the next of its sequence): the feature distance
    ``d = ||f - f_ref||`` against the MDLoss margin ``d_x + alpha d_q`` (eq. ``e:metric_distance_loss``, with the
    sign-invariant ``d_q`` of ``rgsiam.losses.metric_distance_loss``).

    Returns ``dict(median_d, median_margin, below_margin)``: the two medians and the share of pairs whose hinge
    would act (``d < margin``)."""
    from .data.pairs import next_references

    f = _features(model, test)
    ref = next_references(test.seq, test.frame)
    x, q = torch.as_tensor(test.x).float(), torch.as_tensor(test.q).float()
    d = (f - f[ref]).norm(dim=1)
    margin = metric_margin(x, q, x[ref], q[ref], alpha)
    return {"median_d": float(d.median()), "median_margin": float(margin.median()),
            "below_margin": float((d < margin).float().mean())}


_PARTS = ("total", "L_x", "L_q", "L_Gx", "L_Cx", "L_Rx", "L_Gq", "L_Cq", "L_Rq", "L_metric", "s_x", "s_q", "lr")


def compact_history(history: dict, digits: int = 5) -> dict:
    """Per-epoch means of the logged loss parts (and the metric loss's active share), plus the validation
    evaluations: ``{"epochs": [{"epoch", parts..., "metric_active"}], "evals": [{"epoch", "median_pos",
    "median_rot"}]}``, rounded to ``digits`` significant digits."""
    r = lambda v: float(f"{v:.{digits}g}")  # noqa: E731
    by_epoch: dict[int, list[dict]] = {}
    for s in history["steps"]:
        by_epoch.setdefault(s["epoch"], []).append(s)
    epochs = []
    for e, steps in sorted(by_epoch.items()):
        row = {"epoch": e + 1, "steps": len(steps)}
        for k in _PARTS:
            vals = [s[k] for s in steps if k in s]
            if vals:
                row[k] = r(statistics.fmean(vals))
        act = active_share(steps)
        if act is not None:
            row["metric_active"] = r(act)
        epochs.append(row)
    evals = [{"epoch": v["epoch"], "median_pos": r(v["median_pos"]), "median_rot": r(v["median_rot"])}
             for v in history["evals"]]
    return {"epochs": epochs, "evals": evals}


def run_evidence(result: dict, splits) -> dict:
    """The evidence of one :func:`rgsiam.train.fit` result (``result``: its return value, ``splits``: the run's
    :class:`rgsiam.build.Splits`): look-alike medians, loss shares, the metric loss's active share and the test
    pairs' feature margins (see the module docstring)."""
    from . import evaluate as E

    cfg, model = result["config"], result["model"]
    ev = result.get("evaluation") or E.evaluate(model, splits.test, batch_size=max(64, cfg.batch_size), nan="inf")
    # a diverged run's NaN errors count as failures here too (fit's nan="inf"), never stop the suite
    key = (cfg.data, cfg.root, cfg.scene, cfg.scene_size, repr(sorted(cfg.scene_params.items())),
           splits.val_sequences)
    mask = lookalike_mask(lookalike_kind(cfg), splits.train_eval, splits.test, key=key)
    look = E.lookalike_summary(ev["pos"], ev["rot"], mask, nan="inf")
    steps = result["history"]["steps"]
    la = look["lookalike"]
    return {"lookalike": None if la is None else {"median_pos": la["median_pos"], "median_rot": la["median_rot"]},
            "lookalike_share": look["share"], "n_lookalike": look["n_lookalike"],
            "loss_shares": loss_shares(steps), "metric_active": active_share(steps),
            "feature_margins": feature_margins(model, splits.test, cfg.alpha), "logged_steps": len(steps)}
