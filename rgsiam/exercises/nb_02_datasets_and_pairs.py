"""Exercise checks of notebook 02, datasets and pairs (``notebooks/02_datasets_and_pairs.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _bool_pair, _close, _near_miss, _number, _numbers


@register("02.1", "02_datasets_and_pairs", "value",
          "A training split of 4 sequences of 1000 frames: how many Next pairs point backwards?")
def _check_02_1(answer: Any) -> Optional[str]:
    import torch

    from rgsiam.data.pairs import next_references

    seq = torch.arange(4).repeat_interleave(1000).tolist()
    frame = torch.arange(1000).repeat(4).tolist()
    ref = int((next_references(seq, frame) < torch.arange(4000)).sum())
    a = _number(answer)
    if a == ref:
        return None
    if a == 1:
        return "the last frame of *each* sequence has no next frame, not only the last frame of the split"
    if a == 0:
        return "a frame without a following frame still needs a reference: look at the last frame of a sequence"
    return "count the frames that have no following frame in their own sequence"


@register("02.2", "02_datasets_and_pairs", "value",
          "A Cambridge row stores W P Q R = 0.5 0.5 0.5 0.5 (world-to-camera): the q (w, x, y, z) Cambridge returns?")
def _check_02_2(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    stored = torch.tensor([0.5, 0.5, 0.5, 0.5], dtype=torch.float64)
    ref = G.qconj(stored)
    a = torch.tensor(_numbers(answer, 4), dtype=torch.float64)
    if torch.allclose(a, ref, atol=1e-6):
        return None
    if torch.allclose(a, stored, atol=1e-6):
        return "that is the file's WPQR (world-to-camera): the loader conjugates it on read (camera-to-world)"
    if torch.allclose(a, -ref, atol=1e-6):
        return "the same rotation, but on the wrong hemisphere (w < 0): the datasets keep w >= 0"
    if torch.allclose(a, -stored, atol=1e-6):
        return "negating all four components gives the same rotation again: only the vector part changes sign"
    return "the loader returns the conjugate of the stored world-to-camera WPQR; keep (w, x, y, z) order"


@register("02.3", "02_datasets_and_pairs", "value",
          "Under paper_transforms (shorter side 256, crop 224), the share of a 1920 x 1080 image's width kept "
          "(two decimals).")
def _check_02_3(answer: Any) -> Optional[str]:
    ref = 224 / round(1920 * 256 / 1080)  # Cambridge Landmarks' frames
    a = _number(answer)
    if _close(a, ref, 0.005):
        return None
    if _close(a, 224 / 1920, 0.005):
        return "the image is resized first (shorter side 256) and cropped after"
    if _close(a, 224 / 256, 0.005):
        return "256 is the *shorter* side (the height); the width becomes larger"
    return _near_miss(a, ref, "two decimals") or (
        "resize so that the height is 256 (the width scales too), then take the 224 crop")


@register("02.4", "02_datasets_and_pairs", "choice",
          "Are [1, 0, 3, 4, 2] and [1, 0, 2, 4, 3] valid Random pairings? Answer (True/False, True/False).")
def _check_02_4(answer: Any) -> Optional[str]:
    def valid(p):
        return sorted(p) == list(range(len(p))) and all(i != j for i, j in enumerate(p))

    ref = (valid([1, 0, 3, 4, 2]), valid([1, 0, 2, 4, 3]))
    answer = _bool_pair(answer)
    if answer is None:
        return "answer with a pair of booleans, e.g. (True, False)"
    if answer == ref:
        return None
    if answer[1]:
        return "in the second permutation, look at what index 2 is paired with"
    return "the first one is a permutation with no fixed point: every image gets another image"


@register("02.5", "02_datasets_and_pairs", "value",
          "7-Scenes chess (TrainSplit 1, 2, 4, 6; TestSplit 3, 5; 1000 frames each): (the sequence "
          "default_validation holds out, frames left to train on)?")
def _check_02_5(answer: Any) -> Optional[str]:
    import torch

    from rgsiam.data import default_validation, holdout_sequences

    class _ChessTrain:  # the official chess train split as a loader holds it: poses and names, no image
        split, scene, scene_dir = "train", "chess", None

        def __init__(self):
            self.seq = [s for s in (1, 2, 4, 6) for _ in range(1000)]
            self.frame = [f for _ in (1, 2, 4, 6) for f in range(1000)]
            self.paths = [f"seq-{s:02d}/frame-{f:06d}.color.png" for s, f in zip(self.seq, self.frame)]
            self.x, self.q = torch.zeros(len(self.seq), 3), torch.tensor([[1.0, 0, 0, 0]]).repeat(len(self.seq), 1)

        def __len__(self):
            return len(self.seq)

    train = _ChessTrain()
    held = default_validation(train)
    train_part, _ = holdout_sequences(train, held)
    ref = (held[0], len(train_part))
    s, n = _numbers(answer, 2)
    if (s, n) == ref:
        return None
    if s in (3, 5):
        return (f"sequence {s:g} is in TestSplit: validation is taken out of the official train split, never out of "
                "the test split")
    if s != ref[0]:
        return "not the sequence default_validation holds out: read its docstring (help(default_validation))"
    if n == len(train):
        return "the held-out sequence is not trained on: its frames leave the training part"
    if n == len(train) + 1000:
        return "TestSplit's frames are never trained on either: count TrainSplit's sequences only"
    return "count the frames of the training sequences that are not held out"
