"""Tables of the regime sweep: ``python benchmarks/regime_report.py`` reads ``benchmarks/regime_runs/*.json``
(written by benchmarks/regime_sweep.py) and prints markdown: the medians per split, the timings with the load
average, the validation curves, the swing of the last evaluations, and the MDLoss hinge statistics."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fmt(d):
    return f"{d['median_pos']:.3f} m, {d['median_rot']:.1f}°" if d else "--"


def main(argv=None):
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder", nargs="?", default=str(ROOT / "benchmarks" / "regime_runs"),
                   help="folder of the sweep's JSON records (default: benchmarks/regime_runs)")
    folder = Path(p.parse_args(argv).folder)
    runs = sorted((json.loads(p.read_text()) for p in folder.glob("*.json")), key=lambda r: r["args"]["name"])
    out = ["| run | scene | terms | init | frozen blocks | crops | epochs | schedule | train | val | test | "
           "train s (CPU s) | run s (CPU s) | load avg start/end |", "|" + ":---|" * 14]
    for r in runs:
        a = r["args"]
        out.append(f"| {a['name']} | {a['scene']} | {a['terms']} | {a['init']} | {a['freeze']} | {a['crops']} | "
                   f"{a['epochs']} | {a['schedule']} | {fmt(r['train'])} | {fmt(r['val'])} | {fmt(r.get('test'))} | "
                   f"{r['train_seconds']} ({r.get('train_cpu_seconds', '--')}) | {r['total_seconds']} "
                   f"({r.get('total_cpu_seconds', '--')}) | {r['load_start'][0]:.1f} / {r['load_end'][0]:.1f} |")
    out += ["", "Validation curves (median position error, m, at the epochs listed) and the swing of the last three "
            "evaluations (max - min):", "", "| run | curve | swing of last 3 |", "|:---|:---|---:|"]
    for r in runs:
        c = r["curve"]
        last = [e["val_pos"] for e in c[-3:]]
        curve = ", ".join(f"{e['epoch']}: {e['val_pos']:.3f}" for e in c)
        out.append(f"| {r['args']['name']} | {curve} | {max(last) - min(last):.3f} |")
    out += ["", "MDLoss hinge (alpha of the run): share of steps where it is non-zero for at least one pair, mean share "
            "of pairs, the same in the last epoch; alpha* = (||f - f_ref|| - d_x) / d_q over the training pairs after "
            "training (the hinge acts on a pair for alpha > alpha*): 10 %, 50 %, 90 % quantiles.", "",
            "| run | alpha | steps active | pairs active | steps active, last epoch | alpha* q10 / q50 / q90 | "
            "median ||f - f_ref|| | median margin |", "|:---|---:|---:|---:|---:|:---|---:|---:|"]
    for r in runs:
        s = r.get("alpha_star") or {}
        astar = f"{s['q10']:.0f} / {s['q50']:.0f} / {s['q90']:.0f}" if s else "--"
        out.append(f"| {r['args']['name']} | {r['args']['alpha']:g} | {r['hinge_any_share']:.1%} | "
                   f"{r['hinge_pair_share']:.1%} | {r['hinge_last_epoch_any']:.1%} | {astar} | "
                   f"{s.get('feat_dist_median', float('nan')):.2f} | {s.get('margin_median', float('nan')):.2f} |")
    text = "\n".join(out) + "\n"
    print(text)
    return text


if __name__ == "__main__":
    main(sys.argv[1:])
