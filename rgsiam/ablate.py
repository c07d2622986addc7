"""The paper's ablations (sec. Discussion) on the synthetic indoor (7-Scenes layout) and outdoor (Cambridge
layout) scenes: ``python -m rgsiam ablate --preset cpu --seeds 3``.

Tables (keys of :data:`TABLES`), each in the paper's format, with our mean ± std over seeds beside the paper's
published Average (``rgsiam.evaluate.PAPER_RESULTS``) as a reference -- the paper's numbers are for real
7-Scenes / Cambridge with an ImageNet ResNet50, ours for a small network on a synthetic scene, so only the
*ordering* of the columns can be compared:

``loss``       Loss Analysis (tab:loss analysis:*): G, G+C, G+C+R, G+C+R+M
``rel_loss``   Comparison of Relative Geometry Losses (tab:rel_loss analysis:*): G, G+M, G+C, G+R, G+C+R+M
``metric``     Comparison of Metric Losses (tab:metric_loss analysis:*): G+C+R plus Siamese, triplet, MDLoss
``reference``  Reference Image Analysis (tab:refence performance:*): G+C+R, full loss with Random / Next pairs
``similarity`` paired-image similarity (tab:dataset_details): average GIST distance of Next and Random pairs, with
               train/test counts and spatial extent (no training)

A configuration shared by several tables (G, G+C, G+C+R, the full loss) is trained once per seed and scene.
Every finished run is recorded in ``results/ablation.json`` at once, and every run checkpoints into
``runs/ablation/<preset>/...``: an interrupted suite, started again, skips finished runs and resumes the
interrupted one from its last epoch.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch

from .config import RUNTIME_FIELDS, Config, atomic_write_text

__all__ = ["Run", "TABLES", "SCENES", "suite_runs", "run_suite", "write_report", "similarity_rows",
           "similarity_markdown", "load_results", "mean_pose_rows", "aliased_pair", "aliasing_figure",
           "headline_ratios", "ablation_table", "ablation_figure", "similarity_figure", "mean_std_text",
           "ALIAS_MIN_DISTANCE"]


@dataclass(frozen=True)
class Run:
    """One training configuration of the ablations (the rest comes from the preset)."""

    terms: str
    metric: str = "md"
    pairs: str = "next"

    @property
    def key(self) -> str:
        m = self.metric if "M" in self.terms.split("+") else "-"
        return f"{self.terms}|{m}|{self.pairs}"

    @property
    def slug(self) -> str:
        """Folder-friendly name: ``GCRM-md-next``, ``GC-next``."""
        m = f"-{self.metric}" if "M" in self.terms.split("+") else ""
        return f"{self.terms.replace('+', '')}{m}-{self.pairs}"


FULL = Run("G+C+R+M")
GCR = Run("G+C+R")

# table key -> (title, paper label stem, [(our column, run, paper column for indoor, paper column for outdoor)])
TABLES: dict[str, tuple] = {
    "loss": ("Loss analysis", "tab:loss analysis", [
        ("G", Run("G"), "G", "G"), ("G+C", Run("G+C"), "G+C", "G+C"), ("G+C+R", GCR, "G+C+R", "G+C+R"),
        ("G+C+R+M", FULL, "Ours", "Ours")]),
    "rel_loss": ("Comparison of relative geometry losses", "tab:rel_loss analysis", [
        ("G", Run("G"), "G", "G"), ("G+M", Run("G+M"), "G+M", "G+M"), ("G+C", Run("G+C"), "G+C", "G+C"),
        ("G+R", Run("G+R"), "G+R", "G+R"), ("G+C+R+M", FULL, "Ours", "Ours")]),
    "metric": ("Comparison of metric losses", "tab:metric_loss analysis", [
        ("G+C+R+Siamese", Run("G+C+R+M", metric="siamese"), "LossSiamese", "LossSiamese"),
        ("G+C+R+Triplet", Run("G+C+R+M", metric="triplet"), "LossTriplet", "LossTriplet"),
        ("G+C+R+MDLoss", FULL, "Ours", "Ours")]),
    "reference": ("Reference image selection", "tab:refence performance", [
        ("G+C+R", GCR, "G+R+C", "G+C+R"), ("Random", Run("G+C+R+M", pairs="random"), "Random", "Random"),
        ("Next", FULL, "Next", "Next")]),
    "similarity": ("Paired-image similarity", "tab:dataset_details", []),
}
# our synthetic scene -> (label, paper table suffix per table stem, paper dataset name)
SCENES = {"indoor": ("synthetic indoor (7-Scenes layout)", "7Scene", "7-Scenes"),
          "outdoor": ("synthetic outdoor (Cambridge layout)", "Cam", "Cambridge")}
_PAPER_SCENES = {"indoor": ("Chess", "Fire", "Heads", "Office", "Pumpkin", "Red Kitchen", "Stairs"),
                 "outdoor": ("KingsCollege", "OldHospital", "ShopFacade", "StMarysChurch")}


def _paper_label(stem: str, kind: str) -> str:
    suffix = SCENES[kind][1]
    if stem == "tab:refence performance" and kind == "indoor":
        suffix = "7scene"  # the paper's own spelling of this label
    return f"{stem}:{suffix}"


def suite_runs(tables: Sequence[str], scenes: Sequence[str], seeds: int) -> list[tuple[str, Run, int]]:
    """The unique (scene, run, seed) jobs the chosen tables need, in a stable order (shared columns once)."""
    unknown = [t for t in tables if t not in TABLES]
    if unknown:
        raise ValueError(f"unknown table(s) {unknown}; choose from {list(TABLES)}")
    runs = list(dict.fromkeys(r for t in tables for _, r, _, _ in TABLES[t][2]))
    return [(kind, r, s) for s in range(seeds) for kind in scenes for r in runs]


def run_id(kind: str, run: Run, seed: int) -> str:
    return f"{kind}/{run.slug}/seed{seed}"


def job_config(preset: str, kind: str, run: Run, seed: int, root=None, overrides: dict | None = None) -> Config:
    over = dict(overrides or {})
    if root is not None:
        over["root"] = str(root)
    return Config.preset(preset, data="synthetic", scene=kind, terms=run.terms, metric=run.metric,
                         pairs=run.pairs, seed=seed, **over)


def _same_config(a: dict, b: dict) -> bool:
    return {k: v for k, v in a.items() if k not in RUNTIME_FIELDS} == \
        {k: v for k, v in b.items() if k not in RUNTIME_FIELDS} and a.get("epochs") == b.get("epochs") \
        and a.get("max_steps") == b.get("max_steps")


def load_results(path) -> dict:
    path = Path(path)
    if path.is_file():
        return json.loads(path.read_text())
    return {"meta": {}, "runs": {}, "similarity": {}}


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock on the hidden file ``.<name>.lock`` beside ``path`` (POSIX; a no-op elsewhere), so that
    several shards of one suite can share one ablation.json."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(path.parent / f".{path.name}.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


_MERGED = ("runs", "similarity", "baseline", "aliasing")


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):  # pragma: no cover
        return None


def _meta(preset: str, seeds: int) -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"preset": preset, "seeds": seeds, "torch": str(torch.__version__), "python": platform.python_version(),
            "cpu": cpu, "cores": os.cpu_count(), "threads": torch.get_num_threads(), "platform": platform.platform()}


def run_suite(preset: str = "cpu", seeds: int = 3, scenes: Sequence[str] = ("indoor", "outdoor"),
              tables: Sequence[str] = tuple(TABLES), out="results", runs_dir="runs/ablation", root=None,
              progress: bool = True, overrides: dict | None = None, shard: tuple[int, int] = (0, 1),
              notes: str | None = None, only: Sequence[str] | None = None) -> dict:
    """Train and evaluate every job of ``tables`` (resumable), then write ``ablation.json``, ``ablation.md``
    and the figures into ``out``. ``overrides`` go to every run's Config (e.g. ``{"max_steps": 2}``).

    ``shard=(i, n)`` runs only jobs ``i, i + n, i + 2n, ...`` of the suite: start ``n`` processes with
    ``i = 0 .. n-1`` (one torch thread each) to use ``n`` cores; they share ``ablation.json`` (every save merges
    under a file lock). ``only`` restricts the jobs to those whose run id (``indoor/G-next/seed1``) or run key
    (``G|-|next``, see :class:`Run`) is listed. ``notes`` (Markdown) is kept in the json's meta and printed at the
    top of ablation.md (and ``meta["command"]``, when set, as the command that wrote it).
    Returns the results dict (as in ablation.json)."""
    from .train import fit

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "ablation.json"
    i, n = shard
    if not (0 <= i < n):
        raise ValueError(f"shard must be (i, n) with 0 <= i < n; got {shard}")
    results = load_results(json_path)
    results["meta"] = {**results.get("meta", {}), **_meta(preset, seeds)}
    results["meta"].setdefault("loadavg_start", _loadavg())
    if overrides:
        results["meta"]["overrides"] = dict(overrides)
    if notes is not None:
        results["meta"]["notes"] = notes

    def save():
        with _locked(json_path):  # merge what other shards wrote since we read the file
            disk = load_results(json_path)
            for key in _MERGED:
                results[key] = {**disk.get(key, {}), **results.get(key, {})}
            results["meta"]["loadavg_end"] = _loadavg()
            atomic_write_text(json_path, json.dumps(results, indent=1) + "\n")

    jobs = suite_runs(tables, scenes, seeds)
    if only is not None:
        jobs = [j for j in jobs if run_id(*j) in only or j[1].key in only]
    jobs = jobs[i::n]
    configs = [job_config(preset, kind, run, seed, root, overrides) for kind, run, seed in jobs]  # bad overrides fail here
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc=f"ablate {preset}", unit="run", position=0)
    try:
        for (kind, run, seed), cfg in zip(jobs, configs):
            rid = run_id(kind, run, seed)
            rec = results["runs"].get(rid)
            if rec is None or not _same_config(rec["config"], cfg.to_dict()):
                if bar is not None:
                    bar.set_postfix_str(rid)
                t = time.perf_counter()
                r = fit(cfg, out_dir=Path(runs_dir) / preset / rid, resume=True, progress=False)
                m = r["metrics"]
                results["runs"][rid] = {
                    "scene": kind, "run": run.key, "terms": run.terms, "metric": run.metric, "pairs": run.pairs,
                    "seed": seed, "config": cfg.to_dict(),
                    **{k: m[k] for k in ("median_pos", "median_rot", "mean_pos", "mean_rot", "within", "n")},
                    "train_seconds": m["train_seconds"], "wall_seconds": round(time.perf_counter() - t, 2),
                    "steps": m["steps"],
                }
                save()
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    if "similarity" in tables and i == n - 1:  # the last shard has the fewest runs
        done = results.setdefault("similarity", {})
        size = Config.preset(preset).scene_size
        todo = [k for k in scenes if k not in done or done[k].get("size") != size]
        if todo:
            for row in similarity_rows(todo, size=size, root=root, progress=progress):
                done[row["scene"]] = row
            save()
    if i == n - 1:  # the scene checks: the mean-pose baseline to beat, and one aliased pair per scene
        size = Config.preset(preset).scene_size
        base = results.setdefault("baseline", {})
        for kind, row in mean_pose_rows([k for k in scenes if base.get(k, {}).get("size") != size],
                                        size=size, root=root).items():
            base[kind] = row
        alias = results.setdefault("aliasing", {})
        for kind in scenes:
            if alias.get(kind, {}).get("size") != size:
                alias[kind] = aliased_pair(kind, size=size, root=root, progress=progress)
    save()
    write_report(results, out, tables=tables, scenes=scenes, seeds=seeds)
    return results


# ----------------------------------------------------------------------------------------------------------
# Does the scene make the question meaningful? The mean-pose baseline and perceptual aliasing
# ----------------------------------------------------------------------------------------------------------


def mean_pose_rows(scenes: Sequence[str] = ("indoor", "outdoor"), size: str = "cpu", root=None) -> dict:
    """Per synthetic scene: median test errors of always answering the training set's mean pose
    (rgsiam.evaluate.mean_pose_baseline), the number every trained configuration has to beat."""
    from .data import SyntheticScene
    from .evaluate import mean_pose_baseline

    rows = {}
    for kind in scenes:
        scene = SyntheticScene(kind=kind, size=size)
        scene.ensure(root)
        pos, rot = mean_pose_baseline(scene.dataset("train"), scene.dataset("test"))
        rows[kind] = {"size": size, "median_pos": pos, "median_rot": rot}
    return rows


# the smallest camera-centre distance (m) for a pair of frames to count as "distant" in each scene
ALIAS_MIN_DISTANCE = {"indoor": 1.5, "outdoor": 15.0}


def aliased_pair(kind: str, size: str = "cpu", root=None, stride: int | None = None,
                 min_distance: float | None = None, progress: bool = False) -> dict:
    """The most similar pair of training frames (smallest GIST distance, rgsiam.gist) among pairs whose camera
    centres are at least ``min_distance`` metres apart (default :data:`ALIAS_MIN_DISTANCE`), over every
    ``stride``-th training frame (default: about 500 frames). Also returns the median GIST distance of neighbours
    in that subsample (frames ``stride`` apart in one sequence), to read the pair's distance against. Indices are
    into the training split."""
    from .data import SyntheticScene
    from .geometry import position_error, rotation_error_deg
    from .gist import dataset_gist

    min_distance = ALIAS_MIN_DISTANCE[kind] if min_distance is None else float(min_distance)
    scene = SyntheticScene(kind=kind, size=size)
    scene.ensure(root)
    train = scene.dataset("train")
    stride = max(1, len(train) // 500) if stride is None else int(stride)
    idx = list(range(0, len(train), stride))
    g = dataset_gist(torch.utils.data.Subset(train, idx), progress=progress)  # (M, 512)
    x = torch.as_tensor(train.x)[idx].float()
    q = torch.as_tensor(train.q)[idx].float()
    d_gist = torch.cdist(g.double(), g.double())
    d_pos = position_error(x[:, None], x[None])
    far = d_pos >= min_distance
    if not bool(far.any()):
        raise ValueError(f"no two training frames of the {kind} scene are {min_distance} m apart")
    a, b = divmod(int(torch.where(far, d_gist, torch.inf).argmin()), len(idx))
    # neighbours in the subsample (same sequence): frames `stride` apart
    seq = torch.as_tensor(train.seq)[idx]
    same = seq[1:] == seq[:-1]
    nxt = torch.linalg.vector_norm(g[1:] - g[:-1], dim=-1)[same]
    return {"scene": kind, "size": size, "stride": stride, "min_distance": min_distance,
            "i": idx[a], "j": idx[b], "gist_distance": float(d_gist[a, b]),
            "position_distance": float(d_pos[a, b]), "rotation_distance": float(rotation_error_deg(q[a], q[b])),
            "next_median_gist": float(nxt.median()), "all_median_gist": float(d_gist[far].median()),
            "paths": [Path(train.paths[idx[a]]).as_posix(), Path(train.paths[idx[b]]).as_posix()]}


def aliasing_figure(rec: dict, root=None):
    """The two frames of :func:`aliased_pair` side by side with their poses' distance and the GIST distances."""
    import matplotlib.pyplot as plt

    from .data import SyntheticScene

    train = SyntheticScene(kind=rec["scene"], size=rec["size"]).dataset("train", root=root)
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.0))
    for ax, k in zip(axes, (rec["i"], rec["j"])):
        item = train[k]
        ax.imshow(item["image"].permute(1, 2, 0).clamp(0, 1).numpy())
        x = [round(float(v), 2) for v in item["x"]]
        ax.set_title(f"train frame {k}: x = {x}", fontsize="small")
        ax.axis("off")
    fig.suptitle(f"Perceptual aliasing, {SCENES[rec['scene']][0]}: {rec['position_distance']:.2f} m and "
                 f"{rec['rotation_distance']:.0f}° apart, GIST distance {rec['gist_distance']:.3f}\n"
                 f"(median GIST distance of frames {rec['stride']} apart {rec['next_median_gist']:.3f}, of all pairs "
                 f">= {rec['min_distance']:g} m apart {rec['all_median_gist']:.3f})", fontsize="small")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------------------
# Paired-image similarity (tab:dataset_details)
# ----------------------------------------------------------------------------------------------------------


def _extent(x: torch.Tensor) -> tuple[float, float]:
    """The two largest side lengths (m) of the axis-aligned box around the camera positions."""
    side = (x.max(0).values - x.min(0).values).sort(descending=True).values
    return float(side[0]), float(side[1])


def similarity_rows(scenes: Sequence[str] = ("indoor", "outdoor"), size: str = "cpu", root=None, seed: int = 0,
                    progress: bool = False) -> list[dict]:
    """Per synthetic scene: train/test counts, spatial extent of the training cameras, and the average GIST
    distance of Next and Random pairs over the training split (rgsiam.gist.pair_similarity)."""
    from .data import SyntheticScene
    from .gist import pair_similarity

    rows = []
    for kind in scenes:
        scene = SyntheticScene(kind=kind, size=size)
        scene.ensure(root)
        train, test = scene.dataset("train"), scene.dataset("test")
        rows.append({
            "scene": kind, "size": size, "train": len(train), "test": len(test),
            "extent": list(_extent(torch.as_tensor(train.x))),
            "next": pair_similarity(train, "next", seed=seed, progress=progress),
            "random": pair_similarity(train, "random", seed=seed, progress=progress),
        })
    return rows


def similarity_markdown(rows: Sequence[dict]) -> str:
    from .evaluate import PAPER_RESULTS, to_markdown

    header = ["Scene", "Training", "Testing", "Spatial extent (m)", "Next", "Random"]
    ours = [[SCENES[r["scene"]][0] if r["scene"] in SCENES else r["scene"], str(r["train"]), str(r["test"]),
             f"{r['extent'][0]:.1f} x {r['extent'][1]:.1f}", f"{r['next']:.4f}", f"{r['random']:.4f}"] for r in rows]
    d = PAPER_RESULTS["tab:dataset_details"]
    paper = [[f"{s} (paper)", str(d["Training"][s]), str(d["Testing"][s]),
              f"{d['Spatial scope(m)'][s][0]:g} x {d['Spatial scope(m)'][s][1]:g}", f"{d['Next'][s]:.4f}",
              f"{d['Random'][s]:.4f}"] for s in d["Training"]]
    return (to_markdown([header] + ours) + "\n\nThe paper's tab:dataset_details (real scenes; reference):\n\n"
            + to_markdown([header] + paper))


def similarity_figure(rows: Sequence[dict]):
    """The paper's fig:Sim: average GIST distance of Next and Random pairs, per synthetic scene of ``rows``
    (:func:`similarity_rows`) beside the paper's averages over the real scenes of each dataset family (its
    tab:dataset_details; a reference: other images)."""
    import matplotlib.pyplot as plt
    import numpy as np

    from .evaluate import PAPER_RESULTS

    d = PAPER_RESULTS["tab:dataset_details"]
    groups = [(SCENES[r["scene"]][0].replace(" (", "\n("), r["next"], r["random"]) for r in rows]
    for kind in dict.fromkeys(r["scene"] for r in rows):
        names = _PAPER_SCENES[kind]
        groups.append((f"{SCENES[kind][2]} average\n(paper)", float(np.mean([d["Next"][n] for n in names])),
                       float(np.mean([d["Random"][n] for n in names]))))
    fig, ax = plt.subplots(figsize=(1.9 * len(groups) + 1.5, 3.4))
    pos = np.arange(len(groups))
    for off, j, label, color in ((-0.2, 1, "Next pairs", "tab:blue"), (0.2, 2, "Random pairs", "tab:orange")):
        vals = [g[j] for g in groups]
        bars = ax.bar(pos + off, vals, width=0.38, label=label, color=color)
        ax.bar_label(bars, fmt="%.3f", fontsize="x-small")
    ax.set_ylim(0, 1.25 * max(max(g[1], g[2]) for g in groups))  # room for the labels and the legend
    ax.set_xticks(pos, [g[0] for g in groups], fontsize="small")
    ax.set(ylabel="average GIST distance of a pair", title="Paired-image similarity (fig:Sim): lower = more alike")
    ax.legend(fontsize="small")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------------------


def _seed_values(results: dict, kind: str, run: Run, seeds: int):
    pos, rot = [], []
    for s in range(seeds):
        rec = results["runs"].get(run_id(kind, run, s))
        if rec is not None:
            pos.append(rec["median_pos"])
            rot.append(rec["median_rot"])
    return (pos, rot) if pos else None


# (name, numerator run, denominator run): the effect sizes the issue asks for (median position error ratios)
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
    import statistics

    if len(v) == 1:
        return f"{v[0]:.{digits}f}"
    return f"{statistics.mean(v):.{digits}f} ± {statistics.stdev(v):.{digits}f}"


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
    lines = []
    base = results.get("baseline", {})
    rows = []
    for kind in scenes:
        if kind not in base:
            continue
        b = base[kind]
        g = _seed_values(results, kind, Run("G"), seeds)
        g_text = "—" if g is None else \
            f"{mean_std_text(g[0])} m, {mean_std_text(g[1], 2)}° ({len(g[0])} seed{'s' if len(g[0]) != 1 else ''})"
        ratio = "—" if g is None else mean_std_text([p / b["median_pos"] for p in g[0]])
        rows.append([SCENES[kind][0], f"{b['median_pos']:.3f} m, {b['median_rot']:.2f}°", g_text, ratio])
    if rows:
        from .evaluate import to_markdown

        lines += ["## Is the scene hard enough? The mean-pose baseline", "",
                  "Median test errors of always answering the training set's mean pose, against the G-only model "
                  "(a ratio well below 1 means the global loss alone has learned something):", "",
                  to_markdown([["Scene", "mean pose", "G only", "G / mean pose (position)"]] + rows), ""]
    alias = results.get("aliasing", {})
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
    any_ratio = False
    for kind in scenes:
        rs = headline_ratios(results, kind, seeds)
        if not rs:
            continue
        if not any_ratio:
            lines += ["## Headline ratios", "",
                      "Ratios of median errors, per seed and then mean ± sample std over seeds (one value: one "
                      "seed, no spread). Below 1: the first configuration is better. The issue's target is "
                      "full / G <= 0.85 in position on the indoor scene.", ""]
            any_ratio = True
        from .evaluate import to_markdown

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
    label = _paper_label(stem, kind)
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


def _default_command(meta: dict, seeds: int) -> str:
    return f"python -m rgsiam ablate --preset {meta.get('preset', '?')} --seeds {seeds}"


def write_report(results: dict, out, tables: Sequence[str] = tuple(TABLES),
                 scenes: Sequence[str] = ("indoor", "outdoor"), seeds: int = 3, figures: bool = True) -> Path:
    """``out/ablation.md`` (each table in the paper's format, ours beside the paper's Average) and one bar chart
    per table and scene (``out/ablation_<table>_<scene>.png``). Returns the markdown path."""
    from . import evaluate as E

    out = Path(out)
    meta = results.get("meta", {})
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
    runs = results.get("runs", {})
    total_time = sum(r.get("train_seconds", 0) for r in runs.values())
    wall_time = sum(r.get("wall_seconds", 0) for r in runs.values())
    lines += [f"Runs recorded: {len(runs)}, total training time {total_time / 60:.1f} min "
              f"(wall time of the runs, with data loading and evaluation, {wall_time / 60:.1f} min, summed over "
              "processes).", ""]
    if figures:
        import matplotlib.pyplot as plt

        for kind, rec in results.get("aliasing", {}).items():
            if kind in scenes:
                fig = aliasing_figure(rec)
                fig.savefig(out / f"ablation_aliasing_{kind}.png", dpi=90, bbox_inches="tight")
                plt.close(fig)
    lines += _checks_markdown({**results, "_out": str(out)}, scenes, seeds)
    for tkey in tables:
        title, stem, cols = TABLES[tkey]
        if tkey == "similarity":
            rows = [results.get("similarity", {}).get(k) for k in scenes]
            rows = [r for r in rows if r]
            if rows:
                lines += [f"## {title} ({stem})", "", similarity_markdown(rows), ""]
                if figures:
                    import matplotlib.pyplot as plt

                    fig = similarity_figure(rows)
                    fig.savefig(out / "ablation_similarity.png", dpi=90, bbox_inches="tight")
                    plt.close(fig)
                    lines += ["![Paired-image similarity](ablation_similarity.png)", ""]
            continue
        for kind in scenes:
            t = ablation_table(results, tkey, kind, seeds)
            if t is None:
                continue
            lines += [f"## {title}: {SCENES[kind][0]} ({t['label']})", "", E.to_markdown(t["rows"]), ""]
            if figures:
                import matplotlib.pyplot as plt

                fig = ablation_figure(t)
                name = f"ablation_{tkey}_{kind}.png"
                fig.savefig(out / name, dpi=90, bbox_inches="tight")
                plt.close(fig)
                lines += [f"![{title}, {kind}]({name})", ""]
    if runs:
        rows = [["Run", "epochs", "steps", "train (min)", "median position, orientation"]]
        for rid in sorted(runs):
            r = runs[rid]
            rows.append([rid, str(r.get("config", {}).get("epochs", "?")), str(r.get("steps", "?")),
                         f"{r.get('train_seconds', 0) / 60:.1f}",
                         E.format_pair(r["median_pos"], r["median_rot"]) if "median_pos" in r else "—"])
        lines += ["## Every recorded run", "", E.to_markdown(rows), ""]
    path = out / "ablation.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
