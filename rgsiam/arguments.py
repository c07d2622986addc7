"""The argument parser of ``python -m rgsiam``: one subparser per command (``rgsiam.cli`` runs them)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .config import METRICS, PRESETS, SCHEDULES

_REPO = Path(__file__).resolve().parents[1]

__all__ = ["build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block): ``rgsiam train: error: ... (see --help)``."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _int_at_least(lowest: int, what: str):
    """An argparse ``type``: the integer of the text, refused in one line below ``lowest``."""
    def parse(v: str) -> int:
        try:
            n = int(v)
        except ValueError:
            n = None
        if n is None or n < lowest:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v!r}")
        return n

    return parse


_positive = _int_at_least(1, "a positive integer")
_nonnegative = _int_at_least(0, "a whole number >= 0")


def _add(sub, name: str, help_: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help_, description=help_)


def _add_demo(sub) -> None:
    d = _add(sub, "demo", "render the synthetic indoor scene if missing, train the full model (cpu: 50 epochs "
                          "from the pretrained backbone, minutes), evaluate, print the error table and write figures")
    d.add_argument("--preset", choices=["cpu", "tiny"], default="cpu", help="cpu (default, minutes) or tiny (seconds)")
    d.add_argument("--quick", action="store_true", help="a shorter cpu demo (8 sequences, 30 epochs, lr 4e-3: under "
                   "a quarter of the training steps, at about 0.50 m instead of 0.30 m on test; rgsiam.demo.DEMO_QUICK), into "
                   "runs/demo-quick")
    d.add_argument("--epochs", type=_positive, help="override the demo's number of epochs")
    d.add_argument("--out", help="folder for the run (in its run/), table.md and figures (default runs/demo; "
                   "runs/demo-tiny and runs/demo-quick for the shorter variants, which never replace the full demo)")
    d.add_argument("--root", help="where synthetic scenes live (default: rgsiam.data.default_root())")
    d.add_argument("--device", default="auto", help="auto (default: CUDA, MPS, CPU), cpu, cuda, cuda:1, mps")
    d.add_argument("--resume", action="store_true", help="continue an interrupted demo run")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_generate(sub) -> None:
    g = _add(sub, "generate", "render a synthetic scene (7-Scenes layout indoor, Cambridge layout outdoor)")
    g.add_argument("--scene", choices=["indoor", "outdoor", "all"], default="all", help="which scene (default all)")
    g.add_argument("--size", choices=["tiny", "cpu"], default="cpu", help="scene size (default cpu: minutes to "
                   "render; tiny: seconds)")
    g.add_argument("--seed", type=int, default=0, help="the scene's seed (default 0, the scenes the presets use)")
    g.add_argument("--root", help="output folder (default: rgsiam.data.default_root())")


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
    t.add_argument("--epochs", type=_positive, help="passes over the training pairs (default: the preset's)")
    t.add_argument("--max-steps", dest="max_steps", type=_positive, help="stop after this many optimiser steps")
    t.add_argument("--eval-every", dest="eval_every", type=_nonnegative,
                   help="epochs between validation evaluations (0: at the end only)")
    t.add_argument("--val-sequences", dest="val_sequences", type=int, nargs="*", metavar="SEQ",
                   help="training sequences held out for validation (default: the dataset's, e.g. 5 for the cpu "
                        "scene; none given: no validation)")
    t.add_argument("--schedule", choices=list(SCHEDULES), help="learning rate: constant, or cosine decay to 0")
    t.add_argument("--freeze-blocks", dest="freeze_blocks", type=int, help="freeze the compact backbone's first "
                   "k of 4 blocks (weights and BatchNorm statistics)")
    t.add_argument("--stem-crops", dest="stem_crops", type=int, help="with --freeze-blocks: cache the frozen "
                   "blocks' output for this many fixed random crops per training image (0: no cache)")
    t.add_argument("--pool", type=_positive, help="the compact backbone's pooling grid side (1: global average "
                   "pooling, the paper's; 2: a 2x2 grid of cell means)")
    t.add_argument("--jitter", type=float, help="photometric jitter of the training crops (brightness, contrast, "
                   "saturation factors in [1-j, 1+j]; 0: none)")
    t.add_argument("--lr", type=float, help="Adam's learning rate (default: the preset's)")
    t.add_argument("--batch-size", dest="batch_size", type=_positive, help="pairs per step (per process)")
    t.add_argument("--seed", type=_nonnegative, help="the run's seed: initialisation, pairs, crops, epoch order (default 0)")
    t.add_argument("--num-workers", dest="num_workers", type=_nonnegative,
                   help="data loader processes (default: the preset's; 0 loads in this process)")
    t.add_argument("--weights", dest="weights_path", help="a local backbone state dict to start from: ImageNet "
                   "weights for a ResNet (torchvision), or a `pretrain` output for the compact CNN")
    t.add_argument("--pretrained", dest="pretrained", action=argparse.BooleanOptionalAction, default=None,
                   help="start from pretrained weights: ImageNet for a ResNet, the shipped family-pretrained "
                        "weights for the compact CNN (on in every preset)")
    t.add_argument("--amp", choices=["auto", "bf16", "off"], help="bf16 autocast (auto: where it pays)")
    t.add_argument("--device", help="auto (CUDA, MPS, CPU), cpu, cuda, cuda:1, mps")
    t.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE", help="any other Config field, e.g. "
                   "alpha=100 image_size=72 weight_decay=0 (JSON values; --set may be given more than once)")
    t.add_argument("--out", help="run folder (default runs/<data>-<scene>-<preset>-<terms>-<metric>-<pairs>-seed<N>)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_evaluate(sub) -> None:
    e = _add(sub, "evaluate", "evaluate a run's final model (its last.pt) on its test split (median errors, "
                              "thresholds)")
    e.add_argument("--checkpoint", required=True, help="a run folder (its last.pt, the final model) or a checkpoint "
                   "file written by train")
    e.add_argument("--best", action="store_true", help="with a run folder: evaluate its best.pt, the model selected "
                   "on the validation split, instead of the final one")
    e.add_argument("--split", choices=["test", "val", "train"], default="test",
                   help="test (default), the validation part, or the training part (both with the test transform)")
    e.add_argument("--root", help="dataset folder, if it moved since training")
    e.add_argument("--device", help="auto, cpu, cuda, mps")
    e.add_argument("--json", help="also write the summary to this file")
    e.add_argument("--no-lookalike", action="store_true", help="on the test split, skip the median over the "
                   "look-alike frames (GIST of every training and test image: seconds to a minute)")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_pretrain(sub) -> None:
    from .pretrain import build_parser as pretrain_parser

    p = _add(sub, "pretrain", "pretrain the compact backbone on the family of rendered scenes (rgsiam.pretrain) "
                              "and write its weights with their recipe and checksum")
    pretrain_parser(p)


def _add_similarity(sub) -> None:
    s = _add(sub, "similarity", "paired-image similarity: average GIST distance of Next and Random pairs per scene "
                                "(tab:dataset_details)")
    s.add_argument("--scenes", nargs="+", choices=["indoor", "outdoor"], default=["indoor", "outdoor"],
                   help="default both")
    s.add_argument("--size", choices=["tiny", "cpu"], default="cpu", help="scene size (default cpu, rendered if "
                   "missing: minutes; tiny: seconds)")
    s.add_argument("--seed", type=_nonnegative, default=0, help="seed of the Random pairs (default 0; the scenes "
                   "are the standard ones)")
    s.add_argument("--root", help="where the scenes are (default: rgsiam.data.default_root())")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_bench(sub) -> None:
    add_bench_arguments(_add(sub, "bench", "Siamese training step vs plain backbone step, loader throughput, inference "
                                           "latency -> results/bench.md"))


def add_bench_arguments(b: argparse.ArgumentParser) -> None:
    """The options of ``bench``, on ``b``: the ``rgsiam`` subcommand's parser and :mod:`rgsiam.bench`'s own."""
    b.add_argument("--preset", choices=list(PRESETS), default="cpu", help="the preset whose step is timed "
                   "(default cpu)")
    b.add_argument("--out", help="report file (default: the repository's results/bench.md, wherever the command "
                   "runs; with --quick its runs/bench-quick.md, so that a smoke test never replaces the measurement)")
    b.add_argument("--repeats", type=_positive, default=10, help="timed repeats of each training step (default 10; "
                   "the loader and latency rows have their own counts)")
    b.add_argument("--device", help="auto, cpu, cuda, mps")
    b.add_argument("--quick", action="store_true", help="a smoke test, not a measurement: 2 repeats (--repeats is "
                   "ignored), no paper model, no --also default and, unless --threads, the current thread count only")
    b.add_argument("--no-paper", action="store_true", help="skip the paper's model (resnet50 at 224 px, about a "
                   "minute on a CPU), on which the 1.10 step-ratio bound is checked")
    b.add_argument("--sweep", action="store_true", help="also time variants of the cpu preset (narrower heads, "
                   "larger images, resnet18): what sets the step ratio")
    b.add_argument("--threads", type=_positive, nargs="+", help="torch thread counts for the compact presets' step "
                   "comparison (default: the current count and 1)")
    b.add_argument("--also", nargs="*", choices=list(PRESETS), help="more presets for the step comparison "
                   "(default: the other of cpu/tiny; none with --quick)")


def bench_out(a: argparse.Namespace) -> str:
    """``bench``'s report file: ``--out``, else the repository's results/bench.md (runs/bench-quick.md for a
    ``--quick`` smoke test)."""
    if a.out:
        return a.out
    return str(_REPO / "runs" / "bench-quick.md") if a.quick else str(_REPO / "results" / "bench.md")


def _add_ablate(sub) -> None:
    from .ablate import TABLES

    ab = _add(sub, "ablate", "the paper's ablations on the synthetic indoor and outdoor scenes -> <out>/ablation.{json,md} "
              "(--protocol with the default --out, run from the repository's root: the committed results/)")
    ab.add_argument("--preset", choices=["cpu", "tiny"], default="cpu",
                    help="cpu (default; results/protocol.md's suite) or tiny (a smoke test)")
    ab.add_argument("--seeds", type=_positive, default=3, help="seeds per configuration (default 3: seeds 0..N-1)")
    ab.add_argument("--scenes", nargs="+", choices=["indoor", "outdoor"], default=["indoor", "outdoor"],
                    help="which synthetic scenes (default both)")
    ab.add_argument("--tables", nargs="+", choices=list(TABLES), default=list(TABLES),
                    help="which tables to run (default all)")
    ab.add_argument("--out", default="results", help="folder for ablation.json, ablation.md and figures (default "
                    "results/ under the current folder: in the repository's root the protocol's, where a plain "
                    "suite is refused unless --replace)")
    ab.add_argument("--runs", help="folder for the per-run checkpoints (resumable; default runs/ablation, "
                    "runs/protocol with --protocol)")
    ab.add_argument("--root", help="where synthetic scenes live (default: rgsiam.data.default_root())")
    ab.add_argument("--epochs", type=_positive, help="override every run's epochs (default: the preset's)")
    ab.add_argument("--max-steps", dest="max_steps", type=_positive, help="stop every run after this many optimiser "
                    "steps (default: no cap)")
    ab.add_argument("--device", help="auto (default: CUDA, MPS, CPU), cpu, cuda, cuda:1, mps")
    ab.add_argument("--shard", help="i/n: run only jobs i, i+n, ... (start n processes, i = 0..n-1, to use n "
                    "cores; they share ablation.json)")
    ab.add_argument("--only", nargs="+", help="run ids (indoor/G-next/seed1) or run keys (G|-|next) to run")
    ab.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE", help="Config overrides for every "
                    "run of the suite (e.g. --set alpha=100 lr=3e-4), to study one setting; use a separate --out "
                    "and --runs")
    ab.add_argument("--threads", type=_positive, help="torch threads for this process (default: torch's; 1 per "
                    "shard is fastest)")
    ab.add_argument("--replace", action="store_true",
                    help="retrain the runs that --out records with other settings and replace their records, and "
                    "let a plain suite write into the protocol's folder or the protocol into a plain suite's "
                    "(without it both are refused: a results folder keeps the runs it reports); a folder of "
                    "another preset is refused even so")
    ab.add_argument("--protocol", action="store_true",
                    help="run results/protocol.md: choose lr, initialisation and alpha on validation (stages A, B; "
                    "selection.json), then the tables with 5 / 3 seeds (stage C; --seeds, --tables and --only are "
                    "ignored; default --runs runs/protocol)")
    ab.add_argument("--no-progress", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    """The ``rgsiam`` parser: one subparser per command, each with ``func`` set to its ``cmd_*`` function."""
    p = _Parser(prog="rgsiam", description="Relative Geometry-Aware Siamese network for 6DOF camera "
                "relocalization: generate synthetic scenes, train, evaluate, benchmark, run the ablations.")
    sub = p.add_subparsers(dest="command", metavar="{demo,generate,train,evaluate,pretrain,similarity,bench,ablate}",
                           parser_class=_Parser)
    sub.required = True
    for add in (_add_demo, _add_generate, _add_train, _add_evaluate, _add_pretrain, _add_similarity, _add_bench,
                _add_ablate):
        add(sub)
    p.commands = sub.choices  # name -> subparser, so that an unknown option is reported by its command
    return p


def parse(argv=None) -> argparse.Namespace:
    """:func:`build_parser`'s arguments; an unknown option is refused by its command's parser, in one line
    ``rgsiam train: error: unrecognized arguments: --bogus``."""
    p = build_parser()
    a, extra = p.parse_known_args(argv)
    if extra:
        p.commands[a.command].error(f"unrecognized arguments: {' '.join(extra)}")
    return a
