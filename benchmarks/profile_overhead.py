"""Where the Siamese step's extra time goes: torch.profiler over a Siamese training step and over the plain backbone
step of bench_step.py (same preset, same 2B images), and the per-step difference of self CPU time per operator.

    python benchmarks/profile_overhead.py [--preset cpu] [--steps 20] [--threads 2]

Prints the total per step of both and the operators that cost the Siamese step the most extra time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch.profiler import profile

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "benchmarks"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from bench_step import _batch  # noqa: E402

from rgsiam.config import PRESETS, Config  # noqa: E402
from rgsiam.train import (  # noqa: E402
    TrainStep,
    build_loss,
    build_model,
    build_optimizer,
    resolve_amp,
    resolve_channels_last,
)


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
    device = torch.device("cpu")
    amp = resolve_amp(cfg.amp, device)
    cl = resolve_channels_last(cfg.channels_last, device, amp)
    torch.manual_seed(0)
    model, loss_fn = build_model(cfg).train(), build_loss(cfg)
    plain = build_model(cfg).backbone.train()
    if cl:
        model.to(memory_format=torch.channels_last)
        plain.to(memory_format=torch.channels_last)
    opt = build_optimizer(cfg, model, loss_fn)
    opt_plain = torch.optim.Adam(plain.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay,
                                 fused=True)
    step = TrainStep(model, loss_fn, "cpu", amp)
    batch = _batch(cfg, device, cl)
    both = torch.cat((batch["image"], batch["image_ref"]))

    def siamese():
        total, _ = step(batch)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()

    def baseline():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            f = plain(both)
        loss = f.float().pow(2).mean()
        opt_plain.zero_grad(set_to_none=True)
        loss.backward()
        opt_plain.step()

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
