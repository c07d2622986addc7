"""Image pairs for the Siamese network: the paper's Reference Image Analysis ("next" vs "random" references).

``PairDataset(base, "next")`` pairs each frame with the following frame of the same sequence (the last frame of a
sequence with the one before it); ``"random"`` pairs each image with another image drawn by a random permutation
without fixed points (a derangement: no image is its own reference and no image is the reference of two
images), redrawn every epoch by :meth:`PairDataset.set_epoch`. This is a departure from the paper, which
"generate[s] only one reference image for each image" (Reference Image Analysis): the trainer calls
``set_epoch`` every epoch, so each image meets a new random reference every epoch (one fixed epoch number
would give the paper's single reference). Each item also carries the ground-truth relative pose of eq. ``e:rel_pos`` /
``e:rel_ort``: ``x_rel = x - x_ref``, ``q_rel = conj(q_ref) * q`` on the hemisphere ``w >= 0``
(:func:`rgsiam.geometry.relative_pose`). With camera-to-world ``q`` for every dataset, ``q_rel`` is the
rotation of the current camera in the reference camera's frame. Both strategies pair only frames of the dataset
they are given: build a PairDataset on each part of :func:`rgsiam.data.splits.holdout_sequences`, and no pair
crosses the split.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

from ..geometry import relative_pose


def _sequences(seq, frame) -> list[list[int]]:
    """Dataset indices grouped by sequence, each group ordered by frame number. ``seq`` and ``frame`` are
    sequences of numbers (lists, tensors or arrays; a tensor's elements become Python numbers, since 0-d
    tensors hash by identity and would each make a group of their own)."""
    seq = seq.tolist() if hasattr(seq, "tolist") else seq
    frame = frame.tolist() if hasattr(frame, "tolist") else frame
    groups: dict = {}
    for i, s in enumerate(seq):
        groups.setdefault(s, []).append(i)
    return [sorted(g, key=lambda i: frame[i]) for g in groups.values()]


def next_references(seq, frame) -> torch.Tensor:
    """``(N,)`` index of the next frame of the same sequence (the previous one for a sequence's last frame;
    a one-frame sequence references itself)."""
    ref = torch.empty(len(seq), dtype=torch.long)
    for g in _sequences(seq, frame):
        for j, i in enumerate(g):
            ref[i] = g[j + 1] if j + 1 < len(g) else g[max(j - 1, 0)]
    return ref


def derangement(n: int, generator: torch.Generator) -> torch.Tensor:
    """Uniformly random permutation of ``range(n)`` with no fixed point (rejection sampling, ~e draws)."""
    if n < 2:
        raise ValueError(f"random pairing needs at least 2 images, got {n}")
    ar = torch.arange(n)
    while True:
        p = torch.randperm(n, generator=generator)
        if not (p == ar).any():
            return p


def negative_references(ref: torch.Tensor, seq, frame) -> torch.Tensor:
    """``(N,)`` the triplet loss's negative: the frame after the reference in the reference's sequence; where
    that does not exist or is the current frame, the frame before the reference (then further frames outwards,
    skipping the current frame; a sequence too short for that gives the reference itself)."""
    pos = {}
    groups = _sequences(seq, frame)
    for g in groups:
        for j, i in enumerate(g):
            pos[i] = (g, j)
    neg = torch.empty_like(ref)
    for i, r in enumerate(ref.tolist()):
        g, j = pos[r]
        # outwards from the reference: j+1, j-1, j+2, ... (a lazy search: only the current frame is skipped, so
        # it ends within the first few candidates)
        outwards = (k for d in range(1, len(g)) for k in (j + d, j - d) if 0 <= k < len(g) and g[k] != i)
        neg[i] = g[next(outwards, j)]
    return neg


class PairDataset(Dataset):
    """Pairs of a base pose dataset (:class:`SevenScenes`, :class:`Cambridge`, ...).

    Item: ``image``, ``image_ref`` ``(C, H, W)`` (each through the base's transform, so cropped independently),
    ``x``, ``x_ref``, ``x_rel`` ``(3,)``, ``q``, ``q_ref``, ``q_rel`` ``(4,)``, ``index``, ``ref_index``, ``seq``,
    ``frame``; with ``with_negative=True`` also ``image_neg``, ``x_neg``, ``q_neg``, ``neg_index``
    (:func:`negative_references`). ``.ref_index`` ``(N,)`` holds every frame's reference; ``.x`` / ``.q`` are the
    base's.
    """

    def __init__(self, base, strategy: str = "next", seed: int = 0, with_negative: bool = False):
        if strategy not in ("next", "random"):
            raise ValueError(f"strategy must be 'next' or 'random', got {strategy!r}")
        self.base, self.strategy, self.seed, self.with_negative = base, strategy, int(seed), with_negative
        self.epoch = 0
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Redraw the random references for ``epoch`` (deterministic in ``seed`` and ``epoch``; "next" is fixed)."""
        self.epoch = int(epoch)
        if self.strategy == "next":
            if hasattr(self, "ref_index"):  # fixed, found once
                return
            self.ref_index = next_references(self.base.seq, self.base.frame)
        else:
            from ..sampler import epoch_generator  # the epoch's own seed, as the shuffle's (rgsiam.sampler)

            self.ref_index = derangement(len(self.base), epoch_generator(self.seed, self.epoch))
        self.neg_index = negative_references(self.ref_index, self.base.seq, self.base.frame)

    @property
    def x(self) -> torch.Tensor:
        """The base dataset's positions ``(N, 3)``."""
        return self.base.x

    @property
    def q(self) -> torch.Tensor:
        """The base dataset's unit quaternions ``(N, 4)``."""
        return self.base.q

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict:
        a = self.base[i]
        i = a["index"]
        r = int(self.ref_index[i])
        b = self.base[r]
        x_rel, q_rel = relative_pose(a["x"], a["q"], b["x"], b["q"])
        out = dict(image=a["image"], image_ref=b["image"], x=a["x"], q=a["q"], x_ref=b["x"], q_ref=b["q"],
                   x_rel=x_rel, q_rel=q_rel, index=i, ref_index=r, seq=a["seq"], frame=a["frame"])
        if self.with_negative:
            n = int(self.neg_index[i])
            c = self.base[n]
            out.update(image_neg=c["image"], x_neg=c["x"], q_neg=c["q"], neg_index=n)
        return out
