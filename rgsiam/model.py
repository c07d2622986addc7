"""The relative geometry-aware Siamese network (paper section "Network Architecture", fig. ``fig:NetworkStructure``).

Read top-down, as in the paper:

1. **Backbone** (the "modified ResNet50"): a torchvision ResNet without its classifier; average pooling gives a
   feature vector ``f`` of 2048 (ResNet50) or 512 (ResNet18/34) numbers. A compact CNN stands in for quick CPU
   runs. The twin streams *are one module*: weights are shared by construction, and a pair goes through the
   backbone as one concatenated batch (one call).
2. **GPRU**, the global pose regression unit: ``FC(D, 1024) -> ReLU -> Dropout(0.2)``, then ``FC(1024, 3)``
   for the position and ``FC(1024, 4)`` for the (unnormalised) quaternion. It runs on each stream (one call on
   the features of all streams together).
3. **RPRU**, the relative pose regression unit: the same structure on the concatenation ``[f, f_ref]`` (2D
   inputs); it predicts the relative pose of the pair directly and is what joins the twins.

The ReLU in both units is a reading: the paper names no activation there (``docs/design.md``, Conventions). Both
units are Xavier-initialised (paper, Setup). Testing uses one stream only: ``model(img)``. Under mixed precision
only the backbone runs in bf16; both units always run in float32 (a pose in bf16 keeps 8 significant bits: 0.25 m
steps 50 m from the origin).

Because a pair is one batch, in training mode BatchNorm normalises the current and the reference images with
statistics of both (the twins see the same batch statistics, as two calls on one module could not guarantee).
In eval mode the running statistics are used and the streams are independent.

Reading of the paper: "dropout after each fully connected layer" is applied after the 1024-unit hidden layer;
dropping units of the 3- and 4-dimensional outputs themselves would randomly zero pose coordinates.
"""

from __future__ import annotations

import contextlib
import os
import pickle
from pathlib import Path
from typing import NamedTuple, Optional

import torch
from torch import Tensor, nn

from .config import BACKBONES  # the valid choices, defined once (config is a leaf)

__all__ = ["PoseOut", "PairOut", "SiameseNet", "PoseRegressionUnit", "CompactCNN", "build_backbone", "BACKBONES", "count_parameters"]



class PoseOut(NamedTuple):
    """One stream's output: position ``x`` (B, 3), raw quaternion ``q`` (B, 4), backbone feature ``feat`` (B, D)."""

    x: Tensor
    q: Tensor
    feat: Tensor


class PairOut(NamedTuple):
    """A pair's output: both streams, the RPRU's relative pose ``x_rel`` (B, 3), ``q_rel`` (B, 4) (raw), and
    optionally a third stream ``neg`` (the triplet loss's negative image)."""

    cur: PoseOut
    ref: PoseOut
    x_rel: Tensor
    q_rel: Tensor
    neg: Optional[PoseOut] = None


class CompactCNN(nn.Module):
    """A small CNN for seconds-long CPU runs: four blocks ``Conv3x3(stride 2) -> BatchNorm -> ReLU`` with
    32, 64, 128 and 256 channels, then average pooling to a 256-d feature (``pool=1``). Each block halves the image,
    so a 64x64 input ends in a 4x4 feature map. Convolutions are Kaiming-initialised (fan-out, ReLU).

    Args:
        channels: output channels of the blocks.
        pool: side of the pooling grid. 1 (default) is global average pooling, as in the paper's ResNet.
            With ``g > 1`` the last map is averaged over ``g x g`` cells and the cells are concatenated, so the
            feature keeps a coarse layout of *where* things are in the image. The hypothesis behind it: a pose
            regressor may use that layout, and four conv blocks may encode it in their channels less readily
            than a deep ResNet (what the runs found on validation: ``docs/design.md``, "The compact backbone's
            pooling"). ``out_dim`` is ``channels[-1] * g * g``.
            Pooling has no weights, so the shipped pretrained weights fit every ``g``.
    """

    def __init__(self, channels: tuple[int, ...] = (32, 64, 128, 256), pool: int = 1):
        super().__init__()
        if pool < 1:
            raise ValueError(f"pool must be a grid side >= 1, got {pool}")
        layers, c_in = [], 3
        for c in channels:
            layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            c_in = c
        self.features = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(pool)
        self.out_dim = c_in * pool * pool
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, img: Tensor) -> Tensor:
        """Features ``(B, out_dim)`` of images ``img`` ``(B, 3, H, W)``."""
        return self.pool(self.features(img)).flatten(1)


def _imagenet_weights(name: str):
    """torchvision's ImageNet weight enum (``IMAGENET1K_V1``) of ResNet ``name``."""
    import torchvision

    enum = {"resnet50": "ResNet50_Weights", "resnet34": "ResNet34_Weights", "resnet18": "ResNet18_Weights"}[name]
    return getattr(torchvision.models, enum).IMAGENET1K_V1


def build_backbone(name: str = "resnet50", pretrained: bool = False,
                   weights_path: str | os.PathLike | None = None, pool: int = 1) -> tuple[nn.Module, int]:
    """The backbone of the twin streams: a torchvision ResNet without its classifier, or the compact CNN.

    Args:
        name: one of :data:`BACKBONES`.
        pretrained: for a ResNet, ask torchvision for ImageNet weights (downloaded once into ``$TORCH_HOME``);
            offline this raises a ``RuntimeError`` saying where to get the file. For ``"compact"``, load the
            weights shipped in ``rgsiam/weights`` (pretrained on the rendered family by :mod:`rgsiam.pretrain`),
            checksum verified; nothing is downloaded.
        weights_path: a local state dict to load instead (a torchvision ResNet state dict, optionally under a
            ``state_dict`` key; ``module.`` prefixes are stripped and ``fc.*`` classifier entries ignored).
        pool: the compact CNN's pooling grid (:class:`CompactCNN`); a ResNet takes 1 only.

    Returns:
        ``(module, D)``: the module maps images ``(B, 3, H, W)`` to features ``(B, D)``.
    """
    if name not in BACKBONES:
        raise ValueError(f"backbone must be one of {BACKBONES}, got {name!r}")
    if pool != 1 and name != "compact":
        raise ValueError(f"pool={pool} needs the compact backbone; a ResNet pools globally (pool=1)")
    if name == "compact":
        net = CompactCNN(pool=pool)
        dim = net.out_dim
        if pretrained and weights_path is None:  # the shipped weights, pretrained on rendered scenes
            from .weights import load_shipped

            net.load_state_dict(load_shipped("compact"))
    else:
        import torchvision

        weights = None
        if pretrained and weights_path is None:
            weights = _imagenet_weights(name)
            try:
                net = getattr(torchvision.models, name)(weights=weights)
            except Exception as e:  # network errors come as URLError, OSError, RuntimeError ...
                hub = Path(torch.hub.get_dir()) / "checkpoints"
                from .weights import WeightsUnavailableError

                raise WeightsUnavailableError(
                    f"could not obtain ImageNet weights for {name} ({type(e).__name__}: {e}). "
                    f"Download {weights.url} on a machine with internet access and either put it in {hub} "
                    f"or pass weights_path=<file> (CLI: --weights <file>); or train with pretrained=False "
                    "(CLI: --no-pretrained)."
                ) from e
        else:
            net = getattr(torchvision.models, name)(weights=None)
        dim = net.fc.in_features
        net.fc = nn.Identity()
    if weights_path is not None:
        _load_weights_file(net, Path(weights_path).expanduser(), name)
    return net, dim


def _load_weights_file(net: nn.Module, path: Path, name: str) -> None:
    """Load the state dict at ``path`` into the backbone ``net`` (``name``, for messages): optionally under a
    ``state_dict`` key, ``module.`` prefixes (a DDP-saved model) stripped first and the classifier's ``fc.*``
    entries then ignored. ``FileNotFoundError`` for a missing file, ``ValueError`` for one that is not a state dict
    of weights or does not fit ``net``."""
    if path.is_dir():
        raise IsADirectoryError(f"weights_path (--weights) {path} is a folder; give the weights file in it")
    if not path.is_file():
        raise FileNotFoundError(f"weights_path (--weights) {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError) as e:  # a whole pickled model, or not a torch file
        raise ValueError(f"{path} is not a file of weights that torch.load(weights_only=True) accepts "
                         f"({type(e).__name__}): save model.state_dict(), not the model") from e
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(f"{path} holds a {type(state).__name__}, not a state dict of weights")
    state = {k.removeprefix("module."): v for k, v in state.items()}  # a DDP-saved model's prefix first,
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}  # then the classifier's weights
    try:
        missing, unexpected = net.load_state_dict(state, strict=False)
    except RuntimeError as e:  # shape mismatches
        raise ValueError(f"{path} does not fit backbone {name}: {str(e).splitlines()[1].strip()}") from e
    if missing or unexpected:
        raise ValueError(f"{path} does not fit backbone {name}: missing {missing[:5]}, unexpected {unexpected[:5]}")


def _full_precision(f: Tensor) -> Tensor:
    """``f`` in float32 when autocast produced it in bf16 / fp16; float32 and float64 stay as they are (a float64
    network, e.g. for gradcheck, runs in float64 throughout)."""
    return f if f.dtype in (torch.float32, torch.float64) else f.float()


def _no_autocast(t: Tensor):
    """A context that turns autocast off on ``t``'s device: the pose units always run in float32. Under bf16
    autocast their outputs would otherwise be rounded to 8 significant bits (0.25 m steps at 50 m from the
    origin, Cambridge's scale). What this costs or saves in time: benchmarks/profile_overhead.py."""
    kind = t.device.type
    return torch.autocast(kind, enabled=False) if kind in ("cpu", "cuda", "mps", "xpu") else contextlib.nullcontext()


class PoseRegressionUnit(nn.Module):
    """A pose regression unit: ``FC(in, hidden) -> ReLU -> Dropout``, then ``FC(hidden, 3)`` (position) and
    ``FC(hidden, 4)`` (raw quaternion). The GPRU takes one feature (in = D), the RPRU a pair's (in = 2D).

    Args:
        in_dim: input feature size.
        hidden: width of the first fully connected layer (1024 in the paper).
        dropout: dropout probability after it (0.2 in the paper); active in training mode only.
    """

    def __init__(self, in_dim: int, hidden: int = 1024, dropout: float = 0.2):
        super().__init__()
        self.fc = nn.Linear(in_dim, hidden)
        self.drop = nn.Dropout(dropout)
        self.fc_x = nn.Linear(hidden, 3)
        self.fc_q = nn.Linear(hidden, 4)
        for lin in (self.fc, self.fc_x, self.fc_q):  # Xavier initialisation (paper, Setup)
            nn.init.xavier_uniform_(lin.weight)
            nn.init.zeros_(lin.bias)

    def forward(self, f: Tensor) -> tuple[Tensor, Tensor]:
        """Position ``(B, 3)`` and raw (unnormalised) quaternion ``(B, 4)`` of features ``f`` ``(B, in_dim)``."""
        h = self.drop(torch.relu(self.fc(f)))
        return self.fc_x(h), self.fc_q(h)


class SiameseNet(nn.Module):
    """Twin streams sharing one backbone, a GPRU on each stream and an RPRU on the pair.

    Args:
        backbone: ``"resnet50"`` (the paper's), ``"resnet34"``, ``"resnet18"`` or ``"compact"``.
        pretrained: for a ResNet, ImageNet initialisation through torchvision's weights API (needs the weights
            file); for ``"compact"``, the shipped family-pretrained weights (:func:`build_backbone`).
        hidden: width of the first fully connected layer of both units (1024 in the paper).
        dropout: dropout probability after that layer (0.2 in the paper).
        weights_path: (keyword only) a local backbone state dict, instead of downloading.
        pool: (keyword only) the compact CNN's pooling grid side (:class:`CompactCNN`; 1 = global).

    ``forward(img)`` -> ``PoseOut`` (one stream: the Testing phase). ``forward(img, img_ref)`` ->
    ``PairOut`` (training). ``forward(img, img_ref, img_neg)`` also returns the third stream ``neg`` (for the
    triplet loss). Images are (B, 3, H, W), ImageNet-normalised; H, W >= 32 (what ``Config`` allows: every
    backbone halves the image five or four times, and a smaller input ends in a one-pixel map).
    """

    def __init__(self, backbone: str = "resnet50", pretrained: bool = False, hidden: int = 1024,
                 dropout: float = 0.2, *, weights_path: str | os.PathLike | None = None, pool: int = 1):
        super().__init__()
        self.backbone_name = backbone
        self.backbone, self.feat_dim = build_backbone(backbone, pretrained, weights_path, pool)
        self.gpru = PoseRegressionUnit(self.feat_dim, hidden, dropout)
        self.rpru = PoseRegressionUnit(2 * self.feat_dim, hidden, dropout)

    def stream(self, f: Tensor) -> PoseOut:
        """The GPRU on backbone features, in float32 (float64 in a float64 network; see :meth:`forward`).

        Args:
            f: ``(B, D)`` backbone features (any float dtype).

        Returns:
            :class:`PoseOut` with ``x`` ``(B, 3)``, raw ``q`` ``(B, 4)`` and the float32 (float64) ``feat``
            ``(B, D)``.
        """
        with _no_autocast(f):
            f = _full_precision(f)
            x, q = self.gpru(f)
        return PoseOut(x, q, f)

    def forward(self, img: Tensor, img_ref: Tensor | None = None, img_neg: Tensor | None = None):
        """One stream (testing) or the twin streams and the RPRU (training).

        Args:
            img: ``(B, 3, H, W)`` current images, ImageNet-normalised floats.
            img_ref: ``(B, 3, H, W)`` reference images, or None for one stream.
            img_neg: ``(B, 3, H, W)`` negatives of the triplet loss (needs ``img_ref``), or None.

        Returns:
            :class:`PoseOut` for one image batch; else :class:`PairOut` whose RPRU output is computed from
            ``[f, f_ref]`` in that order (current first), the order of eq. e:rel_pos / e:rel_ort.
        """
        for t, n in ((img, "img"), (img_ref, "img_ref"), (img_neg, "img_neg")):
            if t is None:
                continue
            if not isinstance(t, Tensor):
                raise TypeError(f"{n} must be a torch.Tensor of shape (B, 3, H, W), got {type(t).__name__}")
            if t.dim() != 4 or t.shape[1] != 3:
                raise ValueError(f"{n} must have shape (B, 3, H, W), got {tuple(t.shape)}")
            if not t.is_floating_point():
                raise TypeError(f"{n} has dtype {t.dtype}: the network takes float images, ImageNet-normalised "
                                "(apply the dataset transforms, e.g. rgsiam.data.small_transforms, first)")
        if img_ref is None:
            if img_neg is not None:
                raise ValueError("img_neg needs img_ref")
            return self.stream(self.backbone(img))
        imgs = [img, img_ref] + ([img_neg] if img_neg is not None else [])
        if any(t.shape != img.shape for t in imgs):
            raise ValueError(f"pair images must have the same shape, got {[tuple(t.shape) for t in imgs]}")
        return self.pair_heads(self.backbone(torch.cat(imgs)), len(imgs))  # one backbone call: (n * B, D)

    def pair_heads(self, f_all: Tensor, n: int) -> PairOut:
        """The pose units on the stacked features ``f_all`` ``(n * B, D)`` of ``n`` streams (current,
        reference and, for n = 3, the triplet negative): one GPRU call for every stream, the RPRU on
        ``[f, f_ref]``, all in float32 (float64 in a float64 network). :func:`rgsiam.features.pair_forward`
        shares it."""
        with _no_autocast(f_all):
            f_all = _full_precision(f_all)
            x_all, q_all = self.gpru(f_all)  # one GPRU call for every stream (shared weights)
            f, x, q = f_all.chunk(n), x_all.chunk(n), q_all.chunk(n)
            x_rel, q_rel = self.rpru(torch.cat((f[0], f[1]), dim=1))  # RPRU input [f, f_ref]: (B, 2D)
        streams = [PoseOut(x[i], q[i], f[i]) for i in range(n)]
        return PairOut(streams[0], streams[1], x_rel, q_rel, streams[2] if n == 3 else None)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters (each shared tensor counted once)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
