"""Helpers the exercise checks share: tolerant number parsing, fixed seeded inputs, comparing a student's
function with the module's (values in float64, gradients by ``gradcheck``).

The checks of notebooks 01-05 use the first group; those of 06-10 also the names that start with ``_late_``,
thin variants that answer None or False where the first group raises or returns a hint. Imports of torch and rgsiam
are local to each helper: ``import rgsiam.exercises`` stays cheap and loads torch only when checking.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

from .core import AnswerFormatError, _one_line

# ---- notebooks 01-05 ----


def _number(answer: Any) -> float:
    """``answer`` as a float (a number, a 0-d tensor or array); AnswerFormatError (a ValueError) with a one-line
    message otherwise. A string is refused although ``float`` would read it: the answer is a number."""
    if isinstance(answer, bool):
        raise AnswerFormatError("expected a number, got True/False")
    if isinstance(answer, (str, bytes)):
        tail = ": write the number without quotes" if _numeric_text(answer) else ""
        raise AnswerFormatError(f"expected a number, got the string {answer!r:.40}{tail}")
    try:
        return float(answer)
    except (TypeError, ValueError):
        raise AnswerFormatError(f"expected a number, got {type(answer).__name__} {answer!r:.40}") from None


def _numeric_text(answer: Any) -> bool:
    """Whether ``answer`` is a string (or bytes) that ``float`` reads, such as ``"104.5"``."""
    try:
        float(answer)
    except (TypeError, ValueError):
        return False
    return isinstance(answer, (str, bytes))


def _numbers(answer: Any, n: int) -> list[float]:
    """``answer`` as ``n`` floats (a tuple, list, tensor or array of length ``n``); AnswerFormatError otherwise."""
    if isinstance(answer, (str, bytes)):
        raise AnswerFormatError(f"expected {n} numbers, got the string {answer!r:.40}")
    try:
        values = [_number(v) for v in (answer.tolist() if hasattr(answer, "tolist") else answer)]
    except (TypeError, AnswerFormatError):
        raise AnswerFormatError(f"expected {n} numbers, got {type(answer).__name__} {answer!r:.40}") from None
    if len(values) != n:
        raise AnswerFormatError(f"expected {n} numbers, got {len(values)}")
    return values


def _close(a: float, b: float, tol: float) -> bool:
    return abs(a - b) <= tol


def _near_miss(value: Optional[float], ref: float, precision: str) -> Optional[str]:
    """The hint for an answer within 2 % of ``ref`` that the check's tolerance refuses: most likely the right
    answer rounded too early, not a wrong idea, so it says so instead of re-explaining the concept. Checks call it
    after their hints for known wrong answers. ``precision``: what the exercise asks for ("three decimals")."""
    if value is not None and abs(value - ref) <= 0.02 * abs(ref):
        return (f"close: within 2 % of the answer, but not within the check's precision ({precision}, rounded "
                "correctly): keep every digit of the intermediate values and round only at the end")
    return None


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
        raise AnswerFormatError(f"{what} must return a tuple of {n} tensors, got {type(out).__name__}")
    return tuple(out)


def _tensor_like(out: Any, shape: tuple, what: str):
    """``out`` if it is a float64 tensor of ``shape`` (the checks feed float64 inputs); AnswerFormatError naming the
    problem otherwise, so that a float32 result is reported as the answer's, not as a dtype clash in the check."""
    import torch

    if not isinstance(out, torch.Tensor):
        raise AnswerFormatError(f"{what} must return a torch.Tensor, got {type(out).__name__}")
    if tuple(out.shape) != tuple(shape):
        raise AnswerFormatError(f"{what} returned shape {tuple(out.shape)}, expected {tuple(shape)}")
    _float64(out, what)
    return out


def _float64(out: Any, what: str) -> None:
    """AnswerFormatError unless ``out`` is float64: every check feeds float64 inputs, so a float32 result means
    the answer created a tensor of the default dtype on the way."""
    import torch

    if out.dtype != torch.float64:
        raise AnswerFormatError(f"{what} returned {out.dtype} for float64 inputs: create new tensors with the "
                                "inputs' dtype (torch.zeros_like(q), or dtype=q.dtype)")


def _bool_pair(answer: Any) -> Optional[tuple]:
    """``answer`` as a pair of Python bools (bools, numpy bools or one-element bool tensors), else None."""
    if not isinstance(answer, (tuple, list)) or len(answer) != 2:
        return None
    out = tuple(_as_bool(v) for v in answer)
    return None if None in out else out


def _as_bool(v: Any) -> Optional[bool]:
    """``v`` as a Python bool if it is one (a bool, a numpy bool, a one-element bool tensor), else None."""
    if isinstance(v, bool):
        return v
    if str(getattr(v, "dtype", "")) not in ("bool", "torch.bool"):
        return None
    try:
        return bool(v.item())
    except (ValueError, RuntimeError):  # more than one element
        return None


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


# ---- notebooks 06-10 ----


def _late_number(answer: Any) -> Optional[float]:
    """:func:`_number`, but None instead of a ValueError (the late checks phrase their own hint), except for a
    numeric string such as ``"0.5"``, whose AnswerFormatError says to drop the quotes, as the early checks do."""
    try:
        return _number(answer)
    except ValueError:
        if _numeric_text(answer):
            raise
        return None


def _late_close(a: Optional[float], b: float, rtol: float = 1e-3, atol: float = 1e-6) -> bool:
    return a is not None and abs(a - b) <= atol + rtol * abs(b)


def _late_text(answer: Any) -> Optional[str]:
    """A choice answer as lower-case text without spaces, or None if it is not a string."""
    return "".join(answer.lower().split()) if isinstance(answer, str) else None


def _late_scalar(out: Any, name: str) -> Any:
    """``out`` as a 0-dim float64 tensor; AnswerFormatError with a one-line reason otherwise (a float32 result
    included: the late checks feed float64 inputs, and a float32 value would fail their gradcheck for a reason
    the hint would not name)."""
    import torch

    if not isinstance(out, torch.Tensor):
        raise AnswerFormatError(f"{name} must return a torch tensor (keep the computation in torch), got "
                                f"{type(out).__name__}")
    if out.numel() != 1:
        raise AnswerFormatError(f"{name} must return a scalar (one number for the whole batch), got shape "
                                f"{tuple(out.shape)}")
    _float64(out, name)
    return out.reshape(())


def _late_gen(seed: int) -> Any:
    import torch

    return torch.Generator().manual_seed(seed)


def _late_unit_quats(n: int, g: Any) -> Any:
    import torch

    from ..geometry import qhemisphere, qnormalize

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
    """:func:`_gradcheck` as a yes / no."""
    return _gradcheck(fn, inputs) is None


def _late_first_match(value: float, candidates: list, rtol: float = 1e-7) -> Optional[str]:
    """The hint of the first (reference value, hint) candidate that ``value`` matches, else None."""
    for ref, hint in candidates:
        if abs(value - ref) <= 1e-9 + rtol * abs(ref):
            return hint
    return None
