"""Command line: ``python -m rgsiam {demo, generate, train, evaluate, similarity, bench, ablate} ...``.

Every subcommand has ``--help``. Expected failures (bad arguments, missing data, a mismatching checkpoint, a
diverged run) print one line ``rgsiam <command>: error: ...`` and exit with status 2 (``RGSIAM_DEBUG=1`` shows
the traceback instead); any other error is a bug and shows its full traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from .config import METRICS, PRESETS, Config
from .train import NonFiniteLossError

__all__ = ["main", "build_parser", "config_from_args", "demo_config"]

# Failures that are the user's to fix (bad arguments or config values, a missing dataset or checkpoint, a
# checkpoint from another run, a diverged run): one line. Anything else is a bug and keeps its traceback.
_EXPECTED = (FileNotFoundError, NotADirectoryError, ValueError, NonFiniteLossError)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block): ``rgsiam train: error: ... (see --help)``."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(cmd: str, err: BaseException) -> int:
    msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    print(f"rgsiam {cmd}: error: {msg}", file=sys.stderr)
    return 2


# ----------------------------------------------------------------------------------------------------------
# demo
# ----------------------------------------------------------------------------------------------------------


# The demo renders the indoor "cpu" scene at 96x72 instead of 160x120: the network sees 64 px crops of a
# 72 px image anyway, and a fresh clone then renders the scene in about a third of the time.
DEMO_SCENE = {"width": 96, "height": 72}


def demo_config(preset: str = "cpu", **overrides) -> Config:
    """The demo's run: the full model (G+C+R+M, MDLoss, next pairs) on the synthetic indoor scene, briefly."""
    base = {"cpu": dict(epochs=6, eval_every=2, scene_params=DEMO_SCENE),
            "tiny": dict(epochs=4, eval_every=2)}.get(preset, {})
    base.update(overrides)
    return Config.preset(preset, **base)


def cmd_demo(a) -> int:
    from . import evaluate as E
    from . import plots
    from .train import fit

    t0 = time.perf_counter()
    cfg = demo_config(a.preset, device=a.device, **({"epochs": a.epochs} if a.epochs else {}),
                      **({"root": a.root} if a.root else {}))
    out = Path(a.out)
    print(f"rgsiam demo: training {cfg.backbone} at {cfg.image_size}px on the synthetic {cfg.scene} scene "
          f"({cfg.scene_size}), terms {cfg.terms}, {cfg.epochs} epochs -> {out}")
    run = fit(cfg, out_dir=out / "run", resume=a.resume, progress=not a.no_progress)
    m = run["metrics"]
    from .train import build_datasets

    train_ds, test = build_datasets(cfg)
    ev = run["evaluation"] or E.evaluate(run["model"], test)  # None only when a finished run was resumed
    rows = {f"synthetic {cfg.scene}": {"G+C+R+M (ours)": (m["median_pos"], m["median_rot"]),
                                       "mean-pose baseline": E.mean_pose_baseline(train_ds, test)}}
    table = E.to_markdown(E.results_table(rows, average=False))
    print()
    print(table)
    print(f"\nmean errors {m['mean_pos']:.3f} m, {m['mean_rot']:.2f}°; within 0.25 m/2°: "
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
    from .data import SyntheticScene

    kinds = ["indoor", "outdoor"] if a.scene == "all" else [a.scene]
    for kind in kinds:
        t = time.perf_counter()
        path = SyntheticScene(kind=kind, size=a.size, seed=a.seed).ensure(a.root)
        print(f"{kind} ({a.size}): {path}  [{time.perf_counter() - t:.1f} s]")
    return 0


def config_from_args(a) -> Config:
    """The Config that ``python -m rgsiam train ...`` would train: ``a`` is ``build_parser().parse_args(argv)``
    of a ``train`` (or ``demo``) command line. Raises ValueError for a missing --scene with real data (a
    missing --root is refused by ``rgsiam.build.check_root``, as for every other way of starting a run)."""
    over = {}
    for key in ("data", "root", "scene", "terms", "metric", "pairs", "epochs", "device", "amp", "seed",
                "lr", "batch_size", "max_steps", "num_workers", "scene_size", "weights_path", "eval_every"):
        v = getattr(a, key, None)
        if v is not None:
            over[key] = v
    if getattr(a, "pretrained", None) is not None:
        over["pretrained"] = a.pretrained
    data = over.get("data", PRESETS[a.preset]["data"])
    if data != "synthetic" and "scene" not in over:
        raise ValueError(f"--scene is required with --data {data} (e.g. chess, KingsCollege)")
    if a.preset == "paper" and data == "synthetic" and "scene_size" not in over:
        over["scene_size"] = "cpu"
    return Config.preset(a.preset, **over)


def _default_out(cfg: Config) -> Path:
    return Path("runs") / f"{cfg.data}-{cfg.scene}-{cfg.preset}-{cfg.terms.replace('+', '')}-{cfg.metric}-{cfg.pairs}"


def cmd_train(a) -> int:
    from .build import check_root
    from .train import fit

    cfg = config_from_args(a)
    check_root(cfg)
    out = Path(a.out) if a.out else _default_out(cfg)
    if (out / "last.pt").exists() and not a.resume:
        raise ValueError(f"{out} already holds a run: pass --resume to continue it or --out for a new folder")
    run = fit(cfg, out_dir=out, resume=a.resume, progress=not a.no_progress)
    m = run["metrics"]
    print(f"{cfg.data}/{cfg.scene} {cfg.terms} ({cfg.metric}, {cfg.pairs}): median {m['median_pos']:.3f} m, "
          f"{m['median_rot']:.2f}° on {m['n']} test images after {m['steps']} steps ({m['train_seconds']:.0f} s)")
    print(f"run folder: {out}")
    return 0


def cmd_evaluate(a) -> int:
    from . import evaluate as E
    from .train import build_datasets, load_checkpoint, resolve_device

    device = resolve_device(a.device or "auto")
    model, cfg, _ = load_checkpoint(a.checkpoint, map_location=device)
    if a.root:
        cfg = cfg.replace(root=a.root)
    _, test = build_datasets(cfg)
    ev = E.evaluate(model, test, device=device, progress=not a.no_progress, nan="inf")
    rows = {f"{cfg.data} {cfg.scene}": {cfg.terms: ev}}
    print(E.to_markdown(E.results_table(rows, average=False)))
    summary = {k: v for k, v in ev.items() if k in ("n", "n_nan", "median_pos", "median_rot", "mean_pos",
                                                     "mean_rot", "within")}
    print(json.dumps(summary, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=1) + "\n")
    return 0


# ----------------------------------------------------------------------------------------------------------
# similarity / bench / ablate
# ----------------------------------------------------------------------------------------------------------


def cmd_similarity(a) -> int:
    from .ablate import similarity_markdown, similarity_rows

    rows = similarity_rows(scenes=a.scenes, size=a.size, root=a.root, seed=a.seed, progress=not a.no_progress)
    print(similarity_markdown(rows))
    return 0


def cmd_bench(a) -> int:
    from .bench import main as bench_main

    return bench_main(["--preset", a.preset, "--out", a.out, "--repeats", str(a.repeats)]
                    + (["--device", a.device] if a.device else []) + (["--quick"] if a.quick else [])
                    + (["--no-paper"] if a.no_paper else [])
                    + (["--sweep"] if a.sweep else []) + (["--threads", *map(str, a.threads)] if a.threads else []))


def _settings(items) -> dict:
    """``["alpha=100", "lr=3e-4", "amp=off"]`` -> ``{"alpha": 100, "lr": 0.0003, "amp": "off"}`` (JSON values,
    else strings); keys must be Config fields."""
    import dataclasses

    fields = {f.name for f in dataclasses.fields(Config)}
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--set takes KEY=VALUE, got {item!r}")
        if key not in fields:
            raise ValueError(f"--set {key}: not a Config field (fields: {', '.join(sorted(fields))})")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def cmd_ablate(a) -> int:
    from .ablate import run_suite

    over = {}
    if a.max_steps:
        over["max_steps"] = a.max_steps
    if a.epochs:
        over["epochs"] = a.epochs
    if a.device:
        over["device"] = a.device
    over.update(_settings(a.set or []))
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
    run_suite(preset=a.preset, seeds=a.seeds, scenes=a.scenes, tables=a.tables, out=a.out, runs_dir=a.runs,
              root=a.root, progress=not a.no_progress, overrides=over, shard=shard, only=a.only)
    return 0


# ----------------------------------------------------------------------------------------------------------
# parser
# ----------------------------------------------------------------------------------------------------------


def _positive(v: str) -> int:
    try:
        n = int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v!r}")
    return n


def _add(sub, name: str, help_: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help_, description=help_)


def _add_demo(sub) -> None:
    d = _add(sub, "demo", "generate the synthetic indoor scene if missing, train the full model briefly, evaluate, "
                          "print the error table and write figures")
    d.add_argument("--preset", choices=["cpu", "tiny"], default="cpu", help="cpu (default, minutes) or tiny (seconds)")
    d.add_argument("--epochs", type=_positive, help="override the demo's number of epochs")
    d.add_argument("--out", default="runs/demo", help="folder for the run, table.md and figures (default runs/demo)")
    d.add_argument("--root", help="where synthetic scenes live (default: rgsiam.data.default_root())")
    d.add_argument("--device", default="auto", help="auto (CUDA, MPS, CPU), cpu, cuda, cuda:1, mps")
    d.add_argument("--resume", action="store_true", help="continue an interrupted demo run")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_demo)


def _add_generate(sub) -> None:
    g = _add(sub, "generate", "render a synthetic scene (7-Scenes layout indoor, Cambridge layout outdoor)")
    g.add_argument("--scene", choices=["indoor", "outdoor", "all"], default="all")
    g.add_argument("--size", choices=["tiny", "cpu"], default="cpu")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--root", help="output folder (default: rgsiam.data.default_root())")
    g.set_defaults(func=cmd_generate)


def _add_train(sub) -> None:
    t = _add(sub, "train", "train a SiameseNet with RGSiamLoss (any of the paper's ablation settings)")
    t.add_argument("--data", choices=["synthetic", "7scenes", "cambridge"], help="dataset (default: the preset's)")
    t.add_argument("--root", help="dataset folder (7scenes: holds chess/, fire/, ...; cambridge: KingsCollege/, ...)")
    t.add_argument("--scene", help="synthetic: indoor|outdoor; 7scenes: chess, fire, ...; cambridge: KingsCollege, ...")
    t.add_argument("--scene-size", dest="scene_size", choices=["tiny", "cpu"], help="synthetic scene size")
    t.add_argument("--preset", choices=list(PRESETS), default="cpu", help="paper, cpu (default) or tiny")
    t.add_argument("--terms", help="loss terms, e.g. G, G+C, G+C+R, G+M, G+R, G+C+R+M (default: the preset's)")
    t.add_argument("--metric", choices=list(METRICS), help="the M term: MDLoss, Siamese or triplet")
    t.add_argument("--pairs", choices=["next", "random"], help="reference image selection")
    t.add_argument("--epochs", type=_positive)
    t.add_argument("--max-steps", dest="max_steps", type=_positive, help="stop after this many optimiser steps")
    t.add_argument("--eval-every", dest="eval_every", type=int, help="epochs between test evaluations (0: end only)")
    t.add_argument("--lr", type=float)
    t.add_argument("--batch-size", dest="batch_size", type=_positive, help="pairs per step (per process)")
    t.add_argument("--seed", type=int)
    t.add_argument("--num-workers", dest="num_workers", type=int)
    t.add_argument("--weights", dest="weights_path", help="local ImageNet backbone weights (torchvision state dict)")
    t.add_argument("--pretrained", dest="pretrained", action=argparse.BooleanOptionalAction, default=None,
                   help="ImageNet-initialise the backbone (paper preset: on)")
    t.add_argument("--amp", choices=["auto", "bf16", "off"], help="bf16 autocast (auto: where it pays)")
    t.add_argument("--device", help="auto (CUDA, MPS, CPU), cpu, cuda, cuda:1, mps")
    t.add_argument("--out", help="run folder (default runs/<data>-<scene>-<preset>-<terms>-<metric>-<pairs>)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=cmd_train)


def _add_evaluate(sub) -> None:
    e = _add(sub, "evaluate", "evaluate a checkpoint on its test split (median errors, thresholds)")
    e.add_argument("--checkpoint", required=True, help="a last.pt or best.pt written by train")
    e.add_argument("--root", help="dataset folder, if it moved since training")
    e.add_argument("--device", help="auto, cpu, cuda, mps")
    e.add_argument("--json", help="also write the summary to this file")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=cmd_evaluate)


def _add_similarity(sub) -> None:
    s = _add(sub, "similarity", "paired-image similarity: average GIST distance of Next and Random pairs per scene "
                                "(tab:dataset_details)")
    s.add_argument("--scenes", nargs="+", choices=["indoor", "outdoor"], default=["indoor", "outdoor"])
    s.add_argument("--size", choices=["tiny", "cpu"], default="cpu")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--root")
    s.add_argument("--no-progress", action="store_true")
    s.set_defaults(func=cmd_similarity)


def _add_bench(sub) -> None:
    b = _add(sub, "bench", "Siamese training step vs plain backbone step, loader throughput, inference latency "
                           "-> results/bench.md")
    b.add_argument("--preset", choices=list(PRESETS), default="cpu")
    b.add_argument("--out", default="results/bench.md")
    b.add_argument("--repeats", type=_positive, default=10)
    b.add_argument("--device", help="auto, cpu, cuda, mps")
    b.add_argument("--quick", action="store_true", help="a few repeats, for a smoke test")
    b.add_argument("--no-paper", action="store_true", help="skip the paper's model (resnet50 at 224 px, about a "
                   "minute on a CPU), on which the 1.10 step-ratio bound is checked")
    b.add_argument("--sweep", action="store_true", help="also time variants of the cpu preset (narrower heads, "
                   "larger images, resnet18): what sets the step ratio")
    b.add_argument("--threads", type=_positive, nargs="+", help="torch thread counts for the compact presets' step "
                   "comparison (default: the current count and 1)")
    b.set_defaults(func=cmd_bench)


def _add_ablate(sub) -> None:
    from .ablate import TABLES

    ab = _add(sub, "ablate", "the paper's ablations on the synthetic indoor and outdoor scenes -> results/ablation.{json,md}")
    ab.add_argument("--preset", choices=["cpu", "tiny"], default="cpu")
    ab.add_argument("--seeds", type=_positive, default=3)
    ab.add_argument("--scenes", nargs="+", choices=["indoor", "outdoor"], default=["indoor", "outdoor"])
    ab.add_argument("--tables", nargs="+", choices=list(TABLES), default=list(TABLES),
                    help="which tables to run (default all)")
    ab.add_argument("--out", default="results", help="folder for ablation.json, ablation.md and figures")
    ab.add_argument("--runs", default="runs/ablation", help="folder for the per-run checkpoints (resumable)")
    ab.add_argument("--root")
    ab.add_argument("--epochs", type=_positive)
    ab.add_argument("--max-steps", dest="max_steps", type=_positive)
    ab.add_argument("--device")
    ab.add_argument("--shard", help="i/n: run only jobs i, i+n, ... (start n processes, i = 0..n-1, to use n "
                    "cores; they share ablation.json)")
    ab.add_argument("--only", nargs="+", help="run ids (indoor/G-next/seed1) or run keys (G|-|next) to run")
    ab.add_argument("--set", nargs="+", metavar="KEY=VALUE", help="Config overrides for every run of the suite "
                    "(e.g. --set alpha=100 lr=3e-4), to study one setting; use a separate --out and --runs")
    ab.add_argument("--threads", type=_positive, help="torch threads for this process (1 per shard is fastest)")
    ab.add_argument("--no-progress", action="store_true")
    ab.set_defaults(func=cmd_ablate)


def build_parser() -> argparse.ArgumentParser:
    """The ``rgsiam`` parser: one subparser per command, each with ``func`` set to its ``cmd_*`` function."""
    p = _Parser(prog="rgsiam", description="Relative Geometry-Aware Siamese network for 6DOF camera "
                "relocalization: generate synthetic scenes, train, evaluate, benchmark, run the ablations.")
    sub = p.add_subparsers(dest="command", metavar="{demo,generate,train,evaluate,similarity,bench,ablate}",
                           parser_class=_Parser)
    sub.required = True
    for add in (_add_demo, _add_generate, _add_train, _add_evaluate, _add_similarity, _add_bench, _add_ablate):
        add(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        return int(a.func(a) or 0)
    except KeyboardInterrupt:
        print(f"\nrgsiam {a.command}: interrupted (a train/demo/ablate run continues with --resume)", file=sys.stderr)
        return 130
    except _EXPECTED as err:
        if os.environ.get("RGSIAM_DEBUG"):  # RGSIAM_DEBUG=1 shows the full traceback
            raise
        return _fail(a.command, err)
