"""NCHW against NHWC (``Config.channels_last``) for a training step on this CPU, in fp32 and in bf16.

    python benchmarks/memory_format.py [--threads 2] [--repeats 30] [--cases demo cpu paper]

``rgsiam.runtime.resolve_channels_last`` picks NHWC on the CPU whenever the run trains in bf16. This script
measures that choice: for each case it builds the same step twice, once per memory format, and times them in
alternation (one step of each, ``--repeats`` times, the order swapped every other repeat), so that a slow minute
of a shared machine, or whatever the first step of a pair leaves warm for the second, falls on both. It prints
the median milliseconds per step of each, and the median of the per-repeat ratio NHWC / NCHW (above 1: NCHW is
faster).

Cases: ``demo``, the demo's cached step (``rgsiam.demo.demo_config("cpu")``: two frozen blocks, their output
cached for 8 crops, the 16-sequence scene, which is rendered first if missing, outside the timings; each format
builds its own cache, so this case holds two, about 3.4 GB, and takes about a minute to build them); ``cpu``,
the ``cpu`` preset's step on random 64 px images (``rgsiam.bench.make_steps``: the whole compact backbone
trains); ``paper``, the paper preset's ResNet50 step at 224 px, 8 pairs, from random weights (slow: seconds a
step, so it runs a third of ``--repeats`` after one warm-up step). bf16 is measured only where the CPU has it
natively (``rgsiam.runtime.cpu_has_native_bf16``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

CASES = ("demo", "cpu", "paper")


def demo_step(channels_last: bool, amp: str):
    """A zero-argument function running one cached training step of the demo (the trainer's own step)."""
    import torch

    from rgsiam import train
    from rgsiam.demo import demo_config

    run = train.Run(demo_config("cpu", channels_last=channels_last, amp=amp), torch.device("cpu"), 0, 1, None)
    train._build(run, resume=False)
    run.model.train()
    batches = iter(())

    def step():
        nonlocal batches
        batch = next(batches, None)
        if batch is None:  # the next pass over the epoch's batches
            batches = iter(train._epoch_loader(run))
            batch = next(batches)
        train._train_step(run, batch)

    return step


def preset_step(preset: str, channels_last: bool, amp: str):
    """A zero-argument function running one Siamese training step of ``preset`` on random images."""
    import torch

    from rgsiam.bench import make_steps
    from rgsiam.config import Config

    over = dict(channels_last=channels_last, amp=amp, pretrained=False)
    siamese, _, _, _ = make_steps(Config.preset(preset, **over), torch.device("cpu"))
    return siamese


def build(case: str, channels_last: bool, amp: str):
    """The step function of ``case`` (one of :data:`CASES`) in one memory format and precision."""
    return demo_step(channels_last, amp) if case == "demo" else preset_step(case, channels_last, amp)


def measure(case: str, amp: str, repeats: int, warmup: int = 3) -> dict:
    """``{"nchw", "nhwc"}`` median seconds per step and ``ratio``, the median of per-repeat NHWC / NCHW."""
    fns = {"nchw": build(case, False, amp), "nhwc": build(case, True, amp)}
    for _ in range(warmup):
        for f in fns.values():
            f()
    times = {k: [] for k in fns}
    for i in range(repeats):
        for k in ("nchw", "nhwc") if i % 2 == 0 else ("nhwc", "nchw"):
            t = time.perf_counter()
            fns[k]()
            times[k].append(time.perf_counter() - t)
    ratio = statistics.median(b / a for a, b in zip(times["nchw"], times["nhwc"]))
    return {"nchw": statistics.median(times["nchw"]), "nhwc": statistics.median(times["nhwc"]), "ratio": ratio}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=30, help="alternating step pairs timed per case (default 30)")
    p.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    a = p.parse_args(argv)
    import torch

    from rgsiam.runtime import cpu_has_native_bf16, cpu_info

    torch.set_num_threads(a.threads)
    amps = ["off", "bf16"] if cpu_has_native_bf16() else ["off"]
    print(f"{cpu_info()['model']}, torch {torch.__version__}, {a.threads} threads, {a.repeats} repeats\n")
    print("| case | precision | NCHW ms/step | NHWC ms/step | NHWC / NCHW (paired median) |")
    print("|:---|:---|---:|---:|---:|")
    for case in a.cases:
        reps, warmup = (max(2, a.repeats // 3), 1) if case == "paper" else (a.repeats, 3)
        for amp in amps:
            m = measure(case, amp, reps, warmup)
            name = "fp32" if amp == "off" else "bf16"
            print(f"| {case} | {name} | {m['nchw'] * 1e3:.1f} | {m['nhwc'] * 1e3:.1f} | {m['ratio']:.3f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
