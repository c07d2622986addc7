"""Image pre-processing of the paper's Setup section (PoseNet's recipe), and a smaller version for CPU runs.

Resize the shorter side to 256, crop 224 x 224 (random for training, centre for testing), normalise with the
ImageNet mean and standard deviation. Built on ``torchvision.transforms.v2``; input is a ``(3, H, W)`` tensor
(float in [0, 1] or uint8) or a PIL image, output a plain float32 tensor ``(3, size, size)``.
"""

from __future__ import annotations

import torch
from torchvision.transforms import v2

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def small_transforms(size: int, train: bool, resize: int | None = None) -> v2.Compose:
    """The paper's recipe at crop ``size``: shorter side resized to ``resize`` (default ``round(size * 256 /
    224)``, the paper's ratio), random (``train``) or centre crop of ``size`` x ``size``, ImageNet normalisation.
    Each call of the returned transform draws its own crop, so the two images of a pair are cropped
    independently."""
    if size < 8:
        raise ValueError(f"crop size must be at least 8 pixels, got {size}")
    resize = resize if resize is not None else round(size * 256 / 224)
    if resize < size:
        raise ValueError(f"resize ({resize}) must be at least the crop size ({size})")
    return v2.Compose([
        v2.ToImage(),
        v2.ToDtype(torch.float32, scale=True),
        v2.Resize(resize, antialias=True),
        v2.RandomCrop(size) if train else v2.CenterCrop(size),
        v2.Normalize(IMAGENET_MEAN, IMAGENET_STD),
        v2.ToPureTensor(),
    ])


def paper_transforms(train: bool) -> v2.Compose:
    """Resize the shorter side to 256, random (train) / centre (test) 224 crop, ImageNet normalisation."""
    return small_transforms(224, train, resize=256)

