"""Evaluation: single-stream predictions, median errors and tables in the paper's format.

The paper's *Testing phase* (sec:experiment, Setup) feeds one image to one of the twin networks: ``model(img)``.
Each scene is summarised by its median position error (metres) and median orientation error (degrees), as in
tab:comparison_7Scenes and tab:comparison_Cambridge; the Average row of every table is the mean of the per-scene
medians. Errors use :func:`rgsiam.geometry.position_error` and :func:`rgsiam.geometry.rotation_error_deg`
(``2 acos |<q1, q2>|``, docs/design.md).

NaN predictions never vanish: :func:`summarize` raises on them by default, or (``nan="inf"``) counts them as
infinitely wrong frames that enter the median and the thresholds as failures and are reported in ``n_nan``.

``PAPER_RESULTS`` holds the paper's published tables, transcribed from its LaTeX, so that notebooks and the
ablation code can print them beside ours::

    PAPER_RESULTS["tab:loss analysis:7Scene"]["G+C"]["Chess"] == (0.118, 5.10)   # (median m, median deg)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader

from rgsiam.geometry import position_error, qnormalize, rotation_error_deg

__all__ = [
    "PAPER_RESULTS", "PAPER_INCONSISTENCIES", "DEFAULT_THRESHOLDS", "predict", "pose_errors", "summarize",
    "evaluate", "format_pair", "training_modes", "restore_modes", "mean_std", "format_mean_std", "results_table",
    "to_markdown", "paper_table", "paper_result", "mean_pose_baseline", "LOOKALIKE_GIST_SIZE", "LOOKALIKE_THRESHOLDS",
    "lookalike_frames", "lookalike_summary", "lookalike_evaluation",
]

DEFAULT_THRESHOLDS = ((0.25, 2.0), (0.5, 5.0), (5.0, 10.0))  # (metres, degrees), both must hold

# ----------------------------------------------------------------------------------------------------------
# The paper's numbers: PAPER_RESULTS[table label][column][scene] = (median position m, median orientation deg)
# (None where the paper prints N/A). Scene and column names are spelled as in each table (the 7-Scenes
# reference table says "G+R+C", its Cambridge twin "G+C+R"). tab:dataset_details holds image counts, the spatial
# scope (m x m) and the average GIST distance of "Next" and "Random" pairs.
# ----------------------------------------------------------------------------------------------------------
PAPER_RESULTS = {
    'tab:comparison_7Scenes': {
        'PoseNet': {'Chess': (0.32, 8.12), 'Fire': (0.47, 14.4), 'Heads': (0.29, 12.0), 'Office': (0.48, 7.68), 'Pumpkin': (0.47, 8.42), 'Redkitchen': (0.59, 8.64), 'Stairs': (0.47, 13.8), 'Average': (0.44, 10.4)},
        'Bayesian PoseNet': {'Chess': (0.37, 7.24), 'Fire': (0.43, 13.7), 'Heads': (0.31, 12.0), 'Office': (0.48, 8.04), 'Pumpkin': (0.61, 7.08), 'Redkitchen': (0.58, 7.54), 'Stairs': (0.48, 13.1), 'Average': (0.47, 9.81)},
        'LSTM-Net': {'Chess': (0.24, 5.77), 'Fire': (0.34, 11.9), 'Heads': (0.21, 13.7), 'Office': (0.30, 8.08), 'Pumpkin': (0.33, 7.00), 'Redkitchen': (0.37, 8.83), 'Stairs': (0.40, 13.7), 'Average': (0.31, 9.85)},
        'Vidloc': {'Chess': (0.18, None), 'Fire': (0.26, None), 'Heads': (0.14, None), 'Office': (0.26, None), 'Pumpkin': (0.36, None), 'Redkitchen': (0.31, None), 'Stairs': (0.26, None), 'Average': (0.25, None)},
        'HourglassNet': {'Chess': (0.15, 6.53), 'Fire': (0.27, 10.84), 'Heads': (0.19, 11.63), 'Office': (0.21, 8.48), 'Pumpkin': (0.25, 7.01), 'Redkitchen': (0.27, 10.15), 'Stairs': (0.29, 12.46), 'Average': (0.23, 9.53)},
        'PoseNet2': {'Chess': (0.13, 4.48), 'Fire': (0.27, 11.3), 'Heads': (0.17, 13.0), 'Office': (0.19, 5.55), 'Pumpkin': (0.26, 4.75), 'Redkitchen': (0.23, 5.35), 'Stairs': (0.35, 12.4), 'Average': (0.23, 8.12)},
        'Relnet': {'Chess': (0.13, 6.46), 'Fire': (0.26, 12.72), 'Heads': (0.14, 12.34), 'Office': (0.21, 7.35), 'Pumpkin': (0.24, 6.35), 'Redkitchen': (0.24, 8.03), 'Stairs': (0.27, 11.82), 'Average': (0.21, 9.30)},
        'Ours': {'Chess': (0.099, 5.19), 'Fire': (0.253, 11.64), 'Heads': (0.126, 13.20), 'Office': (0.161, 7.71), 'Pumpkin': (0.163, 6.61), 'Redkitchen': (0.174, 8.24), 'Stairs': (0.26, 13.13), 'Average': (0.177, 9.39)},
    },
    'tab:comparison_Cambridge': {
        'PoseNet': {'KingsCollege': (1.92, 5.40), 'OldHospital': (2.31, 5.38), 'ShopFacade': (1.46, 8.08), 'StMarysChurch': (2.65, 8.46), 'Average': (2.08, 6.83)},
        'Bayesian PoseNet': {'KingsCollege': (1.74, 4.06), 'OldHospital': (2.57, 5.14), 'ShopFacade': (1.25, 7.54), 'StMarysChurch': (2.11, 8.38), 'Average': (1.92, 6.28)},
        'LSTM-Net': {'KingsCollege': (0.99, 3.68), 'OldHospital': (1.51, 4.29), 'ShopFacade': (1.18, 7.44), 'StMarysChurch': (1.52, 6.68), 'Average': (1.30, 5.52)},
        'PoseNet2': {'KingsCollege': (0.88, 1.04), 'OldHospital': (3.20, 3.29), 'ShopFacade': (0.88, 3.78), 'StMarysChurch': (1.57, 3.32), 'Average': (1.62, 2.86)},
        'Ours': {'KingsCollege': (0.865, 1.96), 'OldHospital': (1.617, 2.42), 'ShopFacade': (0.834, 5.56), 'StMarysChurch': (1.650, 2.98), 'Average': (1.24, 3.23)},
    },
    'tab:loss analysis:7Scene': {
        'G': {'Chess': (0.135, 7.62), 'Fire': (0.285, 13.13), 'Heads': (0.185, 14.01), 'Office': (0.180, 8.18), 'Pumpkin': (0.215, 7.77), 'Redkitchen': (0.266, 8.21), 'Stairs': (0.345, 13.51), 'Average': (0.230, 10.34)},
        'G+C': {'Chess': (0.118, 5.10), 'Fire': (0.258, 12.93), 'Heads': (0.140, 14.77), 'Office': (0.173, 7.65), 'Pumpkin': (0.226, 7.87), 'Redkitchen': (0.253, 9.20), 'Stairs': (0.324, 12.07), 'Average': (0.213, 9.94)},
        'G+C+R': {'Chess': (0.116, 6.50), 'Fire': (0.258, 12.48), 'Heads': (0.144, 13.82), 'Office': (0.175, 8.19), 'Pumpkin': (0.214, 6.80), 'Redkitchen': (0.201, 8.24), 'Stairs': (0.279, 13.18), 'Average': (0.198, 9.89)},
        'Ours': {'Chess': (0.099, 5.19), 'Fire': (0.253, 11.64), 'Heads': (0.126, 13.20), 'Office': (0.161, 7.71), 'Pumpkin': (0.163, 6.61), 'Redkitchen': (0.174, 8.24), 'Stairs': (0.260, 13.13), 'Average': (0.177, 9.39)},
    },
    'tab:loss analysis:Cam': {
        'G': {'KingsCollege': (1.07, 4.22), 'OldHospital': (1.76, 4.97), 'ShopFacade': (1.00, 6.65), 'StMarysChurch': (1.76, 4.03), 'Average': (1.396, 4.97)},
        'G+C': {'KingsCollege': (0.932, 2.69), 'OldHospital': (1.650, 3.38), 'ShopFacade': (0.930, 6.23), 'StMarysChurch': (1.720, 4.06), 'Average': (1.308, 4.09)},
        'G+C+R': {'KingsCollege': (0.97, 2.14), 'OldHospital': (1.67, 3.01), 'ShopFacade': (0.858, 5.92), 'StMarysChurch': (1.684, 4.83), 'Average': (1.296, 3.98)},
        'Ours': {'KingsCollege': (0.865, 1.96), 'OldHospital': (1.617, 2.42), 'ShopFacade': (0.834, 5.56), 'StMarysChurch': (1.615, 2.98), 'Average': (1.242, 3.23)},
    },
    'tab:rel_loss analysis:7Scene': {
        'G': {'Chess': (0.135, 7.62), 'Fire': (0.285, 13.13), 'Heads': (0.185, 14.01), 'Office': (0.180, 8.18), 'Pumpkin': (0.215, 7.77), 'Redkitchen': (0.266, 8.21), 'Stairs': (0.345, 13.51), 'Average': (0.230, 10.34)},
        'G+M': {'Chess': (0.116, 4.82), 'Fire': (0.271, 11.91), 'Heads': (0.128, 13.37), 'Office': (0.177, 7.17), 'Pumpkin': (0.198, 6.26), 'Redkitchen': (0.217, 7.55), 'Stairs': (0.265, 11.98), 'Average': (0.196, 9.01)},
        'G+C': {'Chess': (0.118, 5.10), 'Fire': (0.258, 12.93), 'Heads': (0.140, 14.77), 'Office': (0.173, 7.65), 'Pumpkin': (0.226, 7.87), 'Redkitchen': (0.253, 9.20), 'Stairs': (0.324, 12.07), 'Average': (0.213, 9.94)},
        'G+R': {'Chess': (0.117, 5.05), 'Fire': (0.262, 12.64), 'Heads': (0.147, 13.21), 'Office': (0.189, 7.13), 'Pumpkin': (0.196, 5.82), 'Redkitchen': (0.218, 7.79), 'Stairs': (0.281, 11.49), 'Average': (0.201, 9.02)},
        'Ours': {'Chess': (0.099, 5.19), 'Fire': (0.253, 11.64), 'Heads': (0.126, 13.20), 'Office': (0.161, 7.71), 'Pumpkin': (0.163, 6.61), 'Redkitchen': (0.174, 8.24), 'Stairs': (0.260, 13.13), 'Average': (0.177, 9.39)},
    },
    'tab:rel_loss analysis:Cam': {
        'G': {'KingsCollege': (1.07, 4.22), 'OldHospital': (1.76, 4.97), 'ShopFacade': (1.00, 6.65), 'StMarysChurch': (1.76, 4.03), 'Average': (1.396, 4.97)},
        'G+M': {'KingsCollege': (0.960, 2.79), 'OldHospital': (1.650, 3.31), 'ShopFacade': (0.876, 5.11), 'StMarysChurch': (1.617, 5.83), 'Average': (1.275, 4.257)},
        'G+C': {'KingsCollege': (0.932, 2.69), 'OldHospital': (1.650, 3.38), 'ShopFacade': (0.930, 6.23), 'StMarysChurch': (1.720, 4.06), 'Average': (1.308, 4.09)},
        'G+R': {'KingsCollege': (0.980, 2.31), 'OldHospital': (1.615, 3.77), 'ShopFacade': (0.868, 5.19), 'StMarysChurch': (1.664, 4.68), 'Average': (1.282, 4.06)},
        'Ours': {'KingsCollege': (0.865, 1.96), 'OldHospital': (1.617, 2.42), 'ShopFacade': (0.834, 5.56), 'StMarysChurch': (1.615, 2.98), 'Average': (1.242, 3.23)},
    },
    'tab:metric_loss analysis:7Scene': {
        'LossSiamese': {'Chess': (0.127, 5.17), 'Fire': (0.273, 13.57), 'Heads': (0.128, 13.45), 'Office': (0.188, 7.77), 'Pumpkin': (0.198, 6.13), 'Redkitchen': (0.219, 8.32), 'Stairs': (0.277, 10.59), 'Average': (0.201, 9.29)},
        'LossTriplet': {'Chess': (0.139, 5.42), 'Fire': (0.276, 12.94), 'Heads': (0.125, 14.76), 'Office': (0.192, 7.60), 'Pumpkin': (0.216, 6.03), 'Redkitchen': (0.224, 8.30), 'Stairs': (0.279, 11.07), 'Average': (0.207, 9.44)},
        'Ours': {'Chess': (0.099, 5.19), 'Fire': (0.253, 11.64), 'Heads': (0.126, 13.20), 'Office': (0.161, 7.71), 'Pumpkin': (0.163, 6.61), 'Redkitchen': (0.174, 8.24), 'Stairs': (0.260, 13.13), 'Average': (0.177, 9.39)},
    },
    'tab:metric_loss analysis:Cam': {
        'LossSiamese': {'KingsCollege': (0.867, 4.87), 'OldHospital': (1.675, 5.73), 'ShopFacade': (0.861, 5.76), 'StMarysChurch': (1.728, 7.06), 'Average': (1.282, 5.86)},
        'LossTriplet': {'KingsCollege': (0.839, 2.03), 'OldHospital': (1.683, 3.82), 'ShopFacade': (0.847, 5.01), 'StMarysChurch': (1.650, 4.10), 'Average': (1.258, 3.74)},
        'Ours': {'KingsCollege': (0.865, 1.96), 'OldHospital': (1.617, 2.42), 'ShopFacade': (0.834, 5.56), 'StMarysChurch': (1.615, 2.98), 'Average': (1.242, 3.23)},
    },
    'tab:refence performance:7scene': {
        'G+R+C': {'Chess': (0.116, 6.50), 'Fire': (0.258, 12.48), 'Heads': (0.144, 13.82), 'Office': (0.175, 8.19), 'Pumpkin': (0.214, 6.80), 'Redkitchen': (0.201, 8.24), 'Stairs': (0.279, 13.18), 'Average': (0.198, 9.89)},
        'Random': {'Chess': (0.109, 5.46), 'Fire': (0.265, 12.54), 'Heads': (0.138, 13.72), 'Office': (0.172, 8.17), 'Pumpkin': (0.207, 6.33), 'Redkitchen': (0.202, 8.89), 'Stairs': (0.287, 11.89), 'Average': (0.197, 9.57)},
        'Next': {'Chess': (0.099, 5.19), 'Fire': (0.253, 11.64), 'Heads': (0.126, 13.20), 'Office': (0.161, 7.71), 'Pumpkin': (0.163, 6.61), 'Redkitchen': (0.174, 8.24), 'Stairs': (0.260, 13.13), 'Average': (0.177, 9.39)},
    },
    'tab:refence performance:Cam': {
        'G+C+R': {'KingsCollege': (0.970, 2.14), 'OldHospital': (1.670, 3.01), 'ShopFacade': (0.858, 5.92), 'StMarysChurch': (1.684, 4.83), 'Average': (1.296, 3.98)},
        'Random': {'KingsCollege': (1.120, 2.09), 'OldHospital': (1.618, 2.80), 'ShopFacade': (1.000, 4.91), 'StMarysChurch': (1.714, 3.26), 'Average': (1.363, 3.26)},
        'Next': {'KingsCollege': (0.865, 1.96), 'OldHospital': (1.617, 2.42), 'ShopFacade': (0.834, 5.56), 'StMarysChurch': (1.650, 2.98), 'Average': (1.242, 3.23)},
    },
    'tab:dataset_details': {
        'Training': {'Chess': 4000, 'Fire': 2000, 'Heads': 1000, 'Office': 6000, 'Pumpkin': 4000, 'Red Kitchen': 7000, 'Stairs': 2000, 'KingsCollege': 1220, 'OldHospital': 895, 'ShopFacade': 231, 'StMarysChurch': 1487},
        'Testing': {'Chess': 2000, 'Fire': 2000, 'Heads': 1000, 'Office': 4000, 'Pumpkin': 2000, 'Red Kitchen': 5000, 'Stairs': 1000, 'KingsCollege': 343, 'OldHospital': 182, 'ShopFacade': 103, 'StMarysChurch': 530},
        'Spatial scope(m)': {'Chess': (3, 2), 'Fire': (2.5, 1), 'Heads': (2, 0.5), 'Office': (2.5, 2), 'Pumpkin': (2.5, 2), 'Red Kitchen': (4, 3), 'Stairs': (2.5, 2), 'KingsCollege': (140, 40), 'OldHospital': (50, 40), 'ShopFacade': (35, 25), 'StMarysChurch': (80, 60)},
        'Next': {'Chess': 0.0700, 'Fire': 0.0968, 'Heads': 0.0613, 'Office': 0.0600, 'Pumpkin': 0.0540, 'Red Kitchen': 0.0749, 'Stairs': 0.0540, 'KingsCollege': 0.2816, 'OldHospital': 0.3338, 'ShopFacade': 0.3133, 'StMarysChurch': 0.3411},
        'Random': {'Chess': 0.5044, 'Fire': 0.5187, 'Heads': 0.4866, 'Office': 0.4366, 'Pumpkin': 0.4390, 'Red Kitchen': 0.4993, 'Stairs': 0.5220, 'KingsCollege': 0.5531, 'OldHospital': 0.6127, 'ShopFacade': 0.5730, 'StMarysChurch': 0.6471},
    },
}

# Where the printed Average is not the mean of the printed scenes (beyond rounding). The loss-analysis tables give
# StMarysChurch "Ours" 1.615 m, while tab:comparison_Cambridge and tab:refence performance:Cam give 1.650 m; their
# Average 1.242 m matches 1.650 m.
PAPER_INCONSISTENCIES = {
    ("tab:comparison_7Scenes", "HourglassNet", "rot"): "Average 9.53 vs mean of scenes 9.59",
    ("tab:comparison_Cambridge", "PoseNet2", "pos"): "Average 1.62 vs mean of scenes 1.63",
    ("tab:loss analysis:Cam", "Ours", "pos"): "Average 1.242 vs 1.233 (StMarysChurch 1.615 here, 1.650 elsewhere)",
    ("tab:rel_loss analysis:Cam", "Ours", "pos"): "Average 1.242 vs 1.233 (StMarysChurch 1.615 here, 1.650 elsewhere)",
    ("tab:metric_loss analysis:Cam", "Ours", "pos"): "Average 1.242 vs 1.233 (StMarysChurch 1.615 here, 1.650 elsewhere)",
    ("tab:rel_loss analysis:Cam", "G+R", "rot"): "Average 4.06 vs mean of scenes 3.99",
    ("tab:metric_loss analysis:Cam", "LossTriplet", "pos"): "Average 1.258 vs mean of scenes 1.255",
}


def _scene_key(name: str) -> str:
    return "".join(ch for ch in str(name).lower() if ch.isalnum())


def paper_result(table: str, column: str, scene: str):
    """The paper's entry of ``table`` (a ``\\label``), ``column`` and ``scene``; scene names are matched ignoring
    case, spaces and underscores (``"redkitchen"`` finds ``"Redkitchen"`` and ``"Red Kitchen"``)."""
    if table not in PAPER_RESULTS:
        raise ValueError(f"unknown table {table!r}; known: {sorted(PAPER_RESULTS)}")
    if column not in PAPER_RESULTS[table]:
        raise ValueError(f"table {table!r} has no column {column!r}; columns: {list(PAPER_RESULTS[table])}")
    for name, value in PAPER_RESULTS[table][column].items():
        if _scene_key(name) == _scene_key(scene):
            return value
    raise ValueError(f"table {table!r} has no scene {scene!r}; scenes: {list(PAPER_RESULTS[table][column])}")


# ----------------------------------------------------------------------------------------------------------
# Predictions and errors
# ----------------------------------------------------------------------------------------------------------


def _collate(items: list[dict]) -> dict:
    """Stack only what evaluation needs (image, x, q, and index/seq/frame when present)."""
    out = {k: torch.stack([torch.as_tensor(it[k]) for it in items]) for k in ("image", "x", "q")}
    for k in ("index", "seq", "frame"):
        if all(k in it for it in items):
            out[k] = torch.as_tensor([int(it[k]) for it in items])
    return out


def _pose_of(out) -> tuple[torch.Tensor, torch.Tensor]:
    """(x, q) of a model output: a PoseOut-like object with ``.x``/``.q``, a dict, or a tuple ``(x, q, ...)``."""
    if hasattr(out, "x") and hasattr(out, "q"):
        return out.x, out.q
    if isinstance(out, Mapping):
        return out["x"], out["q"]
    if isinstance(out, (tuple, list)) and len(out) >= 2:
        return out[0], out[1]
    raise ValueError(f"cannot read a pose (x, q) from a model output of type {type(out).__name__}")


def predict(model: torch.nn.Module, dataset, batch_size: int = 64, device=None, progress: bool = False,
            num_workers: int = 0) -> dict[str, torch.Tensor]:
    """Single-stream predictions (the paper's Testing phase: ``model(img)`` only) over ``dataset``.

    ``dataset`` yields dicts with ``image`` (C, H, W), ``x`` (3,), ``q`` (4,) (SevenScenes, Cambridge or a
    PairDataset, whose reference image is ignored). Runs in eval mode under ``no_grad`` on ``device`` (default: the
    model's), and restores the model's training mode afterwards.

    Returns CPU tensors: ``x_pred`` (N, 3), ``q_pred`` (N, 4) normalised, ``x`` (N, 3), ``q`` (N, 4), and
    ``index``/``seq``/``frame`` (N,) when the items carry them.
    """
    if len(dataset) == 0:
        raise ValueError("predict: the dataset is empty")
    if batch_size < 1:
        raise ValueError(f"predict: batch_size must be >= 1, got {batch_size}")
    if device is None:
        p = next(iter(model.parameters()), None)
        device = p.device if p is not None else torch.device("cpu")
    device = torch.device(device)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers, collate_fn=_collate)
    if progress:
        from tqdm.auto import tqdm

        loader = tqdm(loader, desc="predict", leave=False)
    modes = training_modes(model)
    model.eval()
    parts: dict[str, list[torch.Tensor]] = {}
    try:
        with torch.no_grad():
            for batch in loader:
                x_pred, q_pred = _pose_of(model(batch["image"].to(device, non_blocking=True)))
                batch["x_pred"], batch["q_pred"] = x_pred.float().cpu(), qnormalize(q_pred.float()).cpu()
                for k, v in batch.items():
                    if k != "image":
                        parts.setdefault(k, []).append(v)
    finally:
        restore_modes(modes)
    pred = {k: torch.cat(v) for k, v in parts.items()}
    pred["x"], pred["q"] = pred["x"].float(), pred["q"].float()
    return pred


def pose_errors(pred: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-frame errors of a prediction dict (from :func:`predict`): ``pos`` (N,) metres, ``rot`` (N,) degrees."""
    missing = [k for k in ("x_pred", "q_pred", "x", "q") if k not in pred]
    if missing:
        raise ValueError(f"pose_errors: prediction dict lacks {missing}")
    return {"pos": position_error(pred["x_pred"], pred["x"]), "rot": rotation_error_deg(pred["q_pred"], pred["q"])}


def _threshold_key(d: float, a: float) -> str:
    return f"{d:g}m/{a:g}deg"


def summarize(pos, rot, thresholds: Sequence[tuple[float, float]] = DEFAULT_THRESHOLDS, nan: str = "raise") -> dict:
    """Median and mean errors of per-frame errors ``pos`` (N,) metres and ``rot`` (N,) degrees.

    ``nan="raise"`` (default) raises ``ValueError`` if any error is NaN; ``nan="inf"`` counts such frames as
    infinitely wrong (they enter the medians and fail every threshold; means become ``inf``).
    Medians are the usual ones (the mean of the two middle values for even N).

    Returns ``dict(n, n_nan, median_pos, median_rot, mean_pos, mean_rot, within)`` with floats, where
    ``within = {"0.25m/2deg": share of frames with pos <= 0.25 and rot <= 2, ...}``.
    """
    if nan not in ("raise", "inf"):
        raise ValueError(f"nan must be 'raise' or 'inf', got {nan!r}")
    p = np.asarray(torch.as_tensor(pos).detach().cpu().double().reshape(-1))
    r = np.asarray(torch.as_tensor(rot).detach().cpu().double().reshape(-1))
    if p.shape != r.shape:
        raise ValueError(f"pos and rot must have the same number of frames, got {p.shape[0]} and {r.shape[0]}")
    if p.size == 0:
        raise ValueError("summarize: no frames")
    bad = np.isnan(p) | np.isnan(r)
    n_nan = int(bad.sum())
    if n_nan and nan == "raise":
        raise ValueError(f"{n_nan} of {p.size} frames have NaN errors (NaN predictions); "
                         "pass nan='inf' to count them as failures")
    p, r = np.where(bad, np.inf, p), np.where(bad, np.inf, r)
    within = {_threshold_key(d, a): float(np.mean((p <= d) & (r <= a))) for d, a in thresholds}
    return {"n": int(p.size), "n_nan": n_nan, "median_pos": float(np.median(p)), "median_rot": float(np.median(r)),
            "mean_pos": float(np.mean(p)), "mean_rot": float(np.mean(r)), "within": within}


def evaluate(model: torch.nn.Module, dataset, batch_size: int = 64, device=None, progress: bool = False,
             thresholds: Sequence[tuple[float, float]] = DEFAULT_THRESHOLDS, nan: str = "raise") -> dict:
    """:func:`predict`, :func:`pose_errors` and :func:`summarize` in one call.

    Returns the summary dict plus ``pos`` (N,), ``rot`` (N,) tensors and ``pred`` (the prediction dict).
    """
    pred = predict(model, dataset, batch_size=batch_size, device=device, progress=progress)
    err = pose_errors(pred)
    out = summarize(err["pos"], err["rot"], thresholds=thresholds, nan=nan)
    out.update(pos=err["pos"], rot=err["rot"], pred=pred)
    return out


# ----------------------------------------------------------------------------------------------------------
# Tables in the paper's format
# ----------------------------------------------------------------------------------------------------------


def mean_pose_baseline(train, test) -> tuple[float, float]:
    """Median position (m) and orientation (deg) errors on ``test`` of always answering the training set's mean
    position and normalised mean quaternion: the number a relocaliser has to beat. ``train`` and ``test`` expose
    ``.x`` (N, 3), ``.q`` (N, 4).

    The mean quaternion is the plain mean of the stored ground truth, which lies on the hemisphere w >= 0. It is
    a fair constant answer when the training orientations cluster; when they spread towards w = 0 (headings
    around +-180 degrees apart) two nearly equal rotations can sit on opposite sides of the cut and the mean
    lands between them, so the baseline's orientation error is a convention-dependent upper bound rather than
    the best constant answer. Position is unaffected. Empty ``train`` or ``test`` raise ``ValueError``.
    """
    if len(train.x) == 0 or len(test.x) == 0:
        raise ValueError(f"mean_pose_baseline needs frames in both parts, got {len(train.x)} training and "
                         f"{len(test.x)} test frames")
    x, q = torch.as_tensor(train.x).float(), torch.as_tensor(train.q).float()
    xt, qt = torch.as_tensor(test.x).float(), torch.as_tensor(test.q).float()
    xm, qm = x.mean(0).expand_as(xt), qnormalize(q.mean(0)).expand_as(qt)
    # np.median, as summarize takes a model's: the mean of the two middle errors of an even count (torch's
    # median would take the lower one)
    return float(np.median(position_error(xm, xt).numpy())), float(np.median(rotation_error_deg(qm, qt).numpy()))


def format_pair(pos_m, rot_deg, pos_digits: int = 3, rot_digits: int = 2) -> str:
    """``"0.099m, 5.19°"`` (a cell of tab:comparison_7Scenes); ``None`` prints as ``N/A``."""
    p = "N/A" if pos_m is None else f"{float(pos_m):.{pos_digits}f}m"
    r = "N/A" if rot_deg is None else f"{float(rot_deg):.{rot_digits}f}°"
    return f"{p}, {r}"


def training_modes(model: torch.nn.Module) -> dict:
    """Every submodule's ``training`` flag, for :func:`restore_modes`: ``model.train(flag)`` would switch all of
    them alike, waking up a frozen stem's BatchNorm (``rgsiam.features.FrozenStem``) that must stay in eval
    mode."""
    return {m: m.training for m in model.modules()}


def restore_modes(modes: dict) -> None:
    """Give each module of :func:`training_modes` its recorded ``training`` flag back."""
    for m, flag in modes.items():
        m.training = flag


def mean_std(values) -> tuple[float, float]:
    """``(mean, sample std)`` of ``values`` (std with ddof=1; 0.0 for one value), for tables over seeds."""
    v = np.asarray([float(x) for x in values], dtype=np.float64)
    if v.size == 0:
        raise ValueError("mean ± std of no values")
    with np.errstate(invalid="ignore"):  # an inf among the values (a diverged run) makes the std NaN, quietly
        return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def format_mean_std(pos_values, rot_values, pos_digits: int = 3, rot_digits: int = 2) -> str:
    """``"0.099±0.004m, 5.19±0.20°"``: mean ± sample standard deviation (ddof=1; 0 for one value) over seeds of
    per-seed medians ``pos_values`` (S,) and ``rot_values`` (S,), for the ablation tables."""
    (pm, ps), (rm, rs) = mean_std(pos_values), mean_std(rot_values)
    return f"{pm:.{pos_digits}f}±{ps:.{pos_digits}f}m, {rm:.{rot_digits}f}±{rs:.{rot_digits}f}°"


def _is_seq(v) -> bool:
    return isinstance(v, (Sequence, np.ndarray, torch.Tensor)) and not isinstance(v, str)


def _cell(value, pos_digits: int, rot_digits: int) -> str:
    """Format one cell: ``(pos, rot)`` numbers, or ``(pos_seeds, rot_seeds)`` sequences (mean ± std), or None."""
    if value is None:
        return "—"
    if isinstance(value, Mapping):
        value = (value["median_pos"], value["median_rot"])
    if not _is_seq(value) or len(value) != 2:
        raise ValueError(f"a table cell must be (pos, rot) or (pos_seeds, rot_seeds), got {value!r}")
    p, r = value
    if _is_seq(p) or _is_seq(r):
        return format_mean_std(p, r, pos_digits, rot_digits)
    return format_pair(p, r, pos_digits, rot_digits)


def _average(cells: list) -> object:
    """Average of a column: mean of per-scene medians; per seed when every cell has the same number of seeds."""
    if any(c is None for c in cells):
        return None
    cells = [(c["median_pos"], c["median_rot"]) if isinstance(c, Mapping) else c for c in cells]
    if all(not _is_seq(c[0]) for c in cells):
        rots = [c[1] for c in cells]
        rot = None if any(x is None for x in rots) else float(np.mean([float(x) for x in rots]))
        return (float(np.mean([float(c[0]) for c in cells])), rot)
    if all(_is_seq(c[0]) for c in cells) and len({len(c[0]) for c in cells}) == 1:
        pos = np.mean([[float(x) for x in c[0]] for c in cells], axis=0)
        rot = np.mean([[float(x) for x in c[1]] for c in cells], axis=0)
        return (pos.tolist(), rot.tolist())
    raise ValueError("cannot average a column mixing single values and seed lists, or unequal seed counts")


def results_table(rows: Mapping[str, Mapping[str, object]], columns: Sequence[str] | None = None,
                  average: bool = True, pos_digits: int = 3, rot_digits: int = 2) -> list[list[str]]:
    """A table in the paper's format as a list of rows of strings (the first row is the header).

    ``rows`` maps scene -> {column -> cell}; a cell is ``(median_pos, median_rot)``, a :func:`summarize` dict, or
    ``(pos_seeds, rot_seeds)`` (formatted mean ± std over seeds); a missing cell prints ``—``. With ``average``, an
    ``Average`` row holds the mean of the per-scene medians (per seed, then mean ± std, for seed lists), as in the
    paper's tables. ``columns`` defaults to the order of first appearance.

    >>> results_table({"Chess": {"Ours": (0.099, 5.19)}})[1]
    ['Chess', '0.099m, 5.19°']
    """
    if not rows:
        raise ValueError("results_table: no rows")
    if columns is None:
        columns = list(dict.fromkeys(c for r in rows.values() for c in r))
    table = [["Scene", *columns]]
    for scene, r in rows.items():
        table.append([str(scene), *(_cell(r.get(c), pos_digits, rot_digits) for c in columns)])
    if average:
        avg = [_average([r.get(c) for r in rows.values()]) for c in columns]
        table.append(["Average", *(_cell(a, pos_digits, rot_digits) for a in avg)])
    return table


def to_markdown(table_rows: Sequence[Sequence[str]], header: Sequence[str] | None = None) -> str:
    """Markdown of a table from :func:`results_table` (its first row is the header unless ``header`` is given)."""
    rows = [list(map(str, r)) for r in table_rows]
    if header is None:
        if not rows:
            raise ValueError("to_markdown: empty table")
        header, rows = rows[0], rows[1:]
    header = list(map(str, header))
    if any(len(r) != len(header) for r in rows):
        raise ValueError(f"every row needs {len(header)} cells like the header {header}")
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join([":---"] + ["---:"] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def paper_table(table: str, columns: Sequence[str] | None = None, pos_digits: int = 3,
                rot_digits: int = 2) -> list[list[str]]:
    """One of the paper's result tables as rows of strings (header first), with the paper's own Average row
    (not recomputed). Pass it to :func:`to_markdown` to print it."""
    if table not in PAPER_RESULTS or table == "tab:dataset_details":
        raise ValueError(f"unknown result table {table!r}; known: {sorted(set(PAPER_RESULTS) - {'tab:dataset_details'})}")
    data = PAPER_RESULTS[table]
    columns = list(data) if columns is None else list(columns)
    for c in columns:
        if c not in data:
            raise ValueError(f"table {table!r} has no column {c!r}; columns: {list(data)}")
    out = [["Scene", *columns]]
    for scene in data[columns[0]]:
        out.append([scene, *(format_pair(*data[c][scene], pos_digits, rot_digits) for c in columns)])
    return out


# ----------------------------------------------------------------------------------------------------------
# Look-alike test frames: where MDLoss should help
# ----------------------------------------------------------------------------------------------------------

LOOKALIKE_GIST_SIZE = 64
"""GIST's image size for look-alike frames (:func:`lookalike_evaluation`, ``rgsiam.evidence.lookalike_mask``),
one value so that every report finds the same frames."""

LOOKALIKE_THRESHOLDS = {"indoor": (1.0, 45.0), "outdoor": (10.0, 45.0)}
"""``(metres, degrees)``: a test frame is a look-alike when its nearest training image (by descriptor) was taken
farther than this in position *or* orientation. Indoors 1 m / 45 deg (7-Scenes rooms and the synthetic room are
3-4 m across). Outdoors 10 m / 45 deg: the synthetic street (60 m x 12 m) and the Cambridge scenes (35-140 m)
are about ten times larger (their mean-pose and retrieval errors: data/README.md).
The same thresholds define ``aliased_share`` in a synthetic scene's ``scene.json``."""


def lookalike_frames(test_features, train_features, test_x, test_q, train_x, train_q,
                     max_pos: float = 1.0, max_rot: float = 45.0) -> dict[str, torch.Tensor]:
    """Mark the look-alike test frames: those whose nearest training image in descriptor space was taken far
    away, more than ``max_pos`` metres or ``max_rot`` degrees from the test frame's true pose. A pose regressor
    that recognises places by appearance is misled exactly there; the paper's MDLoss asks images taken far apart
    to have distant features (eq. ``e:metric_distance_loss``), so these frames are where it should help.

    The mask depends on the data only (images and true poses), not on a model's predictions: compute it once
    per scene and reuse it for every run.

    Args:
        test_features: ``(M, D)`` and train_features: ``(N, D)`` descriptors, compared by Euclidean distance:
            GIST (:func:`rgsiam.gist.image_gist`) or any feature tensor, e.g. backbone features.
        test_x, test_q: ``(M, 3)``, ``(M, 4)`` true test poses; train_x, train_q: ``(N, 3)``, ``(N, 4)``.
        max_pos, max_rot: the thresholds (:data:`LOOKALIKE_THRESHOLDS`).

    Returns:
        dict with ``mask`` ``(M,)`` bool, ``nearest`` ``(M,)`` index of the nearest training image, its
        ``distance`` ``(M,)`` in descriptor space and its pose offsets ``pos`` ``(M,)`` m and ``rot`` ``(M,)`` deg.
    """
    from rgsiam.gist import nearest_neighbours

    test_x, test_q = torch.as_tensor(test_x), torch.as_tensor(test_q)
    train_x, train_q = torch.as_tensor(train_x), torch.as_tensor(train_q)
    for name, f, x, q in (("test", test_features, test_x, test_q), ("train", train_features, train_x, train_q)):
        if x.ndim != 2 or x.shape[1] != 3 or tuple(q.shape) != (x.shape[0], 4):
            raise ValueError(f"{name}_x and {name}_q must be (N, 3) and (N, 4), one row per {name} frame, got "
                             f"{tuple(x.shape)} and {tuple(q.shape)}")
        if not isinstance(f, torch.Tensor) or f.ndim != 2 or f.shape[0] != x.shape[0]:
            shape = tuple(f.shape) if isinstance(f, torch.Tensor) else type(f).__name__
            raise ValueError(f"{name}_features must be ({x.shape[0]}, D), one row per {name} frame, got {shape}")
    if max_pos < 0 or max_rot < 0:
        raise ValueError(f"max_pos and max_rot must be >= 0, got {max_pos}, {max_rot}")
    nearest, distance = nearest_neighbours(test_features, train_features)
    pos = position_error(train_x[nearest], test_x)
    rot = rotation_error_deg(train_q[nearest], test_q)
    return {"mask": (pos > max_pos) | (rot > max_rot), "nearest": nearest, "distance": distance, "pos": pos,
            "rot": rot}


def lookalike_summary(pos, rot, mask, thresholds: Sequence[tuple[float, float]] = DEFAULT_THRESHOLDS,
                      nan: str = "raise") -> dict:
    """Medians over all test frames and over the look-alike ones.

    Args:
        pos, rot: ``(M,)`` per-frame errors of a model (metres, degrees; :func:`pose_errors`).
        mask: ``(M,)`` bool look-alike mask (:func:`lookalike_frames`).

    Returns:
        ``dict(all=..., lookalike=..., n_lookalike, share)``: ``all`` and ``lookalike`` are :func:`summarize`
        dicts (``lookalike`` is None when no frame is a look-alike), ``share`` the look-alike fraction.
    """
    pos, rot = torch.as_tensor(pos).reshape(-1), torch.as_tensor(rot).reshape(-1)
    mask = torch.as_tensor(mask).reshape(-1)
    if mask.dtype != torch.bool or mask.shape != pos.shape:
        raise ValueError(f"mask must be a bool tensor of {pos.shape[0]} frames, got {mask.dtype} {tuple(mask.shape)}")
    n = int(mask.sum())
    return {"all": summarize(pos, rot, thresholds, nan), "n_lookalike": n, "share": n / max(1, mask.numel()),
            "lookalike": summarize(pos[mask], rot[mask], thresholds, nan) if n else None}


def lookalike_evaluation(pred: Mapping[str, torch.Tensor], train, test, kind: str = "indoor", features=None,
                         nan: str = "raise", **gist_kwargs) -> dict:
    """:func:`lookalike_frames` and :func:`lookalike_summary` for a prediction dict on ``test``.

    Args:
        pred: :func:`predict` on ``test`` (its ``x``/``q`` must be ``test``'s poses, in order).
        train, test: pose datasets with ``.x``, ``.q`` and ``.image(i)`` (the ``train`` split, or its training
            part when a validation split is held out).
        kind: ``"indoor"`` or ``"outdoor"``, for :data:`LOOKALIKE_THRESHOLDS`.
        features: ``None`` for GIST of the untransformed images (``gist_kwargs`` go to
            :func:`rgsiam.gist.image_gist`; ``size`` defaults to :data:`LOOKALIKE_GIST_SIZE`), or
            ``(test_features, train_features)``.
        nan: what a NaN error does, as in :func:`summarize` (``"raise"``, or ``"inf"``: counted as a failure).

    Returns:
        :func:`lookalike_summary`'s dict plus ``frames``, the output of :func:`lookalike_frames`.
    """
    if kind not in LOOKALIKE_THRESHOLDS:
        raise ValueError(f"kind must be one of {sorted(LOOKALIKE_THRESHOLDS)}, got {kind!r}")
    px, tx = torch.as_tensor(pred["x"]).float(), torch.as_tensor(test.x).float()
    if px.shape != tx.shape or not torch.allclose(px, tx):
        raise ValueError("pred does not hold the poses of `test` in order: predict on the same test dataset")
    if features is None:
        from rgsiam.gist import image_gist

        gist_kwargs.setdefault("size", LOOKALIKE_GIST_SIZE)
        features = (image_gist(test, **gist_kwargs), image_gist(train, **gist_kwargs))
    max_pos, max_rot = LOOKALIKE_THRESHOLDS[kind]
    frames = lookalike_frames(features[0], features[1], test.x, test.q, train.x, train.q, max_pos, max_rot)
    err = pose_errors(pred)
    out = lookalike_summary(err["pos"], err["rot"], frames["mask"], nan=nan)
    out["frames"] = frames
    return out
