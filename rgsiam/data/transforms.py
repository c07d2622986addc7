"""Image pre-processing of the paper's Setup section (PoseNet's recipe), and a smaller version for CPU runs.

Resize the shorter side to 256, crop 224 x 224 (random for training, centre for testing), normalise with the
ImageNet mean and standard deviation. Built on ``torchvision.transforms.v2``; input is a ``(3, H, W)`` tensor
(float in [0, 1] or uint8) or a PIL image, output a plain float32 tensor ``(3, size, size)``.
"""

from __future__ import annotations

import torch
from torchvision.transforms import v2

# The one definition of the ImageNet statistics (rgsiam.plots and rgsiam.gist import them to undo the normalisation).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def small_transforms(size: int, train: bool, resize: int | None = None, jitter: float = 0.0) -> v2.Compose:
    """The paper's recipe at crop ``size``: resize, crop, ImageNet normalisation.

    Args:
        size: side of the square crop, pixels (>= 8).
        train: a random crop (training) or the centre crop (testing).
        resize: the shorter side before cropping; default ``round(size * 256 / 224)``, the paper's ratio.
        jitter: training only, a photometric augmentation the paper does not use: brightness, contrast and
            saturation each scaled by a factor drawn from ``[1 - jitter, 1 + jitter]`` (torchvision's
            ``ColorJitter``), after the crop. It changes no geometry, so the pose label stays exact; it is
            meant to make the network less sensitive to exposure changes between sequences. 0 (default)
            leaves it out.

    Returns:
        A transform from a ``(3, H, W)`` image (float in [0, 1], uint8, or PIL) to float32 ``(3, size, size)``.
        Each call draws its own crop, so the two images of a pair are cropped independently.
    """
    if size < 8:
        raise ValueError(f"crop size must be at least 8 pixels, got {size}")
    resize = resize if resize is not None else round(size * 256 / 224)
    if resize < size:
        raise ValueError(f"resize ({resize}) must be at least the crop size ({size})")
    if not 0 <= jitter < 1:
        raise ValueError(f"jitter must be in [0, 1), got {jitter}")
    photometric = [v2.ColorJitter(brightness=jitter, contrast=jitter, saturation=jitter)] if train and jitter else []
    return v2.Compose([
        v2.ToImage(),
        v2.ToDtype(torch.float32, scale=True),
        v2.Resize(resize, antialias=True),
        v2.RandomCrop(size) if train else v2.CenterCrop(size),
        *photometric,
        v2.Normalize(IMAGENET_MEAN, IMAGENET_STD),
        v2.ToPureTensor(),
    ])


def paper_transforms(train: bool) -> v2.Compose:
    """Resize the shorter side to 256, random (train) / centre (test) 224 crop, ImageNet normalisation."""
    return small_transforms(224, train, resize=256)

