"""benchmarks/demo_levers.py: the selection rule on validation medians, and the demo adopting what it chose."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("demo_levers", ROOT / "benchmarks" / "demo_levers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rec(name, over, seed, val, test=0.1, date="2026-12-18 17:00 UTC"):
    s = lambda p: {"pos": p, "rot": 5.0}  # noqa: E731
    return {"name": name, "overrides": over, "seed": seed, "train": s(0.1), "val": s(val), "test": s(test),
            "val_curve": [[5, val + 0.1], [10, val]], "train_seconds": 10.0, "wall_seconds": 11.0, "date": date}


def test_choose_reads_validation_only_and_needs_every_seed():
    m = _module()
    ref = [_rec("ref", {}, s, 0.60) for s in (0, 1)]
    # an accuracy lever must beat the reference on every seed it ran; test numbers never matter
    wins = [_rec("a", {"pool": 2}, 0, 0.55, test=9.0), _rec("a1", {"pool": 2}, 1, 0.58, test=9.0)]
    loses_one = [_rec("b", {"jitter": 0.2}, 0, 0.50, test=0.01), _rec("b1", {"jitter": 0.2}, 1, 0.61, test=0.01)]
    assert m.choose(ref + wins + loses_one) == {"pool": 2}
    assert m.choose(ref + loses_one) == {}
    # of two winners the lower mean validation error; a seed without a reference run does not count
    better = [_rec("c", {"dropout": 0.5}, 0, 0.40)]
    orphan = [_rec("d", {"hidden": 64}, 7, 0.01)]
    assert m.choose(ref + wins + better + orphan) == {"dropout": 0.5}
    # a speed lever: within SPEED_SLACK of the reference on every seed, and added to the accuracy choice
    slow_ok = [_rec("f", {"freeze_blocks": 1}, 0, 0.60 + m.SPEED_SLACK - 0.01)]
    too_bad = [_rec("g", {"freeze_blocks": 1}, 1, 0.60 + m.SPEED_SLACK + 0.01)]
    assert m.choose(ref + wins + slow_ok) == {"pool": 2, "freeze_blocks": 1}
    assert m.choose(ref + slow_ok + too_bad) == {}
    # a diagnostic run with other loss terms chooses nothing, however good
    assert m.choose(ref + [_rec("G", {"terms": "G"}, 0, 0.01)]) == {}


def test_report_and_records_round_trip(tmp_path):
    m = _module()
    for r in (_rec("ref", {}, 0, 0.6, date="2026-12-18 17:00 UTC"), _rec("a", {"pool": 2}, 0, 0.5, date="2026-12-18 17:10 UTC")):
        (tmp_path / f"{r['name']}.json").write_text(json.dumps(r))
    text = m.report(tmp_path)
    assert text.index("| ref |") < text.index("| a |") and "pool=2" in text and "0.500 m" in text
    assert text.rstrip().endswith("{'pool': 2}.")
    rows = [_rec("r0", {}, 0, 0.5, test=0.4), _rec("r1", {}, 1, 0.8, test=0.5),
            _rec("p0", {"pool": 2}, 0, 0.25, test=0.4), _rec("p1", {"pool": 2}, 1, 0.4, test=0.6)]
    table = m.paired_markdown(rows)
    assert "| pool=2 | val | 0, 1 | 0.500, 0.500 | 0.500 ± 0.000 | [0.500, 0.500] |" in table
    assert any(line.startswith("| pool=2 | test | 0, 1 | 1.000, 1.200 | 1.100 ± 0.141 |") for line in table)
    assert m.paired_markdown(rows[:3]) == []  # one seed: no ratio table
    assert m._value("2") == 2 and m._value("0.2") == 0.2 and m._value("true") is True and m._value("md") == "md"


def test_demo_adopts_what_the_committed_runs_chose():
    """The demo's levers are the rule's choice on the committed records (benchmarks/demo_levers_runs/), so a
    change of the demo without the runs behind it fails here."""
    from rgsiam.cli import DEMO_LEVERS, demo_config

    m = _module()
    records = m.load()
    assert len(records) >= 3 and any(not r["overrides"] for r in records)
    assert m.choose(records) == DEMO_LEVERS
    cfg = demo_config("cpu")
    assert all(getattr(cfg, k) == v for k, v in DEMO_LEVERS.items())
