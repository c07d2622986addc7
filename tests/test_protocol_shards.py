"""Behaviour found untested by a mutation review of rgsiam/protocol (each test fails on a planted mistake there)."""

import pytest

import rgsiam.ablate as ablate
import rgsiam.protocol as P
from rgsiam.protocol import Protocol, protocol_jobs, run_protocol


def test_a_protocol_naming_the_similarity_table_for_seeds_is_refused():
    with pytest.raises(ValueError, match="unknown tables"):
        protocol_jobs(["indoor"], Protocol(seeds={"loss": 1, "similarity": 3}))


@pytest.mark.parametrize("shard, records", [((0, 2), False), ((1, 2), True), ((0, 1), True)])
def test_only_the_last_shard_records_the_scene_checks(tmp_path, monkeypatch, shard, records):
    small = Protocol(stage_a=({"pretrained": False, "lr": 1e-3},), stage_b=({"alpha": 10.0},), seeds={"loss": 1})
    calls = []
    monkeypatch.setattr(P, "_check_validation", lambda *a: None)
    monkeypatch.setattr(P, "_wait_for", lambda path, stage, scenes, grid, *a: {k: dict(grid[0]) for k in scenes})
    monkeypatch.setattr(ablate, "train_items", lambda *a, **k: None)
    monkeypatch.setattr(ablate, "write_report", lambda *a, **k: None)
    monkeypatch.setattr(ablate, "record_scene_checks", lambda *a, **k: calls.append(a))
    run_protocol("tiny", scenes=["indoor"], out=tmp_path / "out", runs_dir=tmp_path / "runs", progress=False,
                 shard=shard, overrides={"max_steps": 1}, protocol=small)
    assert bool(calls) == records


def test_the_shards_split_each_selection_stage_between_them(tmp_path, monkeypatch):
    two = Protocol(stage_a=({"pretrained": False, "lr": 1e-3}, {"pretrained": False, "lr": 2e-3}),
                   stage_b=({"alpha": 10.0}, {"alpha": 100.0}), seeds={"loss": 1})
    taken = {}
    monkeypatch.setattr(P, "_check_validation", lambda *a: None)
    monkeypatch.setattr(P, "_wait_for", lambda path, stage, scenes, grid, *a: {k: dict(grid[0]) for k in scenes})
    monkeypatch.setattr(ablate, "write_report", lambda *a, **k: None)
    monkeypatch.setattr(ablate, "record_scene_checks", lambda *a, **k: None)

    def spy(results, path, items, runs_dir, progress, label, **kw):
        stage = label.split()[1]
        taken.setdefault(stage, []).extend(key for key, _, _ in items)

    monkeypatch.setattr(ablate, "train_items", spy)
    for i in range(2):
        run_protocol("tiny", scenes=["indoor", "outdoor"], out=tmp_path / "out", runs_dir=tmp_path / "runs",
                     progress=False, shard=(i, 2), overrides={"max_steps": 1}, protocol=two)
    for stage in ("A", "B"):
        keys = taken[stage]
        assert len(keys) == len(set(keys)) == 4, (stage, keys)  # every run once, by one shard
        assert {k.split("/")[1] for k in keys} == {"indoor", "outdoor"}
