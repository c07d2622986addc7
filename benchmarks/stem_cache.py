"""Training speed of the demo with and without the frozen-stem cache (``Config.stem_crops``), one process.

    python benchmarks/stem_cache.py [--epochs 3] [--threads 1] [--crops 8]

The demo's configuration (``rgsiam.cli.demo_config("cpu")``: two frozen blocks, the 16-sequence scene)
trains ``--epochs`` epochs uncached and then cached (``stem_crops=--crops``), each under ``max_steps`` so the
cosine schedule is the demo's whole run's; it prints the seconds per optimiser step of each, their ratio, the
seconds to build the cache once, and the projection to the demo's epochs. The scene is rendered first if
missing. Run it on an idle machine: a neighbouring process changes both numbers.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def measure(epochs: int, crops: int, root=None) -> dict:
    """``{"uncached", "cached"}`` seconds per step over ``epochs`` epochs, ``cache_seconds`` (building the
    cache once), ``steps_per_epoch`` and ``epochs`` (the demo's)."""
    from rgsiam import build, train
    from rgsiam.cli import demo_config

    cfg = demo_config("cpu", root=root)
    splits = build.build_splits(cfg)  # renders the scene if missing, outside the timings
    model = build.build_model(cfg)
    stem = build.freeze(cfg, model)
    t0 = time.perf_counter()
    build.build_crop_cache(cfg.replace(stem_crops=crops), stem, splits.train)
    cache_seconds = time.perf_counter() - t0
    steps = -(-len(splits.train) // cfg.batch_size)
    out = {"cache_seconds": cache_seconds, "steps_per_epoch": steps, "epochs": cfg.epochs, "crops": crops}
    for name, c in (("uncached", 0), ("cached", crops)):
        r = train.fit(cfg.replace(stem_crops=c, max_steps=epochs * steps, eval_every=0), progress=False)
        out[name] = r["metrics"]["train_seconds"] / r["metrics"]["steps"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=3, help="epochs timed per variant (default 3)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--crops", type=int, default=8, help="cached crops per image (default 8)")
    p.add_argument("--root", help="where the scene is rendered (default: rgsiam.data.default_root())")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    m = measure(a.epochs, a.crops, a.root)
    total = m["steps_per_epoch"] * m["epochs"]
    print(f"{a.threads} thread(s), {a.epochs} epochs of {m['steps_per_epoch']} steps each:")
    print(f"  uncached  {m['uncached'] * 1e3:.1f} ms/step -> {m['uncached'] * total:.0f} s for the demo's "
          f"{m['epochs']} epochs")
    print(f"  cached    {m['cached'] * 1e3:.1f} ms/step -> {m['cached'] * total:.0f} s, plus "
          f"{m['cache_seconds']:.1f} s to build the cache of {m['crops']} crops per image")
    print(f"  ratio cached / uncached per step: {m['cached'] / m['uncached']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
