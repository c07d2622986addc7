"""Hints of the exercise checks for mistakes a student makes often (from a student's review): an answer of the
wrong form is named as such, not as an error the answer raised; radians where degrees are asked; a rounded
answer; a float32 result; sums instead of means; a hemisphere written with sign(w); a widget's saved picture."""

import math

import numpy as np
import pytest
import torch
from exercise_line import check_line as _line

from rgsiam import exercises as X
from rgsiam import geometry as G
from rgsiam import losses as L

# ---- the form of an answer: the check's parsing speaks, not "your answer raised" ----


@pytest.mark.parametrize("eid, answer, text", [
    ("02.2", (0.5, -0.5, -0.5), "expected 4 numbers, got 3"),
    ("01.1", "104.5", "expected a number, got the string '104.5': write the number without quotes"),
    ("06.1", "4096", None),
    ("03.2", "(-0.609, -1.609)", "expected 2 numbers, got the string"),
    ("05.1", False, "expected a number, got True/False"),  # False is not the number 0, 05.1's answer
    ("02.2", (0.5, -0.5, -0.5, -0.5, 0.0), "expected 4 numbers, got 5"),
])
def test_an_answer_of_the_wrong_form_is_named_without_blaming_the_answer(capsys, eid, answer, text):
    ok, line = _line(capsys, eid, answer)
    assert not ok and "raised" not in line, line
    if text:
        assert line.startswith(text), line


@pytest.mark.parametrize("eid", ["06.1", "07.4", "08.1", "08.2", "09.1", "09.2", "10.1"])
def test_a_numeric_string_gets_the_same_hint_in_the_late_checks(capsys, eid):
    """Notebooks 06-10 phrase their own hint for a non-number; a number in quotes is told to drop them, as in 01-05,
    and a string that is no number keeps the check's own hint."""
    ok, line = _line(capsys, eid, "0.5")
    assert (ok, line) == (False, "expected a number, got the string '0.5': write the number without quotes")
    ok, line = _line(capsys, eid, "half")
    assert not ok and line.startswith("give ") and "quotes" not in line, line


def test_a_string_that_is_no_number_is_not_told_to_drop_quotes(capsys):
    assert _line(capsys, "01.1", "abc") == (False, "expected a number, got the string 'abc'")


def test_a_loss_returning_python_floats_is_named(capsys):
    ok, line = _line(capsys, "03.4", lambda x, q, x_true, q_true: (0.1, 0.2))
    assert (ok, line) == (False, "each loss must return a torch.Tensor, got float")


def test_an_error_of_the_answers_own_code_is_still_reported_as_raised(capsys):
    def bad(a, b):
        raise ValueError("my own bug")
    assert _line(capsys, "01.4", bad) == (False, "your answer raised ValueError: my own bug")


def test_a_multi_line_error_message_is_printed_on_one_line(capsys):
    def bad(a, b):
        raise ValueError("my own bug\n  on two lines")
    assert _line(capsys, "01.4", bad) == (False, "your answer raised ValueError: my own bug on two lines")


@pytest.mark.parametrize("eid", ["07.1", "07.2", "08.3", "06.3"])
def test_a_float32_result_of_a_late_exercise_names_the_dtype(capsys, eid):
    """The checks of notebooks 06-08 feed float64 inputs; a float32 result was reported as a wrong gradient."""
    ref = {"07.1": lambda f, f_ref, x, q, x_ref, q_ref, alpha=10.0: L.metric_distance_loss(
               f, f_ref, x, q, x_ref, q_ref, alpha=alpha).float(),
           "07.2": lambda f_a, f_p, f_n, margin=1e-3: L.triplet_loss(f_a, f_p, f_n, margin=margin).float(),
           "08.3": lambda L_x, L_q, L_md, s_x, s_q: (L_x * torch.exp(-s_x) + s_x + L_q * torch.exp(-s_q) + s_q
                                                     + L_md).float(),
           "06.3": lambda *a: tuple(t.float() for t in L.relative_regression_loss(*a))}[eid]
    ok, line = _line(capsys, eid, ref)
    assert not ok and "returned torch.float32 for float64 inputs" in line and "gradient" not in line, line


# ---- units, rounding, order ----


@pytest.mark.parametrize("eid, answer", [("01.2", math.radians(8.6)), ("01.3", math.radians(-20.0)),
                                         ("05.2", math.radians(7.0))])
def test_radians_where_degrees_are_asked_get_the_unit_hint(capsys, eid, answer):
    ok, line = _line(capsys, eid, answer)
    assert not ok and line.startswith("that is in radians"), line


def test_the_degree_answers_themselves_are_correct(capsys):
    assert _line(capsys, "01.2", 8.6) == (True, "correct")
    assert _line(capsys, "01.3", -20.0) == (True, "correct")
    assert _line(capsys, "05.2", 7.0) == (True, "correct")


def test_the_generic_hint_of_05_2_does_not_state_the_answer(capsys):
    ok, line = _line(capsys, "05.2", 5.0)
    assert not ok and "same rotation as" not in line and "7°" in line  # the 7° is the statement's, not the answer


@pytest.mark.parametrize("eid, answer, precision", [("02.3", 0.50, "two decimals"), ("09.2", 0.87, "three decimals"),
                                                    ("09.2", 0.86, "three decimals")])
def test_a_rounded_answer_gets_the_near_miss_hint(capsys, eid, answer, precision):
    ok, line = _line(capsys, eid, answer)
    assert not ok and line.startswith("close:") and precision in line, line


def test_a_rounded_parameter_count_is_told_to_count_exactly(capsys):
    ok, line = _line(capsys, "04.2", 55.4e6)
    assert not ok and line.startswith("close, but the check wants the exact count"), line


def test_09_2_asks_for_three_decimals_and_takes_them(capsys):
    assert "three decimals" in X.EXERCISES["09.2"].statement
    assert _line(capsys, "09.2", 0.861) == (True, "correct")


@pytest.mark.parametrize("answer", [np.array([2, 1]), torch.tensor([2.0, 1.0]), (2, 1), [2.0, 1.0]])
def test_07_3_takes_arrays_and_tensors_as_other_checks_do(capsys, answer):
    assert _line(capsys, "07.3", answer) == (True, "correct")


# ---- implementations ----


def test_05_4_a_hemisphere_written_with_sign_w_is_caught_at_180_degrees(capsys):
    def rel_sign(x, q, x_ref, q_ref):
        p = G.qmul(G.qconj(q_ref), q)
        return x - x_ref, p * torch.sign(p[..., :1])

    def rel_where(x, q, x_ref, q_ref):  # leaves w = 0 as it is: also on w >= 0, as the exercise asks
        p = G.qmul(G.qconj(q_ref), q)
        return x - x_ref, torch.where(p[..., :1] < 0, -p, p)
    ok, line = _line(capsys, "05.4", rel_sign)
    assert not ok and "180°" in line and "torch.sign(0) is 0" in line, line
    assert _line(capsys, "05.4", rel_where) == (True, "correct")
    assert _line(capsys, "05.4", G.relative_pose) == (True, "correct")


def test_05_5_a_summed_L_Cq_is_named(capsys):
    def summed(xp, qp, xrp, qrp, x_rel, q_rel):
        lx, lq = L.relative_pose_loss(xp, qp, xrp, qrp, x_rel, q_rel)
        return lx, lq * len(xp)
    assert _line(capsys, "05.5", summed) == (False, "L_Cq is summed over the batch: take the mean")


@pytest.mark.parametrize("mistake, hint", [("sum", "L_Rq is summed over the batch"),
                                           ("square", "L_Rq uses the L2 norm itself, not its square")])
def test_06_3_sum_and_square_hints_fire_for_the_sign_invariant_distance(capsys, mistake, hint):
    def wrong(x_pred, q_pred, x_rel, q_rel):
        u = G.qnormalize(q_pred)
        d = torch.minimum((q_rel - u).norm(dim=1), (q_rel + u).norm(dim=1))
        lq = d.sum() if mistake == "sum" else d.pow(2).mean()
        return (x_rel - x_pred).norm(dim=1).mean(), lq
    ok, line = _line(capsys, "06.3", wrong)
    assert not ok and line.startswith(hint), line


def test_01_4_an_answer_that_edits_its_inputs_is_checked_on_copies(capsys):
    """The checker's own tensors are not the answer's to edit: the single-quaternion check still sees them."""
    def in_place(a, b):
        out = G.qmul(a, b)
        a.zero_()
        return out
    ok, line = _line(capsys, "01.4", in_place)
    assert not ok and line.startswith("gradcheck failed"), line  # the in-place edit, found on the leaf inputs
