"""Validation split: whole training sequences held out of a dataset's official ``train`` split.

The loaders' ``train`` and ``test`` are the official splits, untouched, so published protocols stay reproducible.
Model selection (``best.pt``, early stopping, any setting) needs data that is neither trained on nor the test
split: :func:`holdout_sequences` takes whole sequences out of ``train``. Whole sequences, never single frames:
consecutive frames of one sequence are nearly the same image, so a frame held out beside its neighbours would be
validated on what was trained on. A :class:`~rgsiam.data.PairDataset` built on each part pairs frames of that part
only ("next" within a sequence, "random" by a derangement of the part), so no pair crosses the split.

:func:`default_validation` names the sequence held out by default: the highest-numbered training sequence. For
the synthetic presets (:data:`SYNTHETIC_VALIDATION`) that is sequence 5 of ``cpu`` (training 1, 2, 4, 5; test 3,
6) and 2 of ``tiny`` (training 1, 2; test 3). A scene with a single training sequence (7-Scenes heads trains on
sequence 2 only) has no whole sequence to spare: :func:`default_validation` raises, and such a scene trains on
all of ``train`` and reports its final model, selected on nothing.

Usage (the validation part evaluated with the test transform: split a second view of ``train`` loaded with it;
no image is read until an item is asked for)::

    train = SevenScenes(root, "chess", "train", transform=small_transforms(64, train=True))
    val_seqs = default_validation(train)                         # (6,)
    fit_part, _ = holdout_sequences(train, val_seqs)
    _, val = holdout_sequences(SevenScenes(root, "chess", "train", transform=small_transforms(64, False)), val_seqs)
"""

from __future__ import annotations

import operator
import warnings
from collections.abc import Callable, Iterable

from torch.utils.data import Dataset

from .synthetic import PRESETS, training_sequences

__all__ = ["SequenceSubset", "holdout_sequences", "check_holdout", "default_validation", "SYNTHETIC_VALIDATION"]


def _last_training_sequence(params: dict) -> tuple[int, ...]:
    train = training_sequences(params)
    return (max(train),) if len(train) > 1 else ()


SYNTHETIC_VALIDATION = {key: _last_training_sequence(p) for key, p in PRESETS.items()}
"""Default validation sequences of the synthetic presets, ``{(kind, size): (sequence,)}``."""


class SequenceSubset(Dataset):
    """The frames of a pose dataset ``base`` at ``indices``, as a pose dataset of their own.

    Items are ``base``'s items (same transform, same cache) with ``index`` renumbered ``0 .. len - 1`` and
    ``base_index`` added, so :class:`~rgsiam.data.PairDataset`, :func:`rgsiam.evaluate.predict` and
    :func:`rgsiam.gist.dataset_gist` treat the part as a dataset. ``.x`` ``(n, 3)``, ``.q`` ``(n, 4)``,
    ``.seq``, ``.frame``, ``.paths`` are ``base``'s rows at ``indices``; ``.split`` is ``"train"`` or ``"val"``.
    """

    def __init__(self, base, indices: list[int], split: str):
        self.base, self.indices, self.split = base, [int(i) for i in indices], split
        self.x, self.q = base.x[self.indices], base.q[self.indices]
        self.seq = [base.seq[i] for i in self.indices]
        self.frame = [base.frame[i] for i in self.indices]
        self.paths = [base.paths[i] for i in self.indices]
        self.scene_dir, self.scene = getattr(base, "scene_dir", None), getattr(base, "scene", None)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} frames")
        i = int(i) % len(self)
        item = dict(self.base[self.indices[i]])
        item["base_index"], item["index"] = item["index"], i
        return item

    def raw(self, i: int):
        """Decoded image ``i`` as uint8 ``(3, H, W)`` (``base.raw``, so from its cache when enabled)."""
        return self.base.raw(self.indices[i])

    def image(self, i: int):
        """Untransformed image ``i``: float32 ``(3, H, W)`` in [0, 1]."""
        return self.base.image(self.indices[i])

    def preload(self) -> SequenceSubset:
        """Decode this part's images into ``base``'s cache (needs ``cache`` enabled); returns ``self``."""
        if getattr(self.base, "cache", False) is False:
            raise ValueError("preload() needs the dataset built with cache=True (or cache=<size>)")
        for i in self.indices:
            self.base.raw(i)
        return self

    def __repr__(self) -> str:
        seqs = sorted(set(self.seq))
        return f"SequenceSubset({self.scene_dir}, split={self.split!r}, sequences={seqs}, frames={len(self)})"


def _sequences(base) -> list[int]:
    if not hasattr(base, "seq") or len(base.seq) != len(base):
        raise ValueError(f"{type(base).__name__} has no per-frame .seq list: cannot split it by sequence")
    return sorted(set(int(s) for s in base.seq))


def _check_train_split(base) -> None:
    split = getattr(base, "split", "train")
    if split != "train":
        raise ValueError(f"validation sequences come out of the official 'train' split, got a {split!r} dataset "
                         f"({base!r}); the test split is never used for validation")


def _test_sequences(base) -> list[int]:
    """The test split's sequence numbers, read (poses only, no image) for an error message; [] when unknown."""
    try:
        with warnings.catch_warnings():  # a short test split's count warning would stand beside the error
            warnings.simplefilter("ignore")
            test = type(base)(base.scene_dir.parent, base.scene, "test")
        return sorted(set(test.seq))
    except Exception:  # only used to word an error: a scene without a readable test split gives no hint
        return []


_BOOL_DTYPES = {"bool", "torch.bool"}


def _sequence_numbers(sequences) -> list[int]:
    """``sequences`` as a list of ints; ``ValueError`` for anything but integers (``"12"``, ``[4.7]`` or ``[True]``
    would otherwise hold out sequences nobody named)."""
    bad = isinstance(sequences, (str, bytes)) or not isinstance(sequences, Iterable)
    items = [] if bad else list(sequences)
    try:  # operator.index: ints, numpy and 0-d torch integers; not floats, strings or (below) bools
        numbers = [operator.index(s) for s in items]
    except TypeError:
        bad = True
    if bad or any(isinstance(s, bool) or str(getattr(s, "dtype", "")) in _BOOL_DTYPES for s in items):
        raise ValueError(f"sequences must be sequence numbers such as [5], got {sequences!r}")
    return numbers


def holdout_sequences(base, sequences: Iterable[int]) -> tuple[SequenceSubset, SequenceSubset]:
    """Split a ``train`` dataset into ``(train_part, val_part)``: ``val_part`` holds every frame of ``sequences``,
    ``train_part`` every other frame, both in ``base``'s order.

    Args:
        base: a ``train`` split of :class:`~rgsiam.data.SevenScenes`, :class:`~rgsiam.data.Cambridge` or
            :meth:`SyntheticScene.dataset <rgsiam.data.SyntheticScene.dataset>` (anything with ``.seq``,
            ``.frame``, ``.x``, ``.q``, ``.paths`` and dict items carrying ``index``).
        sequences: sequence numbers (as in ``base.seq``) to hold out, at least one, not all.

    Returns:
        Two :class:`SequenceSubset` sharing ``base``'s transform and cache, with disjoint frames and disjoint
        sequences that together are ``base``.

    Raises ``ValueError`` for a dataset that is not a ``train`` split, no sequence, a sequence that is not a
    training sequence (a test sequence is named as such), or holding out every training sequence.
    """
    _check_train_split(base)
    wanted = check_holdout(sequences, _sequences(base), lambda: _test_sequences(base), repr(base))
    held = set(wanted)
    val = [i for i, s in enumerate(base.seq) if int(s) in held]
    rest = [i for i, s in enumerate(base.seq) if int(s) not in held]
    return SequenceSubset(base, rest, "train"), SequenceSubset(base, val, "val")


def check_holdout(sequences: Iterable[int], have: list[int], test_sequences: Callable[[], list[int]],
                  name: str) -> list[int]:
    """``sequences`` as the sorted validation sequence numbers to hold out of the training sequences ``have``;
    ``ValueError`` for none, one that is not a training sequence (``test_sequences()``, called only then, names
    the test sequences among them) or all of them. ``name`` is the dataset's, for the message. Shared by
    :func:`holdout_sequences` and ``rgsiam.build``, which checks a synthetic scene's before rendering it."""
    wanted = sorted(set(_sequence_numbers(sequences)))
    if not wanted:
        raise ValueError("holdout_sequences needs at least one validation sequence")
    bad = [s for s in wanted if s not in have]
    if bad:
        test = [s for s in bad if s in test_sequences()]
        why = f"{test} {'is a test sequence' if len(test) == 1 else 'are test sequences'}, never used for " \
              "validation; " if test else ""
        raise ValueError(f"validation sequence(s) {bad} not in the training split of {name}: {why}"
                         f"training sequences are {have}")
    if wanted == have:
        raise ValueError(f"holding out every training sequence {have} leaves nothing to train on")
    return wanted


def default_validation(base) -> tuple[int, ...]:
    """The default validation sequences of a ``train`` dataset: its highest-numbered training sequence, ``(s,)``.

    For 7-Scenes' official splits that is chess 6, fire 2, office 10, pumpkin 8, redkitchen 13, stairs 6; for the
    synthetic presets see :data:`SYNTHETIC_VALIDATION`; for Cambridge the highest ``seqN`` of
    ``dataset_train.txt``. Raises ``ValueError`` for a scene with a single training sequence (7-Scenes heads):
    holding it out would leave nothing to train on, and splitting it into frames would let the validation
    frames' near-duplicates be trained on. Such a scene trains on all of ``train`` and reports its final model.
    """
    _check_train_split(base)
    have = _sequences(base)
    if len(have) < 2:
        name = getattr(base, "scene", None) or type(base).__name__
        raise ValueError(f"{name} has a single training sequence {have}: no whole sequence can be held out for "
                         "validation; train on all of it without validation and report the final model")
    return (have[-1],)
