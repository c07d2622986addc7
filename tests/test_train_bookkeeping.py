"""Behaviour found untested by a mutation review of rgsiam/train (each test fails on a planted mistake there)."""

import pytest
import torch

import rgsiam.data as D
from rgsiam.config import Config
from rgsiam.train import fit


def test_fit_draws_its_random_pairs_from_cfg_seed(monkeypatch):
    made, real = [], D.PairDataset

    class Spy(real):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            made.append(self)

    monkeypatch.setattr(D, "PairDataset", Spy)
    cfg = Config.preset("tiny", device="cpu", pairs="random", seed=7, max_steps=1, epochs=1)
    r = fit(cfg, progress=False)
    monkeypatch.undo()
    part = r["splits"].train
    want, other = real(part, strategy="random", seed=7), real(part, strategy="random", seed=0)
    assert not torch.equal(want.ref_index, other.ref_index)  # the seed matters on this split
    made[0].set_epoch(0)
    assert torch.equal(made[0].ref_index, want.ref_index)


def test_resuming_a_finished_run_at_its_own_limit_says_nothing(tmp_path, capsys):
    cfg = Config.preset("tiny", device="cpu", max_steps=3, eval_every=0)
    fit(cfg, out_dir=tmp_path, progress=False)
    capsys.readouterr()
    r = fit(cfg, out_dir=tmp_path, resume=True, progress=False)
    assert r["metrics"]["steps"] == 3
    assert "already trained" not in capsys.readouterr().err


def test_redo_best_keeps_the_first_of_equal_validations(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from rgsiam import train

    saved = []
    monkeypatch.setattr(train, "_save", lambda run, path, **kw: saved.append(run.step))
    run = SimpleNamespace(out=tmp_path, step=4, best=float("inf"),
                          history={"evals": [{"step": 2, "median_pos": 0.5}, {"step": 4, "median_pos": 0.5}]})
    train._redo_best(run)
    assert saved == [] and run.best == 0.5  # step 2's evaluation is best.pt (strict <): step 4 is not written


def test_the_final_validation_is_not_part_of_train_seconds(monkeypatch):
    import time as real_time
    from types import SimpleNamespace

    from rgsiam import train

    clock = {"offset": 0.0}
    monkeypatch.setattr(train, "time", SimpleNamespace(perf_counter=lambda: real_time.perf_counter() + clock["offset"]))
    real_summary = train._summary

    def slow_summary(run, dataset):  # every evaluation "takes" 1000 s of the fake clock
        clock["offset"] += 1000.0
        return real_summary(run, dataset)

    monkeypatch.setattr(train, "_summary", slow_summary)
    r = fit(Config.preset("tiny", device="cpu", epochs=2, eval_every=1), progress=False)
    assert len(r["history"]["evals"]) == 2  # after epoch 1 (periodic) and the final one (in _finish)
    assert 1000 <= r["metrics"]["train_seconds"] < 2000  # only the periodic validation is in the training loop


def test_an_epoch_that_trains_nothing_and_does_not_end_fails_instead_of_hanging(monkeypatch):
    """A mistake in the epoch bookkeeping (say, an epoch ending only past its last step) must not loop forever."""
    from rgsiam import train

    monkeypatch.setattr(train, "_epoch_loader", lambda run: iter(()))  # no batch left, and the epoch not done
    with pytest.raises(RuntimeError, match="epoch 0 trained no step and did not end"):
        fit(Config.preset("tiny", device="cpu", epochs=2), progress=False)
