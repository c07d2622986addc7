"""Synthetic relocalisation scenes written in the real datasets' layouts (7-Scenes indoor, Cambridge outdoor).

``SyntheticScene("indoor", "tiny").ensure()`` renders (once) a textured room seen by a hand-held camera along
several smooth sequences and writes it exactly like 7-Scenes::

    <root>/indoor-tiny-medium-s0-1a2b3c4d/seq-01/frame-000000.color.png   RGB
                                          seq-01/frame-000000.pose.txt    4x4 camera-to-world, 7-Scenes format
                                          TrainSplit.txt, TestSplit.txt   "sequenceN" lines
                                          scene.json                      every parameter, the seed, texture sources, timings

``SyntheticScene("outdoor", ...)`` writes a street scene like Cambridge Landmarks (``seqN/frameNNNNN.png``,
``dataset_train.txt`` / ``dataset_test.txt`` with ``X Y Z W P Q R`` rows, WPQR world-to-camera: Cambridge's own
convention on disk, so that the Cambridge loader's conjugation gives back the renderer's camera-to-world rotation).
The folder name carries a hash of every parameter, so different settings never collide; a scene is rendered
into a temporary folder and renamed into place (two processes racing both end up with one valid scene).
Rendering is deterministic: the same parameters and seed give byte-identical PNGs. Camera intrinsics follow
7-Scenes (focal 585 px at 640x480, principal point at the centre) scaled to the chosen width; outdoor uses a
phone-like focal of 0.87 x width. Scene layouts and what each ``aliasing`` setting does: :mod:`rgsiam.data.scenes`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import numbers
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ..geometry import matrix_to_quat, position_error, rotation_error_deg
from . import scenes
from .render import pixel_rays, render
from .textures import texture_kinds, texture_sources

VERSION = {"indoor": 3, "outdoor": 3}  # bump when rendering changes, so stale scenes on disk are regenerated

_INDOOR = dict(width=160, height=120, sequences=6, frames=500, test_sequences=[3, 6], fps=10.0, speed=0.25,
               momentum=2.0, min_look=0.8, shake_deg=0.3, roll_deg=3.0, room=[4.0, 3.0, 2.5], wall_margin=0.5,
               orbit_margin=0.25, look_spread=0.2, look_height=[0.8, 1.5],
               eye_height=[1.2, 1.8], texture_size=256, blur_prob=0.25, blur_exposure=0.6, blur_samples=3,
               noise=0.01, exposure_std=0.12, fog=0.0)
_OUTDOOR = dict(width=160, height=90, sequences=6, frames=250, test_sequences=[3, 6], fps=2.0, speed=1.3,
                yaw_deg=35.0, pitch_deg=6.0, roll_deg=2.0, street_length=60.0, half_width=6.0,
                eye_height=[1.5, 1.8], texture_size=256, blur_prob=0.15, blur_exposure=0.15, blur_samples=3,
                noise=0.01, exposure_std=0.15, fog=120.0)
PRESETS = {
    ("indoor", "cpu"): _INDOOR,
    ("indoor", "tiny"): dict(_INDOOR, width=80, height=60, sequences=3, frames=40, test_sequences=[3], fps=2.0),
    ("outdoor", "cpu"): _OUTDOOR,
    ("outdoor", "tiny"): dict(_OUTDOOR, width=80, height=45, sequences=3, frames=30, test_sequences=[3],
                              street_length=30.0, fps=1.0),
}


def default_root() -> Path:
    """Where synthetic scenes live: ``$RGSIAM_DATA`` if set, else ``<repo>/data/synthetic`` when running from a
    checkout (that folder is git-ignored), else ``~/.cache/rgsiam``."""
    env = os.environ.get("RGSIAM_DATA")
    if env:
        return Path(env).expanduser()
    repo = Path(__file__).resolve().parents[2]
    if (repo / "pyproject.toml").is_file() and (repo / "data").is_dir():
        return repo / "data" / "synthetic"
    return Path.home() / ".cache" / "rgsiam"


_COUNTS = ("width", "height", "sequences", "frames", "texture_size", "blur_samples")  # positive integers
_POSITIVE = ("fps", "momentum")  # divided by
_SHARES = ("blur_prob", "blur_exposure")  # in [0, 1]
_NON_NEGATIVE = ("speed", "noise", "exposure_std", "fog", "shake_deg", "roll_deg")  # speed 0: a still camera


def _check_params(params: dict) -> None:
    """Refuse, naming the parameter, values no scene can be rendered with (before anything is written)."""
    def bad(name: str, want: str):
        raise ValueError(f"scene parameter {name}={params[name]!r} must be {want}")

    for name in _COUNTS:
        v = params[name]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            bad(name, "a positive integer")
    for name in _POSITIVE + _SHARES + _NON_NEGATIVE:
        v = params.get(name)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            bad(name, "a finite number")
        if name in _POSITIVE and v <= 0:
            bad(name, "positive")
        if name in _SHARES and not 0 <= v <= 1:
            bad(name, "in [0, 1]")
        if name in _NON_NEGATIVE and v < 0:
            bad(name, "at least 0")
    _check_geometry(params, bad)


def _check_geometry(params: dict, bad) -> None:
    """The room's or street's sizes leave the camera room to move; ``[lo, hi]`` ranges are ordered."""
    for name in ("eye_height", "look_height"):
        v = params.get(name)
        if v is not None and (not isinstance(v, (list, tuple)) or len(v) != 2 or not all(
                isinstance(e, (int, float)) and not isinstance(e, bool) and math.isfinite(e) for e in v) or v[0] > v[1]):
            bad(name, "[low, high] with low <= high")
    if "room" in params:
        room = params["room"]
        if not isinstance(room, (list, tuple)) or len(room) != 3 or not all(
                isinstance(e, (int, float)) and not isinstance(e, bool) and e > 0 for e in room):
            bad("room", "[width, depth, height] in metres, all positive")
        if 2 * params["wall_margin"] >= min(room[:2]):
            bad("wall_margin", f"less than half the room's smaller side ({min(room[:2]) / 2:g} m)")
        if not (0 < params["eye_height"][0] and params["eye_height"][1] < room[2]):
            bad("eye_height", f"inside (0, {room[2]:g}), the room's height")
    if "street_length" in params and params["street_length"] <= 6.0:  # the walk keeps 3 m from each end
        bad("street_length", "more than 6 m")
    if "half_width" in params and params["half_width"] <= 1.5:  # and 1.5 m from each facade
        bad("half_width", "more than 1.5 m")


# Optional parameters, absent from PRESETS so that a scene without them keeps its name (the name hashes the
# parameters): ``train_stride`` k keeps every k-th frame of each training sequence, as Cambridge Landmarks keeps
# frames sampled from video, so a scene can hold more sequences (more of the room's viewpoints) for the same
# number of frames; ``dense_sequences`` names training sequences kept whole (a validation sequence). Test
# sequences are always whole. A kept frame is byte-identical to the same frame of the whole sequence.
OPTIONAL = ("train_stride", "dense_sequences")


def training_sequences(params: dict) -> list[int]:
    """The sequence numbers of a scene's ``train`` split: every sequence that is not a test sequence."""
    return [s for s in range(1, params["sequences"] + 1) if s not in params["test_sequences"]]


def _check_stride(params: dict) -> None:
    """Refuse a bad ``train_stride`` or ``dense_sequences``; drop both when they keep every frame (a stride of 1,
    or every training sequence dense), so the scene is the one without them under the same name, and drop an
    empty ``dense_sequences``."""
    k = params.get("train_stride", 1)
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"scene parameter train_stride={k!r} must be a positive integer")
    dense = params.get("dense_sequences", [])
    train = training_sequences(params)
    if (not isinstance(dense, list) or any(isinstance(s, bool) or not isinstance(s, int) for s in dense)
            or len(set(dense)) != len(dense) or not set(dense) <= set(train)):
        raise ValueError(f"scene parameter dense_sequences={dense!r} must name distinct training sequences "
                         f"(of {train})")
    if k == 1 or set(dense) == set(train):  # every frame of every sequence: the scene without them
        params.pop("train_stride", None)
        params.pop("dense_sequences", None)
    elif dense:
        params["dense_sequences"] = sorted(dense)
    else:  # an empty list names the scene of the stride alone
        params.pop("dense_sequences", None)


def _fmt7(v: float) -> str:
    """7-Scenes number format: ``9.9815768e-001`` (three-digit exponent)."""
    m, e = f"{v:.7e}".split("e")
    return f"{m}e{int(e):+04d}"


class SyntheticScene:
    """A synthetic scene: ``kind`` "indoor" (7-Scenes layout) or "outdoor" (Cambridge layout), ``size``
    "tiny" (a few seconds, for notebooks and tests) or "cpu" (thousands of frames), ``seed``, ``aliasing``
    ("none" | "low" | "medium" | "high", see :mod:`rgsiam.data.scenes`) and any key of :data:`PRESETS` as an
    override (e.g. ``frames=100, width=64, height=48``)."""

    def __init__(self, kind: str = "indoor", size: str = "tiny", seed: int = 0, aliasing: str = "medium",
                 **overrides):
        if (kind, size) not in PRESETS:
            raise ValueError(f"unknown scene kind/size {kind!r}/{size!r}; choose kind in ('indoor', 'outdoor') "
                             f"and size in ('tiny', 'cpu')")
        scenes._check_aliasing(aliasing)
        params = copy.deepcopy(PRESETS[(kind, size)])
        bad = set(overrides) - set(params) - set(OPTIONAL)
        if bad:
            raise ValueError(f"unknown scene parameter(s) {sorted(bad)}; valid: {sorted([*params, *OPTIONAL])}")
        params.update(overrides)
        params = json.loads(json.dumps(params))  # as scene.json stores it: tuples become lists, so is_valid matches
        _check_params(params)
        tests = params["test_sequences"]
        if (not isinstance(tests, list) or not tests or any(isinstance(s, bool) or not isinstance(s, int) for s in tests)
                or any(not 1 <= s <= params["sequences"] for s in tests) or len(set(tests)) != len(tests)
                or len(tests) >= params["sequences"]):
            raise ValueError(f"test_sequences {tests!r} must be distinct sequence numbers, a non-empty proper subset "
                             f"of 1..{params['sequences']}")
        _check_stride(params)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed <= 2**32 - 18:
            raise ValueError(f"seed must be an integer in [0, 2**32 - 18] (numpy's seed range), got {seed!r}")
        self.kind, self.size, self.seed, self.aliasing, self.params = kind, size, int(seed), aliasing, params
        # The name does not depend on the texture sources (photographs or stand-ins, texture_sources): is_valid
        # checks them against scene.json instead, so a cached scene from another environment is re-rendered.
        key = json.dumps({"v": VERSION[kind], "kind": kind, "seed": self.seed, "aliasing": aliasing, "params": params},
                         sort_keys=True)
        self.name = f"{kind}-{size}-{aliasing}-s{self.seed}-{hashlib.sha1(key.encode()).hexdigest()[:8]}"

    def kept_frames(self, s: int, n: int) -> np.ndarray:
        """Indices ``(m,)`` of the frames of sequence ``s`` (of ``n``) that the scene holds: every frame, or with
        ``train_stride`` k every k-th (0, k, 2k, ...) of a training sequence not in ``dense_sequences``."""
        k = self.params.get("train_stride", 1)
        whole = s in self.params["test_sequences"] or s in self.params.get("dense_sequences", [])
        return np.arange(0, n, 1 if whole else k)

    def __repr__(self) -> str:
        return f"SyntheticScene({self.kind!r}, {self.size!r}, seed={self.seed}, aliasing={self.aliasing!r}) -> {self.name}"

    @property
    def intrinsics(self) -> dict:
        """Pinhole intrinsics ``fx, fy, cx, cy`` in pixels for the chosen ``width`` x ``height``."""
        w, h = self.params["width"], self.params["height"]
        f = 585.0 * w / 640.0 if self.kind == "indoor" else 0.87 * w
        return dict(width=w, height=h, fx=f, fy=f, cx=w / 2.0, cy=h / 2.0)

    def _meta(self) -> dict:
        p = self.params
        train = training_sequences(p)
        return dict(generator="rgsiam.data.synthetic", version=VERSION[self.kind], name=self.name, kind=self.kind,
                    size=self.size, seed=self.seed, aliasing=self.aliasing, params=p, intrinsics=self.intrinsics,
                    layout="7scenes" if self.kind == "indoor" else "cambridge", train_sequences=train,
                    test_sequences=list(p["test_sequences"]), world="metres, z up, floor at z = 0",
                    camera="OpenCV: x right, y down, z forward",
                    pixels="pixel (i, j) covers [i, i + 1) x [j, j + 1): rays pass through (i + 0.5, j + 0.5), "
                           "so a projection through these intrinsics is floored (OpenCV's cx, cy are 0.5 less)",
                    blur="a blurred frame averages poses from its own (the label) towards the next one")

    def is_valid(self, path: Path) -> bool:
        """True when ``path`` holds a complete scene made with exactly these parameters and the same kind of
        texture sources as this machine would render with (photographs or procedural stand-ins,
        :func:`rgsiam.data.textures.texture_kinds`; a scene.json without the record counts as photographs)."""
        try:
            meta = json.loads((Path(path) / "scene.json").read_text())
        except (OSError, ValueError):
            return False
        mine = self._meta()
        return all(meta.get(k) == mine[k] for k in ("version", "kind", "seed", "aliasing", "params")) \
            and meta.get("complete", False) \
            and texture_kinds(meta.get("textures")) == texture_kinds(texture_sources())

    def ensure(self, root=None, progress: bool = False) -> Path:
        """Path of the scene folder under ``root`` (default :func:`default_root`), rendering it first when it is
        missing or was made with other parameters. Atomic: renders into a temporary folder, then renames."""
        root = Path(root).expanduser() if root is not None else default_root()
        path = root / self.name
        if self.is_valid(path):
            return path
        blocking = next((p for p in (root, *root.parents) if p.exists()), None)
        if blocking is not None and not blocking.is_dir():  # else mkdir's "[Errno 17] File exists" names no option
            raise NotADirectoryError(f"the scene root {root} (--root, or RGSIAM_DATA): {blocking} is a file, not a "
                                     "folder")
        root.mkdir(parents=True, exist_ok=True)
        lock = None
        try:
            import fcntl

            lock = open(root / f".{self.name}.lock", "w")
            fcntl.flock(lock, fcntl.LOCK_EX)  # a racing process waits here, then finds the scene done
        except (ImportError, OSError):
            pass
        try:
            if self.is_valid(path):
                return path
            if lock is not None:  # under the lock no other render is running: what a killed one left is an orphan
                for orphan in [*root.glob(f".{self.name}.tmp-*"), *root.glob(f".{self.name}.old-*")]:
                    shutil.rmtree(orphan, ignore_errors=True)
            tmp = root / f".{self.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:6]}"
            try:
                self.write(tmp, progress=progress)
                if self.is_valid(path):  # finished by another process meanwhile (no lock on this file system)
                    return path
                if path.exists():  # stale or broken: move aside, then replace
                    old = root / f".{self.name}.old-{uuid.uuid4().hex[:6]}"
                    try:
                        os.rename(path, old)
                        shutil.rmtree(old, ignore_errors=True)
                    except OSError:
                        pass
                try:
                    os.rename(tmp, path)
                except OSError:
                    if not self.is_valid(path):
                        raise
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            return path
        finally:
            if lock is not None:
                lock.close()

    def dataset(self, split: str, transform=None, cache=False, root=None):
        """The scene (made if needed) as :class:`SevenScenes` (indoor) or :class:`Cambridge` (outdoor)."""
        path = self.ensure(root)
        if self.kind == "indoor":
            from .sevenscenes import SevenScenes

            return SevenScenes(path.parent, path.name, split, transform=transform, cache=cache)
        from .cambridge import Cambridge

        return Cambridge(path.parent, path.name, split, transform=transform, cache=cache)

    # ------------------------------------------------------------------ rendering
    def trajectories(self):
        """Per sequence ``(C (n, 3), ypr (n, 3))``: camera centres and gaze (yaw, pitch, roll), deterministic."""
        p = self.params
        build = scenes.build_indoor if self.kind == "indoor" else scenes.build_outdoor
        walk = scenes.indoor_trajectory if self.kind == "indoor" else scenes.outdoor_trajectory
        self._world = build(p, self.aliasing, self.seed)
        _, _, _, free, look = self._world
        return [walk(np.random.RandomState([self.seed, s]), p["frames"], p, free, look)
                for s in range(1, p["sequences"] + 1)]

    def render_sequence(self, s: int, C: np.ndarray, ypr: np.ndarray, batch: int = 8,
                        keep: np.ndarray | None = None) -> np.ndarray:
        """Frames ``(n, H, W, 3)`` uint8 of sequence ``s`` (1-based) along ``C``/``ypr``, with motion blur (some
        frames average ``blur_samples`` poses over ``blur_exposure`` of the inter-frame interval), a smooth
        exposure drift and pixel noise, all drawn from the seed. ``keep``: only the frames at these indices
        ``(m,)``, increasing (``(m, H, W, 3)``), each byte-identical to the same frame of the whole sequence:
        blur, exposure and noise of frame ``i`` depend on the seed, ``s``, ``i`` and the sequence's length
        ``n = len(C)`` alone (so ``keep`` picks frames; a shorter ``C`` would be another sequence)."""
        p, k = self.params, self.intrinsics
        boxes, atlas, light, _, _ = self._world
        flat, off, n_tex = atlas.build() if not hasattr(self, "_atlas") else self._atlas
        self._atlas = (flat, off, n_tex)
        at = (flat, off, n_tex, atlas.size)
        rays = pixel_rays(k["width"], k["height"], k["fx"], k["fy"], k["cx"], k["cy"])
        n = len(C)
        rng = np.random.RandomState([self.seed, s, 7])
        blurred = rng.rand(n) < p["blur_prob"]
        gain = np.exp(scenes._ar(rng, n, p["exposure_std"], 0.97)[:, 0])
        nxt = np.minimum(np.arange(n) + 1, n - 1)
        keep = np.arange(n) if keep is None else np.asarray(keep)
        out = np.zeros((len(keep), k["height"], k["width"], 3), np.uint8)
        for i0 in range(0, len(keep), batch):
            idx = keep[i0:i0 + batch]
            own, Cs, Ys = [], [], []
            for j, i in enumerate(idx):
                fr = np.linspace(0, p["blur_exposure"], p["blur_samples"]) if blurred[i] and i + 1 < n else [0.0]
                for a in fr:
                    dy = np.array(ypr[nxt[i]]) - ypr[i]
                    dy[0] = math.remainder(dy[0], 2 * math.pi)
                    own.append(j)
                    Cs.append(C[i] + a * (C[nxt[i]] - C[i]))
                    Ys.append(ypr[i] + a * dy)
            R = torch.from_numpy(scenes.camera_matrix(np.array(Ys))).float()
            img = render(boxes, at, light, R, torch.from_numpy(np.array(Cs)).float(), rays, k["fx"])
            acc = torch.zeros(len(idx), rays.shape[0], 3).index_add_(0, torch.tensor(own), img)
            cnt = torch.bincount(torch.tensor(own), minlength=len(idx)).float()
            acc = acc / cnt[:, None, None] * torch.from_numpy(gain[idx]).float()[:, None, None]
            for j, i in enumerate(idx):
                g = torch.Generator().manual_seed(self.seed * 1_000_003 + s * 10_007 + int(i))
                noisy = acc[j] + p["noise"] * torch.randn(acc[j].shape, generator=g)
                out[i0 + j] = (noisy.clamp(0, 1) * 255).round().to(torch.uint8).reshape(k["height"], k["width"], 3).numpy()
        return out

    def write(self, path: Path, progress: bool = False, processes: int | str | None = None) -> dict:
        """Render every sequence into ``path`` in the dataset layout, write ``scene.json``, return the meta.
        ``progress``: a bar over the sequences (off by default: a notebook's output must not depend on whether
        its scene was already rendered).

        ``processes``: sequences rendered side by side in that many spawned worker processes; ``"auto"``:
        one per usable CPU core, at most one per sequence, for a scene of at least :data:`PARALLEL_PIXELS`
        pixels in all (a worker costs seconds to start), else 1; ``None``: :data:`RENDER_PROCESSES`. Sequences
        are independent, so processes are the way to spread a scene over several cores (how well torch threads
        do instead: ``benchmarks/stem_cache.md``, "Rendering"). Each sequence depends on the seed and its own
        number alone, so the files are byte-identical for every ``processes`` (tested)."""
        t0 = time.perf_counter()
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        meta = self._meta()
        trajs = self.trajectories()
        jobs = [(s, C, ypr, "test" if s in meta["test_sequences"] else "train")
                for s, (C, ypr) in enumerate(trajs, start=1)]
        processes = RENDER_PROCESSES if processes is None else processes
        if processes == "auto":
            frames = sum(len(self.kept_frames(s, len(C))) for s, C, _, _ in jobs)
            pixels = frames * self.intrinsics["width"] * self.intrinsics["height"]
            processes = _usable_cores() if pixels >= PARALLEL_PIXELS else 1
        if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
            raise ValueError(f"processes must be a positive int, 'auto' or None, got {processes!r}")
        n = min(len(jobs), processes)
        thumbs, poses, split = [], [], []
        rows = {"train": [], "test": []}
        done = _map_sequences(self, path, jobs, n)
        if progress:
            from tqdm.auto import tqdm

            done = tqdm(done, total=len(jobs), desc=f"render {self.name}", unit="sequence")
        for _, (thumb, pose, part, lines) in done:
            thumbs.append(thumb)
            poses.append(pose)
            split += [part] * len(pose[0])
            rows[part] += lines
        if self.kind == "indoor":
            (path / "TrainSplit.txt").write_text("".join(f"sequence{s}\n" for s in meta["train_sequences"]))
            (path / "TestSplit.txt").write_text("".join(f"sequence{s}\n" for s in meta["test_sequences"]))
        else:
            head = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
            for part in ("train", "test"):
                (path / f"dataset_{part}.txt").write_text(head + "".join(r + "\n" for r in rows[part]))
        meta["stats"] = _retrieval_stats(torch.cat(thumbs), torch.cat([p[0] for p in poses]),
                                         torch.cat([p[1] for p in poses]), split, self.kind)
        meta["frames"] = {"train": split.count("train"), "test": split.count("test")}
        meta["boxes"] = self._world[0].names
        meta["textures"] = texture_sources()
        meta["generation_seconds"] = round(time.perf_counter() - t0, 2)
        meta["torch_threads"] = torch.get_num_threads()
        meta["processes"] = n
        meta["torch"] = torch.__version__
        meta["complete"] = True
        (path / "scene.json").write_text(json.dumps(meta, indent=1))
        return meta


# A spawned worker has to import torch before it renders anything, a start-up a small scene does not win back:
# below this many pixels in all, "auto" renders in the calling process.
PARALLEL_PIXELS = 20_000_000

# What SyntheticScene.write uses when not told: 1 (in-process) for library calls, because a spawned worker
# re-imports the caller's main script, and a script without an ``if __name__ == "__main__":`` guard would run
# again in it (and wait on the scene's lock). ``python -m rgsiam`` (guarded) sets "auto" while it runs.
RENDER_PROCESSES: int | str = 1


def _usable_cores() -> int:
    """CPU cores this process may run on (:func:`rgsiam.runtime.usable_cores`)."""
    from ..runtime import usable_cores

    return usable_cores()


def _write_sequence(scene: SyntheticScene, path: Path, s: int, C: np.ndarray, ypr: np.ndarray, part: str):
    """Render sequence ``s`` of ``scene`` (its :meth:`~SyntheticScene.kept_frames`) and write its frames under
    ``path``; returns ``(s, (thumbnails (n, 576), (positions (n, 3), quaternions (n, 4))), part, Cambridge list
    lines)`` over the ``n`` frames written."""
    keep = scene.kept_frames(s, len(C))
    imgs = scene.render_sequence(s, C, ypr, keep=keep)
    C, Rm = C[keep], scenes.camera_matrix(ypr)[keep]
    lines = []
    if scene.kind == "indoor":
        d = path / f"seq-{s:02d}"
        d.mkdir()
        for j, i in enumerate(keep):  # a kept frame keeps its number in the whole sequence
            Image.fromarray(imgs[j]).save(d / f"frame-{i:06d}.color.png")
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = Rm[j], C[j]
            (d / f"frame-{i:06d}.pose.txt").write_text(
                "".join("\t".join(_fmt7(v) for v in row) + "\t\n" for row in M))
    else:
        d = path / f"seq{s}"
        d.mkdir()
        # Cambridge stores world-to-camera (R^T); the loader conjugates it back to camera-to-world R
        qw2c = matrix_to_quat(torch.from_numpy(Rm.transpose(0, 2, 1).copy())).numpy()
        for j, i in enumerate(keep):
            rel = f"seq{s}/frame{i + 1:05d}.png"
            Image.fromarray(imgs[j]).save(path / rel)
            lines.append(f"{rel} " + " ".join(f"{v:.6f}" for v in (*C[j], *qw2c[j])))
    small = torch.nn.functional.adaptive_avg_pool2d(torch.from_numpy(imgs).float().permute(0, 3, 1, 2),
                                                    (12, 16))
    pose = (torch.from_numpy(C).float(), matrix_to_quat(torch.from_numpy(Rm).float()))
    return s, (small.flatten(1), pose, part, lines)


def _write_job(args):
    return _write_sequence(*args)


def _map_sequences(scene: SyntheticScene, path: Path, jobs: list, processes: int):
    """``_write_sequence`` over ``jobs`` in order: in this process, or in ``processes`` spawned workers (each
    on one torch thread; "spawn", because a forked child may inherit a locked OpenMP pool)."""
    args = [(scene, path, *job) for job in jobs]
    if processes <= 1:
        yield from map(_write_job, args)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(processes, mp_context=mp.get_context("spawn"), initializer=torch.set_num_threads,
                             initargs=(1,)) as pool:
        yield from pool.map(_write_job, args)


def _retrieval_stats(thumbs, x, q, split, kind) -> dict:
    """How aliased the scene is. Each test frame retrieves the training frame with the most similar 16x12
    colour thumbnail (zero-mean, unit-norm). ``aliased_share``: among test frames that have a training frame
    near in pose (within 0.3 m and 15 deg indoors, 3 m and 15 deg outdoors), the share whose look-alike is far
    (> 1 m or > 45 deg indoors, > 10 m or > 45 deg outdoors): look-alikes from elsewhere, not missing coverage."""
    t = thumbs - thumbs.mean(1, keepdim=True)
    t = t / t.norm(dim=1, keepdim=True).clamp(min=1e-6)
    tr = torch.tensor([s == "train" for s in split])
    nn = (t[~tr] @ t[tr].T).argmax(1)
    pe = position_error(x[tr][nn], x[~tr])
    re = rotation_error_deg(q[tr][nn], q[~tr])
    near, far = (0.3, 1.0) if kind == "indoor" else (3.0, 10.0)
    dpos = torch.cdist(x[~tr], x[tr])
    drot = rotation_error_deg(q[~tr][:, None], q[tr][None])  # (n_test, n_train) angles in degrees
    covered = ((dpos < near) & (drot < 15)).any(1)
    bad = (pe > far) | (re > 45)
    return dict(retrieval_median_pos_m=round(pe.median().item(), 3), retrieval_median_rot_deg=round(re.median().item(), 2),
                covered_share=round(covered.float().mean().item(), 3),
                aliased_share=round(bad[covered].float().mean().item(), 3) if covered.any() else None,
                mean_pose_median_pos_m=round(position_error(x[tr].mean(0).expand_as(x[~tr]), x[~tr]).median().item(), 3),
                spatial_extent_m=[round(v, 2) for v in (x.max(0).values - x.min(0).values).tolist()])
