"""Scene layouts (an indoor room, an outdoor street) and hand-held camera trajectories for the synthetic data.

World frame: metres, ``z`` up, floor / street at ``z = 0``. Both builders return ``(boxes, atlas, lighting,
free, look)`` where ``free`` is the ``(lo, hi)`` box the camera centre moves in and ``look`` the box its gaze
target moves in. Perceptual aliasing (the failure the paper's MDLoss targets) is set by ``aliasing``:

indoor (a 4 x 3 x 2.5 m room, like 7-Scenes' Red Kitchen)
  ``none``   every poster, cabinet, box and wall has its own texture.
  ``low``    one duplicate: the same poster hangs on the two long walls.
  ``medium`` the same poster on three walls, two identical cabinets in opposite corners, identical floor
             boxes, opposite walls share their texture. Views of the duplicates look alike from distinct poses.
  ``high``   the room is symmetric under a 180 degree turn about its centre (every object has a rotated twin,
             all walls alike); only one small poster breaks the symmetry, so many views have a near-identical
             twin seen from a pose about 2 m and 180 degrees away.
outdoor (a street of facades, 30-60 m long, like Cambridge Landmarks)
  ``none``   every building has its own facade module (wall, window grid, glass) and shop sign.
  ``low``    two buildings share a facade and sign.
  ``medium`` facades alternate between two modules along both sides, the same sign every third building.
  ``high``   every building is identical (module, width, height); only the street ends differ.
Within a facade the window module repeats, as on real streets, at every setting.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .render import BoxBuilder, Lighting
from .textures import TextureAtlas, facade, photo, plaster, stripes, tiles, value_noise, wood

ALIASING = ("none", "low", "medium", "high")


def _check_aliasing(aliasing: str) -> None:
    if aliasing not in ALIASING:
        raise ValueError(f"aliasing must be one of {ALIASING}, got {aliasing!r}")


def _cardboard(size, seed):
    n = value_noise(size, seed)
    return ((0.75 + 0.25 * n)[None] * torch.tensor([0.7, 0.55, 0.35])[:, None, None]).clamp(0, 1)


def build_indoor(p: dict, aliasing: str, seed: int):
    """Room ``p["room"]`` = (W, D, H) metres with a table, cabinets, a sideboard, posters, boxes, a rug."""
    _check_aliasing(aliasing)
    W, D, H = p["room"]
    at, T, walls, posters, fronts, floor_boxes = _indoor_textures(p["texture_size"], aliasing)
    b = BoxBuilder()
    wall_scale = 1.2
    b.add("room", (0, 0, 0), (W, D, H), T["plaster"], wall_scale, faces={
        "-y": (T[walls[0]], wall_scale, 1.0), "+y": (T[walls[1]], wall_scale, 1.0),
        "-x": (T[walls[2]], wall_scale, 1.0), "+x": (T[walls[3]], wall_scale, 1.0),
        "-z": (T["floor"], 1.5, 1.0), "+z": (T["ceiling"], 2.0, 1.0)}, shell=True)
    cx, cy = W / 2, D / 2
    _add_indoor_objects(b, _indoor_objects(W, D, H, T, posters, fronts, floor_boxes, aliasing), W, D, aliasing)
    light = Lighting(ambient=0.45, lights=torch.tensor([[W * 0.3, cy, H - 0.2, 0.55], [W * 0.7, cy, H - 0.2, 0.55]]),
                     radius=2.5, fog=p.get("fog", 0.0))
    m, o, g = p["wall_margin"], p["orbit_margin"], p["look_spread"]
    # the camera walks around the table (kept out of the table's footprint grown by ``orbit_margin``) and looks
    # at a gaze target near the table, like the hand-held sweeps around a desk of 7-Scenes
    keep_out = (np.array([cx - 0.6 - o, cy - 0.4 - o, -1.0]), np.array([cx + 0.6 + o, cy + 0.4 + o, 9.0]))
    free = (np.array([m, m, p["eye_height"][0]]), np.array([W - m, D - m, p["eye_height"][1]]), keep_out)
    look = (np.array([cx - 0.6 - g, cy - 0.4 - g, p["look_height"][0]]),
            np.array([cx + 0.6 + g, cy + 0.4 + g, p["look_height"][1]]))
    return b.build(), at, light, free, look


def _indoor_textures(S: int, aliasing: str):
    """The room's texture atlas ``(at, T)`` and, per aliasing level, the wall, poster, cabinet-front and floor-box
    texture names. Textures do not depend on the seed (the same room, other captures)."""
    ts = 0
    at = TextureAtlas(S)
    T = {
        "wood": at.add("wood", wood(S, ts + 1)),
        "wood_dark": at.add("wood_dark", wood(S, ts + 2, tint=(0.35, 0.22, 0.12))),
        "floor": at.add("floor", wood(S, ts + 10, tint=(0.72, 0.62, 0.48))),
        "plaster": at.add("plaster", plaster(S, ts + 3)),
        "plaster_green": at.add("plaster_green", plaster(S, ts + 4, tint=(0.72, 0.85, 0.72))),
        "stripes": at.add("stripes", stripes(S, 8, ts + 5)),
        "brick": at.add("brick", photo("brick", S, tint=(0.95, 0.6, 0.5))),
        "ceiling": at.add("ceiling", plaster(S, ts + 6, tint=(0.95, 0.95, 0.95))),
        "tiles": at.add("tiles", tiles(S, 4, ts + 7)),
        "rug": at.add("rug", photo("grass", S, tint=(0.55, 0.35, 0.45))),
        "cardboard": at.add("cardboard", _cardboard(S, ts + 8)),
        "gravel": at.add("gravel", photo("gravel", S, tint=(0.8, 0.8, 0.85))),
        "lamp": at.add("lamp", plaster(S, ts + 9, tint=(1.0, 1.0, 0.9))),
    }
    for name in ("astronaut", "chelsea", "grace_hopper", "rocket", "coffee", "camera", "motorcycle", "color"):
        T[name] = at.add(name, photo(name, S))
    posters = {"none": ["astronaut", "chelsea", "grace_hopper", "rocket"],
               "low": ["astronaut", "astronaut", "grace_hopper", "rocket"],
               "medium": ["coffee", "coffee", "coffee", "rocket"],
               "high": ["coffee", "coffee", "coffee", "coffee"]}[aliasing]
    walls = {"none": ["plaster", "stripes", "brick", "plaster_green"],
             "low": ["plaster", "stripes", "brick", "plaster_green"],
             "medium": ["plaster", "plaster", "stripes", "stripes"],
             "high": ["stripes"] * 4}[aliasing]
    same = aliasing in ("medium", "high")
    fronts = ["tiles", "tiles"] if same else ["tiles", "camera"]
    floor_boxes = ["cardboard", "cardboard"] if same else ["cardboard", "gravel"]
    return at, T, walls, posters, fronts, floor_boxes


def _indoor_objects(W, D, H, T, posters, fronts, floor_boxes, aliasing) -> list:
    """The furniture as ``(name, lo, hi, tex, scale, faces, twin)`` rows; ``twin``: add a 180-degree copy when
    aliasing is "high"."""
    objs = []

    def obj(name, lo, hi, tex, scale=1.0, faces=None, twin=False):
        objs.append((name, lo, hi, tex, scale, faces, twin))

    cx, cy = W / 2, D / 2
    obj("rug", (cx - 1.0, cy - 0.7, 0), (cx + 1.0, cy + 0.7, 0.01), T["rug"], 0.8)
    obj("table", (cx - 0.6, cy - 0.4, 0), (cx + 0.6, cy + 0.4, 0.75), T["wood_dark"], 0.6,
        faces={"+z": (T["wood"], 0.8, 1.0)})
    obj("book", (cx - 0.4, cy - 0.25, 0.75), (cx - 0.1, cy - 0.05, 0.85), T["motorcycle"], 0.0, twin=True)
    obj("mug_box", (cx + 0.2, cy + 0.05, 0.75), (cx + 0.4, cy + 0.25, 1.0), T["color"], 0.0, twin=True)
    cab = {"+y": (T[fronts[0]], 0.0, 1.0)}
    obj("cabinet1", (0.05, 0.05, 0), (0.85, 0.45, 1.6), T["wood"], 0.7, faces=cab)
    obj("cabinet2", (W - 0.85, D - 0.45, 0), (W - 0.05, D - 0.05, 1.6), T["wood"], 0.7,
        faces={"-y": (T[fronts[1]], 0.0, 1.0)})
    obj("sideboard", (W - 0.4, cy - 0.5, 0), (W - 0.05, cy + 0.5, 0.9), T["wood_dark"], 0.5,
        faces={"-x": (T["tiles"], 0.5, 1.0)}, twin=True)
    obj("box1", (0.2, D - 0.7, 0), (0.6, D - 0.3, 0.4), T[floor_boxes[0]], 0.4)
    obj("box2", (W - 0.6, 0.3, 0), (W - 0.2, 0.7, 0.4), T[floor_boxes[1]], 0.4)
    obj("lamp", (cx - 0.1, cy - 0.1, H - 0.1), (cx + 0.1, cy + 0.1, H), T["lamp"], 1.0)
    pz0, pz1, th = 1.2, 1.9, 0.02
    obj("poster_y0", (cx - 0.45, 0.0, pz0), (cx + 0.45, th, pz1), T["wood_dark"], 1.0,
        faces={"+y": (T[posters[0]], 0.0, 1.0)})
    obj("poster_yD", (cx - 0.45, D - th, pz0), (cx + 0.45, D, pz1), T["wood_dark"], 1.0,
        faces={"-y": (T[posters[1]], 0.0, 1.0)})
    obj("poster_x0", (0.0, cy - 0.45, pz0), (th, cy + 0.45, pz1), T["wood_dark"], 1.0,
        faces={"+x": (T[posters[2]], 0.0, 1.0)})
    obj("poster_xW", (W - th, cy - 0.45, pz0 + 0.1), (W, cy + 0.45, pz1 + 0.1), T["wood_dark"], 1.0,
        faces={"-x": (T[posters[3]], 0.0, 1.0)})
    if aliasing == "high":  # the one landmark that breaks the symmetry
        obj("landmark", (W - 1.2, 0.0, 1.3), (W - 0.9, th, 1.7), T["wood_dark"], 1.0,
            faces={"+y": (T["rocket"], 0.0, 1.0)})
    return objs


def _add_indoor_objects(b, objs: list, W: float, D: float, aliasing: str) -> None:
    """Add the furniture rows to the box builder, each twin rotated 180 degrees about the room's centre."""
    swap = {"-x": "+x", "+x": "-x", "-y": "+y", "+y": "-y", "-z": "-z", "+z": "+z"}
    for name, lo, hi, tex, scale, faces, twin in objs:
        b.add(name, lo, hi, tex, scale, faces=faces)
        if twin and aliasing == "high":
            b.add(name + "_twin", (W - hi[0], D - hi[1], lo[2]), (W - lo[0], D - lo[1], hi[2]), tex, scale,
                  faces={swap[k]: v for k, v in (faces or {}).items()})


def build_outdoor(p: dict, aliasing: str, seed: int):
    """A street along ``x`` from 0 to ``p["street_length"]``, building fronts at ``y = +-p["half_width"]``."""
    _check_aliasing(aliasing)
    L, hw = p["street_length"], p["half_width"]
    rng = np.random.RandomState(seed + 17)  # building sizes depend on the seed; textures do not
    at, T, design_tex, signs = _outdoor_textures(p["texture_size"])
    b = BoxBuilder()
    b.add("ground", (-40, -40, -0.1), (L + 40, 40, 0.0), T["asphalt"], 3.0)
    for side in (-1, 1):
        y0, y1 = sorted((side * (hw - 2.0), side * hw))
        b.add(f"sidewalk{side:+d}", (-5, y0, 0.0), (L + 5, y1, 0.15), T["pavement"], 2.0)
    _add_buildings(b, rng, L, hw, aliasing, design_tex, signs, T)
    # distinct street ends: a tall "church" at x < 0 and a park with a low wall at x > L
    church_wall, church_module = design_tex(0)
    b.add("church", (-25, -12, 0), (-8, 12, 24), church_wall, 3.0,
          faces={"+x": (church_module, (6.0, 8.0), (0.9, 0.9, 1.0))})
    b.add("park_wall", (L + 12, -20, 0), (L + 13, 20, 1.2), design_tex(3)[0], 2.0)
    b.add("park", (L + 6, -20, 0.0), (L + 12, 20, 0.02), T["grass"], 2.0)
    b.add("rocket_sign", (L + 11.9, -2, 1.2), (L + 12, 2, 4.2), T["roof"], 1.0, faces={"-x": (T["rocket"], 0.0, 1.0)})
    light = Lighting(ambient=0.5, sun=torch.tensor([0.4, -0.6, 0.7]), sun_intensity=0.6, fog=p.get("fog", 120.0))
    free = (np.array([3.0, -(hw - 1.5), p["eye_height"][0]]), np.array([L - 3.0, hw - 1.5, p["eye_height"][1]]))
    return b.build(), at, light, free, None


def _outdoor_textures(S: int):
    """The street's atlas ``(at, T)``, ``design_tex(i)`` (facade design ``i``'s wall and window-module
    textures, added to the atlas on first use) and the sign photographs."""
    ts = 0
    at = TextureAtlas(S)
    T = {"asphalt": at.add("asphalt", photo("gravel", S, tint=(0.45, 0.45, 0.48))),
         "pavement": at.add("pavement", tiles(S, 4, ts + 3, c1=(0.7, 0.68, 0.64), c2=(0.6, 0.58, 0.55))),
         "roof": at.add("roof", plaster(S, ts + 4, tint=(0.5, 0.45, 0.42))),
         "grass": at.add("grass", photo("grass", S, tint=(0.45, 0.7, 0.35)))}
    walls = [("brick", (0.9, 0.55, 0.45)), ("brick", (0.95, 0.85, 0.6)), ("plaster", (0.85, 0.82, 0.75)),
             ("gravel", (0.8, 0.78, 0.7)), ("brick", (0.7, 0.7, 0.75)), ("plaster", (0.7, 0.8, 0.85))]
    refl = ["astronaut", "coffee", "chelsea", "grace_hopper", "camera", "motorcycle"]
    signs = ["astronaut", "coffee", "chelsea", "grace_hopper", "camera", "motorcycle", "color", "rocket"]
    designs: dict = {}

    def design_tex(i):
        """Facade design ``i``: wall photo and tint, window grid, glass colour and reflection all vary with i."""
        if i not in designs:
            wname, tint = walls[i % len(walls)]
            tint = tuple(min(1.0, c * (1.0 + 0.15 * math.sin(1.7 * i + j))) for j, c in enumerate(tint))
            wall = photo(wname, S, tint) if wname != "plaster" else plaster(S, ts + 30 + i, tint)
            designs[i] = (at.add(f"wall{i}", wall),
                          at.add(f"module{i}", facade(S, ts + i, wall, cols=2 + i % 3, rows=2 + (i // 3) % 2,
                                                      glass=(0.2 + 0.03 * (i % 5), 0.28, 0.36 - 0.02 * (i % 7)),
                                                      reflection=photo(refl[i % len(refl)], S))))
        return designs[i]

    for s in signs:
        T[s] = at.add(s, photo(s, S))
    return at, T, design_tex, signs


def _add_buildings(b, rng, L: float, hw: float, aliasing: str, design_tex, signs: list, T: dict) -> None:
    """Both rows of buildings along the street: sizes drawn from ``rng``, facade designs and signs repeated as
    the aliasing level says ("high": one design everywhere; "medium": two; "low": one duplicate; "none": all
    distinct)."""
    k = 0
    for side in (-1, 1):
        x = -5.0
        while x < L + 5:
            if aliasing == "high":
                w, h = 8.0, 11.0
                design, sign = 0, None
            else:
                w, h = float(rng.uniform(6, 12)), float(rng.uniform(7, 16))
                if aliasing == "medium":
                    design, sign = k % 2, (signs[0] if k % 3 == 0 else None)
                else:  # every building its own design; a sign on every other one, each sign different
                    design, sign = k, (signs[(k // 2) % len(signs)] if k % 2 == 0 else None)
                    if aliasing == "low" and k == 7:
                        design, sign = 2, signs[1]  # the one duplicate: building 2's facade and sign
            y0, y1 = sorted((side * hw, side * (hw + 8.0)))
            front = "-y" if side > 0 else "+y"
            wall_t, module_t = design_tex(design)
            b.add(f"building{k}", (x, y0, 0.0), (x + w - 0.3, y1, h), wall_t, 3.0,
                  faces={front: (module_t, (4.0, 6.0), 1.0), "+z": (T["roof"], 4.0, 1.0)})
            if sign is not None:
                sy0, sy1 = sorted((side * (hw - 0.05), side * hw))
                b.add(f"sign{k}", (x + 1.0, sy0, 3.2), (x + 3.0, sy1, 4.2), T["roof"], 1.0,
                      faces={front: (T[sign], 0.0, 1.0)})
            x += w
            k += 1


def _ar(rng, n, std, rho, dim=1):
    """Stationary AR(1) process ``(n, dim)`` with marginal std ``std`` and lag-one correlation ``rho``."""
    out = np.zeros((n, dim))
    out[0] = rng.standard_normal(dim) * std
    for t in range(1, n):
        out[t] = rho * out[t - 1] + math.sqrt(1 - rho**2) * std * rng.standard_normal(dim)
    return out


def _bounce(p, v, lo, hi):
    for a in range(3):
        if p[a] < lo[a]:
            p[a], v[a] = 2 * lo[a] - p[a], abs(v[a])
        elif p[a] > hi[a]:
            p[a], v[a] = 2 * hi[a] - p[a], -abs(v[a])
    return np.clip(p, lo, hi), v


def _push_out(p, v, lo, hi):
    """Reflect a point that entered the keep-out box ``lo``-``hi`` (x, y only) back through the nearest face."""
    if not (lo[0] < p[0] < hi[0] and lo[1] < p[1] < hi[1]):
        return p, v
    pen = [p[0] - lo[0], hi[0] - p[0], p[1] - lo[1], hi[1] - p[1]]
    k = int(np.argmin(pen))
    a, bound, sign = k // 2, (lo, hi)[k % 2][k // 2], (-1, 1)[k % 2]
    p[a], v[a] = 2 * bound - p[a], sign * abs(v[a])
    return p, v


def indoor_trajectory(rng, n: int, p: dict, free, look):
    """Hand-held walk: centres ``(n, 3)`` and (yaw, pitch, roll) ``(n, 3)`` radians.

    The centre moves with momentum (AR(1) velocity, std ``p["speed"]`` m/s per axis, reflected at the free-space
    walls and at the keep-out box around the table); the camera looks at a gaze target that wanders near the
    table, at least ``p["min_look"]`` m away, with smoothed yaw/pitch, a slow roll and hand shake."""
    dt = 1.0 / p["fps"]
    lo, hi, keep = free
    pos, tgt = rng.uniform(lo, hi), rng.uniform(*look)
    for _ in range(1000):  # start outside the keep-out box
        if not (keep[0][0] < pos[0] < keep[1][0] and keep[0][1] < pos[1] < keep[1][1]):
            break
        pos = rng.uniform(lo, hi)
    vel, tv = np.zeros(3), np.zeros(3)
    sig = np.array([1.0, 1.0, 0.2]) * p["speed"]
    rho = math.exp(-dt / p["momentum"])
    C, ypr = np.zeros((n, 3)), np.zeros((n, 3))
    yaw = pitch = None
    for t in range(n):
        vel = rho * vel + math.sqrt(1 - rho**2) * sig * rng.standard_normal(3)
        pos, vel = _push_out(*_bounce(pos + vel * dt, vel, lo, hi), *keep)
        pos, vel = _bounce(pos, vel, lo, hi)
        tv = rho * tv + math.sqrt(1 - rho**2) * 1.5 * sig * rng.standard_normal(3)
        tgt, tv = _bounce(tgt + tv * dt, tv, *look)
        dxy = tgt[:2] - pos[:2]
        dist = np.linalg.norm(dxy)
        if dist < p["min_look"]:
            dxy = dxy / max(dist, 1e-6) * p["min_look"] if dist > 1e-6 else np.array([p["min_look"], 0.0])
            tgt[:2] = np.clip(pos[:2] + dxy, look[0][:2], look[1][:2])
            dxy = tgt[:2] - pos[:2]
        y_new = math.atan2(dxy[1], dxy[0])
        p_new = float(np.clip(math.atan2(tgt[2] - pos[2], np.linalg.norm(dxy)), -0.6, 0.25))
        if yaw is None:
            yaw, pitch = y_new, p_new
        else:  # smooth, with the yaw difference wrapped to (-pi, pi]
            yaw += 0.25 * math.remainder(y_new - yaw, 2 * math.pi)
            pitch += 0.25 * (p_new - pitch)
        C[t], ypr[t] = pos, (yaw, pitch, 0.0)
    shake = _ar(rng, n, math.radians(p["shake_deg"]), 0.6, 2)
    ypr[:, :2] += shake
    ypr[:, 2] = _ar(rng, n, math.radians(p["roll_deg"]), 0.97)[:, 0]
    return C, ypr


def outdoor_trajectory(rng, n: int, p: dict, free, look=None):
    """Pedestrian walking along the street at ``p["speed"]`` m/s, turning at the ends, gaze swaying towards the
    facades (AR(1) yaw offset of std ``p["yaw_deg"]``). Returns centres ``(n, 3)`` and (yaw, pitch, roll)."""
    dt = 1.0 / p["fps"]
    lo, hi = free
    pos = rng.uniform(lo, hi)
    heading = 1.0 if rng.rand() < 0.5 else -1.0
    lat = 0.0
    C, ypr = np.zeros((n, 3)), np.zeros((n, 3))
    dev = _ar(rng, n, math.radians(p["yaw_deg"]), 0.9)[:, 0]
    pit = np.radians(p["pitch_deg"]) + _ar(rng, n, math.radians(4.0), 0.9)[:, 0]
    yaw = 0.0 if heading > 0 else math.pi
    for t in range(n):
        lat = 0.9 * lat + 0.3 * rng.standard_normal()
        step = np.array([heading * p["speed"], lat, 0.0]) * dt
        pos = pos + step
        pos[2] = np.clip(pos[2] + 0.02 * rng.standard_normal(), lo[2], hi[2])
        if pos[0] < lo[0] or pos[0] > hi[0]:
            heading = -heading
        pos, _ = _bounce(pos, np.zeros(3), lo, hi)
        target = (0.0 if heading > 0 else math.pi) + float(np.clip(dev[t], -1.3, 1.3))
        yaw += 0.35 * math.remainder(target - yaw, 2 * math.pi)
        C[t], ypr[t] = pos, (yaw, pit[t], 0.0)
    ypr[:, 2] = _ar(rng, n, math.radians(p["roll_deg"]), 0.9)[:, 0]
    return C, ypr


def camera_matrix(ypr: np.ndarray) -> np.ndarray:
    """Camera-to-world rotations ``(n, 3, 3)`` (OpenCV camera: x right, y down, z forward) of gaze yaw (about
    world z, 0 looks along +x), pitch (up positive) and roll about the optical axis, all radians ``(n, 3)``."""
    y, pt, r = ypr[:, 0], ypr[:, 1], ypr[:, 2]
    f = np.stack([np.cos(pt) * np.cos(y), np.cos(pt) * np.sin(y), np.sin(pt)], -1)
    right = np.stack([np.sin(y), -np.cos(y), np.zeros_like(y)], -1)  # f x z, normalised
    down = np.cross(f, right)
    cr, sr = np.cos(r)[:, None], np.sin(r)[:, None]
    right, down = cr * right + sr * down, -sr * right + cr * down
    return np.stack([right, down, f], -1)
