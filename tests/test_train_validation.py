"""Validation in rgsiam.train.fit: held-out training sequences choose best.pt, the test split is evaluated once.

The tiny scene trains on sequences 1 and 2 and tests on 3; its default validation sequence is 2.
"""

import pytest
import torch

from rgsiam import build, train
from rgsiam import evaluate as E
from rgsiam.checkpoint import CheckpointError
from rgsiam.config import Config
from rgsiam.losses import RGSiamLoss


def tiny(**kw):
    kw.setdefault("device", "cpu")
    return Config.preset("tiny", **kw)


def _split_of(dataset) -> str:
    """"val" / "train" for a SequenceSubset, "test" for the official test split."""
    return getattr(dataset, "split", "?")


def test_splits_hold_out_whole_sequences_with_the_test_transform():
    s = build.build_splits(tiny())
    assert s.val_sequences == (2,) and set(s.train.seq) == {1} and set(s.val.seq) == {2}
    assert set(s.train_eval.seq) == {1} and s.train_eval.indices == s.train.indices
    assert set(s.test.seq) == {3} and _split_of(s.test) == "test"
    # validation and the training error use the test transform (deterministic centre crop), training does not
    assert torch.equal(s.val[0]["image"], s.val[0]["image"]) and torch.equal(s.train_eval[0]["image"],
                                                                            s.train_eval[0]["image"])
    assert s.train.base.transform is not s.val.base.transform and s.val.base is s.train_eval.base
    # the training transform draws its crop (and jitter) from torch's RNG: another seed, another image
    reads = []
    for seed in (0, 1, 0):
        torch.manual_seed(seed)
        reads.append(s.train[0]["image"])
    assert not torch.equal(reads[0], reads[1]) and torch.equal(reads[0], reads[2])
    none = build.build_splits(tiny(val_sequences=()))
    assert none.val is None and none.val_sequences == () and set(none.train.seq) == {1, 2}


def test_default_validation_is_empty_for_a_single_training_sequence():
    class OneSequence:
        split, seq, scene = "train", [4, 4, 4], "heads"

        def __len__(self):
            return 3

    assert build.validation_sequences(tiny(), OneSequence()) == ()
    assert build.validation_sequences(tiny(val_sequences=[4]), OneSequence()) == (4,)


@pytest.mark.parametrize("pairs", ["next", "random"])
def test_no_training_pair_crosses_into_validation(monkeypatch, pairs):
    """The training PairDataset is built on the training part: every image, reference and negative of every
    epoch is a frame of a training sequence."""
    import rgsiam.data as D

    built = []

    class Spy(D.PairDataset):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            built.append(self)

    monkeypatch.setattr(D, "PairDataset", Spy)
    train.fit(tiny(max_steps=1, eval_every=0, pairs=pairs, metric="triplet"), progress=False)
    (p,) = built
    base = p.base.base  # the whole official train split under the SequenceSubset
    for epoch in range(3):
        p.set_epoch(epoch)
        used = set(p.base.indices) | {p.base.indices[int(r)] for r in p.ref_index}
        used |= {p.base.indices[int(n)] for n in p.neg_index}
        assert {base.seq[i] for i in used} == {1}


def test_best_is_chosen_on_validation_and_test_is_evaluated_once(tmp_path, monkeypatch):
    """Validation medians 0.9, 0.2, 0.5 at epochs 1, 2, 3 (made up over the real evaluation): best.pt is epoch 2.
    The test split is evaluated exactly once, on the final model, after the last optimiser step."""
    calls, fake_val = [], iter([0.9, 0.2, 0.5])
    real = E.evaluate
    steps = {"n": 0}
    orig_forward = RGSiamLoss.forward

    def counting_forward(self, *a):
        steps["n"] += 1
        return orig_forward(self, *a)

    def spy(model, dataset, **kw):
        ev = real(model, dataset, **kw)
        calls.append((_split_of(dataset), steps["n"]))
        if _split_of(dataset) == "val":
            ev["median_pos"] = next(fake_val)
        elif _split_of(dataset) == "test":
            ev["median_pos"] = 0.0  # a test error better than any validation: it must choose nothing
        return ev

    monkeypatch.setattr(E, "evaluate", spy)
    monkeypatch.setattr(RGSiamLoss, "forward", counting_forward)
    r = train.fit(tiny(epochs=3, eval_every=1), out_dir=tmp_path, progress=False)
    evals = r["history"]["evals"]
    assert [e["median_pos"] for e in evals] == [0.9, 0.2, 0.5] and {e["split"] for e in evals} == {"val"}
    best = torch.load(tmp_path / "best.pt", weights_only=True)
    assert best["step"] == evals[1]["step"] and best["best"] == 0.2 and best["epoch"] == 2
    n = r["metrics"]["steps"]
    assert [c for c in calls if c[0] == "test"] == [("test", n)]
    assert calls[-2:] == [("test", n), ("train", n)] and r["metrics"]["median_pos"] == 0.0
    assert r["metrics"]["val"]["median_pos"] == 0.5  # the final model, not the best one
    # best.pt holds the weights of epoch 2, not the final ones: those of a run stopped at that step (training is
    # bit-reproducible, evaluations run under fork_rng, and max_steps cuts the cosine schedule without
    # compressing it, so the stopped run is the beginning of this one)
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    assert last["step"] == n > best["step"]
    assert any(not torch.equal(v, last["model"][k]) for k, v in best["model"].items())
    monkeypatch.undo()
    cut = train.fit(tiny(epochs=3, eval_every=1, max_steps=best["step"]), progress=False)
    assert cut["metrics"]["steps"] == best["step"]
    cut_state = cut["model"].state_dict()
    assert best["model"].keys() == cut_state.keys()
    for k, v in best["model"].items():
        assert torch.equal(v, cut_state[k]), k
    for k, v in cut["loss_fn"].state_dict().items():  # the learned weights s_x, s_q too
        assert torch.equal(v, best["loss_fn"][k]), k
    monkeypatch.setattr(E, "evaluate", spy)
    # resuming the finished run evaluates nothing again and reports the same metrics
    calls.clear()
    again = train.fit(tiny(epochs=3, eval_every=1), out_dir=tmp_path, resume=True, progress=False)
    assert calls == [] and again["metrics"] == r["metrics"] and again["evaluation"] is None
    kept = torch.load(tmp_path / "best.pt", weights_only=True)  # the final evaluation was not the best
    assert kept["step"] == best["step"] and all(torch.equal(v, kept["model"][k]) for k, v in best["model"].items())


def test_a_run_whose_validation_was_never_finite_writes_no_best_even_when_resumed(tmp_path, monkeypatch):
    """A validation median of inf (a NaN prediction, ``nan="inf"``) never beats the start, so no best.pt, and
    resuming the finished run does not write one either."""
    real = E.evaluate

    def spy(model, dataset, **kw):
        ev = real(model, dataset, **kw)
        if _split_of(dataset) == "val":
            ev["median_pos"] = float("inf")
        return ev

    monkeypatch.setattr(E, "evaluate", spy)
    cfg = tiny(epochs=1, eval_every=1)  # one evaluation, at the end
    assert len(train.fit(cfg, out_dir=tmp_path, progress=False)["history"]["evals"]) == 1
    assert not (tmp_path / "best.pt").exists()
    train.fit(cfg, out_dir=tmp_path, resume=True, progress=False)
    assert not (tmp_path / "best.pt").exists()


@pytest.mark.parametrize("stale", [False, True])
@pytest.mark.parametrize("earlier_best", [False, True])
def test_a_ctrl_c_inside_the_best_write_is_redone_on_resume(tmp_path, monkeypatch, earlier_best, stale):
    """A Ctrl-C while best.pt is written, after its evaluation is recorded: last.pt keeps the record, and the
    resumed run writes best.pt for that step (there was none, or an older one) instead of losing the choice.
    ``stale``: the Ctrl-C came between recording the evaluation and updating the best (last.pt's ``best`` is
    the old one); the record decides."""
    import rgsiam.checkpoint as C

    fake_val = iter([0.9, 0.2, 0.5, 0.7] if earlier_best else [0.2, 0.5, 0.7])
    real_eval, real_save = E.evaluate, C.atomic_torch_save
    cut = {"at": 2 if earlier_best else 1, "n": 0}

    def spy(model, dataset, **kw):
        ev = real_eval(model, dataset, **kw)
        if _split_of(dataset) == "val":
            ev["median_pos"] = next(fake_val)
        return ev

    def flaky(obj, path):
        if path.name == "best.pt":
            cut["n"] += 1
            if cut["n"] == cut["at"]:
                raise KeyboardInterrupt  # the Ctrl-C lands inside the write
        return real_save(obj, path)

    monkeypatch.setattr(E, "evaluate", spy)
    monkeypatch.setattr(C, "atomic_torch_save", flaky)
    cfg = tiny(epochs=4 if earlier_best else 3, eval_every=1)
    with pytest.raises(KeyboardInterrupt):
        train.fit(cfg, out_dir=tmp_path, progress=False)
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    chosen = last["history"]["evals"][-1]
    assert last["best"] == 0.2 and chosen["median_pos"] == 0.2 and last["step"] == chosen["step"]
    assert (tmp_path / "best.pt").exists() == earlier_best
    if stale:
        torch.save({**last, "best": 0.9 if earlier_best else float("inf")}, tmp_path / "last.pt")
    r = train.fit(cfg, out_dir=tmp_path, resume=True, progress=False)
    best = torch.load(tmp_path / "best.pt", weights_only=True)
    assert best["step"] == chosen["step"] and best["best"] == 0.2
    assert [e["median_pos"] for e in r["history"]["evals"]][-2:] == [0.5, 0.7]


def test_without_validation_there_is_no_best_and_no_periodic_evaluation(tmp_path, monkeypatch):
    calls = []
    real = E.evaluate
    monkeypatch.setattr(E, "evaluate", lambda model, ds, **kw: calls.append(_split_of(ds)) or real(model, ds, **kw))
    r = train.fit(tiny(epochs=2, eval_every=1, val_sequences=()), out_dir=tmp_path, progress=False)
    assert r["history"]["evals"] == [] and not (tmp_path / "best.pt").exists()
    assert calls == ["test", "train"] and r["metrics"]["val"] is None and r["metrics"]["val_sequences"] == []
    assert r["metrics"]["train"]["n"] == 80  # both training sequences


@pytest.mark.parametrize("seqs, message", [
    ((3,), r"validation sequence\(s\) \[3\] not in the training split .*\[3\] is a test sequence"),
    ((7,), r"validation sequence\(s\) \[7\] not in the training split .*training sequences are \[1, 2\]"),
    ((1, 2), r"holding out every training sequence \[1, 2\] leaves nothing to train on"),
])
def test_bad_validation_sequences_give_one_line(seqs, message):
    with pytest.raises(ValueError, match=message) as err:
        train.fit(tiny(val_sequences=seqs), progress=False)
    assert "\n" not in str(err.value)


def test_resume_refuses_other_validation_sequences(tmp_path):
    train.fit(tiny(max_steps=2, eval_every=0), out_dir=tmp_path, progress=False)
    with pytest.raises(CheckpointError, match=r"val_sequences: checkpoint None, this run \[\]"):
        train.fit(tiny(max_steps=3, eval_every=0, val_sequences=()), out_dir=tmp_path, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="schedule: checkpoint 'cosine', this run 'constant'"):
        train.fit(tiny(max_steps=3, eval_every=0, schedule="constant"), out_dir=tmp_path, resume=True,
                  progress=False)


def test_config_val_sequences_round_trip_and_errors():
    import json

    for v in (None, (), (5,), (2, 5)):
        c = Config(val_sequences=v)
        assert Config.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert Config(val_sequences=[5, 2, 5]).val_sequences == (2, 5)
    for bad in ("5", 5, [1.5], [True]):
        with pytest.raises(ValueError, match="val_sequences must be a list of sequence numbers"):
            Config(val_sequences=bad)
    with pytest.raises(ValueError, match="schedule must be one of constant, cosine"):
        Config(schedule="step")


def test_freeze_blocks_keeps_weights_and_batchnorm_statistics_fixed():
    """Two frozen blocks of the shipped pretrained compact backbone: after training steps and evaluations
    (which put the model back in train mode) their weights and BatchNorm running statistics are still the
    shipped ones; the rest of the network moved; Adam holds only the trainable parameters."""
    from rgsiam.model import SiameseNet

    cfg = tiny(epochs=2, eval_every=1, pretrained=True, freeze_blocks=2)
    shipped = SiameseNet(backbone="compact", pretrained=True).backbone.features.state_dict()
    r = train.fit(cfg, progress=False)
    after = r["model"].backbone.features.state_dict()
    frozen = [k for k in shipped if int(k.split(".")[0]) < 6]  # blocks 0, 1: layers 0-5
    assert any("running_mean" in k for k in frozen) and len(frozen) < len(shipped)
    for k in shipped:
        assert torch.equal(shipped[k], after[k]) is (k in frozen), k
    opt = train.build_optimizer(cfg, r["model"], r["loss_fn"])
    n_train = sum(p.requires_grad for p in r["model"].parameters())
    assert len(opt.param_groups[0]["params"]) == n_train < len(list(r["model"].parameters()))
    for bad, message in (({"freeze_blocks": 5}, "freeze_blocks must be in 0..4"),
                         ({"freeze_blocks": 1, "backbone": "resnet18"}, "freeze_blocks needs backbone='compact'")):
        with pytest.raises(ValueError, match=message):
            tiny(**bad)
