"""Small contracts (from a mutation review): Config takes resize == image_size, a weights file with extra tensors
is refused, cpu:0 is the CPU, the RNG state's round trip restores Python's random too, and the compact CNN's
convolutions start from Kaiming's fan-out init."""
import random

import numpy as np
import pytest
import torch

from rgsiam.config import Config
from rgsiam.model import CompactCNN, build_backbone
from rgsiam.rng import rng_state, set_rng_state
from rgsiam.runtime import resolve_device


def test_resize_equal_to_image_size_is_allowed():
    cfg = Config(image_size=32, resize=32)  # resize >= image_size: a crop of the whole resized image
    assert (cfg.image_size, cfg.resize) == (32, 32)


def test_a_weights_file_with_extra_tensors_is_refused(tmp_path):
    sd = CompactCNN().state_dict()
    sd["head.weight"] = torch.zeros(7, 256)  # e.g. a pretraining head saved with the backbone
    torch.save(sd, tmp_path / "w.pt")
    with pytest.raises(ValueError, match=r"unexpected \['head\.weight'\]"):
        build_backbone("compact", weights_path=tmp_path / "w.pt")


def test_cpu_0_is_the_cpu():
    assert resolve_device("cpu:0") == torch.device("cpu:0") and resolve_device("cpu:0").type == "cpu"


def test_rng_state_round_trip_restores_every_generator():
    s = rng_state()
    a = (torch.rand(3), np.random.rand(3), [random.random() for _ in range(3)], random.gauss(0, 1))
    set_rng_state(s)
    b = (torch.rand(3), np.random.rand(3), [random.random() for _ in range(3)], random.gauss(0, 1))
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2] and a[3] == b[3]


def test_compact_convolutions_are_kaiming_normal_with_fan_out():
    """rgsiam.model.CompactCNN's stated init (fan-out, ReLU gain): std sqrt(2 / (c_out k^2)) in every block, which
    fan-in would put 1.4-3.3 times higher (the square root of each block's c_out / c_in)."""
    from torch import nn

    torch.manual_seed(0)
    for conv in (m for m in CompactCNN().modules() if isinstance(m, nn.Conv2d)):
        fan_out = conv.out_channels * conv.kernel_size[0] * conv.kernel_size[1]
        assert conv.weight.std().item() == pytest.approx((2.0 / fan_out) ** 0.5, rel=0.1), conv


def test_a_cosine_schedule_of_no_steps_is_refused_in_one_line():
    from rgsiam.build import build_scheduler

    opt = torch.optim.Adam([torch.zeros(1, requires_grad=True)])
    with pytest.raises(ValueError, match="at least one step"):
        build_scheduler(Config(schedule="cosine"), opt, 0)


def test_a_real_datasets_root_that_is_a_file_is_refused(tmp_path):
    from rgsiam.build import check_root

    archive = tmp_path / "7scenes.zip"  # e.g. the download, not yet unpacked
    archive.write_text("")
    with pytest.raises(FileNotFoundError, match="is not a folder"):
        check_root(Config.preset("tiny", data="7scenes", scene="chess", root=str(archive)))


def test_build_loss_and_the_crop_cache_take_the_configured_values(monkeypatch):
    import rgsiam.features
    from rgsiam.build import build_crop_cache, build_loss

    loss = build_loss(Config.preset("tiny", metric="siamese", margin=0.25, alpha=3.0))
    assert (loss.margin, loss.alpha) == (0.25, 3.0)
    seen = {}
    monkeypatch.setattr(rgsiam.features, "CropFeatureCache", lambda train, stem, **kw: seen.update(kw) or "cache")
    cfg = Config.preset("tiny", freeze_blocks=2, stem_crops=3, seed=7)
    assert build_crop_cache(cfg, "stem", "train") == "cache"
    assert (seen["crops"], seen["seed"], seen["size"], seen["resize"]) == (3, 7, 32, 36)  # crops drawn from cfg.seed
    assert build_crop_cache(cfg.replace(stem_crops=0), "stem", "train") is None


def test_the_quick_demo_is_refused_for_the_tiny_preset():
    from rgsiam.demo import demo_config

    with pytest.raises(ValueError, match="--quick"):
        demo_config("tiny", quick=True)


def test_command_line_defaults_are_the_ones_the_help_names():
    from rgsiam.arguments import parse

    assert parse(["ablate"]).seeds == 3 and parse(["evaluate", "--checkpoint", "run"]).split == "test"
    assert parse(["train", "--val-sequences"]).val_sequences == []  # none given: no validation
    assert parse(["similarity"]).scenes == ["indoor", "outdoor"]


def test_a_fresh_run_has_no_best_yet():
    """Run.best starts at infinity, so the first finite validation median, however large, is the best so far."""
    import math

    from rgsiam.run import Run

    run = Run(Config.preset("tiny"), torch.device("cpu"), rank=0, world=1, out=None)
    assert run.best == math.inf and run.main and run.last_path is None and not run.stop_reached()
