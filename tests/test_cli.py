"""Command line (python -m rgsiam ...): help, one-line errors, and tiny end-to-end runs."""

import json
import re
import subprocess
from pathlib import Path
import sys

import pytest
import torch

from rgsiam.cli import main
from rgsiam.config import Config
from rgsiam.model import CompactCNN

COMMANDS = ["demo", "generate", "train", "evaluate", "pretrain", "similarity", "bench", "ablate"]


def test_module_help_lists_every_subcommand():
    r = subprocess.run([sys.executable, "-m", "rgsiam", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for c in COMMANDS:
        assert c in r.stdout


def test_every_option_of_every_subcommand_says_what_it_does():
    """``--help`` explains each flag: none is listed bare, and each default other than "unset" is named."""
    import argparse

    from rgsiam.arguments import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert sorted(sub.choices) == sorted(COMMANDS)
    bare = [f"{name} {act.option_strings[0]}" for name, p in sub.choices.items() for act in p._actions
            if not isinstance(act, argparse._HelpAction) and not act.help]
    assert bare == []
    unnamed = [f"{name} {act.option_strings[0]}={act.default!r}" for name, p in sub.choices.items()
               for act in p._actions if act.default not in (None, False, argparse.SUPPRESS)
               and "default" not in act.help]
    assert unnamed == []


@pytest.mark.parametrize("argv", [["demo"], ["generate"], ["train"], ["evaluate", "--checkpoint", "x.pt"],
                                  ["pretrain"], ["similarity"], ["bench"], ["ablate"]])
def test_every_subcommand_reaches_its_function(argv, monkeypatch):
    """The parser and the dispatch table agree: each command line runs its own cmd_* with its own defaults."""
    from rgsiam import cli

    seen = []
    monkeypatch.setitem(cli.COMMANDS, argv[0], lambda a: seen.append(a) or 0)
    assert main(argv) == 0 and len(seen) == 1 and seen[0].command == argv[0]
    assert set(cli.COMMANDS) == set(COMMANDS)


@pytest.mark.parametrize("argv, message", [
    (["train", "--preset", "huge"], "invalid choice: 'huge'"),
    (["train", "--epochs", "0"], "expected a positive integer"),
    (["train", "--data", "7scenes", "--scene", "chess"], "--root is required"),
    (["train", "--data", "7scenes", "--scene", "chess", "--root", "/no/such/folder"], "is not a folder"),
    (["train", "--preset", "tiny", "--scene", "chess"], "scene must be one of indoor, outdoor"),
    (["train", "--preset", "tiny", "--terms", "G+X"], "terms"),
    (["train", "--preset", "tiny", "--terms", "G+C", "--metric", "triplet"], "--terms G+C has no M: add it"),
    (["train", "--preset", "tiny", "--set", "terms=G", "metric=siamese"], "--terms G has no M"),
    (["evaluate", "--checkpoint", "/no/such.pt"], "no checkpoint at /no/such.pt"),
    (["evaluate", "--checkpoint", "/no/such.pt", "--best"], "--best takes a run folder"),
    (["train", "--preset", "tiny", "--val-sequences", "3", "--max-steps", "1"], "[3] is a test sequence"),
    (["train", "--preset", "tiny", "--schedule", "step"], "invalid choice: 'step'"),
    (["pretrain", "--objective", "magic"], "invalid choice: 'magic'"),
    (["frobnicate"], "invalid choice"),
    (["ablate", "--preset", "tiny", "--shard", "2/2"], "need 0 <= i < n"),
    (["ablate", "--preset", "tiny", "--shard", "half"], "--shard must look like 0/2"),
    (["ablate", "--preset", "tiny", "--set", "alpha"], "--set takes KEY=VALUE"),
    (["ablate", "--preset", "tiny", "--set", "alfa=3"], "--set alfa: not a Config field"),
    (["ablate", "--preset", "tiny", "--set", "lr=abc"], "lr must be a finite number; got 'abc'"),
    (["ablate", "--preset", "tiny", "--set", "epochs=2.5"], "epochs must be a whole number"),
    (["train", "--preset", "paper", "--root", "/tmp"], "--scene is required with --data 7scenes: name the scene"),
    (["train", "--data", "7scenes", "--scene", "chess", "--root", "/tmp", "--set", 'scene_params={"frames": 3}'],
     "scene_params shapes a rendered synthetic scene"),
    (["train", "--preset", "tiny", "--device", "cuda:7"], "requested but"),
    (["train", "--preset", "tiny", "--no-pretrained", "--weights", "w.pt"], "--no-pretrained (pretrained=false) asks"),
    (["train", "--preset", "tiny", "--weights", "w.pt", "--set", "pretrained=false"], "asks for random weights"),
    (["train", "--preset", "tiny", "--eval-every", "-1"], "--eval-every: expected a whole number >= 0, got '-1'"),
    (["pretrain", "--indoor", "-1"], "--indoor: expected a whole number >= 0"),
    (["pretrain", "--steps", "0"], "--steps: expected a positive integer, got '0'"),
    (["demo", "--preset", "tiny", "--device", "cuda:7"], "requested but"),
])
def test_bad_arguments_give_one_line_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        raise SystemExit(main(argv))
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err, err


def test_missing_real_dataset_is_one_line(tmp_path, capsys):
    (tmp_path / "chess").mkdir()
    code = main(["train", "--data", "7scenes", "--scene", "fire", "--root", str(tmp_path), "--preset", "tiny",
                 "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "fire" in err, err


def test_train_then_evaluate_tiny(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--max-steps", "3", "--out", str(out), "--no-progress",
                 "--device", "cpu"]) == 0
    assert "median" in capsys.readouterr().out and (out / "last.pt").is_file()
    # a second train into the same folder must be explicit
    assert main(["train", "--preset", "tiny", "--max-steps", "3", "--out", str(out), "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "--preset", "tiny", "--max-steps", "5", "--out", str(out), "--no-progress",
                 "--resume"]) == 0
    assert main(["evaluate", "--checkpoint", str(out / "last.pt"), "--no-progress",
                 "--json", str(tmp_path / "m.json")]) == 0
    text = capsys.readouterr().out
    assert "median_pos" in text and "| synthetic indoor (test) |" in text
    assert f"evaluating on the test split {out / 'last.pt'}: the final model (step 5, epoch" in text
    evaluated, trained = json.loads((tmp_path / "m.json").read_text()), json.loads((out / "metrics.json").read_text())
    assert evaluated["median_pos"] == pytest.approx(trained["median_pos"], rel=1e-6)  # the same model, same split
    from rgsiam.train import load_checkpoint

    assert load_checkpoint(out / "last.pt")[2]["step"] == 5  # resumed from 3 up to --max-steps 5
    # resuming with another preset names the mismatch
    assert main(["train", "--preset", "cpu", "--out", str(out), "--resume", "--no-progress"]) == 2
    assert "preset: checkpoint 'tiny', this run 'cpu'" in capsys.readouterr().err


def test_demo_tiny_prints_table_and_writes_figures(tmp_path, capsys):
    assert main(["demo", "--preset", "tiny", "--epochs", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "| Scene | G+C+R+M (ours) | mean-pose baseline |" in out and "done in" in out
    for name in ("trajectory.png", "error_cdf.png", "training_curves.png", "table.md"):
        assert (tmp_path / name).is_file(), name
    # the same demo again retrains it; other settings would replace a run by a slip, and are refused first
    before = (tmp_path / "run" / "last.pt").read_bytes()
    assert main(["demo", "--preset", "tiny", "--epochs", "2", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"rgsiam demo: error: {tmp_path / 'run'} holds a run of other settings (epochs: 1 there, 2 "
                   "here): pass --out for a new folder, or delete it")
    assert (tmp_path / "run" / "last.pt").read_bytes() == before
    assert main(["demo", "--preset", "tiny", "--epochs", "1", "--out", str(tmp_path), "--no-progress",
                 "--device", "cpu"]) == 0  # where it computes is not a setting of the demo
    capsys.readouterr()
    (tmp_path / "run" / "last.pt").write_text("not a checkpoint")  # a damaged file: named, with the way out
    assert main(["demo", "--preset", "tiny", "--epochs", "1", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "last.pt cannot be read as an rgsiam run" in err and err.endswith("pass --out for a new folder, or delete it")


@pytest.mark.parametrize("flags, shown", [([], True), (["--no-progress"], False)])
def test_demo_train_and_ablate_render_a_missing_scene_first_with_a_bar(tmp_path, monkeypatch, flags, shown):
    """fit renders a missing scene silently; the commands render it before, with a bar unless --no-progress
    (ablate after its folder checks, before its first run)."""
    from rgsiam import train as train_mod
    from rgsiam.data import SyntheticScene

    calls = []
    real = SyntheticScene.ensure

    def spy(self, root=None, progress=False):
        calls.append((self.name, progress))
        return real(self, root, progress)

    monkeypatch.setattr(SyntheticScene, "ensure", spy)
    monkeypatch.setattr(train_mod, "fit", lambda *a, **k: pytest.fail("stop here"))  # only what comes before fit
    indoor, outdoor = (SyntheticScene(kind, "tiny").name for kind in ("indoor", "outdoor"))
    for argv, first in ((["demo", "--preset", "tiny", "--out", str(tmp_path / "demo")], [indoor]),
                        (["train", "--preset", "tiny", "--out", str(tmp_path / "train")], [indoor]),
                        (["ablate", "--preset", "tiny", "--out", str(tmp_path / "abl")], [indoor, outdoor])):
        calls.clear()
        with pytest.raises(pytest.fail.Exception, match="stop here"):
            main([*argv, "--root", str(tmp_path / "data"), *flags])
        assert calls[:len(first)] == [(name, shown) for name in first], argv


def test_demo_config_is_the_protocols_validation_choice():
    """The cpu demo trains the preset's whole converged run with the indoor init and alpha that the protocol's
    stages A and B chose on validation (results/selection.json), never on test, and the lr of stage A unless a
    lever round replaced it on validation too (round 13 of benchmarks/demo_levers.md; test_demo_levers.py)."""
    from pathlib import Path

    from rgsiam.demo import DEMO_CHOSEN, DEMO_LEVERS, demo_config
    from rgsiam.protocol import PROTOCOL, choose

    sel = json.loads((Path(__file__).parents[1] / "results" / "selection.json").read_text())
    chosen = {**choose(sel, "A", "indoor", PROTOCOL.stage_a), **choose(sel, "B", "indoor", PROTOCOL.stage_b)}
    assert chosen == DEMO_CHOSEN
    cfg, full = demo_config("cpu"), Config.preset("cpu")
    lr = DEMO_LEVERS.get("lr", chosen["lr"])
    assert (cfg.lr, cfg.alpha, cfg.pretrained) == (lr, chosen["alpha"], chosen["pretrained"])
    epochs = DEMO_LEVERS.get("epochs", full.epochs)  # the levers' length, chosen on validation too
    assert (cfg.epochs, cfg.schedule, cfg.terms, cfg.metric) == (epochs, "cosine", "G+C+R+M", "md")


def test_generate_tiny_is_idempotent(tmp_path, capsys):
    for _ in range(2):
        assert main(["generate", "--scene", "all", "--size", "tiny", "--root", str(tmp_path)]) == 0
        if _ == 0:
            first = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[0].split()[2] == lines[2].split()[2]  # same folder both times
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()} == first  # nothing re-rendered


def test_similarity_prints_the_papers_table(capsys, monkeypatch):
    from rgsiam import ablate

    computed, real = [], ablate.similarity_rows
    monkeypatch.setattr(ablate, "similarity_rows", lambda *a, **k: computed.extend(real(*a, **k)) or computed)
    assert main(["similarity", "--size", "tiny", "--scenes", "indoor", "--no-progress"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("|") and "indoor" in line.lower()]
    assert len(rows) == 1, out
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    (want,) = computed
    assert cells[1:3] == [str(want["train"]), str(want["test"])]
    assert [float(c) for c in cells[4:6]] == pytest.approx([want["next"], want["random"]], abs=5e-5)
    assert want["next"] < want["random"]  # Next pairs are more alike than Random pairs (tab:dataset_details)


def test_diverged_run_is_one_line_and_debug_shows_the_traceback(tmp_path, monkeypatch, capsys):
    from rgsiam import train

    def diverged(*a, **k):
        raise train.NonFiniteLossError("loss is nan at epoch 0, step 1")

    monkeypatch.setattr(train, "fit", diverged)
    argv = ["train", "--preset", "tiny", "--out", str(tmp_path / "run"), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "loss is nan" in err
    monkeypatch.setenv("RGSIAM_DEBUG", "1")
    with pytest.raises(train.NonFiniteLossError):
        main(argv)


@pytest.mark.parametrize("error, expected", [(ValueError("bad value"), True), (FileNotFoundError("no data"), True),
                                             (RuntimeError("mat1 and mat2 shapes cannot be multiplied"), False),
                                             (KeyError("image"), False), (TypeError("oops"), False)])
def test_only_bad_input_is_one_line(tmp_path, monkeypatch, capsys, error, expected):
    """Bad input is one line; an unexpected error (a shape error, CUDA out of memory, a bug) keeps its traceback."""
    from rgsiam import train

    def failing(*a, **k):
        raise error

    monkeypatch.setattr(train, "fit", failing)
    argv = ["train", "--preset", "tiny", "--out", str(tmp_path / "run"), "--no-progress"]
    if expected:
        assert main(argv) == 2
        assert capsys.readouterr().err.strip() == f"rgsiam train: error: {error.args[0]}"
    else:
        with pytest.raises(type(error)):
            main(argv)


def test_bench_quick_writes_markdown(tmp_path, capsys):
    out = tmp_path / "bench.md"
    code = main(["bench", "--preset", "tiny", "--quick", "--out", str(out)])
    assert code == 0  # --quick does not time the paper's model, so there is no verdict to fail
    text = out.read_text()
    assert "Siamese step" in text and "torch" in text and "latency" in text
    assert "did not time" in text and "extra (ms)" in text
    assert "A smoke test, not a measurement" in text  # 2 repeats: its numbers mean nothing on a loaded machine
    # one row per thread count asked for
    assert main(["bench", "--preset", "tiny", "--quick", "--threads", "1", "2", "--out", str(out)]) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("| tiny |")]
    assert [r.split("|")[3].strip() for r in rows] == ["1", "2"]
    # one count other than the current one (the suite runs on 2): the preset's own row is at that count
    assert main(["bench", "--preset", "tiny", "--quick", "--threads", "1", "--out", str(out)]) == 0
    rows = [line for line in out.read_text().splitlines() if line.startswith("| tiny |")]
    assert [r.split("|")[3].strip() for r in rows] == ["1"]


def test_ablate_shard_only_set_threads(tmp_path, monkeypatch, capsys):
    """The ablate flags reach run_suite: one shard of the listed runs, with the --set overrides, on 1 thread."""
    import torch

    import rgsiam.train as T

    calls, real = [], T.fit

    def fit(cfg, *a, **k):
        calls.append((cfg.terms, cfg.seed, cfg.alpha, cfg.lr, torch.get_num_threads()))
        return real(cfg, *a, **k)

    monkeypatch.setattr(T, "fit", fit)
    code = main(["ablate", "--preset", "tiny", "--seeds", "2", "--scenes", "indoor", "--tables", "loss",
                 "--max-steps", "1", "--out", str(tmp_path / "r"), "--runs", str(tmp_path / "runs"),
                 "--only", "G|-|next", "G+C|-|next", "--shard", "1/2", "--threads", "1",
                 "--set", "alpha=100", "lr=3e-4", "--no-progress"])  # conftest restores the thread count
    assert code == 0
    # jobs in suite order: G/s0, G+C/s0, G/s1, G+C/s1; shard 1 of 2 takes the 2nd and 4th
    assert calls == [("G+C", 0, 100.0, 3e-4, 1), ("G+C", 1, 100.0, 3e-4, 1)]
    data = json.loads((tmp_path / "r" / "ablation.json").read_text())
    assert sorted(data["runs"]) == ["indoor/GC-next/seed0", "indoor/GC-next/seed1"]
    assert data["meta"]["overrides"] == {"max_steps": 1, "alpha": 100, "lr": 3e-4}
    # it says what it wrote (it used to print nothing on success)
    assert capsys.readouterr().out.strip() == (f"{tmp_path / 'r' / 'ablation.md'} written: 2 runs recorded in "
                                               f"{tmp_path / 'r' / 'ablation.json'}")


def test_a_missing_device_is_refused_before_the_scene_is_rendered(tmp_path, monkeypatch, capsys):
    """The device is checked before rendering (minutes for the demo's scene on a fresh clone), not after."""
    from rgsiam.data import SyntheticScene

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rendered = []
    monkeypatch.setattr(SyntheticScene, "ensure", lambda self, *a, **k: rendered.append(self) or tmp_path)
    ablate = ["ablate", "--preset", "tiny", "--out", str(tmp_path / "a"), "--runs", str(tmp_path / "r")]
    for argv in (["train", "--preset", "tiny", "--out", str(tmp_path / "t")], ["demo", "--preset", "tiny"], ablate):
        assert main(argv + ["--device", "cuda", "--root", str(tmp_path), "--no-progress"]) == 2
        assert "CUDA is not available" in capsys.readouterr().err and rendered == []
    assert main(ablate + ["--set", "device=cuda", "--root", str(tmp_path), "--no-progress"]) == 2  # by --set too
    assert "CUDA is not available" in capsys.readouterr().err and rendered == []


def test_a_refused_ablate_renders_nothing(tmp_path, monkeypatch, capsys):
    """The folder checks come before the scenes are rendered (minutes on a fresh clone)."""
    from rgsiam.ablate import save_results
    from rgsiam.data import SyntheticScene

    rendered = []
    monkeypatch.setattr(SyntheticScene, "ensure", lambda self, *a, **k: rendered.append(self) or tmp_path)
    save_results({"meta": {"preset": "cpu"}, "runs": {"x": {}}}, tmp_path / "ablation.json", written=["x"])
    assert main(["ablate", "--preset", "tiny", "--out", str(tmp_path), "--root", str(tmp_path), "--no-progress"]) == 2
    assert "holds runs of the 'cpu' preset" in capsys.readouterr().err and rendered == []


def test_the_paper_preset_on_synthetic_data_takes_a_synthetic_scene():
    """The paper preset names chess (a 7-Scenes scene); with --data synthetic the scene is the indoor room unless
    --scene says otherwise, instead of refusing a 'chess' the user never gave."""
    from rgsiam.cli import build_parser, config_from_args

    cfg = config_from_args(build_parser().parse_args("train --preset paper --data synthetic --no-pretrained".split()))
    assert (cfg.data, cfg.scene, cfg.scene_size, cfg.backbone) == ("synthetic", "indoor", "cpu", "resnet50")
    cfg = config_from_args(build_parser().parse_args(
        "train --preset paper --data synthetic --scene outdoor --no-pretrained".split()))
    assert cfg.scene == "outdoor"


def test_train_summary_shows_the_metric_only_with_m_and_only_on_rank_0(tmp_path, monkeypatch, capsys):
    argv = ["train", "--preset", "tiny", "--max-steps", "1", "--eval-every", "0", "--no-progress", "--terms", "G+C"]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "synthetic/indoor G+C (next): median" in out and "md" not in out.split(": median")[0], out
    assert main(argv[:-2] + ["--out", str(tmp_path / "b")]) == 0
    assert "G+C+R+M (md, next): median" in capsys.readouterr().out
    monkeypatch.setenv("RANK", "1")  # another rank of a torchrun job: rank 0 reports
    assert main(argv + ["--out", str(tmp_path / "c")]) == 0
    assert capsys.readouterr().out == ""


def test_evaluate_names_the_stored_data_folder_when_it_moved(tmp_path, monkeypatch, capsys):
    from rgsiam.train import load_checkpoint

    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--max-steps", "1", "--eval-every", "0", "--no-progress",
                 "--out", str(out)]) == 0
    cfg = load_checkpoint(out / "last.pt")[1]
    moved = cfg.replace(data="7scenes", scene="chess", root=str(tmp_path / "gone"))
    ckpt = torch.load(out / "last.pt", weights_only=True)
    ckpt["config"] = moved.to_dict()
    torch.save(ckpt, tmp_path / "moved.pt")
    capsys.readouterr()
    assert main(["evaluate", "--checkpoint", str(tmp_path / "moved.pt"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'gone'} (stored in {tmp_path / 'moved.pt'}), is not a folder here: pass --root" in err, err
    assert Config.from_dict(ckpt["config"]).root == str(tmp_path / "gone")


def test_config_from_args_is_what_train_would_use():
    from rgsiam.cli import build_parser, config_from_args

    a = build_parser().parse_args("train --preset tiny --terms G+M --pairs random --lr 3e-4 --seed 4".split())
    cfg = config_from_args(a)
    assert (cfg.preset, cfg.terms, cfg.pairs, cfg.lr, cfg.seed) == ("tiny", "G+M", "random", 3e-4, 4)
    tiny = type(cfg).preset("tiny")
    assert cfg.diff(tiny) == {"terms": ("G+M", "G+C+R+M"), "pairs": ("random", "next"), "lr": (3e-4, tiny.lr),
                              "seed": (4, 0)}
    a = build_parser().parse_args("train --preset tiny --pool 2 --jitter 0.2".split())
    assert config_from_args(a).diff(tiny) == {"pool": (2, 1), "jitter": (0.2, 0.0)}


def _bench_module():
    from rgsiam import bench

    return bench


def test_bench_verdict_is_on_the_paper_model():
    mod = _bench_module()
    row = dict(backbone="resnet50", image_size=224, batch_size=8, siamese_s=1.0, plain_s=1.0, cpu_ratio=1.0,
               train_images_per_s=16.0)
    compact = dict(row, backbone="compact", image_size=64, batch_size=32, siamese_s=0.06, plain_s=0.05,
                   ratio=1.2, extra_ms=10.0)
    for ratio, met in ((1.02, True), (1.10, True), (1.11, False)):
        ok, text = mod.verdict({"steps": {"cpu": compact, "paper": dict(row, ratio=ratio)}})
        assert ok is met and f"{ratio:.3f}" in text
    ok, text = mod.verdict({"steps": {"cpu": compact}})
    assert ok is None and "did not time" in text


def test_bench_render_reports_extra_time_and_the_sweep():
    mod = _bench_module()
    base = dict(backbone="compact", image_size=64, batch_size=32, cpu_ratio=1.1, train_images_per_s=1000.0,
                threads=2, amp=True, channels_last=True)
    r = lambda s, p: dict(base, siamese_s=s, plain_s=p, ratio=s / p, extra_ms=1000 * (s - p))  # noqa: E731
    machine = dict(preset="cpu", command="python -m rgsiam bench --preset cpu --sweep", date="2026-01-01", cpu="x",
                   cores=2, threads=2, torch="2", python="3", platform="linux", device="cpu", amp=True,
                   channels_last=True, backbone="compact", image_size=64, batch_size=32, num_workers=0, cache=True,
                   load_start=0.1, load_end=0.2)
    text = mod.render({"machine": machine, "steps": {"cpu": r(0.060, 0.050), "paper": dict(r(1.7, 1.65),
                       backbone="resnet50")}, "sweep": {"compact, 128 px": r(0.141, 0.135),
                       "compact, 64 px, hidden 128": r(0.055, 0.050)},
                       "latency": {"latency_fp32_ms": 1.5}})
    steps = _table(text, "| preset |")
    assert [r["preset"] for r in steps] == ["cpu", "paper"]
    cpu = steps[0]
    assert (float(cpu["Siamese step (s)"]), float(cpu["plain backbone step (s)"])) == (0.06, 0.05)
    assert float(cpu["extra (ms)"]) == pytest.approx(10.0) and float(cpu["ratio"]) == pytest.approx(1.2)
    assert "within 1.10" in text and "ABOVE" not in text  # the paper's model decides: 1.7 / 1.65 = 1.03
    assert ", above the bound" in text  # every compact row is above it
    sweep = {r["variant"]: r for r in _table(text, "| variant |")}
    assert float(sweep["compact, 128 px"]["extra (ms)"]) == pytest.approx(6.0)
    assert "from 10.0 to 5.0 ms" in text  # narrowing the heads: the cpu row's extra time against the sweep's
    slow = mod.render({"machine": machine, "steps": {"cpu": r(0.060, 0.050), "paper": dict(r(2.0, 1.65),
                       backbone="resnet50")}, "latency": {"latency_fp32_ms": 1.5}})
    assert "ABOVE 1.10" in slow


def _table(text: str, header_start: str) -> list[dict]:
    """The rows of the markdown table whose header line starts with ``header_start``, as dicts by column."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(header_start))
    cols = [c.strip() for c in lines[i].strip("|").split("|")]
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append(dict(zip(cols, (c.strip() for c in line.strip("|").split("|")))))
    return rows


def test_profile_overhead_lists_what_only_the_siamese_step_runs(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "profile_overhead.py"
    spec = importlib.util.spec_from_file_location("profile_overhead", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    # --top above any operator count: every operator is listed, so no row can fall off the end with timing noise
    assert mod.main(["--preset", "tiny", "--steps", "1", "--top", "100000"]) == 0
    out = capsys.readouterr().out
    assert "self CPU time per step: Siamese" in out
    # rows: extra ms, operator name (may hold spaces), calls per step Siamese, plain; only the call counts are
    # asserted, they do not depend on timing
    rows = {}
    for line in out.splitlines()[3:]:
        parts = line.split()
        rows[" ".join(parts[1:-2])] = (float(parts[-2]), float(parts[-1]))
    # the dropout mask and the heads' matrix products exist only in the Siamese step; both steps run the
    # backbone's convolutions
    assert rows["aten::bernoulli_"][0] >= 1 and rows["aten::bernoulli_"][1] == 0
    assert rows["aten::addmm"][0] >= 1 and rows["aten::addmm"][1] == 0
    assert rows["aten::convolution"][0] >= 1 and rows["aten::convolution"][1] >= 1


def test_ctrl_c_exits_130_and_says_how_to_resume(tmp_path, monkeypatch, capsys):
    from rgsiam import train

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(train, "fit", interrupted)
    code = main(["train", "--preset", "tiny", "--out", str(tmp_path / "run"), "--no-progress", "--device", "cpu"])
    err = capsys.readouterr().err
    assert code == 130 and "interrupted" in err and "--resume" in err and "Traceback" not in err


def test_train_reports_splits_and_evaluate_says_which_checkpoint(tmp_path, capsys):
    """train prints train / val / test; evaluate takes a run folder and evaluates its final model (last.pt) unless
    --best asks for the validation-selected one, and says which it is."""
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--epochs", "2", "--eval-every", "1", "--out", str(out),
                 "--no-progress", "--device", "cpu"]) == 0
    text = capsys.readouterr().out
    assert "final model, median errors: train " in text and "; val " in text and "(validation sequences [2])" in text
    trained = json.loads((out / "metrics.json").read_text())
    assert main(["evaluate", "--checkpoint", str(out), "--no-progress", "--json", str(tmp_path / "last.json")]) == 0
    text = capsys.readouterr().out
    assert f"evaluating on the test split {out / 'last.pt'}: the final model (step" in text
    assert "validation-selected" not in text
    last = json.loads((tmp_path / "last.json").read_text())
    assert last["median_pos"] == pytest.approx(trained["median_pos"], rel=1e-6) and not last["selected_on_validation"]
    # the look-alike frames: nearest training-part image by GIST far away, against the training part only
    from rgsiam import evaluate as E
    from rgsiam.build import build_splits
    from rgsiam.train import load_checkpoint

    model, cfg, _ = load_checkpoint(out / "last.pt")
    splits = build_splits(cfg)
    want = E.lookalike_evaluation(E.predict(model, splits.test), splits.train_eval, splits.test, nan="inf")
    assert last["lookalike"]["n_lookalike"] == want["n_lookalike"] > 0
    assert last["lookalike"]["median_pos"] == pytest.approx(want["lookalike"]["median_pos"], rel=1e-6)
    assert (last["lookalike"]["max_pos"], last["lookalike"]["max_rot"]) == (1.0, 45.0)
    assert f"look-alike test frames (nearest training image by GIST taken > 1 m or > 45° away): " \
           f"{want['n_lookalike']} of {len(splits.test)}, median" in text
    # --split train evaluates the training part as evaluation sees it (centre crops), not as trained (random crops)
    assert main(["evaluate", "--checkpoint", str(out), "--no-progress", "--split", "train", "--json",
                 str(tmp_path / "train.json")]) == 0
    on_train = E.evaluate(model, splits.train_eval, nan="inf")["median_pos"]
    assert json.loads((tmp_path / "train.json").read_text())["median_pos"] == pytest.approx(on_train, rel=1e-6)
    assert main(["evaluate", "--checkpoint", str(out), "--no-progress", "--no-lookalike", "--json",
                 str(tmp_path / "plain.json")]) == 0
    assert "look-alike" not in capsys.readouterr().out
    assert "lookalike" not in json.loads((tmp_path / "plain.json").read_text())
    assert main(["evaluate", "--checkpoint", str(out), "--no-progress", "--no-lookalike", "--json",
                 str(tmp_path / "new" / "m.json")]) == 0  # a new folder is made
    assert json.loads((tmp_path / "new" / "m.json").read_text())["split"] == "test"
    capsys.readouterr()
    assert main(["evaluate", "--checkpoint", str(out), "--no-progress", "--json", str(out / "last.pt")]) == 2
    assert "--json" in capsys.readouterr().err and (out / "last.pt").stat().st_size > 1000  # not overwritten
    assert main(["evaluate", "--checkpoint", str(out), "--no-progress", "--json", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--json" in err and "is a folder" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", "--checkpoint", str(out), "--best", "--no-progress", "--split", "val",
                 "--json", str(tmp_path / "best.json")]) == 0
    text = capsys.readouterr().out
    assert f"evaluating on the val split {out / 'best.pt'}: the validation-selected model (lowest validation" in text
    best_step = torch.load(out / "best.pt", weights_only=True)["step"]
    last_step = torch.load(out / "last.pt", weights_only=True)["step"]
    assert ("which is also the final one" in text) == (best_step == last_step)
    assert ("not the final one" in text) == (best_step != last_step)
    assert "look-alike" not in text  # only on the test split
    best = json.loads((tmp_path / "best.json").read_text())
    best_eval = min(json.loads((out / "history.json").read_text())["evals"], key=lambda e: e["median_pos"])
    assert best["selected_on_validation"] and best["split"] == "val"
    assert best["median_pos"] == pytest.approx(best_eval["median_pos"], rel=1e-6)
    # without validation there is no best.pt and no validation split to evaluate
    none = tmp_path / "none"
    assert main(["train", "--preset", "tiny", "--max-steps", "2", "--val-sequences", "--out", str(none),
                 "--no-progress", "--device", "cpu"]) == 0
    assert "(no validation split)" in capsys.readouterr().out and not (none / "best.pt").exists()
    assert main(["evaluate", "--checkpoint", str(none), "--split", "val", "--no-progress"]) == 2
    assert "no validation split to evaluate" in capsys.readouterr().err


def test_pretrain_command_writes_weights_with_its_recipe(tmp_path, monkeypatch, capsys):
    """``python -m rgsiam pretrain`` runs rgsiam.pretrain.run; a small family keeps it to seconds."""
    import rgsiam.data.family as F

    small = dict(width=48, height=36, frames=6, sequences=2, texture_size=64)
    real = F.family
    monkeypatch.setattr(F, "family", lambda i, o: real(i, o, **small))
    argv = ["pretrain", "--out", str(tmp_path / "w.pt"), "--steps", "2", "--batch-size", "4", "--indoor", "1",
            "--outdoor", "0", "--root", str(tmp_path / "family"), "--no-progress", "--threads", "1"]
    assert main(argv) == 0
    assert f"wrote {tmp_path / 'w.pt'}" in capsys.readouterr().out and (tmp_path / "w.pt").is_file()
    meta = json.loads((tmp_path / "w.json").read_text())
    assert meta["recipe"] == "python -m rgsiam pretrain " + " ".join(argv[1:])


def test_the_cli_renders_with_every_core_and_restores_the_library_default(tmp_path, monkeypatch):
    """``python -m rgsiam`` renders scenes with ``processes="auto"`` (its entry point is guarded, so spawned
    workers are safe); library calls keep rendering in-process."""
    from rgsiam.data import synthetic

    seen = []
    real = synthetic.SyntheticScene.write

    def spy(self, path, progress=False, processes=None):
        seen.append(synthetic.RENDER_PROCESSES)
        return real(self, path, progress, processes)

    monkeypatch.setattr(synthetic.SyntheticScene, "write", spy)
    assert main(["generate", "--scene", "indoor", "--size", "tiny", "--root", str(tmp_path)]) == 0
    assert seen == ["auto"] and synthetic.RENDER_PROCESSES == 1


def test_ablate_refuses_to_override_what_the_suite_sets(capsys):
    code = main(["ablate", "--preset", "tiny", "--set", "seed=1", "--out", "unused", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "--set seed" in err and "--seeds" in err and "Traceback" not in err


def test_evaluate_best_on_a_run_without_validation_says_why(tmp_path, capsys):
    from rgsiam import train

    train.fit(Config.preset("tiny", max_steps=1, eval_every=0, val_sequences=()), out_dir=tmp_path / "run",
              progress=False)
    code = main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--best", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "has no best.pt" in err and "no validation split" in err


@pytest.mark.parametrize("command, hint", [("train", "--resume"), ("ablate", "finished runs are kept")])
def test_ctrl_c_says_how_each_command_continues(monkeypatch, capsys, command, hint):
    from rgsiam import cli

    def interrupted(a):
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, command, interrupted)
    assert main([command, "--preset", "tiny"]) == 130
    err = capsys.readouterr().err
    assert hint in err and ("--resume" in err) == (command == "train")


@pytest.mark.parametrize("error", ["WeightsUnavailableError", "WeightsChecksumError"])
def test_weights_errors_are_one_line(monkeypatch, capsys, error):
    from rgsiam import cli, weights

    def failing(a):
        raise getattr(weights, error)("could not obtain the weights: see the README")

    monkeypatch.setitem(cli.COMMANDS, "train", failing)
    assert main(["train", "--preset", "tiny"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "rgsiam train: error: could not obtain the weights: see the README"


def test_pretrain_never_overwrites_weights_unasked(tmp_path, monkeypatch, capsys):
    """An existing --out (above all the shipped weights, the default of no run) is refused before any
    pretraining, with the flag that would overwrite it."""
    import rgsiam.pretrain as P

    monkeypatch.setattr(P, "pretrain", lambda *a, **k: pytest.fail("pretrained before refusing"))
    assert P.DEFAULT_OUT != P.SHIPPED_OUT and not P.DEFAULT_OUT.is_absolute()
    assert main(["pretrain", "--out", str(P.SHIPPED_OUT), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "shipped weights" in err and "--force" in err
    (tmp_path / "w.pt").write_text("an earlier file")
    assert main(["pretrain", "--out", str(tmp_path / "w.pt"), "--no-progress"]) == 2
    assert "--force" in capsys.readouterr().err and (tmp_path / "w.pt").read_text() == "an earlier file"


def test_train_set_reaches_config_fields_and_each_field_is_given_once(capsys):
    from rgsiam.cli import _default_out, build_parser, config_from_args

    def cfg(*argv):
        return config_from_args(build_parser().parse_args(["train", "--preset", "tiny", *argv]))

    c = cfg("--set", "alpha=100", "weight_decay=0", "--lr", "0.003", "--seed", "2")
    assert (c.alpha, c.weight_decay, c.lr, c.seed) == (100.0, 0.0, 0.003, 2)
    assert _default_out(c).name.endswith("-seed2") and _default_out(c) != _default_out(cfg("--seed", "3"))
    assert main(["train", "--preset", "tiny", "--lr", "0.003", "--set", "lr=0.01"]) == 2
    assert capsys.readouterr().err.strip() == "rgsiam train: error: --set lr: given by its own flag as well; give it once"
    assert main(["train", "--preset", "tiny", "--set", "not_a_field=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rgsiam train: error: --set not_a_field: not a Config field (fields: alpha, amp,")
    assert "preset" not in err.partition("(fields:")[2]  # --set refuses it: not offered
    # --set given twice adds up (argparse kept only the last one, silently dropping lr=0.005)
    c = cfg("--set", "lr=0.005", "--set", "max_steps=2")
    assert (c.lr, c.max_steps) == (0.005, 2)
    for argv in (["--set", "max_steps=2", "max_steps=3"], ["--set", "max_steps=2", "--set", "max_steps=3"]):
        assert main(["train", "--preset", "tiny", *argv]) == 2
        assert capsys.readouterr().err.strip() == ("rgsiam train: error: --set max_steps given twice (max_steps=2 and "
                                                   "max_steps=3); give it once")
    assert main(["train", "--preset", "tiny", "--set", "amp=off", "amp=bf16"]) == 2  # as written, both
    assert "(amp=off and amp=bf16)" in capsys.readouterr().err


def test_set_refuses_the_preset_and_fields_given_twice(capsys):
    assert main(["train", "--preset", "tiny", "--set", "preset=cpu"]) == 2
    assert "--preset" in capsys.readouterr().err
    assert main(["ablate", "--preset", "tiny", "--epochs", "2", "--set", "epochs=3", "--out", "unused"]) == 2
    assert "given by its own flag as well" in capsys.readouterr().err


def test_train_resume_without_a_run_says_it_starts_one(tmp_path, capsys):
    out = tmp_path / "new"
    assert main(["train", "--preset", "tiny", "--max-steps", "1", "--out", str(out), "--resume", "--no-progress"]) == 0
    assert "holds no last.pt yet, starting a new run" in capsys.readouterr().err and (out / "last.pt").is_file()


@pytest.mark.parametrize("held", ["last.pt", "best.pt", "metrics.json"])
def test_train_refuses_a_folder_that_holds_a_run(tmp_path, capsys, held):
    """Without --resume a folder holding any of a run's files is refused, and the file is left as it was (a fresh
    start clears best.pt and metrics.json, so a folder whose last.pt was deleted lost its best.pt silently)."""
    (tmp_path / held).write_bytes(b"another run's file")
    assert main(["train", "--preset", "tiny", "--max-steps", "1", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"already holds a run ({held}): pass --resume to continue it or --out for a new folder" in err
    assert (tmp_path / held).read_bytes() == b"another run's file"


def test_bench_quick_writes_beside_the_measurement_not_over_it():
    from rgsiam.arguments import _REPO, bench_out, build_parser

    parse = build_parser().parse_args
    assert Path(bench_out(parse(["bench"]))) == _REPO / "results" / "bench.md"
    assert Path(bench_out(parse(["bench", "--quick"]))) == _REPO / "runs" / "bench-quick.md"  # git-ignored
    assert bench_out(parse(["bench", "--quick", "--out", "x.md"])) == "x.md"
    ignored = subprocess.run(["git", "check-ignore", "-q", "runs/bench-quick.md"], cwd=_REPO)
    assert ignored.returncode == 0


def test_path_options_expand_a_tilde_the_shell_left_alone(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "home").mkdir()
    torch.save(CompactCNN().state_dict(), tmp_path / "home" / "w.pth")
    assert main(["train", "--preset", "tiny", "--max-steps", "1", "--out=~/run", "--weights=~/w.pth",
                 "--no-progress"]) == 0
    assert (tmp_path / "home" / "run" / "last.pt").is_file() and not (tmp_path / "~").exists()
    assert Config.from_json(tmp_path / "home" / "run" / "config.json").weights_path == str(tmp_path / "home" / "w.pth")


def _fake_bench(monkeypatch):
    """bench.main with fake timings (no model runs): each step row says what it was timed with."""
    mod = _bench_module()

    def steps(cfg, device, repeats):
        return dict(siamese_s=0.06, plain_s=0.05, ratio=1.2, extra_ms=10.0, cpu_ratio=1.1, amp=False,
                    channels_last=False, images_per_step=2 * cfg.batch_size, train_images_per_s=100.0,
                    backbone=cfg.backbone, image_size=cfg.image_size, batch_size=cfg.batch_size)

    monkeypatch.setattr(mod, "bench_steps", steps)
    monkeypatch.setattr(mod, "bench_latency", lambda cfg, device, repeats: {"latency_fp32_ms": 1.0})
    monkeypatch.setattr(mod, "bench_loader", lambda cfg, max_batches: {"cold_images_per_s": 1.0,
                                                                       "warm_images_per_s": 2.0})
    return mod


def test_bench_refuses_a_bad_out_before_timing(tmp_path, monkeypatch, capsys):
    mod = _bench_module()
    monkeypatch.setattr(mod, "bench_steps", lambda *a, **k: pytest.fail("timed before checking --out"))
    assert main(["bench", "--preset", "tiny", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rgsiam bench: error: --out") and "is a folder" in err and len(err.splitlines()) == 1
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["bench", "--preset", "tiny", "--quick", "--out", str(blocker / "bench.md")]) == 2
    assert "rgsiam bench: error:" in capsys.readouterr().err
    (tmp_path / "last.pt").write_text("a checkpoint")  # a slip of the keyboard must not overwrite a run
    assert main(["bench", "--preset", "tiny", "--quick", "--out", str(tmp_path / "last.pt")]) == 2
    assert "must end in .md" in capsys.readouterr().err and (tmp_path / "last.pt").read_text() == "a checkpoint"


def test_bench_header_describes_the_timed_row_and_the_command_reruns_it(tmp_path, monkeypatch, capsys):
    _fake_bench(monkeypatch)
    out = tmp_path / "bench.md"
    assert main(["bench", "--preset", "paper", "--device", "cpu", "--threads", "1", "--out", str(out)]) in (0, 1)
    text = out.read_text()
    assert "- model: resnet50 at 224 px, batch 8 pairs (16 images per step)" in text  # the CPU's 8 pairs
    assert "`python -m rgsiam bench --preset paper --threads 1 --device cpu`" in text
    assert "# Benchmarks" in capsys.readouterr().out  # printed as well as written
    assert main(["bench", "--preset", "tiny", "--no-paper", "--also", "cpu", "--repeats", "3", "--out", str(out)]) == 0
    text = out.read_text()
    assert "`python -m rgsiam bench --preset tiny --no-paper --also cpu --repeats 3`" in text
    assert "ms, and the Siamese step adds 10.0 ms" in text and "ratios 1.20" in text  # no "10.0-10.0"
    load = next(line for line in text.splitlines() if "load average" in line)
    assert re.search(r"load average \d+(\.\d{1,2})? at the start", load), load  # rounded, not 1.7734375


def test_ablate_checks_its_folders_and_drops_repeated_scenes_and_tables(tmp_path, monkeypatch, capsys):
    """--out or --runs blocked by a file: one line before any run; a scene or table named twice is run once (two
    shards would otherwise train the same run folder at the same time)."""
    import rgsiam.ablate as A

    blocker = tmp_path / "afile"
    blocker.write_text("")
    for flag in ("--out", "--runs"):
        args = ["ablate", "--preset", "tiny", "--out", str(tmp_path / "o"), flag, str(blocker / "x")]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"rgsiam ablate: error: {flag}") and "is a file" in err and len(err.splitlines()) == 1
    seen = {}
    monkeypatch.setattr(A, "run_suite", lambda **kw: seen.update(kw) or {"runs": {}})
    assert main(["ablate", "--preset", "tiny", "--scenes", "indoor", "indoor", "--tables", "loss", "loss", "metric",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    assert seen["scenes"] == ["indoor"] and seen["tables"] == ["loss", "metric"]


def test_bench_times_everything_at_the_thread_count_its_header_names(tmp_path, monkeypatch):
    """With --threads 1 on a process of more threads, the sweep, loader and latency run at 1 thread too (the
    header's count and the sweep's baseline row), and the process keeps its own count afterwards."""
    mod = _fake_bench(monkeypatch)
    seen = []
    monkeypatch.setattr(mod, "bench_latency", lambda cfg, device, repeats: seen.append(torch.get_num_threads()) or
                        {"latency_fp32_ms": 1.0})
    monkeypatch.setattr(mod, "_time_sweep", lambda cfg, device, reps: seen.append(torch.get_num_threads()) or {})
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        out = tmp_path / "bench.md"
        assert main(["bench", "--preset", "tiny", "--quick", "--sweep", "--threads", "1", "--out", str(out)]) == 0
        assert seen == [1, 1] and torch.get_num_threads() == 2
        assert "torch threads 1" in out.read_text()
    finally:
        torch.set_num_threads(before)


def test_bench_refuses_an_unwritable_out_and_defaults_to_the_repository(tmp_path, monkeypatch, capsys):
    import os

    from rgsiam.arguments import bench_out, build_parser

    mod = _bench_module()
    monkeypatch.setattr(mod, "bench_steps", lambda *a, **k: pytest.fail("timed before checking --out"))
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    assert main(["bench", "--preset", "tiny", "--quick", "--out", str(tmp_path / "b.md")]) == 2
    assert "cannot write there" in capsys.readouterr().err
    default = Path(bench_out(build_parser().parse_args(["bench"])))
    repo = Path(mod.__file__).resolve().parents[1]
    assert default.is_absolute() and default == repo / "results" / "bench.md"
    assert Path(bench_out(mod._parser().parse_args([]))) == default  # python -m rgsiam.bench: the same options


def test_bench_script_checks_its_arguments(capsys):
    from benchmark_script import load

    script = load("bench_step")
    for bad in (["--repeats", "0"], ["--threads", "0"], ["--also", "bogus"]):
        with pytest.raises(SystemExit) as e:
            script.main(["--quick", *bad])
        assert e.value.code == 2
    assert "invalid choice: 'bogus'" in capsys.readouterr().err


def test_evaluate_says_when_the_selected_model_is_also_the_final_one(tmp_path):
    from rgsiam import cli

    cfg = Config.preset("tiny", epochs=4)
    state = dict(step=12, epoch=4, best=0.5, selected_on="val")
    best = tmp_path / "best.pt"
    assert cli._describe(best, cfg, state).endswith("at step 12, epoch 4)")  # unfinished run: nothing claimed
    (tmp_path / "metrics.json").write_text(json.dumps({"steps": 12}))
    assert cli._describe(best, cfg, state).endswith("at step 12, epoch 4), which is also the final one")
    (tmp_path / "metrics.json").write_text(json.dumps({"steps": 16}))
    assert cli._describe(best, cfg, state).endswith("at step 12, epoch 4), not the final one")
    (tmp_path / "metrics.json").write_text("garbage")
    assert cli._describe(best, cfg, state).endswith("epoch 4)")  # unreadable: no claim, no error
    last = tmp_path / "last.pt"
    assert cli._describe(last, cfg, dict(step=16, epoch=4)).endswith("the final model (step 16, epoch 4)")
    assert "unfinished" in cli._describe(last, cfg, dict(step=8, epoch=2))


def test_evaluate_says_it_renders_a_scene_missing_from_root(tmp_path, monkeypatch, capsys):
    from rgsiam import build, train

    train.fit(Config.preset("tiny", max_steps=1, eval_every=0), out_dir=tmp_path / "run", progress=False)
    capsys.readouterr()

    def stop(cfg):
        raise ValueError(f"stopped before rendering into {cfg.root}")

    monkeypatch.setattr(build, "build_splits", stop)
    assert main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--root", str(tmp_path / "typo")]) == 2
    out = capsys.readouterr().out
    assert f"is not in --root {tmp_path / 'typo'}: rendering it there" in out


def test_evaluate_names_a_file_that_is_no_checkpoint(tmp_path, capsys):
    torch.save({"w": torch.zeros(1000)}, tmp_path / "whole.pt")
    contents = {"garbage.pt": b"garbage", "hello.pt": b"hello world", "notes.pt": b"some notes", "empty.pt": b"",
                "truncated.pt": (tmp_path / "whole.pt").read_bytes()[:300]}
    for name, data in contents.items():
        (tmp_path / name).write_bytes(data)
        assert main(["evaluate", "--checkpoint", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert "is not a readable torch checkpoint" in err and "could run code" not in err, (name, err)
        assert len(err.strip().splitlines()) == 1
    torch.save(torch.nn.Linear(2, 2), tmp_path / "pickled.pt")  # a whole pickled module: code, not weights
    assert main(["evaluate", "--checkpoint", str(tmp_path / "pickled.pt")]) == 2
    err = capsys.readouterr().err
    assert "could run code" in err and "Unsupported global" in err and len(err.strip().splitlines()) == 1
    from rgsiam.checkpoint import CHECKPOINT_FORMAT

    torch.save({"format": CHECKPOINT_FORMAT, "model": {}}, tmp_path / "noconfig.pt")
    assert main(["evaluate", "--checkpoint", str(tmp_path / "noconfig.pt")]) == 2
    assert "has no stored configuration" in capsys.readouterr().err
    from rgsiam.config import Config

    torch.save({"format": CHECKPOINT_FORMAT, "config": Config.preset("tiny").to_dict()}, tmp_path / "noweights.pt")
    assert main(["evaluate", "--checkpoint", str(tmp_path / "noweights.pt")]) == 2  # had been a KeyError traceback
    err = capsys.readouterr().err
    assert "holds no model weights" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_devices_other_than_cpu_cuda_mps_are_refused_in_one_line():
    from rgsiam.runtime import resolve_device

    for name in ("meta", "xpu", "cpu:3"):  # had failed deep inside autocast, or been taken without a word
        with pytest.raises(ValueError, match="rgsiam runs on cpu, cuda"):
            resolve_device(name)
    assert resolve_device("cpu").type == "cpu"


def test_a_dataloader_workers_error_is_reported_by_its_own_message(capsys):
    from rgsiam import cli

    err = FileNotFoundError("Caught FileNotFoundError in DataLoader worker process 0.\nOriginal Traceback (most "
                            "recent call last):\n  File \"x.py\", line 1\nFileNotFoundError: image a.png not found\n")
    assert cli._fail("train", err) == 2
    assert capsys.readouterr().err.strip() == "rgsiam train: error: FileNotFoundError: image a.png not found"
    cli._fail("train", ValueError("first line\nsecond"))
    assert capsys.readouterr().err.strip() == "rgsiam train: error: first line"


def test_train_and_demo_check_their_folder_before_rendering(tmp_path, monkeypatch, capsys):
    from rgsiam import cli, train

    monkeypatch.setattr(cli, "_render_first", lambda *a, **k: pytest.fail("rendered before the checks"))
    (tmp_path / "afile").write_text("")
    assert main(["train", "--preset", "tiny", "--out", str(tmp_path / "afile"), "--no-progress"]) == 2
    assert "afile is a file, not a folder" in capsys.readouterr().err
    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path / "afile"), "--no-progress"]) == 2
    assert "afile is a file, not a folder" in capsys.readouterr().err
    assert main(["generate", "--size", "tiny", "--root", str(tmp_path / "afile")]) == 2  # had been a traceback
    assert "rgsiam generate: error:" in capsys.readouterr().err
    monkeypatch.undo()
    train.fit(Config.preset("tiny", max_steps=1, eval_every=0), out_dir=tmp_path / "run", progress=False)
    monkeypatch.setattr(cli, "_render_first", lambda *a, **k: pytest.fail("rendered before the checks"))
    assert main(["train", "--preset", "cpu", "--out", str(tmp_path / "run"), "--resume", "--no-progress"]) == 2
    assert "preset: checkpoint 'tiny', this run 'cpu'" in capsys.readouterr().err


def test_the_tiny_demo_has_its_own_default_folder(monkeypatch, tmp_path):
    from rgsiam import cli

    seen = []

    def stop(cfg, out_dir, **k):
        seen.append(out_dir)
        raise ValueError("stop")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli, "_render_first", lambda *a, **k: None)
    monkeypatch.setattr("rgsiam.train.fit", stop)
    for argv, folder in ((["--preset", "tiny"], "runs/demo-tiny"), ([], "runs/demo"), (["--quick"], "runs/demo-quick")):
        assert main(["demo", *argv, "--no-progress"]) == 2
        assert seen[-1] == Path(folder) / "run"  # the shorter variants never replace the full demo


def test_an_unknown_option_is_refused_by_its_command(capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "--bogus"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err.startswith("rgsiam train: error: unrecognized arguments: --bogus")
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize("val, message", [("3", "[3] is a test sequence"), ("1 2", "holding out every training")])
def test_a_bad_validation_sequence_is_refused_before_the_scene_is_rendered(tmp_path, capsys, val, message):
    """On a fresh data folder: one line, exit 2 and nothing rendered (the check waited for the render, minutes on
    the cpu preset, and the bar's lines broke the one-line error)."""
    argv = ["train", "--preset", "tiny", "--root", str(tmp_path), "--max-steps", "1", "--val-sequences", *val.split()]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert "the synthetic scene indoor-tiny" in err or val != "3", err  # named though not yet rendered
    assert not [p for p in tmp_path.iterdir() if not p.name.startswith(".")]  # no scene folder


def test_generate_renders_the_seed_asked_for(tmp_path, capsys):
    assert main(["generate", "--scene", "indoor", "--size", "tiny", "--seed", "1", "--root", str(tmp_path)]) == 0
    path = capsys.readouterr().out.split(": ", 1)[1].split()[0]
    assert "-s1-" in path and json.loads((tmp_path / Path(path).name / "scene.json").read_text())["seed"] == 1


def test_bench_steps_alternates_and_reports_paired_medians_of_the_timed_repeats(monkeypatch):
    """bench_steps with fake steps on a fake clock: two warm-up repeats left out, the order of the two steps
    alternating, and the ratio and extra time the medians of the per-repeat ratio and difference (not of the
    medians: 3.0 / 3.0 would say 1.0)."""
    from types import SimpleNamespace

    mod = _bench_module()
    clock, order = [0.0], []
    times = [(50.0, 40.0), (30.0, 70.0), (2.0, 1.0), (6.0, 4.0), (3.0, 3.0)]  # (siamese, plain) per repeat

    def step(name, k):
        def run():
            clock[0] += times[order.count(name)][k]
            order.append(name)
        return run

    monkeypatch.setattr(mod, "make_steps", lambda cfg, device: (step("s", 0), step("p", 1), False, False))
    monkeypatch.setattr(mod, "time", SimpleNamespace(perf_counter=lambda: clock[0], process_time=lambda: clock[0]))
    cfg = Config.preset("tiny")
    r = mod.bench_steps(cfg, torch.device("cpu"), repeats=3, warmup=2)
    assert "".join(order) == "spps" "spps" "sp"
    assert (r["siamese_s"], r["plain_s"]) == (3.0, 3.0)
    assert (r["ratio"], r["extra_ms"], r["cpu_ratio"]) == (1.5, 1000.0, 1.5)  # medians of 2, 1.5, 1 and 1, 2, 0 s
    assert r["train_images_per_s"] == 2 * cfg.batch_size / 3.0 and r["images_per_step"] == 2 * cfg.batch_size


def test_bench_loader_counts_both_images_of_each_pair(monkeypatch):
    from types import SimpleNamespace

    import rgsiam.data
    import rgsiam.train

    mod = _bench_module()

    class Pairs(torch.utils.data.Dataset):
        def __init__(self, base, strategy, seed):
            pass

        def __len__(self):
            return 10

        def __getitem__(self, i):
            return {"image": torch.zeros(3, 4, 4), "image_ref": torch.zeros(3, 4, 4)}

    monkeypatch.setattr(rgsiam.train, "build_datasets", lambda cfg: (None, None, None))
    monkeypatch.setattr(rgsiam.data, "PairDataset", Pairs)
    ticks = iter(range(100))
    monkeypatch.setattr(mod, "time", SimpleNamespace(perf_counter=lambda: float(next(ticks))))  # 1 s per pass
    out = mod.bench_loader(Config.preset("tiny", batch_size=2, num_workers=0, cache=False), max_batches=3)
    assert out == {"cold_images_per_s": 12.0, "warm_images_per_s": 12.0, "pairs": 10}  # 3 batches of 2 pairs


def test_bench_render_compares_the_loader_and_names_the_narrowest_head():
    from rgsiam.arguments import build_parser

    mod = _bench_module()
    base = dict(backbone="compact", image_size=64, batch_size=32, cpu_ratio=1.1, train_images_per_s=1000.0,
                threads=2, amp=True, channels_last=True)
    r = lambda s, p: dict(base, siamese_s=s, plain_s=p, ratio=s / p, extra_ms=1000 * (s - p))  # noqa: E731
    machine = dict(preset="cpu", command="c", date="d", cpu="x", cores=2, threads=2, torch="2", python="3",
                   platform="linux", device="cpu", amp=True, channels_last=True, backbone="compact", image_size=64,
                   batch_size=32, num_workers=0, cache=True, load_start=0.1, load_end=0.2)
    sweep = {"compact, 64 px, hidden 256": r(0.058, 0.050), "compact, 64 px, hidden 128": r(0.055, 0.050)}
    text = mod.render({"machine": machine, "steps": {"cpu": r(0.060, 0.050)}, "sweep": sweep,
                       "loader": {"cold_images_per_s": 300.0, "warm_images_per_s": 4000.0},
                       "latency": {"latency_fp32_ms": 1.5}})
    assert "Loader/consumption (warm): 4.0x" in text  # 4000 images/s against 1000 consumed
    assert "from 1024 to 128 takes the extra time from 10.0 to 5.0 ms" in text  # the narrowest, not the first
    quick = build_parser().parse_args(["bench", "--quick", "--repeats", "3"])
    assert mod.bench_command(quick) == "python -m rgsiam bench --preset cpu --quick"  # --quick ignores --repeats


def test_bench_exit_status_says_whether_the_paper_model_met_the_bound(tmp_path, monkeypatch):
    _fake_bench(monkeypatch)  # every step timed at ratio 1.20, above the 1.10 bound
    out = tmp_path / "bench.md"
    assert main(["bench", "--preset", "tiny", "--also", "--threads", "1", "--out", str(out)]) == 1  # paper timed
    assert "ABOVE 1.10" in out.read_text()
    assert main(["bench", "--preset", "tiny", "--no-paper", "--threads", "1", "--out", str(out)]) == 0  # no verdict
