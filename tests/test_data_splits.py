"""Validation split: whole training sequences held out, official train/test untouched, no pair crosses."""

import numpy as np
import pytest
import torch

from rgsiam.data import PairDataset, SyntheticScene, small_transforms
from rgsiam.data.splits import SYNTHETIC_VALIDATION, SequenceSubset, default_validation, holdout_sequences
from rgsiam.data.synthetic import PRESETS

# four sequences, test 3: training sequences 1, 2, 4 (each 6 frames), rendered in about a second
FOUR = dict(width=32, height=24, frames=6, sequences=4, test_sequences=[3])


@pytest.fixture(scope="module", params=["indoor", "outdoor"])
def scene(request, tmp_path_factory):
    sc = SyntheticScene(request.param, "tiny", **FOUR)
    root = sc.ensure(tmp_path_factory.mktemp(request.param)).parent
    return sc, root


def test_holdout_keeps_whole_sequences_and_disjoint_frames(scene):
    sc, root = scene
    train = sc.dataset("train", root=root)
    assert sorted(set(train.seq)) == [1, 2, 4]
    fit, val = holdout_sequences(train, [4])
    assert isinstance(fit, SequenceSubset) and (fit.split, val.split) == ("train", "val")
    assert set(val.seq) == {4} and set(fit.seq) == {1, 2}
    assert len(fit) + len(val) == len(train) == 18 and len(val) == 6  # every frame of sequence 4, no other
    assert set(fit.paths).isdisjoint(val.paths) and sorted(fit.paths + val.paths) == sorted(train.paths)
    assert set(fit.indices).isdisjoint(val.indices)
    # rows and items are the base's, renumbered
    assert torch.equal(val.x, train.x[val.indices]) and torch.equal(val.q, train.q[val.indices])
    assert val.frame == [train.frame[i] for i in val.indices]
    it = val[2]
    assert it["index"] == 2 and it["base_index"] == val.indices[2] and it["path"] == train.paths[val.indices[2]]
    assert torch.equal(it["image"], train[val.indices[2]]["image"]) and torch.equal(val.image(2), train.image(val.indices[2]))
    with pytest.raises(IndexError):
        val[6]


def test_official_splits_untouched(scene):
    sc, root = scene
    before = sc.dataset("train", root=root)
    test = sc.dataset("test", root=root)
    fit, val = holdout_sequences(before, [2])
    again = sc.dataset("train", root=root)
    assert again.paths == before.paths and torch.equal(again.x, before.x) and len(before) == 18
    assert set(test.seq) == {3} and set(test.paths).isdisjoint(fit.paths + val.paths)


@pytest.mark.parametrize("strategy", ["next", "random"])
def test_no_pair_crosses_the_split(scene, strategy):
    sc, root = scene
    fit, val = holdout_sequences(sc.dataset("train", root=root, transform=small_transforms(16, False)), [1])
    for part in (fit, val):
        pairs = PairDataset(part, strategy, seed=3, with_negative=True)
        for epoch in range(3):
            pairs.set_epoch(epoch)
            ref, neg = pairs.ref_index.tolist(), pairs.neg_index.tolist()
            assert all(0 <= r < len(part) for r in ref + neg)  # indices into the part, not the base
            own = set(part.paths)
            assert {part.paths[r] for r in ref + neg} <= own
            if strategy == "next":
                assert all(part.seq[i] == part.seq[r] for i, r in enumerate(ref))
        it = pairs[1]
        r = it["ref_index"]
        assert it["index"] == 1 and torch.equal(it["x_ref"], part.x[r]) and torch.equal(it["image_ref"], part[r]["image"])


def test_clear_errors(scene):
    sc, root = scene
    train = sc.dataset("train", root=root)
    with pytest.raises(ValueError, match=r"\[3\] is a test sequence, never used for validation.*\[1, 2, 4\]"):
        holdout_sequences(train, [3])
    with pytest.raises(ValueError, match=r"\[7\] not in the training split.*training sequences are \[1, 2, 4\]"):
        holdout_sequences(train, [2, 7])
    with pytest.raises(ValueError, match="at least one"):
        holdout_sequences(train, [])
    for wrong in (["last"], "12", [4.7], [True], 4):  # "12" would hold out 1 and 2, 4.7 sequence 4, True 1
        with pytest.raises(ValueError, match="sequence numbers"):
            holdout_sequences(train, wrong)
    assert holdout_sequences(train, np.array([4]))[1].seq == [4] * len(holdout_sequences(train, [4])[1])
    assert holdout_sequences(train, torch.tensor([4]))[1].seq == holdout_sequences(train, [4])[1].seq
    for wrong in ([np.bool_(True)], torch.tensor([True]), [torch.tensor(4.0)]):
        with pytest.raises(ValueError, match="sequence numbers"):
            holdout_sequences(train, wrong)
    with pytest.raises(ValueError, match="nothing to train on"):
        holdout_sequences(train, [1, 2, 4])
    with pytest.raises(ValueError, match="official 'train' split.*'test'"):
        holdout_sequences(sc.dataset("test", root=root), [3])
    with pytest.raises(ValueError, match="official 'train' split"):
        default_validation(sc.dataset("test", root=root))


def test_default_validation(scene):
    sc, root = scene
    train = sc.dataset("train", root=root)
    assert default_validation(train) == (4,)
    # the presets: cpu trains on 1, 2, 4, 5 (test 3, 6) and holds out 5; tiny trains on 1, 2 (test 3), holds out 2
    assert SYNTHETIC_VALIDATION == {("indoor", "cpu"): (5,), ("indoor", "tiny"): (2,),
                                    ("outdoor", "cpu"): (5,), ("outdoor", "tiny"): (2,)}
    assert set(SYNTHETIC_VALIDATION) == set(PRESETS)
    tiny = SyntheticScene(sc.kind, "tiny").dataset("train")
    assert default_validation(tiny) == SYNTHETIC_VALIDATION[(sc.kind, "tiny")]
    fit, val = holdout_sequences(tiny, default_validation(tiny))
    assert set(fit.seq) == {1} and set(val.seq) == {2}
    # a single training sequence (7-Scenes heads): no default, a clear error
    with pytest.raises(ValueError, match=r"single training sequence \[1\].*final model"):
        default_validation(fit)


def test_preload_shares_the_base_cache(scene):
    sc, root = scene
    train = sc.dataset("train", root=root, cache=True)
    _, val = holdout_sequences(train, [2])
    assert val.preload() is val and set(train._cache) == set(val.indices)
    with pytest.raises(ValueError, match="cache=True"):
        holdout_sequences(sc.dataset("train", root=root), [2])[1].preload()


def test_build_splits_and_scene_checks_render_and_read_under_the_given_root(tmp_path, monkeypatch):
    # --root used to be ignored after scene.ensure(cfg.root): dataset(split) without root rendered a second
    # copy under default_root() and read from there
    from pathlib import Path

    from rgsiam.build import build_splits
    from rgsiam.config import Config
    from rgsiam.evaluate import mean_pose_baseline
    from rgsiam.scene_checks import mean_pose_rows

    default, given = tmp_path / "default", tmp_path / "given"
    monkeypatch.setenv("RGSIAM_DATA", str(default))
    cfg = Config.preset("tiny", device="cpu", root=str(given), scene_params=dict(FOUR))
    splits = build_splits(cfg)
    assert not default.exists()
    scene_dir = given / SyntheticScene(cfg.scene, cfg.scene_size, **FOUR).name
    for part in (splits.train, splits.val, splits.test, splits.train_eval):
        assert Path(part.scene_dir) == scene_dir
    # the training split read twice (training crops, evaluation) holds one decoded copy of its images
    assert splits.train.base._cache is splits.train_eval.base._cache is splits.val.base._cache
    assert splits.test.transform is not splits.train.base.transform
    # the scene checks take the runs' scene_params: the same small scene, already under `given`
    rows = mean_pose_rows((cfg.scene,), size="tiny", root=given, scene_params=dict(FOUR))
    assert not default.exists() and set(rows) == {cfg.scene} and rows[cfg.scene]["scene_params"] == FOUR
    # the baseline is the mean pose of the frames the runs train on: the validation sequence held out
    row = rows[cfg.scene]
    assert row["val_sequences"] is None and row["held_out"] == list(splits.val_sequences) and splits.val_sequences
    assert (row["median_pos"], row["median_rot"]) == mean_pose_baseline(splits.train, splits.test)
    assert (row["median_pos"], row["median_rot"]) != mean_pose_baseline(splits.train.base, splits.test)
    every = mean_pose_rows((cfg.scene,), size="tiny", root=given, scene_params=dict(FOUR), val_sequences=())
    assert every[cfg.scene]["held_out"] == [] and every[cfg.scene]["median_pos"] == mean_pose_baseline(
        splits.train.base, splits.test)[0]
    assert sorted(p.name for p in given.iterdir() if not p.name.startswith(".")) == [scene_dir.name]


def test_the_api_contract_names_are_exported_from_rgsiam_data():
    import rgsiam.data as D

    # docs/design.md's API contract lists these under rgsiam.data
    for name in ("SevenScenes", "Cambridge", "SyntheticScene", "PairDataset", "paper_transforms", "small_transforms",
                 "IMAGENET_MEAN", "IMAGENET_STD", "holdout_sequences", "default_validation", "SYNTHETIC_VALIDATION",
                 "SequenceSubset"):
        assert name in D.__all__ and hasattr(D, name)
    assert D.SYNTHETIC_VALIDATION is SYNTHETIC_VALIDATION
