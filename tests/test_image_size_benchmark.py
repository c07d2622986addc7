"""benchmarks/image_size.py: the scaled demo settings, its markdown row and its command line."""

import pytest
from benchmark_script import assert_refused, load

from rgsiam.demo import DEMO_LEVERS, demo_config


def _module():
    return load("image_size")


def test_side_64_is_the_demo_itself():
    cfg, demo = demo_config("cpu", **_module().scaled(64)), demo_config("cpu")
    assert cfg.to_dict() == demo.to_dict()


def test_side_48_keeps_the_demo_proportions_and_the_rest_of_its_scene():
    over = _module().scaled(48)
    assert over["image_size"] == 48 and over["resize"] == 54
    assert over["scene_params"] == {**DEMO_LEVERS["scene_params"], "width": 72, "height": 54}
    cfg = demo_config("cpu", **over)
    # the crop may move (72 - 48) / 2 = 12 px of a 72 px width, as 16 of 96 at the demo's size
    assert (cfg.scene_params["width"] - cfg.image_size) / cfg.scene_params["width"] == pytest.approx((96 - 64) / 96)
    assert cfg.scene_params["sequences"] == 16 and cfg.freeze_blocks == 2 and cfg.stem_crops == 8


@pytest.mark.parametrize("side", [0, -8, 24, 44, 48.0, True])
def test_scaled_refuses_sides_that_are_not_multiples_of_8_from_32(side):
    with pytest.raises(ValueError, match="multiple of 8 and at least 32"):
        _module().scaled(side)


def test_row_gives_the_step_and_the_demo_steps_at_its_rate():
    m = _module()
    assert m.row({"side": 64, "render": 54.04, "cache": 16.1, "step": 0.0363, "steps": 10200}) == (
        "| 64 | 96x72 | 54.0 s | 16.1 s | 36.3 | 370 s |")
    # 10,200 x 0.0248 s = 253 s
    assert m.row({"side": 48, "render": 30.0, "cache": 9.96, "step": 0.0248, "steps": 10200}) == (
        "| 48 | 72x54 | 30.0 s | 10.0 s | 24.8 | 253 s |")


@pytest.mark.parametrize("argv", [["--sides", "44"], ["--sides", "64", "24"], ["--epochs", "0"], ["--threads", "0"]])
def test_command_line_refuses_bad_counts(monkeypatch, argv):
    assert_refused(monkeypatch, _module(), argv)
