"""Command line: ``python -m rgsiam {demo, generate, train, evaluate, pretrain, similarity, bench, ablate} ...``.

Every subcommand has ``--help``. Expected failures (bad arguments, missing data, a mismatching checkpoint, a
diverged run) print one line ``rgsiam <command>: error: ...`` and exit with status 2 (``RGSIAM_DEBUG=1`` shows
the traceback instead); any other error is a bug and shows its full traceback.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from .arguments import build_parser, parse
from .config import PRESETS, Config, check_output_file, check_output_folder, parse_terms
from .demo import DEMO_BASE, DEMO_CHOSEN, DEMO_LEVERS, DEMO_QUICK, DEMO_SCENE, demo_config  # noqa: F401 (re-exported)
from .train import NonFiniteLossError
from .weights import WeightsChecksumError, WeightsUnavailableError

__all__ = ["main", "build_parser", "config_from_args", "demo_config"]

# Failures that are the user's to fix (bad arguments or config values, a missing dataset or checkpoint, a
# checkpoint from another run, a diverged run): one line. Anything else is a bug and keeps its traceback.
_EXPECTED = (FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError, ValueError,
             FloatingPointError,
             NonFiniteLossError, TimeoutError, WeightsChecksumError, WeightsUnavailableError)


def _fail(cmd: str, err: BaseException) -> int:
    """Print the one-line error of an expected failure and return the exit status 2. An error re-raised from a
    DataLoader worker ("Caught ... in DataLoader worker process 0", then the worker's traceback) is reported by
    its last line, the worker's own error."""
    lines = [ln.strip() for ln in str(err).strip().splitlines() if ln.strip()]
    if len(lines) > 1 and lines[0].startswith("Caught ") and "Original Traceback" in str(err):
        msg = lines[-1]
    else:
        msg = lines[0] if lines else type(err).__name__
    print(f"rgsiam {cmd}: error: {msg}", file=sys.stderr)
    return 2


# ----------------------------------------------------------------------------------------------------------
# demo
# ----------------------------------------------------------------------------------------------------------


# The demo's configuration lives in rgsiam.demo; this section runs it.


def _render_first(cfg: Config, progress: bool) -> None:
    """Render a missing synthetic scene before ``fit``, with a bar (the demo's scene takes a while on a fresh clone):
    ``fit`` renders silently, so that a notebook's output does not depend on whether its scene was cached.
    Under torchrun only rank 0 shows the bar; the others wait on the scene's lock."""
    if cfg.data == "synthetic":
        from .build import check_validation_before_rendering, synthetic_scene

        scene = synthetic_scene(cfg)
        check_validation_before_rendering(cfg, scene)
        scene.ensure(cfg.root, progress=progress and int(os.environ.get("RANK", "0")) == 0)


def _check_run_folder(out: Path, cfg: Config, resume: bool) -> None:
    """Before rendering: ``out`` must be a folder or not exist yet, and a run that ``--resume`` would continue
    must come from a compatible configuration (``fit`` checks it too, but only after the scene is rendered)."""
    check_output_folder(out, "--out")
    if resume and (out / "last.pt").is_file():
        from .checkpoint import check_compatible, read_checkpoint

        stored = read_checkpoint(out / "last.pt").get("config")
        if isinstance(stored, dict):
            check_compatible(Config.from_dict(stored), cfg, out / "last.pt")


# What a rerun of the demo may change and still count as the same demo (where and how it computes).
_PLACEMENT = ("device", "root", "num_workers", "amp", "channels_last")


def _check_demo_rerun(run_dir: Path, cfg: Config) -> None:
    """A demo run without ``--resume`` trains afresh into ``run_dir``: refused when the run there was trained with
    other settings (``--epochs``, ``--quick`` into the same ``--out``, ...), which a slip would otherwise replace;
    a run of the same settings is simply retrained."""
    path = run_dir / "last.pt"
    if not path.is_file():
        return
    from .checkpoint import read_checkpoint

    remedy = "pass --out for a new folder, or delete it"
    try:
        stored = read_checkpoint(path).get("config")
        theirs = Config.from_dict(stored).to_dict() if isinstance(stored, dict) else None
    except Exception as e:  # a damaged file, another program's, or a config this version refuses
        raise ValueError(f"{path} cannot be read as an rgsiam run ({type(e).__name__}: {e}); {remedy}") from None
    if theirs is None:
        raise ValueError(f"{path} holds no run configuration; {remedy}")
    mine = cfg.to_dict()
    diff = [k for k in mine if k not in _PLACEMENT and mine[k] != theirs.get(k)]
    if diff:
        shown = "; ".join(f"{k}: {theirs.get(k)!r} there, {mine[k]!r} here" for k in diff[:4])
        more = f"; and {len(diff) - 4} more" if len(diff) > 4 else ""
        raise ValueError(f"{run_dir} holds a run of other settings ({shown}{more}): {remedy}")


def cmd_demo(a) -> int:
    """``demo``: train the demo's full model (:func:`demo_config`), print its table beside the mean pose and its
    train / val / test medians, write the figures and ``table.md`` into ``--out``."""
    from . import evaluate as E
    from . import plots
    from .train import fit, resolve_device

    t0 = time.perf_counter()
    cfg = demo_config(a.preset, quick=a.quick, device=a.device, **({"epochs": a.epochs} if a.epochs else {}),
                      **({"root": a.root} if a.root else {}))
    resolve_device(cfg.device)  # a missing GPU is refused before the scene is rendered
    variant = "-quick" if a.quick else "" if a.preset == "cpu" else f"-{a.preset}"
    out = Path(a.out) if a.out else Path("runs") / f"demo{variant}"
    _check_run_folder(out / "run", cfg, a.resume)
    if not a.resume:
        _check_demo_rerun(out / "run", cfg)
    print(f"rgsiam demo: training {cfg.backbone} at {cfg.image_size}px on the synthetic {cfg.scene} scene "
          f"({cfg.scene_size}), terms {cfg.terms}, {cfg.epochs} epochs -> {out}")
    _render_first(cfg, progress=not a.no_progress)
    run = fit(cfg, out_dir=out / "run", resume=a.resume, progress=not a.no_progress)
    if int(os.environ.get("RANK", "0")) != 0:  # under torchrun, rank 0 evaluates and writes for all
        return 0
    m = run["metrics"]
    splits = run["splits"]
    test = splits.test
    ev = run["evaluation"] or E.evaluate(run["model"], test, nan="inf")  # None: a finished run was resumed
    train_ds = splits.train
    rows = {f"synthetic {cfg.scene}": {"G+C+R+M (ours)": (m["median_pos"], m["median_rot"]),
                                       "mean-pose baseline": E.mean_pose_baseline(train_ds, test)}}
    table = E.to_markdown(E.results_table(rows, average=False))
    print()
    print(table)
    print(f"\n{_splits_line(m)}")
    print(f"mean errors {m['mean_pos']:.3f} m, {m['mean_rot']:.2f}°; within 0.25 m/2°: "
          f"{100 * m['within'].get('0.25m/2deg', 0):.1f}%, within 0.5 m/5°: {100 * m['within'].get('0.5m/5deg', 0):.1f}%")
    figs = {
        "trajectory.png": plots.trajectory_topdown(ev["pred"]),
        "error_cdf.png": plots.error_cdf({"G+C+R+M": ev}),
        "training_curves.png": plots.training_curves(run["history"]),
    }
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib.pyplot as plt

    for name, fig in figs.items():
        fig.savefig(out / name, dpi=100, bbox_inches="tight")
        plt.close(fig)
    (out / "table.md").write_text(table + "\n")
    print(f"figures: {', '.join(str(out / n) for n in figs)}")
    print(f"done in {time.perf_counter() - t0:.0f} s (training {m['train_seconds']:.0f} s)")
    return 0


# ----------------------------------------------------------------------------------------------------------
# generate / train / evaluate
# ----------------------------------------------------------------------------------------------------------


def cmd_generate(a) -> int:
    """``generate``: render the synthetic scene(s) into the data root if missing; print each folder."""
    from .data import SyntheticScene

    kinds = ["indoor", "outdoor"] if a.scene == "all" else [a.scene]
    for kind in kinds:
        t = time.perf_counter()
        path = SyntheticScene(kind=kind, size=a.size, seed=a.seed).ensure(a.root, progress=True)
        print(f"{kind} ({a.size}): {path}  [{time.perf_counter() - t:.1f} s]")
    return 0


def config_from_args(a) -> Config:
    """The Config that ``python -m rgsiam train ...`` would train: ``a`` is ``build_parser().parse_args(argv)``
    of a ``train`` (or ``demo``) command line. Raises ValueError for a missing --scene with real data (a
    missing --root is refused by ``rgsiam.build.check_root``, as for every other way of starting a run)."""
    over = {}
    for key in ("data", "root", "scene", "terms", "metric", "pairs", "epochs", "device", "amp", "seed",
                "lr", "batch_size", "max_steps", "num_workers", "scene_size", "weights_path", "eval_every",
                "val_sequences", "schedule", "freeze_blocks", "stem_crops", "pool", "jitter"):
        v = getattr(a, key, None)
        if v is not None:
            over[key] = v
    if getattr(a, "pretrained", None) is not None:
        over["pretrained"] = a.pretrained
    sets = _settings(getattr(a, "set", None) or [])
    both = sorted(set(sets) & set(over))
    if both:
        raise ValueError(f"--set {', '.join(both)}: given by its own flag as well; give it once")
    over.update(sets)
    if over.get("pretrained") is False and over.get("weights_path") is not None:  # it loaded the file regardless
        raise ValueError("--no-pretrained (pretrained=false) asks for random weights and --weights (weights_path) "
                         "for that file's: give one of them")
    cfg_terms = over.get("terms") or Config.preset(a.preset).terms
    if "metric" in over and "M" not in parse_terms(cfg_terms):  # it would be recorded, and act on nothing
        raise ValueError(f"--metric {over['metric']} chooses the M term's loss, and --terms {cfg_terms} has no M: "
                         "add it (e.g. --terms G+M) or leave --metric out")
    data = over.get("data", PRESETS[a.preset]["data"])
    if data != "synthetic" and "scene" not in over:  # even where the preset names one: say which scene you mean
        raise ValueError(f"--scene is required with --data {data}: name the scene to train on (e.g. chess, "
                         "KingsCollege)")
    if data == "synthetic" and PRESETS[a.preset]["data"] != "synthetic":  # the paper preset's chess does not apply
        over.setdefault("scene", "indoor")
        over.setdefault("scene_size", "cpu")
    return Config.preset(a.preset, **over)


def _splits_line(m: dict) -> str:
    """``final model, median position / orientation error: train ..., val ..., test ...`` from fit's metrics."""
    parts = [f"{name} {s['median_pos']:.3f} m, {s['median_rot']:.2f}°" for name, s in
             (("train", m.get("train")), ("val", m.get("val")), ("test", m)) if s is not None]
    return "final model, median errors: " + "; ".join(parts)


def _default_out(cfg: Config) -> Path:
    """``runs/<data>-<scene>-<preset>-<terms>-<metric>-<pairs>-seed<N>``: a run folder per setting and seed."""
    return Path("runs") / (f"{cfg.data}-{cfg.scene}-{cfg.preset}-{cfg.terms.replace('+', '')}-{cfg.metric}-"
                           f"{cfg.pairs}-seed{cfg.seed}")


def cmd_train(a) -> int:
    """``train``: one run of :func:`config_from_args`'s Config into ``--out`` (refused if it holds a run, unless
    ``--resume``); print the final model's medians and what the folder holds."""
    from .build import check_root
    from .train import fit, resolve_device

    cfg = config_from_args(a)
    check_root(cfg)
    resolve_device(cfg.device)  # a missing GPU is refused before minutes of rendering, not after
    out = Path(a.out) if a.out else _default_out(cfg)
    _check_run_folder(out, cfg, a.resume)
    held = [n for n in ("last.pt", "best.pt", "metrics.json") if (out / n).exists()]
    if held and not a.resume:  # a fresh start would replace them (fit clears best.pt and metrics.json)
        raise ValueError(f"{out} already holds a run ({', '.join(held)}): pass --resume to continue it or --out "
                         "for a new folder")
    if a.resume and not (out / "last.pt").exists():  # a requeued job's first start: say so, then start
        print(f"rgsiam train: --resume: {out} holds no last.pt yet, starting a new run there", file=sys.stderr)
    _render_first(cfg, progress=not a.no_progress)
    run = fit(cfg, out_dir=out, resume=a.resume, progress=not a.no_progress)
    if int(os.environ.get("RANK", "0")) != 0:  # under torchrun, rank 0 reports for all
        return 0
    m = run["metrics"]
    setting = f"{cfg.metric}, {cfg.pairs}" if "M" in cfg.terms.split("+") else cfg.pairs  # the metric is M's
    print(f"{cfg.data}/{cfg.scene} {cfg.terms} ({setting}): median {m['median_pos']:.3f} m, "
          f"{m['median_rot']:.2f}° on {m['n']} test images after {m['steps']} steps ({m['train_seconds']:.0f} s)")
    print(_splits_line(m) + (f" (validation sequences {m['val_sequences']})" if m["val"] is not None
                             else " (no validation split)"))
    print(f"run folder: {out} (last.pt: the final model; best.pt: the validation-selected one)"
          if m["val"] is not None and (out / "best.pt").is_file() else f"run folder: {out} (last.pt: the final model)")
    return 0


def _checkpoint_path(a) -> Path:
    """The checkpoint ``evaluate`` reads: a file as given, or a run folder's last.pt (its best.pt with --best)."""
    path = Path(a.checkpoint)
    if path.is_dir():
        if a.best and not (path / "best.pt").is_file() and (path / "last.pt").is_file():
            raise FileNotFoundError(f"{path} has no best.pt: the run had no validation split (or has not validated "
                                    "yet), so nothing was selected; evaluate its final model without --best")
        return path / ("best.pt" if a.best else "last.pt")
    if a.best:
        raise ValueError(f"--best takes a run folder (it picks its best.pt), got the file {path}")
    return path


def _describe(path: Path, cfg: Config, state: dict) -> str:
    """Which model a checkpoint holds: validation-selected (best.pt; also the final one when the run ended at
    that step), final, or an unfinished run's latest."""
    where = f"step {state.get('step')}, epoch {state.get('epoch')}"
    if state.get("selected_on") == "val" or path.name == "best.pt":
        final = _final_step(path.parent)
        also = ("" if final is None else ", which is also the final one" if final == state.get("step")
                else ", not the final one")
        return (f"{path}: the validation-selected model (lowest validation median position error, "
                f"{state.get('best', float('nan')):.3f} m, at {where}){also}")
    return (f"{path}: the final model ({where})" if _finished(cfg, state)
            else f"{path}: an unfinished run's latest state ({where})")


def _final_step(run_dir: Path) -> int | None:
    """The last step of the finished run in ``run_dir``, from the ``metrics.json`` that ``fit`` writes at its end
    (None when the run has not finished or the file is unreadable: then nothing is claimed)."""
    try:
        return int(json.loads((run_dir / "metrics.json").read_text())["steps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _finished(cfg: Config, state: dict) -> bool:
    """Whether a checkpoint's state is the end of its run (all epochs, or ``max_steps``)."""
    return state.get("epoch", 0) >= cfg.epochs or (cfg.max_steps is not None and state.get("step", 0) >= cfg.max_steps)


def _lookalike_line(E, ev: dict, splits, cfg: Config) -> tuple[str, dict]:
    """The look-alike row of ``evaluate --split test`` (issue 12's second median) and its JSON entry."""
    from .evidence import lookalike_kind

    kind = lookalike_kind(cfg)
    look = E.lookalike_evaluation(ev["pred"], splits.train_eval, splits.test, kind=kind, nan="inf")
    max_pos, max_rot = E.LOOKALIKE_THRESHOLDS[kind]
    head = (f"look-alike test frames (nearest training image by GIST taken > {max_pos:g} m or > {max_rot:g}° away): "
            f"{look['n_lookalike']} of {len(splits.test)}")
    entry = {"n_lookalike": look["n_lookalike"], "share": round(look["share"], 4), "max_pos": max_pos,
             "max_rot": max_rot}
    if look["lookalike"] is None:
        return head + ", so no median", entry
    m = look["lookalike"]
    entry.update(median_pos=m["median_pos"], median_rot=m["median_rot"])
    return head + f", median {E.format_pair(m['median_pos'], m['median_rot'])}", entry


def cmd_evaluate(a) -> int:
    """``evaluate``: a checkpoint (a run's final model, or with ``--best`` its validation-selected one) on one
    split; print which model it is, the table and the summary (also to ``--json``)."""
    from . import evaluate as E
    from .build import build_splits
    from .train import load_checkpoint, resolve_device

    device = resolve_device(a.device or "auto")
    path = _checkpoint_path(a)
    if a.json:
        check_output_file(a.json, "--json", ".json")  # before the evaluation, not after it
    model, cfg, state = load_checkpoint(path, map_location=device)
    if a.root:
        cfg = cfg.replace(root=a.root)
        if cfg.data == "synthetic":
            from .build import synthetic_scene

            scene = synthetic_scene(cfg)
            if not scene.is_valid(Path(a.root) / scene.name):
                print(f"{scene.name} is not in --root {a.root}: rendering it there, as training did (a mistyped "
                      "--root renders a new copy)", flush=True)
    elif cfg.data != "synthetic" and cfg.root is not None and not Path(cfg.root).is_dir():
        raise FileNotFoundError(f"the data folder the run was trained on, {cfg.root} (stored in {path}), is not "
                                "a folder here: pass --root with where the dataset is now")
    splits = build_splits(cfg)
    data = {"test": splits.test, "val": splits.val, "train": splits.train_eval}[a.split]
    if data is None:
        raise ValueError(f"{path} comes from a run without validation: there is no validation split to evaluate")
    print(f"evaluating on the {a.split} split {_describe(path, cfg, state)}")
    ev = E.evaluate(model, data, device=device, progress=not a.no_progress, nan="inf")
    rows = {f"{cfg.data} {cfg.scene} ({a.split})": {cfg.terms: ev}}
    print(E.to_markdown(E.results_table(rows, average=False)))
    summary = {k: v for k, v in ev.items() if k in ("n", "n_nan", "median_pos", "median_rot", "mean_pos",
                                                     "mean_rot", "within")}
    if a.split == "test" and not a.no_lookalike:
        line, summary["lookalike"] = _lookalike_line(E, ev, splits, cfg)
        print(line)
    summary.update(checkpoint=str(path), split=a.split, selected_on_validation=state.get("selected_on") == "val")
    print(json.dumps(summary, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=1) + "\n")
    return 0


# ----------------------------------------------------------------------------------------------------------
# similarity / bench / ablate
# ----------------------------------------------------------------------------------------------------------


def cmd_similarity(a) -> int:
    """``similarity``: GIST similarity of the synthetic scenes' training pairs, as in tab:dataset_details."""
    from .ablate import similarity_markdown, similarity_rows

    rows = similarity_rows(scenes=a.scenes, size=a.size, root=a.root, seed=a.seed, progress=not a.no_progress)
    print(similarity_markdown(rows))
    return 0


def cmd_pretrain(a) -> int:
    """``pretrain``: :func:`rgsiam.pretrain.run` on the parsed arguments."""
    from .pretrain import run

    run(a, a.argv)
    return 0


def cmd_bench(a) -> int:
    """``bench``: the speed benchmarks of :mod:`rgsiam.bench`."""
    from .bench import main as bench_main

    return bench_main(["--preset", a.preset, "--repeats", str(a.repeats)] + (["--out", a.out] if a.out else [])
                    + (["--device", a.device] if a.device else []) + (["--quick"] if a.quick else [])
                    + (["--no-paper"] if a.no_paper else [])
                    + (["--sweep"] if a.sweep else []) + (["--threads", *map(str, a.threads)] if a.threads else [])
                    + (["--also", *a.also] if a.also is not None else []))


def _settings(items) -> dict:
    """``["alpha=100", "lr=3e-4", "amp=off"]`` -> ``{"alpha": 100, "lr": 0.0003, "amp": "off"}`` (JSON values,
    else strings); keys must be Config fields, each given once (a repeated key would silently keep one value)."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(Config)} - {"preset"}
    out, given = {}, {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--set takes KEY=VALUE, got {item!r}")
        if key in out:
            raise ValueError(f"--set {key} given twice ({given[key]} and {item}); give it once")
        given[key] = item
        if key == "preset":
            raise ValueError("--set preset: choose the preset with --preset (--set would rename it without its values)")
        if key not in fields:
            raise ValueError(f"--set {key}: not a Config field (fields: {', '.join(sorted(fields))})")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


# What the suite sets for each of its runs (rgsiam.suite.job_config): not an override.
_SUITE_FIELDS = ("data", "scene", "terms", "metric", "pairs", "seed")


def cmd_ablate(a) -> int:
    """``ablate``: the ablation suite (:func:`rgsiam.ablate.run_suite`) or, with ``--protocol``, the whole
    protocol (:func:`rgsiam.protocol.run_protocol`), resumable, optionally one shard of several processes."""
    from .ablate import run_suite

    check_output_folder(a.out, "--out")
    if a.runs:
        check_output_folder(a.runs, "--runs")
    a.scenes = list(dict.fromkeys(a.scenes))  # a scene or table given twice would train its runs twice at once
    if a.tables:
        a.tables = list(dict.fromkeys(a.tables))
    over = {}
    if a.max_steps:
        over["max_steps"] = a.max_steps
    if a.epochs:
        over["epochs"] = a.epochs
    if a.device:
        over["device"] = a.device
    sets = _settings(a.set or [])
    taken = sorted(set(sets) & set(_SUITE_FIELDS))
    if taken:
        raise ValueError(f"--set {', '.join(taken)}: the suite sets these for each of its runs; choose them with "
                         "--seeds, --scenes and --tables")
    both = sorted(set(sets) & set(over))
    if both:
        raise ValueError(f"--set {', '.join(both)}: given by its own flag as well; give it once")
    over.update(sets)
    if "device" in over:  # refused here, before the scenes are rendered, as train and demo refuse it
        from .runtime import resolve_device

        resolve_device(over["device"])
    shard = (0, 1)
    if a.shard:
        try:
            i, n = (int(v) for v in a.shard.split("/"))
        except ValueError:
            raise ValueError(f"--shard must look like 0/2 (this process / number of processes), got {a.shard!r}") from None
        if not 0 <= i < n:
            raise ValueError(f"--shard {a.shard}: need 0 <= i < n")
        shard = (i, n)
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    from .suite import FULL, job_config

    def render():  # each scene's first run would render it silently; after the suite's checks, so a refused
        for kind in a.scenes:  # command renders nothing
            _render_first(job_config(a.preset, kind, FULL, 0, a.root, over), progress=not a.no_progress)

    if a.protocol:
        from .protocol import run_protocol

        res = run_protocol(preset=a.preset, scenes=a.scenes, out=a.out, runs_dir=a.runs or "runs/protocol",
                           root=a.root, progress=not a.no_progress, shard=shard, overrides=over, replace=a.replace,
                           prepare=render)
    else:
        from .report import suite_command

        command = None if a.only else suite_command(a.preset, a.seeds, a.scenes, a.tables, over, shard[1], out=a.out)
        res = run_suite(preset=a.preset, seeds=a.seeds, scenes=a.scenes, tables=a.tables, out=a.out,
                        runs_dir=a.runs or "runs/ablation", root=a.root, progress=not a.no_progress, overrides=over,
                        shard=shard, only=a.only, replace=a.replace, command=command, prepare=render)
    print(f"{Path(a.out) / 'ablation.md'} written: {len(res.get('runs', {}))} runs recorded in "
          f"{Path(a.out) / 'ablation.json'}", flush=True)
    return 0


def _how_to_continue(command: str) -> str:
    """What continues an interrupted ``command``: train and demo take --resume, ablate resumes by itself."""
    if command in ("train", "demo"):
        return "the same command with --resume continues the run"
    if command == "ablate":
        return "the same command continues: finished runs are kept, the interrupted one resumes"
    return "nothing was saved"


COMMANDS = {"demo": cmd_demo, "generate": cmd_generate, "train": cmd_train, "evaluate": cmd_evaluate,
            "pretrain": cmd_pretrain, "similarity": cmd_similarity, "bench": cmd_bench, "ablate": cmd_ablate}


_PATH_OPTIONS = ("out", "runs", "root", "weights_path", "checkpoint")  # the options that name files or folders


def main(argv=None) -> int:
    """Run ``python -m rgsiam`` with ``argv``; returns the exit status (2: an expected error, one line)."""
    a = parse(argv)
    a.argv = sys.argv[1:] if argv is None else list(argv)  # the command line, for pretrain's recipe
    for name in _PATH_OPTIONS:  # "--out=~/x" and a quoted "~/x" reach us unexpanded by the shell
        if isinstance(getattr(a, name, None), str):
            setattr(a, name, os.path.expanduser(getattr(a, name)))
    from .data import synthetic

    before, synthetic.RENDER_PROCESSES = synthetic.RENDER_PROCESSES, "auto"  # scenes use every core here
    try:
        return int(COMMANDS[a.command](a) or 0)
    except KeyboardInterrupt:
        print(f"\nrgsiam {a.command}: interrupted ({_how_to_continue(a.command)})", file=sys.stderr)
        return 130
    except _EXPECTED as err:
        if os.environ.get("RGSIAM_DEBUG"):  # RGSIAM_DEBUG=1 shows the full traceback
            raise
        return _fail(a.command, err)
    finally:
        synthetic.RENDER_PROCESSES = before
