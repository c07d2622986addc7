"""benchmarks/oversubscription.py: the workers' environment, the timed step, the table, its command line."""

import pytest
from benchmark_script import assert_refused, load


def test_environment_clears_the_openmp_settings_and_sets_the_asked_ones(monkeypatch):
    m = load("oversubscription")
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    monkeypatch.setenv("GOMP_SPINCOUNT", "7")
    plain, threads = m.environment("default", 2)
    assert "OMP_WAIT_POLICY" not in plain and "GOMP_SPINCOUNT" not in plain and "PATH" in plain and threads == 2
    both, threads = m.environment("OMP_WAIT_POLICY=PASSIVE, GOMP_SPINCOUNT=1000", 2)
    assert both["OMP_WAIT_POLICY"] == "PASSIVE" and both["GOMP_SPINCOUNT"] == "1000" and threads == 2
    env, threads = m.environment("threads=1", 2)
    assert threads == 1 and "threads" not in env and "OMP_WAIT_POLICY" not in env


def test_work_times_the_steps_after_the_warmup_from_the_common_start(monkeypatch):
    import torch

    m = load("oversubscription")
    events = []
    adam = torch.optim.Adam.step
    monkeypatch.setattr(torch.optim.Adam, "step", lambda self, *a, **k: events.append("step") or adam(self, *a, **k))
    clock = {"calls": 0}

    def perf_counter():  # the timed steps start at 5 s and end at 8 s
        clock["calls"] += 1
        events.append("clock")
        return 5.0 if clock["calls"] == 1 else 8.0

    monkeypatch.setattr(m.time, "perf_counter", perf_counter)
    threads = torch.get_num_threads()
    try:
        assert m.work("tiny", 1, steps=3, warmup=2, ready=lambda: events.append("ready")) == pytest.approx(1.0)
    finally:
        torch.set_num_threads(threads)
    assert events == ["step", "step", "ready", "clock", "step", "step", "step", "clock"]


def test_the_table_gives_each_setting_alone_and_side_by_side(monkeypatch, capsys):
    m = load("oversubscription")
    times = {("default",): [0.020], ("default", "default"): [0.100, 0.080], ("OMP_WAIT_POLICY=PASSIVE",): [0.025],
             ("OMP_WAIT_POLICY=PASSIVE", "OMP_WAIT_POLICY=PASSIVE"): [0.030, 0.035],
             ("default", "threads=1"): [0.090, 0.040]}
    monkeypatch.setattr(m, "launch", lambda settings, a: times[tuple(settings)])
    assert m.main(["--steps", "5", "--settings", "default", "OMP_WAIT_POLICY=PASSIVE", "default & threads=1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("tiny preset, 2 torch threads") and lines[1] == ""
    assert lines[2] == "| setting | alone ms/step | two side by side ms/step | slowdown |"
    assert lines[4:] == ["| default | 20.0 | 100.0 / 80.0 | 5.00 |",
                         "| OMP_WAIT_POLICY=PASSIVE | 25.0 | 30.0 / 35.0 | 1.40 |",
                         "| default & threads=1 | - | 90.0 / 40.0 | - |"]


@pytest.mark.parametrize("argv", [["--threads", "0"], ["--steps", "0"], ["--settings", "PASSIVE"],
                                  ["--settings", "default", "=1"], ["--settings", "threads=0"],
                                  ["--settings", "default & default & default"], ["--settings", "default &"]])
def test_bad_arguments_are_refused_before_any_worker(monkeypatch, argv):
    assert_refused(monkeypatch, load("oversubscription"), argv, runs="launch")
