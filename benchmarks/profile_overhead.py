"""Where the Siamese step's extra time goes: torch.profiler over a Siamese training step and over the plain backbone
step of rgsiam.bench (same preset, same 2B images), and the per-step difference of self CPU time per operator.

    python benchmarks/profile_overhead.py [--preset cpu] [--steps 20] [--threads 2]

Prints the total per step of both and the operators that cost the Siamese step the most extra time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch.profiler import profile

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rgsiam.bench import make_steps  # noqa: E402
from rgsiam.config import PRESETS, Config  # noqa: E402


def per_step_self_time(fn, steps: int, warmup: int = 5) -> dict:
    """operator -> (self CPU microseconds per step, calls per step)."""
    for _ in range(warmup):
        fn()
    with profile() as prof:
        for _ in range(steps):
            fn()
    return {e.key: (e.self_cpu_time_total / steps, e.count / steps) for e in prof.key_averages()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", choices=list(PRESETS), default="cpu")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--top", type=int, default=15)
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    cfg = Config.preset(a.preset, device="cpu", pretrained=False)
    siamese, baseline, amp, _ = make_steps(cfg, torch.device("cpu"))
    s, p = per_step_self_time(siamese, a.steps), per_step_self_time(baseline, a.steps)
    ts, tp = sum(v[0] for v in s.values()) / 1e3, sum(v[0] for v in p.values()) / 1e3
    print(f"{a.preset}: {cfg.backbone} at {cfg.image_size} px, {2 * cfg.batch_size} images, {torch.get_num_threads()} "
          f"thread(s), bf16 {'on' if amp else 'off'}")
    print(f"self CPU time per step: Siamese {ts:.2f} ms, plain {tp:.2f} ms, extra {ts - tp:.2f} ms ({ts / tp:.3f}x)")
    diff = sorted(((s.get(k, (0, 0))[0] - p.get(k, (0, 0))[0], k) for k in set(s) | set(p)), reverse=True)
    print(f"{'extra (ms)':>10s}  {'operator':58s} calls/step Siamese, plain")
    for d, k in diff[:a.top]:
        print(f"{d / 1e3:10.3f}  {k[:58]:58s} {s.get(k, (0, 0))[1]:5.0f} {p.get(k, (0, 0))[1]:5.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
