"""Training speed of the demo with and without the frozen-stem cache (``Config.stem_crops``), one process.

    python benchmarks/stem_cache.py [--epochs 3] [--threads 1] [--crops 8]
    python benchmarks/stem_cache.py --cached-only --freeze 2 3 4 --amp off auto   # cached step by depth

The demo's configuration (``rgsiam.demo.demo_config("cpu")``: the 16-sequence scene, two frozen blocks unless
``--freeze``) trains ``--epochs`` epochs uncached and then cached (``stem_crops=--crops``), each under
``max_steps`` so the cosine schedule is the demo's whole run's; it prints, for each number of frozen blocks and
each ``amp`` setting, the seconds per optimiser step of each, their ratio, the seconds to build the cache once
(under the run's autocast, as the trainer does) and the projection to the demo's epochs. The scene is
rendered first if missing. Run it on an idle machine: a neighbouring process changes every number.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def measure(epochs: int, crops: int, root=None, freeze: int | None = None, amp: str = "auto",
            cached_only: bool = False) -> dict:
    """``{"uncached", "cached"}`` seconds per step over ``epochs`` epochs (``uncached`` is None with
    ``cached_only``), ``cache_seconds`` (building the cache once), ``steps_per_epoch``, ``epochs`` (the demo's),
    ``freeze`` and ``bf16`` (what ``amp`` resolved to)."""
    import torch

    from rgsiam import build, train
    from rgsiam.demo import demo_config
    from rgsiam.runtime import resolve_amp

    over = {"root": root, "amp": amp, **({"freeze_blocks": freeze} if freeze is not None else {})}
    cfg = demo_config("cpu", **over)
    splits = build.build_splits(cfg)  # renders the scene if missing, outside the timings
    stem = build.freeze(cfg, build.build_model(cfg))
    bf16 = resolve_amp(cfg.amp, torch.device("cpu"))
    t0 = time.perf_counter()
    build.build_crop_cache(cfg.replace(stem_crops=crops), stem, splits.train, amp=bf16)
    cache_seconds = time.perf_counter() - t0
    steps = -(-len(splits.train) // cfg.batch_size)
    out = {"cache_seconds": cache_seconds, "steps_per_epoch": steps, "epochs": cfg.epochs, "crops": crops,
           "freeze": cfg.freeze_blocks, "bf16": bf16, "uncached": None}
    for name, c in (("uncached", 0), ("cached", crops)):
        if c == 0 and cached_only:
            continue
        r = train.fit(cfg.replace(stem_crops=c, max_steps=epochs * steps, eval_every=0), progress=False)
        out[name] = r["metrics"]["train_seconds"] / r["metrics"]["steps"]
    return out


def row(m: dict, threads: int) -> str:
    """One markdown row of :func:`measure`'s result."""
    total = m["steps_per_epoch"] * m["epochs"]
    unc = m["uncached"]
    cells = [threads, m["freeze"], "bf16" if m["bf16"] else "fp32",
             f"{unc * 1e3:.1f}" if unc else "-", f"{m['cached'] * 1e3:.1f}",
             f"{m['cached'] / unc:.3f}" if unc else "-", f"{unc * total:.0f} s" if unc else "-",
             f"{m['cached'] * total:.0f} s", f"{m['cache_seconds']:.1f} s"]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=3, help="epochs timed per variant (default 3)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--crops", type=int, default=8, help="cached crops per image (default 8)")
    p.add_argument("--freeze", type=int, nargs="*", help="frozen blocks, each measured (default: the demo's)")
    p.add_argument("--amp", nargs="*", default=["auto"], choices=["auto", "bf16", "off"],
                   help="autocast settings, each measured (default: auto)")
    p.add_argument("--cached-only", action="store_true", help="time the cached step only")
    p.add_argument("--root", help="where the scene is rendered (default: rgsiam.data.default_root())")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    print(f"{a.epochs} epochs timed per variant, {a.crops} cached crops per image\n")
    print("| torch threads | frozen blocks | precision | uncached ms/step | cached ms/step | cached / uncached | "
          "demo's epochs uncached | demo's epochs cached | building the cache |")
    print("|---:|---:|:---|---:|---:|---:|---:|---:|---:|")
    for freeze in a.freeze or [None]:
        for amp in a.amp:
            print(row(measure(a.epochs, a.crops, a.root, freeze, amp, a.cached_only), a.threads), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
