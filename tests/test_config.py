"""Config dataclass and presets (rgsiam.config)."""

import json

import pytest

from rgsiam.config import PRESETS, RUNTIME_FIELDS, Config


def test_paper_preset_is_the_papers_setup():
    c = Config.preset("paper")
    assert (c.backbone, c.pretrained, c.resize, c.image_size) == ("resnet50", True, 256, 224)
    assert c.betas == (0.9, 0.999) and c.weight_decay == 1e-5 and c.lr == 1e-5 and c.batch_size == 32
    assert (c.s_x, c.s_q, c.alpha, c.dropout, c.hidden) == (0.0, -3.0, 10.0, 0.2, 1024)
    assert (c.pairs, c.terms, c.metric) == ("next", "G+C+R+M", "md")


@pytest.mark.parametrize("name", ["cpu", "tiny"])
def test_small_presets_keep_losses_and_optimiser(name):
    c, p = Config.preset(name), Config.preset("paper")
    for k in ("terms", "metric", "alpha", "s_x", "s_q", "betas", "weight_decay", "dropout", "pairs", "hidden"):
        assert getattr(c, k) == getattr(p, k), k
    assert c.data == "synthetic" and c.scene_size == name and c.image_size <= 96 and c.pretrained


def test_overrides_and_errors():
    c = Config.preset("tiny", terms="c+g", epochs=3)
    assert c.terms == "G+C" and c.epochs == 3 and c.preset == "tiny"  # canonical order, upper case
    with pytest.raises(ValueError, match="unknown config field"):
        Config.preset("tiny", learning_rate=1)
    with pytest.raises(ValueError, match="unknown preset"):
        Config.preset("huge")
    with pytest.raises(ValueError, match="backbone"):
        Config.preset("tiny", backbone="vgg")
    with pytest.raises(ValueError, match="scene"):
        Config.preset("tiny", scene="chess")  # synthetic scenes are indoor/outdoor
    with pytest.raises(ValueError, match="terms"):
        Config.preset("tiny", terms="M")
    with pytest.raises(ValueError, match="resize"):
        Config.preset("tiny", resize=16)
    with pytest.raises(ValueError, match="pool"):
        Config.preset("tiny", pool=0)
    with pytest.raises(ValueError, match="pool"):
        Config.preset("paper", pool=2)  # a ResNet pools globally
    with pytest.raises(ValueError, match="larger than the compact CNN's last feature map"):
        Config.preset("tiny", pool=3)  # 32 px crops end in a 2x2 map
    assert Config.preset("tiny", pool=2).pool == 2 and Config.preset("cpu", pool=4).pool == 4
    with pytest.raises(ValueError, match="jitter"):
        Config.preset("tiny", jitter=1.5)
    assert Config.preset("cpu").pool == 1 and Config.preset("cpu").jitter == 0.0  # the committed numbers' settings


def test_json_round_trip(tmp_path):
    c = Config.preset("cpu", seed=3, max_steps=7)
    path = c.to_json(tmp_path / "run" / "config.json")
    d = json.loads(path.read_text())
    assert d["betas"] == [0.9, 0.999] and d["preset"] == "cpu"
    assert Config.from_json(path) == c
    d["colour"] = "red"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="colour"):
        Config.from_json(path)
    assert not list(tmp_path.glob("run/*.tmp"))


def test_diff_ignores_runtime_fields():
    a = Config.preset("tiny")
    assert a.diff(a.replace(epochs=99, device="cpu", num_workers=2)) == {}
    assert set(a.diff(a.replace(backbone="resnet18", lr=0.1))) == {"backbone", "lr"}
    assert "backbone" not in RUNTIME_FIELDS and "epochs" in RUNTIME_FIELDS
    assert set(a.diff(Config.preset("cpu"))) >= {"preset", "scene_size", "image_size"}


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_survives_json(name):
    c = Config.preset(name)
    assert Config.from_dict(json.loads(json.dumps(c.to_dict()))) == c  # JSON lists and ints come back typed


@pytest.mark.parametrize("field, value, message", [
    ("lr", "abc", "lr must be a finite number; got 'abc'"), ("epochs", 2.5, "epochs must be a whole number"),
    ("epochs", True, "epochs must be a whole number"), ("dropout", float("nan"), "dropout must be a finite"),
    ("betas", 0.9, "betas must be two numbers"), ("cache", "yes", "cache must be true or false"),
    ("max_steps", "x", "max_steps must be a whole number or None"), ("root", 3, "root must be a string or None"),
    ("channels_last", 1, "channels_last must be true or false or None"), ("scene_params", [1], "a dict")])
def test_types_come_from_the_field_annotations(field, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        Config(**{field: value})


def test_values_are_coerced_to_the_field_types():
    c = Config(epochs=3.0, lr=1, betas=[0.5, 0.9], max_steps=None, scene_params=None)
    assert (c.epochs, type(c.epochs), c.lr, type(c.lr), c.betas, c.scene_params) == (3, int, 1.0, float, (0.5, 0.9), {})


def test_config_is_a_leaf_module():
    import subprocess
    import sys

    code = "import sys, rgsiam.config; print(sorted(m for m in sys.modules if m.startswith(('rgsiam', 'torch'))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['rgsiam', 'rgsiam.config']"


def test_preset_function_and_field():
    from rgsiam.config import preset

    assert Config.preset is preset and preset("cpu").preset == "cpu" and Config().preset == "custom"
    assert Config.preset("tiny", preset="mine").preset == "mine"  # an override of the name itself


def test_plain_config_defaults():
    c = Config()
    assert c.preset == "custom" and c.channels_last is None and c.scene_params == {}
    assert Config.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("seed", [-1, 2**32])
def test_a_seed_numpy_cannot_take_is_refused_naming_the_field(seed):
    with pytest.raises(ValueError, match=rf"seed must be in 0..2\*\*32 - 1; got {seed}"):
        Config(seed=seed)
    assert Config(seed=0).seed == 0 and Config(seed=2**32 - 1).seed == 2**32 - 1


def test_scene_params_are_refused_with_real_data_but_an_old_stored_config_still_loads():
    with pytest.raises(ValueError, match="scene_params shapes a rendered synthetic scene"):
        Config(data="7scenes", scene="chess", scene_params={"frames": 3})
    stored = Config(data="7scenes", scene="chess").to_dict()
    stored["scene_params"] = {"frames": 3}  # written before the refusal existed
    with pytest.warns(UserWarning, match="ignoring scene_params"):
        cfg = Config.from_dict(stored)
    assert cfg.scene_params == {} and cfg.scene == "chess"


def test_atomic_write_text_gives_the_mode_a_plain_write_gives(tmp_path):
    import os
    import stat

    from rgsiam.config import atomic_write_text

    umask = os.umask(0)
    os.umask(umask)
    new = tmp_path / "new.json"
    atomic_write_text(new, "{}")
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~umask  # not mkstemp's 0o600
    private = tmp_path / "private.json"
    private.write_text("old")
    private.chmod(0o600)
    atomic_write_text(private, "new")
    assert stat.S_IMODE(private.stat().st_mode) == 0o600 and private.read_text() == "new"  # its own mode kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.json", "private.json"]  # no temporary left


def test_check_output_file_refuses_before_long_work(tmp_path, monkeypatch):
    import os

    from rgsiam.config import check_output_file

    assert check_output_file(tmp_path / "a" / "b" / "r.md", "--out") == tmp_path / "a" / "b" / "r.md"
    assert (tmp_path / "a" / "b").is_dir()
    with pytest.raises(IsADirectoryError, match="--out .* is a folder"):
        check_output_file(tmp_path / "a", "--out")
    (tmp_path / "last.pt").write_text("a checkpoint")
    with pytest.raises(ValueError, match="last.pt: the file it writes must end in .json"):
        check_output_file(tmp_path / "last.pt", "--json", ".json")
    assert (tmp_path / "last.pt").read_text() == "a checkpoint"
    assert check_output_file(tmp_path / "R.MD", "--out", ".md") == tmp_path / "R.MD"
    (tmp_path / "f").write_text("")
    with pytest.raises(NotADirectoryError, match="f is a file, not a folder"):
        check_output_file(tmp_path / "f" / "r.md", "--json")
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(PermissionError, match="--out .*: cannot write there"):
        check_output_file(tmp_path / "r.md", "--out")
