"""Cambridge Landmarks loader (official layout).

Layout: ``<root>/<scene>/dataset_train.txt`` and ``dataset_test.txt``: three header lines
(``Visual Landmark Dataset V1``, ``ImageFile, Camera Position [X Y Z W P Q R]``, a blank line), then one row per
image ``seq2/frame00001.png X Y Z W P Q R`` with the image path relative to the scene folder, ``XYZ`` the camera
centre and ``WPQR`` the world-to-camera rotation quaternion from the SfM reconstruction (VisualSFM's convention:
``x_cam = R(WPQR) (X_world - XYZ)``). The loader conjugates WPQR on read, so that ``q`` is camera-to-world, as for
7-Scenes and every other dataset in rgsiam (docs/design.md).
Train/test counts: KingsCollege 1220/343, OldHospital 895/182, ShopFacade 231/103, StMarysChurch 1487/530,
GreatCourt 1532/760, Street 3015/2923.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import torch

from ..geometry import qconj, qhemisphere
from .base import PoseDataset, check_dir, read_text

SCENES = {"KingsCollege": (1220, 343), "OldHospital": (895, 182), "ShopFacade": (231, 103),
          "StMarysChurch": (1487, 530), "GreatCourt": (1532, 760), "Street": (3015, 2923)}
HEADER = ("Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", "")
_DIGITS = re.compile(r"(\d+)")
ABSURD_POSITION = 1e4  # metres: |XYZ| beyond it is a failed SfM position, the threshold of the usual clean-up


def read_rows(path: Path) -> list[tuple[str, list[float], int]]:
    """``(image path, [X, Y, Z, W, P, Q, R], line number)`` for every row of a Cambridge ``dataset_*.txt``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"split file {path} not found")
    lines = read_text(path).splitlines()
    if len(lines) < 3 or not lines[0].strip().startswith("Visual Landmark Dataset") or lines[2].strip():
        raise ValueError(f"{path}, line 1: expected the 3-line header {list(HEADER)}, got {lines[:3]}")
    out = []
    for ln, line in enumerate(lines[3:], start=4):
        toks = line.split()
        if not toks:
            continue
        if len(toks) != 8:
            raise ValueError(f"{path}, line {ln}: expected 8 fields 'ImageFile X Y Z W P Q R', got {len(toks)}")
        try:
            vals = [float(t) for t in toks[1:]]
        except ValueError:
            raise ValueError(f"{path}, line {ln}: cannot read the pose numbers {toks[1:]}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{path}, line {ln}: pose holds a non-finite value (NaN or inf)")
        norm = math.sqrt(sum(v * v for v in vals[3:]))
        if abs(norm - 1.0) > 1e-2:
            raise ValueError(f"{path}, line {ln}: WPQR is not a unit quaternion (norm {norm:.4f})")
        out.append((toks[0], vals, ln))
    return out


def _folder(image_path: str) -> str:
    """The first component of a row's image path (``seq2`` of ``seq2/frame00001.png``); "" for a bare file."""
    parts = Path(image_path).parts
    return parts[0] if len(parts) > 1 else ""


def _unnumbered_folders(scene_dir: Path) -> dict[str, int]:
    """Numbers for the image folders whose names hold no digits (Street's ``img_east`` ...): their sorted order
    over *both* split files as written (before any ``max_position`` filter), after the largest number the
    numbered folders use, so that one folder has one number in train and test, whatever rows a filter drops, and
    no two folders share one."""
    heads = set()
    for split in ("train", "test"):
        path = scene_dir / f"dataset_{split}.txt"
        if path.is_file():
            heads |= {_folder(p) for p, _, _ in read_rows(path)}
    numbers = {h: _DIGITS.findall(h) for h in heads}
    start = max((int(d[-1]) for d in numbers.values() if d), default=0) + 1
    return {h: start + i for i, h in enumerate(sorted(h for h, d in numbers.items() if not d))}


def _warn_repeated(rows: list[tuple[str, list[float], int]], path: Path) -> None:
    """Warn when an image is listed twice in one split file (an edited copy): it would count twice in every
    median, and be trained on twice as often."""
    first: dict[str, int] = {}
    repeats = []  # (line, line of its first listing)
    for image, _, ln in rows:
        if image in first:
            repeats.append((ln, first[image]))
        else:
            first[image] = ln
    if repeats:
        warnings.warn(f"{path}: {len(repeats)} row(s) list an image already listed, first line {repeats[0][0]} "
                      f"(as line {repeats[0][1]}); each counts twice in the medians", stacklevel=3)


def _warn_absurd(rows: list[tuple[str, list[float], int]], path: Path) -> None:
    """Warn, naming the first line, when rows have ``|XYZ| > ABSURD_POSITION``: they are kept (the official
    split, as published), but one such label dominates a GlobalLoss batch and a mean-pose baseline."""
    far = [(ln, math.hypot(*vals[:3])) for _, vals, ln in rows if math.hypot(*vals[:3]) > ABSURD_POSITION]
    if far:
        warnings.warn(f"{path}: {len(far)} row(s) with |XYZ| > {ABSURD_POSITION:.0f} m, first line {far[0][0]} "
                      f"({far[0][1]:.3g} m), a failed SfM position; kept as published. Cambridge(..., "
                      f"max_position={ABSURD_POSITION:.0f}) drops them", stacklevel=3)


class Cambridge(PoseDataset):
    """One Cambridge Landmarks scene split. ``root`` holds the scene folders (``<root>/KingsCollege/...``),
    ``split`` is ``"train"`` or ``"test"``.

    Returns, per image: ``x`` = XYZ, the camera centre in the reconstruction's world frame (metres), and
    ``q`` = ``conj(WPQR)`` normalised and put on ``w >= 0``: the **camera-to-world** rotation as a unit quaternion
    ``(w, x, y, z)`` (the file stores world-to-camera), the same convention as :class:`SevenScenes`, so that
    ``q_rel`` means one rotation for every dataset. ``.paths`` keep the file's order; ``.seq`` is
    the number in the first path component (``seq2`` -> 2; folders without a number, such as Street's
    ``img_east``, are numbered in the sorted order of their names over both split files, after the numbered
    ones), ``.frame`` the number in the file name. ``max_position`` optionally drops rows whose ``|XYZ|``
    exceeds it (a common clean-up of absurd SfM positions); ``None`` keeps every row and warns when one has
    ``|XYZ| > ABSURD_POSITION``.
    """

    def __init__(self, root, scene: str, split: str, transform=None, cache=False, max_position=None):
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        root = check_dir(root, "Cambridge Landmarks root")
        self.scene_dir = check_dir(root / scene, "Cambridge Landmarks scene folder")
        self.scene, self.split = scene, split
        split_file = self.scene_dir / f"dataset_{split}.txt"
        if not split_file.is_file() and (self.scene_dir / "TrainSplit.txt").is_file():
            raise FileNotFoundError(f"split file {split_file} not found; {self.scene_dir} holds TrainSplit.txt, the "
                                    "7-Scenes layout: use --data 7scenes (rgsiam.data.SevenScenes)")
        rows = read_rows(split_file)
        _warn_repeated(rows, split_file)
        other = self.scene_dir / f"dataset_{'test' if split == 'train' else 'train'}.txt"
        if other.is_file():  # an edited copy; the official files share no image
            shared = sorted({r[0] for r in rows} & {r[0] for r in read_rows(other)})
            if shared:
                raise ValueError(f"{split_file} and {other.name} both list {len(shared)} image(s), first "
                                 f"{shared[0]}: they would be trained on and tested on")
        if max_position is not None:
            rows = [r for r in rows if math.hypot(*r[1][:3]) <= max_position]
        else:
            _warn_absurd(rows, split_file)
        if not rows:
            raise ValueError(f"{split_file}: the split matches no frames (no image rows)")
        self.paths = [r[0] for r in rows]
        unnumbered = _unnumbered_folders(self.scene_dir)
        self.seq, self.frame = [], []
        for p, _, ln in rows:
            head = _folder(p)
            m = _DIGITS.findall(head)
            self.seq.append(int(m[-1]) if m else unnumbered[head])
            f = _DIGITS.findall(Path(p).stem)
            self.frame.append(int(f[-1]) if f else ln)
        v = torch.tensor([r[1] for r in rows], dtype=torch.float64)
        self.x = v[:, :3].float()
        wpqr = v[:, 3:] / v[:, 3:].norm(dim=1, keepdim=True)  # world-to-camera, as stored
        self.q = qhemisphere(qconj(wpqr)).float()  # camera-to-world
        self._init_common(transform, cache)
