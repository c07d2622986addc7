"""The pretraining family: rendered rooms and streets that share no layout and no camera path with the
evaluation scenes, the course's stand-in for ImageNet (nothing is downloaded).

``FamilyScene("indoor", index=3).ensure()`` renders member 3 of the family with the same ray caster, camera
model, trajectories, blur, exposure drift and noise as :class:`rgsiam.data.SyntheticScene`, and writes it in the
same dataset layout (7-Scenes for indoor, Cambridge for outdoor), so every loader and transform works on it.
What differs from the evaluation scenes is the world and the walk:

* **layout**: each indoor member is a room of its own size (3.2-6 x 2.6-4.8 x 2.3-3 m; the evaluation room is
  4 x 3 x 2.5) with a table at a random place, 3-6 pieces of furniture at random places along random walls,
  2-5 posters and 1-3 lights; each outdoor member is a street of its own length (35-70 m) and width with its
  own building widths, heights, facades, signs and street ends;
* **camera paths**: drawn from random streams seeded ``10_000 + index`` (which the evaluation scenes, seeded 0,
  1, 2, ..., never use; indoor member ``i`` and outdoor member ``i`` share the seed, in different worlds) in
  the member's own free space, so no trajectory repeats one of the evaluation scenes'.

Texture overlap: the photographs are the same bundled files (:data:`rgsiam.data.textures.PHOTOS`: brick,
grass, gravel, camera, astronaut, coffee, chelsea, rocket, motorcycle, color, grace_hopper), with other tints,
on other objects and at other places (a street's windows reflect them untinted, as the evaluation street's do,
behind glass of the member's own tint); every procedural texture (wood, plaster, stripes, tiles, facade modules)
is drawn with a seed and colours of the member's own, so none of them is pixel-identical to the evaluation
scenes'. A pretrained backbone can thus have seen the poster photographs, never the evaluation room or street.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import torch

from . import scenes
from .render import BoxBuilder, Lighting
from .synthetic import SyntheticScene
from .textures import PHOTOS, TextureAtlas, facade, photo, plaster, stripes, tiles, wood

__all__ = ["FamilyScene", "family", "FAMILY_VERSION", "FAMILY_SEED"]

FAMILY_VERSION = 1  # bump when a family builder changes, so stale members on disk are regenerated
FAMILY_SEED = 10_000  # member i uses seed FAMILY_SEED + i: disjoint from the evaluation scenes' seeds 0, 1, ...
# a member is smaller than an evaluation scene: more members, fewer frames each, gives more layouts per second
_SIZES = {"indoor": dict(sequences=2, frames=200, test_sequences=[2]),
          "outdoor": dict(sequences=2, frames=120, test_sequences=[2])}

def _tint(rng, lo=0.55, hi=1.0):
    return tuple(float(v) for v in rng.uniform(lo, hi, 3))

def _texture_pool(at: TextureAtlas, rng, S: int, ts: int) -> dict[str, list[int]]:
    """Texture ids by role, every procedural one with the member's seed ``ts`` and colours drawn from ``rng``."""
    pool = {"wall": [], "floor": [], "furniture": [], "poster": []}
    for k in range(3):
        pool["wall"].append(at.add(f"plaster{k}", plaster(S, ts + k, tint=_tint(rng, 0.6, 1.0))))
    pool["wall"].append(at.add("stripes", stripes(S, int(rng.randint(4, 14)), ts + 3, c1=_tint(rng), c2=_tint(rng))))
    pool["wall"].append(at.add("brick", photo("brick", S, tint=_tint(rng, 0.5, 1.0))))
    pool["floor"].append(at.add("floor_wood", wood(S, ts + 4, tint=_tint(rng, 0.35, 0.8))))
    pool["floor"].append(at.add("floor_tiles", tiles(S, int(rng.randint(3, 8)), ts + 5, c1=_tint(rng), c2=_tint(rng, 0.2, 0.6))))
    pool["floor"].append(at.add("floor_gravel", photo("gravel", S, tint=_tint(rng, 0.5, 0.9))))
    for k in range(3):
        pool["furniture"].append(at.add(f"wood{k}", wood(S, ts + 6 + k, tint=_tint(rng, 0.2, 0.75))))
    pool["furniture"].append(at.add("fur_tiles", tiles(S, int(rng.randint(2, 6)), ts + 9, c1=_tint(rng), c2=_tint(rng))))
    pool["furniture"].append(at.add("fur_grass", photo("grass", S, tint=_tint(rng, 0.4, 0.9))))
    for name in PHOTOS:
        pool["poster"].append(at.add(f"photo_{name}", photo(name, S, tint=_tint(rng, 0.8, 1.0))))
    return pool

def build_family_indoor(p: dict, seed: int):
    """A random room: ``(boxes, atlas, lighting, free, look)`` as :func:`rgsiam.data.scenes.build_indoor`."""
    rng = np.random.RandomState([seed, 99])
    S = p["texture_size"]
    W, D, H = rng.uniform(3.2, 6.0), rng.uniform(2.6, 4.8), rng.uniform(2.3, 3.0)
    at = TextureAtlas(S)
    pool = _texture_pool(at, rng, S, ts=1000 + 50 * seed)
    pick = lambda role: int(rng.choice(pool[role]))  # noqa: E731
    b = BoxBuilder()
    walls = {f: (pick("wall"), float(rng.uniform(0.8, 1.6)), 1.0) for f in ("-x", "+x", "-y", "+y")}
    b.add("room", (0, 0, 0), (W, D, H), pick("wall"), 1.2, shell=True,
          faces={**walls, "-z": (pick("floor"), float(rng.uniform(1.0, 2.0)), 1.0),
                 "+z": (pool["wall"][0], 2.0, 1.0)})
    tw, td, th = rng.uniform(0.6, 1.6), rng.uniform(0.5, 1.0), rng.uniform(0.55, 0.9)
    tx = rng.uniform(min(1.3, W / 2), max(W - 1.3, W / 2)) if W > 2.6 else W / 2
    ty = rng.uniform(min(1.2, D / 2), max(D - 1.2, D / 2)) if D > 2.4 else D / 2
    t_lo, t_hi = (tx - tw / 2, ty - td / 2, 0.0), (tx + tw / 2, ty + td / 2, th)
    b.add("table", t_lo, t_hi, pick("furniture"), 0.6, faces={"+z": (pick("furniture"), 0.8, 1.0)})
    for k in range(int(rng.randint(1, 4))):  # things on the table
        w, d, h = rng.uniform(0.1, 0.35, 3)
        x0, y0 = rng.uniform(t_lo[0], t_hi[0] - w), rng.uniform(t_lo[1], t_hi[1] - d)
        b.add(f"object{k}", (x0, y0, th), (x0 + w, y0 + d, th + h), pick("poster"), 0.0)
    for k in range(int(rng.randint(3, 7))):  # furniture along the walls: tall ones stay within the wall margin
        tall = rng.rand() < 0.5
        w, h = rng.uniform(0.4, 1.2), (rng.uniform(1.2, 2.0) if tall else rng.uniform(0.3, 1.0))
        d = rng.uniform(0.25, 0.45) if tall else rng.uniform(0.3, 0.8)
        wall = int(rng.randint(4))
        along = W if wall < 2 else D
        s = rng.uniform(0.05, max(0.06, along - w - 0.05))
        if wall < 2:
            y0 = 0.02 if wall == 0 else D - d - 0.02
            lo, hi = (s, y0, 0.0), (s + w, y0 + d, h)
        else:
            x0 = 0.02 if wall == 2 else W - d - 0.02
            lo, hi = (x0, s, 0.0), (x0 + d, s + w, h)
        b.add(f"furniture{k}", lo, hi, pick("furniture"), float(rng.uniform(0.4, 0.8)))
    for k in range(int(rng.randint(2, 6))):  # posters: a thin box against a wall, the photo on its inner face
        pw, ph, z0, wall = rng.uniform(0.4, 1.0), rng.uniform(0.4, 0.8), rng.uniform(1.0, 1.6), int(rng.randint(4))
        along = W if wall < 2 else D
        s = rng.uniform(0.1, max(0.11, along - pw - 0.1))
        th_ = 0.02
        if wall < 2:
            y0, face = (0.0, "+y") if wall == 0 else (D - th_, "-y")
            lo, hi = (s, y0, z0), (s + pw, y0 + th_, z0 + ph)
        else:
            x0, face = (0.0, "+x") if wall == 2 else (W - th_, "-x")
            lo, hi = (x0, s, z0), (x0 + th_, s + pw, z0 + ph)
        b.add(f"poster{k}", lo, hi, pick("furniture"), 1.0, faces={face: (pick("poster"), 0.0, 1.0)})
    n_l = int(rng.randint(1, 4))
    lights = torch.tensor([[rng.uniform(0.5, W - 0.5), rng.uniform(0.5, D - 0.5), H - 0.2, rng.uniform(0.4, 0.7)]
                           for _ in range(n_l)], dtype=torch.float32)
    light = Lighting(ambient=float(rng.uniform(0.35, 0.55)), lights=lights, radius=float(rng.uniform(2.0, 3.5)),
                     fog=p.get("fog", 0.0))
    m, o, g = p["wall_margin"], p["orbit_margin"], p["look_spread"]
    keep_out = (np.array([t_lo[0] - o, t_lo[1] - o, -1.0]), np.array([t_hi[0] + o, t_hi[1] + o, 9.0]))
    free = (np.array([m, m, p["eye_height"][0]]), np.array([W - m, D - m, p["eye_height"][1]]), keep_out)
    look = (np.array([t_lo[0] - g, t_lo[1] - g, p["look_height"][0]]),
            np.array([t_hi[0] + g, t_hi[1] + g, p["look_height"][1]]))
    return b.build(), at, light, free, look

def build_family_outdoor(p: dict, seed: int):
    """A random street along ``x``: ``(boxes, atlas, lighting, free, None)`` as
    :func:`rgsiam.data.scenes.build_outdoor`; its length and half width are drawn here and written into ``p``."""
    rng = np.random.RandomState([seed, 98])
    S, ts = p["texture_size"], 1000 + 50 * seed
    L, hw = p["street_length"], p["half_width"]
    at = TextureAtlas(S)
    ground = at.add("ground", photo("gravel", S, tint=_tint(rng, 0.35, 0.6)))
    pave = at.add("pavement", tiles(S, int(rng.randint(3, 7)), ts, c1=_tint(rng, 0.55, 0.8), c2=_tint(rng, 0.45, 0.7)))
    roof = at.add("roof", plaster(S, ts + 1, tint=_tint(rng, 0.35, 0.6)))
    photos = list(PHOTOS)
    n_designs = int(rng.randint(4, 9))
    designs = []
    for i in range(n_designs):
        base = rng.choice(["brick", "gravel", "plaster"])
        tint = _tint(rng, 0.5, 1.0)
        wall = plaster(S, ts + 10 + i, tint) if base == "plaster" else photo(str(base), S, tint)
        module = facade(S, ts + 30 + i, wall, cols=int(rng.randint(2, 5)), rows=int(rng.randint(2, 4)),
                        glass=_tint(rng, 0.15, 0.45), frame=_tint(rng, 0.6, 0.95),
                        reflection=photo(str(rng.choice(photos)), S))
        designs.append((at.add(f"wall{i}", wall), at.add(f"module{i}", module)))
    signs = [at.add(f"sign_{n}", photo(n, S, tint=_tint(rng, 0.8, 1.0))) for n in photos]
    b = BoxBuilder()
    b.add("ground", (-40, -40, -0.1), (L + 40, 40, 0.0), ground, 3.0)
    for side in (-1, 1):
        y0, y1 = sorted((side * (hw - 2.0), side * hw))
        b.add(f"sidewalk{side:+d}", (-5, y0, 0.0), (L + 5, y1, 0.15), pave, 2.0)
    k = 0
    for side in (-1, 1):
        x = -5.0 - rng.uniform(0, 4)
        while x < L + 5:
            w, h, depth = rng.uniform(5, 13), rng.uniform(6, 18), rng.uniform(5, 10)
            y0, y1 = sorted((side * hw, side * (hw + depth)))
            front = "-y" if side > 0 else "+y"
            wall_t, module_t = designs[int(rng.randint(n_designs))]
            b.add(f"building{k}", (x, y0, 0.0), (x + w - rng.uniform(0.1, 1.0), y1, h), wall_t, 3.0,
                  faces={front: (module_t, (float(rng.uniform(3, 5)), float(rng.uniform(4, 7))), 1.0),
                         "+z": (roof, 4.0, 1.0)})
            if rng.rand() < 0.4:
                sy0, sy1 = sorted((side * (hw - 0.05), side * hw))
                sx = x + rng.uniform(0.5, max(0.6, w - 3.0))
                b.add(f"sign{k}", (sx, sy0, rng.uniform(2.8, 3.6)), (sx + rng.uniform(1.2, 2.5), sy1, 4.4), roof, 1.0,
                      faces={front: (int(rng.choice(signs)), 0.0, 1.0)})
            x += w
            k += 1
    for end, x0 in (("start", -rng.uniform(8, 15)), ("end", L + rng.uniform(8, 15))):  # the street's two ends
        tall, (wall_t, module_t) = rng.rand() < 0.5, designs[int(rng.randint(n_designs))]
        h = rng.uniform(12, 26) if tall else rng.uniform(1.0, 3.0)
        lo, hi = (x0 - 10, -15, 0) if end == "start" else (x0, -15, 0), (x0, 15, h) if end == "start" else (x0 + 10, 15, h)
        face = "+x" if end == "start" else "-x"
        b.add(f"{end}_block", lo, hi, wall_t, 3.0, faces={face: (module_t, (6.0, 8.0), 1.0)})
    sun = torch.tensor([rng.uniform(-0.7, 0.7), rng.uniform(-0.8, 0.8), rng.uniform(0.5, 0.9)], dtype=torch.float32)
    light = Lighting(ambient=float(rng.uniform(0.4, 0.6)), sun=sun, sun_intensity=float(rng.uniform(0.4, 0.7)),
                     fog=p.get("fog", 120.0))
    free = (np.array([3.0, -(hw - 1.5), p["eye_height"][0]]), np.array([L - 3.0, hw - 1.5, p["eye_height"][1]]))
    return b.build(), at, light, free, None

def _street_size(index: int) -> dict:
    rng = np.random.RandomState([FAMILY_SEED + index, 97])
    return dict(street_length=round(float(rng.uniform(35, 70)), 2), half_width=round(float(rng.uniform(4.5, 8.0)), 2))

class FamilyScene(SyntheticScene):
    """Member ``index`` (0, 1, ...) of the pretraining family, ``kind`` "indoor" or "outdoor".

    Rendered like the ``cpu`` evaluation scene of that kind (same resolution, intrinsics, frame rate, speed,
    blur and noise) with ``overrides`` of any :data:`rgsiam.data.synthetic.PRESETS` key; by default 2 sequences
    of 200 (indoor) or 120 (outdoor) frames. Deterministic: the same index and overrides give the same PNGs.
    ``dataset(split)`` works as for a :class:`SyntheticScene`; :func:`family` lists members.
    """

    def __init__(self, kind: str = "indoor", index: int = 0, **overrides):
        if kind not in ("indoor", "outdoor"):
            raise ValueError(f"family kind must be 'indoor' or 'outdoor', got {kind!r}")
        if not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"family index must be an int >= 0, got {index!r}")
        if kind == "indoor" and "room" in overrides:  # the builder draws each room's size from its seed
            raise ValueError("a family room draws its own size; the 'room' override is not used, leave it out")
        sizes = dict(_SIZES[kind], **(_street_size(int(index)) if kind == "outdoor" else {}))
        super().__init__(kind, "cpu", seed=FAMILY_SEED + int(index), aliasing="none", **{**sizes, **overrides})
        self.index = int(index)
        key = json.dumps({"family": FAMILY_VERSION, "kind": kind, "seed": self.seed, "params": self.params},
                         sort_keys=True)
        self.name = f"family-{kind}-{self.index:03d}-{hashlib.sha1(key.encode()).hexdigest()[:8]}"

    def __repr__(self) -> str:
        return f"FamilyScene({self.kind!r}, index={self.index}) -> {self.name}"

    def _meta(self) -> dict:
        meta = super()._meta()
        meta.update(generator="rgsiam.data.family", family_version=FAMILY_VERSION, family_index=self.index)
        return meta

    def is_valid(self, path) -> bool:
        if not super().is_valid(path):
            return False
        return json.loads((path / "scene.json").read_text()).get("family_version") == FAMILY_VERSION

    def trajectories(self):
        """Per sequence ``(C (n, 3), ypr (n, 3))`` in this member's own world, from its own random streams."""
        p = self.params
        if self.kind == "indoor":
            self._world = build_family_indoor(p, self.seed)
            walk = scenes.indoor_trajectory
        else:
            self._world = build_family_outdoor(p, self.seed)
            walk = scenes.outdoor_trajectory
        _, _, _, free, look = self._world
        return [walk(np.random.RandomState([self.seed, s, 5]), p["frames"], p, free, look)
                for s in range(1, p["sequences"] + 1)]

def family(n_indoor: int = 6, n_outdoor: int = 2, **overrides) -> list[FamilyScene]:
    """The first ``n_indoor`` indoor and ``n_outdoor`` outdoor members (``overrides`` apply to all)."""
    if n_indoor < 0 or n_outdoor < 0 or n_indoor + n_outdoor == 0:
        raise ValueError(f"need at least one member; got n_indoor={n_indoor}, n_outdoor={n_outdoor}")
    return ([FamilyScene("indoor", i, **overrides) for i in range(n_indoor)]
            + [FamilyScene("outdoor", i, **overrides) for i in range(n_outdoor)])
