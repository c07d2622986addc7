"""Two torch processes on one small CPU: how much OpenMP's spin-waiting costs, and what its settings buy.

    python benchmarks/oversubscription.py [--threads 2] [--steps 200] [--preset tiny]
        [--settings default OMP_WAIT_POLICY=PASSIVE GOMP_SPINCOUNT=10000]

A notebook's training cell sets two torch threads (its first cell); a second process doing the same on a
2-core machine (another notebook training, a test run) makes each OpenMP thread spin while it waits for its
partner, which the other process's threads need the core for. Each worker here trains the preset's full model
(fwd + bwd + Adam on one batch of random images of the preset's size and batch) for ``--steps`` steps after 20
warm-up steps and prints its milliseconds per step. For each setting (``VAR=VALUE`` pairs joined by commas,
put in the workers' environment; ``default``: OMP_WAIT_POLICY and GOMP_SPINCOUNT unset) the script runs one
worker alone, then two side by side, and prints a markdown table. torch's wheels use GNU OpenMP (libgomp),
which reads these variables when torch starts, which is why workers are subprocesses. Run it on an otherwise
idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def work(preset: str, threads: int, steps: int, warmup: int = 20) -> float:
    """Seconds per training step of the preset's full model on random pairs, after ``warmup`` steps."""
    import torch

    sys.path.insert(0, str(ROOT))
    from rgsiam.build import build_loss, build_model, build_optimizer
    from rgsiam.config import Config
    from rgsiam.geometry import relative_pose
    from rgsiam.step import TrainStep

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = Config.preset(preset)
    model, loss_fn = build_model(cfg), build_loss(cfg)
    opt, step = build_optimizer(cfg, model, loss_fn), TrainStep(model, loss_fn)
    n, s = cfg.batch_size, cfg.image_size
    unit = lambda: torch.nn.functional.normalize(torch.randn(n, 4), dim=1)  # noqa: E731
    b = dict(image=torch.rand(n, 3, s, s), image_ref=torch.rand(n, 3, s, s), x=torch.randn(n, 3), q=unit(),
             x_ref=torch.randn(n, 3), q_ref=unit())
    b["x_rel"], b["q_rel"] = relative_pose(b["x"], b["q"], b["x_ref"], b["q_ref"])
    t0 = 0.0
    for i in range(warmup + steps):
        if i == warmup:
            t0 = time.perf_counter()
        total, _ = step(b)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
    return (time.perf_counter() - t0) / steps


def environment(setting: str) -> dict:
    """The workers' environment for ``setting``: ``"default"`` or ``"VAR=VALUE,VAR=VALUE"``."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    if setting != "default":
        for item in setting.split(","):
            key, eq, value = item.partition("=")
            if not eq or not key:
                raise ValueError(f"a setting is 'default' or VAR=VALUE[,VAR=VALUE], not {item!r}")
            env[key] = value
    return env


def launch(setting: str, copies: int, a) -> list[float]:
    """Start ``copies`` workers at once under ``setting``; their seconds per step."""
    env = environment(setting)
    cmd = [sys.executable, __file__, "--worker", "--preset", a.preset, "--threads", str(a.threads),
           "--steps", str(a.steps)]
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True) for _ in range(copies)]
    outs = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise SystemExit(f"a worker failed under {setting}")
    return [json.loads(o.strip().splitlines()[-1])["step"] for o in outs]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="tiny", help="the configuration preset whose full model trains")
    p.add_argument("--threads", type=int, default=2, help="torch threads per worker")
    p.add_argument("--steps", type=int, default=200, help="timed steps per worker, after 20 warm-up steps")
    p.add_argument("--settings", nargs="+", default=["default", "OMP_WAIT_POLICY=PASSIVE"],
                   help="'default' or VAR=VALUE[,VAR=VALUE] for the workers' environment, each measured")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.threads < 1 or a.steps < 1:
        p.error("--threads and --steps must be at least 1")
    if a.worker:
        print(json.dumps({"step": work(a.preset, a.threads, a.steps)}))
        return 0
    for setting in a.settings:
        try:
            environment(setting)  # refuse a malformed one before any run
        except ValueError as e:
            p.error(str(e))
    print(f"| setting | alone ms/step | two side by side ms/step | slowdown |  ({a.preset} preset, "
          f"{a.threads} threads each, {a.steps} steps, {os.cpu_count()} CPUs)")
    print("|:---|---:|---:|---:|")
    for setting in a.settings:
        alone = launch(setting, 1, a)[0]
        pair = launch(setting, 2, a)
        both = " / ".join(f"{v * 1e3:.1f}" for v in pair)
        print(f"| {setting} | {alone * 1e3:.1f} | {both} | {max(pair) / alone:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
