"""The pretraining recipe (from a mutation review): the bank's per-member position normalisation and centre cut,
the seed choosing batches, crops and initial weights, the cosine lr, the relative targets in the reference
camera's frame, and the pair partner at a sequence's end. Some tests call private helpers of rgsiam.pretrain."""
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

import rgsiam.pretrain as P
from rgsiam.features import resized_bank


@pytest.fixture(scope="module")
def bank(small_family):
    root, members = small_family
    return P.FamilyBank(members, resize=36, root=root)


def test_bank_positions_have_zero_mean_and_unit_rms_radius_per_member(bank):
    for m in range(len(bank.names)):
        x = bank.x_norm[bank.member == m].double().numpy()
        assert np.allclose(x.mean(0), 0, atol=1e-5)
        assert np.sqrt((np.linalg.norm(x, axis=1) ** 2).mean()) == pytest.approx(1.0, abs=1e-5)


def test_bank_cuts_wide_frames_to_their_centre_columns(small_family, bank):
    root, members = small_family
    full = [resized_bank(members[1].dataset(s, root=root), 36) for s in ("train", "test")]
    full = torch.cat(full)  # the street: 64 x 36 at resize 36; the room is 48 x 36
    w = bank.bank.shape[3]
    assert (full.shape[3], w) == (64, 48)
    assert torch.equal(bank.bank[bank.member == 1], full[..., 8:56])


def _record_crops(monkeypatch):
    seen = []
    real = P.crop_images

    def rec(bank, idx, top, left, size):
        seen.append((idx.clone(), top.clone(), left.clone()))
        return real(bank, idx, top, left, size)

    monkeypatch.setattr(P, "crop_images", rec)
    return seen


def test_seed_chooses_the_batches_and_crops(bank, monkeypatch):
    seen = _record_crops(monkeypatch)
    for seed in (0, 5):
        P.pretrain(data=bank, steps=1, batch_size=16, image_size=32, resize=36, progress=False, seed=seed)
    (i0, t0, l0), (i5, t5, l5) = seen
    assert not (torch.equal(i0, i5) and torch.equal(t0, t5) and torch.equal(l0, l5))


def test_seed_chooses_the_initial_weights(bank, monkeypatch):
    inits = []
    real = P._PretrainNet

    class Rec(real):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            inits.append({k: v.clone() for k, v in self.backbone.state_dict().items()})

    monkeypatch.setattr(P, "_PretrainNet", Rec)
    P.pretrain(data=bank, steps=1, batch_size=4, image_size=32, resize=36, progress=False, seed=5)
    torch.manual_seed(5)
    expected = real(len(bank.names), "pose").backbone.state_dict()
    assert all(torch.equal(inits[0][k], expected[k]) for k in expected)


def test_lr_follows_a_cosine_from_lr_to_zero(bank, monkeypatch):
    lrs = []
    real = torch.optim.Adam

    class Rec(real):
        def step(self, *a, **k):
            lrs.append(self.param_groups[0]["lr"])
            return super().step(*a, **k)

    monkeypatch.setattr(P.torch.optim, "Adam", Rec)
    P.pretrain(data=bank, steps=4, batch_size=4, image_size=32, resize=36, lr=1e-3, progress=False)
    assert lrs == pytest.approx([1e-3 * 0.5 * (1 + math.cos(math.pi * s / 4)) for s in range(4)], rel=1e-12)


class _Data:
    """A FamilyBank stand-in: one sequence of N frames with known poses."""

    def __init__(self, n=12, seq=None):
        g = torch.Generator().manual_seed(0)
        self.bank = torch.randint(0, 256, (n, 3, 36, 36), dtype=torch.uint8, generator=g)
        self.seq = torch.zeros(n, dtype=torch.long) if seq is None else seq
        self.x_norm = torch.randn(n, 3, generator=g)
        q = torch.tensor(Rotation.random(n, random_state=3).as_quat()[:, [3, 0, 1, 2]], dtype=torch.float32)
        self.q = q * q[:, :1].sign()
        self.member = torch.zeros(n, dtype=torch.long)

    def __len__(self):
        return len(self.seq)


def test_relative_targets_are_in_the_reference_cameras_frame(monkeypatch):
    data = _Data()
    seen = _record_crops(monkeypatch)
    targets = []
    monkeypatch.setattr(P, "_pose_loss", lambda pred, x, q, beta: targets.append((x, q)) or pred.sum() * 0)
    net = P._PretrainNet(1, "relative")
    P._step_loss(net, data, torch.arange(6), "relative", 32, 1.0, 3, torch.Generator().manual_seed(1))
    a, r = seen[0][0].chunk(2)
    x_rel, q_rel = targets[0]

    def to_r(q):
        return Rotation.from_quat(q.double().numpy()[:, [1, 2, 3, 0]])

    Ra, Rr = to_r(data.q[a]), to_r(data.q[r])
    want_x = Rr.inv().apply((data.x_norm[a] - data.x_norm[r]).double().numpy())  # R_ref^T (x - x_ref)
    assert np.allclose(x_rel.numpy(), want_x, atol=1e-5)
    assert np.allclose((to_r(q_rel).inv() * (Rr.inv() * Ra)).magnitude(), 0, atol=1e-4)


def test_pair_partner_steps_back_at_the_end_of_a_sequence():
    data = _Data(10, seq=torch.tensor([0] * 5 + [1] * 5))
    g = torch.Generator().manual_seed(0)
    last, first = torch.full((64,), 4), torch.full((64,), 5)
    assert (P._pair_partner(data, last, 1, g) == 3).all()  # frame 5 is in the next sequence: frame 3
    assert (P._pair_partner(data, first, 1, g) == 6).all()
