"""How long each notebook takes under strict nbval, as a student's ``pytest --nbval`` runs it.

    python benchmarks/notebook_times.py [--repeats 2] [--notebooks 01 07 ...] [--solutions] [--out FILE.md]

Each notebook runs alone, ``--repeats`` times, as ``python -m pytest --nbval -q <notebook>`` in a fresh process,
so a time includes Python's start, the kernel's start and importing torch (about 10 s of a short notebook),
which is what the "Run time" line at the top of each notebook and the README's course table quote. The tiny
synthetic scenes are rendered first, outside the timings (a notebook that finds them missing renders them,
about 3 s more). The table gives every repeat's seconds and their median, the cells nbval passed, and the
machine, the commit and the load average at the start: a neighbouring process changes every number, so run it
on an idle machine. It exits 1 when any notebook fails.
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def notebooks(numbers=None, solutions: bool = False) -> list[Path]:
    """The course's notebooks (``notebooks/NN_*.ipynb``) whose two-digit number is in ``numbers`` (all if None),
    and with ``solutions`` their answered versions too, in the course's order."""
    folders = ["notebooks"] + (["solutions"] if solutions else [])
    found = sorted((p for f in folders for p in (ROOT / f).glob("[0-9][0-9]_*.ipynb")),
                   key=lambda p: (p.name, p.parent.name != "notebooks"))
    if numbers is not None:
        unknown = set(numbers) - {p.name[:2] for p in found}
        if unknown:
            raise ValueError(f"no notebook numbered {', '.join(sorted(unknown))}")
        found = [p for p in found if p.name[:2] in set(numbers)]
    return found


def passed_cells(output: str) -> int:
    """The number of passed items in pytest's summary line (``"12 passed in 9.1s"`` -> 12; none -> 0)."""
    m = re.search(r"(\d+) passed", output)
    return int(m.group(1)) if m else 0


def run_one(path: Path) -> tuple[float, int, bool]:
    """``(seconds, cells passed, ok)`` of one ``pytest --nbval`` run of ``path`` in a fresh process."""
    cmd = [sys.executable, "-m", "pytest", "--nbval", "-q", "-p", "no:cacheprovider", str(path.relative_to(ROOT))]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    return seconds, passed_cells(proc.stdout), proc.returncode == 0


def measure(paths: list[Path], repeats: int) -> list[dict]:
    """One row per notebook: ``{"notebook", "seconds": [...], "median", "cells", "ok"}``, the repeats of one
    notebook back to back (so each repeat after the first finds the operating system's file cache warm)."""
    rows = []
    for path in paths:
        runs = [run_one(path) for _ in range(repeats)]
        rows.append({"notebook": f"{path.parent.name}/{path.name}", "seconds": [s for s, _, _ in runs],
                     "median": statistics.median(s for s, _, _ in runs), "cells": max(c for _, c, _ in runs),
                     "ok": all(ok for _, _, ok in runs)})
        print(f"{rows[-1]['notebook']}: " + ", ".join(f"{s:.1f}" for s in rows[-1]["seconds"])
              + " s" + ("" if rows[-1]["ok"] else "  FAILED"), flush=True)
    return rows


def machine() -> str:
    """One line naming the CPU, its bf16 support, the cores, the commit and the load average now."""
    from rgsiam.runtime import cpu_has_native_bf16, cpu_info, usable_cores

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip() or "unknown"
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "unknown"
    bf16 = "native bf16" if cpu_has_native_bf16() else "no native bf16"
    return (f"{cpu_info()['model']} ({bf16}), {usable_cores()} cores, commit {commit}, "
            f"load average {load} at the start")


def report(rows: list[dict], header: str) -> str:
    """The markdown table of :func:`measure`'s rows, under ``header`` (the date and :func:`machine`)."""
    lines = [header, "", "| notebook | cells passed | seconds (each repeat) | median s |", "|:---|---:|:---|---:|"]
    for r in rows:
        each = ", ".join(f"{s:.1f}" for s in r["seconds"])
        lines.append(f"| {r['notebook']} | {r['cells']}{'' if r['ok'] else ' (FAILED)'} | {each} | "
                     f"{r['median']:.1f} |")
    total = sum(r["median"] for r in rows)
    lines += ["", f"Sum of the medians: {total:.0f} s ({total / 60:.1f} min)."]
    return "\n".join(lines) + "\n"


def render_tiny_scenes() -> None:
    """Render the tiny indoor and outdoor scenes if missing, so that no timed notebook renders them."""
    subprocess.run([sys.executable, "-m", "rgsiam", "generate", "--size", "tiny", "--scene", "all"],
                   cwd=ROOT, check=True, capture_output=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=2, help="runs of each notebook (default 2)")
    p.add_argument("--notebooks", nargs="+", metavar="NN", help="two-digit numbers (default: all ten)")
    p.add_argument("--solutions", action="store_true", help="time the answered versions in solutions/ too")
    p.add_argument("--out", type=Path, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    try:
        paths = notebooks(args.notebooks, args.solutions)
    except ValueError as e:
        p.error(str(e))
    render_tiny_scenes()
    header = f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {machine()}."
    rows = measure(paths, args.repeats)
    text = report(rows, header)
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
