"""One training step's forward pass as a module: the pair through the network, then the loss."""

from __future__ import annotations

import torch
from torch import nn

from .losses import RGSiamLoss
from .model import SiameseNet

__all__ = ["TrainStep"]


class TrainStep(nn.Module):
    """``forward(batch) -> (total, parts)``: the pair (and negative) through the model under autocast, then the
    loss (the pose units and the loss run in float32). Holds the model and the loss so that one DDP wrapper
    averages the gradients of both parameter sets (the network and s_x, s_q).

    A batch of cached stem features (``feat``, ``feat_ref``, ``feat_neg``:
    :func:`rgsiam.features.cached_pair_batch`) in place of images goes through ``stem``'s trunk
    (:func:`rgsiam.features.pair_forward`); ``stem`` is the run's :class:`rgsiam.features.FrozenStem`."""

    def __init__(self, model: SiameseNet, loss_fn: RGSiamLoss, device_type: str = "cpu", amp: bool = False,
                 stem=None):
        super().__init__()
        self.model, self.loss_fn = model, loss_fn
        self.device_type, self.amp, self.stem = device_type, amp, stem

    def forward(self, batch: dict):
        """``(total, parts)`` of :class:`rgsiam.losses.RGSiamLoss` on ``batch`` (images or cached features)."""
        with torch.autocast(self.device_type, dtype=torch.bfloat16, enabled=self.amp):
            if "feat" in batch:
                from .features import pair_forward

                if self.stem is None:
                    raise ValueError("a batch of cached stem features needs TrainStep(..., stem=FrozenStem)")
                out = pair_forward(self.model, self.stem, batch["feat"], batch["feat_ref"],
                                   batch.get("feat_neg"))
            else:
                out = self.model(batch["image"], batch["image_ref"], batch.get("image_neg"))
        return self.loss_fn(out, batch)
