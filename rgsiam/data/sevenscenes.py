"""Microsoft 7-Scenes loader (official layout) and the pose-file reader.

Layout: ``<root>/<scene>/seq-XX/frame-XXXXXX.color.png`` with ``frame-XXXXXX.pose.txt`` holding the 4x4
camera-to-world matrix (tab separated, three-digit exponents, trailing tabs: ``9.9815768e-001\\t...``), and
``TrainSplit.txt`` / ``TestSplit.txt`` listing ``sequenceN`` lines (blank lines and ``#`` comments ignored).
Frame counts (train / test) from the paper's dataset table: chess 4000/2000, fire 2000/2000, heads 1000/1000,
office 6000/4000, pumpkin 4000/2000, redkitchen 7000/5000, stairs 2000/1000.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import torch

from ..geometry import matrix_to_quat
from .base import PoseDataset, check_dir, read_text

SCENES = {"chess": (4000, 2000), "fire": (2000, 2000), "heads": (1000, 1000), "office": (6000, 4000),
          "pumpkin": (4000, 2000), "redkitchen": (7000, 5000), "stairs": (2000, 1000)}
_SEQ = re.compile(r"^sequence\s*(\d+)$", re.IGNORECASE)
_FRAME = re.compile(r"^frame-(\d+)\.pose\.txt$")


def read_split(path: Path) -> list[tuple[int, int]]:
    """``(sequence number, line number)`` for each ``sequenceN`` line of a 7-Scenes split file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"split file {path} not found")
    out = []
    for ln, line in enumerate(read_text(path).splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        m = _SEQ.match(s)
        if not m:
            raise ValueError(f"{path}, line {ln}: expected 'sequenceN', got {s!r}")
        seq = int(m.group(1))
        first = next((at for n, at in out if n == seq), None)
        if first is not None:  # its frames would be read twice, and count twice in every median
            raise ValueError(f"{path}, line {ln}: sequence {seq} is listed already (line {first})")
        out.append((seq, ln))
    return out


def _check_disjoint(split_file: Path, listed: list[tuple[int, int]]) -> None:
    """Refuse a split file that shares a sequence with the other split's file beside it (an edited copy: the
    official splits share none, and a shared sequence would put test frames into training)."""
    other = split_file.with_name("TestSplit.txt" if split_file.name == "TrainSplit.txt" else "TrainSplit.txt")
    if not other.is_file():
        return
    shared = sorted({n for n, _ in listed} & {n for n, _ in read_split(other)})
    if shared:
        raise ValueError(f"{split_file} and {other.name} both list sequence(s) {', '.join(map(str, shared))}: its "
                         "frames would be trained on and tested on (the official splits share no sequence)")


def read_pose(path: Path, tol: float = 1e-3) -> torch.Tensor:
    """Read a 7-Scenes ``pose.txt`` into a float64 ``(4, 4)`` camera-to-world matrix, checked: four rows of four
    finite numbers, last row ``0 0 0 1``, rotation block orthonormal within ``tol`` with determinant +1."""
    path = Path(path)
    try:
        text = read_text(path)
    except OSError as e:
        raise FileNotFoundError(f"pose file {path} cannot be read: {e}") from None
    rows = []
    for ln, line in enumerate(text.splitlines(), start=1):
        toks = line.split()
        if not toks:
            continue
        vals = []
        for t in toks:
            try:
                vals.append(float(t))
            except ValueError:
                raise ValueError(f"{path}, line {ln}: cannot read {t!r} as a number") from None
        if len(vals) != 4:
            raise ValueError(f"{path}, line {ln}: expected 4 numbers per row of a 4x4 pose, got {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{path}, line {ln}: pose holds a non-finite value (NaN or inf): {line.strip()!r}")
        rows.append(vals)
    if len(rows) != 4:
        raise ValueError(f"{path}: expected a 4x4 pose matrix, got {len(rows)} rows")
    M = torch.tensor(rows, dtype=torch.float64)
    if (M[3] - torch.tensor([0.0, 0, 0, 1], dtype=torch.float64)).abs().max() > tol:
        raise ValueError(f"{path}, line 4: last row of a rigid pose must be 0 0 0 1, got {rows[3]}")
    R = M[:3, :3]
    err = (R.T @ R - torch.eye(3, dtype=torch.float64)).abs().max().item()
    if err > tol:
        raise ValueError(f"{path}: rotation block is not orthonormal (max |R^T R - I| = {err:.2e} > {tol})")
    if torch.det(R) < 0:
        raise ValueError(f"{path}: rotation block is a reflection (determinant < 0)")
    return M


class SevenScenes(PoseDataset):
    """One 7-Scenes scene split.

    Args:
        root: folder holding the scene folders (``<root>/chess/seq-01/...``).
        scene: a folder name (``"chess"``, or a synthetic scene's name).
        split: ``"train"`` or ``"test"`` (the official ``TrainSplit.txt`` / ``TestSplit.txt``).
        transform: applied to each float32 image in [0, 1] (e.g. :func:`rgsiam.data.small_transforms`).
        cache: see :class:`rgsiam.data.base.PoseDataset`.

    Returns, per frame: ``x`` the camera centre (the pose's translation column, metres) and ``q`` the
    camera-to-world rotation of the pose as a unit quaternion ``(w, x, y, z)`` with ``w >= 0``. ``.x`` ``(N, 3)``,
    ``.q`` ``(N, 4)``, ``.paths`` (``seq-01/frame-000000.color.png``, ...), ``.seq``, ``.frame`` are available
    without reading any image. Items and caching: :class:`rgsiam.data.base.PoseDataset`.
    """

    def __init__(self, root, scene: str, split: str, transform=None, cache=False):
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        root = check_dir(root, "7-Scenes root")
        self.scene_dir = check_dir(root / scene, "7-Scenes scene folder")
        self.scene, self.split = scene, split
        split_file = self.scene_dir / ("TrainSplit.txt" if split == "train" else "TestSplit.txt")
        self.paths, self.seq, self.frame, mats = [], [], [], []
        if not split_file.is_file() and (self.scene_dir / "dataset_train.txt").is_file():
            raise FileNotFoundError(f"split file {split_file} not found; {self.scene_dir} holds dataset_train.txt, "
                                    "the Cambridge Landmarks layout: use --data cambridge (rgsiam.data.Cambridge)")
        listed = read_split(split_file)
        _check_disjoint(split_file, listed)
        for n, ln in listed:
            d = self.scene_dir / f"seq-{n:02d}"
            if not d.is_dir():
                zipped = d.with_name(d.name + ".zip")
                hint = f" ({zipped.name} is still zipped: unzip it in {self.scene_dir})" if zipped.is_file() else ""
                raise FileNotFoundError(f"{split_file}, line {ln}: sequence{n} has no folder {d}{hint}")
            files = sorted((int(m.group(1)), p) for p in d.iterdir() if (m := _FRAME.match(p.name)))
            if not files:
                raise ValueError(f"{d} holds no frame-*.pose.txt files (an empty or half-extracted sequence?)")
            for f, p in files:
                mats.append(read_pose(p))
                self.paths.append(f"{d.name}/{p.name[:-len('.pose.txt')]}.color.png")  # as the pose file is named
                self.seq.append(n)
                self.frame.append(f)
        if not self.paths:
            raise ValueError(f"{split_file}: the split matches no frames (no frame-*.pose.txt in its sequences)")
        expected = SCENES.get(Path(scene).name, (None, None))[split == "test"]  # "chess/" is chess too
        if expected is not None and len(self.paths) != expected:
            warnings.warn(f"7-Scenes {scene}/{split}: {len(self.paths)} frames, the official split has {expected} "
                          "(a sequence incomplete or missing?); results will not compare with published ones",
                          stacklevel=2)
        M = torch.stack(mats)
        self.x = M[:, :3, 3].float()
        self.q = matrix_to_quat(M[:, :3, :3]).float()
        self._init_common(transform, cache)
