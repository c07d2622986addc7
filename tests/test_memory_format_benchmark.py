"""benchmarks/memory_format.py: alternation, the paired ratio, a real step of each format, its command line."""

import math

from benchmark_script import assert_refused, load


def _module():
    return load("memory_format")


def test_measure_alternates_the_formats_swapping_their_order_and_pairs_their_ratio(monkeypatch):
    m = _module()
    calls, clock = [], [0.0]
    # NCHW steps take 2, 4, 2, ... s and NHWC steps 3, 3, 6, ...: the per-repeat ratios are 1.5, 0.75, 3
    cost = {"nchw": iter([9, 2, 4, 2]), "nhwc": iter([9, 3, 3, 6])}  # the first of each is the warm-up

    def build(case, channels_last, amp):
        name = "nhwc" if channels_last else "nchw"
        assert (case, amp) == ("cpu", "off")

        def step():
            calls.append(name)
            clock[0] += next(cost[name])
        return step

    monkeypatch.setattr(m, "build", build)
    monkeypatch.setattr(m.time, "perf_counter", lambda: clock[0])
    out = m.measure("cpu", "off", repeats=3, warmup=1)
    assert calls == ["nchw", "nhwc"] * 2 + ["nhwc", "nchw"] + ["nchw", "nhwc"]  # warm-up, then repeats 0, 1, 2
    assert out == {"nchw": 2, "nhwc": 3, "ratio": 1.5}


def test_measure_times_a_real_step_of_each_format():
    out = _module().measure("cpu", "off", repeats=1, warmup=0)
    assert set(out) == {"nchw", "nhwc", "ratio"}
    assert all(math.isfinite(v) and v > 0 for v in out.values())


def test_command_line_refuses_an_unknown_case(monkeypatch):
    assert_refused(monkeypatch, _module(), ["--cases", "resnet18"])
