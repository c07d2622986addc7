"""Learning-rate and length sweep on the test split, from before the validation split (a record, not a selection).

    python benchmarks/lr_sweep.py --preset tiny --lrs 1e-5 1e-4 3e-4 1e-3 3e-3 --epochs 4 8
    python benchmarks/lr_sweep.py --preset cpu --lrs 1e-4 1e-3 --epochs 4 8 --backbones resnet18 compact

Each cell trains the full model (G+C+R+M) with one seed on the synthetic indoor scene and reports the median
test errors and the training time; results are appended to ``benchmarks/lr_sweep.md`` (markdown) and printed.
It reads the test split, so nothing may be chosen from it: settings are chosen on validation by the protocol
(``rgsiam.protocol``, ``results/protocol.md``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from rgsiam.config import Config  # noqa: E402
from rgsiam.train import fit  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--lrs", type=float, nargs="+", default=[1e-5, 1e-4, 3e-4, 1e-3, 3e-3])
    ap.add_argument("--epochs", type=int, nargs="+", default=None)
    ap.add_argument("--backbones", nargs="+", default=None)
    ap.add_argument("--sizes", type=int, nargs="+", default=None, help="image sizes (crop); resize = 1.125x")
    ap.add_argument("--scene", default="indoor")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "lr_sweep.md"))
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    base = Config.preset(a.preset)
    rows = []
    for bb in a.backbones or [base.backbone]:
        for size in a.sizes or [base.image_size]:
            for ep in a.epochs or [base.epochs]:
                for lr in a.lrs:
                    cfg = Config.preset(a.preset, lr=lr, epochs=ep, backbone=bb, image_size=size,
                                        resize=int(round(size * 1.125)), eval_every=0, scene=a.scene, seed=a.seed)
                    t = time.perf_counter()
                    m = fit(cfg, progress=False)["metrics"]
                    row = (a.preset, a.scene, bb, size, ep, lr, m["median_pos"], m["median_rot"], m["steps"],
                           time.perf_counter() - t)
                    rows.append(row)
                    print("| " + " | ".join(_fmt(v) for v in row) + " |", flush=True)
    out = Path(a.out)
    new = not out.exists()
    with open(out, "a") as f:
        if new:
            f.write("# Learning-rate / length sweeps (benchmarks/lr_sweep.py)\n\n")
        f.write(f"\n`{' '.join(sys.argv[1:]) or '(defaults)'}` on {time.strftime('%Y-%m-%d')}, torch "
                f"{torch.__version__}, {torch.get_num_threads()} threads\n\n")
        f.write("| preset | scene | backbone | px | epochs | lr | median m | median deg | steps | seconds |\n")
        f.write("|:---|:---|:---|---:|---:|---:|---:|---:|---:|---:|\n")
        for row in rows:
            f.write("| " + " | ".join(_fmt(v) for v in row) + " |\n")
    return 0


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if v < 0.01 else f"{v:.3f}"
    return str(v)


if __name__ == "__main__":
    raise SystemExit(main())
