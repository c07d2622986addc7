"""Supplement 1 of ``results/protocol.md``: the Siamese baseline indoors at a margin chosen on validation.

    python benchmarks/siamese_margin.py --shard 0/2 & python benchmarks/siamese_margin.py --shard 1/2   # resumable
    python benchmarks/siamese_margin.py --report                          # -> results/siamese_margin.md

At the paper's fixed margin of 1e-3 the Siamese loss never binds, so stage C's G+C+R+Siamese runs are G+C+R bit
for bit. Here the margin is chosen from ``GRID`` on the validation sequence (one run each at the selection seed),
then the chosen margin runs at ``SEEDS``; every run uses stage C's configuration of ``indoor/GCRM-siamese-next``
with only ``margin`` and ``seed`` changed. Records (same fields as ``results/ablation.json``, evidence included)
go to ``results/siamese_margin/runs.json``, their compact histories
to ``results/siamese_margin/histories/``; checkpoints to ``runs/siamese_margin/``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GRID = (0.1, 0.3, 1.0, 3.0)
SEEDS = (0, 1, 2)
SELECTION_SEED = 100
BASE_RUN = "indoor/GCRM-siamese-next/seed0"
ABLATION = ROOT / "results" / "ablation.json"
OUT = ROOT / "results" / "siamese_margin" / "runs.json"
RUNS_DIR = ROOT / "runs" / "siamese_margin"
REPORT = ROOT / "results" / "siamese_margin.md"


def _base():
    from rgsiam.config import Config

    return Config.from_dict(json.loads(ABLATION.read_text())["runs"][BASE_RUN]["config"])


def selection_items() -> list:
    base = _base()
    return [(f"select/margin{m:g}", {"margin": m, "seed": SELECTION_SEED}, base.replace(margin=m, seed=SELECTION_SEED))
            for m in GRID]


def choose(runs: dict) -> float | None:
    """The margin of ``GRID`` with the lowest validation median position error (ties: the earlier); None until
    every selection run is recorded."""
    vals = [runs.get(f"select/margin{m:g}") for m in GRID]
    if any(v is None for v in vals):
        return None
    best = min(range(len(GRID)), key=lambda i: (round(vals[i]["val"]["median_pos"], 3), i))
    return GRID[best]


def final_items(margin: float) -> list:
    base = _base()
    return [(f"indoor/GCRM-siamese-m{margin:g}-next/seed{s}", {"margin": margin, "seed": s},
             base.replace(margin=margin, seed=s)) for s in SEEDS]


def run_shard(index: int, count: int, poll: float = 20.0) -> None:
    from rgsiam.ablate import load_results, train_items

    OUT.parent.mkdir(parents=True, exist_ok=True)
    sel = selection_items()
    results = load_results(OUT)
    train_items(results, OUT, sel[index::count], RUNS_DIR, True, f"select {index}/{count}", evidence=True)
    while (margin := choose(load_results(OUT)["runs"])) is None:
        time.sleep(poll)  # another shard's selection run is still training
    print(f"chosen margin {margin:g} (validation)", flush=True)
    results = load_results(OUT)
    train_items(results, OUT, final_items(margin)[index::count], RUNS_DIR, True, f"seeds {index}/{count}",
                evidence=True)


def report() -> str:

    from rgsiam.protocol_report import t_interval

    runs = json.loads(OUT.read_text())["runs"]
    stage_c = json.loads(ABLATION.read_text())["runs"]
    margin = choose(runs)
    if margin is None:
        raise SystemExit("siamese_margin --report: the selection runs are not all recorded yet; run the shards first")
    lines = ["# Supplement 1: the Siamese baseline at a margin chosen on validation (synthetic indoor)", "",
             "Protocol: `results/protocol.md`, supplement 1 (written before its runs, after stage C's results had been "
             "read; a follow-up analysis, not part of the protocol fixed before stage C). Written by "
             "`python benchmarks/siamese_margin.py --report`.", "",
             f"## Selection (seed {SELECTION_SEED}, final model, validation median)", "",
             "| margin | validation | Siamese loss non-zero on steps |", "|---:|---:|---:|"]
    for m in GRID:
        r = runs[f"select/margin{m:g}"]
        lines.append(f"| {m:g} | {r['val']['median_pos']:.3f} m, {r['val']['median_rot']:.1f}° | "
                     f"{r['evidence']['metric_active']:.1%} |")
    lines += ["", f"Chosen: margin {margin:g}.", "", "## Runs at the chosen margin", "",
              "| seed | train | val | test | test, look-alike | Siamese loss non-zero | wall s |",
              "|---:|---:|---:|---:|---:|---:|---:|"]
    # (Siamese at 1e-3 is G+C+R bit for bit in stage C, so "/ G+C+R" is also "/ Siamese at the paper's margin")
    ratios = {"MDLoss / Siamese (chosen margin)": [], "Siamese (chosen margin) / G+C+R": [],
              "MDLoss / G+C+R (the same seeds)": []}
    look = {k: [] for k in ratios}
    for s in SEEDS:
        r = runs.get(f"indoor/GCRM-siamese-m{margin:g}-next/seed{s}")
        if r is None:
            continue
        lines.append(f"| {s} | {r['train']['median_pos']:.3f} | {r['val']['median_pos']:.3f} | "
                     f"{r['median_pos']:.3f} m, {r['median_rot']:.1f}° | "
                     f"{r['evidence']['lookalike']['median_pos']:.3f} | {r['evidence']['metric_active']:.1%} | "
                     f"{r['wall_seconds']:.0f} |")
        others = {"MDLoss / Siamese (chosen margin)": (stage_c[f"indoor/GCRM-md-next/seed{s}"], r),
                  "Siamese (chosen margin) / G+C+R": (r, stage_c[f"indoor/GCR-next/seed{s}"]),
                  "MDLoss / G+C+R (the same seeds)": (stage_c[f"indoor/GCRM-md-next/seed{s}"],
                                                      stage_c[f"indoor/GCR-next/seed{s}"])}
        for k, (a, b) in others.items():
            ratios[k].append(a["median_pos"] / b["median_pos"])
            look[k].append(a["evidence"]["lookalike"]["median_pos"] / b["evidence"]["lookalike"]["median_pos"])
    lines += ["", "## Paired ratios of median test position error (per seed; mean ± sample std, 95 % t interval)", "",
              "| ratio | frames | per seed | mean ± std | 95 % interval | verdict |", "|:---|:---|:---|---:|---:|:---|"]
    for k in ratios:
        for frames, vals in (("all", ratios[k]), ("look-alike", look[k])):
            if len(vals) < 2:
                continue
            mean, sd, lo, hi = t_interval(vals)
            verdict = "helps" if hi < 1 else "hurts" if lo > 1 else "cannot tell"
            lines.append(f"| {k} | {frames} | {', '.join(f'{v:.3f}' for v in vals)} | {mean:.3f} ± {sd:.3f} | "
                         f"[{lo:.3f}, {hi:.3f}] | {verdict} |")
    lines.append("")
    text = "\n".join(lines)
    REPORT.write_text(text)
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--shard", default="0/1", help="I/N: run every N-th job from the I-th (default 0/1)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process (default 1)")
    p.add_argument("--report", action="store_true", help=f"write {REPORT.relative_to(ROOT)} from the records")
    a = p.parse_args(argv)
    if a.report:
        print(report())
        return 0
    import torch

    torch.set_num_threads(a.threads)
    i, n = (int(v) for v in a.shard.split("/"))
    if not 0 <= i < n:
        p.error(f"--shard I/N needs 0 <= I < N; got {a.shard}")
    run_shard(i, n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
