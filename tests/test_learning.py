"""The model learns: SiameseNet (compact CNN) with the full RGSiamLoss overfits two fixed batches of the tiny
indoor scene. A broken gradient path (a detach, a frozen head, a loss that ignores the prediction, an optimiser
that misses the parameters) leaves the loss where it starts and fails this test."""

import pytest
import torch
from torch.utils.data import default_collate

from rgsiam.data import PairDataset, SyntheticScene, small_transforms
from rgsiam.losses import RGSiamLoss
from rgsiam.model import SiameseNet


def _fixed_batches(size: int = 32) -> list[dict]:
    """Two batches of eight "next" pairs, centre-cropped (no random draw in the data)."""
    scene = SyntheticScene("indoor", "tiny")
    scene.ensure()
    pairs = PairDataset(scene.dataset("train", transform=small_transforms(size, train=False)), "next")
    return [default_collate([pairs[i] for i in idx]) for idx in (range(0, 8), range(40, 48))]


def _losses(model, crit, batches) -> dict[str, float]:
    """Eval-mode loss parts averaged over the batches; ``weighted`` is eq. final_loss without the constant
    ``s_x + s_q`` of the learned weighting (which can make the total negative)."""
    model.eval()
    acc: dict[str, float] = {}
    with torch.no_grad():
        for b in batches:
            total, parts = crit(model(b["image"], b["image_ref"]), b)
            parts = {k: float(v) for k, v in parts.items()}
            parts["weighted"] = parts["total"] - parts["s_x"] - parts["s_q"]
            for k, v in parts.items():
                acc[k] = acc.get(k, 0.0) + v / len(batches)
    model.train()
    return acc


@pytest.fixture
def one_thread():
    """One torch thread for this test: the model is small, and a second thread only adds synchronisation (on a
    busy machine it multiplies the run time); conftest's autouse fixture restores the count afterwards."""
    torch.set_num_threads(1)
    yield


def test_overfits_two_fixed_batches(one_thread):
    torch.manual_seed(0)
    batches = _fixed_batches()
    model = SiameseNet("compact", hidden=128)
    crit = RGSiamLoss()  # G+C+R+M with MDLoss, the paper's full loss
    opt = torch.optim.Adam(list(model.parameters()) + list(crit.parameters()), lr=3e-3)
    before = _losses(model, crit, batches)
    for step in range(60):
        b = batches[step % 2]
        total, _ = crit(model(b["image"], b["image_ref"]), b)
        opt.zero_grad()
        total.backward()
        opt.step()
    after = _losses(model, crit, batches)
    assert after["weighted"] < before["weighted"] / 10, (before, after)
    assert after["L_Gq"] < before["L_Gq"] / 10 and after["L_Gx"] < before["L_Gx"] / 3, (before, after)
