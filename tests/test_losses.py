"""Each loss against a value computed by hand from its equation, float64 gradcheck, zero-quaternion safety and
the term selection of RGSiamLoss."""

import math

import pytest
import torch

from rgsiam import losses as L
from rgsiam.geometry import qconj, qhemisphere, qmul, qnormalize, relative_pose, rotation_error_deg
from rgsiam.model import PairOut, PoseOut

S = 1 / math.sqrt(2)


def test_global_loss_by_hand():
    # sample 1: position off by (3, 4, 0) -> 5; sample 2: exact. mean = 2.5
    x = torch.tensor([[0.0, 0, 0], [1.0, 1, 1]])
    x_pred = torch.tensor([[3.0, 4, 0], [1.0, 1, 1]])
    # q = identity; q_pred = 2 * (cos45, 0, 0, sin45) -> normalised -> distance sqrt((1-S)^2 + S^2)
    q = torch.tensor([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    q_pred = torch.tensor([[2 * S, 0, 0, 2 * S], [5.0, 0, 0, 0]])
    Lx, Lq = L.global_loss(x_pred, q_pred, x, q)
    assert Lx.item() == pytest.approx(2.5)
    assert Lq.item() == pytest.approx(math.sqrt((1 - S) ** 2 + S**2) / 2, rel=1e-6)
    # L_Gq is literal (eq. global_ort_loss), not sign-invariant: -q is the same rotation, yet 2 away
    assert L.global_loss(x, -q, x, q)[1].item() == pytest.approx(2.0)


def test_learned_weighting_by_hand():
    w = L.LearnedWeighting()
    assert w.s_x.item() == 0.0 and w.s_q.item() == -3.0  # paper's initial values
    out = w(torch.tensor(2.0), torch.tensor(0.5))
    assert out.item() == pytest.approx(2.0 * 1 + 0 + 0.5 * math.exp(3) - 3)
    out.backward()
    # d/ds_x = -L_x exp(-s_x) + 1 ; d/ds_q = -L_q exp(-s_q) + 1
    assert w.s_x.grad.item() == pytest.approx(-1.0)
    assert w.s_q.grad.item() == pytest.approx(1 - 0.5 * math.exp(3), rel=1e-6)
    assert len(list(w.parameters())) == 2


def test_relative_pose_loss_by_hand():
    # predicted global poses: current at (1,0,0) rotated 90 deg about z, reference at origin, identity
    x_pred, x_ref_pred = torch.tensor([[1.0, 0, 0]]), torch.tensor([[0.0, 0, 0]])
    q_pred = torch.tensor([[3 * S, 0, 0, 3 * S]])  # unnormalised on purpose
    q_ref_pred = torch.tensor([[1.0, 0, 0, 0]])
    # ground-truth relative pose: (2, 0, 0), identity rotation
    x_rel, q_rel = torch.tensor([[2.0, 0, 0]]), torch.tensor([[1.0, 0, 0, 0]])
    Lcx, Lcq = L.relative_pose_loss(x_pred, q_pred, x_ref_pred, q_ref_pred, x_rel, q_rel)
    assert Lcx.item() == pytest.approx(1.0)  # |(1,0,0) - (2,0,0)|
    # q_rel_hat = conj(identity) * (S, 0, 0, S) = (S, 0, 0, S)
    assert Lcq.item() == pytest.approx(math.sqrt((S - 1) ** 2 + S**2), rel=1e-6)


def test_relative_pose_loss_is_zero_for_perfect_predictions():
    x, xr = torch.randn(8, 3), torch.randn(8, 3)
    q, qr = qnormalize(torch.randn(8, 4)), qnormalize(torch.randn(8, 4))
    x_rel, q_rel = relative_pose(x, q, xr, qr)
    Lcx, Lcq = L.relative_pose_loss(x, q * 2.5, xr, qr * 0.3, x_rel, q_rel)
    assert Lcx.item() < 1e-6 and Lcq.item() < 1e-6


def _zrot(deg):
    a = math.radians(deg)
    return torch.tensor([[math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]], dtype=torch.float64)


def test_relative_rotation_terms_score_zero_for_a_correct_pair_across_w0():
    """Current and reference labels on opposite sides of w = 0 (both stored with w >= 0): q at 179 deg about z,
    q_ref at 181 deg (stored as its negative, w >= 0). A correct prediction, whatever the signs the network
    outputs, scores 0 in L_Cq and L_Rq; the literal L_Rq would score 2 for half of them."""
    q, q_ref = qhemisphere(_zrot(179.0)), qhemisphere(_zrot(181.0))
    assert q[0, 3] > 0 > q_ref[0, 3] and q[0, 0] > 0 and q_ref[0, 0] > 0  # opposite hemispheres in z
    x, x_ref = torch.tensor([[1.0, 2, 3]], dtype=torch.float64), torch.tensor([[0.5, 2, 3]], dtype=torch.float64)
    x_rel, q_rel = relative_pose(x, q, x_ref, q_ref)
    assert q_rel[0, 0] >= 0 and rotation_error_deg(q_rel, _zrot(-2.0)).item() < 1e-6
    literal = []
    for s1 in (1.0, -1.0):
        for s2 in (1.0, -1.0):  # network outputs of either sign and any length, for both twins
            Lcx, Lcq = L.relative_pose_loss(x, s1 * 2.0 * q, x_ref, s2 * 0.5 * q_ref, x_rel, q_rel)
            assert Lcx.item() < 1e-12 and Lcq.item() < 1e-6
            Lrx, Lrq = L.relative_regression_loss(x_rel, s1 * 3.0 * q_rel, x_rel, q_rel)
            assert Lrx.item() < 1e-12 and Lrq.item() < 1e-6
            literal.append((qnormalize(s1 * q_rel) - q_rel).norm().item())
    assert max(literal) == pytest.approx(2.0)  # what the letter of eq. direc_rel_ort_loss would give


def test_relative_pose_loss_is_continuous_across_a_180_degree_relative_rotation():
    """True relative rotation 179.9 deg about z (label w > 0), predicted 180.1 deg (w < 0 before the flip to
    w >= 0): a 0.2 deg error. L_Cq is the chord of 0.2 deg; the literal ||q_rel_hat - q_rel|| would be near 2."""
    q_ref, q = _zrot(-79.9), _zrot(100.0)
    x = torch.zeros(1, 3, dtype=torch.float64)
    _, q_rel = relative_pose(x, q, x, q_ref)
    assert q_rel[0, 0] > 0 and rotation_error_deg(q_rel, _zrot(179.9)).item() < 1e-6
    q_hat = _zrot(100.2)
    _, q_rel_hat = relative_pose(x, q_hat, x, q_ref)
    assert (q_rel_hat - q_rel).norm().item() > 1.99  # the two land on opposite sides of w = 0
    _, Lcq = L.relative_pose_loss(x, q_hat, x, q_ref, x, q_rel)
    assert Lcq.item() == pytest.approx(2 * math.sin(math.radians(0.2) / 4), rel=1e-6)


def test_relative_rotation_terms_use_quat_distance():
    g = torch.Generator().manual_seed(3)
    q_rel = qhemisphere(qnormalize(torch.randn(16, 4, generator=g)))
    q_rel_pred = torch.randn(16, 4, generator=g)
    x = torch.zeros(16, 3)
    _, Lrq = L.relative_regression_loss(x, q_rel_pred, x, q_rel)
    u = q_rel_pred / q_rel_pred.norm(dim=1, keepdim=True)
    expected_r = torch.minimum((q_rel - u).norm(dim=1), (q_rel + u).norm(dim=1)).mean()
    assert Lrq.item() == pytest.approx(expected_r.item(), rel=1e-6)
    assert ((u * q_rel).sum(1) < 0).any()  # some rows need the sign flip
    q, qr = torch.randn(16, 4, generator=g), torch.randn(16, 4, generator=g)
    _, Lcq = L.relative_pose_loss(x, q, x, qr, x, q_rel)
    q_hat = qmul(qconj(qnormalize(qr)), qnormalize(q))
    expected = torch.minimum((q_hat - q_rel).norm(dim=1), (q_hat + q_rel).norm(dim=1)).mean()
    assert Lcq.item() == pytest.approx(expected.item(), rel=1e-6)
    assert ((q_hat * q_rel).sum(1) < 0).any()  # some rows need the sign flip


def test_relative_regression_loss_by_hand():
    x_rel = torch.tensor([[0.0, 0, 0], [0.0, 0, 1]])
    x_rel_pred = torch.tensor([[0.0, 2, 0], [0.0, 0, 1]])
    q_rel = torch.tensor([[1.0, 0, 0, 0], [0.0, 1, 0, 0]])
    q_rel_pred = torch.tensor([[0.0, 0, 0, 7.0], [0.0, 4, 0, 0]])
    Lrx, Lrq = L.relative_regression_loss(x_rel_pred, q_rel_pred, x_rel, q_rel)
    assert Lrx.item() == pytest.approx(1.0)  # (2 + 0) / 2
    assert Lrq.item() == pytest.approx(math.sqrt(2) / 2)  # (|(1,0,0,-1)| + 0) / 2


def test_metric_distance_loss_by_hand():
    # pair 1: d_x = 1, d_q = |(1,0,0,0) - (S,0,0,S)|, feature distance 3
    # pair 2: d_x = 0, d_q = 0, feature distance 1 -> hinge max(0 - 1, 0) = 0
    f = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    f_ref = torch.tensor([[3.0, 0.0], [0.0, 1.0]])
    x, x_ref = torch.tensor([[0.0, 0, 0], [1.0, 1, 1]]), torch.tensor([[1.0, 0, 0], [1.0, 1, 1]])
    q = torch.tensor([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    q_ref = torch.tensor([[S, 0, 0, S], [1.0, 0, 0, 0]])
    d_q = math.sqrt((1 - S) ** 2 + S**2)
    expected = max(1 + 10 * d_q - 3, 0) ** 2 / (2 * 2)
    assert L.metric_distance_loss(f, f_ref, x, q, x_ref, q_ref).item() == pytest.approx(expected, rel=1e-6)
    expected_a1 = max(1 + 1 * d_q - 3, 0) ** 2 / 4  # = 0: the margin 1.77 is below d = 3
    assert L.metric_distance_loss(f, f_ref, x, q, x_ref, q_ref, alpha=1.0).item() == pytest.approx(expected_a1)


def test_metric_margin_by_hand():
    # d_x = 1 and d_q = |(1,0,0,0) - (S,0,0,S)| for the first pair; the second has q_ref = -q, the same rotation
    x, x_ref = torch.tensor([[0.0, 0, 0], [0.0, 0, 0]]), torch.tensor([[1.0, 0, 0], [0.0, 3, 4]])
    q = torch.tensor([[1.0, 0, 0, 0], [S, 0, 0, S]])
    q_ref = torch.tensor([[S, 0, 0, S], [-S, 0, 0, -S]])
    d_q = math.sqrt((1 - S) ** 2 + S**2)
    margin = L.metric_margin(x, q, x_ref, q_ref, alpha=10.0)
    assert margin.tolist() == pytest.approx([1 + 10 * d_q, 5.0], rel=1e-6)


def test_metric_distance_loss_is_sign_invariant_in_q():
    # q_ref = -q is the same rotation: d_q = 0, so the margin is d_x alone (the literal ||q - q_ref|| would be 2)
    f, f_ref = torch.zeros(1, 2), torch.tensor([[0.5, 0.0]])
    x, x_ref = torch.zeros(1, 3), torch.tensor([[1.0, 0, 0]])
    q = torch.tensor([[S, 0, 0, S]])
    assert L.metric_distance_loss(f, f_ref, x, q, x_ref, -q).item() == pytest.approx((1 - 0.5) ** 2 / 2)
    # two orientations 2 degrees apart about z on either side of w = 0 (labels on the w >= 0 hemisphere)
    a, b = math.radians(179.0), math.radians(181.0)
    q1 = torch.tensor([[math.cos(a / 2), 0, 0, math.sin(a / 2)]])
    q2 = torch.tensor([[math.cos(b / 2), 0, 0, math.sin(b / 2)]])
    q2 = -q2  # w >= 0 again: q2 = (0.0087, 0, 0, -1.0) against q1 = (0.0087, 0, 0, 1.0)
    d_q = 2 * math.sin(math.radians(2.0) / 4)  # chord between the two unit quaternions, 1 degree of half-angle
    expected = max(1 + 10 * d_q - 0.5, 0) ** 2 / 2
    assert L.metric_distance_loss(f, f_ref, x, q1, x_ref, q2).item() == pytest.approx(expected, rel=1e-5)
    # same result whichever sign either label carries
    for s1 in (1, -1):
        for s2 in (1, -1):
            got = L.metric_distance_loss(f, f_ref, x, s1 * q1, x_ref, s2 * q2).item()
            assert got == pytest.approx(expected, rel=1e-5)


def test_contrastive_loss_by_hand():
    f = torch.zeros(2, 3)
    f_ref = torch.tensor([[0.5, 0, 0], [3.0, 0, 0]])
    # y = 1 (paper): only the hinge with margin m acts
    assert L.contrastive_loss(f, f_ref, margin=1.0).item() == pytest.approx((0.5**2 + 0) / 4)
    # the paper's margin 0.001 is below any realistic feature distance: the loss is then 0
    assert L.contrastive_loss(f, f_ref, margin=1e-3).item() == 0.0
    # y = 0 pulls together: (0.25 + 9) / 4
    assert L.contrastive_loss(f, f_ref, margin=1.0, y=0.0).item() == pytest.approx(9.25 / 4)
    y = torch.tensor([0.0, 1.0])
    assert L.contrastive_loss(f, f_ref, margin=4.0, y=y).item() == pytest.approx((0.25 + 1.0) / 4)


def test_triplet_loss_by_hand():
    fa = torch.tensor([[0.0, 0], [0.0, 0]])
    fp = torch.tensor([[1.0, 0], [2.0, 0]])
    fn = torch.tensor([[0.0, 2], [0.0, 1]])
    # [1 - 4 + 0.5]_+ = 0 ; [4 - 1 + 0.5]_+ = 3.5 ; sum
    assert L.triplet_loss(fa, fp, fn, margin=0.5).item() == pytest.approx(3.5)
    # a second case by hand, 3-d: pos = 1 + 1 = 2, neg = 4 + 0 + 1 = 5 -> [2 - 5 + 0.1]_+ = 0; swapped: [5 - 2 + 0.1] = 3.1
    a, p, n = torch.tensor([[1.0, 0, 0]]), torch.tensor([[0.0, 1, 0]]), torch.tensor([[-1.0, 0, 1]])
    assert L.triplet_loss(a, p, n, margin=0.1).item() == pytest.approx(0.0)
    assert L.triplet_loss(a, n, p, margin=0.1).item() == pytest.approx(3.1)


def test_triplet_loss_on_a_random_batch_against_plain_python():
    """Eq. triplet on a random (8, 5) batch, written out in plain Python floats: squared distances, hinge, sum
    (not mean). The margin is large enough that some hinges are active and some are not."""
    g = torch.Generator().manual_seed(4)
    fa, fp, fn = (torch.randn(8, 5, generator=g, dtype=torch.float64) for _ in range(3))
    margin = 1.5
    terms = []
    for a, p, n in zip(fa.tolist(), fp.tolist(), fn.tolist()):
        pos = sum((ai - pi) ** 2 for ai, pi in zip(a, p))
        neg = sum((ai - ni) ** 2 for ai, ni in zip(a, n))
        terms.append(max(pos - neg + margin, 0.0))
    assert 0 < sum(t == 0.0 for t in terms) < len(terms)  # both sides of the hinge are exercised
    assert L.triplet_loss(fa, fp, fn, margin=margin).item() == pytest.approx(sum(terms), rel=1e-12)


def _pair_batch(B=6, D=8, dtype=torch.float64, neg=True, zero_q=False):
    g = torch.Generator().manual_seed(1)
    x, xr = torch.randn(B, 3, generator=g, dtype=dtype), torch.randn(B, 3, generator=g, dtype=dtype)
    q = qnormalize(torch.randn(B, 4, generator=g, dtype=dtype)).abs()
    qr = qnormalize(torch.randn(B, 4, generator=g, dtype=dtype)).abs()
    x_rel, q_rel = relative_pose(x, q, xr, qr)
    batch = dict(x=x, q=q, x_ref=xr, q_ref=qr, x_rel=x_rel, q_rel=q_rel)

    def mk():
        qq = torch.zeros(B, 4, dtype=dtype) if zero_q else torch.randn(B, 4, generator=g, dtype=dtype)
        return PoseOut(torch.randn(B, 3, generator=g, dtype=dtype).requires_grad_(), qq.requires_grad_(),
                       torch.randn(B, D, generator=g, dtype=dtype).requires_grad_())

    out = PairOut(mk(), mk(), torch.randn(B, 3, generator=g, dtype=dtype).requires_grad_(),
                  (torch.zeros(B, 4, dtype=dtype) if zero_q else torch.randn(B, 4, generator=g, dtype=dtype)).requires_grad_(),
                  mk() if neg else None)
    return out, batch


def test_gradcheck_every_loss_float64():
    out, b = _pair_batch()
    c, r, n = out.cur, out.ref, out.neg
    gc = torch.autograd.gradcheck
    # L_Cq and L_Rq take the nearer of q_rel and -q_rel: both branches occur in this batch (dot of either sign)
    q_rel_c = relative_pose(c.x, qnormalize(c.q), r.x, qnormalize(r.q))[1]
    for pred in (q_rel_c, qnormalize(out.q_rel)):
        dots = (pred * b["q_rel"]).sum(-1)
        assert (dots > 0.05).any() and (dots < -0.05).any()
    assert gc(lambda xp, qp: torch.stack(L.global_loss(xp, qp, b["x"], b["q"])), (c.x, c.q))
    assert gc(lambda a, bq, cx, dq: torch.stack(L.relative_pose_loss(a, bq, cx, dq, b["x_rel"], b["q_rel"])),
              (c.x, c.q, r.x, r.q))
    assert gc(lambda xp, qp: torch.stack(L.relative_regression_loss(xp, qp, b["x_rel"], b["q_rel"])),
              (out.x_rel, out.q_rel))
    assert gc(lambda f, fr: L.metric_distance_loss(f, fr, b["x"], b["q"], b["x_ref"], b["q_ref"]), (c.feat, r.feat))
    assert gc(lambda f, fr: L.contrastive_loss(f, fr, margin=5.0), (c.feat, r.feat))
    assert gc(lambda f, fp, fn: L.triplet_loss(f, fp, fn, margin=5.0), (c.feat, r.feat, n.feat))
    w = L.LearnedWeighting().double()
    assert gc(lambda a, bb: w(a, bb), (torch.tensor(1.3, dtype=torch.float64, requires_grad=True),
                                       torch.tensor(0.2, dtype=torch.float64, requires_grad=True)))


@pytest.mark.parametrize("metric", L.METRICS)
def test_zero_quaternion_gives_finite_losses_and_gradients(metric):
    out, b = _pair_batch(dtype=torch.float32, zero_q=True)
    loss = L.RGSiamLoss("G+C+R+M", metric=metric, margin=10.0)
    total, parts = loss(out, b)
    assert torch.isfinite(total) and all(math.isfinite(v) for v in parts.values())
    total.backward()
    for t in (out.cur.q, out.ref.q, out.q_rel, out.cur.x, out.cur.feat):
        assert torch.isfinite(t.grad).all()
    # and an exactly right prediction (distance 0) has a finite gradient too
    x = b["x"].clone().requires_grad_()
    L.global_loss(x, b["q"], b["x"], b["q"])[0].backward()
    assert torch.isfinite(x.grad).all()


EXPECTED = {
    "G": {"L_Gx", "L_Gq"},
    "G+C": {"L_Gx", "L_Gq", "L_Cx", "L_Cq"},
    "G+C+R": {"L_Gx", "L_Gq", "L_Cx", "L_Cq", "L_Rx", "L_Rq"},
    "G+M": {"L_Gx", "L_Gq", "L_metric"},
    "G+R": {"L_Gx", "L_Gq", "L_Rx", "L_Rq"},
    "G+C+R+M": {"L_Gx", "L_Gq", "L_Cx", "L_Cq", "L_Rx", "L_Rq", "L_metric"},
}


@pytest.mark.parametrize("terms", list(EXPECTED))
def test_terms_include_exactly_their_components(terms):
    out, b = _pair_batch()
    loss = L.RGSiamLoss(terms).double()
    total, parts = loss(out, b)
    parts = {k: float(v) for k, v in parts.items()}
    comps = {k for k in parts if k.startswith("L_") and k not in ("L_x", "L_q")}
    assert comps == EXPECTED[terms]
    # eq. final_loss recomputed from the parts
    Lx = sum(parts[k] for k in comps if k.endswith("x"))
    Lq = sum(parts[k] for k in comps if k.endswith("q"))
    expected = Lx * math.exp(0) + 0 + Lq * math.exp(3) - 3 + parts.get("L_metric", 0.0)
    assert parts["total"] == pytest.approx(expected, rel=1e-9)
    assert parts["L_x"] == pytest.approx(Lx) and parts["L_q"] == pytest.approx(Lq)
    # a term that is absent has no gradient path: e.g. without R, the RPRU outputs get no gradient
    total.backward()
    assert (out.x_rel.grad is not None) == ("R" in terms)
    assert (out.cur.feat.grad is not None) == ("M" in terms)
    assert (out.ref.x.grad is not None) == bool({"G", "C"} & set(terms.split("+")))


def test_global_term_uses_both_streams():
    out, b = _pair_batch()
    _, parts = L.RGSiamLoss("G").double()(out, b)
    gx_cur = L.global_loss(out.cur.x, out.cur.q, b["x"], b["q"])[0]
    gx_ref = L.global_loss(out.ref.x, out.ref.q, b["x_ref"], b["q_ref"])[0]
    assert parts["L_Gx"] == pytest.approx(((gx_cur + gx_ref) / 2).item())
    # single stream for G only
    _, single = L.RGSiamLoss("G").double()(out.cur, b)
    assert single["L_Gx"] == pytest.approx(gx_cur.item())


def test_metric_choice_and_needs_negative():
    out, b = _pair_batch()
    md = L.RGSiamLoss("G+M", metric="md").double()(out, b)[1]["L_metric"]
    si = L.RGSiamLoss("G+M", metric="siamese", margin=100.0).double()(out, b)[1]["L_metric"]
    tr = L.RGSiamLoss("G+M", metric="triplet", margin=1.0).double()(out, b)[1]["L_metric"]
    assert md == pytest.approx(L.metric_distance_loss(out.cur.feat, out.ref.feat, b["x"], b["q"], b["x_ref"], b["q_ref"]).item())
    at3 = L.RGSiamLoss("G+M", metric="md", alpha=3.0).double()(out, b)[1]["L_metric"]  # its alpha reaches MDLoss
    assert at3 == pytest.approx(L.metric_distance_loss(out.cur.feat, out.ref.feat, b["x"], b["q"], b["x_ref"],
                                                       b["q_ref"], alpha=3.0).item())
    assert abs(float(at3) - float(md)) > 1e-3
    assert si == pytest.approx(L.contrastive_loss(out.cur.feat, out.ref.feat, 100.0).item())
    assert tr == pytest.approx(L.triplet_loss(out.cur.feat, out.ref.feat, out.neg.feat, 1.0).item())
    assert L.RGSiamLoss("G+M", metric="triplet").needs_negative
    assert not L.RGSiamLoss("G+C+R", metric="triplet").needs_negative
    with pytest.raises(ValueError, match="img_neg"):
        L.RGSiamLoss("G+M", metric="triplet")(out._replace(neg=None), b)
    with pytest.raises(ValueError, match="pair"):
        L.RGSiamLoss("G+C")(out.cur, b)


def test_learned_weights_are_trained_by_their_gradient():
    """s_x and s_q are the loss's only parameters, and backward gives them d/ds_x (L_x exp(-s_x) + s_x) =
    1 - L_x exp(-s_x) (likewise s_q): an optimiser that steps the loss's parameters learns the weighting."""
    out, b = _pair_batch()
    loss = L.RGSiamLoss("G+C+R", s_x=0.5, s_q=-2.0).double()
    assert {n for n, _ in loss.named_parameters()} == {"weighting.s_x", "weighting.s_q"}
    total, parts = loss(out, b)
    total.backward()
    w = loss.weighting
    assert w.s_x.grad.item() == pytest.approx(1 - float(parts["L_x"]) * math.exp(-0.5), rel=1e-9)
    assert w.s_q.grad.item() == pytest.approx(1 - float(parts["L_q"]) * math.exp(2.0), rel=1e-9)
    torch.optim.SGD(loss.parameters(), lr=0.1).step()
    assert w.s_q.item() == pytest.approx(-2.0 - 0.1 * (1 - float(parts["L_q"]) * math.exp(2.0)), rel=1e-9)


@pytest.mark.parametrize("bad", ["", "G+X", "G+G", "M", "g+c+r+m+q", None])
def test_bad_terms(bad):
    with pytest.raises(ValueError):
        L.RGSiamLoss(bad)


def test_bad_metric_and_shapes():
    with pytest.raises(ValueError, match="metric"):
        L.RGSiamLoss(metric="cosine")
    for kw in (dict(alpha=-1.0), dict(margin=-1e-3)):
        with pytest.raises(ValueError, match="alpha and margin must be >= 0"):
            L.RGSiamLoss(**kw)
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        L.global_loss(torch.zeros(2, 3), torch.zeros(2, 3), torch.zeros(2, 3), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="same shape"):
        L.global_loss(torch.zeros(2, 3), torch.zeros(2, 4), torch.zeros(3, 3), torch.zeros(3, 4))
    with pytest.raises(ValueError, match=r"\(B, D\)"):
        L.metric_distance_loss(torch.zeros(4), torch.zeros(4), torch.zeros(1, 3), torch.zeros(1, 4),
                               torch.zeros(1, 3), torch.zeros(1, 4))
    with pytest.raises(ValueError, match="batch"):
        L.metric_distance_loss(torch.zeros(2, 4), torch.zeros(2, 4), torch.zeros(3, 3), torch.zeros(3, 4),
                               torch.zeros(3, 3), torch.zeros(3, 4))
    with pytest.raises(ValueError, match="x and x_ref must have the same shape"):  # no silent broadcasting
        L.metric_distance_loss(torch.zeros(2, 4), torch.zeros(2, 4), torch.zeros(2, 3), torch.zeros(2, 4),
                               torch.zeros(1, 3), torch.zeros(1, 4))
    with pytest.raises(ValueError, match="q_ref"):
        L.metric_distance_loss(torch.zeros(2, 4), torch.zeros(2, 4), torch.zeros(2, 3), torch.zeros(2, 4),
                               torch.zeros(2, 3), torch.zeros(1, 4))


def test_metric_distance_loss_rejects_poses_that_are_not_2d():
    # (B, 1, 3) / (B, 1, 4) poses used to pass: the margin became (B, 1) and the hinge (B, B), a different loss
    B = 3
    f, f_ref = torch.randn(B, 5), torch.randn(B, 5)
    x, x_ref = torch.randn(B, 3), torch.randn(B, 3)
    q = qhemisphere(qnormalize(torch.randn(B, 4)))
    q_ref = qhemisphere(qnormalize(torch.randn(B, 4)))
    good = (x, q, x_ref, q_ref)
    for k, name in ((0, "x"), (2, "x_ref")):  # a (B, 1, 3) position with its (B, 1, 4) quaternion
        with pytest.raises(ValueError, match=rf"{name} must have shape \(B, 3\)"):
            L.metric_distance_loss(f, f_ref, *(t[:, None] if j in (k, k + 1) else t for j, t in enumerate(good)))
    with pytest.raises(ValueError, match=r"must have shape \(B, 3\)"):
        L.metric_distance_loss(f, f_ref, *(t[:, None] for t in good))
    # the 2-D call is the per-pair sum of the equation, pair by pair
    per = [L.metric_distance_loss(f[i:i + 1], f_ref[i:i + 1], x[i:i + 1], q[i:i + 1], x_ref[i:i + 1], q_ref[i:i + 1])
           for i in range(B)]
    assert L.metric_distance_loss(f, f_ref, *good).item() == pytest.approx(sum(p.item() for p in per) / B, rel=1e-6)


def test_relative_pose_loss_checks_the_two_predicted_poses_against_each_other():
    x, q = torch.randn(4, 3), torch.randn(4, 4)
    x_rel, q_rel = torch.randn(4, 3), qhemisphere(qnormalize(torch.randn(4, 4)))
    with pytest.raises(ValueError, match="x_pred and x_ref_pred must have the same shape"):
        L.relative_pose_loss(x, q, x[:1], q[:1], x_rel, q_rel)  # one reference would broadcast over the batch
    with pytest.raises(ValueError, match="x_pred and x_ref_pred"):
        L.relative_pose_loss(x[:1], q[:1], x, q, x_rel[:1], q_rel[:1])
