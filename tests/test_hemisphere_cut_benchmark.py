"""benchmarks/hemisphere_cut.py: its labels are the loaders', and its counts are right on a hand-made path."""

import math

import pytest
import torch
from benchmark_script import load

from rgsiam.data import SyntheticScene


def _module():
    return load("hemisphere_cut")


@pytest.mark.parametrize("kind", ["indoor", "outdoor"])
def test_labels_are_the_rendered_scenes_labels(kind, tmp_path):
    scene = SyntheticScene(kind, "tiny")
    scene.ensure(tmp_path)
    train, test = (scene.dataset(split, root=tmp_path) for split in ("train", "test"))
    got = _module().labels(scene)
    for ds in (train, test):
        for s in sorted(set(ds.seq)):
            mine = torch.tensor([i for i, t in enumerate(ds.seq) if t == s])
            assert torch.allclose(got[s - 1].float(), ds.q[mine], atol=1e-6)


def _about_z(deg):  # (w, x, y, z) of rotations about z, on w >= 0
    h = torch.tensor(deg, dtype=torch.float64) * math.pi / 360
    q = torch.stack([h.cos(), 0 * h, 0 * h, h.sin()], -1)
    return q * torch.where(q[:, :1] < 0, -1.0, 1.0)


def test_count_finds_the_pair_that_crosses_w_0_and_no_other():
    m = _module()
    # 170 -> 178 -> 186 degrees: 186 is stored as -174 (w >= 0), 2 away from its neighbour in L_Gq; 100 -> 120 not
    c = m.count([_about_z([170.0, 178.0, 186.0]), _about_z([100.0, 120.0])])
    assert c == {"frames": 5, "near": 3, "pairs": 3, "jumps": 1}
    assert m.row("x", c) == "| x | 5 | 3 (60.0 %) | 1 of 3 (33.33 %) |"
