"""Tests of the exercise checks of notebooks 06-10 (rgsiam.exercises): each accepts the right answer (the module's
own function for implement tasks), rejects the plausible wrong ones with the hint aimed at that mistake, prints
one line and never raises."""

import math
import re
import sys
from pathlib import Path

import pytest
import torch
from exercise_line import check_line as _line

from rgsiam import exercises as X
from rgsiam import geometry as G
from rgsiam import gist as GI
from rgsiam import losses as L

sys.path.insert(0, str(Path(__file__).parent))
from test_exercises import assert_hint_hides  # noqa: E402  (the hint guard of notebooks 01-05's tests)

LATE = ("06", "07", "08", "09", "10")



def _wrong(capsys, exercise_id, answer, *words):
    ok, line = _line(capsys, exercise_id, answer)
    assert not ok and line not in ("correct", "not answered yet"), line
    for w in words:
        assert w in line, (w, line)
    assert_hint_hides(line, RIGHT[exercise_id])
    return line


# ----------------------------------------------------------------------------------------------------------
# Right answers (the module's own functions for the implement tasks)
# ----------------------------------------------------------------------------------------------------------


def block_energy(resp, blocks=4):
    P = GI._block_weights(resp.shape[-1], blocks).to(resp.dtype)
    return (P @ resp @ P.T).transpose(-1, -2).reshape(-1)


def comprehensive_loss(L_x, L_q, L_md, s_x, s_q):
    return L_x * torch.exp(-s_x) + s_x + L_q * torch.exp(-s_q) + s_q + L_md


RIGHT = {
    "06.1": 4096, "06.2": "backbone", "06.3": L.relative_regression_loss, "06.4": "a",
    "07.1": L.metric_distance_loss, "07.2": L.triplet_loss, "07.3": (2.0, 1.0),
    "07.4": 0.1 + 10 * 2 * math.sin(math.radians(60) / 4),
    "08.1": math.exp(2.0) / math.exp(-0.5), "08.2": 4e-3 * (1 + math.cos(0.9 * math.pi)) / 2, "08.3": comprehensive_loss, "08.4": "centre crop",
    "09.1": 30, "09.2": 0.198 / 0.230, "09.3": "Stairs", "09.4": {"G+C+R", "Next"},
    "10.1": 72, "10.2": "ShopFacade", "10.3": "b", "10.4": block_energy,
}


def test_every_late_exercise_has_a_right_answer_here_and_the_kinds_mix():
    late = {k for k in X.EXERCISES if k[:2] in LATE}
    assert late == set(RIGHT)
    for nb in LATE:
        ids = [k for k in late if k.startswith(nb)]
        assert 2 <= len(ids) <= 4, nb
    assert {X.EXERCISES[k].kind for k in late} == {"value", "choice", "implement"}
    assert sum(X.EXERCISES[k].kind == "implement" for k in late) >= 5


@pytest.mark.parametrize("eid", sorted(RIGHT))
def test_right_answer_is_correct(capsys, eid):
    assert _line(capsys, eid, RIGHT[eid]) == (True, "correct")


@pytest.mark.parametrize("eid", sorted(RIGHT))
@pytest.mark.parametrize("bad", ["nonsense", 3.5, (1, 2, 3), lambda *a: "x", {"k": 1}])
def test_malformed_answers_give_one_line_and_never_raise(capsys, eid, bad):
    ok, line = _line(capsys, eid, bad)
    assert not ok and line not in ("correct", "not answered yet")


def test_choice_answers_ignore_case_and_spaces(capsys):
    assert _line(capsys, "06.2", " BackBone ")[0]
    assert _line(capsys, "08.4", "center crop")[0]
    assert _line(capsys, "10.2", "shop facade")[0]
    assert _line(capsys, "10.2", "Cambridge")[0] is False
    assert _line(capsys, "09.3", " STAIRS ")[0]


# ----------------------------------------------------------------------------------------------------------
# 06: RelRLoss
# ----------------------------------------------------------------------------------------------------------


def test_06_value_and_choices_hint_the_likely_mistakes(capsys):
    _wrong(capsys, "06.1", 2048, "one image's feature")
    _wrong(capsys, "06.1", 1024, "hidden")
    _wrong(capsys, "06.2", "backbone+gpru", "GPRU")
    _wrong(capsys, "06.2", "backbone+rpru", "RPRU")
    _wrong(capsys, "06.2", "gpru+rpru", "GPRU")
    _wrong(capsys, "06.4", "b", "x_rel = x - x_ref")
    _wrong(capsys, "06.4", "c", "position part is right")
    _wrong(capsys, "06.4", "d", "x_rel = x - x_ref")


def _rr_unnormalised(xp, qp, x, q):
    return (x - xp).norm(dim=1).mean(), (q - qp).norm(dim=1).mean()


def _rr_sum(xp, qp, x, q):
    return (x - xp).norm(dim=1).sum(), (q - G.qnormalize(qp)).norm(dim=1).sum()


def _rr_squared(xp, qp, x, q):
    return (x - xp).pow(2).sum(1).mean(), (q - G.qnormalize(qp)).pow(2).sum(1).mean()


def _rr_swapped(xp, qp, x, q):
    lx, lq = L.relative_regression_loss(xp, qp, x, q)
    return lq, lx


def _rr_zeros(xp, qp, x, q):
    return xp.sum() * 0, qp.sum() * 0


def _rr_sqrt(xp, qp, x, q):  # right values, but NaN gradient where the prediction is exact
    u = G.qnormalize(qp)
    dq = torch.minimum(((q - u) ** 2).sum(1).sqrt(), ((q + u) ** 2).sum(1).sqrt())
    return ((x - xp) ** 2).sum(1).sqrt().mean(), dq.mean()


def _rr_literal(xp, qp, x, q):  # the letter of eq. direc_rel_ort_loss: not sign-invariant
    return (x - xp).norm(dim=1).mean(), (q - G.qnormalize(qp)).norm(dim=1).mean()


def _rr_hemisphere(xp, qp, x, q):  # the prediction flipped onto w >= 0: not sign-invariant across w = 0
    return (x - xp).norm(dim=1).mean(), (q - G.qhemisphere(G.qnormalize(qp))).norm(dim=1).mean()


def _rr_frobenius(xp, qp, x, q):  # one norm over the whole batch
    return (x - xp).norm(), L.relative_regression_loss(xp, qp, x, q)[1]


def _rr_half_detached(xp, qp, x, q):  # right values, no gradient to q_pred
    return L.relative_regression_loss(xp, qp.detach(), x, q)


def _rr_numpy(xp, qp, x, q):  # right values through numpy: no gradient
    lx, lq = L.relative_regression_loss(xp.detach(), qp.detach(), x, q)
    return torch.tensor(lx.item(), dtype=torch.float64), torch.tensor(lq.item(), dtype=torch.float64)


@pytest.mark.parametrize("fn, words", [
    (_rr_unnormalised, ["normalise"]), (_rr_sum, ["summed"]), (_rr_squared, ["square"]),
    (_rr_swapped, ["swapped"]), (_rr_zeros, ["0"]), (_rr_sqrt, ["sqrt"]), (_rr_numpy, ["gradient"]),
    (_rr_literal, ["-q_rel"]), (_rr_hemisphere, ["flipping", "-q_rel"]),
    (_rr_frobenius, ["per pair"]), (_rr_half_detached, ["gradient is not"]),
])
def test_06_3_rejects_wrong_relative_regression_losses(capsys, fn, words):
    _wrong(capsys, "06.3", fn, *words)


# ----------------------------------------------------------------------------------------------------------
# 07: MDLoss, triplet, margins
# ----------------------------------------------------------------------------------------------------------


def _parts(f, f_ref, x, q, x_ref, q_ref, alpha):
    d = torch.linalg.vector_norm(f - f_ref, dim=1)
    return d, torch.linalg.vector_norm(x - x_ref, dim=1), G.quat_distance(q, q_ref), f.shape[0]


def _md_mean(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    d, dx, dq, n = _parts(f, f_ref, x, q, x_ref, q_ref, alpha)
    return torch.clamp(dx + alpha * dq - d, min=0).pow(2).mean()


def _md_no_square(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    d, dx, dq, n = _parts(f, f_ref, x, q, x_ref, q_ref, alpha)
    return torch.clamp(dx + alpha * dq - d, min=0).sum() / (2 * n)


def _md_no_hinge(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    d, dx, dq, n = _parts(f, f_ref, x, q, x_ref, q_ref, alpha)
    return (dx + alpha * dq - d).pow(2).sum() / (2 * n)


def _md_wrong_sign(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    d, dx, dq, n = _parts(f, f_ref, x, q, x_ref, q_ref, alpha)
    return torch.clamp(d - dx - alpha * dq, min=0).pow(2).sum() / (2 * n)


def _md_literal_dq(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    d, dx, _, n = _parts(f, f_ref, x, q, x_ref, q_ref, alpha)
    return torch.clamp(dx + alpha * (q - q_ref).norm(dim=1) - d, min=0).pow(2).sum() / (2 * n)


def _md_zeros(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    return f.sum() * 0


def _md_fixed_alpha(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    return L.metric_distance_loss(f, f_ref, x, q, x_ref, q_ref, alpha=10.0)


def _md_sqrt(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):  # right values, NaN gradient at identical features
    d = ((f - f_ref) ** 2).sum(1).sqrt()
    m = (x - x_ref).norm(dim=1) + alpha * G.quat_distance(q, q_ref)
    return torch.clamp(m - d, min=0).pow(2).sum() / (2 * f.shape[0])


def _md_no_default(f, f_ref, x, q, x_ref, q_ref, alpha):
    return L.metric_distance_loss(f, f_ref, x, q, x_ref, q_ref, alpha)


def _md_hemisphere_dq(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    d_q = (G.qhemisphere(q) - G.qhemisphere(q_ref)).norm(dim=1)  # not sign-invariant near w = 0
    m = (x - x_ref).norm(dim=1) + alpha * d_q
    return torch.clamp(m - (f - f_ref).norm(dim=1), min=0).pow(2).sum() / (2 * f.shape[0])


def _md_other_default(f, f_ref, x, q, x_ref, q_ref, alpha=1.0):
    return L.metric_distance_loss(f, f_ref, x, q, x_ref, q_ref, alpha)


def _md_per_pair(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):  # the hinges, not their sum / 2N
    d, dx, dq, n = _parts(f, f_ref, x, q, x_ref, q_ref, alpha)
    return torch.clamp(dx + alpha * dq - d, min=0).pow(2) / 2


def _md_half_detached(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):  # right values, no gradient to f_ref
    return L.metric_distance_loss(f, f_ref.detach(), x, q, x_ref, q_ref, alpha)


def _md_detached(f, f_ref, x, q, x_ref, q_ref, alpha=10.0):
    return L.metric_distance_loss(f.detach(), f_ref.detach(), x, q, x_ref, q_ref, alpha).detach()


@pytest.mark.parametrize("fn, words", [
    (_md_mean, ["2N", "mean"]), (_md_no_square, ["square"]), (_md_no_hinge, ["clamp"]),
    (_md_wrong_sign, ["wrong sign"]), (_md_literal_dq, ["-q", "quat_distance"]), (_md_zeros, ["0"]),
    (_md_fixed_alpha, ["alpha"]), (_md_sqrt, ["sqrt"]), (_md_no_default, ["default"]), (_md_detached, ["gradient"]),
    (_md_hemisphere_dq, ["hemisphere", "min("]), (_md_other_default, ["default alpha must be 10.0"]),
    (_md_per_pair, ["must return a scalar"]), (_md_half_detached, ["gradient is not"]),
])
def test_07_1_rejects_wrong_metric_distance_losses(capsys, fn, words):
    _wrong(capsys, "07.1", fn, *words)


def test_07_1_inputs_hold_the_edge_cases():
    from rgsiam.exercises.nb_07_metric_distance_loss import _late_md_batch

    f, f_ref, x, q, x_ref, q_ref = _late_md_batch(0)
    d = (f - f_ref).norm(dim=1)
    m = (x - x_ref).norm(dim=1) + 10 * G.quat_distance(q, q_ref)
    assert d[1] == 0 and G.quat_distance(q[0], q_ref[0]) < 1e-12           # identical features, antipodal q
    assert (q[2] - q_ref[2]).norm() > 1.9 and G.quat_distance(q[2], q_ref[2]) < 0.1  # literal d_q near 2
    assert q[3, 0] * q_ref[3, 0] < 0 and G.quat_distance(q[3], q_ref[3]) < 0.11      # close, across w = 0:
    assert (G.qhemisphere(q[3]) - G.qhemisphere(q_ref[3])).norm() > 1.9               # the hemisphere puts them ~2 apart
    assert d[3] < m[3]                                                                # and the hinge acts on it
    assert (d < m).any() and (d > m).any()                                    # hinge on and off


def _tr_unsquared(a, p, n, margin=1e-3):
    return torch.clamp((a - p).norm(dim=1) - (a - n).norm(dim=1) + margin, min=0).sum()


def _tr_mean(a, p, n, margin=1e-3):
    return torch.clamp((a - p).pow(2).sum(1) - (a - n).pow(2).sum(1) + margin, min=0).mean()


def _tr_no_hinge(a, p, n, margin=1e-3):
    return ((a - p).pow(2).sum(1) - (a - n).pow(2).sum(1) + margin).sum()


def _tr_wrong_sign(a, p, n, margin=1e-3):
    return torch.clamp((a - n).pow(2).sum(1) - (a - p).pow(2).sum(1) + margin, min=0).sum()


def _tr_fixed_margin(a, p, n, margin=1e-3):
    return L.triplet_loss(a, p, n, margin=1e-3)


def _tr_zeros(a, p, n, margin=1e-3):
    return a.sum() * 0


def _tr_no_default(a, p, n, margin):
    return L.triplet_loss(a, p, n, margin=margin)


def _tr_other_default(a, p, n, margin=1.0):
    return L.triplet_loss(a, p, n, margin=margin)


def _tr_half_detached(a, p, n, margin=1e-3):  # right values, no gradient to f_n
    return L.triplet_loss(a, p, n.detach(), margin=margin)


@pytest.mark.parametrize("fn, words", [
    (_tr_unsquared, ["squared"]), (_tr_mean, ["sums"]), (_tr_no_hinge, ["hinge"]), (_tr_wrong_sign, ["wrong sign"]),
    (_tr_fixed_margin, ["margin"]), (_tr_zeros, ["0"]), (_tr_no_default, ["default value"]),
    (_tr_other_default, ["default margin must be 1e-3"]), (_tr_half_detached, ["gradient is not"]),
])
def test_07_2_rejects_wrong_triplet_losses(capsys, fn, words):
    _wrong(capsys, "07.2", fn, *words)


def test_07_values_hint_the_likely_mistakes(capsys):
    _wrong(capsys, "07.3", (2.0, 2.0), "2N")
    _wrong(capsys, "07.3", (1.0, 1.0), "plain sum")
    _wrong(capsys, "07.3", 2.0, "pair")
    th = math.radians(60)
    _wrong(capsys, "07.4", 0.1 + 10 * th, "not the angle")
    _wrong(capsys, "07.4", 0.1 + 10 * th / 2, "not the half angle")  # close to the right 5.276, but not it
    _wrong(capsys, "07.4", 0.1 + 20 * math.sin(th / 2), "*half*")
    _wrong(capsys, "07.4", 20 * math.sin(th / 4), "d_x")
    _wrong(capsys, "07.4", 0.1 + 10 * 60.0, "not the angle")  # the angle in degrees
    _wrong(capsys, "07.4", 5.3, "within 2 %", "three significant digits")  # the right 5.276 rounded too early
    assert _line(capsys, "07.4", 5.28) == (True, "correct")


# ----------------------------------------------------------------------------------------------------------
# 08: the comprehensive loss
# ----------------------------------------------------------------------------------------------------------


def test_08_values_and_choice_hint_the_likely_mistakes(capsys):
    _wrong(capsys, "08.1", math.exp(-2.5), "inverse")
    _wrong(capsys, "08.1", 2.5, "exponential")
    _wrong(capsys, "08.1", math.exp(2), "exp(-s_x)")
    _wrong(capsys, "08.1", math.exp(1.5), "product")
    lr0, t = 4e-3, 0.9
    right = lr0 * (1 + math.cos(math.pi * t)) / 2
    _wrong(capsys, "08.2", right / lr0, "factor", "multiply")
    _wrong(capsys, "08.2", 0.0245, "factor", "multiply")  # wrong answers rounded to three digits are told apart
    _wrong(capsys, "08.2", 0.000196, "halve")
    _wrong(capsys, "08.2", lr0 * (1 - t), "linear")
    _wrong(capsys, "08.2", lr0 * math.cos(math.pi * t / 2), "quarter")
    _wrong(capsys, "08.2", 2 * right, "halve")
    _wrong(capsys, "08.2", lr0 * (1 + math.cos(math.pi * (1 - t))) / 2, "10 %")
    _wrong(capsys, "08.2", lr0 * (1 + math.cos(math.radians(math.pi * t))) / 2, "start lr", "radians")
    _wrong(capsys, "08.2", lr0, "start lr", "decayed")
    line = _wrong(capsys, "08.2", 1e-4, "(1 + cos(pi k / T)) / 2")
    assert "9.79" not in line and "9.8e" not in line, line  # the method, not the answer
    assert _line(capsys, "08.2", 9.79e-5) == (True, "correct")  # three significant digits
    assert _line(capsys, "08.2", 9.7e-5)[0] is False
    _wrong(capsys, "08.2", 9.7e-5, "within 2 %")
    assert _line(capsys, "08.1", 12.2) == (True, "correct")  # e^2.5 = 12.18 to three significant digits
    _wrong(capsys, "08.1", 12.0, "within 2 %")
    _wrong(capsys, "08.4", "random crop", "augmentation")


def _cl_no_reg(L_x, L_q, L_md, s_x, s_q):
    return L_x * torch.exp(-s_x) + L_q * torch.exp(-s_q) + L_md


def _cl_plus_exp(L_x, L_q, L_md, s_x, s_q):
    return L_x * torch.exp(s_x) + s_x + L_q * torch.exp(s_q) + s_q + L_md


def _cl_no_md(L_x, L_q, L_md, s_x, s_q):
    return L_x * torch.exp(-s_x) + s_x + L_q * torch.exp(-s_q) + s_q + 0 * L_md


def _cl_weighted_md(L_x, L_q, L_md, s_x, s_q):
    return L_x * torch.exp(-s_x) + s_x + (L_q + L_md) * torch.exp(-s_q) + s_q


def _cl_off(L_x, L_q, L_md, s_x, s_q):  # 0.01 off: not within the check's precision
    return comprehensive_loss(L_x, L_q, L_md, s_x, s_q) + 0.01


def _cl_float(L_x, L_q, L_md, s_x, s_q):
    return torch.tensor(comprehensive_loss(L_x, L_q, L_md, s_x, s_q).detach().item(), dtype=torch.float64)


@pytest.mark.parametrize("fn, words", [
    (_cl_no_reg, ["regularisers"]), (_cl_plus_exp, ["exp(-s)"]), (_cl_no_md, ["MDLoss"]),
    (_cl_weighted_md, ["unweighted"]), (_cl_float, ["gradient"]), (_cl_off, ["L = L_x exp(-s_x)"]),
])
def test_08_3_rejects_wrong_comprehensive_losses(capsys, fn, words):
    _wrong(capsys, "08.3", fn, *words)


# ----------------------------------------------------------------------------------------------------------
# 09 and 10
# ----------------------------------------------------------------------------------------------------------


def test_09_hints(capsys):
    _wrong(capsys, "09.1", 42, "trained once")
    _wrong(capsys, "09.1", 5, "scenes and seeds")
    _wrong(capsys, "09.1", 10, "scenes and seeds")  # the seeds left out
    _wrong(capsys, "09.1", 15, "scenes and seeds")  # the scenes left out
    _wrong(capsys, "09.2", 0.230 / 0.198, "other way round")
    _wrong(capsys, "09.2", 9.89 / 10.34, "orientation")
    _wrong(capsys, "09.2", 0.177 / 0.230, "Ours / G")
    _wrong(capsys, "09.3", "Heads", "Random - Next")
    _wrong(capsys, "09.3", "StMarysChurch", "subtract")
    _wrong(capsys, "09.3", "Atlantis", "scene name")
    _wrong(capsys, "09.4", {"Next"}, "Run keys")
    _wrong(capsys, "09.4", {"G+C+R", "Next", "Random"}, "Random pairs")
    _wrong(capsys, "09.4", {"G+C+R+M"}, "not a column")
    ok, line = _line(capsys, "09.4", "Next")  # not a set: the example it shows is a column that is not reused
    example = re.search(r"e\.g\. \{'(.+)'\}", line).group(1)
    assert not ok and example not in RIGHT["09.4"], line


def test_10_hints(capsys):
    _wrong(capsys, "10.1", 18, "number of filters")
    _wrong(capsys, "10.1", 36, "4 blocks")
    _wrong(capsys, "10.2", "StMarysChurch", "ratio", "largest Next distance")
    _wrong(capsys, "10.2", "Chess", "7-Scenes scene")
    _wrong(capsys, "10.2", "KingsCollege", "Next / Random")
    _wrong(capsys, "10.2", "7-Scenes", "Cambridge scene name")
    _wrong(capsys, "10.3", "a", "min-max stretch", "straight line")
    _wrong(capsys, "10.3", "c", "moves no edge")
    _wrong(capsys, "10.3", 0.05, "one letter")


def test_10_3_gist_undoes_a_gain_and_an_offset_but_not_a_gamma_change():
    """The reason behind 10.3's 'b', on images other than the check's: step 1's min-max stretch makes GIST blind to
    I -> a I + b (a > 0), not to I ** 0.8, which changes the descriptor a little (between 0.01 and 0.2), less than
    another scene does."""
    g = torch.Generator().manual_seed(3)
    imgs = torch.nn.functional.avg_pool2d(torch.rand(4, 3, 48, 48, generator=g), 5, stride=1, padding=2)
    imgs = (imgs - imgs.amin((1, 2, 3), keepdim=True)) / (imgs.amax((1, 2, 3), keepdim=True) - imgs.amin(
        (1, 2, 3), keepdim=True))  # each spans [0, 1]
    d_line = GI.gist_distance(imgs, 0.6 * imgs + 0.3, size=32, boundary=8)
    d_gamma = GI.gist_distance(imgs, imgs ** 0.8, size=32, boundary=8)
    d_other = GI.gist_distance(imgs, imgs.roll(1, 0), size=32, boundary=8)
    assert (d_line < 1e-4).all()
    assert ((0.01 < d_gamma) & (d_gamma < 0.2) & (d_gamma < d_other)).all(), (d_gamma, d_other)


def _be_row_major(resp, blocks=4):
    P = GI._block_weights(resp.shape[-1], blocks).to(resp.dtype)
    return (P @ resp @ P.T).reshape(-1)


def _be_naive_edges(resp, blocks=4):  # equal blocks of S // blocks pixels: wrong when S is not divisible
    S = resp.shape[-1]
    k = S // blocks
    out = [resp[:, a * k:(a + 1) * k, b * k:(b + 1) * k].mean(dim=(1, 2)) for b in range(blocks) for a in range(blocks)]
    return torch.stack(out, dim=1).reshape(-1)


def _be_filter_minor(resp, blocks=4):
    return block_energy(resp, blocks).reshape(resp.shape[0], -1).T.reshape(-1)


def _be_zeros(resp, blocks=4):
    return torch.zeros(resp.shape[0] * blocks * blocks, dtype=resp.dtype)


@pytest.mark.parametrize("fn, words", [
    (_be_row_major, ["column by column"]), (_be_naive_edges, ["linspace"]), (_be_filter_minor, ["wrong order"]),
    (_be_zeros, ["mean"]), (lambda resp, blocks=4: resp.mean(), ["1-d tensor"]),
])
def test_10_4_rejects_wrong_block_energies(capsys, fn, words):
    _wrong(capsys, "10.4", fn, *words)


# ----------------------------------------------------------------------------------------------------------
# The teacher's page (notebooks/README.md)
# ----------------------------------------------------------------------------------------------------------

README = (__import__("pathlib").Path(__file__).resolve().parents[1] / "notebooks" / "README.md").read_text()
# the paper, in the shared folder beside the checkout (there for developers and CI; a plain clone lacks it)
PAPER = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "paper" / "000_f506f80eb3f51b2f.txt"
# its equation labels, vendored (tests/data/paper_equation_labels.txt says how it was generated)
PAPER_LABELS = __import__("pathlib").Path(__file__).resolve().parent / "data" / "paper_equation_labels.txt"


def test_teacher_readme_lists_every_exercise_in_the_table_and_the_syllabus():
    table = {line.split("|")[1].strip() for line in README.splitlines() if line.startswith("| ") and "|" in line[2:]}
    syllabus = README[README.index("## Syllabus"):README.index("### Every exercise")]
    for eid in X.EXERCISES:
        assert eid in table, f"{eid} missing from the exercise table"
        assert eid in syllabus, f"{eid} missing from the syllabus (in class / homework)"


def test_teacher_readme_indexes_every_equation_label():
    import re

    labels = ["loss:global_overall", "global_pos_loss", "global_ort_loss", "loss:beta", "final_Globalloss",
              "e:rel_pos", "e:rel_ort", "loss:relativeConstancy", "loss:relativeConstancy_pos",
              "loss:relativeConstancy_ort", "loss:relative regression loss", "direc_rel_pos_loss",
              "direc_rel_ort_loss", "e:metric_distance_loss", "init_overall_loss", "loss:trains", "loss_pos",
              "loss_ort", "final_loss", "siamese", "triplet"]
    vendored = [line for line in PAPER_LABELS.read_text().splitlines() if line and not line.startswith("#")]
    assert vendored == labels  # the paper's equation labels, in its order
    if PAPER.is_file():  # and the LaTeX itself, when the shared folder is there
        text = PAPER.read_text()
        eq = re.findall(r"\\begin\{equation\}\\label\{([^}]*)\}", text)
        assert eq == vendored
    index = README[README.index("## Equation index"):README.index("## Reading the paper critically")]
    for label in labels:
        assert f"| `{label}` |" in index, label


def test_claims_in_the_critical_reading_hold_in_the_paper_tables():
    from rgsiam.evaluate import PAPER_INCONSISTENCIES, PAPER_RESULTS

    rises = 0
    for fam in ("7Scene", "Cam"):
        t = PAPER_RESULTS[f"tab:loss analysis:{fam}"]
        cols = ["G", "G+C", "G+C+R", "Ours"]
        for sc in t["G"]:
            for k in (0, 1):
                v = [t[c][sc][k] for c in cols]
                rises += any(b > a for a, b in zip(v, v[1:]))
    assert rises == 12 and "Twelve scene-and-measure pairs" in README
    t = PAPER_RESULTS["tab:loss analysis:7Scene"]
    assert t["G"]["Pumpkin"][0] == 0.215 and t["G+C"]["Pumpkin"][0] == 0.226
    assert t["G"]["Redkitchen"][1] < t["Ours"]["Redkitchen"][1]
    r = PAPER_RESULTS["tab:rel_loss analysis:Cam"]
    assert r["G+M"]["Average"][1] > max(r["G+C"]["Average"][1], r["G+R"]["Average"][1])
    assert PAPER_RESULTS["tab:rel_loss analysis:7Scene"]["G+R"]["Office"][0] > t["G"]["Office"][0]
    c = PAPER_RESULTS["tab:comparison_7Scenes"]
    assert c["Ours"]["Stairs"][0] == c["Vidloc"]["Stairs"][0]
    ref = PAPER_RESULTS["tab:refence performance:Cam"]
    assert ref["Random"]["Average"][0] > ref["G+C+R"]["Average"][0]
    for table, column, _ in PAPER_INCONSISTENCIES:
        assert f"`{table}`" in README and column in README


def test_checks_leave_the_global_random_state_alone(capsys):
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    for eid, answer in RIGHT.items():
        X.check(eid, answer)
    capsys.readouterr()
    assert torch.equal(torch.random.get_rng_state(), before)


def test_equation_index_cells_are_the_code_cells_of_the_sections_named():
    """Each "NN [i]" of the equation index is a code cell of notebook NN, and a "(k. title)" after it names the
    section the cell is in: cells move when a notebook grows, and the index has to follow them."""
    import json

    nbs = {p.name[:2]: json.loads(p.read_text()) for p in (Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9][0-9]_*.ipynb")}
    index = README[README.index("## Equation index"):README.index("## Reading the paper critically")]
    rows = [line for line in index.splitlines() if line.startswith("| `")]
    for row in rows:
        where, refs = row.rstrip(" |").rsplit("|", 1)[1], 0
        nb = None
        for m in re.finditer(r"(?:(\d\d) )?\[(\d+)\](?: \((\d+)\. ([^)]*)\))?", where):
            nb = m.group(1) or nb
            cells = nbs[nb]["cells"]
            i = int(m.group(2))
            assert i < len(cells) and cells[i]["cell_type"] == "code", (row, nb, i)
            if m.group(3):  # the section heading above the cell
                heads = [line for c in cells[:i] if c["cell_type"] == "markdown"
                         for line in "".join(c["source"]).splitlines() if line.startswith("## ")]
                assert heads and heads[-1].startswith(f"## {m.group(3)}. "), (row, heads[-1:])
                words = m.group(4).split()[:2]
                assert " ".join(words).lower() in heads[-1].lower(), (row, heads[-1])
            refs += 1
        assert refs, row  # every label is computed in some notebook cell
    assert len(rows) > 20  # the parse found the table
