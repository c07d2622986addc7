"""Frozen early stages of the compact backbone and a per-crop cache of their outputs: the cheap fine-tuning regime.

A pretrained backbone's first blocks compute generic filters that fine-tuning barely changes. Freezing them
(weights *and* BatchNorm statistics) makes their output a fixed function of the input crop, so it can be
computed once per crop and reused every epoch: a training step then runs only the remaining blocks, the GPRU and
the RPRU. The random crop of the paper's recipe (resize, random crop) becomes a draw among a fixed set of
``crops`` crops per image, chosen once from a seed.

>>> stem = FrozenStem(model.backbone, n_blocks=3)                     # doctest: +SKIP
>>> cache = CropFeatureCache(train_base, stem, crops=8, size=64, resize=72, seed=0)
>>> out = pair_forward(model, stem, cache.sample(idx, g), cache.sample(ref_idx, g))   # a PairOut

The trainer takes this path when ``Config.stem_crops`` > 0 (:func:`cached_pair_batch` builds its batches).

Nothing changes in the model's structure or state dict: :class:`FrozenStem` only marks the first blocks of
``backbone.features`` as frozen, so ``model(img)`` (evaluation, checkpoints) works as for any ``SiameseNet``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .data.transforms import IMAGENET_MEAN, IMAGENET_STD
from .model import CompactCNN, PairOut, SiameseNet

__all__ = ["FrozenStem", "CropFeatureCache", "resized_bank", "crop_images", "pair_forward",
           "cached_pair_batch"]

_LAYERS_PER_BLOCK = 3  # Conv -> BatchNorm -> ReLU


class FrozenStem:
    """The first ``n_blocks`` blocks of a :class:`CompactCNN`, frozen in place (no gradients, BatchNorm in eval).

    Args:
        backbone: the model's ``CompactCNN`` (its parameters are modified: ``requires_grad=False``).
        n_blocks: how many of its blocks to freeze, 0 .. number of blocks (0: nothing frozen).

    ``stem(img)`` ``(B, 3, H, W)`` -> the frozen blocks' output ``(B, C, H / 2^n, W / 2^n)`` (no graph);
    ``trunk(f)`` -> the feature ``(B, D)`` of the remaining blocks and the pooling; ``train(model)`` puts
    ``model`` in training mode but keeps the frozen BatchNorm layers in eval mode (call it instead of
    ``model.train()``).
    """

    def __init__(self, backbone: nn.Module, n_blocks: int):
        if not isinstance(backbone, CompactCNN):
            raise TypeError(f"FrozenStem needs the compact backbone (CompactCNN), got {type(backbone).__name__}")
        n_all = len(backbone.features) // _LAYERS_PER_BLOCK
        if not 0 <= n_blocks <= n_all:
            raise ValueError(f"n_blocks must be in 0..{n_all}, got {n_blocks}")
        self.backbone, self.n_blocks = backbone, int(n_blocks)
        k = self.n_blocks * _LAYERS_PER_BLOCK
        self.frozen, self.rest = backbone.features[:k], backbone.features[k:]
        for p in self.frozen.parameters():
            p.requires_grad_(False)
        self.frozen.eval()

    def train(self, model: nn.Module) -> nn.Module:
        """``model.train()`` with the frozen blocks kept in eval mode (their BatchNorm statistics fixed)."""
        model.train()
        self.frozen.eval()
        return model

    @torch.no_grad()
    def stem(self, img: Tensor) -> Tensor:
        """The frozen blocks' output ``(B, C, h, w)`` of images ``(B, 3, H, W)``, in eval mode, without gradient."""
        was = self.frozen.training
        self.frozen.eval()
        try:
            return self.frozen(img)
        finally:
            self.frozen.train(was)

    def trunk(self, f: Tensor) -> Tensor:
        """The trainable rest of the backbone and its pooling: stem outputs ``(B, C, h, w)`` -> features ``(B, D)``."""
        return self.backbone.pool(self.rest(f)).flatten(1)


def resized_bank(dataset, resize: int) -> Tensor:
    """Every image of a pose dataset (``dataset.image(i)``), shorter side resized to ``resize`` as in
    :func:`rgsiam.data.small_transforms` (bilinear, antialiased), stored as uint8 ``(N, 3, H', W')``."""
    if len(dataset) == 0:
        raise ValueError("resized_bank: the dataset is empty")
    out = None
    for i in range(len(dataset)):
        img = dataset.image(i)
        h, w = img.shape[1:]
        # torchvision's Resize(int): the shorter side becomes ``resize``, the longer one is truncated, not rounded
        size = (resize, int(resize * w / h)) if h <= w else (int(resize * h / w), resize)
        r = F.interpolate(img[None], size=size, mode="bilinear", antialias=True, align_corners=False)[0]
        if out is None:
            out = torch.empty(len(dataset), 3, *size, dtype=torch.uint8)
        out[i] = (r * 255).round().clamp(0, 255).to(torch.uint8)
    return out


def crop_images(bank: Tensor, idx: Tensor, top: Tensor, left: Tensor, size: int) -> Tensor:
    """Crops ``(B, 3, size, size)`` of ``bank[idx]`` at ``(top, left)`` (each ``(B,)``), as float in [0, 1]
    with the ImageNet normalisation of the paper's recipe."""
    H, W = bank.shape[2:]
    bad = (top < 0) | (left < 0) | (top + size > H) | (left + size > W)
    if bad.any():
        j = int(bad.nonzero()[0])
        raise ValueError(f"{int(bad.sum())} of {len(idx)} crops of {size} px leave the {H}x{W} images, the first "
                         f"at row {int(top[j])}, column {int(left[j])}")
    if not len(idx):
        return torch.empty(0, bank.shape[1], size, size)
    # one view per crop, then one copy, rather than one advanced-indexing gather (timings:
    # benchmarks/stem_cache.md)
    img = torch.stack([bank[i, :, t:t + size, c:c + size]
                       for i, t, c in zip(idx.tolist(), top.tolist(), left.tolist())]).float() / 255.0
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (img - mean) / std


class CropFeatureCache:
    """The frozen stem's output for ``crops`` fixed random crops of every image of ``dataset``.

    Args:
        dataset: a pose dataset (``SevenScenes``, ``Cambridge``, ...): its ``image(i)`` is read once.
        stem: the :class:`FrozenStem` whose output is cached.
        crops: crops per image (drawn uniformly among every ``size`` x ``size`` position, from ``seed``).
        size, resize: crop side and shorter side before cropping (the ``image_size``/``resize`` of the config).
        dtype: storage type (float16 halves the memory; the trunk gets float32).
        amp: run the stem under bf16 autocast, as the uncached training step does under ``Config.amp``
            (:class:`rgsiam.step.TrainStep`), so that cached and uncached steps see the stem at one precision.
        batch: crops per stem call while the cache is built (memory, not results).
        progress: a bar while it is built.

    ``feats`` ``(N, crops, C, h, w)``, on the stem's device; ``sample(idx, generator)`` -> ``(B, C, h, w)``
    float32, one crop drawn per index (``generator=None``: torch's default generator). Building it runs the
    stem once over ``N * crops`` crops. The images are resized once and stored as uint8 before cropping
    (:func:`resized_bank`), where the uncached transform resizes in float: the crops differ from it by that
    rounding, at most 1/510 of the intensity range. Memory: ``N * crops * C * h * w`` values of ``dtype`` (for
    example 6,500 images, 8 crops and 2 frozen blocks' 64 x 16 x 16 output in float16: 1.7 GB).
    """

    def __init__(self, dataset, stem: FrozenStem, crops: int = 8, size: int = 64, resize: int = 72, seed: int = 0,
                 dtype: torch.dtype = torch.float16, batch: int = 256, progress: bool = False, amp: bool = False):
        if crops < 1:
            raise ValueError(f"crops must be >= 1, got {crops}")
        bank = resized_bank(dataset, resize)
        n, _, H, W = bank.shape
        if size > min(H, W):
            raise ValueError(f"crop size {size} exceeds the resized image {H}x{W}")
        g = torch.Generator().manual_seed(int(seed))
        self.top = torch.randint(0, H - size + 1, (n, crops), generator=g)
        self.left = torch.randint(0, W - size + 1, (n, crops), generator=g)
        self.crops, self.size = crops, size
        flat_idx = torch.arange(n).repeat_interleave(crops)
        chunks = range(0, n * crops, batch)
        if progress:
            from tqdm.auto import tqdm

            chunks = tqdm(chunks, desc="cache stem features", leave=False)
        device = next(iter(stem.frozen.parameters()), torch.empty(0)).device  # the stem's (CPU when empty)
        f = None  # filled in place, chunk by chunk: the peak memory is the cache itself, not twice it
        for s in chunks:
            sl = slice(s, s + batch)
            img = crop_images(bank, flat_idx[sl], self.top.flatten()[sl], self.left.flatten()[sl], size)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                out = stem.stem(img.to(device)).to(dtype)
            if f is None:
                f = torch.empty(n * crops, *out.shape[1:], dtype=dtype, device=device)
            f[sl] = out
        self.feats = f.view(n, crops, *f.shape[1:])

    def __len__(self) -> int:
        return self.feats.shape[0]

    def sample(self, idx: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """One cached crop of each image ``idx`` ``(B,)``, drawn from ``generator``: ``(B, C, h, w)`` float32."""
        k = torch.randint(0, self.crops, (len(idx),), generator=generator)
        return self.feats[idx.to(self.feats.device), k.to(self.feats.device)].float()


def pair_forward(model: SiameseNet, stem: FrozenStem, f: Tensor, f_ref: Tensor,
                 f_neg: Tensor | None = None) -> PairOut:
    """``model(img, img_ref[, img_neg])`` from the frozen stem's outputs ``f``, ``f_ref`` (and ``f_neg``, the
    triplet loss's negative), each ``(B, C, h, w)``, e.g. from a :class:`CropFeatureCache`: one trunk call on the concatenated
    streams, the GPRU on every stream, the RPRU on ``[feat, feat_ref]``. Same outputs as
    :meth:`SiameseNet.forward` on the images the features came from."""
    if stem.backbone is not model.backbone:  # another model's stem would train (and be) the wrong trunk
        raise ValueError("stem must be the FrozenStem of this model's own backbone (FrozenStem(model.backbone, n))")
    streams = (f, f_ref) if f_neg is None else (f, f_ref, f_neg)
    if any(s.shape != f.shape for s in streams):
        raise ValueError(f"pair features must have the same shape, got {[tuple(s.shape) for s in streams]}")
    return model.pair_heads(stem.trunk(torch.cat(streams)), len(streams))


def cached_pair_batch(cache: CropFeatureCache, pairs, idx: Tensor) -> dict:
    """The training batch of pairs ``idx`` ``(B,)`` of ``pairs`` (a :class:`rgsiam.data.PairDataset` over the
    dataset ``cache`` was built on) with cached stem features in place of images: ``feat``, ``feat_ref`` (and
    ``feat_neg`` when ``pairs.with_negative``) ``(B, C, h, w)``, each a crop drawn independently from torch's
    default generator (as the uncached random crop draws it), and the labels of :class:`PairDataset`'s items
    batched: ``x``, ``x_ref``, ``x_rel`` ``(B, 3)``, ``q``, ``q_ref``, ``q_rel`` ``(B, 4)``, ``index``,
    ``ref_index``, ``seq``, ``frame`` ``(B,)`` (eq. ``e:rel_pos``, ``e:rel_ort`` for the relative pose); with
    a negative also ``x_neg`` ``(B, 3)``, ``q_neg`` ``(B, 4)`` and ``neg_index`` ``(B,)``."""
    from .geometry import relative_pose

    if len(cache) != len(pairs):
        raise ValueError(f"the cache holds {len(cache)} images but the pairs {len(pairs)}: "
                         "build both on one dataset")
    idx = torch.as_tensor(idx, dtype=torch.long)
    ref = pairs.ref_index[idx]
    x, q, x_ref, q_ref = pairs.x[idx], pairs.q[idx], pairs.x[ref], pairs.q[ref]
    x_rel, q_rel = relative_pose(x, q, x_ref, q_ref)
    base = pairs.base
    out = dict(feat=cache.sample(idx), feat_ref=cache.sample(ref), x=x, q=q, x_ref=x_ref, q_ref=q_ref,
               x_rel=x_rel, q_rel=q_rel, index=idx, ref_index=ref,
               seq=torch.as_tensor([base.seq[i] for i in idx.tolist()]),
               frame=torch.as_tensor([base.frame[i] for i in idx.tolist()]))
    if pairs.with_negative:
        neg = pairs.neg_index[idx]
        out.update(feat_neg=cache.sample(neg), x_neg=pairs.x[neg], q_neg=pairs.q[neg], neg_index=neg)
    return out
