"""Retrain committed ablation runs from their recorded configuration and compare the numbers bit for bit.

    python benchmarks/reproduce.py indoor/GCRM-md-next/seed1 outdoor/G-next/seed0

Each run id is looked up in ``results/ablation.json``; its ``config`` is trained again with one torch thread
(the committed runs used one: floating-point sums depend on the thread count) and the final model's test,
validation and training medians must equal the committed ones exactly. Prints one line per run and exits 1 on
any difference.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

RESULTS = Path(__file__).resolve().parents[1] / "results" / "ablation.json"


def reproduce(rid: str, results: dict) -> bool:
    from rgsiam.config import Config
    from rgsiam.train import fit

    rec = results["runs"][rid]
    cfg = Config.from_dict(rec["config"])
    t = time.perf_counter()
    m = fit(cfg, out_dir=None, progress=False)["metrics"]
    got = [m["median_pos"], m["median_rot"], m["val"]["median_pos"], m["train"]["median_pos"]]
    want = [rec["median_pos"], rec["median_rot"], rec["val"]["median_pos"], rec["train"]["median_pos"]]
    same = got == want
    print(f"{rid}: test {got[0]!r} m, {got[1]!r} deg, val {got[2]!r} m, train {got[3]!r} m "
          f"({'identical to' if same else 'DIFFERENT from'} the committed {want}) in {time.perf_counter() - t:.0f} s")
    return same


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="run ids of results/ablation.json, e.g. outdoor/G-next/seed0")
    p.add_argument("--results", default=str(RESULTS))
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    results = json.loads(Path(a.results).read_text())
    unknown = [r for r in a.runs if r not in results["runs"]]
    if unknown:
        p.error(f"not in {a.results}: {', '.join(unknown)}")
    return 0 if all([reproduce(r, results) for r in a.runs]) else 1


if __name__ == "__main__":
    sys.exit(main())
