"""RGSiamLoss wiring (from a mutation review): exact twin predictions leave only the regulariser s_x + s_q (a
RelLoss fed (ref, cur) would not), and every pair term refuses a single stream."""
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from rgsiam import losses as L
from rgsiam.model import PairOut, PoseOut


def _perfect_pair(B=5, D=6, seed=3):
    """Labels from scipy, and predictions that are exactly right (raw quaternions scaled by positive factors)."""
    rng = np.random.default_rng(seed)
    R, Rr = Rotation.random(B, random_state=1), Rotation.random(B, random_state=2)
    def wxyz(r):  # scipy's scalar-last quaternion as (w, x, y, z) on w >= 0
        q = r.as_quat()[:, [3, 0, 1, 2]]
        return q * np.sign(q[:, :1])

    x, xr = rng.normal(size=(B, 3)) * 3, rng.normal(size=(B, 3)) * 3
    q, qr, qrel = wxyz(R), wxyz(Rr), wxyz(Rr.inv() * R)  # q_rel = conj(q_ref) q: R_ref^T R

    def t(a):
        return torch.tensor(a, dtype=torch.float64)

    batch = dict(x=t(x), q=t(q), x_ref=t(xr), q_ref=t(qr), x_rel=t(x - xr), q_rel=t(qrel))
    f = rng.normal(size=(B, D))
    f_ref = f + 1e3  # features far apart: the MDLoss hinge is inactive (margin <= ||x-x_ref|| + 10 * 2)
    cur = PoseOut(t(x), t(2.0 * q), t(f))
    ref = PoseOut(t(xr), t(3.0 * qr), t(f_ref))
    return PairOut(cur, ref, t(x - xr), t(0.5 * qrel)), batch


def test_rgsiam_loss_of_perfect_twin_predictions_is_its_regulariser():
    out, b = _perfect_pair()
    total, parts = L.RGSiamLoss("G+C+R+M").double()(out, b)
    for k in ("L_Gx", "L_Gq", "L_Cx", "L_Cq", "L_Rx", "L_Rq", "L_metric"):
        assert parts[k] == pytest.approx(0.0, abs=1e-9), k
    assert total.item() == pytest.approx(0.0 + -3.0, abs=1e-9)  # s_x + s_q


@pytest.mark.parametrize("terms", ["G+C", "G+R", "G+M", "G+C+R+M"])
def test_every_pair_term_refuses_a_single_stream_with_a_clear_error(terms):
    out, b = _perfect_pair()
    with pytest.raises(ValueError, match="need a pair output"):
        L.RGSiamLoss(terms).double()(out.cur, b)
