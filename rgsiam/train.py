"""Training: ``fit`` a SiameseNet with RGSiamLoss on a PairDataset (paper, sec:experiment, Setup).

One loop serves every experiment of the paper: the loss terms (``cfg.terms``), the metric loss (``cfg.metric``)
and the reference selection (``cfg.pairs``) are configuration, not code paths.

>>> from rgsiam.config import Config
>>> run = fit(Config.preset("tiny"), out_dir="runs/tiny")          # doctest: +SKIP
>>> run["metrics"]["median_pos"], run["history"]["evals"][-1]        # doctest: +SKIP

What a step does (the *Training phase*): a batch of B pairs goes through the backbone as one batch of 2B images
(3B for the triplet loss), both GPRUs and the RPRU run, ``RGSiamLoss`` (eq. final_loss) gives the total, and Adam
updates the network *and* the learned weights s_x, s_q. Testing uses one stream (``rgsiam.evaluate``).

Files in ``out_dir`` (rank 0 only): ``config.json``, ``history.json``, ``metrics.json``, ``last.pt`` (after every
epoch, at the end, and when interrupted with Ctrl-C) and ``best.pt`` (lowest median position error on the test
split). 7-Scenes and Cambridge have no validation split, so ``best.pt`` is selected on the test split: report the
final model (``metrics``), not the best one, when comparing with the paper.

Checkpoints are plain tensors, numbers, strings, lists and dicts, loaded with ``torch.load(weights_only=True)``:
a file from elsewhere cannot run code. Writes are atomic (temporary file, then ``os.replace``), so a crash never
leaves a half-written ``last.pt``.

Resuming (``resume=True``) restores model, optimiser, s_x/s_q, step counters and the torch/numpy/python RNG
states, and skips the batches of the current epoch already seen: on the CPU with ``num_workers=0`` a resumed run
reproduces the uninterrupted run's losses exactly (tests/test_train.py). Only the fields in
``rgsiam.config.RUNTIME_FIELDS`` (epochs, device, ...) may change on resume.

Multi-GPU / multi-node: launch the same entry point with ``torchrun --nproc_per_node=N -m rgsiam train ...``.
``fit`` sees ``WORLD_SIZE`` > 1, joins the process group (NCCL on CUDA, gloo on CPU), wraps the network *and the
loss* (so that s_x, s_q are averaged too) in DistributedDataParallel, and gives each rank its share of every
epoch. ``batch_size`` is per process. Only rank 0 evaluates, logs, and writes files.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .config import Config, atomic_write_text
from .losses import RGSiamLoss
from .model import PairOut, PoseOut, SiameseNet

__all__ = [
    "fit", "load_checkpoint", "save_checkpoint", "build_model", "build_loss", "build_optimizer", "build_datasets",
    "resolve_device", "resolve_amp", "resolve_channels_last", "NonFiniteLossError", "CheckpointError",
    "CHECKPOINT_FORMAT",
]

CHECKPOINT_FORMAT = "rgsiam-checkpoint-1"


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; training stopped before the bad step changed any weights."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, not ours, or from a different architecture or preset."""


# ----------------------------------------------------------------------------------------------------------
# Building blocks: device, precision, data, model, loss, optimiser
# ----------------------------------------------------------------------------------------------------------


def resolve_device(name: str = "auto") -> torch.device:
    """``"auto"``: CUDA, then Apple MPS, then CPU. Anything else is passed to ``torch.device`` (and checked)."""
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise ValueError(f"unknown device {name!r} ({e})") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} requested but CUDA is not available here")
    if dev.type == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise ValueError(f"device {name!r} requested but MPS is not available here")
    return dev


def cpu_has_native_bf16() -> bool:
    """True when the CPU computes bf16 in hardware (AVX512-BF16 or AMX), where oneDNN's bf16 kernels pay."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported()) and _cpu_flags() & {"avx512_bf16", "amx_bf16"} != set()
    except Exception:
        return False


def _cpu_flags() -> set:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def resolve_amp(amp: str, device: torch.device) -> bool:
    """Whether to train under bf16 autocast. ``"auto"``: on CUDA when the GPU supports bf16; on the CPU when it
    has native bf16 (AVX512-BF16/AMX; measured here: resnet18 at 64 px 1.2x, at 96 px 2x, resnet50 at 224 px 2.8x
    faster with channels_last, see results/bench.md); never on MPS. Without native bf16 a CPU emulates it, which
    is slower than float32, so "auto" stays off there."""
    if amp == "off":
        return False
    if amp == "bf16":
        return True
    if device.type == "cuda":  # native bf16 only (Ampere and later): older GPUs emulate it, slower than float32
        return torch.cuda.is_bf16_supported(including_emulation=False)
    if device.type == "cpu":
        return cpu_has_native_bf16()
    return False


def resolve_channels_last(channels_last: bool | None, device: torch.device, use_amp: bool) -> bool:
    """``None`` (auto): channels_last on CUDA, and on the CPU together with bf16 (where oneDNN's bf16 kernels
    want NHWC; measured 1.2x over bf16 alone for resnet18 at 64 px). With float32 on the CPU it was 0-10% slower."""
    if channels_last is not None:
        return bool(channels_last)
    return device.type == "cuda" or (device.type == "cpu" and use_amp)


def build_datasets(cfg: Config):
    """``(train, test)`` base datasets (SevenScenes or Cambridge layout) with the preset's transforms.

    ``synthetic`` generates the scene under ``cfg.root`` (default ``rgsiam.data.default_root()``) when missing.
    """
    from . import data as D

    # the paper's recipe at the configured size (paper preset: paper_transforms, 256 then 224 crops)
    t_train, t_test = (D.small_transforms(cfg.image_size, t, resize=cfg.resize) for t in (True, False))
    if cfg.data == "synthetic":
        scene = D.SyntheticScene(kind=cfg.scene, size=cfg.scene_size, **cfg.scene_params)
        scene.ensure(cfg.root)
        return (scene.dataset("train", transform=t_train, cache=cfg.cache),
                scene.dataset("test", transform=t_test, cache=cfg.cache))
    if cfg.root is None:
        raise FileNotFoundError(f"--root is required for {cfg.data}: the folder that holds the scene folders "
                                "(see data/README.md)")
    cls = D.SevenScenes if cfg.data == "7scenes" else D.Cambridge
    return (cls(cfg.root, cfg.scene, "train", transform=t_train, cache=cfg.cache),
            cls(cfg.root, cfg.scene, "test", transform=t_test, cache=cfg.cache))


def build_model(cfg: Config) -> SiameseNet:
    return SiameseNet(backbone=cfg.backbone, pretrained=cfg.pretrained, weights_path=cfg.weights_path,
                      hidden=cfg.hidden, dropout=cfg.dropout)


def build_loss(cfg: Config) -> RGSiamLoss:
    return RGSiamLoss(terms=cfg.terms, metric=cfg.metric, alpha=cfg.alpha, margin=cfg.margin, s_x=cfg.s_x,
                      s_q=cfg.s_q)


def build_optimizer(cfg: Config, model: nn.Module, loss_fn: nn.Module) -> torch.optim.Adam:
    """Adam over the network and the learned weights s_x, s_q (paper, Setup: beta1 0.9, beta2 0.999).

    Weight decay (1e-5 in the paper) applies to the network only. s_x and s_q are log-variances, not weights:
    decay would pull them towards 0, i.e. towards weighting position and orientation equally, which is exactly
    the balance eq. final_loss is meant to learn (s_q starts at -3 because orientation errors are small).
    """
    groups = [
        {"params": [p for p in model.parameters() if p.requires_grad], "weight_decay": cfg.weight_decay,
         "name": "network"},
        {"params": list(loss_fn.parameters()), "weight_decay": 0.0, "name": "loss_weights"},
    ]
    # fused=True: one kernel over all parameters (CPU and CUDA); the same update as the per-tensor loop.
    dev = next(model.parameters()).device.type
    return torch.optim.Adam(groups, lr=cfg.lr, betas=tuple(cfg.betas), fused=dev in ("cpu", "cuda"))


# ----------------------------------------------------------------------------------------------------------
# One training step as a module, so that DistributedDataParallel also averages the gradients of s_x, s_q
# ----------------------------------------------------------------------------------------------------------


def _to_float(out):
    """Cast a (possibly bf16) model output to float32, keeping its NamedTuple type."""
    if isinstance(out, torch.Tensor):
        return out.float()
    if isinstance(out, (PoseOut, PairOut)):
        return type(out)(*(_to_float(v) for v in out))
    return out


class _DeferInterrupt:
    """Hold a first Ctrl-C (SIGINT) until the block ends, so that a training step (forward with its BatchNorm
    updates, backward, optimiser step, step counter, log entry) is never cut in half; it is raised as
    ``KeyboardInterrupt`` once the block completes. A second Ctrl-C interrupts at once (a hung collective must
    still be stoppable). A no-op outside the main thread, where Python cannot handle signals."""

    def __enter__(self):
        self.pending, self.old = False, None
        if threading.current_thread() is threading.main_thread():
            # getsignal gives None for a handler not set from Python: put Python's default back then
            self.old = signal.getsignal(signal.SIGINT) or signal.default_int_handler
            signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True

    def __exit__(self, exc_type, exc, tb):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        if self.pending and exc_type is None:
            raise KeyboardInterrupt
        return False


def has_unused_parameters(terms: tuple[str, ...]) -> bool:
    """Whether some parameters get no gradient with these loss ``terms`` (DDP must then look for them): the RPRU
    without R; the GPRU with R alone (neither G nor C uses the global poses; M acts on backbone features)."""
    return "R" not in terms or not {"G", "C"} & set(terms)


class TrainStep(nn.Module):
    """``forward(batch) -> (total, parts)``: the pair (and negative) through the model under autocast, then the
    loss in float32. Holds the model and the loss so one DDP wrapper covers both parameter sets."""

    def __init__(self, model: SiameseNet, loss_fn: RGSiamLoss, device_type: str = "cpu", amp: bool = False):
        super().__init__()
        self.model, self.loss_fn = model, loss_fn
        self.device_type, self.amp = device_type, amp

    def forward(self, batch: dict):
        with torch.autocast(self.device_type, dtype=torch.bfloat16, enabled=self.amp):
            out = self.model(batch["image"], batch["image_ref"], batch.get("image_neg"))
        return self.loss_fn(_to_float(out), batch)


# ----------------------------------------------------------------------------------------------------------
# Sampling: a seeded shuffle per epoch, split across ranks, able to skip what a resumed run has already seen
# ----------------------------------------------------------------------------------------------------------


class EpochSampler(torch.utils.data.Sampler):
    """Shuffled indices of one epoch for one rank (as ``DistributedSampler``: the permutation is seeded by
    ``(seed, epoch)``, padded to a multiple of ``world``, rank ``r`` takes every ``world``-th index from ``r``),
    without the first ``skip`` indices (used on resume)."""

    def __init__(self, n: int, seed: int, epoch: int, rank: int = 0, world: int = 1, skip: int = 0):
        self.n, self.seed, self.epoch, self.rank, self.world, self.skip = n, seed, epoch, rank, world, skip

    def _indices(self) -> list:
        g = torch.Generator().manual_seed(1_000_003 * self.seed + self.epoch)
        idx = torch.randperm(self.n, generator=g).tolist()
        per_rank = math.ceil(self.n / self.world)
        idx += idx[: per_rank * self.world - self.n]
        return idx[self.rank::self.world][self.skip:]

    def __iter__(self):
        return iter(self._indices())

    def __len__(self) -> int:
        return max(0, math.ceil(self.n / self.world) - self.skip)


def _to_device(batch: dict, device: torch.device, channels_last: bool) -> dict:
    out = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor):
            v = v.to(device, non_blocking=True)
            if channels_last and v.dim() == 4:
                v = v.contiguous(memory_format=torch.channels_last)
        out[k] = v
    return out


# ----------------------------------------------------------------------------------------------------------
# Checkpoints
# ----------------------------------------------------------------------------------------------------------


def _rng_raw() -> tuple:
    """The RNG states as the libraries return them (cheap enough to take after every training step)."""
    cuda = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []
    return torch.get_rng_state(), cuda, np.random.get_state(), random.getstate()


def _rng_state(raw: tuple | None = None) -> dict:
    """The RNG states (now, or ``raw`` from :func:`_rng_raw`) in plain types that ``weights_only`` loading accepts."""
    t, cuda, np_state, py = raw if raw is not None else _rng_raw()
    return {
        "torch": t,
        "cuda": list(cuda),
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), int(np_state[2]), int(np_state[3]),
                  float(np_state[4])],
        "python": [py[0], list(py[1]), py[2]],
    }


def _set_rng_state(s: dict) -> None:
    torch.set_rng_state(s["torch"])
    if s.get("cuda") and torch.cuda.is_available() and len(s["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(s["cuda"])
    n = s["numpy"]
    np.random.set_state((n[0], n[1].numpy().astype(np.uint32), n[2], n[3], n[4]))
    p = s["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))


def save_checkpoint(path, model: nn.Module, optimizer, loss_fn: nn.Module, cfg: Config, **state: Any) -> Path:
    """Write a checkpoint atomically: a temporary file in the same folder, then ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    obj = {
        "format": CHECKPOINT_FORMAT,
        "torch_version": str(torch.__version__),
        "config": cfg.to_dict(),
        "arch": {"backbone": cfg.backbone, "hidden": cfg.hidden, "feat_dim": int(getattr(model, "feat_dim", -1))},
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "loss_fn": loss_fn.state_dict(),
        "rng": _rng_state(),
        **state,  # may replace "rng" with a state captured earlier (fit's Ctrl-C path)
    }
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _read_checkpoint(path, map_location="cpu") -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()] or [type(e).__name__]
        first = next((ln for ln in lines if "Unsupported global" in ln), lines[0])
        raise CheckpointError(f"cannot load {path} as a plain-weights checkpoint (weights_only=True refuses "
                              f"anything that could run code): {first}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not an rgsiam checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return ckpt


def _check_compatible(ckpt_cfg: Config, cfg: Config, path) -> None:
    diff = ckpt_cfg.diff(cfg)
    if diff:
        what = "; ".join(f"{k}: checkpoint {a!r}, this run {b!r}" for k, (a, b) in diff.items())
        raise CheckpointError(f"refusing to use {path}: it comes from a different configuration ({what}). "
                              "Use a new output folder, or the checkpoint's settings.")


def load_checkpoint(path, map_location="cpu", expect: Config | None = None):
    """Load a checkpoint written by :func:`fit`: ``(model, cfg, state)``.

    The model is rebuilt from the stored config (backbone, hidden, dropout; never downloading weights) and put
    in eval mode on ``map_location``. ``state`` is the whole checkpoint dict (optimizer, loss_fn, epoch, step,
    history, rng, ...). With ``expect``, a checkpoint whose configuration differs outside RUNTIME_FIELDS (another
    architecture, preset, loss, ...) is refused with a :class:`CheckpointError` naming the mismatching fields.
    """
    ckpt = _read_checkpoint(path, map_location)
    cfg = Config.from_dict(ckpt["config"])
    if expect is not None:
        _check_compatible(cfg, expect, path)
    model = build_model(cfg.replace(pretrained=False, weights_path=None))
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit a SiameseNet({cfg.backbone}, hidden={cfg.hidden}): "
                              f"{str(e).splitlines()[0]}") from None
    model.to(map_location).eval()
    return model, cfg, ckpt


# ----------------------------------------------------------------------------------------------------------
# Distributed helpers
# ----------------------------------------------------------------------------------------------------------


def _dist_setup(device_name: str):
    """Join the process group when launched by torchrun (WORLD_SIZE > 1). Returns (rank, world, device, owned)."""
    import torch.distributed as dist

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, resolve_device(device_name), False
    device = resolve_device(device_name)
    owned = False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        owned = True
    if device.type == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        device = torch.device("cuda", local)
    return dist.get_rank(), dist.get_world_size(), device, owned


def _all_finite(total: torch.Tensor, world: int) -> bool:
    ok = torch.isfinite(total.detach()).to(torch.float32).reshape(1)
    if world > 1:
        import torch.distributed as dist

        dist.all_reduce(ok, op=dist.ReduceOp.MIN)
    return bool(ok.item() > 0)


def _broadcast(obj, world: int):
    if world <= 1:
        return obj
    import torch.distributed as dist

    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


# ----------------------------------------------------------------------------------------------------------
# fit
# ----------------------------------------------------------------------------------------------------------


def _summary(ev: dict) -> dict:
    """The JSON-friendly part of rgsiam.evaluate.evaluate's result."""
    return {k: v for k, v in ev.items() if not isinstance(v, (torch.Tensor, dict)) or k == "within"}


def fit(cfg: Config, out_dir=None, resume: bool = False, progress: bool = True) -> dict:
    """Train ``SiameseNet`` with ``RGSiamLoss`` as configured by ``cfg``; evaluate on the test split.

    Args:
        cfg: a :class:`rgsiam.config.Config` (e.g. ``Config.preset("tiny")``).
        out_dir: folder for config.json, history.json, metrics.json, last.pt, best.pt. ``None``: keep
            everything in memory (notebooks), write nothing.
        resume: continue from ``out_dir/last.pt`` if it exists (otherwise start fresh). The checkpoint's
            configuration must match ``cfg`` outside RUNTIME_FIELDS, else :class:`CheckpointError`.
        progress: show a tqdm.auto bar with the loss and its parts.

    Returns ``dict(model, history, metrics, out_dir, loss_fn, config)``: the trained model (eval mode, unwrapped),
    ``history = {"steps": [per logged step: step, epoch, lr, total, L_* parts, s_x, s_q, seconds],
    "evals": [per evaluation: step, epoch, median_pos, median_rot, mean_pos, mean_rot, ...]}``, ``metrics`` the
    final model's test-split summary (``rgsiam.evaluate.summarize`` plus ``train_seconds``, ``steps``).

    Raises :class:`NonFiniteLossError` when the loss becomes NaN/inf (before that step changes any weight; the
    last checkpoint on disk stays the last good one).
    """
    from . import evaluate as E

    if not isinstance(cfg, Config):
        raise TypeError(f"fit expects a rgsiam.config.Config, got {type(cfg).__name__}")
    if resume and out_dir is None:
        raise ValueError("resume=True needs out_dir (the folder holding last.pt)")
    rank, world, device, owned_pg = _dist_setup(cfg.device)
    main = rank == 0
    use_amp = resolve_amp(cfg.amp, device)
    cl = resolve_channels_last(cfg.channels_last, device, use_amp)
    out = Path(out_dir) if out_dir is not None else None
    last_path = out / "last.pt" if out is not None else None

    try:
        ckpt = None
        if resume and last_path.is_file():  # refuse a mismatching checkpoint before building anything
            ckpt = _read_checkpoint(last_path)
            _check_compatible(Config.from_dict(ckpt["config"]), cfg, last_path)
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        train_base, test_base = build_datasets(cfg)
        model = build_model(cfg)
        loss_fn = build_loss(cfg)
        from .data import PairDataset

        pairs = PairDataset(train_base, strategy=cfg.pairs, seed=cfg.seed, with_negative=loss_fn.needs_negative)
        if len(pairs) == 0:
            raise ValueError("the training split is empty")

        history: dict[str, list] = {"steps": [], "evals": []}
        epoch, step, epoch_step, best, train_seconds = 0, 0, 0, math.inf, 0.0
        if ckpt is not None:
            model.load_state_dict(ckpt["model"])
            loss_fn.load_state_dict(ckpt["loss_fn"])
            epoch, step, epoch_step = ckpt["epoch"], ckpt["step"], ckpt["epoch_step"]
            best, train_seconds = ckpt["best"], ckpt["train_seconds"]
            history = ckpt["history"]
        model.to(device)
        loss_fn.to(device)
        if cl:
            model.to(memory_format=torch.channels_last)
        optimizer = build_optimizer(cfg, model, loss_fn)
        if ckpt is not None:
            optimizer.load_state_dict(ckpt["optimizer"])
            _set_rng_state(ckpt["rng"])

        step_fn: nn.Module = TrainStep(model, loss_fn, device.type, use_amp)
        if world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            step_fn = DDP(step_fn, device_ids=[device.index] if device.type == "cuda" else None,
                          find_unused_parameters=has_unused_parameters(loss_fn.terms))

        if main and out is not None:
            out.mkdir(parents=True, exist_ok=True)
            cfg.to_json(out / "config.json")

        steps_per_epoch = math.ceil(math.ceil(len(pairs) / world) / cfg.batch_size)
        total_steps = steps_per_epoch * cfg.epochs
        if cfg.max_steps is not None:
            total_steps = min(total_steps, cfg.max_steps)
        bar = None
        if progress and main:
            from tqdm.auto import tqdm

            label = f"train {cfg.preset} {cfg.terms}" + (f" ({cfg.metric})" if "M" in loss_fn.terms else "")
            bar = tqdm(total=total_steps, initial=min(step, total_steps), desc=label,
                       unit="step", dynamic_ncols=True)

        def save(path, **extra):
            save_checkpoint(path, model, optimizer, loss_fn, cfg, epoch=epoch, step=step, epoch_step=epoch_step,
                            best=best, train_seconds=train_seconds, history=history, **extra)

        def write_history():
            atomic_write_text(out / "history.json", json.dumps(history, indent=1) + "\n")

        def run_eval() -> dict:
            nonlocal best
            summary = None
            if main and history["evals"] and history["evals"][-1]["step"] == step:  # resumed a finished run
                summary = {k: v for k, v in history["evals"][-1].items() if k not in ("step", "epoch")}
            elif main:
                # fork_rng: evaluating must not move the RNG streams of training (a resumed run replays them)
                with torch.random.fork_rng(devices=[]):
                    ev = E.evaluate(model, test_base, batch_size=max(64, cfg.batch_size), device=device,
                                    nan="inf")
                summary = _summary(ev)
                history["evals"].append({"step": step, "epoch": epoch, **summary})
                if out is not None and summary["median_pos"] < best:
                    best = summary["median_pos"]
                    save(out / "best.pt")
            return _broadcast(summary, world)

        def stop_reached() -> bool:
            return cfg.max_steps is not None and step >= cfg.max_steps

        metrics = None
        rng_after_step = _rng_raw() if out is not None else None  # the state at `step`, for Ctrl-C (below)
        model.train()
        t_start = time.perf_counter() - train_seconds
        try:
            while epoch < cfg.epochs and not stop_reached():
                pairs.set_epoch(epoch)
                sampler = EpochSampler(len(pairs), cfg.seed, epoch, rank, world, skip=epoch_step * cfg.batch_size)
                loader = torch.utils.data.DataLoader(
                    pairs, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.num_workers,
                    pin_memory=device.type == "cuda", persistent_workers=False,
                    generator=torch.Generator().manual_seed(1_000_003 * cfg.seed + epoch))
                for batch in loader:
                    with _DeferInterrupt():  # a Ctrl-C during the step takes effect when the step is complete
                        batch = _to_device(batch, device, cl)
                        total, parts = step_fn(batch)
                        if not _all_finite(total, world):
                            bad = {k: v for k, v in parts.items() if not math.isfinite(v)}
                            where = f" ({last_path} holds the last good state)" if last_path else ""
                            raise NonFiniteLossError(
                                f"loss is {parts.get('total')} at epoch {epoch}, step {step + 1} (non-finite parts: "
                                f"{', '.join(bad) or 'total'}); training stopped before this step changed any weight"
                                f"{where}. Try a lower lr (now {cfg.lr:g}) or --amp off.")
                        optimizer.zero_grad(set_to_none=True)
                        total.backward()
                        optimizer.step()
                        step += 1
                        epoch_step += 1
                        rng_after_step = _rng_raw() if out is not None else None  # Ctrl-C saves this
                        train_seconds = time.perf_counter() - t_start
                        if step % cfg.log_every == 0 and main:
                            history["steps"].append({"step": step, "epoch": epoch, "lr": cfg.lr, **parts,
                                                     "seconds": round(train_seconds, 3)})
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix({k: f"{parts[k]:.3g}" for k in ("total", "L_x", "L_q", "L_metric",
                                                                         "s_x", "s_q") if k in parts},
                                        refresh=False)
                    if stop_reached():
                        break
                if epoch_step >= steps_per_epoch:  # the epoch is complete
                    epoch, epoch_step = epoch + 1, 0
                    if cfg.eval_every and epoch % cfg.eval_every == 0 and epoch < cfg.epochs and not stop_reached():
                        run_eval()
                    if main and out is not None:
                        save(last_path)
                        write_history()
        except KeyboardInterrupt:
            # The last completed optimiser step is a consistent state: keep it, so --resume continues from here.
            # The interrupted step had already drawn random numbers (its batch's crops, dropout): save the RNG
            # state as it was right after the last completed step, so the resumed run draws them again.
            if main and out is not None:
                save(last_path, rng=_rng_state(rng_after_step))
                write_history()
            raise
        finally:
            if bar is not None:
                bar.close()

        train_seconds = time.perf_counter() - t_start
        metrics = dict(run_eval(), train_seconds=round(train_seconds, 2), steps=step, epochs=epoch)
        if main and out is not None:
            save(last_path)
            write_history()
            atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=1) + "\n")
        model.eval()
        return {"model": model, "history": history, "metrics": metrics, "out_dir": out, "loss_fn": loss_fn,
                "config": cfg}
    finally:
        if owned_pg:
            import torch.distributed as dist

            dist.destroy_process_group()
