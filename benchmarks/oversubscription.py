"""Two torch processes on one small CPU: how much OpenMP's spin-waiting costs, and what its settings buy.

    python benchmarks/oversubscription.py [--threads 2] [--steps 200] [--preset tiny]
        [--settings default OMP_WAIT_POLICY=PASSIVE "default & threads=1"]

Each notebook's first cell sets two torch threads; a second process doing the same on a 2-core machine
(another notebook training, a test run) makes each OpenMP thread spin while it waits for its partner, and the
other process's threads need that core. Each worker trains the preset's full model (fwd + bwd + Adam on one
batch of random images of the preset's size and batch) for ``--steps`` steps after 20 warm-up steps and
reports its milliseconds per step; workers side by side start their timed steps together (each waits, after
its warm-up, until all have warmed up). A setting is ``VAR=VALUE`` pairs joined by commas, put in the worker's
environment (``default``: OMP_WAIT_POLICY and GOMP_SPINCOUNT unset; ``threads=N`` sets the worker's torch
threads instead). For each setting the script runs one worker alone, then two side by side; ``"A & B"`` runs
a worker under A beside one under B (no alone time). It prints a markdown table. torch's wheels use GNU OpenMP
(libgomp), which reads these variables when torch loads it, which is why workers are subprocesses. Run it on
an otherwise idle machine.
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


def work(preset: str, threads: int, steps: int, warmup: int = 20, ready=None) -> float:
    """Seconds per training step of the preset's full model on random pairs, after ``warmup`` steps;
    ``ready()`` is called between the warm-up and the timed steps (the side-by-side start)."""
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
            if ready is not None:
                ready()
            t0 = time.perf_counter()
        total, _ = step(b)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
    return (time.perf_counter() - t0) / steps


def environment(setting: str, threads: int) -> tuple[dict, int]:
    """``(environment, torch threads)`` of a worker under ``setting``: ``"default"`` or
    ``"VAR=VALUE,VAR=VALUE"`` (``threads=N`` gives the threads instead of ``threads``)."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    if setting != "default":
        for item in setting.split(","):
            key, eq, value = item.strip().partition("=")
            if not eq or not key:
                raise ValueError(f"a setting is 'default' or VAR=VALUE[,VAR=VALUE], not {item!r}")
            if key == "threads":
                if not value.isdigit() or int(value) < 1:
                    raise ValueError(f"threads= takes a count of at least 1, not {value!r}")
                threads = int(value)
            else:
                env[key] = value
    return env, threads


def launch(settings: list[str], a) -> list[float]:
    """Start one worker per entry of ``settings`` at once; their seconds per step, timed from a common start."""
    procs = []
    for setting in settings:
        env, threads = environment(setting, a.threads)
        cmd = [sys.executable, __file__, "--worker", "--preset", a.preset, "--threads", str(threads),
               "--steps", str(a.steps)]
        procs.append(subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True))
    for p in procs:  # each says "ready" after its warm-up and waits
        if p.stdout.readline().strip() != "ready":
            raise SystemExit(f"a worker failed before its timed steps under {settings}")
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise SystemExit(f"a worker failed under {settings}")
    return [json.loads(o.strip().splitlines()[-1])["step"] for o in outs]


def row(spec: str, a) -> str:
    """One markdown row: a setting alone and two side by side, or ``"A & B"`` side by side."""
    if "&" in spec:
        pair = launch([part.strip() for part in spec.split("&")], a)
        return f"| {spec} | - | {' / '.join(f'{v * 1e3:.1f}' for v in pair)} | - |"
    alone = launch([spec], a)[0]
    pair = launch([spec, spec], a)
    return f"| {spec} | {alone * 1e3:.1f} | {' / '.join(f'{v * 1e3:.1f}' for v in pair)} | {max(pair) / alone:.2f} |"


def _handshake() -> None:
    print("ready", flush=True)
    sys.stdin.readline()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="tiny", help="the configuration preset whose full model trains")
    p.add_argument("--threads", type=int, default=2, help="torch threads per worker")
    p.add_argument("--steps", type=int, default=200, help="timed steps per worker, after 20 warm-up steps")
    p.add_argument("--settings", nargs="+", default=["default", "OMP_WAIT_POLICY=PASSIVE"],
                   help="each 'default' or VAR=VALUE[,VAR=VALUE] (threads=N for the torch threads), or 'A & B' for "
                        "two different workers side by side")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.threads < 1 or a.steps < 1:
        p.error("--threads and --steps must be at least 1")
    if a.worker:
        print(json.dumps({"step": work(a.preset, a.threads, a.steps, ready=_handshake)}))
        return 0
    for spec in a.settings:
        parts = [part.strip() for part in spec.split("&")]
        if len(parts) > 2:
            p.error(f"'A & B' names two settings, not {len(parts)}: {spec!r}")
        try:
            for part in parts:
                environment(part, a.threads)  # refuse a malformed one before any run
        except ValueError as e:
            p.error(str(e))
    print(f"{a.preset} preset, {a.threads} torch threads a worker unless a setting says threads=, {a.steps} timed "
          f"steps, {os.cpu_count()} CPUs\n")
    print("| setting | alone ms/step | two side by side ms/step | slowdown |")
    print("|:---|---:|---:|---:|")
    for spec in a.settings:
        print(row(spec, a), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
