"""The ablation report: ``ablation.md`` (each table in the paper's format, ours beside the paper's published
Average as a reference), the headline ratios, the scene checks, and one bar chart per table and scene.

Every function reads the results dict of ``rgsiam.ablate.run_suite`` (as in ``ablation.json``) and trains nothing.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Sequence

from .config import atomic_write_text
from .evaluate import mean_std, to_markdown
from .scene_checks import aliasing_figure, similarity_figure, similarity_markdown
from .suite import FULL, GCR, SCENES, TABLES, Run, paper_label, run_id

__all__ = ["RATIOS", "mean_std_text", "headline_ratios", "ablation_table", "ablation_figure", "write_report",
           "suite_command"]


def _seed_values(results: dict, kind: str, run: Run, seeds: int):
    pos, rot = [], []
    for s in range(seeds):
        rec = results["runs"].get(run_id(kind, run, s))
        if rec is not None:
            pos.append(rec["median_pos"])
            rot.append(rec["median_rot"])
    return (pos, rot) if pos else None


# (name, numerator run, denominator run): the effect sizes of the report (median position error ratios)
RATIOS = [
    ("full / G (relative geometry vs PoseNet-style global loss)", FULL, Run("G")),
    ("G+C+R / G", GCR, Run("G")),
    ("full / G+C+R (adding MDLoss)", FULL, GCR),
    ("Next / Random pairs (full loss)", FULL, Run("G+C+R+M", pairs="random")),
    ("MDLoss / Siamese (G+C+R + metric)", FULL, Run("G+C+R+M", metric="siamese")),
    ("MDLoss / Triplet (G+C+R + metric)", FULL, Run("G+C+R+M", metric="triplet")),
]


def mean_std_text(v: Sequence[float], digits: int = 3) -> str:
    """``"0.650 ± 0.212"``: mean ± sample standard deviation of ``v`` (just the value for one element)."""
    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    mean, std = mean_std(v)
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def headline_ratios(results: dict, kind: str, seeds: int = 3) -> list[dict]:
    """Per ratio of :data:`RATIOS` with both runs done for at least one common seed: the per-seed ratios of median
    position (and orientation) errors, ``{"name", "seeds", "pos", "rot"}`` (lists, one value per seed); ratios
    below 1 mean the numerator configuration is better."""
    out = []
    for name, num, den in RATIOS:
        pos, rot, done = [], [], []
        for s in range(seeds):
            a, b = results["runs"].get(run_id(kind, num, s)), results["runs"].get(run_id(kind, den, s))
            if a and b:
                pos.append(a["median_pos"] / b["median_pos"])
                rot.append(a["median_rot"] / b["median_rot"])
                done.append(s)
        if done:
            out.append({"name": name, "seeds": done, "pos": pos, "rot": rot})
    return out


def _checks_markdown(results: dict, scenes: Sequence[str], seeds: int) -> list[str]:
    """The scene checks (mean-pose baseline, aliasing) and the headline ratios."""
    return (_baseline_markdown(results, scenes, seeds) + _aliasing_markdown(results, scenes)
            + _ratios_markdown(results, scenes, seeds))


def _baseline_markdown(results: dict, scenes: Sequence[str], seeds: int) -> list[str]:
    base, rows = results.get("baseline", {}), []
    for kind in scenes:
        if kind not in base:
            continue
        b = base[kind]
        g = _seed_values(results, kind, Run("G"), seeds)
        g_text = "—" if g is None else \
            f"{mean_std_text(g[0])} m, {mean_std_text(g[1], 2)}° ({len(g[0])} seed{'s' if len(g[0]) != 1 else ''})"
        ratio = "—" if g is None else mean_std_text([p / b["median_pos"] for p in g[0]])
        rows.append([SCENES[kind][0], f"{b['median_pos']:.3f} m, {b['median_rot']:.2f}°", g_text, ratio])
    if not rows:
        return []
    return ["## Is the scene hard enough? The mean-pose baseline", "",
            f"Median test errors of always answering the mean pose of {_baseline_frames(base, scenes)}, against "
            "the G-only model "
            "(a ratio well below 1 means the global loss alone has learned something):", "",
            to_markdown([["Scene", "mean pose", "G only", "G / mean pose (position)"]] + rows), ""]


def _baseline_frames(base: dict, scenes: Sequence[str]) -> str:
    """Which frames the baseline rows averaged: the runs' training part (``held_out`` recorded, since the rows
    record it) or, for older rows, the whole training set."""
    held = {tuple(base[k]["held_out"]) for k in scenes if k in base and "held_out" in base[k]}
    if not held:
        return "the training set"
    if len(held) > 1:
        return "the frames the runs train on (their validation sequences held out)"
    seqs = next(iter(held))
    if not seqs:
        return "the frames the runs train on"
    return (f"the frames the runs train on (validation sequence{'s' if len(seqs) > 1 else ''} "
            f"{', '.join(map(str, seqs))} held out)")


def _aliasing_markdown(results: dict, scenes: Sequence[str]) -> list[str]:
    lines, alias = [], results.get("aliasing", {})
    for kind in scenes:
        a = alias.get(kind)
        if not a:
            continue
        lines += [f"**Perceptual aliasing, {SCENES[kind][0]}.** Training frames {a['i']} and {a['j']} "
                  f"(`{a['paths'][0]}`, `{a['paths'][1]}`) are {a['position_distance']:.2f} m and "
                  f"{a['rotation_distance']:.0f}° apart, yet their GIST distance is {a['gist_distance']:.3f}, against "
                  f"a median of {a['next_median_gist']:.3f} for frames {a['stride']} apart in one sequence and "
                  f"{a['all_median_gist']:.3f} for all pairs at least {a['min_distance']:g} m apart (the most similar "
                  f"such pair among one training frame in {a['stride']}).", ""]
        if (Path(results.get("_out", ".")) / f"ablation_aliasing_{kind}.png").is_file():
            lines += [f"![aliased pair, {kind}](ablation_aliasing_{kind}.png)", ""]
    return lines


def _ratios_markdown(results: dict, scenes: Sequence[str], seeds: int) -> list[str]:
    lines = []
    for kind in scenes:
        rs = headline_ratios(results, kind, seeds)
        if not rs:
            continue
        if not lines:
            lines += ["## Headline ratios", "",
                      "Ratios of median errors, per seed and then mean ± sample std over seeds (one value: one "
                      "seed, no spread). Below 1: the first configuration is better.", ""]
        rows = [[r["name"], ", ".join(map(str, r["seeds"])), mean_std_text(r["pos"]), mean_std_text(r["rot"])]
                for r in rs]
        lines += [f"{SCENES[kind][0]}:", "",
                  to_markdown([["Ratio", "seeds", "position", "orientation"]] + rows), ""]
    return lines


def ablation_table(results: dict, tkey: str, kind: str, seeds: int = 3) -> dict | None:
    """One ablation table (``tkey`` of :data:`TABLES`, not "similarity") for one scene: ``{"title", "label",
    "rows"}`` (rows of strings for ``rgsiam.evaluate.to_markdown``: our mean ± std over seeds, a ``—`` where a
    column has not been run, and the paper's published Average as a reference row), plus ``"bars"`` / ``"paper"``
    for :func:`ablation_figure`. ``None`` when no column of the table has been run for ``kind``."""
    from . import evaluate as E

    title, stem, cols = TABLES[tkey]
    label = paper_label(stem, kind)
    n_seeds = 0
    ours, paper, bars, bars_paper = {}, {}, {}, {}
    counts = {}
    for col, run, p_in, p_out in cols:
        vals = _seed_values(results, kind, run, seeds)
        if vals and len(vals[0]) == 1:
            vals = (vals[0][0], vals[1][0])  # one seed: a plain value, no "± 0"
            counts[col] = 1
        elif vals:
            counts[col] = len(vals[0])
        ours[col] = vals
        if vals:
            n_seeds = max(n_seeds, counts[col])
            bars[col] = vals
        try:
            paper[col] = E.paper_result(label, p_in if kind == "indoor" else p_out, "Average")
        except ValueError:
            paper[col] = None
        if paper[col] is not None:
            bars_paper[col] = paper[col]
    if not bars:
        return None
    lo = min(counts.values())
    n_text = f"{n_seeds} seed{'s' if n_seeds != 1 else ''}" if lo == n_seeds else f"{lo}-{n_seeds} seeds"
    rows = {f"{SCENES[kind][0]}, ours ({n_text})": ours, f"{SCENES[kind][2]} Average, paper (reference)": paper}
    table = E.results_table(rows, columns=[c for c, *_ in cols], average=False)
    for j, (col, *_) in enumerate(cols):
        if col in counts and counts[col] < n_seeds:  # say which cells rest on fewer seeds than the row
            table[1][j + 1] += f" ({counts[col]} seed{'s' if counts[col] != 1 else ''})"
    return {"title": f"{title}: {SCENES[kind][0]}", "label": label, "bars": bars, "paper": bars_paper,
            "rows": table}


def ablation_figure(table: dict):
    """The paper's bar chart of average errors per configuration (fig:Loss_Pos, fig:Metr_Pos, fig:Ref_Pos, ...)
    for one :func:`ablation_table`: ours (mean, std over seeds as error bars) beside the paper's real-data Average.
    Columns not run yet are left out."""
    from . import plots

    return plots.average_error_bars(table["bars"], paper=table["paper"],
                                    labels=("ours (synthetic)", "paper (reference)"), title=table["title"])


def suite_command(preset: str, seeds: int | None, scenes: Sequence[str] = ("indoor", "outdoor"),
                  tables: Sequence[str] = tuple(TABLES), overrides: dict | None = None, shards: int = 1,
                  out=None, protocol: bool = False) -> str:
    """The ``ablate`` command line of a plain suite (or with ``protocol`` of the protocol, which sets its own
    seeds and tables), for the report's "Written by" line: scenes, tables, overrides and ``out`` where they are
    not the defaults, and ``shards`` processes of one thread each."""
    if protocol:
        parts = ["python -m rgsiam ablate --protocol"] + ([f"--preset {preset}"] if preset != "cpu" else [])
    else:
        parts = [f"python -m rgsiam ablate --preset {preset} --seeds {seeds}"]
    if out is not None and str(out) != "results":
        parts.append(f"--out {shlex.quote(str(out))}")
    if list(scenes) != ["indoor", "outdoor"]:
        parts.append("--scenes " + " ".join(scenes))
    if not protocol and list(tables) != list(TABLES):
        parts.append("--tables " + " ".join(tables))
    parts += [f"--set {shlex.quote(f'{k}={json.dumps(v)}')}" for k, v in sorted((overrides or {}).items())]
    if shards > 1:
        parts.append(f"--shard I/{shards} --threads 1 (I = {', '.join(str(s) for s in range(shards))} in parallel)")
    return " ".join(parts)


def _default_command(meta: dict, seeds: int) -> str:
    return suite_command(meta.get("preset", "?"), seeds, overrides=meta.get("overrides"))


def _save_figure(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)


def run_time(records) -> tuple[float, int]:
    """``(seconds, resumed)``: the wall time of run records summed, and how many of them were resumed.

    A run resumed from its checkpoint records as ``wall_seconds`` only the process that finished it, while its
    ``train_seconds`` add up every part (they travel in the checkpoint). A record marked ``resumed`` (``ablate``
    marks them), or an older one with less wall than training time, counts with the larger of the two, and the
    sum is then a lower bound: the earlier parts' loading and evaluation are not known. An older resumed record
    whose last part outlasted all its training cannot be told apart and counts as it stands. A record without
    ``wall_seconds`` counts with its training time and is not called resumed."""
    total, resumed = 0.0, 0
    for r in records:
        train = r.get("train_seconds", 0.0)
        wall = r.get("wall_seconds", train)
        resumed += bool(r.get("resumed") or wall < train)
        total += max(wall, train)
    return total, resumed


def run_time_text(records, unit: str = "min") -> str:
    """:func:`run_time` in ``unit`` ("min" or "h"): ``"439.5 min"``, or ``"at least 444.5 min (4 runs were
    resumed ...)"``."""
    if unit not in ("min", "h"):
        raise ValueError(f"unit must be 'min' or 'h', got {unit!r}")
    seconds, resumed = run_time(records)
    value = f"{seconds / 60:.1f} min" if unit == "min" else f"{seconds / 3600:.1f} h"
    if not resumed:
        return value
    runs, its = (f"{resumed} runs were", "their") if resumed > 1 else ("1 run was", "its")
    return (f"at least {value} ({runs} resumed from a checkpoint; {its} earlier parts are counted by training time "
            "alone, without their loading and evaluation)")


def _header_markdown(results: dict, seeds: int) -> list[str]:
    """Title, the command that wrote the results, how to read the cells, notes, and the time the runs took."""
    meta, runs = results.get("meta", {}), results.get("runs", {})
    lines = ["# Ablations on the synthetic scenes", "",
             f"Written by `{meta.get('command') or _default_command(meta, seeds)}` "
             f"(torch {meta.get('torch', '?')}, {meta.get('cpu', '?')}, {meta.get('threads', '?')} thread(s) per "
             "process).",
             "Cells are median position / orientation errors on the test split; ours are mean ± std over seeds "
             "(sample std), the paper's are its published *Average* over the real scenes, a reference only: "
             "different data, network and training length, so compare the ordering of columns, not the values.",
             ""]
    if meta.get("notes"):
        lines += [meta["notes"].strip(), ""]
    total_time = sum(r.get("train_seconds", 0) for r in runs.values())
    return lines + [f"Runs recorded: {len(runs)}, total training time {total_time / 60:.1f} min; wall time of the "
                    f"runs, with data loading and evaluation, summed over processes: {run_time_text(runs.values())}.",
                    ""]


def _table_markdown(results: dict, tkey: str, scenes: Sequence[str], seeds: int, out: Path | None) -> list[str]:
    """One table of :data:`TABLES` for every scene that has runs (with its figure when ``out`` is given)."""
    title, stem, _ = TABLES[tkey]
    lines = []
    if tkey == "similarity":
        rows = [r for r in (results.get("similarity", {}).get(k) for k in scenes) if r]
        if rows:
            lines += [f"## {title} ({stem})", "", similarity_markdown(rows), ""]
            if out is not None:
                _save_figure(similarity_figure(rows), out / "ablation_similarity.png")
                lines += ["![Paired-image similarity](ablation_similarity.png)", ""]
        return lines
    for kind in scenes:
        t = ablation_table(results, tkey, kind, seeds)
        if t is None:
            continue
        lines += [f"## {title}: {SCENES[kind][0]} ({t['label']})", "", to_markdown(t["rows"]), ""]
        if out is not None:
            name = f"ablation_{tkey}_{kind}.png"
            _save_figure(ablation_figure(t), out / name)
            lines += [f"![{title}, {kind}]({name})", ""]
    return lines


def _runs_markdown(runs: dict) -> list[str]:
    from .evaluate import format_pair

    if not runs:
        return []
    rows = [["Run", "epochs", "steps", "train (min)", "median position, orientation"]]
    for rid in sorted(runs):
        r = runs[rid]
        rows.append([rid, str(r.get("config", {}).get("epochs", "?")), str(r.get("steps", "?")),
                     f"{r.get('train_seconds', 0) / 60:.1f}",
                     format_pair(r["median_pos"], r["median_rot"]) if "median_pos" in r else "—"])
    return ["## Every recorded run", "", to_markdown(rows), ""]


def write_report(results: dict, out, tables: Sequence[str] = tuple(TABLES),
                 scenes: Sequence[str] = ("indoor", "outdoor"), seeds: int = 3, figures: bool = True) -> Path:
    """``out/ablation.md`` (each table in the paper's format, ours beside the paper's Average) and one bar chart
    per table and scene (``out/ablation_<table>_<scene>.png``). Results of ``ablate --protocol`` also get the
    protocol's sections (``rgsiam.protocol_report``: selection, ratios with intervals, splits, mechanism,
    validation curves). Returns the markdown path."""
    out = Path(out)
    lines = _header_markdown(results, seeds)
    if figures:
        for kind, rec in results.get("aliasing", {}).items():
            if kind in scenes:
                _save_figure(aliasing_figure(rec), out / f"ablation_aliasing_{kind}.png")
    if results.get("meta", {}).get("protocol"):  # results/protocol.md: its sections replace the plain ratios
        from .protocol_report import protocol_markdown

        sel_path = out / "selection.json"
        selection = json.loads(sel_path.read_text()) if sel_path.is_file() else {}
        lines += protocol_markdown(results, selection, scenes, out if figures else None)
        lines += _baseline_markdown(results, scenes, seeds) + _aliasing_markdown({**results, "_out": str(out)}, scenes)
    else:
        lines += _checks_markdown({**results, "_out": str(out)}, scenes, seeds)
    for tkey in tables:
        lines += _table_markdown(results, tkey, scenes, seeds, out if figures else None)
    lines += _runs_markdown(results.get("runs", {}))
    path = out / "ablation.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
