"""benchmarks/oversubscription.py: the workers' environment, the timed step, the table, its command line."""

import pytest
from benchmark_script import assert_refused, load


def test_environment_clears_the_openmp_settings_and_sets_the_asked_ones(monkeypatch):
    m = load("oversubscription")
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    monkeypatch.setenv("GOMP_SPINCOUNT", "7")
    plain = m.environment("default")
    assert "OMP_WAIT_POLICY" not in plain and "GOMP_SPINCOUNT" not in plain and "PATH" in plain
    both = m.environment("OMP_WAIT_POLICY=PASSIVE,GOMP_SPINCOUNT=1000")
    assert both["OMP_WAIT_POLICY"] == "PASSIVE" and both["GOMP_SPINCOUNT"] == "1000"
    assert m.environment("GOMP_SPINCOUNT=10").get("OMP_WAIT_POLICY") is None


def test_work_trains_the_presets_model_and_times_the_steps_after_the_warmup(monkeypatch):
    import torch

    m = load("oversubscription")
    clock = iter([5.0, 8.0])  # the first timed step starts at 5 s, the last ends at 8 s
    monkeypatch.setattr(m.time, "perf_counter", lambda: next(clock))
    steps = []
    adam = torch.optim.Adam.step
    monkeypatch.setattr(torch.optim.Adam, "step", lambda self, *a, **k: steps.append(1) or adam(self, *a, **k))
    threads = torch.get_num_threads()
    try:
        assert m.work("tiny", 1, steps=3, warmup=2) == pytest.approx(1.0)
    finally:
        torch.set_num_threads(threads)
    assert len(steps) == 5


def test_the_table_gives_each_setting_alone_and_side_by_side(monkeypatch, capsys):
    m = load("oversubscription")
    times = {("default", 1): [0.020], ("default", 2): [0.100, 0.080], ("OMP_WAIT_POLICY=PASSIVE", 1): [0.025],
             ("OMP_WAIT_POLICY=PASSIVE", 2): [0.030, 0.035]}
    monkeypatch.setattr(m, "launch", lambda setting, copies, a: times[setting, copies])
    assert m.main(["--steps", "5"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert rows == ["| default | 20.0 | 100.0 / 80.0 | 5.00 |", "| OMP_WAIT_POLICY=PASSIVE | 25.0 | 30.0 / 35.0 | 1.40 |"]


@pytest.mark.parametrize("argv", [["--threads", "0"], ["--steps", "0"], ["--settings", "PASSIVE"],
                                  ["--settings", "default", "=1"]])
def test_bad_arguments_are_refused_before_any_worker(monkeypatch, argv):
    assert_refused(monkeypatch, load("oversubscription"), argv, runs="launch")
