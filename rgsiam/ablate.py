"""The paper's ablations (sec. Discussion) on the synthetic indoor (7-Scenes layout) and outdoor (Cambridge
layout) scenes: ``python -m rgsiam ablate --preset cpu --seeds 3 --out DIR`` (``--protocol``: the committed
results, ``rgsiam.protocol``).

Tables (keys of :data:`TABLES`, defined in ``rgsiam.suite``), each in the paper's format, with our mean ± std
over seeds beside the paper's published Average (``rgsiam.evaluate.PAPER_RESULTS``) as a reference -- the
paper's numbers are for real 7-Scenes / Cambridge with an ImageNet ResNet50, ours for a small network on a
synthetic scene, so only the *ordering* of the columns can be compared:

``loss``       Loss Analysis (tab:loss analysis:*): G, G+C, G+C+R, G+C+R+M
``rel_loss``   Comparison of Relative Geometry Losses (tab:rel_loss analysis:*): G, G+M, G+C, G+R, G+C+R+M
``metric``     Comparison of Metric Losses (tab:metric_loss analysis:*): G+C+R plus Siamese, triplet, MDLoss
``reference``  Reference Image Analysis (tab:refence performance:*): G+C+R, full loss with Random / Next pairs
``similarity`` paired-image similarity (tab:dataset_details): average GIST distance of Next and Random pairs, with
               train/test counts and spatial extent (no training)

This module runs the suite; every finished run is recorded in ``<out>/ablation.json`` at once (shards merge
under a file lock), and every run checkpoints into ``runs/ablation/<preset>/...``: an interrupted suite, started
again, skips finished runs and resumes the interrupted one from its last epoch. The scene checks live in
``rgsiam.scene_checks``, the report in ``rgsiam.report``; their functions are importable from here too.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Sequence

import torch

from .config import IO_FIELDS, Config, atomic_write_text
from .report import RATIOS, ablation_figure, ablation_table, headline_ratios, mean_std_text, write_report
from .runtime import cpu_info, usable_cores
from .scene_checks import (ALIAS_MIN_DISTANCE, aliased_pair, aliasing_figure, mean_pose_rows, similarity_figure,
                           similarity_markdown, similarity_rows)
from .suite import FULL, GCR, SCENES, TABLES, Run, job_config, run_id, suite_runs

__all__ = ["Run", "TABLES", "SCENES", "suite_runs", "run_suite", "write_report", "similarity_rows",
           "similarity_markdown", "load_results", "mean_pose_rows", "aliased_pair", "aliasing_figure",
           "headline_ratios", "ablation_table", "ablation_figure", "similarity_figure", "mean_std_text",
           "ALIAS_MIN_DISTANCE", "RATIOS", "FULL", "GCR", "run_id", "job_config", "save_results",
           "record_scene_checks", "train_items", "machine_meta", "check_folder"]

_MERGED = ("runs", "similarity", "baseline", "aliasing")  # the parts of ablation.json that shards merge


def load_results(path) -> dict:
    """The results dict of ``ablation.json`` at ``path``, or an empty one; ``ValueError`` naming the file if it
    is not valid JSON (e.g. cut short)."""
    path = Path(path)
    if path.is_file():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{path} is not valid JSON ({e}); restore it (git checkout, a backup) or move it away "
                             "to start the suite afresh") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path} holds a JSON {type(data).__name__}, not a suite's results (an object with "
                             "meta and runs); restore it or move it away to start the suite afresh")
        return data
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


def save_results(results: dict, json_path: Path, written: Sequence[str] = ()) -> None:
    """Write ``results``, merged under the lock with what other shards wrote since we read the file.

    Run records: the file's, with this process's ``written`` run ids on top, and ``results``' runs that the
    file lacks. The records ``results`` loaded earlier never override the file's: another shard may have
    replaced one since (``results["runs"]`` is then brought up to date). The other parts: ``results``' on top of
    the file's."""
    with _locked(json_path):
        disk = load_results(json_path)
        runs, on_disk = results.get("runs", {}), disk.get("runs", {})
        mine = {rid: rec for rid, rec in runs.items() if rid not in on_disk or rid in written}
        results["runs"] = {**on_disk, **mine}
        for key in (k for k in _MERGED if k != "runs"):
            results[key] = {**disk.get(key, {}), **results.get(key, {})}
        results["meta"] = {**disk.get("meta", {}), **results.get("meta", {})}  # keep what another process added
        results["meta"]["loadavg_end"] = _loadavg()
        atomic_write_text(json_path, json.dumps(results, indent=1) + "\n")


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (OSError, AttributeError):  # pragma: no cover
        return None


def machine_meta() -> dict:
    """What a results file records about the machine and the software that trained its runs
    (``results["meta"]``): written when a run is trained (``train_items``), so that rebuilding a report elsewhere
    does not describe the rebuilding machine as the one that trained."""
    return {"torch": str(torch.__version__), "python": platform.python_version(), "cpu": cpu_info()["model"],
            "cores": usable_cores(), "threads": torch.get_num_threads(), "platform": platform.platform()}


def check_folder(results: dict, json_path: Path, preset: str, protocol: bool | None = None,
                 replace: bool = False) -> None:
    """``ValueError`` when ``results`` (read from ``json_path``) holds runs of another preset, or (unless
    ``replace``) runs of the other kind of suite: a plain suite's where the ``protocol`` (True) writes, or the
    protocol's where a plain suite (False) would; ``protocol=None`` checks the preset only. One report would put
    them side by side, or rewrite the other's report."""
    meta, runs = results.get("meta", {}), results.get("runs")
    old = meta.get("preset")
    if runs and old is not None and old != preset:
        raise ValueError(f"{json_path} holds runs of the {old!r} preset, not {preset!r}: write this suite to another "
                         "--out (and --runs)")
    if runs and not replace and protocol is not None and bool(meta.get("protocol")) != protocol:
        mine, theirs = ("the protocol", "a plain suite's") if protocol else ("a plain suite", "the protocol's")
        raise ValueError(f"{json_path} holds {theirs} runs: write {mine} to another --out (and --runs), or pass "
                         "--replace to retrain and replace them")


def _is_recorded(rec: dict | None, cfg: Config) -> bool:
    """Whether ``rec`` was trained with ``cfg``: every setting equal but those of ``IO_FIELDS`` (so the
    initialisation, the precision and the training length count)."""
    if rec is None:
        return False
    return not _differences(rec, cfg)


def _differences(rec: dict, cfg: Config) -> dict:
    """The settings (outside ``IO_FIELDS``) in which record ``rec`` was trained otherwise than ``cfg``."""
    if "config" not in rec:
        raise ValueError(f"a run record without its config (keys {sorted(rec)}): the results file was edited or "
                         "written by something else")
    return Config.from_dict(rec["config"]).diff(cfg, ignore=IO_FIELDS)


def _clear_stale(run_dir: Path, cfg: Config) -> None:
    """Remove ``run_dir`` when the run it holds cannot be a part of ``cfg``'s: other settings outside
    ``IO_FIELDS`` and ``max_steps``, or more steps than ``cfg.max_steps``. Resuming it would continue (another
    cosine schedule) or report (a longer run) another run's training under ``cfg``'s name."""
    path = run_dir / "config.json"
    if not path.is_file():
        return
    old = Config.from_json(path)
    changed = sorted(old.diff(cfg, ignore=IO_FIELDS | {"max_steps"}))
    if cfg.max_steps is not None and (old.max_steps is None or old.max_steps > cfg.max_steps):
        changed.append("max_steps")
    if changed:
        print(f"{run_dir} holds a run with other settings ({', '.join(changed)}): training it afresh",
              file=sys.stderr)
        shutil.rmtree(run_dir)


def run_suite(preset: str = "cpu", seeds: int = 3, scenes: Sequence[str] = ("indoor", "outdoor"),
              tables: Sequence[str] = tuple(TABLES), out="results", runs_dir="runs/ablation", root=None,
              progress: bool = True, overrides: dict | None = None, shard: tuple[int, int] = (0, 1),
              notes: str | None = None, only: Sequence[str] | None = None, replace: bool = False,
              command: str | None = None, prepare=None) -> dict:
    """Train and evaluate every job of ``tables`` (resumable), then write ``ablation.json``, ``ablation.md``
    and the figures into ``out``. ``overrides`` go to every run's Config (e.g. ``{"max_steps": 2}``).

    ``shard=(i, n)`` runs only jobs ``i, i + n, i + 2n, ...`` of the suite: start ``n`` processes with
    ``i = 0 .. n-1`` (one torch thread each) to use ``n`` cores; they share ``ablation.json`` (every save merges
    under a file lock). ``only`` restricts the jobs to those whose run id (``indoor/G-next/seed1``) or run key
    (``G|-|next``, see :class:`Run`) is listed. ``notes`` (Markdown) is kept in the json's meta and printed at the
    top of ablation.md, and ``command`` (the command line) as the one that wrote it. A job recorded with other
    settings is refused unless ``replace`` (retrain it and replace its record), and so is a file of another
    preset or of the protocol (:func:`check_folder`); ``prepare()``, when given, runs after these checks and
    before the first run (the command line renders the scenes there). Returns the results dict (as in
    ablation.json)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "ablation.json"
    i, n = shard
    if not (0 <= i < n):
        raise ValueError(f"shard must be (i, n) with 0 <= i < n; got {shard}")
    jobs = _select(suite_runs(tables, scenes, seeds), only)[i::n]
    configs = [job_config(preset, kind, run, seed, root, overrides) for kind, run, seed in jobs]  # bad overrides fail here
    results = load_results(json_path)
    check_folder(results, json_path, preset, protocol=False, replace=replace)
    results["meta"] = {**results.get("meta", {}), "preset": preset, "seeds": seeds}
    if results["meta"].get("protocol"):  # --replace into the protocol's folder: from now on a plain suite's,
        results["meta"]["protocol"] = None  # whose report says so (None, not absent: saving merges the file's meta)
    results["meta"].setdefault("loadavg_start", _loadavg())
    if overrides:
        results["meta"]["overrides"] = dict(overrides)
    if notes is not None:
        results["meta"]["notes"] = notes
    _train_jobs(results, json_path, jobs, configs, Path(runs_dir) / preset, progress, desc=f"ablate {preset}",
                replace=replace, on_train={"command": command} if command else None, prepare=prepare)
    if i == n - 1:  # the last shard has the fewest runs
        record_scene_checks(results, json_path, preset, tables, scenes, root, progress, overrides)
    save_results(results, json_path)
    write_report(results, out, tables=tables, scenes=scenes, seeds=seeds)
    return results


def _select(jobs: list, only: Sequence[str] | None) -> list:
    """The jobs whose run id or run key ``only`` lists (all for None); ``ValueError`` naming what matches nothing."""
    if only is None:
        return jobs
    unknown = [o for o in only if not any(o in (run_id(*j), j[1].key) for j in jobs)]
    if unknown:
        examples = ", ".join([run_id(*jobs[0]), jobs[0][1].key] if jobs else [])
        raise ValueError(f"--only {' '.join(unknown)}: no job of this suite has that run id or run key "
                         f"(e.g. {examples}; check --seeds, --scenes and --tables)")
    return [j for j in jobs if run_id(*j) in only or j[1].key in only]


def _train_jobs(results: dict, json_path: Path, jobs: list, configs: list, runs_dir: Path, progress: bool,
                desc: str, evidence: bool = False, replace: bool = False, on_train: dict | None = None,
                prepare=None) -> None:
    """Train every job not yet recorded with the same configuration; record and save each at once.

    With ``evidence``, each record also holds ``rgsiam.evidence.run_evidence`` and the run's per-epoch history
    is written to ``<json folder>/histories/<run id>.json`` (``rgsiam.evidence.compact_history``)."""
    items = [(run_id(kind, run, seed), {"scene": kind, "run": run.key, "terms": run.terms, "metric": run.metric,
                                        "pairs": run.pairs, "seed": seed}, cfg)
             for (kind, run, seed), cfg in zip(jobs, configs)]
    train_items(results, json_path, items, runs_dir, progress, desc, evidence, replace, on_train, prepare)


def train_items(results: dict, json_path: Path, items: list, runs_dir: Path, progress: bool, desc: str,
                evidence: bool = False, replace: bool = False, on_train: dict | None = None,
                prepare=None) -> None:
    """Train ``items`` = ``[(run id, fields of its record, Config)]`` in order, skipping those recorded in
    ``results["runs"]`` with the same configuration (:func:`_is_recorded`); each run checkpoints into
    ``runs_dir / run id`` (resumable) and is saved to ``json_path`` as soon as it ends. A run recorded with
    other settings is refused before anything trains (``ValueError`` naming them), unless ``replace``: a results
    file keeps the runs it reports, and a suite of other settings belongs in another folder. When a run trains,
    ``results["meta"]`` takes :func:`machine_meta` and ``on_train`` (e.g. the command). ``prepare()`` runs after
    the refusal check and before the first run."""
    from .train import fit

    _refuse_replacing(results, json_path, items, replace)
    kept = sum(_is_recorded(results["runs"].get(rid), cfg) for rid, _, cfg in items)
    if kept:
        _note_kept(json_path, f"{kept} of {len(items)} runs")
    if prepare is not None:
        prepare()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(items), desc=desc, unit="run", position=0)
    try:
        for rid, info, cfg in items:
            if not _is_recorded(results["runs"].get(rid), cfg):
                if bar is not None:
                    bar.set_postfix_str(rid)
                t = time.perf_counter()
                _clear_stale(runs_dir / rid, cfg)
                resumed = (runs_dir / rid / "last.pt").is_file()  # fit goes on from it: wall_seconds is this part's
                res = fit(cfg, out_dir=runs_dir / rid, resume=True, progress=False)
                m = res["metrics"]
                rec = {**info, "config": cfg.to_dict(),
                       **{k: m[k] for k in ("median_pos", "median_rot", "mean_pos", "mean_rot", "within", "n")},
                       "val": m.get("val"), "train": m.get("train"),  # the final model on validation and training
                       "train_seconds": m["train_seconds"], "steps": m["steps"]}
                if evidence:
                    from .evidence import compact_history, run_evidence

                    rec["evidence"] = run_evidence(res, res["splits"])
                    path = json_path.parent / "histories" / f"{rid}.json"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    atomic_write_text(path, json.dumps(compact_history(res["history"])) + "\n")
                rec["wall_seconds"] = round(time.perf_counter() - t, 2)
                if resumed:
                    rec["resumed"] = True  # rgsiam.report.run_time counts it as a lower bound
                results["runs"][rid] = rec
                results.setdefault("meta", {}).update({**machine_meta(), **(on_train or {})})  # what trained it
                save_results(results, json_path, written=[rid])
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()


def _note_kept(json_path: Path, what: str) -> None:
    """Say on stderr that ``what`` recorded in ``json_path`` is reused: records are matched by settings only, so
    after a change to rgsiam's code they are still those of the old code."""
    print(f"{json_path}: {what} recorded there with these settings kept, not recomputed (records are matched by "
          "settings, not by the code that computed them: after changing rgsiam, give a fresh --out)", file=sys.stderr)


def _refuse_replacing(results: dict, json_path: Path, items: list, replace: bool) -> None:
    """``ValueError`` for the first item recorded in ``results`` with other settings than its Config (unless
    ``replace``)."""
    if replace:
        return
    for rid, _, cfg in items:
        rec = results.get("runs", {}).get(rid)
        diff = _differences(rec, cfg) if rec is not None else {}
        if diff:
            shown = ", ".join(f"{k} {a!r} there, {b!r} here" for k, (a, b) in sorted(diff.items())[:4])
            raise ValueError(f"{json_path} holds {rid} trained with other settings ({shown}): write this suite to "
                             "another --out (and --runs), or pass --replace to retrain and replace it")


def record_scene_checks(results: dict, json_path: Path, preset: str, tables: Sequence[str],
                        scenes: Sequence[str], root, progress: bool, overrides: dict | None = None) -> None:
    """Similarity rows (when its table is asked for), the mean-pose baseline and one aliased pair per scene, for
    the scenes not yet checked on the scene the runs trained on: the preset's ``scene_size`` and
    ``scene_params``, or those of ``overrides``, as every run of the suite got them. The baseline is the mean
    pose of the runs' training part (their ``val_sequences`` held out), and is redone when those differ."""
    scene = {k: v for k, v in (overrides or {}).items() if k in ("scene_size", "scene_params", "val_sequences")}
    cfg = Config.preset(preset, **scene)
    size = cfg.scene_size
    params = json.loads(json.dumps(dict(cfg.scene_params or {})))  # as ablation.json holds it: tuples are lists
    val = None if cfg.val_sequences is None else list(cfg.val_sequences)

    def stale(row: dict | None, part: str = "") -> bool:
        return row is None or row.get("size") != size or row.get("scene_params", {}) != params or (
            part == "baseline" and ("val_sequences" not in row or row["val_sequences"] != val))

    kept = [f"{part} {kind}" for part in ("similarity", "baseline", "aliasing") for kind in scenes
            if (part != "similarity" or "similarity" in tables) and not stale(results.get(part, {}).get(kind), part)]
    if kept:
        _note_kept(json_path, "the scene checks " + ", ".join(kept))
    if "similarity" in tables:
        done = results.setdefault("similarity", {})
        todo = [k for k in scenes if stale(done.get(k))]
        if todo:
            for row in similarity_rows(todo, size=size, root=root, progress=progress, scene_params=params):
                done[row["scene"]] = row
            save_results(results, json_path)
    base = results.setdefault("baseline", {})
    for kind, row in mean_pose_rows([k for k in scenes if stale(base.get(k), "baseline")], size=size, root=root,
                                    scene_params=params, val_sequences=val).items():
        base[kind] = row
    alias = results.setdefault("aliasing", {})
    for kind in scenes:
        if stale(alias.get(kind)):
            alias[kind] = aliased_pair(kind, size=size, root=root, progress=progress, scene_params=params)
