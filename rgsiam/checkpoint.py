"""Checkpoints: plain tensors, numbers, strings, lists and dicts, written atomically, read with
``torch.load(weights_only=True)`` so that a file from elsewhere cannot run code.

A checkpoint holds ``format``, ``torch_version``, ``config`` (``Config.to_dict()``, which names the
architecture), ``model``, ``optimizer``, ``loss_fn`` (s_x, s_q), ``rng``
(:func:`rgsiam.rng.rng_state`) and what ``fit`` adds: ``epoch``, ``step``, ``epoch_step``, ``world`` (the number
of processes), ``best``, ``train_seconds``, ``history``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .build import build_model
from .config import Config
from .rng import rng_state

__all__ = ["save_checkpoint", "load_checkpoint", "read_checkpoint", "check_compatible", "CheckpointError",
           "CHECKPOINT_FORMAT", "atomic_torch_save"]

CHECKPOINT_FORMAT = "rgsiam-checkpoint-1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, not ours, or from a different architecture or preset."""


def save_checkpoint(path, model: nn.Module, optimizer, loss_fn: nn.Module, cfg: Config, **state: Any) -> Path:
    """Write a checkpoint atomically (a temporary file in the same folder, fsync, then ``os.replace``): a crash
    never leaves a half-written file. ``state`` adds keys, and may replace ``rng`` with an earlier snapshot."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    obj = {
        "format": CHECKPOINT_FORMAT,
        "torch_version": str(torch.__version__),
        "config": cfg.to_dict(),
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "loss_fn": loss_fn.state_dict(),
        "rng": rng_state(),
        **state,
    }
    return atomic_torch_save(obj, path)


def atomic_torch_save(obj: Any, path) -> Path:
    """``torch.save(obj)`` to ``path`` through a temporary file of this call in the same folder, fsync, then
    ``os.replace``: a crash or an error never leaves a half-written ``path`` nor the temporary file.

    The temporary file has ``path``'s own name, inside a private temporary folder: torch names the zip archive
    inside the file after it, so the bytes (and a recorded sha256) are those a plain ``torch.save(obj, path)``
    writes."""
    path = Path(path)
    tmp_dir = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))  # one per call
    tmp = tmp_dir / path.name
    try:
        torch.save(obj, str(tmp))
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        if tmp_dir.is_dir():
            tmp_dir.rmdir()
    return path


def read_checkpoint(path, map_location="cpu") -> dict:
    """The checkpoint dict at ``path``; ``FileNotFoundError`` if absent, :class:`CheckpointError` if it is not a
    plain-weights rgsiam checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()] or [type(e).__name__]
        refused = next((ln for ln in lines if "global" in ln.lower()), None)  # a class or function it won't load
        if refused is None:  # not a pickle that names a class: empty, truncated or another kind of file
            raise CheckpointError(f"{path} is not a readable torch checkpoint (empty, truncated or another kind "
                                  f"of file; torch.load raised {type(e).__name__}): restore it, or move it away "
                                  "and train afresh (another --out, or the same folder without it)") from None
        raise CheckpointError(f"cannot load {path} as a plain-weights checkpoint (weights_only=True refuses "
                              f"anything that could run code): {refused}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not an rgsiam checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return ckpt


def check_compatible(ckpt_cfg: Config, cfg: Config, path) -> None:
    """:class:`CheckpointError` naming every field outside RUNTIME_FIELDS where the two configs differ."""
    diff = ckpt_cfg.diff(cfg)
    if diff:
        what = "; ".join(f"{k}: checkpoint {a!r}, this run {b!r}" for k, (a, b) in diff.items())
        raise CheckpointError(f"refusing to use {path}: it comes from a different configuration ({what}). "
                              "Use a new output folder, or the checkpoint's settings.")


def load_checkpoint(path, map_location="cpu", expect: Config | None = None):
    """Load a checkpoint written by ``rgsiam.train.fit``: ``(model, cfg, state)``.

    The model is rebuilt from the stored config (backbone, hidden, dropout; never downloading weights) and put
    in eval mode on ``map_location``. ``state`` is the whole checkpoint dict (optimizer, loss_fn, epoch, step,
    history, rng, ...). With ``expect``, a checkpoint whose configuration differs outside RUNTIME_FIELDS (another
    architecture, preset, loss, ...) is refused with a :class:`CheckpointError` naming the mismatching fields.
    """
    ckpt = read_checkpoint(path, map_location)
    if not isinstance(ckpt.get("config"), dict):
        raise CheckpointError(f"{path} has no stored configuration: the model cannot be rebuilt from it")
    cfg = Config.from_dict(ckpt["config"])
    if expect is not None:
        check_compatible(cfg, expect, path)
    if not isinstance(ckpt.get("model"), dict):  # else a KeyError traceback from the line below
        raise CheckpointError(f"{path} holds no model weights (no 'model' state dict): not a checkpoint fit wrote")
    model = build_model(cfg.replace(pretrained=False, weights_path=None))
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as e:  # torch's first line is a header ("Error(s) in loading ..."): name the first weight
        lines = [line.strip() for line in str(e).splitlines() if line.strip()]
        raise CheckpointError(f"{path}: weights do not fit a SiameseNet({cfg.backbone}, hidden={cfg.hidden}): "
                              f"{lines[1] if len(lines) > 1 else lines[0]}") from None
    model.to(map_location).eval()
    return model, cfg, ckpt
