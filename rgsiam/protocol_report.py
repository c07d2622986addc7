"""The parts of ``ablation.md`` that the protocol adds (``results/protocol.md``, Statistics): the settings chosen
on validation, the paired ratios with 95 % t intervals on all and on the look-alike test frames, train /
validation / test medians per configuration, the mechanism evidence (``rgsiam.evidence``), the validation curves.

Every function reads ``ablation.json`` / ``selection.json`` dicts (``rgsiam.ablate.load_results``) and trains
nothing.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from .evaluate import mean_std, to_markdown
from .report import mean_std_text, run_time_text
from .suite import FULL, GCR, SCENES, Run, run_id

__all__ = ["PROTOCOL_RATIOS", "t_interval", "paired", "ratio_rows", "protocol_markdown", "curves_figure"]

# (name, numerator, denominator): results/protocol.md, Statistics
PROTOCOL_RATIOS = [
    ("full / G", FULL, Run("G")),
    ("G+C / G", Run("G+C"), Run("G")),
    ("G+R / G", Run("G+R"), Run("G")),
    ("G+M / G", Run("G+M"), Run("G")),
    ("G+C+R / G", GCR, Run("G")),
    ("full / G+C+R (adding MDLoss)", FULL, GCR),
    ("Next / Random pairs (full)", FULL, Run("G+C+R+M", pairs="random")),
    ("MDLoss / Siamese", FULL, Run("G+C+R+M", metric="siamese")),
    ("MDLoss / triplet", FULL, Run("G+C+R+M", metric="triplet")),
]
# the configurations in the order of the paper's tables
CONFIGS = [Run("G"), Run("G+C"), GCR, FULL, Run("G+M"), Run("G+R"), Run("G+C+R+M", metric="siamese"),
           Run("G+C+R+M", metric="triplet"), Run("G+C+R+M", pairs="random")]


def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float, float]:
    """``(mean, sample std, low, high)``: the two-sided Student t interval of the mean at ``level``
    (``nan`` bounds for one value)."""
    from scipy import stats

    mean, std = mean_std(values)
    n = len(values)
    if n < 2:
        return mean, float("nan"), float("nan"), float("nan")
    half = stats.t.ppf(0.5 + level / 2, n - 1) * std / n ** 0.5
    return mean, std, mean - half, mean + half


def _value(rec: dict, split: str, what: str = "median_pos"):
    if split == "test":
        return rec[what]
    if split == "lookalike":
        la = rec.get("evidence", {}).get("lookalike")
        return None if la is None else la[what]
    part = rec.get(split)
    return None if part is None else part[what]


def _seed_number(tail: str) -> int | None:
    """The N of a run id's (or history file's) ``seed<N>``, given the text after ``seed``; None for other text."""
    return int(tail) if tail.isascii() and tail.isdigit() else None


def _seeds(results: dict) -> list[int]:
    """Every seed that some run of ``results`` was recorded at (the ``seed<N>`` of its run id,
    :func:`rgsiam.suite.run_id`), in order: a protocol may run any number of seeds."""
    seeds = (_seed_number(rid.rpartition("/seed")[2]) for rid in results.get("runs", {}))
    return sorted({s for s in seeds if s is not None})


def paired(results: dict, kind: str, num: Run, den: Run, split: str = "test",
           what: str = "median_pos") -> tuple[list[int], list[float]]:
    """``(seeds, ratios)``: per seed with both runs recorded, ``num``'s median error over ``den``'s on ``split``
    ("test", "lookalike", "val" or "train"); ``what`` is "median_pos" or "median_rot"."""
    seeds, ratios = [], []
    for s in _seeds(results):
        a, b = (results["runs"].get(run_id(kind, r, s)) for r in (num, den))
        if a and b:
            va, vb = _value(a, split, what), _value(b, split, what)
            if va is not None and vb:
                seeds.append(s)
                ratios.append(va / vb)
    return seeds, ratios


def _verdict(lo: float, hi: float, n: int) -> str:
    """The interval ``[lo, hi]`` of ``n`` paired ratios against 1; no interval (NaN) is one seed's, or a ratio that
    is not finite (a diverged run) among several."""
    if hi < 1:
        return "helps"
    if lo > 1:
        return "hurts"
    if lo == lo:
        return "cannot tell"
    return "one seed" if n < 2 else "not finite"


def ratio_rows(results: dict, kind: str) -> list[list[str]]:
    """One row per ratio of :data:`PROTOCOL_RATIOS` and split (all test frames, look-alike test frames):
    seeds, per-seed position ratios, mean ± std, the 95 % interval, the verdict, and the orientation mean."""
    rows = []
    for name, num, den in PROTOCOL_RATIOS:
        for split, label in (("test", "all"), ("lookalike", "look-alike")):
            seeds, pos = paired(results, kind, num, den, split)
            if not seeds:
                continue
            _, rot = paired(results, kind, num, den, split, "median_rot")
            m, sd, lo, hi = t_interval(pos)
            rows.append([name, label, str(len(seeds)), ", ".join(f"{v:.3f}" for v in pos),
                         f"{m:.3f} ± {sd:.3f}" if len(pos) > 1 else f"{m:.3f}",
                         f"[{lo:.3f}, {hi:.3f}]" if len(pos) > 1 else "—", _verdict(lo, hi, len(pos)),
                         f"{mean_std(rot)[0]:.3f}"])
    return rows


def _cell(values: list[float], digits: int = 3) -> str:
    """:func:`rgsiam.report.mean_std_text` of ``values``, or a dash for none."""
    return mean_std_text(values, digits) if values else "—"


def _records(results: dict, kind: str, run: Run) -> list[dict]:
    return [r for s in _seeds(results) if (r := results["runs"].get(run_id(kind, run, s)))]


def split_rows(results: dict, kind: str) -> list[list[str]]:
    """Per configuration: seeds, the median position error (m) on train / validation / test / look-alike test
    (mean ± std over seeds), the overfitting gap val / train, and the test orientation error."""
    rows = []
    for run in CONFIGS:
        recs = _records(results, kind, run)
        if not recs:
            continue
        v = {sp: [x for r in recs if (x := _value(r, sp)) is not None] for sp in ("train", "val", "test", "lookalike")}
        gap = [_value(r, "val") / _value(r, "train") for r in recs if r.get("train") and r.get("val")]
        rows.append([run.slug, str(len(recs)), _cell(v["train"]), _cell(v["val"]), _cell(v["test"]),
                     _cell(v["lookalike"]), _cell(gap, 1), _cell([r["median_rot"] for r in recs], 1)])
    return rows


def mechanism_rows(results: dict, kind: str) -> list[list[str]]:
    """Per configuration, means over seeds of the evidence: L_Cx and L_Rx shares of L_x, the metric loss's
    active share of steps, and on the test Next pairs the share below the MDLoss margin and the two medians."""
    rows = []
    for run in CONFIGS:
        ev = [r["evidence"] for r in _records(results, kind, run) if "evidence" in r]
        if not ev:
            continue
        pct = lambda vals: "—" if not vals else f"{100 * mean_std(vals)[0]:.1f}%"  # noqa: E731
        num = lambda vals: "—" if not vals else f"{mean_std(vals)[0]:.3g}"  # noqa: E731
        fm = [e["feature_margins"] for e in ev]
        rows.append([run.slug, str(len(ev)), pct([e["loss_shares"]["L_Cx"] for e in ev if "L_Cx" in e["loss_shares"]]),
                     pct([e["loss_shares"]["L_Rx"] for e in ev if "L_Rx" in e["loss_shares"]]),
                     pct([e["metric_active"] for e in ev if e["metric_active"] is not None]),
                     pct([f["below_margin"] for f in fm]), num([f["median_d"] for f in fm]),
                     num([f["median_margin"] for f in fm])])
    return rows


def selection_markdown(selection: dict, chosen: dict, scenes: Sequence[str]) -> list[str]:
    """The selection runs (validation medians only) and the chosen settings, per scene."""
    seeds = sorted({r["config"]["seed"] for r in selection.get("runs", {}).values() if "config" in r})
    lines = ["## Settings chosen on validation (results/protocol.md, stages A and B)", "",
             f"Seed {', '.join(map(str, seeds)) or '-'}, final model, median position / orientation error on the "
             "validation sequence. The test medians of these runs are stored in `selection.json` and chose "
             "nothing.", ""]
    for kind in scenes:
        rows = [["stage", "setting", "validation"]]
        recs = sorted(selection.get("runs", {}).values(), key=lambda r: (r["stage"], tuple(r["setting"].values())))
        for r in recs:
            if r.get("scene") == kind and r.get("val"):
                setting = ", ".join(f"{k}={v}" for k, v in r["setting"].items())
                rows.append([r["stage"], setting, f"{r['val']['median_pos']:.3f} m, {r['val']['median_rot']:.1f}°"])
        c = chosen.get(kind, {})
        lines += [f"{SCENES[kind][0]}: chosen " + ", ".join(f"{k}={v}" for k, v in c.items()) + ".", "",
                  to_markdown(rows), ""]
    return lines


def _history_paths(out: Path, kind: str, run: Run) -> list[Path]:
    """The run's histories ``out/histories/<kind>/<slug>/seed<N>.json`` of every seed present, by seed."""
    folder = (out / "histories" / f"{run_id(kind, run, 0)}.json").parent
    found = [(_seed_number(p.stem[4:]), p) for p in folder.glob("seed*.json")]
    return [p for s, p in sorted((s, p) for s, p in found if s is not None)]


def curves_figure(out: Path, kind: str):
    """Validation curves (median position error against epoch) of every configuration with a history under
    ``out/histories/<kind>/``: one thin line per seed, one colour per configuration."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4))
    for j, run in enumerate(CONFIGS):
        for i, p in enumerate(_history_paths(out, kind, run)):
            try:
                ev = json.loads(p.read_text())["evals"]
            except (json.JSONDecodeError, KeyError) as e:
                raise ValueError(f"{p} is not a run history ({type(e).__name__}: {e}); the run's record keeps "
                                 "its numbers, delete the file to draw the curves without it") from None
            ax.plot([e["epoch"] for e in ev], [e["median_pos"] for e in ev], color=f"C{j}", lw=0.8, alpha=0.8,
                    label=run.slug if i == 0 else None)
    ax.set(xlabel="epoch", ylabel="validation median position error (m)",
           title=f"Validation curves, {SCENES[kind][0]}")
    ax.legend(fontsize=7, bbox_to_anchor=(1.01, 1), loc="upper left")
    fig.tight_layout()
    return fig


def progress_markdown(results: dict, scenes: Sequence[str]) -> list[str]:
    """How much of stage C has run: the planned jobs (``rgsiam.protocol.protocol_jobs``) done and missing, the
    missing ones grouped by configuration and scene with their seeds."""
    from .protocol import PROTOCOL, Protocol, protocol_jobs

    seeds = (results.get("meta", {}).get("protocol") or {}).get("seeds")  # those of the protocol that ran
    jobs = protocol_jobs(scenes, Protocol(seeds=dict(seeds)) if seeds else PROTOCOL)
    missing: dict = {}
    for kind, run, seed in jobs:
        if run_id(kind, run, seed) not in results.get("runs", {}):
            missing.setdefault((run.slug, kind), []).append(seed)
    done = len(jobs) - sum(len(v) for v in missing.values())
    wall = run_time_text(results.get("runs", {}).values(), unit="h")
    text = (f"Stage C: {done} of the protocol's {len(jobs)} runs, in its priority order (`rgsiam.protocol.TIERS`), "
            f"run time summed over the processes that ran them: {wall}.")
    if missing:
        text += (" Not run yet (they continue with the same command): "
                 + "; ".join(f"{slug} {kind} seeds {', '.join(map(str, s))}" for (slug, kind), s in missing.items())
                 + ".")
    return ["## How much has run", "", text, ""]


def _per_scene(results: dict, scenes: Sequence[str], rows_of, head: list) -> list[str]:
    """One Markdown table per scene with rows (``rows_of(results, kind)``), under the scene's name."""
    lines = []
    for kind in scenes:
        rows = rows_of(results, kind)
        if rows:
            lines += [f"{SCENES[kind][0]}:", "", to_markdown(head + rows), ""]
    return lines


def protocol_markdown(results: dict, selection: dict, scenes: Sequence[str], out: Path | None) -> list[str]:
    """The protocol's sections of ``ablation.md`` (with the curve figures when ``out`` is given)."""
    from .report import _save_figure

    proto = results.get("meta", {}).get("protocol", {})
    lines = progress_markdown(results, scenes) + selection_markdown(selection, proto.get("chosen", {}), scenes)
    lines += ["## Paired ratios (results/protocol.md, Statistics)", "",
              "Median test position error of the first configuration over the second, per seed; mean ± sample std "
              "and a two-sided 95 % t interval over the seeds both have. Below 1: the first is better. "
              "\"helps\" / \"hurts\": the interval lies below / above 1. Look-alike: the test frames whose "
              "GIST-nearest training frame was taken > 1 m or 45° (indoor), > 10 m or 45° (outdoor) away. The "
              "last column is the mean orientation ratio.", ""]
    head = [["ratio", "frames", "seeds", "per seed", "mean ± std", "95 % interval", "verdict", "orientation"]]
    lines += _per_scene(results, scenes, ratio_rows, head)
    head = [["configuration", "seeds", "train", "val", "test", "test, look-alike", "val / train", "test, deg"]]
    lines += ["## Train, validation and test per configuration", "",
              "Median position error of the final model (m), mean ± std over seeds; the overfitting gap is val / "
              "train.", ""]
    lines += _per_scene(results, scenes, split_rows, head)
    head = [["configuration", "seeds", "L_Cx / L_x", "L_Rx / L_x", "metric loss active", "test pairs d < margin",
             "median d", "median margin"]]
    lines += ["## Mechanism (rgsiam.evidence)", "",
              "Shares of L_Cx and L_Rx in L_x, mean over every training step; the share of steps with a non-zero "
              "metric loss (MDLoss hinge, or the Siamese / triplet loss); on the test Next pairs of the final "
              "model, the share of pairs whose feature distance d = ||f - f_ref|| is below the MDLoss margin "
              "d_x + alpha d_q (alpha as chosen), and the medians of d and of the margin. Means over seeds.", ""]
    lines += _per_scene(results, scenes, mechanism_rows, head)
    if out is not None:
        for kind in scenes:
            if (out / "histories" / kind).is_dir():
                _save_figure(curves_figure(out, kind), out / f"ablation_curves_{kind}.png")
                lines += [f"![validation curves, {kind}](ablation_curves_{kind}.png)", ""]
    return lines
