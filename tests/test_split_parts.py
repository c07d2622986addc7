"""Behaviour found untested by a mutation review of rgsiam/splits (each test fails on a planted mistake there)."""

import torch

from rgsiam.data.splits import holdout_sequences


class Base:
    """A pose-dataset stand-in: sequence 1 holds frames 0, 2, 4 (strided), sequence 2 frames 0..5."""

    split = "train"

    def __init__(self):
        self.seq = [1, 1, 1, 2, 2, 2, 2, 2, 2]
        self.frame = [0, 2, 4, 0, 1, 2, 3, 4, 5]
        self.paths = [f"s{s}/f{f}" for s, f in zip(self.seq, self.frame)]
        self.x, self.q = torch.arange(27.0).view(9, 3), torch.zeros(9, 4)

    def __len__(self):
        return len(self.seq)

    def __getitem__(self, i):
        return {"index": i, "path": self.paths[i]}


def test_a_parts_frames_are_the_base_rows_at_its_indices():
    base = Base()
    fit, val = holdout_sequences(base, [2])
    assert val.frame == [0, 1, 2, 3, 4, 5] and fit.frame == [0, 2, 4]
    assert val.paths == base.paths[3:] and torch.equal(val.x, base.x[3:])


def test_negative_indices_count_from_the_end():
    _, val = holdout_sequences(Base(), [2])
    it = val[-1]
    assert it["index"] == len(val) - 1 and it["base_index"] == 8 and it["path"] == "s2/f5"
