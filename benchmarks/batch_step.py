"""The cached training step's cost by batch size: what a bigger batch buys per pair (issue 12).

    python benchmarks/batch_step.py [--batch 32 64 128] [--threads 2] [--steps 150] [--quick]

The demo's configuration (``rgsiam.demo.demo_config("cpu")``, or with ``--quick`` the quick demo's), two frozen
blocks cached for 8 crops, trains ``--steps`` steps at each batch size (pairs per step) in one process; each
size's first ``--warmup`` steps are left out of its time. It prints, for each size, the milliseconds per step
and per pair, the ratio per pair to the first size, and the training seconds of the configuration's epochs at
that size (the epochs' steps at that size times the step's time). A bigger batch takes fewer steps per epoch;
whether it trains as well is a question for validation, not for this script. Run it on an idle machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def measure(batch: int, steps: int, warmup: int, quick: bool) -> dict:
    """``{"batch", "step", "epochs", "steps_per_epoch"}``: seconds per step at ``batch`` pairs, over the
    ``steps`` steps after ``warmup``, on the demo's (or quick demo's) cached configuration."""
    from rgsiam import train
    from rgsiam.demo import demo_config

    cfg = demo_config("cpu", quick=quick, batch_size=batch, eval_every=0)
    seen = []
    step = train._train_step

    def timed(run, b):
        out = step(run, b)
        seen.append(time.perf_counter())
        return out

    train._train_step = timed
    try:
        r = train.fit(cfg.replace(max_steps=warmup + steps), progress=False)
    finally:
        train._train_step = step
    pairs = r["metrics"]["train"]["n"]  # one pair per training frame
    return {"batch": batch, "step": (seen[-1] - seen[warmup - 1]) / steps, "epochs": cfg.epochs,
            "steps_per_epoch": -(-pairs // batch)}


def row(m: dict, first: dict) -> str:
    """One markdown row: batch, ms/step, ms/pair, per-pair ratio to ``first``, the epochs' training seconds."""
    per_pair = m["step"] / m["batch"]
    total = f"{m['step'] * m['steps_per_epoch'] * m['epochs']:.0f} s"
    ratio = per_pair / (first["step"] / first["batch"])
    return f"| {m['batch']} | {m['step'] * 1e3:.1f} | {per_pair * 1e3:.2f} | {ratio:.3f} | {total} |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, nargs="+", default=[32, 64, 128], help="pairs per step, each measured")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=150, help="steps timed per size (default 150)")
    p.add_argument("--warmup", type=int, default=20, help="steps left out first (default 20)")
    p.add_argument("--quick", action="store_true", help="the quick demo's configuration (8 sequences, 30 epochs)")
    a = p.parse_args(argv)
    if min(a.batch) < 1 or a.steps < 1 or a.warmup < 1 or a.threads < 1:
        p.error("--batch, --steps, --warmup and --threads must be positive")
    import torch

    torch.set_num_threads(a.threads)
    print(f"{'quick demo' if a.quick else 'demo'}, {a.threads} torch thread(s), {a.steps} steps timed per size "
          f"after {a.warmup}\n")
    print("| pairs per step | ms/step | ms/pair | per pair / first | the epochs' training |")
    print("|---:|---:|---:|---:|---:|")
    first = None
    for b in a.batch:
        m = measure(b, a.steps, a.warmup, a.quick)
        first = first or m
        print(row(m, first), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
