"""What the exercise tests share: one call of ``rgsiam.exercises.check`` and the one line it must print."""

from rgsiam import exercises as X


def check_line(capsys, exercise_id, answer):
    """``(ok, line)`` of ``X.check(exercise_id, answer)``; fails unless it printed exactly one line."""
    ok = X.check(exercise_id, answer)
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and out.endswith("\n"), f"check must print exactly one line, printed {out!r}"
    return ok, out.strip()
