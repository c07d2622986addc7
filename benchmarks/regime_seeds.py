"""The regime issue's three-seed table: G from scratch, G pretrained, full model pretrained, at the `cpu` preset.

Each run is the preset as it stands (30 epochs, cosine lr, validation on sequence 5, test evaluated once on the
final model). Per run it records train / val / test medians, the test medians over the look-alike frames (GIST
nearest training image taken > 1 m or > 45 deg away, ``rgsiam.evaluate.lookalike_evaluation``), the MDLoss
hinge-active share of steps (``L_metric > 0``, logged every step) and the wall and CPU time.

    python benchmarks/regime_seeds.py --shard 0/2 &   # one torch thread per process
    python benchmarks/regime_seeds.py --shard 1/2
    python benchmarks/regime_seeds.py --report       # -> results/regime.md

Runs are written to ``results/regime/<name>-seed<k>.json`` and skipped when present (resumable).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

OUT = Path(__file__).resolve().parents[1] / "results" / "regime"
RUNS = {"G-scratch": dict(terms="G", pretrained=False), "G-pretrained": dict(terms="G", pretrained=True),
        "full-pretrained": dict(terms="G+C+R+M", pretrained=True)}
SEEDS = (0, 1, 2)


def run_one(name: str, seed: int) -> dict:
    """Train one configuration with the cpu preset and return its record."""
    from rgsiam import evaluate as E
    from rgsiam.build import build_splits
    from rgsiam.config import preset
    from rgsiam.train import fit

    cfg = preset("cpu", seed=seed, log_every=1, **RUNS[name])
    t0, c0 = time.time(), time.process_time()
    res = fit(cfg, out_dir=None, progress=False)
    wall, cpu = time.time() - t0, time.process_time() - c0
    splits = build_splits(cfg)
    pred = E.predict(res["model"], splits.test)
    look = E.lookalike_evaluation(pred, splits.train_eval, splits.test, kind=cfg.scene, size=64)
    steps = res["history"]["steps"]
    metric = [s["L_metric"] for s in steps if "L_metric" in s]
    m = res["metrics"]
    return dict(name=name, seed=seed, terms=cfg.terms, pretrained=cfg.pretrained, epochs=cfg.epochs,
                steps=len(steps), wall_seconds=round(wall, 1), cpu_seconds=round(cpu, 1),
                train=[m["train"]["median_pos"], m["train"]["median_rot"]],
                val=[m["val"]["median_pos"], m["val"]["median_rot"]], test=[m["median_pos"], m["median_rot"]],
                lookalike=[look["lookalike"]["median_pos"], look["lookalike"]["median_rot"]],
                lookalike_share=look["share"],
                hinge_active_share=(sum(v > 0 for v in metric) / len(metric)) if metric else None,
                val_curve=[(e["epoch"], e["median_pos"]) for e in res["history"]["evals"]])


def report() -> str:
    """results/regime.md from the JSON records."""
    from rgsiam.protocol_report import t_interval

    rows = [json.loads(p.read_text()) for p in sorted(OUT.glob("*.json"))]
    f = lambda v: f"{v[0]:.3f} m, {v[1]:.1f}°"  # noqa: E731
    lines = ["# The regime on the synthetic indoor scene, three seeds", "",
             "Written by `python benchmarks/regime_seeds.py` (two shards of one torch thread, then `--report`).",
             "Preset `cpu` as it stands: compact CNN, 64 px crops of 72, batch 32 Next pairs, 30 epochs, cosine lr",
             "1e-3 -> 0, validation = training sequence 5, test = sequences 3 and 6 evaluated once, on the final",
             "model. Look-alike: test frames whose GIST-nearest training image was taken > 1 m or > 45° away.", "",
             "| run | seed | train | val | test | test, look-alike (share) | hinge-active steps | wall s (CPU s) |",
             "|:---|---:|:---|:---|:---|:---|---:|---:|"]
    for r in rows:
        h = "--" if r["hinge_active_share"] is None else f"{100 * r['hinge_active_share']:.1f}%"
        lines.append(f"| {r['name']} | {r['seed']} | {f(r['train'])} | {f(r['val'])} | {f(r['test'])} | "
                     f"{f(r['lookalike'])} ({100 * r['lookalike_share']:.0f}%) | {h} | "
                     f"{r['wall_seconds']:.0f} ({r['cpu_seconds']:.0f}) |")
    lines += ["", "Paired ratios of median position error (per seed, then mean ± sample std and a 95 % t interval",
              "over the 3 seeds; below 1: the first run is better):", "",
              "| ratio | split | per seed | mean ± std | 95 % interval |", "|:---|:---|:---|:---|:---|"]
    by = {(r["name"], r["seed"]): r for r in rows}
    for a, b in (("G-pretrained", "G-scratch"), ("full-pretrained", "G-pretrained"), ("full-pretrained", "G-scratch")):
        for split in ("val", "test", "lookalike"):
            ratios = [by[a, s][split][0] / by[b, s][split][0] for s in SEEDS if (a, s) in by and (b, s) in by]
            if len(ratios) < 2:
                continue
            m, sd, lo, hi = t_interval(ratios)  # any number of seeds (a fixed quantile table stopped at 5)
            lines.append(f"| {a} / {b} | {split} | {', '.join(f'{v:.3f}' for v in ratios)} | {m:.3f} ± {sd:.3f} | "
                         f"[{lo:.3f}, {hi:.3f}] |")
    lines += ["", "Validation curves (epoch: median position error, m):", ""]
    for r in rows:
        curve = ", ".join(f"{e}: {v:.3f}" for e, v in r["val_curve"])
        lines.append(f"- {r['name']} seed {r['seed']}: {curve}")
    return "\n".join(lines) + "\n"


READING = "\n## What this says"  # the hand-written reading after the generated part starts here


def with_reading(generated: str, existing: str) -> str:
    """``generated`` followed by ``existing``'s hand-written reading (from :data:`READING` on), so that
    regenerating the records' part keeps the prose."""
    at = existing.find(READING)
    return generated if at < 0 else generated.rstrip("\n") + "\n" + existing[at:]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shard", default="0/1", help="i/n: run every n-th job starting at i")
    ap.add_argument("--report", action="store_true", help="write results/regime.md from the records")
    a = ap.parse_args(argv)
    if a.report:
        path = OUT.parent / "regime.md"
        path.write_text(with_reading(report(), path.read_text() if path.is_file() else ""))
        return
    torch.set_num_threads(1)
    i, n = (int(v) for v in a.shard.split("/"))
    OUT.mkdir(parents=True, exist_ok=True)
    jobs = [(name, s) for s in SEEDS for name in RUNS][i::n]
    for name, seed in jobs:
        path = OUT / f"{name}-seed{seed}.json"
        if path.exists():
            continue
        rec = run_one(name, seed)
        path.write_text(json.dumps(rec, indent=1) + "\n")
        print(name, seed, rec["val"], rec["test"], rec["wall_seconds"], flush=True)


if __name__ == "__main__":
    main()
