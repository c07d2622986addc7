"""Every setting of a run in one dataclass, and the three presets of DESIGN.md.

>>> cfg = Config.preset("tiny", terms="G+C", epochs=2)
>>> cfg.backbone, cfg.image_size, cfg.lr
('compact', 32, 0.001)

A run directory holds ``config.json`` (``cfg.to_json(path)`` / ``Config.from_json(path)``) next to its
checkpoints and ``history.json``.

Presets
-------
``paper``  the paper's Setup (sec:experiment): ImageNet-initialised ResNet50, resize 256 then 224 crops, Adam
           (beta1 0.9, beta2 0.999), weight decay 1e-5, lr 1e-5, batch 32, s_x = 0, s_q = -3, alpha = 10, dropout
           0.2, "next" reference images and all four loss terms. The paper trains "until converged"; 300 epochs is
           our cap (PoseNet-style runs on 7-Scenes converge in a few hundred epochs), not the paper's number.
``cpu``    the same losses, optimiser, betas, weight decay, s_x/s_q, alpha, dropout and pairs on the synthetic
           "cpu" scene with the compact CNN trained from scratch at 64x64 (crops of 72), lr 1e-3, 8 epochs:
           minutes on a 2-core laptop CPU.
``tiny``   the same again with the compact CNN on the "tiny" scene at 32x32 (crops of 36), lr 1e-3, 4 epochs:
           the notebooks and tests call it, so ``fit`` takes seconds. It shows the mechanics, not accuracy.

Why the cpu/tiny learning rate and length differ from the paper. The paper's lr of 1e-5 suits fine-tuning an
ImageNet-initialised ResNet50 for hundreds of epochs; our cpu/tiny networks start from random weights (nothing
is downloaded) and get a few hundred steps. Measured with ``benchmarks/lr_sweep.py`` (full loss, seed 0,
synthetic indoor scene, median test errors; a 2-core Xeon shared with other jobs, so seconds are inflated 2-5x;
the raw tables are in ``benchmarks/lr_sweep.md``):

=========================  =======  =============  =============  =============  =============  =============
run                        steps    lr 1e-5        lr 1e-4        lr 3e-4        lr 1e-3        lr 3e-3
=========================  =======  =============  =============  =============  =============  =============
tiny, 4 epochs             20       2.75 m, 149°   2.39 m, 96°    1.16 m, 52°    0.83 m, 30°    2.54 m, 32°
tiny, 8 epochs             40       2.53 m, 135°   0.87 m, 39°    0.82 m, 31°    2.14 m, 41°    2.15 m, 38°
tiny, 16 epochs            80       2.25 m, 93°    1.76 m, 39°    1.84 m, 32°    1.14 m, 26°    0.89 m, 27°
cpu compact 64 px, 4 ep.   252      --             --             0.82 m, 37°    0.82 m, 36°    0.84 m, 46°
cpu resnet18 64 px, 4 ep.  252      --             --             0.91 m, 39°    --             --
=========================  =======  =============  =============  =============  =============  =============

(tiny: 80 training frames; always answering the mean training pose scores 0.67 m, 41° there. cpu rows: the
first version of the cpu scene, mean-pose 0.81 m, 88°.) Read: lr 1e-5 barely moves a randomly initialised
network in these budgets; 1e-3 is the best or tied for both presets at the default length; 3e-3 starts to be
unstable. Position is the slow part (L2-norm loss: constant gradient size, and s_q = -3 weights orientation
20x at the start), so short runs learn orientation first. ResNet18 was no better than the compact CNN after
the same 252 steps and took 8-20x longer, so ``cpu`` uses the compact CNN (its 1024-wide heads are then larger
than its backbone: see results/bench.md for what that costs per step). Lengths: ``tiny`` = 4 epochs (20 steps,
about 2 s on an idle 2-core CPU; doubling did not help reliably with 80 frames); ``cpu`` = 8 epochs (504 steps
on the indoor scene), the most that keeps ``python -m rgsiam ablate --preset cpu --seeds 3`` (54 runs) within
about 90 minutes on 2 cores.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
import tempfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

__all__ = ["Config", "PRESETS", "RUNTIME_FIELDS", "LR_SWEEP"]

DATA = ("synthetic", "7scenes", "cambridge")
SYNTHETIC_SCENES = ("indoor", "outdoor")
SCENE_SIZES = ("tiny", "cpu")
BACKBONES = ("resnet50", "resnet34", "resnet18", "compact")
METRICS = ("md", "siamese", "triplet")
PAIRS = ("next", "random")
AMP = ("auto", "bf16", "off")

# Fields that may differ between a checkpoint and the config that resumes it: how long to train, how often to
# log, where the data lives and how it is loaded, on which device. Everything else (architecture, losses,
# optimiser, data and pairing) must match, or resuming is refused with the names of the mismatching fields.
RUNTIME_FIELDS = frozenset({
    "epochs", "max_steps", "eval_every", "log_every", "num_workers", "cache", "device", "amp", "channels_last",
    "root", "weights_path", "pretrained",
})

# The sweep of the docstring: preset -> (epochs, lr) -> (median m, median deg). tiny: tiny indoor scene;
# cpu: compact CNN, 64 px, first version of the cpu indoor scene.
LR_SWEEP: dict[str, dict[tuple[int, float], tuple[float, float]]] = {
    "tiny": {(4, 1e-5): (2.748, 148.6), (4, 1e-4): (2.385, 96.4), (4, 3e-4): (1.155, 51.8), (4, 1e-3): (0.825, 30.5),
             (4, 3e-3): (2.543, 31.5), (8, 1e-5): (2.529, 135.3), (8, 1e-4): (0.871, 39.3), (8, 3e-4): (0.824, 31.3),
             (8, 1e-3): (2.135, 40.7), (8, 3e-3): (2.152, 38.0), (16, 1e-5): (2.249, 93.5), (16, 1e-4): (1.761, 39.0),
             (16, 3e-4): (1.841, 32.4), (16, 1e-3): (1.144, 26.3), (16, 3e-3): (0.892, 27.0)},
    "cpu": {(4, 3e-4): (0.824, 36.7), (4, 1e-3): (0.825, 36.4), (4, 3e-3): (0.835, 45.9)},
}


@dataclass
class Config:
    """One training run. Field groups: data, model, loss, optimiser, schedule, runtime.

    Data
      ``data``: "synthetic" | "7scenes" | "cambridge"; ``root``: dataset folder (synthetic: where scenes are
      generated, default ``rgsiam.data.default_root()``); ``scene``: "indoor" | "outdoor" for synthetic, a scene
      name ("chess", "KingsCollege", ...) otherwise; ``scene_size``: synthetic scene size "tiny" | "cpu";
      ``scene_params``: overrides of the synthetic scene's parameters (e.g. ``{"frames": 200}``, see
      rgsiam.data.synthetic.PRESETS);
      ``image_size``: square crop side fed to the network; ``resize``: shorter side before cropping;
      ``pairs``: reference selection (sec. Reference Image Analysis) "next" | "random"; ``cache``: keep decoded
      images in memory; ``num_workers``: DataLoader processes.
    Model
      ``backbone`` ("resnet50" | "resnet34" | "resnet18" | "compact"), ``pretrained`` (ImageNet weights when
      available), ``weights_path`` (a local torchvision state dict), ``hidden`` (GPRU/RPRU width, 1024 in the
      paper), ``dropout`` (0.2 in the paper).
    Loss (eq. final_loss)
      ``terms`` ("G", "G+C", "G+C+R", "G+M", "G+R", "G+C+R+M"), ``metric`` ("md" | "siamese" | "triplet"),
      ``alpha`` (MDLoss, 10), ``margin`` (Siamese/triplet, 1e-3), ``s_x``, ``s_q`` (initial learned weights).
    Optimiser (Adam)
      ``lr``, ``weight_decay`` (network weights only; never s_x, s_q), ``betas``, ``batch_size`` (pairs per step).
    Schedule
      ``epochs``, ``max_steps`` (optional cap on optimiser steps), ``eval_every`` (epochs between test-split
      evaluations; 0 = only at the end), ``log_every`` (steps between history entries), ``seed``.
    Runtime
      ``device`` ("auto" = CUDA, then MPS, then CPU), ``amp`` ("auto" | "bf16" | "off"), ``channels_last``
      (None = auto: on with CUDA, and on the CPU together with bf16). See rgsiam.train.resolve_amp for what
      "auto" picks and the measurements behind it.
    """

    preset: str = "custom"
    # data
    data: str = "synthetic"
    root: str | None = None
    scene: str = "indoor"
    scene_size: str = "tiny"
    scene_params: dict = dataclasses.field(default_factory=dict)
    image_size: int = 32
    resize: int = 36
    pairs: str = "next"
    cache: bool = True
    num_workers: int = 0
    # model
    backbone: str = "compact"
    pretrained: bool = False
    weights_path: str | None = None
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
    betas: tuple = (0.9, 0.999)
    batch_size: int = 16
    # schedule
    epochs: int = 10
    max_steps: int | None = None
    eval_every: int = 0
    log_every: int = 1
    seed: int = 0
    # runtime
    device: str = "auto"
    amp: str = "auto"
    channels_last: bool | None = None

    def __post_init__(self):
        if not isinstance(self.preset, str):  # the classmethod Config.preset shadows the field's default
            self.preset = "custom"
        self._check_types()
        self.scene_params = dict(self.scene_params or {})
        self.validate()

    _INTS = ("image_size", "resize", "num_workers", "hidden", "batch_size", "epochs", "max_steps", "eval_every",
             "log_every", "seed")
    _FLOATS = ("dropout", "alpha", "margin", "s_x", "s_q", "lr", "weight_decay")
    _STRS = ("data", "scene", "scene_size", "pairs", "backbone", "terms", "metric", "device", "amp")

    def _check_types(self) -> None:
        """``ValueError`` for a value of the wrong kind (e.g. ``lr="abc"`` or ``epochs=2.5`` from a JSON file or
        ``--set``); whole floats become ints, ints become floats, ``betas`` a tuple of two floats."""
        def bad(name, want):
            v = getattr(self, name)
            return ValueError(f"{name} must be {want}; got {v!r} ({type(v).__name__})")

        for name in self._INTS:
            v = getattr(self, name)
            if v is None and name == "max_steps":
                continue
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or v != int(v):
                raise bad(name, "a whole number" + (" or None" if name == "max_steps" else ""))
            setattr(self, name, int(v))
        for name in self._FLOATS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise bad(name, "a finite number")
            setattr(self, name, float(v))
        for name in self._STRS:
            if not isinstance(getattr(self, name), str):
                raise bad(name, "a string")
        for name in ("root", "weights_path"):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), str):
                raise bad(name, "a path string or None")
        for name in ("cache", "pretrained"):
            if not isinstance(getattr(self, name), bool):
                raise bad(name, "true or false")
        if self.channels_last is not None and not isinstance(self.channels_last, bool):
            raise bad("channels_last", "true, false or None")
        if not isinstance(self.scene_params, (dict, type(None))):
            raise bad("scene_params", "a dict")
        b = self.betas
        if (not isinstance(b, (tuple, list)) or len(b) != 2
                or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in b)):
            raise bad("betas", "two numbers, e.g. [0.9, 0.999]")
        self.betas = tuple(float(x) for x in b)

    # -- construction -------------------------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str, **overrides: Any) -> Config:  # noqa: F811 (the field keeps its name)
        """The preset ``name`` ("paper" | "cpu" | "tiny") with ``overrides`` applied (unknown keys raise)."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
        _check_keys(overrides, f"Config.preset({name!r})")
        values = dict(PRESETS[name], preset=name)
        values.update(overrides)
        return cls(**values)

    @classmethod
    def from_dict(cls, d: dict) -> Config:
        _check_keys(d, "Config.from_dict")
        return cls(**d)

    def to_dict(self) -> dict:
        """Plain JSON types only (a checkpoint stores this and loads with ``weights_only=True``)."""
        d = asdict(self)
        d["betas"] = list(self.betas)
        return d

    def replace(self, **changes: Any) -> Config:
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
        def one_of(name, allowed):
            v = getattr(self, name)
            if v not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}; got {v!r}")

        one_of("data", DATA)
        one_of("backbone", BACKBONES)
        one_of("metric", METRICS)
        one_of("pairs", PAIRS)
        one_of("amp", AMP)
        one_of("scene_size", SCENE_SIZES)
        if self.data == "synthetic":
            one_of("scene", SYNTHETIC_SCENES)
        for name in ("image_size", "resize", "batch_size", "epochs", "hidden"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)!r}")
        if self.image_size < 32:
            raise ValueError(f"image_size must be >= 32 (the backbones downsample 32x); got {self.image_size}")
        if self.resize < self.image_size:
            raise ValueError(f"resize ({self.resize}) must be >= image_size ({self.image_size})")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1 or None; got {self.max_steps}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError(f"lr must be > 0 and weight_decay >= 0; got lr={self.lr}, weight_decay={self.weight_decay}")
        if len(self.betas) != 2 or not all(0 <= b < 1 for b in self.betas):
            raise ValueError(f"betas must be two numbers in [0, 1); got {self.betas}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must be in [0, 1); got {self.dropout}")
        if self.eval_every < 0 or self.log_every < 1 or self.num_workers < 0:
            raise ValueError("eval_every and num_workers must be >= 0, log_every >= 1")
        if self.alpha < 0 or self.margin < 0:
            raise ValueError(f"alpha and margin must be >= 0; got alpha={self.alpha}, margin={self.margin}")
        from .losses import parse_terms  # one definition of what a valid term list is

        self.terms = "+".join(parse_terms(self.terms))

    def __str__(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.to_dict().items())


def _check_keys(d: dict, where: str) -> None:
    known = {f.name for f in fields(Config)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{where}: unknown config field(s) {', '.join(unknown)}")


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# The three presets of DESIGN.md. Only the differences from the dataclass defaults matter to a reader, but every
# preset spells out the settings the paper's Setup fixes, so each can be read on its own.
_PAPER_OPT = dict(weight_decay=1e-5, betas=(0.9, 0.999), s_x=0.0, s_q=-3.0, alpha=10.0, margin=1e-3,
                  dropout=0.2, hidden=1024, pairs="next", terms="G+C+R+M", metric="md")
PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(_PAPER_OPT, data="7scenes", scene="chess", backbone="resnet50", pretrained=True,
                  image_size=224, resize=256, lr=1e-5, batch_size=32, epochs=300, eval_every=10, log_every=20,
                  num_workers=4, cache=False, scene_size="cpu"),
    "cpu": dict(_PAPER_OPT, data="synthetic", scene="indoor", scene_size="cpu", backbone="compact",
                pretrained=False, image_size=64, resize=72, lr=1e-3, batch_size=32, epochs=8, eval_every=4,
                log_every=5, num_workers=0, cache=True),
    "tiny": dict(_PAPER_OPT, data="synthetic", scene="indoor", scene_size="tiny", backbone="compact",
                 pretrained=False, image_size=32, resize=36, lr=1e-3, batch_size=16, epochs=4, eval_every=2,
                 log_every=1, num_workers=0, cache=True),
}
