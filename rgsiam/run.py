"""The state of one training run: what ``rgsiam.train.fit`` builds, updates step by step and checkpoints.

One dataclass instead of closures over local variables: every step function of ``rgsiam.train`` takes the
``Run`` and reads or updates the fields it names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .config import Config
from .losses import RGSiamLoss
from .model import SiameseNet

__all__ = ["Run"]


@dataclass
class Run:
    """Everything one ``rgsiam.train.fit`` call works with; the fields from ``epoch`` to ``final`` are what a
    checkpoint saves and a resume restores."""

    cfg: Config
    device: torch.device
    rank: int
    world: int
    out: Path | None
    channels_last: bool = False
    amp: bool = False
    # built by _build
    model: SiameseNet | None = None
    loss_fn: RGSiamLoss | None = None
    optimizer: torch.optim.Optimizer | None = None
    step_fn: nn.Module | None = None  # TrainStep, in DDP with several ranks
    scheduler: Any = None  # LambdaLR for "cosine", None for "constant"
    stem: Any = None  # rgsiam.features.FrozenStem of cfg.freeze_blocks, None when nothing is frozen
    crop_cache: Any = None  # rgsiam.features.CropFeatureCache of the training part (cfg.stem_crops > 0)
    pairs: Any = None  # the training PairDataset (on the training part only)
    splits: Any = None  # rgsiam.build.Splits: train, val, test, train_eval
    steps_per_epoch: int = 0
    lr: float = 0.0  # the lr of the last optimiser step
    # saved in every checkpoint
    epoch: int = 0
    step: int = 0
    epoch_step: int = 0  # steps done in the current epoch
    best: float = math.inf  # lowest validation median position error so far
    train_seconds: float = 0.0
    history: dict = field(default_factory=lambda: {"steps": [], "evals": []})
    final: dict | None = None  # the final model's metrics, once computed (a resumed finished run reuses them)
    evaluation: dict | None = None  # the final full test-split rgsiam.evaluate.evaluate result (rank 0)
    rng_after_step: tuple | None = None  # RNG state right after the last completed step (for Ctrl-C)
    in_step: int = 0  # the step being run (0 between steps): a second Ctrl-C inside it leaves no state to save
    # what config.json and the checkpoints record: cfg, or the checkpoint's own configuration when a resume asks
    # for less than the run has already trained (nothing is trained, so nothing about the run changes)
    recorded_cfg: Config | None = None

    @property
    def main(self) -> bool:
        """Rank 0, which evaluates, logs and writes the files."""
        return self.rank == 0

    @property
    def last_path(self) -> Path | None:
        """``<out>/last.pt``, or None for a run without a folder."""
        return self.out / "last.pt" if self.out is not None else None

    def stop_reached(self) -> bool:
        """Whether ``cfg.max_steps`` optimiser steps are done."""
        return self.cfg.max_steps is not None and self.step >= self.cfg.max_steps
