"""Textures for the synthetic scenes: real photographs that ship with installed packages, plus procedural ones.

Photographs come from files bundled inside scikit-image (``skimage/data/*.png``: brick, grass, gravel, camera,
astronaut, coffee, chelsea, rocket, ...) and matplotlib (``mpl-data/sample_data/grace_hopper.jpg``). They are
read straight from the installed package folder with Pillow, so nothing is ever downloaded (scikit-image's
pooch-fetched datasets are never touched). When a package is missing, a procedural stand-in with the same name is
used, with a warning (once) naming the package to install, and :func:`texture_sources` says so. The scene's
``scene.json`` records the sources, and :meth:`rgsiam.data.SyntheticScene.is_valid` accepts a cached scene only
when it was rendered from the same kind of source (:func:`texture_kinds`) as this machine would use: the scene
name does not depend on the sources, so the same name can hold photographs on one machine and stand-ins on
another.

Every texture is an RGB float tensor ``(3, S, S)`` in ``[0, 1]``; :class:`TextureAtlas` stacks them into a mip-map
pyramid for the ray caster (:mod:`rgsiam.data.render`).
"""

from __future__ import annotations

import math
import os
import warnings
from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torch import Tensor

#: photographs used by the scenes and the file each one is read from (inside the installed package)
PHOTOS = {
    "brick": ("skimage", "brick.png"),
    "grass": ("skimage", "grass.png"),
    "gravel": ("skimage", "gravel.png"),
    "camera": ("skimage", "camera.png"),
    "astronaut": ("skimage", "astronaut.png"),
    "coffee": ("skimage", "coffee.png"),
    "chelsea": ("skimage", "chelsea.png"),
    "rocket": ("skimage", "rocket.jpg"),
    "motorcycle": ("skimage", "motorcycle_left.png"),
    "color": ("skimage", "color.png"),
    "grace_hopper": ("matplotlib", "grace_hopper.jpg"),
}


def _photo_file(name: str) -> str | None:
    """Path of a bundled photograph, or None when its package (or the file) is not installed."""
    pkg, fname = PHOTOS[name]
    try:
        if pkg == "skimage":
            import skimage

            path = os.path.join(os.path.dirname(skimage.__file__), "data", fname)
        else:
            import matplotlib

            path = os.path.join(matplotlib.get_data_path(), "sample_data", fname)
    except ImportError:
        return None
    return path if os.path.isfile(path) else None


STAND_IN = "procedural stand-in"  # the source recorded for a photograph whose package is missing


def texture_sources() -> dict[str, str]:
    """Where each photograph comes from on this machine: a file path, or ``"procedural stand-in"``."""
    return {n: (_photo_file(n) or STAND_IN) for n in PHOTOS}


def texture_kinds(sources: dict | None) -> dict[str, str]:
    """``"photo"`` or ``"procedural"`` for each name of :data:`PHOTOS`, from a record of :func:`texture_sources`
    (file paths differ between machines, the kind is what decides the pixels). A missing record, or a name it
    lacks, counts as a photograph: a scene written without the record was rendered from the photographs."""
    sources = sources if isinstance(sources, dict) else {}
    return {n: ("procedural" if sources.get(n) == STAND_IN else "photo") for n in PHOTOS}


_WARNED: set = set()  # packages whose missing photographs were already reported in this process


def _warn_stand_in(name: str) -> None:
    """Warn, once per missing package, that photograph ``name`` is replaced by a procedural stand-in."""
    pkg = PHOTOS[name][0]
    if pkg in _WARNED:
        return
    _WARNED.add(pkg)
    dist = "scikit-image" if pkg == "skimage" else pkg
    names = ", ".join(n for n, (p, _) in PHOTOS.items() if p == pkg)
    warnings.warn(f"{dist} is not installed: the synthetic scenes' photographs ({names}) are replaced by "
                  f"procedural stand-ins, so rendered scenes differ from those of a machine with it "
                  f"(fix: pip install {dist})", stacklevel=3)


@lru_cache(maxsize=256)
def value_noise(size: int, seed: int, octaves: int = 5, base: int = 4) -> Tensor:
    """Smooth fractal noise ``(size, size)`` in ``[0, 1]``, deterministic for ``seed`` (sum of bilinear octaves).
    Cached: treat the result as read-only."""
    g = torch.Generator().manual_seed(seed)
    out = torch.zeros(1, 1, size, size)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        n = base * 2**o
        grid = torch.rand(1, 1, n, n, generator=g)
        grid = torch.cat([grid, grid[..., :1, :]], 2)
        grid = torch.cat([grid, grid[..., :1]], 3)  # wrap so the noise tiles
        up = F.interpolate(grid, size=(size + size // n, size + size // n), mode="bilinear", align_corners=True)
        out += amp * up[..., :size, :size]
        total += amp
        amp *= 0.5
    out = out[0, 0] / total
    return (out - out.min()) / (out.max() - out.min() + 1e-8)


@lru_cache(maxsize=64)
def _photo(name: str, size: int) -> Tensor:
    path = _photo_file(name)
    if path is None:  # procedural stand-in, different for every name
        _warn_stand_in(name)
        seed = sum(ord(c) for c in name)
        n = value_noise(size, seed)
        tint = torch.tensor([0.4 + 0.5 * ((seed * k) % 7) / 6 for k in (1, 3, 5)])
        return (0.3 + 0.7 * n)[None] * tint[:, None, None]
    img = Image.open(path).convert("RGB")
    w, h = img.size
    s = min(w, h)
    img = img.crop(((w - s) // 2, (h - s) // 2, (w - s) // 2 + s, (h - s) // 2 + s))
    img = img.resize((size, size), Image.LANCZOS)
    return torch.from_numpy(np.asarray(img).copy()).permute(2, 0, 1).float() / 255.0


def photo(name: str, size: int = 256, tint=(1.0, 1.0, 1.0)) -> Tensor:
    """Bundled photograph ``name`` (a key of :data:`PHOTOS`) as ``(3, size, size)`` in [0, 1], centre-cropped
    to a square, multiplied by ``tint`` (grey photos such as brick become coloured)."""
    return (_photo(name, size) * torch.tensor(tint, dtype=torch.float32)[:, None, None]).clamp(0, 1)


def wood(size: int, seed: int, tint=(0.55, 0.36, 0.2)) -> Tensor:
    """Procedural wood grain ``(3, size, size)``: rings distorted by noise."""
    y = torch.linspace(0, 1, size)[:, None].expand(size, size)
    rings = torch.sin((y * 18 + 3 * value_noise(size, seed)) * math.pi) * 0.5 + 0.5
    v = 0.65 + 0.35 * rings * (0.6 + 0.4 * value_noise(size, seed + 1))
    return (v[None] * torch.tensor(tint)[:, None, None]).clamp(0, 1)


def tiles(size: int, n: int, seed: int, c1=(0.8, 0.8, 0.78), c2=(0.35, 0.38, 0.42), grout=0.04) -> Tensor:
    """Checkerboard of ``n`` x ``n`` tiles with grout lines and a little noise ``(3, size, size)``."""
    i = torch.arange(size)
    cell = (i * n // size)
    chk = ((cell[:, None] + cell[None, :]) % 2).float()
    c = torch.tensor(c1)[:, None, None] * (1 - chk) + torch.tensor(c2)[:, None, None] * chk
    frac = (i * n % size).float() / size
    line = ((frac < grout) | (frac > 1 - grout))
    c = torch.where((line[:, None] | line[None, :])[None], torch.tensor(0.25).expand(3, 1, 1), c)
    return (c * (0.9 + 0.1 * value_noise(size, seed))[None]).clamp(0, 1)


def stripes(size: int, n: int, seed: int, c1=(0.85, 0.8, 0.7), c2=(0.6, 0.65, 0.75)) -> Tensor:
    """Vertical wallpaper stripes ``(3, size, size)``."""
    x = torch.arange(size)
    m = ((x * n // size) % 2).float()[None, :].expand(size, size)
    c = torch.tensor(c1)[:, None, None] * (1 - m) + torch.tensor(c2)[:, None, None] * m
    return (c * (0.92 + 0.08 * value_noise(size, seed))[None]).clamp(0, 1)


def plaster(size: int, seed: int, tint=(0.9, 0.88, 0.84)) -> Tensor:
    """Nearly uniform painted plaster ``(3, size, size)`` (the texture-less walls that make 7-Scenes hard)."""
    return ((0.85 + 0.15 * value_noise(size, seed))[None] * torch.tensor(tint)[:, None, None]).clamp(0, 1)


def facade(size: int, seed: int, wall: Tensor, cols: int = 2, rows: int = 2, glass=(0.25, 0.32, 0.4),
           frame=(0.9, 0.9, 0.88), reflection: Tensor | None = None) -> Tensor:
    """One facade module ``(3, size, size)``: a ``rows`` x ``cols`` grid of framed windows on a ``wall`` texture.

    A module tiles (it is repeated along the facade by the scene), so a facade is a repeated pattern, like real
    street fronts. ``reflection`` (a photo) is blended into the glass so windows are not flat colour.
    """
    out = wall.clone()
    g = torch.tensor(glass)[:, None, None]
    fr = torch.tensor(frame)[:, None, None]
    cw, ch = size // cols, size // rows
    for r in range(rows):
        for c in range(cols):
            x0, y0 = c * cw + cw // 4, r * ch + ch // 4
            x1, y1 = x0 + cw // 2, y0 + ch * 5 // 8
            out[:, y0 - 3:y1 + 3, x0 - 3:x1 + 3] = fr
            pane = g.expand(3, y1 - y0, x1 - x0)
            if reflection is not None:
                pane = 0.6 * pane + 0.4 * reflection[:, y0:y1, x0:x1]
            out[:, y0:y1, x0:x1] = pane
            out[:, y0:y1, (x0 + x1) // 2 - 1:(x0 + x1) // 2 + 1] = fr  # mullion
    return out.clamp(0, 1)


class TextureAtlas:
    """Named textures stacked into a mip-map pyramid for trilinear lookup by the ray caster.

    ``add(name, tex)`` appends a ``(3, S, S)`` texture and returns its integer id. ``build()`` returns
    ``(flat (M, 3), level_offset (L,), n_tex)`` where level ``l`` of texture ``t`` starts at row
    ``level_offset[l] + t * s_l**2`` of ``flat`` and has side ``s_l = S >> l``.
    """

    def __init__(self, size: int = 256, min_size: int = 4):
        self.size, self.min_size = size, min_size
        self.names: list[str] = []
        self.tex: list[Tensor] = []

    def add(self, name: str, tex: Tensor) -> int:
        """Add texture ``tex`` ``(3, S, S)`` under ``name`` (once: a known name returns its id). Returns its id."""
        if name in self.names:
            return self.names.index(name)
        if tex.shape != (3, self.size, self.size):
            raise ValueError(f"texture {name!r} has shape {tuple(tex.shape)}, expected (3, {self.size}, {self.size})")
        self.names.append(name)
        self.tex.append(tex.float())
        return len(self.names) - 1

    def build(self):
        """``(flat, level_offset, n_textures)``: every mip level of every texture in one ``(M, 3)`` table."""
        level = torch.stack(self.tex)  # (T, 3, S, S)
        flats, offsets, off = [], [], 0
        while True:
            t, _, s, _ = level.shape
            flats.append(level.permute(0, 2, 3, 1).reshape(-1, 3))
            offsets.append(off)
            off += t * s * s
            if s // 2 < self.min_size:
                break
            level = F.avg_pool2d(level, 2)
        return torch.cat(flats).contiguous(), torch.tensor(offsets), len(self.tex)
