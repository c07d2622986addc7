"""The model learns: SiameseNet (compact CNN) with the full RGSiamLoss overfits two fixed batches of the tiny
indoor scene: every term of eq. final_loss falls and every parameter moves. A frozen head or an optimiser that
misses parameters leaves a parameter where it starts; a loss that ignores the prediction or a detach that cuts
a term's only path leaves that term where it starts. Either fails these tests."""

import pytest
import torch
from torch.utils.data import default_collate

from rgsiam.data import PairDataset, SyntheticScene, small_transforms
from rgsiam.losses import RGSiamLoss
from rgsiam.model import SiameseNet


def _fixed_batches(size: int = 32, strategy: str = "next") -> list[dict]:
    """Two batches of eight pairs ("next", or "random" with the fixed seed 0), centre-cropped (no random draw in
    the data)."""
    scene = SyntheticScene("indoor", "tiny")
    scene.ensure()
    pairs = PairDataset(scene.dataset("train", transform=small_transforms(size, train=False)), strategy)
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


def _overfit(batches, steps: int) -> tuple[dict, dict]:
    """Loss parts before and after ``steps`` Adam steps on the two batches in turn (full RGSiamLoss); asserts
    that every parameter moved (a frozen head or a parameter the optimiser misses stays put, and the backbone
    can make up for it in the losses)."""
    torch.manual_seed(0)
    model = SiameseNet("compact", hidden=128)
    crit = RGSiamLoss()  # G+C+R+M with MDLoss, the paper's full loss
    opt = torch.optim.Adam(list(model.parameters()) + list(crit.parameters()), lr=3e-3)
    named = [*model.named_parameters(), *(("loss." + k, v) for k, v in crit.named_parameters())]
    start = {k: v.detach().clone() for k, v in named}
    before = _losses(model, crit, batches)
    for step in range(steps):
        b = batches[step % 2]
        total, _ = crit(model(b["image"], b["image_ref"]), b)
        opt.zero_grad()
        total.backward()
        opt.step()
    still = [k for k, v in named if torch.equal(v.detach(), start[k])]
    assert not still, f"parameters that never moved: {still}"
    return before, _losses(model, crit, batches)


def test_overfits_two_fixed_batches(one_thread):
    before, after = _overfit(_fixed_batches(), 60)
    assert after["weighted"] < before["weighted"] / 10, (before, after)
    assert after["L_Gq"] < before["L_Gq"] / 10 and after["L_Gx"] < before["L_Gx"] / 3, (before, after)
    # the relative rotation terms (relative head: L_Rq; global head through eq. e:rel_ort: L_Cq)
    assert after["L_Rq"] < before["L_Rq"] / 10 and after["L_Cq"] < before["L_Cq"] / 10, (before, after)


def test_relative_position_terms_fall_on_random_pairs(one_thread):
    """L_Rx and L_Cx. On "next" pairs the untrained net, which predicts about the same pose for both images,
    already scores about ``||x_rel||`` (the step between neighbouring frames, below the global error a short
    overfit reaches), so these terms need pairs across the scene: random references, ``||x_rel||`` near the
    scene's size."""
    batches = _fixed_batches(strategy="random")
    step = torch.cat([b["x_rel"] for b in batches]).norm(dim=1).mean()
    before, after = _overfit(batches, 100)
    assert before["L_Cx"] == pytest.approx(step.item(), rel=0.1)  # the trivial score: the twins predict alike
    assert after["L_Rx"] < 0.75 * before["L_Rx"] and after["L_Cx"] < 0.75 * before["L_Cx"], (before, after)
    assert after["weighted"] < before["weighted"] / 10, (before, after)
