"""Command line contracts from a mutation review of rgsiam/cli.py: what each command passes on, refuses and
writes. The costly parts (fit, the suite, rendering, evaluation) are replaced, so that each test takes well under
a second."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from rgsiam import cli
from rgsiam.arguments import build_parser
from rgsiam.checkpoint import CHECKPOINT_FORMAT
from rgsiam.cli import main
from rgsiam.config import Config
from rgsiam.demo import demo_config


def _stop_fit(monkeypatch) -> list:
    """Replace fit (and the render before it) by a stop that records ``(cfg, out_dir, resume)``: exit status 2."""
    seen = []

    def stop(cfg, out_dir, resume=False, **k):
        seen.append((cfg, out_dir, resume))
        raise ValueError("stopped in fit")

    monkeypatch.setattr("rgsiam.train.fit", stop)
    monkeypatch.setattr(cli, "_render_first", lambda *a, **k: None)
    return seen


def _checkpoint(path: Path, cfg: Config | None, **state) -> Path:
    """A checkpoint file as fit writes it, holding ``cfg`` (none when None) and, with ``model=True``, weights."""
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {"format": CHECKPOINT_FORMAT, **state}
    if cfg is not None:
        ckpt["config"] = cfg.to_dict()
    if ckpt.pop("model", False):
        from rgsiam.build import build_model

        ckpt["model"] = build_model(cfg.replace(pretrained=False)).state_dict()
    torch.save(ckpt, path)
    return path


def test_an_error_without_a_message_is_named_by_its_type_and_only_a_workers_error_by_its_last_line(capsys):
    assert cli._fail("train", ValueError()) == 2
    assert capsys.readouterr().err.strip() == "rgsiam train: error: ValueError"
    cli._fail("demo", ValueError("Caught nothing\nsecond line"))  # no worker's traceback: its first line
    assert capsys.readouterr().err.strip() == "rgsiam demo: error: Caught nothing"


@pytest.mark.parametrize("error", [FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError,
                                   FloatingPointError, TimeoutError])
def test_every_kind_of_expected_failure_is_one_line(monkeypatch, capsys, error):
    """An existing output, a file in the way, an unwritable folder, a diverged pretraining, a protocol stage that
    waited too long for its runs: one line and exit status 2."""
    def failing(a):
        raise error("the reason")

    monkeypatch.setitem(cli.COMMANDS, "ablate", failing)
    assert main(["ablate"]) == 2
    assert capsys.readouterr().err.strip() == "rgsiam ablate: error: the reason"


@pytest.mark.parametrize("command, hint", [("demo", "with --resume continues"), ("generate", "nothing was saved")])
def test_ctrl_c_in_the_demo_says_resume_and_elsewhere_that_nothing_was_saved(monkeypatch, capsys, command, hint):
    def interrupted(a):
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, command, interrupted)
    assert main([command]) == 130
    assert hint in capsys.readouterr().err


def test_only_rank_0_shows_the_render_bar(tmp_path, monkeypatch):
    from rgsiam.data import SyntheticScene

    bars = []
    monkeypatch.setattr(SyntheticScene, "ensure", lambda self, root=None, progress=False: bars.append(progress))
    monkeypatch.setattr("rgsiam.train.fit", lambda *a, **k: pytest.fail("rendering is all this test runs"))
    for rank, shown in (("1", False), ("0", True)):
        monkeypatch.setenv("RANK", rank)
        cli._render_first(Config.preset("tiny", root=str(tmp_path)), progress=True)
        assert bars[-1] is shown, rank


def test_demo_trains_its_config_with_the_root_and_variant_asked_for(tmp_path, monkeypatch):
    seen = _stop_fit(monkeypatch)
    root = str(tmp_path / "data")
    assert main(["demo", "--preset", "tiny", "--root", root, "--out", str(tmp_path / "a"), "--no-progress"]) == 2
    assert seen[-1] == (demo_config("tiny", device="auto", root=root), tmp_path / "a" / "run", False)
    assert main(["demo", "--quick", "--epochs", "3", "--out", str(tmp_path / "b"), "--no-progress"]) == 2
    assert seen[-1][0] == demo_config("cpu", quick=True, device="auto", epochs=3)


def test_demo_rerun_may_move_its_data_and_resume_longer_but_not_resume_other_settings(tmp_path, monkeypatch, capsys):
    seen = _stop_fit(monkeypatch)
    out = tmp_path / "demo"
    _checkpoint(out / "run" / "last.pt", demo_config("tiny", root=str(tmp_path / "a")))
    base = ["demo", "--preset", "tiny", "--out", str(out), "--no-progress"]
    assert main(base + ["--root", str(tmp_path / "b")]) == 2  # where the scene lives is no setting of the demo
    assert capsys.readouterr().err.strip() == "rgsiam demo: error: stopped in fit" and len(seen) == 1
    assert main(base + ["--epochs", "6", "--resume"]) == 2  # resume may train on for more epochs
    assert capsys.readouterr().err.strip() == "rgsiam demo: error: stopped in fit" and seen[-1][2] is True
    other = tmp_path / "other"
    _checkpoint(other / "run" / "last.pt", demo_config("tiny", lr=0.5))
    assert main(["demo", "--preset", "tiny", "--out", str(other), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "it comes from a different configuration (lr: checkpoint 0.5, this run 0.001)" in err and len(seen) == 2


def test_demo_rerun_names_at_most_four_other_settings_and_a_run_without_a_config(tmp_path, monkeypatch, capsys):
    seen = _stop_fit(monkeypatch)
    _checkpoint(tmp_path / "run" / "last.pt", demo_config("tiny", lr=0.5, alpha=7.0, seed=3, batch_size=5,
                                                          weight_decay=0.0))
    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count(" there, ") == 4 and err.endswith("; and 1 more): pass --out for a new folder, or delete it")
    _checkpoint(tmp_path / "run" / "last.pt", None)
    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (f"rgsiam demo: error: {tmp_path / 'run' / 'last.pt'} holds no run "
                                               "configuration; pass --out for a new folder, or delete it")
    assert seen == []


def test_demo_reports_and_writes_what_its_run_measured(tmp_path, monkeypatch, capsys):
    """The table (printed and in table.md) holds the run's medians beside the mean pose of the training part
    scored on the test part; a resumed finished run (no evaluation) has its test split evaluated for the figures."""
    import matplotlib.pyplot as plt

    from rgsiam import evaluate as E
    from rgsiam import plots

    train_part, test_part, calls = object(), object(), {}
    monkeypatch.setattr(E, "mean_pose_baseline", lambda train, test: calls.setdefault("baseline", (train, test))
                        and (1.5, 30.0))
    monkeypatch.setattr(E, "evaluate", lambda model, data, **k: calls.setdefault("evaluate", (model, data))
                        and {"pred": None})
    for name in ("trajectory_topdown", "error_cdf", "training_curves"):
        monkeypatch.setattr(plots, name, lambda *a, **k: plt.figure(figsize=(1, 1)))
    metrics = dict(median_pos=0.25, median_rot=3.5, mean_pos=0.4, mean_rot=5.0, train_seconds=1.0,
                   within={"0.25m/2deg": 0.125, "0.5m/5deg": 0.75})

    def fit(cfg, out_dir, **k):
        out_dir.mkdir(parents=True)
        return {"metrics": metrics, "splits": SimpleNamespace(train=train_part, test=test_part), "evaluation": None,
                "model": "the model", "history": {}}

    monkeypatch.setattr("rgsiam.train.fit", fit)
    monkeypatch.setattr(cli, "_render_first", lambda *a, **k: None)
    out = tmp_path / "demo"
    assert main(["demo", "--preset", "tiny", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert calls == {"baseline": (train_part, test_part), "evaluate": ("the model", test_part)}
    table = (out / "table.md").read_text()
    assert "| synthetic indoor | 0.250m, 3.50° | 1.500m, 30.00° |" in table and table.strip() in text
    assert "mean errors 0.400 m, 5.00°; within 0.25 m/2°: 12.5%, within 0.5 m/5°: 75.0%" in text
    assert all((out / n).is_file() for n in ("trajectory.png", "error_cdf.png", "training_curves.png"))


def test_every_train_flag_reaches_its_config_field():
    expected = dict(data="synthetic", root="/some/data", scene="outdoor", terms="G+M", metric="triplet",
                    pairs="random", epochs=3, device="cpu", amp="off", seed=5, lr=0.002, batch_size=3, max_steps=9,
                    num_workers=1, scene_size="cpu", weights_path="w.pt", eval_every=7, val_sequences=(1,),
                    schedule="constant", freeze_blocks=1, pool=2, jitter=0.1, pretrained=True)
    argv = ("train --preset tiny --data synthetic --root /some/data --scene outdoor --terms G+M --metric triplet "
            "--pairs random --epochs 3 --device cpu --amp off --seed 5 --lr 0.002 --batch-size 3 --max-steps 9 "
            "--num-workers 1 --scene-size cpu --weights w.pt --eval-every 7 --val-sequences 1 --schedule constant "
            "--freeze-blocks 1 --pool 2 --jitter 0.1 --pretrained")
    cfg = cli.config_from_args(build_parser().parse_args(argv.split()))
    got = {k: getattr(cfg, k) for k in expected}
    assert {**got, "val_sequences": tuple(got["val_sequences"])} == expected
    assert cli.config_from_args(build_parser().parse_args(["train", "--preset", "tiny", "--no-pretrained"])) \
        .pretrained is False


def test_a_synthetic_preset_keeps_its_scene_size_with_data_synthetic():
    """Only the paper preset (7-Scenes' chess) takes the cpu-sized indoor scene for --data synthetic."""
    cfg = cli.config_from_args(build_parser().parse_args("train --preset tiny --data synthetic".split()))
    assert (cfg.scene, cfg.scene_size) == ("indoor", "tiny")


def test_train_default_folder_names_every_setting_of_the_run():
    cfg = Config.preset("tiny", scene="outdoor", terms="G+C", pairs="random", seed=2)
    assert cli._default_out(cfg) == Path("runs/synthetic-outdoor-tiny-GC-md-random-seed2")


def test_evaluate_best_on_an_empty_folder_says_there_is_no_checkpoint(tmp_path, capsys):
    assert main(["evaluate", "--checkpoint", str(tmp_path), "--best"]) == 2
    assert capsys.readouterr().err.strip() == f"rgsiam evaluate: error: no checkpoint at {tmp_path / 'best.pt'}"


def test_describe_knows_a_selected_model_by_its_state_or_its_name(tmp_path):
    cfg = Config.preset("tiny", epochs=4)
    copied = cli._describe(tmp_path / "chosen.pt", cfg, dict(step=12, epoch=4, best=0.5, selected_on="val"))
    assert copied.startswith(f"{tmp_path / 'chosen.pt'}: the validation-selected model")  # best.pt, renamed
    older = cli._describe(tmp_path / "best.pt", cfg, dict(step=12, epoch=4, best=0.5))  # no selected_on
    assert older.startswith(f"{tmp_path / 'best.pt'}: the validation-selected model")


def test_evaluate_reads_the_data_from_root_and_expands_a_tilde_in_its_paths(tmp_path, monkeypatch, capsys):
    from rgsiam import build

    monkeypatch.setenv("HOME", str(tmp_path))
    _checkpoint(tmp_path / "c.pt", Config.preset("tiny", max_steps=1), model=True, step=1, epoch=0)
    roots = []

    def stop(cfg):
        roots.append(cfg.root)
        raise ValueError("stopped before reading the data")

    monkeypatch.setattr(build, "build_splits", stop)
    assert main(["evaluate", "--checkpoint=~/c.pt", "--root=~/data", "--no-progress"]) == 2
    assert roots == [str(tmp_path / "data")]
    assert capsys.readouterr().err.strip() == "rgsiam evaluate: error: stopped before reading the data"


def test_evaluate_json_says_selected_on_validation_by_the_checkpoints_state(tmp_path, monkeypatch):
    from rgsiam import build
    from rgsiam import evaluate as E

    monkeypatch.setattr(build, "build_splits", lambda cfg: SimpleNamespace(test="test", val="val", train_eval="tr"))
    ev = dict(n=1, n_nan=0, median_pos=0.5, median_rot=5.0, mean_pos=0.5, mean_rot=5.0, within={})
    monkeypatch.setattr(E, "evaluate", lambda model, data, **k: ev)
    cfg = Config.preset("tiny", max_steps=1)
    for name, state, selected in (("copied.pt", {"selected_on": "val"}, True), ("best.pt", {}, False)):
        path = _checkpoint(tmp_path / name, cfg, model=True, step=1, epoch=0, **state)
        assert main(["evaluate", "--checkpoint", str(path), "--no-lookalike", "--no-progress",
                     "--json", str(tmp_path / "m.json")]) == 0
        assert json.loads((tmp_path / "m.json").read_text())["selected_on_validation"] is selected, name


def test_similarity_passes_on_its_scenes_size_root_and_seed(tmp_path, monkeypatch, capsys):
    from rgsiam import ablate

    seen = {}
    monkeypatch.setattr(ablate, "similarity_rows", lambda **k: seen.update(k) or [])
    monkeypatch.setattr(ablate, "similarity_markdown", lambda rows: "the table")
    assert main(["similarity", "--scenes", "outdoor", "--size", "tiny", "--seed", "3", "--root", str(tmp_path),
                 "--no-progress"]) == 0
    assert seen == dict(scenes=["outdoor"], size="tiny", root=str(tmp_path), seed=3, progress=False)
    assert capsys.readouterr().out == "the table\n"


def test_bench_passes_every_flag_on_to_the_benchmarks(monkeypatch):
    from rgsiam import bench

    seen = []
    monkeypatch.setattr(bench, "main", lambda argv: seen.append(argv) or 0)
    argv = ["--preset", "tiny", "--repeats", "3", "--out", "x.md", "--device", "cpu", "--quick", "--no-paper",
            "--sweep", "--threads", "1", "2", "--also"]
    assert main(["bench", *argv]) == 0 and seen[-1] == argv  # a bare --also: no other preset
    assert main(["bench", "--also", "cpu"]) == 0 and seen[-1] == ["--preset", "cpu", "--repeats", "10", "--also", "cpu"]
    assert main(["bench"]) == 0 and seen[-1] == ["--preset", "cpu", "--repeats", "10"]


@pytest.mark.parametrize("argv, message", [
    (["train", "--preset", "tiny", "--set", "=3"], "--set takes KEY=VALUE, got '=3'"),
    (["ablate", "--preset", "tiny", "--shard=-1/2"], "--shard -1/2: need 0 <= i < n"),
    # a missing --root before anything else, so that --resume's note does not come first
    (["train", "--data", "7scenes", "--scene", "chess", "--resume", "--out", "/no/such/run"], "--root is required"),
    *[(["ablate", "--preset", "tiny", "--set", f"{field}=x"], f"--set {field}: the suite sets these")
      for field in ("data", "scene", "terms", "metric", "pairs", "seed")],
])
def test_bad_settings_are_refused_in_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_ablate_passes_its_folders_and_flags_to_the_suite_and_the_protocol(tmp_path, monkeypatch):
    """Each runs into its own default folder, replaces only with --replace, records the command that reruns it
    (none for a chosen --only), and renders each scene first as its runs will see it (with the overrides)."""
    import rgsiam.ablate as A
    import rgsiam.protocol as P

    seen, rendered = {}, []

    def fake(name):
        def run(**kw):
            seen[name] = kw
            kw["prepare"]()
            return {"runs": {}}
        return run

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(A, "run_suite", fake("suite"))
    monkeypatch.setattr(P, "run_protocol", fake("protocol"))
    monkeypatch.setattr(cli, "_render_first", lambda cfg, progress: rendered.append((cfg.scene, cfg.lr, progress)))
    base = ["ablate", "--preset", "tiny", "--scenes", "outdoor", "--out", "o", "--set", "lr=0.002"]
    assert main(base) == 0
    s = seen.pop("suite")
    assert (s["runs_dir"], s["replace"], s["only"], s["overrides"]) == ("runs/ablation", False, None, {"lr": 0.002})
    assert s["command"].startswith("python -m rgsiam ablate --preset tiny")
    assert rendered == [("outdoor", 0.002, True)]
    assert main(base + ["--protocol", "--replace", "--no-progress"]) == 0
    p = seen.pop("protocol")
    assert (p["runs_dir"], p["replace"], p["overrides"]) == ("runs/protocol", True, {"lr": 0.002})
    assert rendered[-1] == ("outdoor", 0.002, False) and seen == {}
    assert main(base + ["--replace", "--only", "G|-|next", "--runs", "r"]) == 0
    s = seen.pop("suite")
    assert (s["runs_dir"], s["replace"], s["only"], s["command"]) == ("r", True, ["G|-|next"], None)


@pytest.mark.parametrize("writes_best", [False, True])
def test_train_names_best_pt_only_where_the_run_wrote_one(tmp_path, monkeypatch, capsys, writes_best):
    """A run with a validation split whose medians were never finite writes no best.pt (rgsiam.train)."""
    split = dict(median_pos=1.0, median_rot=10.0)
    metrics = dict(split, n=4, steps=2, train_seconds=1.0, train=split, val=split, val_sequences=[2])

    def fit(cfg, out_dir, **k):
        out_dir.mkdir(parents=True)
        for name in ("last.pt", "best.pt") if writes_best else ("last.pt",):
            (out_dir / name).write_bytes(b"")
        return {"metrics": metrics}

    monkeypatch.setattr("rgsiam.train.fit", fit)
    monkeypatch.setattr(cli, "_render_first", lambda *a, **k: None)
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--out", str(out), "--no-progress"]) == 0
    said = capsys.readouterr().out.splitlines()[-1]
    best = "; best.pt: the validation-selected one" if writes_best else ""
    assert said == f"run folder: {out} (last.pt: the final model{best})"
