"""Shared machinery of the pose datasets: image decoding with clear errors, an optional in-memory cache, items.

A subclass fills ``scene_dir`` (Path), ``paths`` (image paths relative to ``scene_dir``, in file order), ``x``
``(N, 3)`` float32 camera centres, ``q`` ``(N, 4)`` float32 unit quaternions with ``w >= 0``, ``seq`` and ``frame``
(lists of ints, for pairing). No image is read until an item is asked for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image, UnidentifiedImageError
from torch.utils.data import Dataset
from torchvision.transforms import v2

# Transforms that draw no random numbers and map an image to one fixed result: their output can be cached.
_DETERMINISTIC = (v2.ToImage, v2.ToDtype, v2.Resize, v2.CenterCrop, v2.Normalize, v2.ToPureTensor)
_UNSET = object()

README_HINT = "see data/README.md for how to obtain the datasets and lay them out"


def check_dir(path: Path, what: str) -> Path:
    """Raise ``FileNotFoundError`` naming ``path`` (and the README) unless it is a folder."""
    path = Path(path).expanduser()
    if not path.is_dir():
        extra = ""
        if path.parent.is_dir():
            found = sorted(p.name for p in path.parent.iterdir() if p.is_dir() and not p.name.startswith("."))
            extra = f"; folders in {path.parent}: {found[:20]}"
        state = "is a file, not a folder" if path.exists() else "does not exist"
        raise FileNotFoundError(f"{what} {path} {state}{extra} ({README_HINT})")
    return path


def read_text(path: Path) -> str:
    """Text of a dataset file, decoded byte-for-byte (latin-1, so no file fails to decode), UTF-8 BOM removed."""
    data = Path(path).read_bytes()
    return data[3:].decode("latin-1") if data.startswith(b"\xef\xbb\xbf") else data.decode("latin-1")


def read_image(path: Path) -> torch.Tensor:
    """Decode ``path`` to a uint8 tensor ``(3, H, W)``; a missing or corrupt file raises an error naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"image {path} not found")
    try:
        with Image.open(path) as im:
            arr = np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise ValueError(f"image {path} cannot be decoded (corrupt or not an image): {e}") from None
    return torch.from_numpy(arr.copy()).permute(2, 0, 1).contiguous()


class PoseDataset(Dataset):
    """Base class: ``len()`` frames; ``ds[i]`` -> dict ``image`` ``(C, H, W)``, ``x`` ``(3,)``, ``q`` ``(4,)``,
    ``seq``, ``frame``, ``path``, ``index``.

    ``transform`` (e.g. :func:`rgsiam.data.small_transforms`) gets the float32 image in ``[0, 1]``; with
    ``transform=None`` that image is returned as is. ``cache=True`` keeps decoded images (uint8, before the
    random transform) in memory, and also the output of the transform's deterministic leading steps (float32 at
    the resized size; see :meth:`_split`); ``cache=n`` (an int) also resizes them so the shorter side is ``n`` pixels
    first (for big real images). Call :meth:`preload` before a multi-worker ``DataLoader`` so workers share it.
    """

    scene_dir: Path
    paths: list
    x: torch.Tensor
    q: torch.Tensor
    seq: list
    frame: list

    def _init_common(self, transform, cache):
        """Check ``cache`` and set up the image caches; a subclass calls it after filling its frame lists."""
        if not isinstance(cache, (bool, int)) or (not isinstance(cache, bool) and cache < 1):
            raise ValueError(f"cache must be True, False or a positive shorter-side size, got {cache!r}")
        self.transform, self.cache = transform, cache
        self._cache: dict = {}
        self._prefix_cache: dict = {}  # i -> output of the transform's deterministic leading steps
        self._split_for, self._prefix, self._rest = _UNSET, None, None

    def __len__(self) -> int:
        return len(self.paths)

    def raw(self, i: int) -> torch.Tensor:
        """Decoded image ``i`` as uint8 ``(3, H, W)`` (from the cache when enabled)."""
        if self.cache is not False and i in self._cache:
            return self._cache[i]
        img = read_image(self.scene_dir / self.paths[i])
        if self.cache is not False and not isinstance(self.cache, bool):
            h, w = img.shape[1:]
            s = self.cache / min(h, w)
            size = (max(1, round(h * s)), max(1, round(w * s)))
            img = F.interpolate(img[None].float(), size=size, mode="bilinear", antialias=True,
                                align_corners=False)[0].round().clamp(0, 255).to(torch.uint8)
        if self.cache is not False:
            self._cache[i] = img
        return img

    def image(self, i: int) -> torch.Tensor:
        """Untransformed image ``i``: float32 ``(3, H, W)`` in [0, 1]."""
        return self.raw(i).float() / 255.0

    def preload(self) -> PoseDataset:
        """Decode every image into the cache now (needs ``cache`` enabled); returns ``self``."""
        if self.cache is False:
            raise ValueError("preload() needs the dataset built with cache=True (or cache=<size>)")
        for i in range(len(self)):
            self.raw(i)
        return self

    def share_images(self, other: PoseDataset) -> PoseDataset:
        """Use ``other``'s decoded-image cache (the same frames, read with another transform, e.g. a training
        split loaded once for training and once for evaluation), so each image is decoded and held once; the
        transforms' own prefix caches stay separate. Returns ``self``; ``ValueError`` unless both cache alike and
        list the same frames of the same folder."""
        if self.cache is False or type(self.cache) is not type(other.cache) or self.cache != other.cache:
            raise ValueError(f"share_images needs both datasets cached alike, got cache={self.cache!r} and "
                             f"{other.cache!r}")
        if self.scene_dir != other.scene_dir or self.paths != other.paths:
            raise ValueError("share_images needs the same frames of the same folder")
        self._cache = other._cache
        return self

    def _split(self):
        """(prefix, rest) of ``self.transform``, recomputed when the transform is replaced. The prefix is the run of
        leading steps of a ``v2.Compose`` that draw no random numbers (ToImage, ToDtype, Resize, CenterCrop,
        Normalize, ToPureTensor): with ``cache`` on, their output is cached per image, so a training epoch only runs
        the random crop and what follows it, and a test pass runs nothing twice. Items are bit-identical to running
        the whole transform (the random steps draw the same numbers from the same state)."""
        if self._split_for is not self.transform:
            self._split_for, self._prefix_cache = self.transform, {}
            self._prefix, self._rest = None, self.transform
            if self.cache is not False and isinstance(self.transform, v2.Compose):
                steps = list(self.transform.transforms)
                k = 0
                while k < len(steps) and type(steps[k]) in _DETERMINISTIC:
                    k += 1
                if k:
                    self._prefix = v2.Compose(steps[:k])
                    self._rest = v2.Compose(steps[k:]) if k < len(steps) else None
        return self._prefix, self._rest

    def __getitem__(self, i: int) -> dict:
        """Frame ``i`` (negative indices count from the end): ``image`` (the transform's output, or float32
        ``(3, H, W)`` in [0, 1]), ``x`` ``(3,)``, ``q`` ``(4,)``, ``seq``, ``frame``, ``path`` and ``index``."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} frames")
        i = int(i) % len(self)
        prefix, rest = self._split()
        if prefix is not None:
            img = self._prefix_cache.get(i)
            if img is None:
                img = self._prefix_cache[i] = prefix(self.image(i))
            img = img.clone()  # neither the random steps nor the caller can touch the cached copy
            if rest is not None:
                img = rest(img)
        else:
            img = self.image(i)
            if self.transform is not None:
                img = self.transform(img)
        return dict(image=img, x=self.x[i], q=self.q[i], seq=self.seq[i], frame=self.frame[i], path=self.paths[i],
                    index=i)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.scene_dir}, split={getattr(self, 'split', '?')!r}, frames={len(self)})"
