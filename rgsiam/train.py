"""Training: ``fit`` a SiameseNet with RGSiamLoss on a PairDataset (paper, sec:experiment, Setup).

One loop serves every experiment of the paper: the loss terms (``cfg.terms``), the metric loss (``cfg.metric``)
and the reference selection (``cfg.pairs``) are configuration, not code paths.

>>> run = fit(Config.preset("tiny"), out_dir="runs/tiny")          # doctest: +SKIP
>>> run["metrics"]["median_pos"], run["history"]["evals"][-1]        # doctest: +SKIP

A step (the *Training phase*): a batch of B pairs goes through the backbone as one batch of 2B images (3B for
the triplet loss), both GPRUs and the RPRU run, ``RGSiamLoss`` (eq. final_loss) gives the total, and Adam
updates the network *and* the learned weights s_x, s_q. Testing uses one stream (``rgsiam.evaluate``).

Splits (``rgsiam.build.build_splits``): the network trains on the official train split less the validation
sequences ``cfg.val_sequences``; the periodic evaluations (every ``eval_every`` epochs, and at the end) run on
that validation part and choose ``best.pt``; the test split is evaluated once, on the final model, after
training. Nothing is ever selected on test.

Files in ``out_dir`` (rank 0 only): ``config.json``, ``history.json``, ``metrics.json``, ``last.pt`` (after every
epoch, at the end, and on Ctrl-C) and ``best.pt`` (the evaluation with the lowest validation median position
error; a run without validation writes no ``best.pt``: report its final model, ``metrics``).

``resume=True`` restores model, optimiser, s_x/s_q, counters and RNG states and skips the batches of the current
epoch already seen: on the CPU with ``num_workers=0`` the resumed run reproduces the uninterrupted one exactly.
Only ``rgsiam.config.RUNTIME_FIELDS`` (epochs, device, ...) may change on resume. Under ``torchrun`` (WORLD_SIZE
> 1) the network *and the loss* (so s_x, s_q too) are wrapped in DistributedDataParallel, each rank gets its
share of every epoch (``batch_size`` is per process), and only rank 0 evaluates, logs and writes files
(``docs/design.md``, Schedule). Every other rank reseeds before each step from (seed, rank, step)
(``rgsiam.rng.reseed_rank``), so the ranks draw different crops and dropout masks, and a resume with
``num_workers=0`` redraws them.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import torch
from torch import nn

from . import distributed as dist
from .build import (build_crop_cache, build_datasets, build_loss, build_model, build_optimizer, build_scheduler,
                    follow_schedule)
from .build import build_splits, freeze
from .checkpoint import CHECKPOINT_FORMAT, CheckpointError, check_compatible, load_checkpoint, read_checkpoint
from .checkpoint import save_checkpoint
from .config import Config, atomic_write_text
from .distributed import has_unused_parameters
from .interrupt import DeferInterrupt
from .run import Run
from .rng import rank_seed, reseed_rank, rng_raw, rng_state, seed_everything, set_rng_state
from .runtime import resolve_amp, resolve_channels_last, resolve_device, to_device
from .sampler import EpochSampler, epoch_generator
from .step import TrainStep

__all__ = ["fit", "load_checkpoint", "save_checkpoint", "build_model", "build_loss", "build_optimizer",
           "build_datasets", "resolve_device", "resolve_amp", "resolve_channels_last", "NonFiniteLossError",
           "CheckpointError", "CHECKPOINT_FORMAT", "TrainStep", "EpochSampler", "has_unused_parameters"]


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; training stopped before the bad step changed any weights."""


def fit(cfg: Config, out_dir=None, resume: bool = False, progress: bool = True) -> dict:
    """Train ``SiameseNet`` with ``RGSiamLoss`` as configured by ``cfg``; validate; evaluate on test once.

    Args:
        cfg: a :class:`rgsiam.config.Config` (e.g. ``Config.preset("tiny")``).
        out_dir: folder for config.json, history.json, metrics.json, last.pt, best.pt. ``None``: keep
            everything in memory (notebooks), write nothing. A fresh start removes the best.pt and metrics.json
            an earlier run left there, so that the folder never shows another run's selection or result.
        resume: continue from ``out_dir/last.pt`` if it exists (otherwise start fresh). The checkpoint's
            configuration must match ``cfg`` outside RUNTIME_FIELDS, else :class:`CheckpointError`.
        progress: show a tqdm.auto bar with the loss and its parts.

    Returns:
        ``dict(model, history, metrics, out_dir, loss_fn, config, evaluation, splits)``: the trained model (eval mode,
        unwrapped); ``history = {"steps": [per logged step: step, epoch, lr, total, L_* parts, s_x, s_q,
        seconds], "evals": [per validation evaluation: step, epoch, split ("val"), median_pos, median_rot,
        mean_pos, mean_rot, ...]}`` (no evaluations without validation); ``metrics``, the final model's
        test-split summary (``rgsiam.evaluate.summarize``) plus ``train_seconds`` (wall time of the training
        loop: the steps and, between epochs, the periodic validations and checkpoint writes, so two runs'
        times compare fairly at equal ``eval_every`` and output folder), ``steps``, ``epochs``, ``val_sequences``,
        ``val`` and ``train`` (the final model's summaries on the validation part, ``None`` without validation,
        and on the training part, both with the test transform: train / val / test and the overfitting gap);
        ``evaluation``, the final test-split ``rgsiam.evaluate.evaluate`` result with the per-image predictions
        (``None`` on ranks > 0 and when a finished run was resumed); ``splits``, the run's
        :class:`rgsiam.build.Splits`.

    Raises :class:`NonFiniteLossError` when the loss becomes NaN/inf (before that step changes any weight; the
    last checkpoint on disk stays the last good one).
    """
    if not isinstance(cfg, Config):
        raise TypeError(f"fit expects a rgsiam.config.Config, got {type(cfg).__name__}")
    if resume and out_dir is None:
        raise ValueError("resume=True needs out_dir (the folder holding last.pt)")
    rank, world, device, owned = dist.setup(cfg.device)
    try:
        run = Run(cfg, device, rank, world, Path(out_dir) if out_dir is not None else None)
        _build(run, resume, progress)
        _train(run, progress)
        return _finish(run)
    finally:
        dist.teardown(owned)


def _build(run: Run, resume: bool, progress: bool = False) -> None:
    """Seed, build data, model, loss and optimiser (in this order: it fixes the RNG draws), restore a
    checkpoint when resuming, wrap for DDP and write config.json. ``progress``: a bar while a crop cache is
    built (rank 0 only)."""
    cfg = run.cfg
    ckpt = None
    if resume and run.last_path.is_file():  # refuse a mismatching checkpoint before building anything
        ckpt = read_checkpoint(run.last_path)
        check_compatible(Config.from_dict(ckpt["config"]), cfg, run.last_path)
        _check_world(ckpt, run)
    elif run.main and run.out is not None:  # a fresh start: nothing in the folder may speak for this run
        for name in ("best.pt", "metrics.json"):
            (run.out / name).unlink(missing_ok=True)
    seed_everything(cfg.seed)
    run.splits = build_splits(cfg)
    # resuming loads the weights: building them from ImageNet would download what is then overwritten
    run.model = build_model(cfg if ckpt is None else cfg.replace(pretrained=False, weights_path=None))
    run.loss_fn = build_loss(cfg)
    from .data import PairDataset

    run.pairs = PairDataset(run.splits.train, strategy=cfg.pairs, seed=cfg.seed,
                            with_negative=run.loss_fn.needs_negative)
    if len(run.pairs) == 0:
        raise ValueError("the training split is empty")
    run.steps_per_epoch = math.ceil(math.ceil(len(run.pairs) / run.world) / cfg.batch_size)
    if ckpt is not None:
        _check_same_data(ckpt, run)
        run.model.load_state_dict(ckpt["model"])
        run.loss_fn.load_state_dict(ckpt["loss_fn"])
        for k in ("epoch", "step", "epoch_step", "best", "train_seconds", "history"):
            setattr(run, k, ckpt[k])
        run.final = ckpt.get("final")
        if _say_if_past_the_end(run):
            run.recorded_cfg = Config.from_dict(ckpt["config"])
    _place(run)
    run.stem = freeze(cfg, run.model)  # before the optimiser: it takes the trainable parameters only
    run.crop_cache = build_crop_cache(cfg, run.stem, run.splits.train, amp=run.amp,
                                      progress=progress and run.main)
    run.optimizer = build_optimizer(cfg, run.model, run.loss_fn)
    run.scheduler = build_scheduler(cfg, run.optimizer, run.steps_per_epoch * cfg.epochs)
    run.lr = run.optimizer.param_groups[0]["lr"]
    if ckpt is not None:  # after the scheduler is built: the optimiser keeps its decayed lr
        run.optimizer.load_state_dict(ckpt["optimizer"])
        if run.scheduler is not None:
            run.scheduler.load_state_dict(ckpt["scheduler"])
            follow_schedule(run.optimizer, run.scheduler)
            run.lr = run.optimizer.param_groups[0]["lr"]
        set_rng_state(ckpt["rng"])
    run.step_fn = _wrap(run)
    if run.main and run.out is not None:
        run.out.mkdir(parents=True, exist_ok=True)
        (run.recorded_cfg or cfg).to_json(run.out / "config.json")


def _check_world(ckpt: dict, run: Run) -> None:
    """Refuse to resume with another number of processes than the run was saved by (checkpoints written before
    ``world`` was stored are not checked): each process trains ``batch_size`` pairs a step on its share of the
    epoch, so the steps per epoch, the schedule's length and the pairs already seen all depend on it."""
    saved = ckpt.get("world")
    if saved is not None and saved != run.world:
        launch = f"torchrun --nproc_per_node={saved}" if saved > 1 else "one process (no torchrun)"
        raise CheckpointError(f"{run.last_path} was saved by a run of {saved} process(es), this one has {run.world}: "
                              f"resume it with {launch}; the steps per epoch, the learning-rate schedule and "
                              "the pairs already trained on depend on the number of processes")


def _check_same_data(ckpt: dict, run: Run) -> None:
    """Refuse to resume on a training part of another size than the run was saved with (checkpoints written before
    ``pairs`` was stored are not checked): a dataset folder that gained or lost frames would change the steps per
    epoch and the learning-rate schedule, and the resumed run would no longer be the run it continues."""
    saved = ckpt.get("pairs")
    if saved is not None and saved != len(run.pairs):
        raise CheckpointError(f"{run.last_path} was saved by a run that trained on {saved} training pairs; the "
                              f"training part now gives {len(run.pairs)}: the data changed since (frames added or "
                              "removed). Resume on the same data, or train afresh in another --out")


def _say_if_past_the_end(run: Run) -> bool:
    """Whether a resumed run has already trained beyond the (new) ``epochs`` or ``max_steps``; one stderr line
    when it has."""
    cfg = run.cfg
    if cfg.max_steps is not None and run.step > cfg.max_steps:
        limit = f"{cfg.max_steps} steps"
    elif run.epoch > cfg.epochs:
        limit = f"{cfg.epochs} epochs"
    else:
        return False
    if run.main:
        print(f"--resume: the run has already trained {run.step} steps ({run.epoch} epochs), past the {limit} asked "
              "for: nothing more is trained, and the run folder keeps its own settings", file=sys.stderr, flush=True)
    return True


def _place(run: Run) -> None:
    """Move model and loss to the device; NHWC weights when channels_last pays (``rgsiam.runtime``)."""
    run.amp = resolve_amp(run.cfg.amp, run.device)
    run.channels_last = resolve_channels_last(run.cfg.channels_last, run.device, run.amp)
    run.model.to(run.device)
    run.loss_fn.to(run.device)
    if run.channels_last:
        run.model.to(memory_format=torch.channels_last)


def _wrap(run: Run) -> nn.Module:
    """The training step module, in DistributedDataParallel when there are several ranks."""
    step_fn: nn.Module = TrainStep(run.model, run.loss_fn, run.device.type, run.amp, stem=run.stem)
    if run.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        step_fn = DDP(step_fn, device_ids=[run.device.index] if run.device.type == "cuda" else None,
                      find_unused_parameters=has_unused_parameters(run.loss_fn.terms))
    return step_fn


def _train(run: Run, progress: bool) -> None:
    """Epochs of steps until ``cfg.epochs`` or ``cfg.max_steps``; on Ctrl-C, save the last completed step."""
    bar = _progress_bar(run) if progress and run.main else None
    run.rng_after_step = rng_raw() if run.out is not None else None
    run.model.train()
    if run.epoch_step == 0 and _validation_due(run):  # a Ctrl-C during this epoch's validation left it undone
        _validate(run)
    t_start = time.perf_counter() - run.train_seconds
    try:
        while run.epoch < run.cfg.epochs and not run.stop_reached():
            before = (run.epoch, run.step)
            for batch in _epoch_loader(run):
                with DeferInterrupt():  # a Ctrl-C during the step takes effect when the step is complete
                    run.in_step = run.step + 1
                    parts = _train_step(run, batch)
                    run.train_seconds = time.perf_counter() - t_start
                    entry = _log(run, parts)
                    run.in_step = 0
                _show(bar, entry)
                if run.stop_reached():
                    break
            if run.epoch_step >= run.steps_per_epoch:
                _end_epoch(run)
            if (run.epoch, run.step) == before and not run.stop_reached():  # a loop that would never end
                raise RuntimeError(f"epoch {run.epoch} trained no step and did not end (step {run.step}, "
                                   f"{run.epoch_step} of {run.steps_per_epoch} steps in the epoch): a bug in the "
                                   "trainer's epoch bookkeeping")
    except KeyboardInterrupt:
        if run.in_step:  # a second Ctrl-C cut the step: its weights may be updated, its counters are not
            if run.main and run.out is not None:
                print(f"interrupted inside step {run.in_step}: {run.last_path} keeps its last save, which "
                      "--resume continues from", file=sys.stderr, flush=True)
            raise
        # The last completed optimiser step is a consistent state: keep it, so --resume continues from here.
        # The interrupted step had already drawn random numbers (its batch's crops, dropout): save the RNG
        # state as it was right after the last completed step, so the resumed run draws them again.
        _save_last(run, rng=rng_state(run.rng_after_step))
        raise
    finally:
        if bar is not None:
            bar.close()
    run.train_seconds = time.perf_counter() - t_start


def _epoch_loader(run: Run):
    """This rank's batches of epoch ``run.epoch``, without those a resumed run has already trained on: a
    DataLoader of images, or with ``cfg.stem_crops`` a generator of cached-feature batches in the same
    order."""
    cfg = run.cfg
    run.pairs.set_epoch(run.epoch)
    reseed_rank(cfg.seed, run.rank, run.step)  # a rank > 0's draws of this epoch's (or the resumed) first step
    sampler = EpochSampler(len(run.pairs), cfg.seed, run.epoch, run.rank, run.world,
                           skip=run.epoch_step * cfg.batch_size)
    if run.crop_cache is not None:
        from .features import cached_pair_batch

        idx = torch.tensor(list(sampler), dtype=torch.long)
        # nothing left (a Ctrl-C in the epoch's last step saved it whole): no batch, not one of 0 pairs
        return (cached_pair_batch(run.crop_cache, run.pairs, b) for b in idx.split(cfg.batch_size) if len(b))
    # the workers' base seed: the epoch's on rank 0, the rank's own on the others
    generator = (epoch_generator(cfg.seed, run.epoch) if run.rank == 0
                 else torch.Generator().manual_seed(rank_seed(cfg.seed, run.rank, run.step)))
    return torch.utils.data.DataLoader(run.pairs, batch_size=cfg.batch_size, sampler=sampler,
                                       num_workers=cfg.num_workers, pin_memory=run.device.type == "cuda",
                                       persistent_workers=False, generator=generator)


def _train_step(run: Run, batch: dict) -> dict:
    """Load, forward, loss, finite check, backward, Adam step. Returns the loss parts (floats).

    The loss's parts reach the host as floats (one transfer, the step's one host sync with a single rank), so
    the finite check reads ``parts["total"]``; it comes before ``backward`` so that a NaN never reaches the
    weights.
    """
    batch = to_device(batch, run.device, run.channels_last)
    if run.stem is not None:  # frozen BatchNorm keeps its statistics (an evaluation put the model back in train)
        run.stem.frozen.eval()
    total, parts = run.step_fn(batch)
    if not dist.all_finite(parts["total"], run.world, run.device):
        raise _non_finite(run, total, parts)
    run.optimizer.zero_grad(set_to_none=True)
    total.backward()
    run.lr = run.optimizer.param_groups[0]["lr"]
    run.optimizer.step()
    if run.scheduler is not None:
        run.scheduler.step()
    run.step += 1
    run.epoch_step += 1
    reseed_rank(run.cfg.seed, run.rank, run.step)  # the next step's draws, on a rank > 0
    run.rng_after_step = rng_raw() if run.out is not None else None  # Ctrl-C saves this
    return parts


def _non_finite(run: Run, total: torch.Tensor, parts: dict) -> NonFiniteLossError:
    """The one-line error for a NaN/inf loss: where, which parts, and what to try."""
    bad = [k for k, v in parts.items() if not math.isfinite(v)]
    saved = run.last_path is not None and run.last_path.is_file()  # last.pt is written at epoch ends only
    where = f" ({run.last_path} holds the last saved state)" if saved else ""
    amp = " or --amp off" if run.amp else ""
    return NonFiniteLossError(
        f"loss is {float(total.detach())} at epoch {run.epoch}, step {run.step + 1} (non-finite parts: "
        f"{', '.join(bad) or 'total'}); training stopped before this step changed any weight{where}. "
        f"Try a lower lr (now {run.cfg.lr:g}){amp}, in a new --out: --resume continues only the same settings.")


def _log(run: Run, parts: dict) -> dict | None:
    """Every ``log_every`` steps on rank 0: the history entry (the loss parts, the lr, the step's time)."""
    if run.step % run.cfg.log_every != 0 or not run.main:
        return None
    entry = {"step": run.step, "epoch": run.epoch, "lr": run.lr, **parts,
             "seconds": round(run.train_seconds, 3)}
    run.history["steps"].append(entry)
    return entry


def _progress_bar(run: Run):
    """A tqdm bar over the run's optimiser steps, starting at the resumed step."""
    from tqdm.auto import tqdm

    total = run.steps_per_epoch * run.cfg.epochs
    if run.cfg.max_steps is not None:
        total = min(total, run.cfg.max_steps)
    label = f"train {run.cfg.preset} {run.cfg.terms}" + (f" ({run.cfg.metric})" if "M" in run.loss_fn.terms else "")
    return tqdm(total=total, initial=min(run.step, total), desc=label, unit="step", dynamic_ncols=True)


def _show(bar, entry: dict | None) -> None:
    """Advance the bar by one step; show the parts of the last logged step."""
    if bar is None:
        return
    bar.update(1)
    if entry is not None:
        bar.set_postfix({k: f"{entry[k]:.3g}" for k in ("total", "L_x", "L_q", "L_metric", "s_x", "s_q")
                         if k in entry}, refresh=False)


def _end_epoch(run: Run) -> None:
    """After a complete epoch: count it, validate every ``eval_every`` epochs (not after the last: ``_finish``
    does), checkpoint."""
    run.epoch, run.epoch_step = run.epoch + 1, 0
    if _validation_due(run):
        _validate(run)
    _save_last(run)


def _validation_due(run: Run) -> bool:
    """Whether the epoch just completed (``run.epoch``) is validated: every ``eval_every`` epochs, not after the
    last one or a ``max_steps`` stop (``_finish`` validates those)."""
    cfg, e = run.cfg, run.epoch
    return bool(cfg.eval_every) and e > 0 and e % cfg.eval_every == 0 and e < cfg.epochs and not run.stop_reached()


def _summary(run: Run, dataset) -> tuple[dict, dict]:
    """``(evaluation, summary)`` of the model on ``dataset`` (rank 0): the full ``rgsiam.evaluate.evaluate``
    result and its JSON-friendly part. Under ``fork_rng``: evaluating must not move the RNG streams of
    training (a resumed run replays them)."""
    from . import evaluate as E

    with torch.random.fork_rng(devices=[]):
        ev = E.evaluate(run.model, dataset, batch_size=max(64, run.cfg.batch_size), device=run.device, nan="inf")
    return ev, {k: v for k, v in ev.items() if not isinstance(v, (torch.Tensor, dict)) or k == "within"}


def _validate(run: Run) -> dict | None:
    """Evaluate on the validation part on rank 0, record it in ``history["evals"]`` and keep ``best.pt`` (the
    lowest validation median position error). ``None`` without validation. A resumed run that had already
    validated this step reuses the recorded summary."""
    evals = run.history["evals"]
    if not run.main or run.splits.val is None:
        return None
    if evals and evals[-1]["step"] == run.step:
        _redo_best(run)
        return {k: v for k, v in evals[-1].items() if k not in ("step", "epoch", "split")}
    _, summary = _summary(run, run.splits.val)
    evals.append({"step": run.step, "epoch": run.epoch, "split": "val", **summary})
    if run.out is not None and summary["median_pos"] < run.best:
        run.best = summary["median_pos"]
        _save(run, run.out / "best.pt", selected_on="val")
    return summary


def _redo_best(run: Run) -> None:
    """On resuming at a step already validated: write ``best.pt`` again if this step's evaluation is the best
    recorded (the first with the lowest finite median, as the strict ``<`` of :func:`_validate` chooses) and
    ``best.pt`` does not hold this step, because a Ctrl-C cut its write after the evaluation was recorded
    (``last.pt`` then keeps the record and the resumed model is the validated one). ``run.best`` is taken
    from the record too, in case the Ctrl-C came between recording the evaluation and updating it."""
    if run.out is None:
        return
    finite = [e for e in run.history["evals"] if math.isfinite(e["median_pos"])]
    if not finite:  # no evaluation ever became best.pt
        return
    first_best = min(finite, key=lambda e: e["median_pos"])  # the first of equal ones
    run.best = first_best["median_pos"]
    path = run.out / "best.pt"
    if first_best["step"] != run.step:
        return
    if path.is_file() and read_checkpoint(path)["step"] == run.step:
        return
    _save(run, path, selected_on="val")


def _save(run: Run, path: Path, **extra) -> None:
    save_checkpoint(path, run.model, run.optimizer, run.loss_fn, run.recorded_cfg or run.cfg, epoch=run.epoch,
                    step=run.step, epoch_step=run.epoch_step, world=run.world, best=run.best,
                    train_seconds=run.train_seconds, history=run.history, final=run.final, pairs=len(run.pairs),
                    scheduler=run.scheduler.state_dict() if run.scheduler is not None else None, **extra)


def _save_last(run: Run, **extra) -> None:
    """``last.pt`` and ``history.json`` (rank 0, with an ``out_dir``)."""
    if run.main and run.out is not None:
        _save(run, run.last_path, **extra)
        atomic_write_text(run.out / "history.json", json.dumps(run.history, indent=1) + "\n")


def _finish(run: Run) -> dict:
    """The final model: validated (recorded, may become ``best.pt``), then evaluated once on the test split and
    on the training part; last.pt, history.json and metrics.json; the model in eval mode."""
    val = _validate(run)
    if run.main and (run.final is None or run.final["steps"] != run.step):
        run.evaluation, test = _summary(run, run.splits.test)
        _, train = _summary(run, run.splits.train_eval)
        run.final = dict(test, train_seconds=round(run.train_seconds, 2), steps=run.step, epochs=run.epoch,
                         val_sequences=list(run.splits.val_sequences), val=val, train=train)
    metrics = dist.broadcast(run.final, run.world)
    _save_last(run)
    if run.main and run.out is not None:
        atomic_write_text(run.out / "metrics.json", json.dumps(metrics, indent=1) + "\n")
    run.model.eval()
    return {"model": run.model, "history": run.history, "metrics": metrics, "out_dir": run.out,
            "loss_fn": run.loss_fn, "config": run.cfg, "evaluation": run.evaluation, "splits": run.splits}
