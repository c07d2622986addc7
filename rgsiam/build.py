"""Everything a run is built from, made from its Config: datasets (train / validation / test), network, loss,
optimiser and learning-rate schedule."""

from __future__ import annotations

import math
from functools import partial
from typing import Any, NamedTuple

import torch
from torch import nn

from .config import Config
from .losses import RGSiamLoss
from .model import SiameseNet

__all__ = ["Splits", "synthetic_scene", "check_validation_before_rendering", "build_splits", "build_datasets",
           "validation_sequences", "build_model", "freeze", "build_loss", "build_optimizer", "build_scheduler",
           "follow_schedule", "check_root", "build_crop_cache"]


class Splits(NamedTuple):
    """The datasets of a run: ``train`` (the training part, train transform), ``val`` (the validation part, test
    transform; ``None`` without validation), ``test`` (the official test split) and ``train_eval`` (the training
    part again, with the test transform: the final model's training error). ``val_sequences`` names the
    held-out training sequences (``()`` without validation)."""

    train: Any
    val: Any
    test: Any
    train_eval: Any
    val_sequences: tuple[int, ...]


def build_datasets(cfg: Config):
    """``(train, val, test)``: the training part of the official train split (train transform), the validation
    part (its held-out sequences ``cfg.val_sequences``, test transform; ``None`` without validation) and the
    official test split (test transform). See :func:`build_splits`."""
    s = build_splits(cfg)
    return s.train, s.val, s.test


def synthetic_scene(cfg: Config):
    """The :class:`rgsiam.data.SyntheticScene` that a ``data="synthetic"`` configuration trains on (not
    rendered yet: ``.ensure(cfg.root)`` renders it when missing)."""
    from .data import SyntheticScene

    return SyntheticScene(kind=cfg.scene, size=cfg.scene_size, **cfg.scene_params)


def check_validation_before_rendering(cfg: Config, scene) -> None:
    """Refuse ``cfg.val_sequences`` that the synthetic ``scene`` would refuse once rendered (a test sequence,
    every training sequence) from its parameters alone: a mistyped ``--val-sequences`` costs no render."""
    if cfg.val_sequences:
        from .data.splits import check_holdout
        from .data.synthetic import training_sequences

        check_holdout(cfg.val_sequences, training_sequences(scene.params),
                      lambda: list(scene.params["test_sequences"]), f"the synthetic scene {scene.name}")


def build_splits(cfg: Config) -> Splits:
    """The run's :class:`Splits`, with the preset's transforms.

    The official ``train`` split is loaded twice (train and test transform; no image is read before it is
    asked for) and the same whole sequences are held out of both (``rgsiam.data.holdout_sequences``), so the
    training PairDataset sees no validation frame and validation never sees a training augmentation.
    ``cfg.val_sequences``: ``None`` = ``rgsiam.data.default_validation`` (nothing for a scene with a single
    training sequence), ``()`` = no validation. ``ValueError`` (one line) for a sequence that is not a training
    sequence (a test sequence is named as such).

    ``synthetic`` renders the scene under ``cfg.root`` (default ``rgsiam.data.default_root()``) when missing;
    7-Scenes and Cambridge need ``cfg.root``, the folder holding the scene folders (``FileNotFoundError``
    otherwise, naming data/README.md).
    """
    from . import data as D

    t_train, t_test = (D.small_transforms(cfg.image_size, t, resize=cfg.resize, jitter=cfg.jitter)
                       for t in (True, False))
    if cfg.data == "synthetic":
        scene = synthetic_scene(cfg)
        check_validation_before_rendering(cfg, scene)
        scene.ensure(cfg.root)
        load = lambda split, t: scene.dataset(split, transform=t, cache=cfg.cache, root=cfg.root)  # noqa: E731
    else:
        check_root(cfg)
        cls = D.SevenScenes if cfg.data == "7scenes" else D.Cambridge
        load = lambda split, t: cls(cfg.root, cfg.scene, split, transform=t, cache=cfg.cache)  # noqa: E731
    train, train_eval, test = load("train", t_train), load("train", t_test), load("test", t_test)
    if cfg.cache:  # one decoded copy of the training images for both transforms
        train_eval.share_images(train)
    seqs = validation_sequences(cfg, train)
    if not seqs:
        return Splits(train, None, test, train_eval, ())
    train_part, _ = D.holdout_sequences(train, seqs)
    eval_part, val_part = D.holdout_sequences(train_eval, seqs)
    return Splits(train_part, val_part, test, eval_part, seqs)


def validation_sequences(cfg: Config, train) -> tuple[int, ...]:
    """The training sequences ``cfg.val_sequences`` holds out of ``train``: the dataset's default for ``None``
    (``()`` when it has a single training sequence), ``()`` for no validation, else the named ones."""
    if cfg.val_sequences is not None:
        return tuple(cfg.val_sequences)
    from . import data as D

    try:
        return tuple(D.default_validation(train))
    except ValueError:  # a single training sequence: nothing to hold out
        return ()


def check_root(cfg: Config) -> None:
    """``FileNotFoundError`` unless a real dataset's ``cfg.root`` is given and is a folder."""
    if cfg.data == "synthetic":
        return
    if cfg.root is None:
        raise FileNotFoundError(f"--root is required for {cfg.data}: the folder that holds the scene folders "
                                "(see data/README.md)")
    from pathlib import Path

    if not Path(cfg.root).expanduser().is_dir():  # as the loaders read it
        raise FileNotFoundError(f"--root {cfg.root} is not a folder (see data/README.md for the layout)")


def build_model(cfg: Config) -> SiameseNet:
    """The SiameseNet of ``cfg`` (backbone, ImageNet initialisation or local weights, head width, dropout)."""
    return SiameseNet(backbone=cfg.backbone, pretrained=cfg.pretrained, weights_path=cfg.weights_path,
                      hidden=cfg.hidden, dropout=cfg.dropout, pool=cfg.pool)


def freeze(cfg: Config, model: SiameseNet):
    """Freeze the first ``cfg.freeze_blocks`` blocks of the compact backbone in place (``requires_grad=False``,
    BatchNorm in eval mode) and return their :class:`rgsiam.features.FrozenStem`; ``None`` when nothing is
    frozen. Call it before :func:`build_optimizer` (which takes the trainable parameters only). The state dict
    is unchanged; ``stem.frozen.eval()`` before every training step keeps their BatchNorm statistics fixed
    (``model.train()`` would switch them back to batch statistics)."""
    if cfg.freeze_blocks == 0:
        return None
    from .features import FrozenStem

    return FrozenStem(model.backbone, cfg.freeze_blocks)


def build_crop_cache(cfg: Config, stem, train, amp: bool = False, progress: bool = False):
    """The :class:`rgsiam.features.CropFeatureCache` of the training part ``train`` for ``cfg.stem_crops`` > 0
    (``cfg.stem_crops`` fixed crops per image, positions drawn from ``cfg.seed``, through the frozen
    ``stem``); ``None`` otherwise. Its crops replace the random crop of the training transform: each step
    draws one of each image's cached crops, so the frozen blocks never run during training. ``amp``: the
    run's resolved bf16 autocast (``rgsiam.runtime.resolve_amp``), under which the stem then runs;
    ``progress``: a bar while the cache is built."""
    if not cfg.stem_crops:
        return None
    from .features import CropFeatureCache

    return CropFeatureCache(train, stem, crops=cfg.stem_crops, size=cfg.image_size, resize=cfg.resize,
                            seed=cfg.seed, amp=amp, progress=progress)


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


def build_scheduler(cfg: Config, optimizer: torch.optim.Optimizer, total_steps: int):
    """The learning-rate schedule of ``cfg.schedule``, stepped once per optimiser step; ``None`` for "constant".

    "cosine": ``lr_k = lr * (1 + cos(pi * k / total_steps)) / 2`` for optimiser step k = 0, 1, ..., from ``lr``
    to 0 at ``total_steps`` (``cfg.epochs`` epochs; ``max_steps`` stops a run early without compressing the
    schedule, so a cut run is the beginning of the full one). Ending at lr 0 makes the final model stable:
    the weights barely move between its last evaluations. Build it before loading the optimiser's state, so
    that a resumed optimiser keeps its decayed lr; after resuming with other ``epochs`` (a runtime field) the
    lr follows the new length's curve from the resumed step on.
    """
    if cfg.schedule == "constant":
        return None
    if total_steps < 1:
        raise ValueError(f"a cosine schedule needs at least one step, got total_steps={total_steps}")
    return torch.optim.lr_scheduler.LambdaLR(optimizer, partial(_cosine, total=total_steps))


def follow_schedule(optimizer: torch.optim.Optimizer, scheduler) -> None:
    """Set ``optimizer``'s lr to ``scheduler``'s value at its current step, the value LambdaLR itself computes
    (``base_lr * lambda(step)``). A resumed optimiser carries the lr of the curve it was saved on; with another
    ``epochs`` the new curve differs, and without this the first resumed step would still use the old one."""
    for group, base, fn in zip(optimizer.param_groups, scheduler.base_lrs, scheduler.lr_lambdas):
        group["lr"] = base * fn(scheduler.last_epoch)


def _cosine(k: int, total: int) -> float:
    return 0.5 * (1.0 + math.cos(math.pi * min(k, total) / total))
