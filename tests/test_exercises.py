"""Tests of rgsiam.exercises: the framework (blank answers, one printed line, no exception on malformed answers)
and the checks of notebooks 01-05, which accept the right answer and reject the plausible wrong ones with a hint
aimed at the mistake."""

import math
import re

import numpy as np
import pytest
import torch
from exercise_line import check_line as _line

from rgsiam import exercises as X
from rgsiam import geometry as G
from rgsiam import losses as L

# ----------------------------------------------------------------------------------------------------------
# Framework
# ----------------------------------------------------------------------------------------------------------



def _stub(a, b):
    ...


def _stub_raise(a, b):
    """Write me."""
    raise NotImplementedError


def _raises(*args):
    raise ZeroDivisionError("boom")


def test_registry_entries_are_well_formed():
    assert len([k for k in X.EXERCISES if k[:2] in {"01", "02", "03", "04", "05"}]) >= 15
    for eid, ex in X.EXERCISES.items():
        assert ex.kind in ("value", "choice", "implement"), eid
        assert ex.notebook[:2] == eid[:2] and "\n" not in ex.statement and ex.statement
    kinds = {X.EXERCISES[k].kind for k in X.EXERCISES if k[:2] <= "05"}
    assert kinds == {"value", "choice", "implement"}


def test_register_rejects_bad_kind_and_duplicates():
    with pytest.raises(ValueError, match="kind"):
        X.register("99.1", "99_x", "essay", "s")
    with pytest.raises(ValueError, match="already registered"):
        X.register("01.1", "01_x", "value", "s")(lambda a: None)


def test_a_not_implemented_error_with_a_message_is_reported_not_blank(capsys):
    """Only a bare ``raise NotImplementedError`` reads as "not answered yet"; one with a message comes from code
    the answer called and is shown like any other error."""
    def _unfinished():
        raise NotImplementedError("backward of my custom op")

    def calls_unfinished(a, b):
        return _unfinished()

    ok, line = _line(capsys, "01.4", calls_unfinished)
    assert not ok and line == "your answer raised NotImplementedError: backward of my custom op"


@pytest.mark.parametrize("eid", sorted(X.EXERCISES))
@pytest.mark.parametrize("blank", [None, ..., _stub, _stub_raise])
def test_blank_answers_print_not_answered_yet(capsys, eid, blank):
    assert _line(capsys, eid, blank) == (False, "not answered yet")


def test_stubs_without_source_are_blank(capsys):
    """Defined by exec (plain Python, no notebook source for inspect): a stub with a docstring, as every notebook
    cell has one, is still blank; a body that does something is not."""
    ns = {}
    exec('def stub(a, b):\n    """(N,) angles."""\n    ...\n\n'
         'def bare(a, b):\n    ...\n\n'
         'def works(a, b):\n    """doc"""\n    return a\n', ns)
    assert X.is_blank(ns["stub"]) and X.is_blank(ns["bare"]) and not X.is_blank(ns["works"])
    assert _line(capsys, "01.5", ns["stub"]) == (False, "not answered yet")


@pytest.mark.parametrize("eid", sorted(k for k in X.EXERCISES if k[:2] <= "05"))
@pytest.mark.parametrize("bad", ["forty-two", _raises, torch.zeros(7, 5), (1, 2, 3, 4, 5, 6), object(), True])
def test_malformed_answers_never_raise(capsys, eid, bad):
    ok, line = _line(capsys, eid, bad)
    assert not ok and line not in ("correct", "not answered yet")


def test_a_raising_function_is_named_in_the_hint(capsys):
    assert _line(capsys, "01.4", _raises) == (False, "your answer raised ZeroDivisionError: boom")


def test_unknown_exercise(capsys):
    ok, line = _line(capsys, "00.0", 1)
    assert not ok and "unknown exercise" in line


# ----------------------------------------------------------------------------------------------------------
# Value and choice exercises: the right answer, and the likely mistakes get their own hint
# ----------------------------------------------------------------------------------------------------------

RIGHT = {
    "01.1": math.degrees(2 * math.acos(math.cos(math.pi / 4) * math.cos(math.pi / 6))),  # orthogonal axes: w = c45 c30
    "01.2": 8.6, "01.3": -20.0,
    "02.1": 4, "02.2": (0.5, -0.5, -0.5, -0.5), "02.3": 0.49, "02.4": (True, False), "02.5": (6, 3000),
    "03.1": 2 * math.sin(math.radians(90) / 4), "03.2": (1 + math.log(0.2), math.log(0.2)), "03.5": "preserve",
    "04.1": 2 * 512 * 512 + 512 + 512 * 3 + 3 + 512 * 4 + 4, "04.3": 15,
    "05.1": 0.0, "05.2": 7.0, "05.3": False,
}

WRONG = [  # (id, answer, a word the hint must contain)
    ("01.1", 150.0, "share an axis"), ("01.2", 2.15, "other way"), ("01.2", 4.3, "factor 2"),
    ("01.1", math.radians(RIGHT["01.1"]), "radians"), ("01.3", 40.0, "sign"), ("01.3", 20.0, "rotation matrices"), ("02.1", 1, "each"), ("02.2", (0.5, 0.5, 0.5, 0.5), "world-to-camera"),
    ("02.2", (-0.5, 0.5, 0.5, 0.5), "hemisphere"), ("02.3", 0.12, "resized first"), ("02.4", (True, True), "index 2"),
    ("02.5", (5, 3000), "TestSplit"), ("02.5", (3, 3000), "TestSplit"), ("02.5", (1, 3000), "docstring"),
    ("02.5", (6, 4000), "not trained on"), ("02.5", (6, 5000), "TestSplit's frames"), ("02.5", (6, 2000), "count"),
    ("03.1", 2 * math.sin(math.radians(45)), "half"), ("03.1", math.radians(45), "not an angle"),
    ("03.1", math.radians(90), "not an angle"), ("03.1", 45.0, "degrees"), ("03.2", (0.2, 0.2), "not at s = L"),
    ("03.2", (-0.5, math.log(0.2)), "evaluate"),
    ("03.5", "diverge", "stays finite"), ("03.5", "speed", "more steps"),
    ("04.1", 512 * 512 + 512 + 512 * 3 + 3 + 512 * 4 + 4, "2D"), ("04.1", 2 * 512 * 512 + 7 * 512, "biases"),
    ("04.1", 2 * 512 * 1024 + 1024 + 1024 * 7 + 7, "hidden layer"), ("04.3", 10, "three streams"),
    ("05.1", math.sqrt(5.25), "common"), ("05.2", 14.0, "neither doubled"),
    ("05.3", True, "rotated axis"),
    # the right answer rounded too early: told so, not sent back to the concept
    ("01.1", 104.0, "one decimal"), ("03.1", 0.77, "three decimals"), ("03.2", (-0.6, -1.6), "three decimals"),
    # rounded the wrong way (104.4775 and 0.76537): half a unit of the digit asked for passes, not a whole one
    ("01.1", 104.4, "one decimal"), ("03.1", 0.766, "three decimals"), ("03.1", 0.764, "three decimals"),
    # the other slips the checks name
    ("01.1", RIGHT["01.1"] / 2, "half the angle"), ("01.1", 360 - RIGHT["01.1"], "360°"),
    ("02.1", 0, "still needs a reference"), ("02.2", (-0.5, -0.5, -0.5, -0.5), "negating all four"),
    ("02.3", 0.875, "shorter"), ("04.3", 5, "each stream"), ("05.1", 2 * math.sqrt(5.25), "common"),
    ("05.2", 3.5, "neither doubled"),
]


@pytest.mark.parametrize("eid", sorted(RIGHT))
def test_right_answers_are_correct(capsys, eid):
    assert _line(capsys, eid, RIGHT[eid]) == (True, "correct")


@pytest.mark.parametrize("eid, answer, word", WRONG)
def test_wrong_answers_get_a_specific_hint(capsys, eid, answer, word):
    ok, line = _line(capsys, eid, answer)
    assert not ok and word in line, line
    assert_hint_hides(line, RIGHT[eid])


# the likeliest first guesses, whose hint must point at the method without giving the answer as a formula or a
# near-answer ("the minimum sits at s = log L", "the size is right but not the sign")
GIVEAWAYS = [  # (id, answer, texts the hint must not contain)
    ("03.2", (0.2, 0.2), ("log L", "log(L)", "ln L", "log 0.2")),
    ("01.3", 20.0, ("size is right", "roll - yaw", "yaw - roll", "-20")),
    ("01.3", 40.0, ("size is right", "roll - yaw", "yaw - roll", "-20")),
]


# a little off is still wrong: the checks' tolerances stay within the precision the statement asks for
@pytest.mark.parametrize("eid, answer", [("01.2", 8.5), ("01.3", -19.0), ("03.2", (-0.62, -1.609)),
                                         ("03.2", (-0.609, -1.62)), ("05.2", 7.4)])
def test_answers_a_little_off_are_not_correct(capsys, eid, answer):
    ok, line = _line(capsys, eid, answer)
    assert not ok and line not in ("correct", "not answered yet"), line


@pytest.mark.parametrize("eid, answer, banned", GIVEAWAYS)
def test_first_guess_hints_name_the_method_not_the_answer(capsys, eid, answer, banned):
    ok, line = _line(capsys, eid, answer)
    assert not ok and not any(b in line for b in banned), line


def assert_hint_hides(line: str, answer) -> None:
    """A wrong answer's hint never prints the right answer: not a numeric answer itself, nor any of its numbers
    rounded to 2-4 significant digits (a digit glued to a letter, as in 2N or 2D, is part of a symbol, not a
    value). Text choices are exempt: a hint may list the options. tests/test_exercises_late.py imports it."""
    if isinstance(answer, str):
        return
    assert str(answer) not in line, (answer, line)
    for v in answer if isinstance(answer, tuple) else (answer,):
        for shown in _rounded(v):
            assert not re.search(rf"(?<![\w.]){re.escape(shown)}(?!\.?\d|[^\W\d])", line), (shown, line)


def _rounded(v) -> set[str]:
    """How a hint could print the number ``v`` rounded to 2-4 significant digits (``0.0872``, ``528,400``,
    ``9.79e-05``, ``9.79e-5``, ``0.0000979``); no forms for a non-numeric answer."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return set()
    out = set()
    for digits in (2, 3, 4):
        s = f"{v:.{digits}g}"
        if "e" in s and abs(v) >= 1:  # a large count: written out, with and without thousands separators
            out |= {f"{float(s):.0f}", f"{round(float(s)):,}"}
        else:
            out.add(f"{float(s):.{digits - 1 - math.floor(math.log10(abs(float(s))))}f}" if "e" in s else s)
            if 0 < abs(v) < 0.01:  # a small number: also in scientific notation, with both exponent forms
                mantissa, exponent = f"{v:.{digits - 1}e}".split("e")
                out |= {f"{mantissa}e{exponent}", f"{mantissa}e{int(exponent)}"}
    return out


def test_rounded_forms_of_an_answer():
    assert _rounded(0.087238774730672) == {"0.087", "0.0872", "0.08724"}
    assert _rounded(528391) == {"530000", "530,000", "528000", "528,000", "528400", "528,400"}
    assert _rounded(-20.0) == {"-20"} and _rounded(True) == set() and _rounded("preserve") == set()
    assert _rounded(9.788696740969294e-05) == {"9.8e-05", "9.8e-5", "0.000098", "9.79e-05", "9.79e-5", "0.0000979",
                                               "9.789e-05", "9.789e-5", "0.00009789"}
    assert _rounded(0.000979) == {"0.00098", "9.8e-04", "9.8e-4", "0.000979", "9.79e-04", "9.79e-4", "9.790e-04",
                                  "9.790e-4"}


def test_the_hint_guard_catches_a_shown_answer():
    for line, answer in (("about 0.038 here", 0.0380123), ("a batch of 15 images", 15), ("528,400 of them", 528391),
                         ("(6, 3000)", (6, 3000)), ("then 3000 frames", (6, 3000)), ("-20 degrees", -20.0),
                         ("lr 9.79e-5", 9.7887e-05), ("about 0.0000979", 9.7887e-05)):
        with pytest.raises(AssertionError):
            assert_hint_hides(line, answer)
    for line, answer in (("divide by 2N", 2.0), ("the 2D inputs", 2.0), ("1.5 m", 15.0), ("0.381", 0.038),
                         ("'a', 'b' or 'c'", "b")):
        assert_hint_hides(line, answer)


def test_beta_and_parameter_counts_against_the_module(capsys):
    """03.3 and 04.2 need data or a ResNet50: their references come from rgsiam, the wrong answers from the
    likely slips (the inverse ratio, the street's own beta or the square of the scale, the shared model, two whole
    models)."""
    from rgsiam.data import SyntheticScene
    from rgsiam.model import SiameseNet, count_parameters

    sc = SyntheticScene("outdoor", "tiny")
    sc.ensure()
    tr = sc.dataset("train")  # section 3's frames: the mean-pose predictor on the training frames
    # by hand, not through global_loss: the mean distance to the mean position, and to the normalised mean quaternion
    q_mean = tr.q.mean(0) / tr.q.mean(0).norm()
    lx, lq = (tr.x - tr.x.mean(0)).norm(dim=1).mean(), (tr.q - q_mean).norm(dim=1).mean()
    beta = 5 * (lx / lq).item()  # the street five times larger: L_Gx five times larger, L_Gq unchanged
    assert beta > 10
    assert _line(capsys, "03.3", beta) == (True, "correct")
    assert "inverse" in _line(capsys, "03.3", 1 / beta)[1]
    assert "five times larger" in _line(capsys, "03.3", beta / 5)[1]
    assert "squared" in _line(capsys, "03.3", beta * 5)[1]
    assert not _line(capsys, "03.3", 1.1 * beta)[0]  # 10 % off: not within the check's 5 %
    m = SiameseNet("resnet50")
    n = count_parameters(m)
    assert _line(capsys, "04.2", n + count_parameters(m.backbone) + count_parameters(m.gpru)) == (True, "correct")
    assert "shared model" in _line(capsys, "04.2", n)[1]
    assert "once" in _line(capsys, "04.2", 2 * n)[1]
    assert "GPRU" in _line(capsys, "04.2", n + count_parameters(m.backbone))[1]


# ----------------------------------------------------------------------------------------------------------
# Implement-it-yourself exercises: the module's own function passes, plausible wrong ones are rejected
# ----------------------------------------------------------------------------------------------------------


def hamilton_right(a, b):
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack((aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw), -1)


def hamilton_batch_only(a, b):
    aw, ax, ay, az = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return hamilton_right(torch.stack((aw, ax, ay, az), -1), torch.stack((bw, bx, by, bz), -1))


def hamilton_detached(a, b):
    return torch.tensor(G.qmul(a, b).tolist(), dtype=a.dtype)


@pytest.mark.parametrize("fn, word", [
    (lambda a, b: torch.zeros_like(a), "16 terms"),
    (lambda a, b: G.qmul(b, a), "does not commute"),
    (lambda a, b: torch.cat((G.qmul(a, b)[..., :1], -G.qmul(a, b)[..., 1:]), -1), "(x, y, z) is not"),
    (lambda a, b: a * b, "not the Hamilton product"),
    (hamilton_batch_only, "single (4,)"),
    (hamilton_detached, "gradients"),
    (lambda a, b: G.qmul(a, b)[..., :3], "shape"),
    (lambda a, b: G.qmul(a, b) if a.dim() > 1 else G.qmul(b, a), "single (4,)"),  # a single pair computed otherwise
    (lambda a, b: G.qmul(a.reshape(-1, 4), b.reshape(-1, 4)), "single (4,)"),  # (1, 4) for one pair
    (lambda a, b: torch.cat((-G.qmul(a, b)[..., :1], G.qmul(a, b)[..., 1:]), -1), "(x, y, z) is right but w"),
    (lambda a, b: G.qmul(a, b).detach() + 0 * (a + b), "gradients do not"),  # right values, zero gradient
])
def test_hamilton_rejects(capsys, fn, word):
    ok, line = _line(capsys, "01.4", fn)
    assert not ok and word in line, line


def test_hamilton_accepts(capsys):
    assert _line(capsys, "01.4", G.qmul) == (True, "correct")
    assert _line(capsys, "01.4", hamilton_right) == (True, "correct")


def err_right(q1, q2):
    d = (G.qnormalize(q1) * G.qnormalize(q2)).sum(-1).abs().clamp(0, 1)
    return torch.rad2deg(2 * torch.acos(d))


@pytest.mark.parametrize("fn, word", [
    (lambda q1, q2: err_right(q1, q2) / 2, "factor 2"),
    (lambda q1, q2: torch.deg2rad(err_right(q1, q2)), "radians"),
    (lambda q1, q2: torch.rad2deg(2 * torch.acos((G.qnormalize(q1) * G.qnormalize(q2)).sum(-1).clamp(-1, 1))),
     "antipodal"),
    (lambda q1, q2: torch.rad2deg(2 * torch.acos((q1 * q2).sum(-1).abs().clamp(0, 1))), "normalise"),
    (lambda q1, q2: torch.rad2deg(2 * torch.acos((q1 * q2).sum(-1).abs() * (1 + 1e-15))), "NaN"),
    (lambda q1, q2: torch.zeros(len(q1), dtype=q1.dtype), "not the rotation angle"),
    (lambda q1, q2: torch.rad2deg(2 * torch.acos((G.qnormalize(q1) * q2).sum(-1).abs().clamp(0, 1))),
     "normalise"),  # only q1 normalised
    (lambda q1, q2: err_right(q1, q2).float(), "float32"),
])
def test_orientation_error_rejects(capsys, fn, word):
    ok, line = _line(capsys, "01.5", fn)
    assert not ok and word in line, line


def test_a_float32_result_is_named_as_the_answers_dtype(capsys):
    """float64 inputs, a float32 result (``torch.zeros(n)`` inside the answer): the hint names the dtype, not a
    dtype clash inside the check."""
    def hamilton_float32(a, b):
        out = torch.zeros(a.shape)  # float32
        out[...] = G.qmul(a, b)
        return out
    ok, line = _line(capsys, "01.4", hamilton_float32)
    assert not ok and "torch.float32 for float64 inputs" in line and "Double" not in line, line


@pytest.mark.parametrize("answer", [(-0.609, -1.609), (-0.6094, -1.6094), (1 + math.log(0.2), math.log(0.2))])
def test_minimum_of_the_learned_weight_accepts_three_decimals(capsys, answer):
    assert _line(capsys, "03.2", answer) == (True, "correct")


def test_minimum_of_the_learned_weight_wants_three_decimals_in_order(capsys):
    """Two decimals are a near miss (the statement asks for three); the right pair in the other order is named."""
    ok, line = _line(capsys, "03.2", (-0.61, -1.61))
    assert not ok and line.startswith("close:") and "three decimals" in line, line
    assert _line(capsys, "03.2", (-1.609, -0.609)) == (
        False, "the two numbers are in the other order: answer (minimum value, argmin s)")


@pytest.mark.parametrize("eid, answer", [("02.4", (np.bool_(True), np.bool_(False))),
                                         ("02.4", (torch.tensor(True), torch.tensor([False]))),
                                         ("05.3", np.bool_(False)), ("05.3", torch.tensor(False))])
def test_booleans_computed_in_numpy_or_torch_are_accepted(capsys, eid, answer):
    assert _line(capsys, eid, answer) == (True, "correct")
    assert "True or False" in _line(capsys, "05.3", torch.tensor([True, False]))[1]


@pytest.mark.parametrize("answer", [torch.tensor(0.0), np.float64(0.0), np.int64(0)])
def test_a_number_is_not_taken_for_a_boolean(capsys, answer):
    assert _line(capsys, "05.3", answer) == (False, "answer True or False")


def test_orientation_error_accepts(capsys):
    assert _line(capsys, "01.5", G.rotation_error_deg) == (True, "correct")
    assert _line(capsys, "01.5", err_right) == (True, "correct")


def _l2(a, b):
    return (a - b).norm(dim=-1)


@pytest.mark.parametrize("fn, word", [
    (lambda xp, qp, x, q: (torch.zeros((), dtype=x.dtype), torch.zeros((), dtype=x.dtype)), "L_Gx is wrong"),
    (lambda xp, qp, x, q: (_l2(x, xp).mean(), _l2(q, qp).mean()), "without normalising"),
    (lambda xp, qp, x, q: (((x - xp) ** 2).sum(-1).mean(), _l2(q, G.qnormalize(qp)).mean()), "squared"),
    (lambda xp, qp, x, q: (_l2(x, xp).sum(), _l2(q, G.qnormalize(qp)).sum()), "summed"),
    (lambda xp, qp, x, q: (_l2(x, xp).mean(), _l2(q, G.qnormalize(qp)).sum()), "L_Gq is summed"),
    (lambda xp, qp, x, q: (_l2(x, xp).mean().detach(), _l2(q, G.qnormalize(qp)).mean().detach()), "gradcheck"),
    (lambda xp, qp, x, q: (_l2(x, xp), _l2(q, G.qnormalize(qp))), "shape"),
    (lambda xp, qp, x, q: _l2(x, xp).mean(), "tuple"),
    (lambda xp, qp, x, q: (_l2(x, xp).mean(), torch.minimum(_l2(q, G.qnormalize(qp)), _l2(q, -G.qnormalize(qp))).mean()),
     "sign-invariant"),
])
def test_global_loss_rejects(capsys, fn, word):
    ok, line = _line(capsys, "03.4", fn)
    assert not ok and word in line, line


def test_global_loss_accepts(capsys):
    assert _line(capsys, "03.4", L.global_loss) == (True, "correct")


@pytest.mark.parametrize("fn, word", [
    (lambda x, q, xr, qr: (x - xr, G.qmul(q, G.qconj(qr))), "order is wrong"),
    (lambda x, q, xr, qr: (x - xr, G.qmul(qr, q)), "conjugate of q_ref is missing"),
    (lambda x, q, xr, qr: (x - xr, G.qmul(G.qconj(q), qr)), "inverse"),
    (lambda x, q, xr, qr: (x - xr, G.qhemisphere(G.qmul(q, G.qconj(qr)))), "order is wrong"),  # on w >= 0 as asked
    (lambda x, q, xr, qr: (x - xr, G.qhemisphere(G.qmul(G.qconj(q), qr))), "inverse"),
    (lambda x, q, xr, qr: (xr - x, G.qmul(G.qconj(qr), q)), "wrong sign"),
    (lambda x, q, xr, qr: (x - xr, G.qmul(G.qconj(qr), q)), "hemisphere"),  # the product kept off w >= 0
    (lambda x, q, xr, qr: (torch.zeros_like(x), torch.zeros_like(q)), "x_rel is wrong"),
    (lambda x, q, xr, qr: tuple(t.detach() for t in G.relative_pose(x, q, xr, qr)), "gradcheck"),
])
def test_relative_pose_rejects(capsys, fn, word):
    ok, line = _line(capsys, "05.4", fn)
    assert not ok and word in line, line


def test_relative_pose_accepts(capsys):
    assert _line(capsys, "05.4", G.relative_pose) == (True, "correct")


def _rel(xp, qp, xrp, qrp, norm=True, order=False):
    n = G.qnormalize if norm else (lambda t: t)
    qh = G.qmul(n(qp), G.qconj(n(qrp))) if order else G.qmul(G.qconj(n(qrp)), n(qp))
    return qh


@pytest.mark.parametrize("fn, word", [
    (lambda xp, qp, xrp, qrp, xr, qr: (_l2(xp - xrp, xr).mean(), _l2(_rel(xp, qp, xrp, qrp, norm=False), qr).mean()),
     "raw"),
    (lambda xp, qp, xrp, qrp, xr, qr: (_l2(xp - xrp, xr).mean(), _l2(_rel(xp, qp, xrp, qrp, order=True), qr).mean()),
     "wrong order"),
    (lambda xp, qp, xrp, qrp, xr, qr: (_l2(xp - xrp, xr).sum(), _l2(_rel(xp, qp, xrp, qrp), qr).sum()), "summed"),
    (lambda xp, qp, xrp, qrp, xr, qr: (torch.zeros((), dtype=xp.dtype),) * 2, "L_Cx is wrong"),
    (lambda xp, qp, xrp, qrp, xr, qr: (_l2(xp - xrp, xr).mean(),
                                       _l2(G.qhemisphere(_rel(xp, qp, xrp, qrp)), qr).mean()), "q and -q"),
    (lambda xp, qp, xrp, qrp, xr, qr: (_l2(xp - xrp, xr).mean(), _l2(_rel(xp, qp, xrp, qrp), qr).mean()),
     "q and -q"),  # the plain distance, neither hemisphere nor minimum: the likeliest slip
    (lambda xp, qp, xrp, qrp, xr, qr: (_l2(xp - xrp, xr).mean(),
                                       torch.minimum(_l2(_rel(xp, qp, xrp, qrp, order=True), qr),
                                                     _l2(_rel(xp, qp, xrp, qrp, order=True), -qr)).mean()),
     "wrong order"),  # sign-invariant as asked, but the product reversed
    (lambda *a: tuple(t.detach() for t in L.relative_pose_loss(*a)), "gradcheck"),  # right values, no gradient
])
def test_rel_loss_rejects(capsys, fn, word):
    ok, line = _line(capsys, "05.5", fn)
    assert not ok and word in line, line


def test_rel_loss_accepts(capsys):
    assert _line(capsys, "05.5", L.relative_pose_loss) == (True, "correct")


def test_fine_tuning_choice_is_measured_and_leaves_the_process_state_alone(capsys):
    """03.5's reference is a measurement on the shipped backbone: it must accept any spelling of the right word,
    and leave the global random state and the thread count as it found them."""
    torch.manual_seed(5)
    before, threads = torch.random.get_rng_state(), torch.get_num_threads()
    assert _line(capsys, "03.5", " Preserve ") == (True, "correct")
    assert "'preserve', 'diverge' or 'speed'" in _line(capsys, "03.5", "a")[1]
    assert torch.equal(torch.random.get_rng_state(), before) and torch.get_num_threads() == threads
