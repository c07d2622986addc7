"""What smaller images would save the demo: rendering, the crop cache and the cached training step by crop side.

    python benchmarks/image_size.py [--sides 64 48] [--epochs 2] [--threads 2]

Issue 12 names smaller images among the levers for the demo's 3-minute target. For each crop side s this renders
the demo's 16-sequence indoor scene afresh at 1.5 s x 1.125 s pixels (96x72 for the demo's 64 px crops: the same
field of view, the focal length scales with the width) into a temporary folder, in worker processes as
``python -m rgsiam`` renders (``RENDER_PROCESSES = "auto"``: one per usable core for a scene of at least 20 M
pixels, which every side from 40 px up is), builds the frozen blocks' crop cache, and trains ``--epochs`` epochs of the demo's cached steps (the
first two blocks frozen, crops of side s from images resized to 1.125 s, so the random crop moves the same angle).
It prints the seconds of each part and the demo's 10,200 training steps at that step time. It measures speed
only: what the smaller crops cost in accuracy is not measured here. Run it on an idle machine.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def scaled(side: int) -> dict:
    """The demo's overrides for crops of ``side`` px: the scene's width and height, ``resize`` and ``image_size``
    in the demo's proportions (96 : 72 : 72 : 64); ``ValueError`` unless ``side`` is a multiple of 8 (so that every
    size is a whole number of pixels) and at least 32 (``Config``'s smallest crop)."""
    from rgsiam.demo import DEMO_LEVERS

    if isinstance(side, bool) or not isinstance(side, int) or side < 32 or side % 8:
        raise ValueError(f"the crop side must be a multiple of 8 and at least 32, got {side!r}")
    scene = {**DEMO_LEVERS["scene_params"], "width": side * 3 // 2, "height": side * 9 // 8}
    return {"scene_params": scene, "resize": side * 9 // 8, "image_size": side}


def measure(side: int, epochs: int, root: Path) -> dict:
    """``{"side", "render", "cache", "step", "steps"}``: seconds to render the scene into ``root`` (fresh), to
    build the crop cache once, per cached training step over ``epochs`` epochs, and the demo's number of steps."""
    import torch

    from rgsiam import build, train
    from rgsiam.data import synthetic
    from rgsiam.demo import demo_config
    from rgsiam.runtime import resolve_amp

    cfg = demo_config("cpu", root=str(root), **scaled(side))
    before, synthetic.RENDER_PROCESSES = synthetic.RENDER_PROCESSES, "auto"  # as python -m rgsiam renders
    try:
        t0 = time.perf_counter()
        splits = build.build_splits(cfg)
        render = time.perf_counter() - t0
    finally:
        synthetic.RENDER_PROCESSES = before
    stem = build.freeze(cfg, build.build_model(cfg))
    t0 = time.perf_counter()
    build.build_crop_cache(cfg, stem, splits.train, amp=resolve_amp(cfg.amp, torch.device("cpu")))
    cache = time.perf_counter() - t0
    per_epoch = -(-len(splits.train) // cfg.batch_size)
    r = train.fit(cfg.replace(max_steps=epochs * per_epoch, eval_every=0), progress=False)
    step = r["metrics"]["train_seconds"] / r["metrics"]["steps"]
    return {"side": side, "render": render, "cache": cache, "step": step, "steps": per_epoch * cfg.epochs}


def row(m: dict) -> str:
    """One markdown row: the side, the frame size, rendering, the cache, ms per step, and the demo's training
    steps at that rate. (No ratio between sides: each is best run in a process of its own, alternately, since
    the spread between runs is as large as the difference.)"""
    cells = [m["side"], f"{m['side'] * 3 // 2}x{m['side'] * 9 // 8}", f"{m['render']:.1f} s", f"{m['cache']:.1f} s",
             f"{m['step'] * 1e3:.1f}", f"{m['step'] * m['steps']:.0f} s"]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sides", type=int, nargs="+", default=[64, 48], help="crop sides, each measured (default 64 48)")
    p.add_argument("--epochs", type=int, default=2, help="epochs timed per side (default 2)")
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)
    for s in a.sides:
        try:
            scaled(s)
        except ValueError as e:
            p.error(str(e))
    if a.epochs < 1 or a.threads < 1:
        p.error("--epochs and --threads must be positive")
    import torch

    torch.set_num_threads(a.threads)
    print(f"{a.threads} torch threads, {a.epochs} epochs timed per side\n")
    print("| crop side | frames | rendering (fresh) | crop cache | cached ms/step | the demo's 10,200 steps |")
    print("|---:|:---|---:|---:|---:|---:|")
    for s in a.sides:
        with tempfile.TemporaryDirectory() as tmp:
            print(row(measure(s, a.epochs, Path(tmp))), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
