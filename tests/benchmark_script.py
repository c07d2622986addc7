"""Loads a script of ``benchmarks/`` (a folder of scripts, not a package) as a module, for its tests."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load(name: str):
    """``benchmarks/<name>.py``, executed afresh as a module named ``name``."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def assert_refused(monkeypatch, mod, argv, runs: str = "measure"):
    """``mod.main(argv)`` stops with argparse's exit code 2 before calling ``mod.<runs>``."""
    monkeypatch.setattr(mod, runs, lambda *a, **k: pytest.fail(f"{runs} ran despite the bad arguments {argv}"))
    with pytest.raises(SystemExit) as e:
        mod.main(argv)
    assert e.value.code == 2
