"""Exercise checks for the course notebooks.

Each exercise has an id like ``"05.2"`` (notebook 05, exercise 2), a kind (``"value"``, ``"choice"`` or
``"implement"``), a one-line statement and a checker. A notebook cell holds the student's answer, blank at first
(``None``, ``...`` or a function whose body is ``...``), and the next cell calls ``check("05.2", answer)``, which
prints exactly one line: ``not answered yet``, ``correct`` or a hint aimed at the likely mistake.

Checkers never look at the notebook's own variables: each computes its reference from ``rgsiam`` on fixed inputs
(seeded random batches, edge cases such as antipodal quaternions), so a wrong notebook cannot agree with itself.
Implement checks compare the student's function with the module's on those inputs, in float64, and run
``torch.autograd.gradcheck`` where gradients matter.
"""
from __future__ import annotations

import ast
import inspect
import textwrap
from dataclasses import dataclass
from typing import Any, Callable, Optional

__all__ = ["Exercise", "EXERCISES", "register", "check", "is_blank"]


@dataclass(frozen=True)
class Exercise:
    notebook: str        # e.g. "05_relative_pose_loss"
    kind: str            # "value" | "choice" | "implement"
    statement: str       # one line
    checker: Callable[[Any], Optional[str]]   # returns None if correct, else a one-line hint; may raise


EXERCISES: dict[str, Exercise] = {}
_KINDS = ("value", "choice", "implement")


def register(exercise_id: str, notebook: str, kind: str, statement: str) -> Callable:
    """Decorator: register ``checker`` (answer -> None or a one-line hint) as exercise ``exercise_id``."""
    if kind not in _KINDS:
        raise ValueError(f"kind must be one of {_KINDS}, got {kind!r}")
    if exercise_id in EXERCISES:
        raise ValueError(f"exercise {exercise_id!r} is already registered")

    def wrap(checker: Callable[[Any], Optional[str]]) -> Callable[[Any], Optional[str]]:
        EXERCISES[exercise_id] = Exercise(notebook, kind, statement, checker)
        return checker
    return wrap


def _stub_code(fn: Callable) -> bool:
    """Without source: True if ``fn``'s bytecode is that of a body that only returns None (``...``)."""
    def stub(*args, **kwargs):
        ...
    code = getattr(fn, "__code__", None)
    return code is not None and code.co_code == stub.__code__.co_code and not code.co_names


def _stub_body(fn: Callable) -> bool:
    """True if ``fn``'s body is only a docstring, ``...``, ``pass`` or ``raise NotImplementedError``."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    except (OSError, TypeError, SyntaxError, IndentationError):
        return _stub_code(fn)
    node = tree.body[0] if tree.body else None
    if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        return False
    for stmt in node.body:
        if isinstance(stmt, ast.Pass):
            continue
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and (
                stmt.value.value is Ellipsis or isinstance(stmt.value.value, str)):
            continue
        if isinstance(stmt, ast.Raise) and stmt.exc is not None:
            exc = stmt.exc.func if isinstance(stmt.exc, ast.Call) else stmt.exc
            if isinstance(exc, ast.Name) and exc.id == "NotImplementedError":
                continue
        return False
    return True


def is_blank(answer: Any) -> bool:
    """True for an answer not given yet: ``None``, ``...`` or a function whose body is a stub."""
    if answer is None or answer is Ellipsis:
        return True
    return callable(answer) and inspect.isfunction(answer) and _stub_body(answer)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def check(exercise_id: str, answer: Any) -> bool:
    """Check ``answer`` to exercise ``exercise_id``; print one line and return True if it is correct.

    Prints ``not answered yet`` for a blank answer, ``correct`` when the checker accepts it, else the checker's
    hint. Never raises on the answer: an exception in the checker (or in the student's function) becomes a hint
    line naming the error.
    """
    if exercise_id not in EXERCISES:
        print(f"unknown exercise {exercise_id!r}; known: {', '.join(sorted(EXERCISES))}")
        return False
    if is_blank(answer):
        print("not answered yet")
        return False
    try:
        hint = EXERCISES[exercise_id].checker(answer)
    except NotImplementedError:
        print("not answered yet")
        return False
    except Exception as e:  # noqa: BLE001 - a student's answer may fail in any way
        print(_one_line(f"your answer raised {type(e).__name__}: {e}"))
        return False
    if hint is None:
        print("correct")
        return True
    print(_one_line(hint))
    return False


# ---- notebooks 01-05 ----
# Shared helpers (also for 06-10): fixed inputs, tolerant number parsing, comparing a student's function.


def _number(answer: Any) -> float:
    """``answer`` as a float (a number, a 0-d tensor or array); ValueError with a one-line message otherwise."""
    if isinstance(answer, bool):
        raise ValueError("expected a number, got True/False")
    try:
        return float(answer)
    except (TypeError, ValueError):
        raise ValueError(f"expected a number, got {type(answer).__name__} {answer!r:.40}") from None


def _numbers(answer: Any, n: int) -> list[float]:
    """``answer`` as ``n`` floats (a tuple, list, tensor or array of length ``n``)."""
    try:
        values = [float(v) for v in (answer.tolist() if hasattr(answer, "tolist") else answer)]
    except (TypeError, ValueError):
        raise ValueError(f"expected {n} numbers, got {type(answer).__name__} {answer!r:.40}") from None
    if len(values) != n:
        raise ValueError(f"expected {n} numbers, got {len(values)}")
    return values


def _close(a: float, b: float, tol: float) -> bool:
    return abs(a - b) <= tol


def _rand_quats(n: int, seed: int):
    """``n`` random unit quaternions (float64) with w >= 0, plus edge cases: identity, an antipodal pair, a 180°
    rotation (w = 0) and a near-identical pair."""
    import torch

    from rgsiam import geometry as G

    g = torch.Generator().manual_seed(seed)
    q = G.qhemisphere(G.qnormalize(torch.randn(n, 4, generator=g, dtype=torch.float64)))
    edge = torch.tensor([[1.0, 0, 0, 0], [0.5, 0.5, -0.5, 0.5], [-0.5, -0.5, 0.5, -0.5], [0.0, 0.0, 0.6, 0.8],
                         [0.7071067811865476, 0.7071067811865475, 0, 0]], dtype=torch.float64)
    return torch.cat((q, edge))


def _as_tuple(out: Any, n: int, what: str) -> tuple:
    if not isinstance(out, (tuple, list)) or len(out) != n:
        raise ValueError(f"{what} must return a tuple of {n} tensors, got {type(out).__name__}")
    return tuple(out)


def _tensor_like(out: Any, shape: tuple, what: str):
    import torch

    if not isinstance(out, torch.Tensor):
        raise ValueError(f"{what} must return a torch.Tensor, got {type(out).__name__}")
    if tuple(out.shape) != tuple(shape):
        raise ValueError(f"{what} returned shape {tuple(out.shape)}, expected {tuple(shape)}")
    return out


def _gradcheck(fn: Callable, inputs: tuple) -> Optional[str]:
    """None if ``fn``'s float64 gradients match finite differences, else a one-line hint."""
    import torch

    inputs = tuple(t.detach().clone().requires_grad_(True) for t in inputs)
    try:
        ok = torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-5, raise_exception=False)
    except RuntimeError as e:  # e.g. an output that does not depend on the inputs, or a detached tensor
        return f"gradcheck failed ({_one_line(e)[:80]}): keep every step a differentiable torch operation"
    return None if ok else ("the values match but the gradients do not (gradcheck): avoid .detach(), .item(), "
                            "numpy and in-place edits")


# -- 01 pose representation --


@register("01.1", "01_pose_representation", "value",
          "Angle (degrees) of the rotation qmul(qz90, qx90): 90° about x, then 90° about z.")
def _check_01_1(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G

    qx = G.axis_angle_to_quat(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64))
    qz = G.axis_angle_to_quat(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    ref = math.degrees(G.quat_to_axis_angle(G.qmul(qz, qx)).norm().item())
    a = _number(answer)
    if _close(a, ref, 0.1):
        return None
    if _close(a, 180.0, 0.1):
        return "two 90° turns do not add up to 180° unless they share an axis: compute qmul(qz90, qx90) and read its angle"
    if _close(a, math.degrees(2 * math.pi) - ref, 0.1):
        return "that is 360° minus the angle: take the angle in [0°, 180°], 2 acos(|w|)"
    return "not this angle: the angle of a unit quaternion is 2 acos(|w|); here w = 0.5"


@register("01.2", "01_pose_representation", "value",
          "A paper reports a median orientation error of 4.3° computed with PoseNet's script (no factor 2): the true median?")
def _check_01_2(answer: Any) -> Optional[str]:
    ref = 2 * 4.3  # the script computes acos(|<q1, q2>|): half the rotation angle, so every error is halved
    a = _number(answer)
    if _close(a, ref, 0.05):
        return None
    if _close(a, 4.3 / 2, 0.05):
        return "the script already halves the angle (it omits the 2 of 2 acos|<q1, q2>|): undo it the other way"
    if _close(a, 4.3, 0.05):
        return "the script misses the factor 2 of 2 acos(|<q1, q2>|), so its number is not the true angle"
    return "the script computes acos(|<q1, q2>|) instead of 2 acos(|<q1, q2>|); the median scales with it"


@register("01.3", "01_pose_representation", "value",
          "At pitch 90°, the roll (degrees) that with yaw 0 gives the same camera as (yaw, pitch, roll) = (30°, 90°, 10°).")
def _check_01_3(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    a = _number(answer)
    e = torch.deg2rad(torch.tensor([[0.0, 90.0, a], [30.0, 90.0, 10.0]], dtype=torch.float64))
    R = G.euler_to_matrix(e)
    if torch.allclose(R[0], R[1], atol=1e-6):
        return None
    if _close(a, 40.0, 0.1):
        return "at pitch +90° yaw and roll cancel rather than add (roll - yaw stays fixed): check the sign"
    return "at pitch ±90° only one combination of yaw and roll matters (see the shift column of the table)"


@register("01.4", "01_pose_representation", "implement",
          "Write hamilton(a, b): the Hamilton product a * b of (..., 4) quaternions (w, x, y, z).")
def _check_01_4(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    if not callable(fn):
        return "the answer is a function: def hamilton(a, b): ... returning a (..., 4) tensor"
    g = torch.Generator().manual_seed(14)
    a = torch.cat((torch.randn(6, 4, generator=g, dtype=torch.float64), _rand_quats(3, 1)[:5]))
    b = torch.cat((torch.randn(6, 4, generator=g, dtype=torch.float64), _rand_quats(3, 2)[:5]))
    b[-1] = -a[-1]                     # an antipodal pair
    a[0] = 0.0                         # a zero quaternion: the product is zero
    ref = G.qmul(a, b)
    out = _tensor_like(fn(a, b), ref.shape, "hamilton(a, b)")
    if torch.allclose(out, ref, atol=1e-9):
        try:
            single = fn(a[1], b[1])
        except (IndexError, RuntimeError, ValueError):
            single = None
        if not isinstance(single, torch.Tensor) or not torch.allclose(single, ref[1], atol=1e-9):
            return "batches work but a single (4,) quaternion does not: index the last dimension, q[..., 0]"
        return _gradcheck(fn, (a[:4], b[:4]))
    if torch.allclose(out, G.qmul(b, a), atol=1e-9):
        return "that is b * a: the Hamilton product does not commute, the vector part's cross product changes sign"
    if torch.allclose(out[..., 0], ref[..., 0], atol=1e-9):
        return "w is right but (x, y, z) is not: w_a v_b + w_b v_a + v_a × v_b"
    if torch.allclose(out[..., 1:], ref[..., 1:], atol=1e-9):
        return "(x, y, z) is right but w is not: w = w_a w_b - <v_a, v_b>"
    return "not the Hamilton product: check each of the 16 terms and their signs (i² = j² = k² = ijk = -1)"


@register("01.5", "01_pose_representation", "implement",
          "Write orientation_error_deg(q1, q2): the angle (degrees) between (N, 4) quaternions, sign- and length-invariant.")
def _check_01_5(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    if not callable(fn):
        return "the answer is a function: def orientation_error_deg(q1, q2): ... returning an (N,) tensor"
    q1 = _rand_quats(8, 3)
    q2 = _rand_quats(8, 4)
    q2[5], q2[6], q2[7] = -q1[5], q1[6], q1[7] + 1e-12  # antipodal (0°), identical (0°) and near-identical
    q2[8] = -q1[8]
    scale = torch.linspace(0.5, 3.0, len(q1), dtype=torch.float64)[:, None]
    ref = G.rotation_error_deg(q1, q2)
    out = _tensor_like(fn(q1, q2), ref.shape, "orientation_error_deg(q1, q2)")
    if torch.isnan(out).any():
        return "NaN: rounding can put <q1, q2> just above 1; clamp it to [0, 1] before acos"
    if not torch.allclose(out, ref, atol=1e-4):
        if torch.allclose(out, ref / 2, atol=1e-4):
            return "every angle is halved: the factor 2 of 2 acos(|<q1, q2>|) is missing (PoseNet's script)"
        if torch.allclose(out, torch.deg2rad(ref), atol=1e-6):
            return "that is in radians: convert to degrees"
        no_abs = torch.rad2deg(2 * torch.acos(((q1 * q2).sum(-1)).clamp(-1, 1)))
        if torch.allclose(out, no_abs, atol=1e-4):
            return "q and -q (the antipodal pair) give 360°: take |<q1, q2>| so both hemispheres count as one rotation"
        return "not the rotation angle: 2 acos(|<q1, q2>|) for unit q1, q2, in degrees"
    out_scaled = _tensor_like(fn(q1 * scale, q2), ref.shape, "orientation_error_deg(c q1, q2)")
    if not torch.allclose(out_scaled, ref, atol=1e-4):
        return "a quaternion of length 2 gives a different angle: normalise q1 and q2 first (c q is the same rotation)"
    return None


# -- 02 datasets and pairs --


@register("02.1", "02_datasets_and_pairs", "value",
          "A training split of 4 sequences of 1000 frames: how many Next pairs point backwards?")
def _check_02_1(answer: Any) -> Optional[str]:
    import torch

    from rgsiam.data.pairs import next_references

    seq = torch.arange(4).repeat_interleave(1000).tolist()
    frame = torch.arange(1000).repeat(4).tolist()
    ref = int((next_references(seq, frame) < torch.arange(4000)).sum())
    a = _number(answer)
    if a == ref:
        return None
    if a == 1:
        return "the last frame of *each* sequence has no next frame, not only the last frame of the split"
    if a == 0:
        return "a frame without a following frame still needs a reference: look at the last frame of a sequence"
    return "count the frames that have no following frame in their own sequence"


@register("02.2", "02_datasets_and_pairs", "value",
          "A Cambridge row stores W P Q R = 0.5 0.5 0.5 0.5 (world-to-camera): the q (w, x, y, z) Cambridge returns?")
def _check_02_2(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    stored = torch.tensor([0.5, 0.5, 0.5, 0.5], dtype=torch.float64)
    ref = G.qconj(stored)
    a = torch.tensor(_numbers(answer, 4), dtype=torch.float64)
    if torch.allclose(a, ref, atol=1e-6):
        return None
    if torch.allclose(a, stored, atol=1e-6):
        return "that is the file's WPQR (world-to-camera): the loader conjugates it on read (camera-to-world)"
    if torch.allclose(a, -ref, atol=1e-6):
        return "the same rotation, but on the wrong hemisphere (w < 0): the datasets keep w >= 0"
    if torch.allclose(a, -stored, atol=1e-6):
        return "negating all four components gives the same rotation again: only the vector part changes sign"
    return "the loader returns the conjugate of the stored world-to-camera WPQR; keep (w, x, y, z) order"


@register("02.3", "02_datasets_and_pairs", "value",
          "Under paper_transforms (shorter side 256, crop 224), the share of a 640 x 480 image's width kept (two decimals).")
def _check_02_3(answer: Any) -> Optional[str]:
    ref = 224 / round(640 * 256 / 480)
    a = _number(answer)
    if _close(a, ref, 0.005):
        return None
    if _close(a, 224 / 640, 0.005):
        return "the image is resized first (shorter side 256) and cropped after"
    if _close(a, 224 / 256, 0.005):
        return "256 is the *shorter* side (the height); the width becomes larger"
    return "resize so that the height is 256 (the width scales too), then take the 224 crop"


@register("02.4", "02_datasets_and_pairs", "choice",
          "Are [1, 0, 3, 4, 2] and [1, 0, 2, 4, 3] valid Random pairings? Answer (True/False, True/False).")
def _check_02_4(answer: Any) -> Optional[str]:
    def valid(p):
        return sorted(p) == list(range(len(p))) and all(i != j for i, j in enumerate(p))

    ref = (valid([1, 0, 3, 4, 2]), valid([1, 0, 2, 4, 3]))
    if not isinstance(answer, (tuple, list)) or len(answer) != 2 or not all(isinstance(v, bool) for v in answer):
        return "answer with a pair of booleans, e.g. (True, False)"
    if tuple(answer) == ref:
        return None
    if answer[1]:
        return "in the second permutation, look at what index 2 is paired with"
    return "the first one is a permutation with no fixed point: every image gets another image"


@register("02.5", "02_datasets_and_pairs", "value",
          "7-Scenes chess (TrainSplit 1, 2, 4, 6; TestSplit 3, 5; 1000 frames each): (the sequence "
          "default_validation holds out, frames left to train on)?")
def _check_02_5(answer: Any) -> Optional[str]:
    import torch

    from rgsiam.data import default_validation, holdout_sequences

    class _ChessTrain:  # the official chess train split as a loader holds it: poses and names, no image
        split, scene, scene_dir = "train", "chess", None

        def __init__(self):
            self.seq = [s for s in (1, 2, 4, 6) for _ in range(1000)]
            self.frame = [f for _ in (1, 2, 4, 6) for f in range(1000)]
            self.paths = [f"seq-{s:02d}/frame-{f:06d}.color.png" for s, f in zip(self.seq, self.frame)]
            self.x, self.q = torch.zeros(len(self.seq), 3), torch.tensor([[1.0, 0, 0, 0]]).repeat(len(self.seq), 1)

        def __len__(self):
            return len(self.seq)

    train = _ChessTrain()
    held = default_validation(train)
    train_part, _ = holdout_sequences(train, held)
    ref = (held[0], len(train_part))
    s, n = _numbers(answer, 2)
    if (s, n) == ref:
        return None
    if s in (3, 5):
        return (f"sequence {s:g} is in TestSplit: validation is taken out of the official train split, never out of "
                "the test split")
    if s != ref[0]:
        return "default_validation holds out the highest-numbered *training* sequence"
    if n == len(train):
        return "the held-out sequence is not trained on: its frames leave the training part"
    if n == len(train) + 1000:
        return "TestSplit's frames are never trained on either: count TrainSplit's sequences only"
    return "count the frames of the training sequences that are not held out"


# -- 03 global loss --


@register("03.1", "03_global_loss", "value",
          "L_Gq for a unit prediction rotated by 10° from the truth (with <q, q_hat> >= 0).")
def _check_03_1(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    q = _rand_quats(1, 31)[:1]
    q_hat = G.qmul(q, G.axis_angle_to_quat(torch.tensor([[0.0, 0.0, math.radians(10)]], dtype=torch.float64)))
    ref = L.global_loss(torch.zeros(1, 3), q_hat, torch.zeros(1, 3), q)[1].item()
    a = _number(answer)
    if _close(a, ref, 1e-4):
        return None
    if _close(a, 2 * math.sin(math.radians(10) / 2), 1e-4):
        return "that is the chord for the half angle theta/2; a quaternion turns by half the rotation: 2 sin(theta/4)"
    if _close(a, math.radians(10), 1e-4) or _close(a, math.radians(5), 1e-4):
        return "L_Gq is a Euclidean distance between quaternions, not an angle: ||q - q'|| = 2 sin(theta/4)"
    return "L_Gq = ||q - q_hat||, with q_hat = q * (rotation by 10°): 2 sin(theta / 4)"


@register("03.2", "03_global_loss", "value",
          "The minimum of L exp(-s) + s for L = 0.2, and where it is: answer (minimum value, argmin s).")
def _check_03_2(answer: Any) -> Optional[str]:
    import math

    import torch

    value, where = _numbers(answer, 2)
    s = torch.tensor(where, dtype=torch.float64, requires_grad=True)
    f = 0.2 * torch.exp(-s) + s
    (grad,) = torch.autograd.grad(f, s)
    if abs(grad.item()) < 1e-3 and _close(value, f.item(), 1e-4):
        return None
    if _close(where, 0.2, 1e-3) or _close(value, 0.2, 1e-3):
        return "the minimum sits at s = log L, not at s = L: set the derivative 1 - L exp(-s) to zero"
    if abs(grad.item()) < 1e-3:
        return "the argmin is right; the minimum value is f(log L) = L / L + log L"
    return "set the derivative 1 - L exp(-s) to zero and put that s back into f"


@register("03.3", "03_global_loss", "value",
          "The beta of eq. loss:beta that balances the two terms of the mean-pose predictor on the tiny outdoor scene.")
def _check_03_3(answer: Any) -> Optional[str]:
    from rgsiam import geometry as G
    from rgsiam import losses as L
    from rgsiam.data import SyntheticScene

    sc = SyntheticScene("outdoor", "tiny")
    sc.ensure()
    train, test = sc.dataset("train"), sc.dataset("test")
    xm = train.x.mean(0).expand_as(test.x)
    qm = G.qnormalize(train.q.mean(0)).expand_as(test.q)
    lx, lq = L.global_loss(xm, qm, test.x, test.q)
    ref = (lx / lq).item()
    a = _number(answer)
    if _close(a, ref, 0.05 * ref):
        return None
    if _close(a, 1 / ref, 0.05 / ref):
        return "beta multiplies L_Gq: it must make beta * L_Gq as large as L_Gx (you have the inverse)"
    return "beta balances when beta * L_Gq = L_Gx for the outdoor mean-pose predictor (section 3)"


@register("03.4", "03_global_loss", "implement",
          "Write global_loss(x_pred, q_pred, x, q) -> (L_Gx, L_Gq): eqs. global_pos_loss, global_ort_loss, batch mean.")
def _check_03_4(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import losses as L

    if not callable(fn):
        return "the answer is a function: def global_loss(x_pred, q_pred, x, q): ... returning (L_Gx, L_Gq)"
    g = torch.Generator().manual_seed(34)
    q = _rand_quats(7, 5)
    n = len(q)
    x = 3 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    x_pred = x + torch.randn(n, 3, generator=g, dtype=torch.float64)
    q_pred = 2.5 * (q + 0.2 * torch.randn(n, 4, generator=g, dtype=torch.float64))  # raw: not unit
    q_pred[-1] = -q[-1]
    ref = L.global_loss(x_pred, q_pred, x, q)
    out = _as_tuple(fn(x_pred, q_pred, x, q), 2, "global_loss")
    lx, lq = (_tensor_like(t, (), "each loss") for t in out)
    if not torch.allclose(lx, ref[0], atol=1e-8):
        if torch.allclose(lx, ((x - x_pred) ** 2).sum(-1).mean(), atol=1e-8):
            return "L_Gx is squared: the paper's loss is the Euclidean distance, not its square"
        if torch.allclose(lx, (x - x_pred).norm(dim=-1).sum(), atol=1e-8):
            return "L_Gx is summed over the batch: take the mean"
        return "L_Gx is wrong: the mean over the batch of ||x - x_pred||"
    if not torch.allclose(lq, ref[1], atol=1e-8):
        if torch.allclose(lq, (q - q_pred).norm(dim=-1).mean(), atol=1e-8):
            return "q_pred is compared without normalising: divide it by its length first"
        if torch.allclose(lq, (q - q_pred / q_pred.norm(dim=-1, keepdim=True)).norm(dim=-1).sum(), atol=1e-8):
            return "L_Gq is summed over the batch: take the mean"
        return "L_Gq is wrong: the mean of ||q - q_pred / ||q_pred|| ||"
    return _gradcheck(lambda a, b: torch.stack(fn(a, b, x[:4], q[:4])), (x_pred[:4], q_pred[:4]))


@register("03.5", "03_global_loss", "choice",
          "Why does the paper fine-tune its ImageNet-initialised backbone at lr 1e-5 rather than 1e-3? Answer "
          "'preserve' (the weights stay near the pretrained ones), 'diverge' (Adam diverges at 1e-3) or 'speed' "
          "(a small lr needs fewer steps).")
def _check_03_5(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam.model import CompactCNN
    from rgsiam.weights import load_shipped

    a = answer.strip().lower() if isinstance(answer, str) else None
    if a not in ("preserve", "diverge", "speed"):
        return "answer 'preserve', 'diverge' or 'speed'"
    # the reference: fine-tune the shipped (pretrained) compact backbone for 20 Adam steps at each lr on one
    # fixed batch and target, and see which of the three statements holds
    start = load_shipped("compact")
    g = torch.Generator().manual_seed(35)
    img = torch.randn(8, 3, 32, 32, generator=g)
    target = torch.randn(8, 7, generator=g)
    head_w = 0.05 * torch.randn(7, 256, generator=g)
    moved, loss = {}, {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny network: one thread is fastest, also on a busy machine
    try:
        with torch.random.fork_rng(devices=[]):  # CompactCNN() draws its (overwritten) initial weights
            for lr in (1e-5, 1e-3):
                net = CompactCNN()
                net.load_state_dict(start)
                w0 = [p.detach().clone() for p in net.parameters()]
                opt = torch.optim.Adam(net.parameters(), lr=lr)
                for _ in range(20):
                    opt.zero_grad()
                    (net(img) @ head_w.T - target).norm(dim=1).mean().backward()
                    opt.step()
                with torch.no_grad():
                    loss[lr] = (net(img) @ head_w.T - target).norm(dim=1).mean().item()
                moved[lr] = (sum(((p.detach() - q) ** 2).sum() for p, q in zip(net.parameters(), w0))
                             / sum((q ** 2).sum() for q in w0)).sqrt().item()
    finally:
        torch.set_num_threads(threads)
    holds = {"preserve": moved[1e-5] < 0.01 and moved[1e-3] > 10 * moved[1e-5],
             "diverge": not math.isfinite(loss[1e-3]), "speed": loss[1e-5] < loss[1e-3]}
    if holds[a]:
        return None
    if a == "diverge":
        return ("Adam's step is about one lr whatever the size of the gradient: at 1e-3 the loss stays finite "
                "(the cpu preset trains at 1e-3)")
    if a == "speed":
        return "a smaller step needs more steps, not fewer: after the same 20 steps the loss at 1e-5 has moved less"
    return "compare how far the weights move away from the pretrained ones at each lr"


# -- 04 Siamese network --


@register("04.1", "04_siamese_network", "value",
          "The number of parameters of a ResNet18 model's RPRU (D = 512, hidden 1024), counted by hand.")
def _check_04_1(answer: Any) -> Optional[str]:
    from rgsiam.model import PoseRegressionUnit, count_parameters

    ref = count_parameters(PoseRegressionUnit(2 * 512))
    a = _number(answer)
    if a == ref:
        return None
    if a == count_parameters(PoseRegressionUnit(512)):
        return "the RPRU sees the concatenation [f, f_ref]: 2D = 1024 inputs, not D"
    if a == 2 * 512 * 1024 + 1024 * 3 + 1024 * 4:
        return "the biases are missing (each FC layer has one per output)"
    return "FC(2D, 1024) + FC(1024, 3) + FC(1024, 4), each with its biases"


@register("04.2", "04_siamese_network", "value",
          "Parameters of the ResNet50 model if the twins did not share weights (two backbones, two GPRUs, one RPRU).")
def _check_04_2(answer: Any) -> Optional[str]:
    from rgsiam.model import SiameseNet, count_parameters

    m = SiameseNet("resnet50")
    shared = count_parameters(m)
    ref = shared + count_parameters(m.backbone) + count_parameters(m.gpru)
    a = _number(answer)
    if a == ref:
        return None
    if a == shared:
        return "that is the shared model: without sharing, the backbone and the GPRU exist twice"
    if a == 2 * shared:
        return "the RPRU would still exist once: only the backbone and the GPRU are duplicated"
    if a == shared + count_parameters(m.backbone):
        return "the GPRU runs on each stream too: it would be duplicated as well"
    return "shared model + one more backbone + one more GPRU (use the table's counts)"


@register("04.3", "04_siamese_network", "value",
          "With a triplet model(img, img_ref, img_neg) and B = 2, the batch size the backbone sees.")
def _check_04_3(answer: Any) -> Optional[str]:
    import torch

    from rgsiam.model import SiameseNet

    m = SiameseNet("compact").eval()
    seen = []
    h = m.backbone.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
    img = torch.zeros(2, 3, 32, 32)
    with torch.no_grad():
        m(img, img, img)
    h.remove()
    ref = sum(seen)
    a = _number(answer)
    if a == ref:
        return None
    if a == 2:
        return "B = 2 is each stream's batch; the streams go through the backbone together"
    if a == 4:
        return "a triplet has three streams, not two"
    return "one backbone call on the three streams' images concatenated"


# -- 05 relative pose loss --


@register("05.1", "05_relative_pose_loss", "value",
          "L_Cx for predictions x_hat = x + d, x_ref_hat = x_ref + d (constant d, exact orientations).")
def _check_05_1(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    q, q_ref = _rand_quats(3, 51), _rand_quats(3, 52)
    g = torch.Generator().manual_seed(51)
    x, x_ref = torch.randn(len(q), 3, generator=g, dtype=torch.float64), torch.randn(len(q), 3, generator=g, dtype=torch.float64)
    d = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    x_rel, q_rel = G.relative_pose(x, q, x_ref, q_ref)
    ref = L.relative_pose_loss(x + d, q, x_ref + d, q_ref, x_rel, q_rel)[0].item()
    a = _number(answer)
    if _close(a, ref, 1e-6):
        return None
    if _close(a, d.norm().item(), 1e-3) or _close(a, 2 * d.norm().item(), 1e-3):
        return "the offset is common to both predictions: (x + d) - (x_ref + d) = x - x_ref"
    return "write x_rel_hat = x_hat - x_ref_hat with the offsets and compare it with x_rel"


@register("05.2", "05_relative_pose_loss", "value",
          "With q_ref_hat exact and q_hat off by 7°, by how many degrees is q_rel_hat off?")
def _check_05_2(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G

    q, q_ref = _rand_quats(4, 53), _rand_quats(4, 54)
    err = G.axis_angle_to_quat(torch.tensor([0.3, -0.5, 0.2], dtype=torch.float64) / math.sqrt(0.38) * math.radians(7))
    _, q_rel = G.relative_pose(torch.zeros(len(q), 3), q, torch.zeros(len(q), 3), q_ref)
    _, q_rel_hat = G.relative_pose(torch.zeros(len(q), 3), G.qmul(q, err), torch.zeros(len(q), 3), q_ref)
    ref = G.rotation_error_deg(q_rel_hat, q_rel)
    a = _number(answer)
    if torch.allclose(ref, torch.full_like(ref, a), atol=1e-2):
        return None
    if _close(a, 14.0, 0.05) or _close(a, 3.5, 0.05):
        return "conj(q_ref) multiplies both q and q_hat the same way: the error is neither doubled nor halved"
    return "q_rel_hat and q_rel differ by the same rotation as q_hat and q"


@register("05.3", "05_relative_pose_loss", "choice",
          "True or False: rotating both predictions in the camera frame (q -> q r) leaves L_Cq unchanged in general.")
def _check_05_3(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    if not isinstance(answer, bool):
        return "answer True or False"
    q, q_ref = _rand_quats(6, 55), _rand_quats(6, 56)
    g = torch.Generator().manual_seed(55)
    qp = q + 0.1 * torch.randn(q.shape, generator=g, dtype=torch.float64)
    qrp = q_ref + 0.1 * torch.randn(q.shape, generator=g, dtype=torch.float64)
    r = G.qnormalize(torch.tensor([0.9, 0.2, -0.3, 0.1], dtype=torch.float64))
    z = torch.zeros(len(q), 3, dtype=torch.float64)
    _, q_rel = G.relative_pose(z, q, z, q_ref)
    cq0 = L.relative_pose_loss(z, qp, z, qrp, z, q_rel)[1]
    cq1 = L.relative_pose_loss(z, G.qmul(G.qnormalize(qp), r), z, G.qmul(G.qnormalize(qrp), r), z, q_rel)[1]
    ref = bool(abs(cq1 - cq0) < 1e-9)
    if answer == ref:
        return None
    return ("conj(q_ref r) (q r) = conj(r) q_rel r: same angle, rotated axis; L_Cq compares components, not angles"
            if answer else "try it: a common world rotation r q cancels in conj(r q_ref) (r q); a camera-frame one does not")


@register("05.4", "05_relative_pose_loss", "implement",
          "Write relative_pose(x, q, x_ref, q_ref) -> (x_rel, q_rel): eqs. e:rel_pos and e:rel_ort, q_rel on w >= 0.")
def _check_05_4(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    if not callable(fn):
        return "the answer is a function: def relative_pose(x, q, x_ref, q_ref): ... returning (x_rel, q_rel)"
    q, q_ref = _rand_quats(7, 57), _rand_quats(7, 58)
    q_ref[-1] = -q[-1]  # antipodal pair: the product is -identity, which the hemisphere w >= 0 makes identity
    g = torch.Generator().manual_seed(57)
    x, x_ref = torch.randn(len(q), 3, generator=g, dtype=torch.float64), torch.randn(len(q), 3, generator=g, dtype=torch.float64)
    rx, rq = G.relative_pose(x, q, x_ref, q_ref)
    out = _as_tuple(fn(x, q, x_ref, q_ref), 2, "relative_pose")
    ox, oq = _tensor_like(out[0], rx.shape, "x_rel"), _tensor_like(out[1], rq.shape, "q_rel")
    if not torch.allclose(ox, rx, atol=1e-9):
        if torch.allclose(ox, -rx, atol=1e-9):
            return "x_rel has the wrong sign: eq. e:rel_pos is x - x_ref"
        return "x_rel is wrong: eq. e:rel_pos is x - x_ref, in world coordinates"
    if not torch.allclose(oq, rq, atol=1e-9):
        if torch.allclose(oq, G.qmul(q, G.qconj(q_ref)), atol=1e-9):
            return "that is q * conj(q_ref): the order is wrong, eq. e:rel_ort is conj(q_ref) * q"
        if torch.allclose(oq, G.qmul(G.qconj(q), q_ref), atol=1e-9):
            return "that is conj(q) * q_ref, the inverse: eq. e:rel_ort conjugates the reference"
        if torch.allclose(oq, G.qmul(q_ref, q), atol=1e-9):
            return "the conjugate of q_ref is missing: eq. e:rel_ort is conj(q_ref) * q"
        if torch.allclose(oq, G.qmul(G.qconj(q_ref), q), atol=1e-9):
            return "the right product, but put q_rel on the hemisphere w >= 0 (G.qhemisphere), like every label"
        return "q_rel is wrong: eq. e:rel_ort is the Hamilton product conj(q_ref) * q"
    return _gradcheck(lambda a, b, c, d: torch.cat(fn(a, b, c, d), -1), (x[:3], q[:3], x_ref[:3], q_ref[:3]))


_SIGN_HINT = ("q and -q are one rotation, and q_rel_hat, q_rel can lie on opposite sides of w = 0 (rotations near "
              "180°): take min(||q_rel_hat - q_rel||, ||q_rel_hat + q_rel||) (G.quat_distance)")


@register("05.5", "05_relative_pose_loss", "implement",
          "Write rel_loss(x_pred, q_pred, x_ref_pred, q_ref_pred, x_rel, q_rel) -> (L_Cx, L_Cq) (RelLoss, sign-invariant).")
def _check_05_5(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    if not callable(fn):
        return "the answer is a function: def rel_loss(x_pred, q_pred, x_ref_pred, q_ref_pred, x_rel, q_rel): ..."
    q, q_ref = _rand_quats(7, 59), _rand_quats(7, 60)
    n = len(q)
    g = torch.Generator().manual_seed(59)
    x, x_ref = torch.randn(n, 3, generator=g, dtype=torch.float64), torch.randn(n, 3, generator=g, dtype=torch.float64)
    x_rel, q_rel = G.relative_pose(x, q, x_ref, q_ref)
    xp, xrp = x + 0.3 * torch.randn(n, 3, generator=g, dtype=torch.float64), x_ref + 0.3 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    qp = 1.8 * (q + 0.2 * torch.randn(n, 4, generator=g, dtype=torch.float64))
    qrp = 0.6 * (q_ref + 0.2 * torch.randn(n, 4, generator=g, dtype=torch.float64))
    ref = L.relative_pose_loss(xp, qp, xrp, qrp, x_rel, q_rel)
    out = _as_tuple(fn(xp, qp, xrp, qrp, x_rel, q_rel), 2, "rel_loss")
    lx, lq = (_tensor_like(t, (), "each loss") for t in out)
    if not torch.allclose(lx, ref[0], atol=1e-8):
        if torch.allclose(lx, (xp - xrp - x_rel).norm(dim=-1).sum(), atol=1e-8):
            return "L_Cx is summed over the batch: take the mean"
        return "L_Cx is wrong: the mean of ||(x_pred - x_ref_pred) - x_rel||"
    if not torch.allclose(lq, ref[1], atol=1e-8):
        raw = G.qmul(G.qconj(qrp), qp)
        if torch.allclose(lq, (raw - q_rel).norm(dim=-1).mean(), atol=1e-8):
            return "the predicted quaternions are used raw: normalise q_pred and q_ref_pred before eq. e:rel_ort"
        un = G.qnormalize
        if torch.allclose(lq, (G.qmul(un(qp), G.qconj(un(qrp))) - q_rel).norm(dim=-1).mean(), atol=1e-8):
            return "q_pred * conj(q_ref_pred) is the wrong order: eq. e:rel_ort is conj(q_ref) * q"
        _, literal = G.relative_pose(xp, un(qp), xrp, un(qrp))
        if torch.allclose(lq, (literal - q_rel).norm(dim=-1).mean(), atol=1e-8):
            return _SIGN_HINT
        return ("L_Cq is wrong: the mean of min(||q_rel_hat - q_rel||, ||q_rel_hat + q_rel||), q_rel_hat = "
                "conj(q_ref_hat) q_hat of the normalised predictions")
    return _gradcheck(lambda a, b, c, d: torch.stack(fn(a, b, c, d, x_rel[:3], q_rel[:3])),
                      (xp[:3], qp[:3], xrp[:3], qrp[:3]))


# ---- notebooks 06-10 ----
# Names of this section start with ``_late_`` so that they never shadow a helper of the section above.
# Imports are local to each helper: ``import rgsiam.exercises`` stays cheap and loads torch only when checking.


def _late_number(answer: Any) -> Optional[float]:
    """``answer`` as a float (int, float, numpy scalar, one-element tensor), or None if it is not a number."""
    if isinstance(answer, bool):
        return None
    try:
        import torch

        if isinstance(answer, torch.Tensor):
            return float(answer.item()) if answer.numel() == 1 else None
        return float(answer)
    except (TypeError, ValueError):
        return None


def _late_close(a: Optional[float], b: float, rtol: float = 1e-3, atol: float = 1e-6) -> bool:
    return a is not None and abs(a - b) <= atol + rtol * abs(b)


def _late_text(answer: Any) -> Optional[str]:
    """A choice answer as lower-case text without spaces, or None if it is not a string."""
    return "".join(answer.lower().split()) if isinstance(answer, str) else None


def _late_scalar(out: Any, name: str) -> Any:
    """``out`` as a 0-dim float64 tensor; raise ValueError with a one-line reason otherwise."""
    import torch

    if not isinstance(out, torch.Tensor):
        raise ValueError(f"{name} must return a torch tensor (keep the computation in torch), got {type(out).__name__}")
    if out.numel() != 1:
        raise ValueError(f"{name} must return a scalar (sum over the batch), got shape {tuple(out.shape)}")
    return out.reshape(()).double()


def _late_gen(seed: int) -> Any:
    import torch

    return torch.Generator().manual_seed(seed)


def _late_unit_quats(n: int, g: Any) -> Any:
    import torch

    from .geometry import qhemisphere, qnormalize

    return qhemisphere(qnormalize(torch.randn(n, 4, generator=g, dtype=torch.float64)))


_LATE_NO_GRAD = "your result has no gradient: keep the whole computation in torch (no .item(), numpy or detach)"
_LATE_NAN_GRAD = ("the gradient is not finite at a zero distance: the derivative of sqrt at 0 is infinite; "
                  "torch.linalg.vector_norm has gradient 0 there")


def _late_grad_hint(fn: Callable, *inputs: Any) -> Optional[str]:
    """None if ``fn(*inputs)`` has a finite gradient with respect to every input, else a one-line hint."""
    import torch

    leaves = [t.detach().clone().requires_grad_(True) for t in inputs]
    out = fn(*leaves)
    if not isinstance(out, torch.Tensor) or not out.requires_grad:
        return _LATE_NO_GRAD
    grads = torch.autograd.grad(out, leaves, allow_unused=True)
    return None if all(gr is None or bool(torch.isfinite(gr).all()) for gr in grads) else _LATE_NAN_GRAD


def _late_gradcheck(fn: Callable, *inputs: Any) -> bool:
    import torch

    leaves = [t.detach().clone().requires_grad_(True) for t in inputs]
    try:
        return bool(torch.autograd.gradcheck(fn, leaves, eps=1e-6, atol=1e-5, raise_exception=False))
    except RuntimeError:  # e.g. a result that does not depend on the inputs through autograd
        return False


def _late_first_match(value: float, candidates: list, rtol: float = 1e-7) -> Optional[str]:
    """The hint of the first (reference value, hint) candidate that ``value`` matches, else None."""
    for ref, hint in candidates:
        if abs(value - ref) <= 1e-9 + rtol * abs(ref):
            return hint
    return None


# 06: RelRLoss ---------------------------------------------------------------------------------------------


@register("06.1", "06_relative_regression_loss", "value",
          "How many inputs does the RPRU's first layer have with the paper's ResNet50 backbone?")
def _check_06_1(answer: Any) -> Optional[str]:
    import torch

    from .model import SiameseNet

    with torch.device("meta"):  # the reference network, built without allocating its weights
        net = SiameseNet("resnet50")
    d, want = net.feat_dim, net.rpru.fc.in_features
    v = _late_number(answer)
    if v is None:
        return "give a whole number (the length of the RPRU's input vector)"
    if v == want:
        return None
    if v == d:
        return f"{d} is one image's feature; the RPRU reads the two features of the pair, concatenated"
    if v == 1024:
        return "1024 is the width of the RPRU's hidden layer, its output; the question asks for its input"
    return "the RPRU's input is [f, f_ref]: count the numbers in both ResNet50 features"


@register("06.2", "06_relative_regression_loss", "choice",
          "Which parameter groups does RelRLoss (L_R) send a gradient to? 'backbone', 'backbone+gpru', "
          "'backbone+rpru' or 'gpru+rpru'")
def _check_06_2(answer: Any) -> Optional[str]:
    import torch

    from .losses import relative_regression_loss
    from .model import SiameseNet

    options = ("backbone", "backbone+gpru", "backbone+rpru", "gpru+rpru")
    a = _late_text(answer)
    if a not in options:
        return f"answer with one of {', '.join(repr(o) for o in options)}"
    with torch.random.fork_rng(devices=[]):  # leave the student's random state as it was
        torch.manual_seed(0)
        model = SiameseNet("compact").eval()  # the reference: which groups get a gradient on a random pair batch
    img, img_ref = torch.rand(2, 3, 32, 32, generator=_late_gen(6)), torch.rand(2, 3, 32, 32, generator=_late_gen(7))
    out = model(img, img_ref)
    lx, lq = relative_regression_loss(out.x_rel, out.q_rel, torch.zeros(2, 3), torch.tensor([[1.0, 0, 0, 0]] * 2))
    (lx + lq).backward()
    got = [p for p in ("backbone", "gpru", "rpru")
           if any(w.grad is not None and bool(w.grad.abs().sum() > 0) for w in getattr(model, p).parameters())]
    if a == "+".join(got):
        return None
    if "gpru" in a:
        return "L_R is computed from the RPRU's output only: follow the graph back, does it pass through the GPRU?"
    return "the RPRU reads the backbone's features, so its gradient goes on into the backbone"


@register("06.3", "06_relative_regression_loss", "implement",
          "Write rel_r_loss(x_rel_pred, q_rel_pred, x_rel, q_rel) -> (L_Rx, L_Rq), "
          "eqs. direc_rel_pos_loss and direc_rel_ort_loss")
def _check_06_3(fn: Any) -> Optional[str]:
    import torch

    from .geometry import qnormalize
    from .losses import relative_regression_loss as ref_fn

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for seed, scale in ((0, 3.0), (1, 0.2)):
        g = _late_gen(seed)
        x_rel = 0.3 * torch.randn(5, 3, generator=g, dtype=torch.float64)
        q_rel = _late_unit_quats(5, g)
        x_pred = x_rel + 0.2 * torch.randn(5, 3, generator=g, dtype=torch.float64)
        q_pred = scale * (q_rel + 0.3 * torch.randn(5, 4, generator=g, dtype=torch.float64))  # raw, not unit
        x_pred[0], q_pred[0] = x_rel[0], scale * q_rel[0]  # an exact prediction: zero distances
        q_pred[1] = -scale * q_rel[1]  # the same rotation with the other sign: zero in the sign-invariant L_Rq
        out = fn(x_pred, q_pred, x_rel, q_rel)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            return "return a pair (L_Rx, L_Rq)"
        lx, lq = _late_scalar(out[0], "L_Rx"), _late_scalar(out[1], "L_Rq")
        rx, rq = ref_fn(x_pred, q_pred, x_rel, q_rel)
        dx, dq = (x_rel - x_pred).norm(dim=1), (q_rel - qnormalize(q_pred)).norm(dim=1)
        if abs(lx - rq) < 1e-9 and abs(lq - rx) < 1e-9:
            return "the two losses are swapped: return (L_Rx, L_Rq), position first"
        if not torch.allclose(lx, rx, rtol=1e-6, atol=1e-9):
            return _late_first_match(float(lx), [
                (0.0, "L_Rx is 0: compute the distance ||x_rel - x_rel_pred|| for each pair"),
                (float(dx.sum()), "L_Rx is summed over the batch; the module averages it (mean over pairs)"),
                (float(dx.pow(2).mean()), "L_Rx uses the L2 norm itself, not its square"),
                (float((x_rel - x_pred).norm()), "take the norm per pair (dim=1), then the mean over the batch"),
            ]) or "L_Rx differs from mean_n ||x_rel - x_rel_pred||_2 on a random batch"
        if not torch.allclose(lq, rq, rtol=1e-6, atol=1e-9):
            return _late_first_match(float(lq), [
                (0.0, "L_Rq is 0: compute ||q_rel - q_rel_pred / ||q_rel_pred|| || for each pair"),
                (float(dq.mean()), "q and -q are one rotation: take the smaller of the distances to q_rel and "
                                   "-q_rel for each pair (pair 1 is predicted with the other sign)"),
                (float((q_rel - q_pred).norm(dim=1).mean()),
                 "normalise the predicted quaternion first: the RPRU outputs a raw 4-vector, not a unit quaternion"),
                (float(dq.sum()), "L_Rq is summed over the batch; the module averages it (mean over pairs)"),
                (float(dq.pow(2).mean()), "L_Rq uses the L2 norm itself, not its square"),
            ]) or "L_Rq differs from mean_n min(||q_rel -+ q_rel_pred/||q_rel_pred|| ||_2) on a random batch"
    g = _late_gen(2)
    x_rel, q_rel = torch.randn(4, 3, generator=g, dtype=torch.float64), _late_unit_quats(4, g)
    x_pred = x_rel + torch.randn(4, 3, generator=g, dtype=torch.float64)
    q_pred = 2.0 * (q_rel + 0.5 * torch.randn(4, 4, generator=g, dtype=torch.float64))
    hint = _late_grad_hint(lambda a, b: sum(fn(a, b, x_rel, q_rel)), x_rel, q_rel)  # exact: zero distances
    if hint:
        return hint
    if not _late_gradcheck(lambda a, b: sum(fn(a, b, x_rel, q_rel)), x_pred, q_pred):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("06.4", "06_relative_regression_loss", "choice",
          "The pair (cur, ref) has relative pose (x_rel, q_rel). What is the relative pose of the swapped pair "
          "(ref, cur)? 'a': (-x_rel, conj(q_rel)), 'b': (x_rel, conj(q_rel)), 'c': (-x_rel, q_rel), 'd': (x_rel, q_rel)")
def _check_06_4(answer: Any) -> Optional[str]:
    import torch

    from .geometry import qconj, quat_distance, relative_pose

    a = _late_text(answer)
    if a not in ("a", "b", "c", "d"):
        return "answer with one letter: 'a', 'b', 'c' or 'd'"
    g = _late_gen(4)
    x, x_ref = torch.randn(6, 3, generator=g, dtype=torch.float64), torch.randn(6, 3, generator=g, dtype=torch.float64)
    q, q_ref = _late_unit_quats(6, g), _late_unit_quats(6, g)
    x_rel, q_rel = relative_pose(x, q, x_ref, q_ref)
    x_sw, q_sw = relative_pose(x_ref, q_ref, x, q)  # the reference: eqs. e:rel_pos, e:rel_ort on the swapped pair
    options = {"a": (-x_rel, qconj(q_rel)), "b": (x_rel, qconj(q_rel)), "c": (-x_rel, q_rel), "d": (x_rel, q_rel)}
    xo, qo = options[a]
    same_q = bool((quat_distance(qo, q_sw) < 1e-9).all())  # q and -q are one rotation
    if torch.allclose(xo, x_sw) and same_q:
        return None
    if not torch.allclose(xo, x_sw):
        return "x_rel = x - x_ref: swapping the two images swaps the terms of the difference"
    return "q_rel = conj(q_ref) q: swapping gives conj(q) q_ref, which is conj(q_rel) (the inverse rotation)"


# 07: MDLoss and the metric baselines -----------------------------------------------------------------------


def _late_md_batch(seed: int) -> tuple:
    """A float64 batch for MDLoss: some pairs inside their margin, some outside, an antipodal reference
    quaternion (d_q = 0), a nearly antipodal one (d_q small, literal ||q - q_ref|| near 2), identical features."""
    import torch

    from .geometry import qnormalize

    g = _late_gen(seed)
    B, D = 8, 5
    f = torch.randn(B, D, generator=g, dtype=torch.float64)
    step = torch.randn(B, D, generator=g, dtype=torch.float64)
    step[:4] *= 0.05  # close features: inside the margin
    step[4:] *= 5.0   # far features: outside the margin, the hinge is 0
    f_ref = f + step
    f_ref[1] = f[1]   # identical features: d = 0
    x = torch.randn(B, 3, generator=g, dtype=torch.float64)
    x_ref = x + 0.3 * torch.randn(B, 3, generator=g, dtype=torch.float64)
    q = _late_unit_quats(B, g)
    q_ref = qnormalize(q + 0.2 * torch.randn(B, 4, generator=g, dtype=torch.float64))
    q_ref[0] = -q[0]                                                              # antipodal: the same rotation
    q_ref[2] = -qnormalize(q[2] + 0.02 * torch.randn(4, generator=g, dtype=torch.float64))  # nearly antipodal
    return f, f_ref, x, q, x_ref, q_ref


@register("07.1", "07_metric_distance_loss", "implement",
          "Write md_loss(f, f_ref, x, q, x_ref, q_ref, alpha=10.0), eq. e:metric_distance_loss, "
          "with the sign-invariant d_q")
def _check_07_1(fn: Any) -> Optional[str]:
    import torch

    from .losses import metric_distance_loss as ref_fn

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for seed, alpha in ((0, 10.0), (1, 3.0)):
        f, f_ref, x, q, x_ref, q_ref = _late_md_batch(seed)
        got = _late_scalar(fn(f, f_ref, x, q, x_ref, q_ref, alpha), "metric_distance_loss")
        want = ref_fn(f, f_ref, x, q, x_ref, q_ref, alpha=alpha)
        if torch.allclose(got, want, rtol=1e-6, atol=1e-12):
            continue
        n = f.shape[0]
        d = (f - f_ref).norm(dim=1)
        d_x = (x - x_ref).norm(dim=1)
        d_q = torch.minimum((q - q_ref).norm(dim=1), (q + q_ref).norm(dim=1))
        lit = (q - q_ref).norm(dim=1)
        m = d_x + alpha * d_q
        h = torch.clamp(m - d, min=0)
        return _late_first_match(float(got), [
            (0.0, "your loss is 0, but some pairs have features closer than their margin d_x + alpha d_q"),
            (float(h.pow(2).mean()), "the paper divides the sum by 2N: the mean is twice too large"),
            (float(h.pow(2).sum()), "divide the sum of squared hinges by 2N"),
            (float(h.pow(2).sum() / n), "divide by 2N, not by N"),
            (float(h.sum() / (2 * n)), "square the hinge: max(d_x + alpha d_q - d, 0)^2"),
            (float((m - d).pow(2).sum() / (2 * n)),
             "pairs whose features are already further apart than the margin must add 0: clamp at 0 first"),
            (float(torch.clamp(d - m, min=0).pow(2).sum() / (2 * n)),
             "wrong sign: the hinge is max(margin - d, 0), it acts on pairs whose features are too close"),
            (float(torch.clamp(d_x + alpha * lit - d, min=0).pow(2).sum() / (2 * n)),
             "q and -q are one rotation: d_q = min(||q - q_ref||, ||q + q_ref||) (see geometry.quat_distance)"),
            (float(torch.clamp(d_x + 10.0 * d_q - d, min=0).pow(2).sum() / (2 * n)),
             "use the alpha argument; you kept alpha = 10"),
        ]) or "your value differs from 1/(2N) sum max(d_x + alpha d_q - d, 0)^2 on a random batch"
    f, f_ref, x, q, x_ref, q_ref = _late_md_batch(0)
    try:
        default = _late_scalar(fn(f, f_ref, x, q, x_ref, q_ref), "metric_distance_loss")
    except TypeError:
        return "give alpha a default value of 10.0 (the paper's)"
    if not torch.allclose(default, ref_fn(f, f_ref, x, q, x_ref, q_ref), rtol=1e-6, atol=1e-12):
        return "the default alpha must be 10.0 (the paper's)"
    hint = _late_grad_hint(lambda a, b: fn(a, b, x, q, x_ref, q_ref), f, f_ref)  # row 1 has d = 0
    if hint:
        return hint
    f_ref = f_ref.clone()
    f_ref[1] = f[1] + 0.03  # gradcheck away from d = 0
    if not _late_gradcheck(lambda a, b: fn(a, b, x, q, x_ref, q_ref), f, f_ref):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("07.2", "07_metric_distance_loss", "implement",
          "Write triplet(f_a, f_p, f_n, margin=1e-3), eq. triplet: squared distances, summed over the batch")
def _check_07_2(fn: Any) -> Optional[str]:
    import torch

    from .losses import triplet_loss as ref_fn

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for seed, margin in ((0, 0.5), (1, 2.0)):
        g = _late_gen(10 + seed)
        f_a = torch.randn(8, 4, generator=g, dtype=torch.float64)
        f_p = f_a + 0.7 * torch.randn(8, 4, generator=g, dtype=torch.float64)
        f_n = f_a + 0.7 * torch.randn(8, 4, generator=g, dtype=torch.float64)
        got = _late_scalar(fn(f_a, f_p, f_n, margin), "triplet_loss")
        want = ref_fn(f_a, f_p, f_n, margin=margin)
        if torch.allclose(got, want, rtol=1e-6, atol=1e-12):
            continue
        pos2, neg2 = (f_a - f_p).pow(2).sum(1), (f_a - f_n).pow(2).sum(1)
        pos, neg = pos2.sqrt(), neg2.sqrt()
        return _late_first_match(float(got), [
            (0.0, "your loss is 0, but some triplets have the negative closer than the positive plus the margin"),
            (float(torch.clamp(pos2 - neg2 + margin, min=0).mean()), "eq. triplet sums over the batch; you averaged"),
            (float(torch.clamp(pos - neg + margin, min=0).sum()),
             "eq. triplet uses squared distances ||f_a - f_p||^2, not the distances"),
            (float((pos2 - neg2 + margin).sum()), "keep the hinge [.]_+: satisfied triplets add 0"),
            (float(torch.clamp(neg2 - pos2 + margin, min=0).sum()),
             "wrong sign: the positive (the reference) should be the closer one, [d_p^2 - d_n^2 + m]_+"),
            (float(torch.clamp(pos2 - neg2 + 1e-3, min=0).sum()), "use the margin argument"),
        ]) or "your value differs from sum_n [||f_a - f_p||^2 - ||f_a - f_n||^2 + m]_+ on a random batch"
    g = _late_gen(12)
    f_a = torch.randn(6, 4, generator=g, dtype=torch.float64)
    f_p, f_n = f_a + torch.randn(6, 4, generator=g, dtype=torch.float64), f_a + torch.randn(6, 4, generator=g, dtype=torch.float64)
    if not _late_gradcheck(lambda a, p, n_: fn(a, p, n_, 0.1), f_a, f_p, f_n):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("07.3", "07_metric_distance_loss", "value",
          "Duplicate every sample of a batch (the batch doubles, the per-sample values stay): by what factor do "
          "the triplet loss and MDLoss change? Answer (triplet, MDLoss)")
def _check_07_3(answer: Any) -> Optional[str]:
    import torch

    from .losses import metric_distance_loss, triplet_loss

    if not isinstance(answer, (tuple, list)) or len(answer) != 2:
        return "answer with a pair of numbers: (factor for the triplet loss, factor for MDLoss)"
    t, m = _late_number(answer[0]), _late_number(answer[1])
    if t is None or m is None:
        return "both factors must be numbers"
    f, f_ref, x, q, x_ref, q_ref = _late_md_batch(3)
    def dbl(*ts):
        return [torch.cat([a, a]) for a in ts]
    r_t = float(triplet_loss(*dbl(f, f_ref, x.new_zeros(f.shape)), margin=1.0) / triplet_loss(f, f_ref, x.new_zeros(f.shape), margin=1.0))
    r_m = float(metric_distance_loss(*dbl(f, f_ref, x, q, x_ref, q_ref)) / metric_distance_loss(f, f_ref, x, q, x_ref, q_ref))
    ok_t, ok_m = _late_close(t, r_t), _late_close(m, r_m)
    if ok_t and ok_m:
        return None
    if not ok_t:
        return "the triplet loss is a plain sum over the batch: twice as many equal terms"
    return "MDLoss divides its sum by 2N: the sum and N both double"


@register("07.4", "07_metric_distance_loss", "value",
          "The MDLoss margin d_x + alpha d_q (alpha = 10) of a pair taken 0.1 m apart whose orientations differ "
          "by a 10 degree rotation")
def _check_07_4(answer: Any) -> Optional[str]:
    import math

    import torch

    from .geometry import axis_angle_to_quat, qmul, quat_distance

    v = _late_number(answer)
    if v is None:
        return "give one number (the margin, in the loss's units)"
    theta = math.radians(10.0)
    axis = torch.tensor([0.48, -0.6, 0.64], dtype=torch.float64)  # a unit axis
    q = axis_angle_to_quat(torch.tensor([0.2, 0.1, -0.3], dtype=torch.float64))
    q_ref = qmul(q, axis_angle_to_quat(theta * axis))  # q rotated by a further 10 degrees
    want = 0.1 + 10.0 * float(quat_distance(q, q_ref))  # the reference: 2 sin(theta / 4), from the module
    if _late_close(v, want):
        return None
    return _late_first_match(round(v, 3), [
        (round(0.1 + 10 * theta, 3), "d_q is the distance between the two unit quaternions, not the angle"),
        (round(0.1 + 10 * 10.0, 3), "d_q is the distance between the two unit quaternions, not the angle"),
        (round(0.1 + 10 * 2 * math.sin(theta / 2), 3),
         "the quaternion of a rotation by theta holds cos(theta/2), sin(theta/2): the distance is 2 sin(theta/4)"),
        (round(10 * 2 * math.sin(theta / 4), 3), "add the position part d_x = 0.1 m"),
    ]) or "margin = d_x + alpha ||q - q_ref||; for unit quaternions theta apart ||q - q_ref|| = 2 sin(theta/4)"


# 08: the comprehensive loss ---------------------------------------------------------------------------------


@register("08.1", "08_full_training", "value",
          "At initialisation (s_x = 0, s_q = -3), by what factor does eq. final_loss weight L_q relative to L_x?")
def _check_08_1(answer: Any) -> Optional[str]:
    import torch

    from .losses import LearnedWeighting

    w = LearnedWeighting()  # the paper's initial values
    with torch.no_grad():
        want = float(torch.exp(-w.s_q) / torch.exp(-w.s_x))
    v = _late_number(answer)
    if v is None:
        return "give one number"
    if _late_close(v, want):
        return None
    if _late_close(v, 1 / want):
        return "the inverse: the weight of L_q is exp(-s_q), with s_q = -3"
    if _late_close(v, 3.0):
        return "the weights are exponentials: exp(-s_q) / exp(-s_x)"
    return "L_x is multiplied by exp(-s_x), L_q by exp(-s_q): take the ratio"


@register("08.2", "08_full_training", "value",
          "A loss part has the value L = 0.3 on the training data. Which s minimises L exp(-s) + s?")
def _check_08_2(answer: Any) -> Optional[str]:
    import math

    v = _late_number(answer)
    if v is None:
        return "give one number"
    L = 0.3
    s = [i / 10000 for i in range(-50000, 50001)]  # the reference, found numerically on a grid
    want = min(s, key=lambda t: L * math.exp(-t) + t)
    if abs(v - want) < 2e-3:
        return None
    if abs(v + want) < 2e-3:
        return "the sign: set the derivative -L exp(-s) + 1 to 0"
    if abs(v - L) < 1e-6:
        return "that is L itself; at the optimum exp(s) = L"
    return "set the derivative of L exp(-s) + s to zero and solve for s"


@register("08.3", "08_full_training", "implement",
          "Write comprehensive_loss(L_x, L_q, L_md, s_x, s_q), eq. final_loss")
def _check_08_3(fn: Any) -> Optional[str]:
    import math

    import torch

    from .losses import LearnedWeighting

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for L_x, L_q, L_md, s_x, s_q in ((1.7, 0.3, 0.02, 0.4, -2.5), (0.6, 0.9, 0.5, -1.0, 0.7)):
        t = [torch.tensor(v, dtype=torch.float64) for v in (L_x, L_q, L_md, s_x, s_q)]
        got = _late_scalar(fn(*t), "comprehensive_loss")
        with torch.no_grad():
            want = float(LearnedWeighting(s_x, s_q).double()(t[0], t[1]) + t[2])
        if abs(float(got) - want) < 1e-6:
            continue
        ex, eq = math.exp(-s_x), math.exp(-s_q)
        return _late_first_match(float(got), [
            (L_x * ex + L_q * eq + L_md, "add the regularisers + s_x + s_q: without them s runs to +infinity"),
            (L_x / ex + s_x + L_q / eq + s_q + L_md, "the weights are exp(-s), not exp(s)"),
            (L_x * ex + s_x + L_q * eq + s_q, "add MDLoss, unweighted"),
            ((L_x * ex + s_x + L_q * eq + s_q) + L_md * eq, "MDLoss is added unweighted"),
        ], rtol=1e-6) or "L = L_x exp(-s_x) + s_x + L_q exp(-s_q) + s_q + L_MD"
    args = [torch.tensor(v, dtype=torch.float64) for v in (1.2, 0.4, 0.1, 0.2, -2.0)]
    if not _late_gradcheck(fn, *args):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("08.4", "08_full_training", "choice",
          "Which image transform does testing apply: 'random crop' or 'centre crop'?")
def _check_08_4(answer: Any) -> Optional[str]:
    import torch

    from .data import small_transforms

    a = _late_text(answer)
    if a not in ("randomcrop", "centrecrop", "centercrop"):
        return "answer 'random crop' or 'centre crop'"
    img = torch.rand(3, 48, 64, generator=_late_gen(8))
    tf = small_transforms(32, train=False)
    deterministic = torch.equal(tf(img), tf(img))  # the reference: the test transform gives one answer per image
    if (a != "randomcrop") == deterministic:
        return None
    return "a test image must always give the same prediction: random crops are data augmentation for training"


# 09: ablations ------------------------------------------------------------------------------------------------


@register("09.1", "09_ablations", "value",
          "How many training runs does the suite need for the loss-analysis and reference tables only, on both "
          "scenes with 3 seeds?")
def _check_09_1(answer: Any) -> Optional[str]:
    from .ablate import TABLES, suite_runs

    want = len(suite_runs(["loss", "reference"], ["indoor", "outdoor"], 3))
    v = _late_number(answer)
    if v is None:
        return "give a whole number"
    if v == want:
        return None
    columns = len(TABLES["loss"][2]) + len(TABLES["reference"][2])
    if v == 2 * 3 * columns:
        return "a configuration that appears in both tables is trained once per scene and seed: count unique ones"
    if v * 6 == want or v * 3 == want or v * 2 == want:
        return "multiply the unique configurations by scenes and seeds"
    return "count the unique configurations of the two tables, times 2 scenes, times 3 seeds"


@register("09.2", "09_ablations", "value",
          "In the paper's tab:loss analysis:7Scene, the ratio full model (Ours) / G of the Average median position "
          "errors")
def _check_09_2(answer: Any) -> Optional[str]:
    from .evaluate import PAPER_RESULTS

    t = PAPER_RESULTS["tab:loss analysis:7Scene"]
    want = t["Ours"]["Average"][0] / t["G"]["Average"][0]
    v = _late_number(answer)
    if v is None:
        return "give one number"
    if _late_close(v, want, rtol=2e-3):
        return None
    if _late_close(v, 1 / want, rtol=2e-3):
        return "the other way round: Ours divided by G (below 1 means the full model is better)"
    if _late_close(v, t["Ours"]["Average"][1] / t["G"]["Average"][1], rtol=2e-3):
        return "that is the orientation ratio; the question asks for position (metres)"
    return "read the Average row: Ours' position error divided by G's"


@register("09.3", "09_ablations", "choice",
          "In the paper's tab:dataset_details, which scene has the largest Random GIST distance?")
def _check_09_3(answer: Any) -> Optional[str]:
    from .evaluate import PAPER_RESULTS

    d = PAPER_RESULTS["tab:dataset_details"]
    key = {_late_text(k): k for k in d["Random"]}
    a = _late_text(answer)
    if a not in key:
        return f"answer with a scene name of the table: {', '.join(d['Random'])}"
    best = max(d["Random"], key=d["Random"].get)
    if key[a] == best:
        return None
    if key[a] == max(d["Next"], key=d["Next"].get):
        return "that scene has the largest Next distance; the question asks for the Random column"
    return "compare the Random column of every scene, Cambridge's included"


@register("09.4", "09_ablations", "choice",
          "Which columns of the reference table can reuse the runs of a finished loss-analysis suite in the same "
          "folder? Answer a set of column names")
def _check_09_4(answer: Any) -> Optional[str]:
    from .ablate import TABLES

    names = {c: r.key for c, r, *_ in TABLES["reference"][2]}
    loss_keys = {r.key for _, r, *_ in TABLES["loss"][2]}
    want = {c for c, k in names.items() if k in loss_keys}  # the reference: the same training configuration
    if not isinstance(answer, (set, frozenset, list, tuple)) or not all(isinstance(a, str) for a in answer):
        return f"answer with a set of column names, e.g. {{'{next(iter(names))}'}}"
    got = {a.strip() for a in answer}
    unknown = got - set(names)
    if unknown:
        return f"{', '.join(sorted(unknown))}: not a column of the reference table ({', '.join(names)})"
    if got == want:
        return None
    if want - got:
        return ("a column is reused when its configuration (terms, metric, pairs) is one of the loss table's: "
                "compare Run keys, not names (the full model appears under two names)")
    return "Random pairs are not in the loss-analysis table: that column must be trained"


# 10: GIST ------------------------------------------------------------------------------------------------------


@register("10.1", "10_image_similarity", "value",
          "How long is a GIST descriptor with 3 scales of 6 orientations each on a 2 x 2 grid?")
def _check_10_1(answer: Any) -> Optional[str]:
    import torch

    from .gist import gist

    want = gist(torch.rand(1, 3, 32, 32, generator=_late_gen(10)), size=32, orientations=(6, 6, 6), blocks=2,
                boundary=8).shape[1]
    v = _late_number(answer)
    if v is None:
        return "give a whole number"
    if v == want:
        return None
    if v == 3 * 6:
        return "that is the number of filters; each contributes one number per block of the grid"
    if v == 3 * 6 * 2:
        return "a 2 x 2 grid has 4 blocks"
    return "filters (scales x orientations) times blocks (2 x 2)"


@register("10.2", "10_image_similarity", "choice",
          "In the paper's tab:dataset_details, which dataset has its average Next / Random ratio closer to 1: "
          "'7-Scenes' or 'Cambridge'?")
def _check_10_2(answer: Any) -> Optional[str]:
    from .evaluate import PAPER_RESULTS
    from .suite import PAPER_SCENES

    a = _late_text(answer)
    if a not in ("7-scenes", "7scenes", "cambridge"):
        return "answer '7-Scenes' or 'Cambridge'"
    d = PAPER_RESULTS["tab:dataset_details"]

    def ratio(kind):
        names = PAPER_SCENES[kind]
        return sum(d["Next"][s] for s in names) / sum(d["Random"][s] for s in names)

    closer = "cambridge" if abs(1 - ratio("outdoor")) < abs(1 - ratio("indoor")) else "7scenes"
    if a.replace("-", "") == closer:
        return None
    return "compute Next / Random for each: the ratio closer to 1 means Next pairs are hardly more similar than Random"


@register("10.3", "10_image_similarity", "choice",
          "The GIST distance between an image at 70% exposure and the same image 1.3 times brighter (nothing "
          "saturates): about 0, 0.1 or 1?")
def _check_10_3(answer: Any) -> Optional[str]:
    import torch

    from .gist import gist_distance

    v = _late_number(answer)
    if v not in (0.0, 0.1, 1.0):
        return "answer 0, 0.1 or 1"
    img = torch.rand(1, 3, 40, 40, generator=_late_gen(11))
    img = torch.nn.functional.avg_pool2d(img, 3, stride=1, padding=1)  # some structure at several scales
    dim = 0.7 * img
    d = float(gist_distance(dim, 1.3 * dim, size=32, boundary=8))  # the reference, from the module
    if v == min((0.0, 0.1, 1.0), key=lambda c: abs(c - d)):
        return None
    return "step 1 stretches the intensities to [0, 255]: what happens to a gain that multiplies every pixel?"


@register("10.4", "10_image_similarity", "implement",
          "Write block_energy(resp, blocks=4): (F, S, S) response magnitudes -> (F * blocks^2,) block means in "
          "LMgist's order")
def _check_10_4(fn: Any) -> Optional[str]:
    import torch

    from .gist import _block_weights

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for S, blocks in ((16, 4), (10, 3)):
        resp = torch.rand(3, S, S, generator=_late_gen(S), dtype=torch.float64)
        P = _block_weights(S, blocks).double()  # (blocks, S): LMgist's downN averaging weights
        grid = P @ resp @ P.T  # (F, row block, column block)
        want = grid.transpose(-1, -2).reshape(-1)  # per filter, column by column (MATLAB's order)
        got = fn(resp, blocks)
        if not isinstance(got, torch.Tensor) or got.shape != want.shape:
            return f"return a 1-d tensor of F * blocks^2 = {want.numel()} numbers"
        got = got.double()
        if torch.allclose(got, want, atol=1e-9):
            continue
        if torch.allclose(got, grid.reshape(-1), atol=1e-9):
            return "row by row: LMgist (MATLAB) lists the blocks column by column within each filter"
        if torch.allclose(got.sort().values, want.sort().values, atol=1e-9):
            return "the right numbers in the wrong order: filter by filter, and within a filter column by column"
        if S == 10:
            return "with S not divisible by blocks, block k spans floor(linspace(0, S, blocks + 1)) [k : k + 1]"
        return "each number is the mean of one response map over one block of the grid"
    return None
