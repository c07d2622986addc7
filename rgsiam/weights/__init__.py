"""Backbone weights shipped inside the package, each with a JSON record of its recipe and sha256 checksum.

``compact_pretrained.pt`` is the compact CNN's state dict after :func:`rgsiam.pretrain.pretrain` on the rendered
pretraining family (:mod:`rgsiam.data.family`); ``compact_pretrained.json`` beside it holds the exact command that
made it, the family members, the file's sha256, which :func:`load_shipped` checks before loading, and its
``provenance``: the code it came from and what a rerun of the recipe elsewhere gives (other weights, from which
G fine-tunes within its seed-to-seed spread: ``benchmarks/weights_rerun.md``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

__all__ = ["SHIPPED", "shipped_path", "load_shipped", "sha256_of", "WeightsChecksumError", "WeightsUnavailableError"]

HERE = Path(__file__).resolve().parent
SHIPPED = {"compact": "compact_pretrained.pt"}  # backbone name -> file in this folder


class WeightsChecksumError(RuntimeError):
    """The weights file does not match the checksum recorded beside it (corrupt, truncated or replaced)."""


class WeightsUnavailableError(RuntimeError):
    """Pretrained weights that would have to be downloaded could not be obtained (offline); the message says
    where to get the file and how to pass it."""


def sha256_of(path) -> str:
    """The SHA-256 hex digest of the file at ``path``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def shipped_path(backbone: str = "compact") -> Path:
    """Path of the shipped weights of ``backbone`` (``FileNotFoundError`` naming the recipe when missing)."""
    if backbone not in SHIPPED:
        raise ValueError(f"no shipped weights for backbone {backbone!r}; shipped: {sorted(SHIPPED)}")
    path = HERE / SHIPPED[backbone]
    if not path.is_file():
        raise FileNotFoundError(f"shipped weights {path} are missing; recreate them with "
                                "`python -m rgsiam pretrain --threads 1 --steps 1500 --out rgsiam/weights/compact_pretrained.pt` "
                                "(the recipe in compact_pretrained.json; see rgsiam/pretrain.py)")
    return path


def load_shipped(backbone: str = "compact", path=None) -> dict:
    """The state dict in ``path`` (default: the shipped file of ``backbone``) after checking its sha256 against
    the ``.json`` beside it; :class:`WeightsChecksumError` on a mismatch, before anything is unpickled."""
    path = Path(path) if path is not None else shipped_path(backbone)
    meta_path = path.with_suffix(".json")
    try:
        want = json.loads(meta_path.read_text())["sha256"]
        if not isinstance(want, str):
            raise TypeError(f"sha256 is {want!r}, not a hex digest")
    except (OSError, ValueError, KeyError, TypeError) as e:  # TypeError: a record that is no JSON object
        raise WeightsChecksumError(f"cannot read the checksum of {path} from {meta_path}: {e}") from None
    got = sha256_of(path)
    if got != want:
        raise WeightsChecksumError(f"{path} is corrupt or was replaced: sha256 {got[:16]}... does not match "
                                   f"{want[:16]}... recorded in {meta_path.name}; reinstall rgsiam or rerun "
                                   "the recipe in that file")
    return torch.load(path, map_location="cpu", weights_only=True)
