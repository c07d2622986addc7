"""The ablation protocol of ``results/protocol.md``: settings chosen on validation, then the paper's tables.

``python -m rgsiam ablate --protocol --shard 0/2 --threads 1`` (and ``1/2`` beside it) runs three stages per
scene, every choice on the validation split and none on test:

A. G alone over :attr:`Protocol.stage_a` (lr x initialisation) at the selection seed; the lowest validation
   median position error of the final model wins, and every configuration of the scene uses it;
B. the full model (G+C+R+M, MDLoss, Next pairs) over :attr:`Protocol.stage_b` (alpha) at A's winner; the winner
   is used by every MDLoss configuration;
C. the tables' configurations (``rgsiam.suite.TABLES``) with :attr:`Protocol.seeds` seeds per table, each run
   recording its evidence (``rgsiam.evidence``) and its compact history.

Selection runs go to ``selection.json``, the tables' runs to ``ablation.json`` (both beside each other in
``out``). Shards split each stage's jobs (``i, i + n, ...``) and wait for each other between stages: a stage's
choice needs all of its runs. Everything is resumable: a finished run is never trained twice.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from .suite import FULL, GCR, TABLES, Run, job_config, run_id

__all__ = ["Protocol", "PROTOCOL", "selection_id", "protocol_jobs", "choose", "run_protocol", "protocol_command"]


@dataclass(frozen=True)
class Protocol:
    """The grids, seeds and selection seed of ``results/protocol.md`` (the defaults are that file's)."""

    stage_a: tuple = tuple({"pretrained": p, "lr": lr} for p in (False, True) for lr in (5e-4, 1e-3, 2e-3))
    stage_b: tuple = tuple({"alpha": a} for a in (10.0, 100.0))
    seeds: dict = field(default_factory=lambda: {"loss": 5, "rel_loss": 3, "metric": 3, "reference": 3})
    selection_seed: int = 100
    log_every: int = 1  # every step logged: the metric loss's active share is counted over all steps

    @property
    def max_seeds(self) -> int:
        """The largest number of seeds any of the tier's stages runs."""
        return max(self.seeds.values())


PROTOCOL = Protocol()


def _setting_text(setting: dict) -> str:
    """``{"pretrained": False, "lr": 5e-4}`` -> ``"lr0.0005-scratch"``; ``{"alpha": 30.0}`` -> ``"alpha30"``."""
    parts = [f"{k}{v:g}" for k, v in setting.items() if k != "pretrained"]
    if "pretrained" in setting:
        parts.append("pretrained" if setting["pretrained"] else "scratch")
    return "-".join(parts)


def selection_id(stage: str, kind: str, setting: dict) -> str:
    """``"A/indoor/lr0.001-scratch"``: the record key of one selection run."""
    return f"{stage}/{kind}/{_setting_text(setting)}"


# Stage C's order (results/protocol.md, change 1): the headline pair first, then the loss table's other columns,
# then the other analyses, then the loss table's extra seeds, so that a suite stopped early has whole comparisons.
TIERS = ((Run("G"), FULL), (Run("G+C"), GCR),
         (Run("G+M"), Run("G+R"), Run("G+C+R+M", metric="siamese"), Run("G+C+R+M", metric="triplet"),
          Run("G+C+R+M", pairs="random")))


def protocol_jobs(scenes: Sequence[str], protocol: Protocol = PROTOCOL) -> list[tuple[str, Run, int]]:
    """Stage C's unique (scene, run, seed) jobs: each run with the most seeds any of its tables asks for.

    Order: for the first 3 seeds, tier by tier of :data:`TIERS` (seed, then scene, then run within a tier); then
    the remaining seeds. A suite cut short therefore holds complete paired comparisons (G and the full model on
    both scenes first), and two shards taking every other job get a mix of long and short runs."""
    unknown = [t for t in protocol.seeds if t not in TABLES or t == "similarity"]
    if unknown:
        raise ValueError(f"protocol seeds name unknown tables {unknown}")
    need: dict[Run, int] = {}
    for t, n in protocol.seeds.items():
        for _, r, _, _ in TABLES[t][2]:
            need[r] = max(need.get(r, 0), n)
    order = [r for tier in TIERS for r in tier if r in need] + [r for r in need if not any(r in t for t in TIERS)]
    first = min(3, protocol.max_seeds)
    jobs = [(kind, r, s) for tier in TIERS for s in range(first) for kind in scenes for r in tier
            if r in need and s < need[r]]
    jobs += [(kind, r, s) for s in range(first) for kind in scenes for r in order
             if not any(r in t for t in TIERS) and s < need[r]]
    jobs += [(kind, r, s) for s in range(first, protocol.max_seeds) for kind in scenes for r in order if s < need[r]]
    return jobs


def choose(selection: dict, stage: str, kind: str, grid: Sequence[dict]) -> dict | None:
    """The setting of ``grid`` whose selection run has the lowest validation median position error (rounded to
    the millimetre; ties go to the earlier entry), or ``None`` while a run of the grid is missing."""
    best, best_err = None, None
    for setting in grid:
        rec = selection.get("runs", {}).get(selection_id(stage, kind, setting))
        if rec is None:
            return None
        err = round(rec["val"]["median_pos"], 3)
        if best_err is None or err < best_err:
            best, best_err = setting, err
    return dict(best)


def _check_validation(preset, scenes, root, overrides, protocol) -> None:
    """Refuse, before any run, a protocol whose runs would have no validation split: every choice of stages A and
    B is made on it (after ``prepare``, which renders the scenes)."""
    from .build import build_splits

    for kind in scenes:
        cfg = job_config(preset, kind, Run("G"), protocol.selection_seed, root, overrides)
        if build_splits(cfg).val is None:
            raise ValueError(f"the {kind} scene's runs have no validation split (val_sequences={cfg.val_sequences}), "
                             "and the protocol chooses every setting on it")


def _stage_items(preset, stage, kind, grid, base, terms_run, protocol, root, overrides):
    items = []
    for setting in grid:
        over = {**overrides, **base, **setting, "log_every": protocol.log_every}
        cfg = job_config(preset, kind, terms_run, protocol.selection_seed, root, over)
        items.append((selection_id(stage, kind, setting),
                      {"stage": stage, "scene": kind, "setting": setting, "terms": terms_run.terms}, cfg))
    return items


def _wait_for(sel_path: Path, stage: str, scenes, grid, timeout: float, poll: float) -> dict:
    """Re-read ``selection.json`` until every scene's ``stage`` grid is complete (the other shards' runs);
    returns ``{scene: chosen setting}``. ``TimeoutError`` after ``timeout`` seconds."""
    from .ablate import load_results

    t0 = time.monotonic()
    while True:
        sel = load_results(sel_path)
        chosen = {k: choose(sel, stage, k, grid) for k in scenes}
        if all(v is not None for v in chosen.values()):
            return chosen
        if time.monotonic() - t0 > timeout:
            missing = [k for k, v in chosen.items() if v is None]
            raise TimeoutError(f"stage {stage}: runs of {missing} still missing from {sel_path} after {timeout:.0f} s; "
                               "start the other shards (the same command with --shard i/n), then run this again")
        time.sleep(poll)


def protocol_command(preset: str, scenes: Sequence[str], shards: int, overrides: dict, out=None) -> str:
    """The command line that runs this protocol, for the report's "Written by" line: the preset, scenes,
    overrides and ``out`` only where they are not the defaults, and ``shards`` processes of one thread each."""
    from .report import suite_command

    return suite_command(preset, None, scenes, overrides=overrides, shards=shards, out=out, protocol=True)


def run_protocol(preset: str = "cpu", scenes: Sequence[str] = ("indoor", "outdoor"), out="results",
                 runs_dir="runs/protocol", root=None, progress: bool = True, shard: tuple[int, int] = (0, 1),
                 overrides: dict | None = None, protocol: Protocol = PROTOCOL, timeout: float = 4 * 3600,
                 poll: float = 10.0, scene_checks: bool = True, replace: bool = False, prepare=None) -> dict:
    """Run stages A, B and C (module docstring) and write the report; returns the ablation results dict.

    ``overrides`` go to every run (tests: ``{"max_steps": 2}``); ``shard=(i, n)`` as in
    :func:`rgsiam.ablate.run_suite`. ``scene_checks=False`` leaves out the mean-pose baseline, the aliased pair
    and the similarity rows (GIST over every training frame, which on the tiny scene outweighs the tiny runs;
    notebook 09's live run reads them from the committed results instead). ``replace`` as in
    :func:`rgsiam.ablate.train_items` (a run recorded with other settings is refused without it), and a folder
    of another preset or of a plain suite is refused before stage A (:func:`rgsiam.ablate.check_folder`);
    ``prepare()`` runs after those checks, before the first run."""
    from .ablate import check_folder, load_results, record_scene_checks, save_results, train_items, write_report

    out, runs_dir = Path(out), Path(runs_dir) / preset
    out.mkdir(parents=True, exist_ok=True)
    i, n = shard
    if not 0 <= i < n:
        raise ValueError(f"shard must be (i, n) with 0 <= i < n; got {shard}")
    overrides = dict(overrides or {})
    chosen_here = {f for grid in (protocol.stage_a, protocol.stage_b) for setting in grid for f in setting}
    taken = sorted(set(overrides) & (chosen_here | {"log_every"}))
    if taken:  # they would be overwritten in every run and still be recorded as given
        raise ValueError(f"{', '.join(taken)}: the protocol chooses or sets these itself in every run (its stages A "
                         "and B, results/protocol.md); run a plain suite to fix them")
    sel_path, json_path = out / "selection.json", out / "ablation.json"

    sel, results = load_results(sel_path), load_results(json_path)
    check_folder(sel, sel_path, preset)  # before any run: the selection of this preset, and
    check_folder(results, json_path, preset, protocol=True, replace=replace)  # the protocol's own folder
    if prepare is not None:
        prepare()
    _check_validation(preset, scenes, root, overrides, protocol)
    sel.setdefault("meta", {})["preset"] = preset
    items = [it for k in scenes for it in _stage_items(preset, "A", k, protocol.stage_a, {}, Run("G"), protocol,
                                                       root, overrides)]
    train_items(sel, sel_path, items[i::n], runs_dir / "selection", progress, f"protocol A {i}/{n}",
                replace=replace)
    chosen_a = _wait_for(sel_path, "A", scenes, protocol.stage_a, timeout, poll)

    sel = load_results(sel_path)
    items = [it for k in scenes for it in _stage_items(preset, "B", k, protocol.stage_b, chosen_a[k], FULL,
                                                       protocol, root, overrides)]
    train_items(sel, sel_path, items[i::n], runs_dir / "selection", progress, f"protocol B {i}/{n}",
                replace=replace)
    chosen_b = _wait_for(sel_path, "B", scenes, protocol.stage_b, timeout, poll)
    chosen = {k: {**chosen_a[k], **chosen_b[k]} for k in scenes}

    results = load_results(json_path)
    results["meta"] = {**results.get("meta", {}), "preset": preset, "seeds": protocol.max_seeds,
                       "protocol": {"chosen": chosen, "seeds": dict(protocol.seeds),
                                    "selection_seed": protocol.selection_seed, "overrides": overrides}}
    jobs = protocol_jobs(scenes, protocol)[i::n]
    items = [(run_id(k, r, s), {"scene": k, "run": r.key, "terms": r.terms, "metric": r.metric, "pairs": r.pairs,
                                "seed": s},
              job_config(preset, k, r, s, root, {**overrides, **chosen[k], "log_every": protocol.log_every}))
             for k, r, s in jobs]
    train_items(results, json_path, items, runs_dir, progress, f"protocol C {i}/{n}", evidence=True,
                replace=replace, on_train={"command": protocol_command(preset, scenes, n, overrides, out)})
    tables = [t for t in TABLES if t in protocol.seeds or t == "similarity"]
    if i == n - 1 and scene_checks:
        record_scene_checks(results, json_path, preset, tables, scenes, root, progress, overrides)
    save_results(results, json_path)
    write_report(load_results(json_path), out, tables=tables, scenes=scenes, seeds=protocol.max_seeds)
    return load_results(json_path)
