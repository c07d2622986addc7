"""Everything a run is built from, made from its Config: datasets, network, loss and optimiser."""

from __future__ import annotations

import torch
from torch import nn

from .config import Config
from .losses import RGSiamLoss
from .model import SiameseNet

__all__ = ["build_datasets", "build_model", "build_loss", "build_optimizer"]


def build_datasets(cfg: Config):
    """``(train, test)`` base datasets (SevenScenes or Cambridge layout) with the preset's transforms.

    ``synthetic`` renders the scene under ``cfg.root`` (default ``rgsiam.data.default_root()``) when missing;
    7-Scenes and Cambridge need ``cfg.root``, the folder holding the scene folders (``FileNotFoundError``
    otherwise, naming data/README.md).
    """
    from . import data as D

    t_train, t_test = (D.small_transforms(cfg.image_size, t, resize=cfg.resize) for t in (True, False))
    if cfg.data == "synthetic":
        scene = D.SyntheticScene(kind=cfg.scene, size=cfg.scene_size, **cfg.scene_params)
        scene.ensure(cfg.root)
        return (scene.dataset("train", transform=t_train, cache=cfg.cache),
                scene.dataset("test", transform=t_test, cache=cfg.cache))
    check_root(cfg)
    cls = D.SevenScenes if cfg.data == "7scenes" else D.Cambridge
    return (cls(cfg.root, cfg.scene, "train", transform=t_train, cache=cfg.cache),
            cls(cfg.root, cfg.scene, "test", transform=t_test, cache=cfg.cache))


def check_root(cfg: Config) -> None:
    """``FileNotFoundError`` unless a real dataset's ``cfg.root`` is given and is a folder."""
    if cfg.data == "synthetic":
        return
    if cfg.root is None:
        raise FileNotFoundError(f"--root is required for {cfg.data}: the folder that holds the scene folders "
                                "(see data/README.md)")
    from pathlib import Path

    if not Path(cfg.root).is_dir():
        raise FileNotFoundError(f"--root {cfg.root} is not a folder (see data/README.md for the layout)")


def build_model(cfg: Config) -> SiameseNet:
    """The SiameseNet of ``cfg`` (backbone, ImageNet initialisation or local weights, head width, dropout)."""
    return SiameseNet(backbone=cfg.backbone, pretrained=cfg.pretrained, weights_path=cfg.weights_path,
                      hidden=cfg.hidden, dropout=cfg.dropout)


def build_loss(cfg: Config) -> RGSiamLoss:
    """The RGSiamLoss of ``cfg`` (eq. final_loss with the configured terms, metric loss and initial s_x, s_q)."""
    return RGSiamLoss(terms=cfg.terms, metric=cfg.metric, alpha=cfg.alpha, margin=cfg.margin, s_x=cfg.s_x,
                      s_q=cfg.s_q)


def build_optimizer(cfg: Config, model: nn.Module, loss_fn: nn.Module) -> torch.optim.Adam:
    """Adam over the network and the learned weights s_x, s_q (paper, Setup: beta1 0.9, beta2 0.999).

    Weight decay (1e-5 in the paper) applies to the network only. s_x and s_q are log-variances, not weights:
    decay would pull them towards 0, i.e. towards weighting position and orientation equally, which is exactly
    the balance eq. final_loss is meant to learn (s_q starts at -3 because orientation errors are small).
    ``fused=True`` on CPU and CUDA: one kernel over all parameters, the same update as the per-tensor loop.
    """
    groups = [
        {"params": [p for p in model.parameters() if p.requires_grad], "weight_decay": cfg.weight_decay,
         "name": "network"},
        {"params": list(loss_fn.parameters()), "weight_decay": 0.0, "name": "loss_weights"},
    ]
    dev = next(model.parameters()).device.type
    return torch.optim.Adam(groups, lr=cfg.lr, betas=tuple(cfg.betas), fused=dev in ("cpu", "cuda"))
