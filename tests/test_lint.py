"""The repository passes ruff with the project's configuration (pyproject.toml, [tool.ruff]): a lint error, such
as an unused import or a closure over a loop variable, fails the suite instead of accumulating."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    paths = ["rgsiam", "tests", "benchmarks", "data", "notebooks", "solutions"]  # not a virtual environment
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", *paths], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
