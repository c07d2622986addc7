"""Fine-tuning G from the shipped weights or from a rerun of their recipe (benchmarks/weights_rerun.md).

    python benchmarks/weights_rerun.py --collect /tmp/wr   # run folders shipped-sN, rerun-sN -> records
    python benchmarks/weights_rerun.py --write             # the records' tables into weights_rerun.md

The run folders are ``python -m rgsiam train --preset cpu --terms G --seed N`` (``shipped-sN``) and the same
with ``--weights <rerun file>`` (``rerun-sN``); the records keep each final model's medians and training time.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rgsiam.protocol_report import t_interval  # noqa: E402

HERE = Path(__file__).resolve().parent
RECORDS = HERE / "weights_rerun_runs"
REPORT = HERE / "weights_rerun.md"
SPLITS = ("train", "val", "test")
MARK = "## Runs"


def collect(runs_dir: Path, out: Path = RECORDS) -> list[Path]:
    """One record per run folder ``<file>-s<seed>`` of ``runs_dir``: its config's start and the medians."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for run in sorted(p for p in Path(runs_dir).iterdir() if (p / "metrics.json").is_file()):
        m, cfg = (json.loads((run / f).read_text()) for f in ("metrics.json", "config.json"))
        start, seed = run.name.rsplit("-s", 1)
        med = {"train": m["train"], "val": m["val"], "test": m}
        rec = {"start": start, "seed": int(seed), "weights_path": cfg.get("weights_path"),
               "terms": cfg["terms"], "train_seconds": m["train_seconds"],
               **{s: [round(med[s]["median_pos"], 4), round(med[s]["median_rot"], 2)] for s in SPLITS}}
        path = out / f"{run.name}.json"
        path.write_text(json.dumps(rec, indent=1) + "\n")
        written.append(path)
    return written


def _records(records: Path) -> dict[tuple[str, int], dict]:
    recs = [json.loads(p.read_text()) for p in sorted(Path(records).glob("*.json"))]
    if not recs:
        raise SystemExit(f"no records in {records}")
    return {(r["start"], r["seed"]): r for r in recs}


def report(records: Path = RECORDS) -> str:
    """The per-run table and the per-seed ratios rerun / shipped of the median position error."""
    recs = _records(records)
    lines = [MARK, "", "| start | seed | train | val | test (once) | train s |", "|:---|---:|:---|:---|:---|---:|"]
    for (start, seed), r in sorted(recs.items()):
        cells = [f"{r[s][0]:.3f} m, {r[s][1]:.2f}°" for s in SPLITS]
        lines.append(f"| {start} | {seed} | {' | '.join(cells)} | {r['train_seconds']:.0f} |")
    seeds = sorted(s for (start, s) in recs if start == "rerun" and ("shipped", s) in recs)
    lines += ["", "Per-seed ratio rerun / shipped of the median position error (below 1: the rerun file is better):", "",
              "| split | per seed | mean ± std | 95 % t interval |", "|:---|:---|:---|:---|"]
    for split in SPLITS:
        ratios = [recs[("rerun", s)][split][0] / recs[("shipped", s)][split][0] for s in seeds]
        if len(ratios) > 1:
            mean, sd, lo, hi = t_interval(ratios)
            stats = f"{mean:.3f} ± {sd:.3f} | [{lo:.3f}, {hi:.3f}]"
        else:
            stats = f"{ratios[0]:.3f} | —"
        lines.append(f"| {split} | {', '.join(f'{v:.3f}' for v in ratios)} | {stats} |")
    return "\n".join(lines) + "\n"


def write(records: Path = RECORDS, path: Path = REPORT) -> None:
    """Replace the part of ``path`` from ``## Runs`` to the next ``## `` heading with :func:`report`."""
    text = path.read_text()
    head, sep, rest = text.partition(MARK)
    tail = rest[rest.find("\n## "):] if "\n## " in rest else ""
    path.write_text(head + report(records) + (tail if tail else ""))


def main(argv=None) -> int:
    """``--collect DIR`` makes records from run folders; ``--write`` puts the tables into the report; both print
    the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--collect", type=Path, help="folder of run folders shipped-sN and rerun-sN")
    ap.add_argument("--write", action="store_true", help=f"rewrite the {MARK} section of {REPORT.name}")
    a = ap.parse_args(argv)
    if a.collect:
        print("\n".join(str(p) for p in collect(a.collect)))
    if a.write:
        write()
    print(report())
    return 0


if __name__ == "__main__":
    sys.exit(main())
