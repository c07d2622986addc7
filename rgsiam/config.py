"""Every setting of a run in one dataclass, and the three presets (``docs/design.md``, Presets).

>>> cfg = preset("tiny", terms="G+C", epochs=2)      # or Config.preset("tiny", ...)
>>> cfg.backbone, cfg.image_size, cfg.lr
('compact', 32, 0.001)

A run directory holds ``config.json`` (``cfg.to_json(path)`` / ``Config.from_json(path)``) next to its
checkpoints and ``history.json``. This module is a leaf: it imports nothing else from rgsiam, so the names of
the valid choices (:data:`BACKBONES`, :data:`METRICS`, :data:`TERMS`) are defined here.

Presets
-------
``paper``  the paper's Setup (sec:experiment): ImageNet-initialised ResNet50, resize 256 then 224 crops, Adam
           (beta1 0.9, beta2 0.999), weight decay 1e-5, lr 1e-5, batch 32, s_x = 0, s_q = -3, alpha = 10, dropout
           0.2, "next" reference images and all four loss terms, at a constant lr (the Setup names no schedule).
           The paper trains "until converged"; 300 epochs is our cap, not the paper's number.
``cpu``    the same losses, optimiser, betas, weight decay, s_x/s_q, alpha, dropout and pairs on the synthetic
           "cpu" scene with the compact CNN on 64x64 crops of images resized to 72, started from the shipped family-pretrained
           backbone (``rgsiam.pretrain``, the course's stand-in for ImageNet), lr 1e-3 decayed to 0 by a cosine
           over 30 epochs, validated on training sequence 5 every 5 epochs.
``tiny``   the same again on the "tiny" scene, 32x32 crops of images resized to 36, cosine from lr 1e-3 over 4 epochs,
           validated on training sequence 2: the notebooks and tests call it, so ``fit`` takes seconds. It shows
           the mechanics, not accuracy.

Every preset holds out the dataset's default validation sequence (``val_sequences=None``,
:func:`rgsiam.data.default_validation`): ``best.pt`` and every choice of setting are made on it, the test split
is evaluated once, at the end. The cpu/tiny networks start from the shipped family-pretrained compact backbone
(``pretrained=True``), which the protocol's stage A chose over random weights on validation (the choices and
their numbers: ``results/protocol.md``, ``results/ablation.md``). The cosine schedule ends at lr 0, so the
final model moves little between its last evaluations (the curves: ``results/regime.md``). lr 1e-3
is stage A's choice outdoors; indoors it chose 2e-3, where the demo started (``rgsiam.demo.DEMO_CHOSEN``; the
demo's own study on validation later raised it to 4e-3, ``rgsiam.demo.DEMO_LEVERS``). Why not
the paper's 1e-5: Adam moves each weight by about one lr per step, so in a CPU run's few thousand steps 1e-5
barely moves a compact network (notebook 03, section 6); the paper fine-tunes an ImageNet ResNet50 until it
converges.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import typing
import warnings
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Optional  # Optional, not X | None: get_type_hints must read it on Python 3.9

__all__ = ["Config", "preset", "PRESETS", "RUNTIME_FIELDS", "IO_FIELDS", "BACKBONES", "METRICS", "TERMS", "parse_terms",
           "atomic_write_text", "check_output_file", "check_output_folder"]

DATA = ("synthetic", "7scenes", "cambridge")
SYNTHETIC_SCENES = ("indoor", "outdoor")
SCENE_SIZES = ("tiny", "cpu")
BACKBONES = ("resnet50", "resnet34", "resnet18", "compact")
METRICS = ("md", "siamese", "triplet")
TERMS = ("G", "C", "R", "M")  # GlobalLoss, RelLoss, RelRLoss, metric loss (MDLoss or a baseline)
PAIRS = ("next", "random")
AMP = ("auto", "bf16", "off")
SCHEDULES = ("constant", "cosine")
COMPACT_BLOCKS = 4  # Conv-BatchNorm-ReLU blocks of rgsiam.model.CompactCNN

# Fields that may differ between a checkpoint and the config that resumes it: how long to train, how often to
# log, where the data lives and how it is loaded, on which device. Everything else (architecture, losses,
# optimiser, data and pairing) must match, or resuming is refused with the names of the mismatching fields.
RUNTIME_FIELDS = frozenset({
    "epochs", "max_steps", "eval_every", "log_every", "num_workers", "cache", "device", "amp", "channels_last",
    "root", "weights_path", "pretrained",
})

# Fields that change where a run reads and writes, how often it logs and how it loads, never what it trains:
# a recorded run whose settings differ only in these is the same run (``rgsiam.ablate`` reuses it).
IO_FIELDS = frozenset({"log_every", "num_workers", "cache", "device", "root"})


def parse_terms(terms: str) -> tuple[str, ...]:
    """``"G+C+R+M"`` -> ``("G", "C", "R", "M")`` in canonical order; raise ``ValueError`` on anything else."""
    if not isinstance(terms, str) or not terms.strip():
        raise ValueError(f"terms must be a string such as 'G+C+R+M', got {terms!r}")
    parts = [p.strip().upper() for p in terms.split("+")]
    bad = [p for p in parts if p not in TERMS]
    if bad or len(set(parts)) != len(parts):
        raise ValueError(f"terms {terms!r}: each of {'/'.join(TERMS)} at most once, joined with '+'")
    if not set(parts) & {"G", "C", "R"}:
        raise ValueError(f"terms {terms!r} has no pose term: include at least one of G, C, R")
    return tuple(t for t in TERMS if t in parts)


@dataclass
class Config:
    """One training run, in six groups of fields (below; ``docs/design.md``, Presets and Schedule, gives the
    presets' values and why), and ``preset``: the name
    of the preset it was built from ("custom" when built field by field; a checkpoint's config is refused for a
    resume under another preset).

    Data: ``data`` ("synthetic" | "7scenes" | "cambridge"), ``root`` (dataset folder; synthetic: where scenes
    are rendered, default ``rgsiam.data.default_root()``), ``scene`` ("indoor" | "outdoor" for synthetic, a
    scene name such as "chess" otherwise), ``scene_size`` ("tiny" | "cpu"), ``scene_params`` (overrides of the
    synthetic scene, e.g. ``{"frames": 200}``), ``image_size`` (square crop side), ``resize`` (shorter side
    before cropping), ``jitter`` (photometric augmentation of training crops, 0 = none:
    ``rgsiam.data.small_transforms``), ``pairs`` (reference selection "next" | "random"), ``val_sequences`` (training sequences
    held out for validation: ``None`` = the dataset's default, none when the scene has a single training
    sequence; ``()`` = no validation; e.g. ``(5,)``), ``cache`` (keep decoded images in memory; with
    ``num_workers`` > 0 each epoch's loader processes start empty, since they are not kept between epochs so that
    every epoch seeds its own, and the cache then pays only within an epoch), ``num_workers``.
    Model: ``backbone`` (one of :data:`BACKBONES`), ``pretrained``, ``weights_path`` (a local torchvision state
    dict, loaded whatever ``pretrained`` says: it replaces the ImageNet or shipped weights; the CLI refuses
    ``--no-pretrained`` beside ``--weights``), ``freeze_blocks`` (the first k of the compact CNN's 4 blocks
    frozen: weights and BatchNorm statistics, ``rgsiam.features.FrozenStem``), ``stem_crops`` (with ``freeze_blocks`` > 0: the frozen
    blocks' output is computed once for this many fixed random crops per training image and training draws
    among them, ``rgsiam.features.CropFeatureCache``; 0 = a fresh random crop through the frozen blocks every
    step), ``pool`` (the compact CNN's pooling grid side, 1 = global average pooling:
    ``rgsiam.model.CompactCNN``), ``hidden`` (GPRU/RPRU width), ``dropout``.
    Loss (eq. final_loss): ``terms`` ("G", "G+C", ..., "G+C+R+M"), ``metric`` (one of :data:`METRICS`),
    ``alpha`` (MDLoss), ``margin`` (Siamese/triplet), ``s_x``, ``s_q`` (initial learned weights).
    Optimiser (Adam): ``lr``, ``weight_decay`` (network weights only), ``betas``, ``batch_size`` (pairs/step).
    Schedule: ``schedule`` ("constant" lr, or "cosine": lr decays from ``lr`` to 0 over ``epochs`` epochs, per
    optimiser step), ``epochs``, ``max_steps`` (optional cap; it cuts a cosine run short without compressing
    its schedule), ``eval_every`` (epochs between validation evaluations; 0 = at the end only), ``log_every``
    (steps between history entries), ``seed``.
    Runtime: ``device`` ("auto" = CUDA, then MPS, then CPU), ``amp`` ("auto" | "bf16" | "off"),
    ``channels_last`` (None = auto), chosen by ``rgsiam.runtime``.

    Values are checked against the field types and ranges on construction (one ``ValueError`` line); whole
    floats become ints, ints become floats, ``betas`` a tuple, ``terms`` the canonical spelling.
    """

    preset: str = "custom"
    # data
    data: str = "synthetic"
    root: Optional[str] = None
    scene: str = "indoor"
    scene_size: str = "tiny"
    scene_params: dict = dataclasses.field(default_factory=dict)
    image_size: int = 32
    resize: int = 36
    jitter: float = 0.0
    pairs: str = "next"
    val_sequences: Optional[tuple[int, ...]] = None
    cache: bool = True
    num_workers: int = 0
    # model
    backbone: str = "compact"
    pretrained: bool = False
    weights_path: Optional[str] = None
    freeze_blocks: int = 0
    stem_crops: int = 0
    pool: int = 1
    hidden: int = 1024
    dropout: float = 0.2
    # loss
    terms: str = "G+C+R+M"
    metric: str = "md"
    alpha: float = 10.0
    margin: float = 1e-3
    s_x: float = 0.0
    s_q: float = -3.0
    # optimiser
    lr: float = 1e-3
    weight_decay: float = 1e-5
    betas: tuple[float, float] = (0.9, 0.999)
    batch_size: int = 16
    # schedule
    schedule: str = "constant"
    epochs: int = 10
    max_steps: Optional[int] = None
    eval_every: int = 0
    log_every: int = 1
    seed: int = 0
    # runtime
    device: str = "auto"
    amp: str = "auto"
    channels_last: Optional[bool] = None

    def __post_init__(self):
        if self.scene_params is None:
            self.scene_params = {}
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            setattr(self, f.name, _coerce(f.name, hints[f.name], getattr(self, f.name)))
        self.scene_params = dict(self.scene_params)
        self.validate()

    # -- construction -------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict) -> Config:
        """The Config of ``d`` (e.g. :meth:`to_dict`'s or a checkpoint's), checked; unknown keys raise. A stored
        real-data config with ``scene_params`` (which it never used; new configs refuse it) loads without them,
        with a warning, so that its checkpoint can still be evaluated and resumed."""
        _check_keys(d, "Config.from_dict")
        if d.get("data", "synthetic") != "synthetic" and d.get("scene_params"):
            warnings.warn(f"ignoring scene_params={d['scene_params']} of a {d['data']} config: it never applied "
                          "to a dataset read from disk", stacklevel=2)
            d = {**d, "scene_params": {}}
        return cls(**d)

    def to_dict(self) -> dict:
        """Plain JSON types only (a checkpoint stores this and loads with ``weights_only=True``)."""
        d = asdict(self)
        d["betas"] = list(self.betas)
        if self.val_sequences is not None:
            d["val_sequences"] = list(self.val_sequences)
        return d

    def replace(self, **changes: Any) -> Config:
        """A copy with ``changes`` applied and checked again; unknown fields raise."""
        _check_keys(changes, "Config.replace")
        return dataclasses.replace(self, **changes)

    def to_json(self, path) -> Path:
        """Write ``config.json`` atomically (temporary file in the same folder, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def from_json(cls, path) -> Config:
        """The Config of a ``config.json`` (:meth:`to_json`); ``FileNotFoundError`` or ``ValueError`` naming it."""
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"no config file at {path}") from None
        except json.JSONDecodeError as e:
            raise ValueError(f"{path} is not valid JSON: {e}") from None
        return cls.from_dict(d)

    def diff(self, other: Config, ignore=RUNTIME_FIELDS) -> dict[str, tuple]:
        """Fields (outside ``ignore``) whose values differ: ``{name: (self_value, other_value)}``."""
        a, b = self.to_dict(), other.to_dict()
        return {k: (a[k], b[k]) for k in a if k not in ignore and a[k] != b[k]}

    # -- checks -------------------------------------------------------------------------------------------
    def validate(self) -> None:
        """``ValueError`` for a choice outside its list or a number outside its range; canonical ``terms``."""
        for name, allowed in (("data", DATA), ("backbone", BACKBONES), ("metric", METRICS), ("pairs", PAIRS),
                              ("amp", AMP), ("scene_size", SCENE_SIZES), ("schedule", SCHEDULES)):
            _one_of(name, getattr(self, name), allowed)
        if self.data == "synthetic":
            _one_of("scene", self.scene, SYNTHETIC_SCENES)
        elif self.scene_params:  # it would be ignored: a real dataset is read, not rendered
            raise ValueError(f"scene_params shapes a rendered synthetic scene; data={self.data!r} reads a dataset "
                             f"from disk (got scene_params={self.scene_params})")
        for name in ("image_size", "resize", "batch_size", "epochs", "hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)!r}")
        if self.image_size < 32:
            raise ValueError(f"image_size must be >= 32 (the backbones downsample 32x); got {self.image_size}")
        if self.resize < self.image_size:
            raise ValueError(f"resize ({self.resize}) must be >= image_size ({self.image_size})")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1 or None; got {self.max_steps}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError(f"lr must be > 0 and weight_decay >= 0; got lr={self.lr}, weight_decay={self.weight_decay}")
        if not all(0 <= b < 1 for b in self.betas):
            raise ValueError(f"betas must be two numbers in [0, 1); got {self.betas}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must be in [0, 1); got {self.dropout}")
        if self.eval_every < 0 or self.log_every < 1 or self.num_workers < 0:
            raise ValueError(f"eval_every and num_workers must be >= 0, log_every >= 1; got eval_every="
                             f"{self.eval_every}, num_workers={self.num_workers}, log_every={self.log_every}")
        if not 0 <= self.freeze_blocks <= COMPACT_BLOCKS:
            raise ValueError(f"freeze_blocks must be in 0..{COMPACT_BLOCKS}; got {self.freeze_blocks}")
        if self.pool < 1 or (self.pool > 1 and self.backbone != "compact"):
            raise ValueError(f"pool must be >= 1, and > 1 only with backbone='compact'; got pool={self.pool} "
                             f"with {self.backbone!r}")
        if self.pool > self.image_size // 16:  # the compact CNN's last map is about image_size / 16 a side
            raise ValueError(f"pool={self.pool} is larger than the compact CNN's last feature map at image_size "
                             f"{self.image_size} (at most {self.image_size // 16}): its cells would repeat pixels")
        if not 0 <= self.jitter < 1:
            raise ValueError(f"jitter must be in [0, 1); got {self.jitter}")
        if self.freeze_blocks and self.backbone != "compact":
            raise ValueError(f"freeze_blocks needs backbone='compact' (got {self.backbone!r})")
        if self.stem_crops < 0:
            raise ValueError(f"stem_crops must be >= 0 (0: no cache); got {self.stem_crops}")
        if self.stem_crops and not self.freeze_blocks:
            raise ValueError(f"stem_crops caches the frozen blocks' output: it needs freeze_blocks >= 1; got "
                             f"stem_crops={self.stem_crops} with freeze_blocks=0")
        if self.stem_crops and self.jitter:
            raise ValueError(f"stem_crops would cache one jitter draw per crop for the whole run; use "
                             f"jitter=0 with it (got jitter={self.jitter})")
        if self.alpha < 0 or self.margin < 0:
            raise ValueError(f"alpha and margin must be >= 0; got alpha={self.alpha}, margin={self.margin}")
        if not 0 <= self.seed < 2**32:  # numpy's seeds (rgsiam.rng.seed_everything)
            raise ValueError(f"seed must be in 0..2**32 - 1; got {self.seed}")
        self.terms = "+".join(parse_terms(self.terms))

    def __str__(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.to_dict().items())


def _one_of(name: str, value, allowed) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}; got {value!r}")


def _coerce(name: str, hint, value):
    """``value`` as the field type ``hint`` wants it (int, float, str, bool, dict, tuple of two floats, or one of
    those or None); ``ValueError`` naming the field otherwise (e.g. ``lr="abc"``, ``epochs=2.5``)."""
    args = typing.get_args(hint)
    if type(None) in args:  # X | None
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    base = typing.get_origin(hint) or hint
    number = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if base is int and number and math.isfinite(value) and value == int(value):
        return int(value)
    if base is float and number and math.isfinite(value):
        return float(value)
    if typing.get_args(hint)[1:] == (Ellipsis,):  # tuple[int, ...]: sorted, without repeats
        if isinstance(value, (tuple, list)) and all(isinstance(v, numbers.Integral) and not isinstance(v, bool)
                                                    for v in value):
            return tuple(sorted(set(int(v) for v in value)))
        raise ValueError(f"{name} must be a list of sequence numbers such as [5], [] or None; got {value!r}")
    if base is tuple and isinstance(value, (tuple, list)) and len(value) == 2 and all(
            isinstance(v, numbers.Real) and not isinstance(v, bool) for v in value):
        return tuple(float(v) for v in value)
    if base in (str, bool, dict) and isinstance(value, base):
        return value
    want = {int: "a whole number", float: "a finite number", str: "a string", bool: "true or false",
            dict: "a dict", tuple: "two numbers, e.g. [0.9, 0.999]"}[base]
    if len(args) == 2 and type(None) in args:
        want += " or None"
    raise ValueError(f"{name} must be {want}; got {value!r} ({type(value).__name__})")


def _check_keys(d: dict, where: str) -> None:
    known = {f.name for f in fields(Config)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{where}: unknown config field(s) {', '.join(unknown)}")


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``. The file gets
    the mode a plain ``open(path, "w")`` gives it: an existing file's own, else 0o666 less the umask (the
    kernel applies it at creation; ``mkstemp`` would make the file private to its owner)."""
    path = Path(path)
    mode = path.stat().st_mode & 0o777 if path.is_file() else None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def check_output_folder(path, option: str, shown=None) -> Path:
    """``path`` as a folder a command may create or write into: refused in one line naming ``option`` when it,
    or a folder above it, is a file (``shown``: the path to name in the message, default ``path``)."""
    path = Path(path)
    blocking = next((d for d in (path, *path.parents) if d.exists() and not d.is_dir()), None)
    if blocking is not None:
        raise NotADirectoryError(f"{option} {shown or path}: {blocking} is a file, not a folder")
    return path


def check_output_file(path, option: str, suffix: str | None = None) -> Path:
    """``path`` as a file a command may write later, checked before its long work: its folder is created; a
    folder, a file in the way of its folder, or a place this user cannot write is refused in one line naming
    ``option`` (e.g. ``"--out"``), and so is a name not ending in ``suffix`` when one is given (a report
    written over ``last.pt`` by a slip of the keyboard would destroy the run's checkpoint)."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{option} {path} is a folder; give a file name in it")
    if suffix is not None and path.suffix.lower() != suffix:
        raise ValueError(f"{option} {path}: the file it writes must end in {suffix}")
    check_output_folder(path.parent, option, shown=path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not os.access(path.parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise PermissionError(f"{option} {path}: cannot write there")
    return path


# Every preset spells out the settings the paper's Setup fixes, so each can be read on its own.
_PAPER_OPT = dict(weight_decay=1e-5, betas=(0.9, 0.999), s_x=0.0, s_q=-3.0, alpha=10.0, margin=1e-3,
                  dropout=0.2, hidden=1024, pairs="next", terms="G+C+R+M", metric="md")
PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(_PAPER_OPT, data="7scenes", scene="chess", backbone="resnet50", pretrained=True, val_sequences=None,
                  image_size=224, resize=256, lr=1e-5, schedule="constant", batch_size=32, epochs=300, eval_every=10,
                  log_every=20,
                  num_workers=4, cache=False, scene_size="cpu"),
    "cpu": dict(_PAPER_OPT, data="synthetic", scene="indoor", scene_size="cpu", backbone="compact",
                pretrained=True, image_size=64, resize=72, lr=1e-3, schedule="cosine", batch_size=32, epochs=30,
                eval_every=5, log_every=5, num_workers=0, cache=True, val_sequences=None),
    "tiny": dict(_PAPER_OPT, data="synthetic", scene="indoor", scene_size="tiny", backbone="compact",
                 pretrained=True, image_size=32, resize=36, lr=1e-3, schedule="cosine", batch_size=16, epochs=4,
                 eval_every=2, log_every=1, num_workers=0, cache=True, val_sequences=None),
}


def preset(name: str, **overrides: Any) -> Config:
    """The preset ``name`` ("paper" | "cpu" | "tiny") with ``overrides`` applied (unknown keys raise)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    _check_keys(overrides, f"Config.preset({name!r})")
    values = dict(PRESETS[name], preset=name)
    values.update(overrides)
    return Config(**values)


# ``Config.preset(name, ...)`` builds a preset, ``cfg.preset`` is a run's preset name. The class attribute is set
# after the dataclass is made, so the field keeps its default "custom" and an instance's own value wins.
Config.preset = staticmethod(preset)
