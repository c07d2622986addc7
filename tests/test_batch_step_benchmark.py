"""benchmarks/batch_step.py: its timing of the steps after the warm-up, its markdown row, its command line."""

import pytest
from benchmark_script import assert_refused, load


def _module():
    return load("batch_step")


def test_row_gives_per_pair_cost_and_the_epochs_time():
    m = _module()
    first = {"batch": 32, "step": 0.0546, "epochs": 30, "steps_per_epoch": 79}
    big = {"batch": 128, "step": 0.1674, "epochs": 30, "steps_per_epoch": 20}
    assert m.row(first, first) == "| 32 | 54.6 | 1.71 | 1.000 | 129 s |"
    # 0.1674 / 128 = 1.31 ms a pair, 0.766 of 1.706; 20 steps x 30 epochs x 0.1674 s = 100 s
    assert m.row(big, first) == "| 128 | 167.4 | 1.31 | 0.766 | 100 s |"


def test_measure_times_only_the_steps_after_the_warmup(monkeypatch):
    from rgsiam import train

    m = _module()
    clock = iter(float(t) for t in [0, 1, 2, 4, 7, 11])  # steps 1-6 end at these seconds
    monkeypatch.setattr(m.time, "perf_counter", lambda: next(clock))
    seen = {}

    def fake_fit(cfg, progress=True):
        seen["cfg"] = cfg
        for _ in range(cfg.max_steps):
            train._train_step(None, None)
        return {"metrics": {"train": {"n": 2500}}}

    monkeypatch.setattr(train, "_train_step", lambda run, batch: {})
    monkeypatch.setattr(train, "fit", fake_fit)
    out = m.measure(batch=64, steps=4, warmup=2, quick=True)
    assert seen["cfg"].batch_size == 64 and seen["cfg"].max_steps == 6 and seen["cfg"].eval_every == 0
    assert seen["cfg"].epochs == 30  # the quick demo's
    assert out["step"] == pytest.approx((11 - 1) / 4)  # steps 3-6, from the end of the second warm-up step
    assert out["steps_per_epoch"] == 40 and out["epochs"] == 30  # ceil(2500 / 64)
    assert train._train_step(None, None) == {}  # the wrapper is gone again


@pytest.mark.parametrize("argv", [["--batch", "0"], ["--steps", "0"], ["--warmup", "0"], ["--threads", "0"]])
def test_command_line_refuses_non_positive_counts(monkeypatch, argv):
    assert_refused(monkeypatch, _module(), argv)
