"""benchmarks/notebook_times.py: which notebooks, the pytest summary, the repeats and their table, its command line."""

import pytest
from benchmark_script import ROOT, assert_refused, load


def _module():
    return load("notebook_times")


def test_notebooks_are_the_ten_in_order_and_solutions_follow_their_notebook():
    m = _module()
    names = [p.name[:2] for p in m.notebooks()]
    assert names == [f"{i:02d}" for i in range(1, 11)]
    both = [f"{p.parent.name}/{p.name[:2]}" for p in m.notebooks(["03", "01"], solutions=True)]
    assert both == ["notebooks/01", "solutions/01", "notebooks/03", "solutions/03"]
    with pytest.raises(ValueError, match="no notebook numbered 11"):
        m.notebooks(["01", "11"])


@pytest.mark.parametrize("output, cells", [
    ("....\n12 passed in 9.10s\n", 12),
    ("1 failed, 30 passed, 2 warnings in 40.0s", 30),
    ("no tests ran in 0.01s", 0),
])
def test_passed_cells_reads_pytests_summary(output, cells):
    assert _module().passed_cells(output) == cells


def test_measure_repeats_each_notebook_and_reports_the_median_and_a_failure(monkeypatch):
    m = _module()
    a, b = ROOT / "notebooks" / "01_x.ipynb", ROOT / "solutions" / "02_y.ipynb"
    results = {a: iter([(9.0, 20, True), (7.0, 20, True), (8.0, 20, True)]),
               b: iter([(30.0, 5, True), (31.0, 4, False), (29.0, 5, True)])}
    calls = []

    def run_one(path):
        calls.append(path)
        return next(results[path])

    monkeypatch.setattr(m, "run_one", run_one)
    rows = m.measure([a, b], repeats=3)
    assert calls == [a] * 3 + [b] * 3
    assert rows[0] == {"notebook": "notebooks/01_x.ipynb", "seconds": [9.0, 7.0, 8.0], "median": 8.0,
                       "cells": 20, "ok": True}
    assert rows[1]["median"] == 30.0 and rows[1]["ok"] is False
    text = m.report(rows, "HEADER")
    assert text.startswith("HEADER\n")
    assert "| notebooks/01_x.ipynb | 20 | 9.0, 7.0, 8.0 | 8.0 |" in text
    assert "| solutions/02_y.ipynb | 5 (FAILED) | 30.0, 31.0, 29.0 | 30.0 |" in text
    assert "Sum of the medians: 38 s (0.6 min)." in text


def test_main_writes_the_table_and_exits_1_when_a_notebook_fails(monkeypatch, tmp_path):
    m = _module()
    monkeypatch.setattr(m, "render_tiny_scenes", lambda: None)
    monkeypatch.setattr(m, "machine", lambda: "a machine")
    outcome = iter([(5.0, 3, True), (6.0, 4, False)])
    monkeypatch.setattr(m, "run_one", lambda path: next(outcome))
    out = tmp_path / "times.md"
    assert m.main(["--repeats", "1", "--notebooks", "01", "02", "--out", str(out)]) == 1
    text = out.read_text()
    assert "a machine." in text.splitlines()[0]
    assert "| notebooks/01_pose_representation.ipynb | 3 | 5.0 | 5.0 |" in text
    assert "(FAILED)" in text


@pytest.mark.parametrize("returncode, ok", [(0, True), (1, False)])
def test_run_one_builds_the_pytest_command_and_times_it_around_the_process(monkeypatch, returncode, ok):
    m = _module()
    seen, clock = {}, [100.0]

    class Done:
        stdout = "7 passed in 1.00s"

    def fake_run(cmd, cwd, capture_output, text):
        seen.update(cmd=cmd, cwd=cwd)
        clock[0] += 12.5  # the process takes 12.5 s
        done = Done()
        done.returncode = returncode
        return done

    monkeypatch.setattr(m.subprocess, "run", fake_run)
    monkeypatch.setattr(m.time, "perf_counter", lambda: clock[0])
    seconds, cells, passed = m.run_one(ROOT / "notebooks" / "01_pose_representation.ipynb")
    assert seen["cmd"][1:] == ["-m", "pytest", "--nbval", "-q", "-p", "no:cacheprovider",
                               "notebooks/01_pose_representation.ipynb"]
    assert seen["cwd"] == ROOT and (seconds, cells, passed) == (12.5, 7, ok)


@pytest.mark.parametrize("argv", [["--repeats", "0"], ["--notebooks", "12"]])
def test_command_line_refuses_bad_arguments(monkeypatch, argv):
    assert_refused(monkeypatch, _module(), argv, runs="measure")
