"""A small vectorised ray caster in torch for scenes made of axis-aligned textured boxes.

World frame: metres, ``z`` up. Camera frame: OpenCV / 7-Scenes, ``x`` right, ``y`` down, ``z`` forward; a camera
pose is the camera-to-world rotation ``R`` ``(3, 3)`` (columns are the camera axes in world coordinates) and the
camera centre ``C`` ``(3,)``. A pixel ``(u, v)`` sees the ray ``C + t * R @ ((u + .5 - cx) / fx, (v + .5 - cy) / fy, 1)``.

Every ray is tested against every box at once (the slab test, one broadcast over rays x boxes x axes); the
optional *shell* box is a room seen from inside (rays hit its inner faces on the way out). A face is textured by
a mip-mapped trilinear lookup whose level follows the pixel footprint (no shimmering at low resolution), shaded
with Lambert terms from point lights and a directional sun, and fogged towards the sky colour.
Face ids: ``6 * box + 2 * axis + side`` with ``side = 1`` the face at the box's maximum along ``axis``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

# texture (u, v) axes for a face whose normal is along axis 0, 1, 2 (v is "up" on walls)
_UAX = torch.tensor([1, 0, 0])
_VAX = torch.tensor([2, 2, 1])


@dataclass
class Boxes:
    """Axis-aligned boxes with per-face textures. ``lo``/``hi``: ``(B, 3)``; ``tex``: ``(B, 6)`` texture ids;
    ``scale``: ``(B, 6, 2)`` metres per texture period along the face's (u, v) axes (<= 0: stretch the
    texture once over the face); ``tint``: ``(B, 6, 3)`` colour multipliers. ``shell`` is the index of the box
    seen from inside (a room), or -1."""

    lo: Tensor
    hi: Tensor
    tex: Tensor
    scale: Tensor
    tint: Tensor
    shell: int = -1
    names: list = field(default_factory=list)


class BoxBuilder:
    """Collects boxes one at a time: ``add(lo, hi, tex, scale=1.0, tint=1.0, faces=None)``.

    ``tex``/``scale``/``tint`` give every face the same value; ``faces`` maps face names ("-x", "+x", "-y",
    "+y", "-z", "+z") to ``(tex, scale, tint)`` overrides.
    """

    FACES = ["-x", "+x", "-y", "+y", "-z", "+z"]

    def __init__(self):
        self.rows: list = []
        self.shell = -1

    def add(self, name, lo, hi, tex, scale=1.0, tint=(1.0, 1.0, 1.0), faces=None, shell=False) -> int:
        """Add the box ``lo``-``hi`` (corners, 3 numbers each); ``shell``: the room seen from inside. Returns its
        index."""
        lo, hi = [float(v) for v in lo], [float(v) for v in hi]
        if any(a >= b for a, b in zip(lo, hi)):
            raise ValueError(f"box {name!r}: lo {lo} must be below hi {hi}")
        per = []
        for f in self.FACES:
            t, s, c = (faces or {}).get(f, (tex, scale, tint))
            s = (s, s) if not isinstance(s, (tuple, list)) else tuple(s)
            c = (c, c, c) if not isinstance(c, (tuple, list)) else tuple(c)
            per.append((t, s, c))
        if shell:
            self.shell = len(self.rows)
        self.rows.append((name, lo, hi, per))
        return len(self.rows) - 1

    def build(self) -> Boxes:
        """The collected boxes as :class:`Boxes` tensors."""
        return Boxes(
            lo=torch.tensor([r[1] for r in self.rows]),
            hi=torch.tensor([r[2] for r in self.rows]),
            tex=torch.tensor([[p[0] for p in r[3]] for r in self.rows]),
            scale=torch.tensor([[p[1] for p in r[3]] for r in self.rows], dtype=torch.float32),
            tint=torch.tensor([[p[2] for p in r[3]] for r in self.rows], dtype=torch.float32),
            shell=self.shell,
            names=[r[0] for r in self.rows],
        )


@dataclass
class Lighting:
    """``ambient`` light, point ``lights`` ``(L, 4)`` rows ``(x, y, z, intensity)`` with falloff radius
    ``radius`` (m), a ``sun`` direction ``(3,)`` towards the sun with ``sun_intensity``, ``fog`` distance in
    metres (0: none) and the sky colours (``horizon``, ``zenith``) seen by rays that hit nothing."""

    ambient: float = 0.35
    lights: Tensor = field(default_factory=lambda: torch.zeros(0, 4))
    radius: float = 3.0
    sun: Tensor = field(default_factory=lambda: torch.tensor([0.3, 0.5, 0.8]))
    sun_intensity: float = 0.0
    fog: float = 0.0
    horizon: tuple = (0.8, 0.85, 0.9)
    zenith: tuple = (0.35, 0.55, 0.85)


def pixel_rays(width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> Tensor:
    """Camera-frame ray directions ``(H * W, 3)`` (not normalised, z = 1) through pixel centres, row-major."""
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32),
                          indexing="ij")
    return torch.stack([(u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, torch.ones_like(u)], -1).reshape(-1, 3)


def _mirror(i: Tensor, side: Tensor) -> Tensor:
    """Mirrored-repeat texel index: 0, 1, ..., side - 1, side - 1, ..., 0, 0, 1, ... (seamless tiling)."""
    m = torch.remainder(i, 2 * side)
    return torch.where(m >= side, 2 * side - 1 - m, m)


def _sample(atlas, tex: Tensor, s: Tensor, t: Tensor, lod: Tensor) -> Tensor:
    """Trilinear, mirrored-repeat lookup: texture ids ``tex`` (N,), coords ``s, t`` in periods (N,), mip
    level ``lod`` (N,) -> colours (N, 3)."""
    flat, offsets, n_tex, size = atlas
    n_lev = offsets.numel()
    lod = lod.clamp(0, n_lev - 1)
    l0 = lod.floor().long().clamp(max=n_lev - 1)
    l1 = (l0 + 1).clamp(max=n_lev - 1)
    w1 = (lod - l0).unsqueeze(-1)
    out = 0
    for lev, w in ((l0, 1 - w1), (l1, w1)):
        side = torch.full_like(lev, size) >> lev
        sf = side.float()
        x, y = s * sf - 0.5, t * sf - 0.5
        x0f, y0f = x.floor(), y.floor()
        ax, ay = (x - x0f).unsqueeze(-1), (y - y0f).unsqueeze(-1)
        x0, y0 = x0f.long(), y0f.long()
        base = offsets[lev] + tex * side * side
        xa, xb, ya, yb = (_mirror(i, side) for i in (x0, x0 + 1, y0, y0 + 1))
        c = (flat[base + ya * side + xa] * (1 - ax) + flat[base + ya * side + xb] * ax) * (1 - ay) \
            + (flat[base + yb * side + xa] * (1 - ax) + flat[base + yb * side + xb] * ax) * ay
        out = out + w * c
    return out


def cast(boxes: Boxes, atlas, light: Lighting, origins: Tensor, dirs: Tensor, focal: float) -> Tensor:
    """Colours ``(N, 3)`` in [0, 1] seen along rays ``origins`` ``(N, 3)``, ``dirs`` ``(N, 3)`` (unit).

    Args:
        boxes: the scene's :class:`Boxes`.
        atlas: ``TextureAtlas.build()`` plus the base texture size.
        light: the scene's :class:`Lighting`.
        origins: ``(N, 3)`` ray origins (world coordinates).
        dirs: ``(N, 3)`` unit ray directions.
        focal: focal length in pixels; with the hit distance it sets the mip level.

    Returns:
        ``(N, 3)`` colours in [0, 1].

    One vectorised kernel (ray-box slabs, nearest hit, face texture coordinates, lookup, lighting, fog, sky) kept in
    one piece so that the order of its tensor operations reads top to bottom; it is the stated exception to the
    project's 60-line bound on functions.
    """
    n = dirs.shape[0]
    d = torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
    inv = 1.0 / d
    solid = torch.ones(boxes.lo.shape[0], dtype=torch.bool)
    if boxes.shell >= 0:
        solid[boxes.shell] = False
    sid = solid.nonzero().squeeze(1)
    if len(sid):  # slab test, all rays x all solid boxes at once: (N, B, 3)
        oi = -(origins * inv)[:, None]  # t = (plane - o) / d = plane * inv - o * inv, one fused pass per bound
        t0 = torch.addcmul(oi, boxes.lo[sid][None], inv[:, None])
        t1 = torch.addcmul(oi, boxes.hi[sid][None], inv[:, None])
        tnear, axis = torch.minimum(t0, t1).max(-1)
        tfar = torch.maximum(t0, t1).amin(-1)
        del t0, t1
        tnear = torch.where((tnear <= tfar) & (tnear > 1e-4), tnear, torch.full_like(tnear, float("inf")))
        t, k = tnear.min(-1)
        box = sid[k]
        axis = axis.gather(1, k[:, None]).squeeze(1)
    else:  # an empty room: only its shell can be hit
        t = torch.full((n,), float("inf"))
        box = torch.zeros(n, dtype=torch.long)
        axis = torch.zeros(n, dtype=torch.long)
    if boxes.shell >= 0:  # the room seen from inside: rays leave through the nearest inner face
        s0 = (boxes.lo[boxes.shell] - origins) * inv
        s1 = (boxes.hi[boxes.shell] - origins) * inv
        ts, axs = torch.maximum(s0, s1).min(-1)
        use = ts < t
        t = torch.where(use, ts, t)
        box = torch.where(use, torch.full_like(box, boxes.shell), box)
        axis = torch.where(use, axs, axis)
    hit = torch.isfinite(t)
    t = torch.where(hit, t, torch.zeros_like(t))
    box = torch.where(hit, box, torch.zeros_like(box))
    p = origins + t[:, None] * dirs
    da = dirs.gather(1, axis[:, None]).squeeze(1)
    sign = torch.where(da > 0, -1.0, 1.0)  # the normal faces the ray
    side = (da < 0).long()
    side = torch.where(box == boxes.shell, 1 - side, side) if boxes.shell >= 0 else side
    face = box * 6 + axis * 2 + side
    tex = boxes.tex.reshape(-1)[face]
    scale = boxes.scale.reshape(-1, 2)[face]
    tint = boxes.tint.reshape(-1, 3)[face]
    lo, hi = boxes.lo[box], boxes.hi[box]
    ua, va = _UAX[axis], _VAX[axis]
    local = p - lo
    ext = hi - lo
    u = local.gather(1, ua[:, None]).squeeze(1)
    v = local.gather(1, va[:, None]).squeeze(1)
    eu = ext.gather(1, ua[:, None]).squeeze(1)
    ev = ext.gather(1, va[:, None]).squeeze(1)
    # seen from outside, wall textures read left-right; on faces seen from above (box tops, the floor) u runs
    # along +x and v along +y, a mirror image of the texture (kept: the committed scenes' pixels depend on it)
    flip = ((axis == 0) & (sign < 0)) | ((axis == 1) & (sign > 0))
    u = torch.where(flip, eu - u, u)
    v = torch.where(axis < 2, ev - v, v)  # image rows run downwards on walls
    su = torch.where(scale[:, 0] > 0, scale[:, 0], eu)
    sv = torch.where(scale[:, 1] > 0, scale[:, 1], ev)
    cosang = da.abs().clamp(min=0.08)
    texels = t / focal / cosang * atlas[3] / torch.minimum(su, sv)
    lod = torch.log2(texels.clamp(min=1.0))
    col = _sample(atlas, tex, u / su, v / sv, lod) * tint
    normal = torch.zeros(n, 3).scatter_(1, axis[:, None], sign[:, None])
    shade = torch.full((n,), light.ambient)
    for lx, ly, lz, li in light.lights.tolist():
        L = torch.tensor([lx, ly, lz]) - p
        dist2 = (L * L).sum(-1)
        lam = ((normal * L).sum(-1) / dist2.sqrt().clamp(min=1e-6)).clamp(min=0)
        shade = shade + li * lam / (1 + dist2 / light.radius**2)
    if light.sun_intensity > 0:
        sun = light.sun / light.sun.norm()
        shade = shade + light.sun_intensity * (normal * sun).sum(-1).clamp(min=0)
    col = col * shade[:, None]
    hz = dirs[:, 2].clamp(0, 1)[:, None]
    sky = torch.tensor(light.horizon) * (1 - hz) + torch.tensor(light.zenith) * hz
    if light.fog > 0:
        f = torch.exp(-t / light.fog)[:, None]
        col = col * f + sky * (1 - f)
    col = torch.where(hit[:, None], col, sky)
    return col.clamp(0, 1)


def render(boxes: Boxes, atlas, light: Lighting, R: Tensor, C: Tensor, cam_rays: Tensor, focal: float,
           chunk: int = 1 << 15) -> Tensor:
    """Render ``F`` views: ``R`` ``(F, 3, 3)`` camera-to-world, ``C`` ``(F, 3)`` centres, ``cam_rays`` ``(P, 3)``
    from :func:`pixel_rays` -> colours ``(F, P, 3)``. Rays go through :func:`cast` in chunks of ``chunk``."""
    d = (R[:, None, :, :] * cam_rays[None, :, None, :]).sum(-1)  # (F, P, 3), elementwise: deterministic
    d = d / d.norm(dim=-1, keepdim=True)
    o = C[:, None, :].expand_as(d)
    d, o = d.reshape(-1, 3), o.reshape(-1, 3)
    out = torch.empty_like(d)
    for i in range(0, d.shape[0], chunk):
        out[i:i + chunk] = cast(boxes, atlas, light, o[i:i + chunk], d[i:i + chunk], focal)
    return out.reshape(R.shape[0], cam_rays.shape[0], 3)
