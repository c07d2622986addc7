"""benchmarks/stem_cache.py: its markdown row, with and without the uncached step, and its command line."""

from benchmark_script import assert_refused, load


def _module():
    return load("stem_cache")


def _measured(uncached):
    # made-up seconds near benchmarks/stem_cache.md's three-frozen-blocks row, rounded so the row is exact
    return {"cache_seconds": 15.54, "steps_per_epoch": 204, "epochs": 50, "crops": 8, "freeze": 3, "bf16": True,
            "uncached": uncached, "cached": 0.0284}


def test_row_projects_the_demo_epochs_and_the_ratio():
    row = _module().row(_measured(0.0786), threads=2)
    # 204 x 50 = 10,200 steps: 0.0786 s -> 802 s, 0.0284 s -> 290 s; ratio 0.0284 / 0.0786 = 0.361
    assert row == "| 2 | 3 | bf16 | 78.6 | 28.4 | 0.361 | 802 s | 290 s | 15.5 s |"


def test_row_without_the_uncached_step_leaves_its_cells_empty():
    row = _module().row({**_measured(None), "bf16": False}, threads=1)
    assert row == "| 1 | 3 | fp32 | - | 28.4 | - | - | 290 s | 15.5 s |"


def test_command_line_refuses_an_unknown_precision(monkeypatch):
    assert_refused(monkeypatch, _module(), ["--amp", "fp16"])
