"""The exercise framework: the registry, blank answers, and ``check``, which prints one line per answer.

See the package docstring (``rgsiam.exercises``) for how notebooks use it."""

from __future__ import annotations

import ast
import inspect
import textwrap
from dataclasses import dataclass
from typing import Any, Callable, Optional

__all__ = ["Exercise", "EXERCISES", "AnswerFormatError", "register", "check", "is_blank"]


@dataclass(frozen=True)
class Exercise:
    """One registered exercise: its notebook, kind, one-line statement and checker."""

    notebook: str        # e.g. "05_relative_pose_loss"
    kind: str            # "value" | "choice" | "implement"
    statement: str       # one line
    checker: Callable[[Any], Optional[str]]   # returns None if correct, else a one-line hint; may raise


class AnswerFormatError(ValueError):
    """An answer of the wrong form (type, length, shape or dtype), found by a check's own parsing: ``check``
    prints its message as the hint, without the "your answer raised" that reports an error of the answer's own
    code."""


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
    """Without source: True if ``fn``'s bytecode is that of a body that only returns None (``...``, with or
    without a docstring). Instructions are compared by name and value, not by constant index: a docstring takes
    the first constant slot, so the stub's ``None`` has another index."""
    import dis

    def stub(*args, **kwargs):
        ...
    code = getattr(fn, "__code__", None)
    if code is None or code.co_names:
        return False

    def ops(c):
        return [(i.opname, i.argval) for i in dis.get_instructions(c)]
    return ops(code) == ops(stub.__code__)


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
    hint. Never raises on the answer: an answer of the wrong form (``AnswerFormatError``) prints the check's own
    message, and any other exception in the checker (or in the student's function) becomes a hint line naming
    the error.
    """
    if exercise_id not in EXERCISES:
        print(f"unknown exercise {exercise_id!r}; known: {', '.join(sorted(EXERCISES))}")
        return False
    if is_blank(answer):
        print("not answered yet")
        return False
    try:
        hint = EXERCISES[exercise_id].checker(answer)
    except NotImplementedError as e:  # a bare `raise NotImplementedError` left in the body: not answered yet;
        # one with a message comes from something the answer called, and is reported like any other error
        print(_one_line(f"your answer raised NotImplementedError: {e}") if str(e) else "not answered yet")
        return False
    except AnswerFormatError as e:  # the check's parsing refused the answer's form: the message is the hint
        print(_one_line(e))
        return False
    except Exception as e:  # noqa: BLE001 - a student's answer may fail in any way
        print(_one_line(f"your answer raised {type(e).__name__}: {e}"))
        return False
    if hint is None:
        print("correct")
        return True
    print(_one_line(hint))
    return False
