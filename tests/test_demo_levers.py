"""benchmarks/demo_levers.py: the selection rule on validation medians, and the demo adopting what it chose."""

import json

import pytest
from benchmark_script import ROOT, load


def _module():
    return load("demo_levers")


def _rec(name, over, seed, val, test=0.1, date="2026-12-18 17:00 UTC", seconds=10.0):
    s = lambda p: {"pos": p, "rot": 5.0}  # noqa: E731
    return {"name": name, "overrides": over, "seed": seed, "train": s(0.1), "val": s(val), "test": s(test),
            "val_curve": [[5, val + 0.1], [10, val]], "train_seconds": seconds, "wall_seconds": seconds + 1,
            "date": date}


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
    # a speed lever: faster and within SPEED_SLACK of the reference on every seed
    fast_ok = [_rec("f", {"freeze_blocks": 1}, 0, 0.60 + m.SPEED_SLACK - 0.01, seconds=8.0)]
    fast_bad = [_rec("g", {"freeze_blocks": 1}, 1, 0.60 + m.SPEED_SLACK + 0.01, seconds=8.0)]
    slow_ok = [_rec("h", {"freeze_blocks": 2}, 0, 0.60, seconds=12.0)]
    assert m.choose(ref + fast_ok) == {"freeze_blocks": 1}
    assert m.choose(ref + fast_ok + fast_bad) == {}
    assert m.choose(ref + slow_ok) == {}  # not faster: no speed lever
    # an accuracy lever that passes wins alone: the combination was not run
    assert m.choose(ref + wins + fast_ok) == {"pool": 2}
    # a diagnostic run with other loss terms chooses nothing, however good
    assert m.choose(ref + [_rec("G", {"terms": "G"}, 0, 0.01)]) == {}
    # the winner is the lowest mean per-seed ratio, not the lowest mean of whatever seeds each ran
    ref3 = ref + [_rec("ref2", {}, 2, 0.30)]
    three = [_rec(f"p{s}", {"pool": 3}, s, v) for s, v in ((0, 0.30), (1, 0.30), (2, 0.10))]  # ratio 0.444, mean 0.233 m
    one = [_rec("j", {"jitter": 0.1}, 2, 0.20)]  # ratio 0.667 on one seed, mean 0.200 m
    assert m.choose(ref3 + three + one) == {"pool": 3}
    with pytest.raises(ValueError, match="two reference runs of seed 0"):
        m.choose(ref + [_rec("again", {}, 0, 0.5)])


def test_a_speed_lever_is_checked_against_the_lever_it_speeds_up():
    m = _module()
    ref = [_rec("ref", {}, s, 0.60) for s in (0, 1)]
    acc = {"freeze_blocks": 1, "scene_params": {"sequences": 8}}  # an accuracy lever that carries a speed field
    won = [_rec(f"w{s}", acc, s, 0.40, seconds=20.0) for s in (0, 1)]
    assert m.choose(ref + won) == acc  # a speed field does not make it a speed lever
    f2 = dict(acc, freeze_blocks=2)
    close = [_rec(f"c{s}", f2, s, 0.40 + m.SPEED_SLACK - 0.01, seconds=15.0) for s in (0, 1)]
    assert m.choose(ref + won + close) == f2  # within the slack of the winner (not the reference), faster
    far = [_rec("x0", f2, 0, 0.40 + m.SPEED_SLACK - 0.01, seconds=15.0),
           _rec("x1", f2, 1, 0.40 + m.SPEED_SLACK + 0.01, seconds=15.0)]
    assert m.choose(ref + won + far) == acc  # one seed beyond the slack
    slow = [_rec(f"s{s}", f2, s, 0.45, seconds=25.0) for s in (0, 1)]
    assert m.choose(ref + won + slow) == acc  # not faster, and a worse accuracy lever than the winner
    better = [_rec(f"b{s}", f2, s, 0.30, seconds=25.0) for s in (0, 1)]
    assert m.choose(ref + won + better) == f2  # slower but better on validation: it wins as an accuracy lever
    orphan = [_rec("o2", f2, 2, 0.40, seconds=15.0)]
    assert m.choose(ref + won + orphan) == acc  # no winner run of that seed to compare with
    # the speed lever of another base (here the reference) is not combined with the winner, even when it is
    # faster than the winner and within its slack
    other = [_rec(f"r{s}", {"freeze_blocks": 3}, s, 0.42, seconds=5.0) for s in (0, 1)]
    assert m.choose(ref + won + other) == acc
    # of two speed levers that pass, the lower mean ratio of training seconds
    f3 = dict(acc, freeze_blocks=3)
    faster = [_rec(f"t{s}", f3, s, 0.40 + m.SPEED_SLACK - 0.01, seconds=10.0) for s in (0, 1)]
    assert m.choose(ref + won + close + faster) == f3 == m.choose(ref + won + faster + close)
    # a diagnostic (other terms) is never a speed lever either
    diag = [_rec(f"d{s}", dict(f2, terms="G"), s, 0.40, seconds=1.0) for s in (0, 1)]
    assert m.choose(ref + won + diag) == acc


def test_round10_speed_rule_reads_validation_against_its_base_on_every_seed():
    m = _module()
    base_over = m.ROUND10_BASE
    base = [_rec(f"b{s}", base_over, s, 0.30, seconds=100.0) for s in (0, 1)]
    f3 = {**base_over, "freeze_blocks": 3}
    e30 = {**base_over, "freeze_blocks": 3, "epochs": 30}
    limit = 0.30 * (1 + m.ROUND10_SLACK)
    ok3 = [_rec(f"h{s}", f3, s, limit - 0.001, seconds=70.0, test=9.0) for s in (0, 1)]
    assert m.choose_speed(base) == base_over  # nothing else ran: the base stands
    assert m.choose_speed(base + ok3) == f3
    far = [_rec("h0", f3, 0, limit - 0.001, seconds=70.0), _rec("h1", f3, 1, limit + 0.001, seconds=70.0)]
    assert m.choose_speed(base + far) == base_over  # one seed beyond the slack
    slow = [_rec(f"s{s}", f3, s, 0.20, seconds=100.0) for s in (0, 1)]
    assert m.choose_speed(base + slow) == base_over  # better but not faster: no speed lever
    faster = [_rec(f"j{s}", e30, s, limit - 0.0005, seconds=40.0) for s in (0, 1)]  # worse than ok3, in slack
    assert m.choose_speed(base + ok3 + faster) == e30 == m.choose_speed(base + faster + ok3)  # fewest seconds
    orphan = [_rec("o", {**base_over, "freeze_blocks": 4}, 5, 0.1, seconds=1.0)]
    assert m.choose_speed(base + ok3 + orphan) == f3  # no base run of its seed
    diag = [_rec(f"g{s}", {**f3, "terms": "G"}, s, 0.1, seconds=1.0) for s in (0, 1)]
    assert m.choose_speed(base + ok3 + diag) == f3  # changes more than speed fields: chooses nothing
    with pytest.raises(ValueError, match="two reference runs"):
        m.choose_speed(base + [_rec("again", base_over, 0, 0.3)])


def test_round11_rules_read_validation_against_the_base_and_the_quick_demo_on_every_seed(tmp_path):
    m = _module()
    base, quick = m.ROUND11_BASE, m.ROUND11_QUICK
    sparse = {**base, "scene_params": {"width": 96, "height": 72, "sequences": 16, "train_stride": 4,
                                       "dense_sequences": [5]}}
    wider = {**base, "scene_params": {**sparse["scene_params"], "sequences": 29, "train_stride": 8}}
    rows = [_rec(f"b{s}", base, s, 0.30, seconds=600.0) for s in (0, 1)]
    rows += [_rec(f"q{s}", quick, s, 0.42, seconds=100.0) for s in (0, 1)]
    assert m.choose_speed(rows, base, m.ROUND11_SPEED) == base  # the quick demo is a lever, far beyond 1.09
    assert m.choose_quick(rows) == []  # nothing else ran: the quick demo stands
    close = [_rec(f"l{s}", sparse, s, 0.30 * 1.09 - 0.001, seconds=150.0, test=9.0) for s in (0, 1)]
    assert m.choose_speed(rows + close, base, m.ROUND11_SPEED) == sparse  # a scene lever is a speed lever here
    assert m.choose_speed(rows + close, base) == base  # round 10's fields: a scene change chooses nothing
    better = [_rec(f"m{s}", wider, s, v, seconds=150.0) for s, v in ((0, 0.35), (1, 0.36))]
    assert m.choose_quick(rows + close + better) == [sparse, wider]  # lowest mean ratio to the quick demo first
    mixed = [_rec("m0", wider, 0, 0.35), _rec("m1", wider, 1, 0.43)]  # above the quick demo on seed 1
    assert m.choose_quick(rows + mixed) == []
    orphan = [_rec("m5", wider, 5, 0.1)]  # no quick run of its seed
    assert m.choose_quick(rows + better[:1] + orphan) == []
    diag = [_rec(f"g{s}", {**sparse, "terms": "G"}, s, 0.1) for s in (0, 1)]
    assert m.choose_quick(rows + diag) == []
    lr = {**quick, "lr": 4e-3, "batch_size": 128}  # round 12: the lr and the batch may change too
    fast = [_rec(f"n{s}", lr, s, 0.40) for s in (0, 1)]
    assert m.choose_quick(rows + fast) == [lr] and m.choose_quick(rows + fast, fields=m.ROUND11_SPEED) == []
    assert m.choose_speed(rows + fast, base, m.ROUND11_SPEED) == base  # not the demo's fields
    with pytest.raises(ValueError, match="two reference runs"):
        m.choose_quick(rows + [_rec("again", quick, 0, 0.4)])
    for r in rows + close:
        (tmp_path / f"{r['name']}.json").write_text(json.dumps(r))
    text = m.report(tmp_path, base, m.ROUND11_SPEED)
    assert "| l0 | scene: sequences=16, train_stride=4, dense_sequences=[5] | 0 |" in text
    assert f"over scene_params, epochs): {sparse}." in text and f"best first: {[sparse]}." in text


def test_round13_lr_rule_needs_every_seed_below_the_base():
    m = _module()
    base = m.ROUND11_BASE
    rows = [_rec(f"b{s}", base, s, 0.27) for s in (0, 1)]
    hi = {**base, "lr": 4e-3}
    assert m.choose_lr(rows) is None
    assert m.choose_lr(rows + [_rec(f"h{s}", hi, s, 0.26, test=9.0) for s in (0, 1)]) == 4e-3
    assert m.choose_lr(rows + [_rec("h0", hi, 0, 0.26), _rec("h1", hi, 1, 0.27)]) is None  # not below on seed 1
    assert m.choose_lr(rows + [_rec("h5", hi, 5, 0.1)]) is None  # no base run of its seed
    other = {**hi, "epochs": 30}  # changes more than the lr: not this rule's lever
    assert m.choose_lr(rows + [_rec(f"o{s}", other, s, 0.1) for s in (0, 1)]) is None
    lo = {**base, "lr": 3e-3}
    both = [_rec(f"h{s}", hi, s, 0.26) for s in (0, 1)] + [_rec(f"l{s}", lo, s, 0.25) for s in (0, 1)]
    assert m.choose_lr(rows + both) == 3e-3  # the lower mean ratio


def test_round10_report_labels_what_each_run_changes(tmp_path):
    m = _module()
    f4 = {**m.ROUND10_BASE, "freeze_blocks": 4}
    rows = [_rec("b0", m.ROUND10_BASE, 0, 0.30, seconds=100.0), _rec("b1", m.ROUND10_BASE, 1, 0.30, seconds=100.0),
            _rec("i0", f4, 0, 0.31, seconds=50.0), _rec("i1", f4, 1, 0.30, seconds=40.0)]
    for r in rows:
        (tmp_path / f"{r['name']}.json").write_text(json.dumps(r))
    text = m.report(tmp_path, m.ROUND10_BASE)
    assert "| b0 | (round 9's demo) | 0 |" in text and "| i0 | freeze_blocks=4 | 0 |" in text
    assert "| freeze_blocks=4 | train_seconds | 0, 1 | 0.500, 0.400 | 0.450 ± 0.071 |" in text
    assert text.rstrip().endswith(f"(`choose_speed`): {f4}.")
    short = {k: v for k, v in m.ROUND10_BASE.items() if k != "epochs"}  # a lever that leaves epochs at 30
    assert m.label(m._changes(short, m.ROUND10_BASE)) == "epochs=default"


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


def test_label_shows_what_a_scene_override_changes():
    m = _module()
    assert m.label({"pool": 2, "jitter": 0.2}) == "pool=2, jitter=0.2"
    scene = {"scene_params": {"width": 96, "height": 72, "sequences": 8}, "val_sequences": [5]}
    assert m.label(scene) == "scene: sequences=8, val_sequences=[5]"
    assert m.label({"scene_params": {"width": 96, "height": 72}}) == "scene: as the demo"
    assert m.label({"scene_params": {"frames": 100}}) == "scene: frames=100, width default, height default"


def test_demo_adopts_what_the_committed_runs_chose():
    """The demo's levers are the rule's choice on the committed records (benchmarks/demo_levers_runs/), so a
    change of the demo without the runs behind it fails here."""
    from rgsiam.demo import DEMO_LEVERS, DEMO_QUICK, demo_config

    m = _module()
    records = m.load()
    assert len(records) >= 3 and any(not r["overrides"] for r in records)
    before13 = {k: v for k, v in DEMO_LEVERS.items() if k != "lr"}  # the levers before round 13's lr
    assert m.choose(records) == m.ROUND10_BASE == before13  # rounds 1-9 chose round 10's base
    for folder in (m.ROUND10, m.ROUND10_AMD):  # round 10, one folder per machine: no speed lever passed
        assert len(m.load(folder)) >= 2
        assert m.choose_speed(m.load(folder)) == before13
    r11 = m.load(m.ROUND11)  # rounds 11-12: no sparser scene; the quick demo took lr 4e-3
    assert len(r11) >= 6 and m.choose_speed(r11, m.ROUND11_BASE, m.ROUND11_SPEED) == before13
    assert m.choose_lr(r11) == DEMO_LEVERS["lr"] == 4e-3  # round 13: the demo took it too
    # round 12's rule ranked lr 4e-3 first on validation, and its fresh-clone demo --quick took 1 min 57 s at the
    # second timing (demo_levers.md, round 12 amendment): the quick demo took it
    assert m.choose_quick(m.quick_records(r11)) == [DEMO_QUICK] and {**m.ROUND11_QUICK, "lr": 4e-3} == DEMO_QUICK
    assert len(m.quick_records(r11)) == len(r11) - 3  # round 13's three runs are the default demo's levers
    for seed, name in enumerate(("r13-lr4e-3", "r13-lr4e-3-s1", "r13-lr4e-3-s2")):  # the demo is round 13's runs
        assert demo_config("cpu", seed=seed).to_dict() == json.loads((m.ROUND11 / f"{name}.json").read_text())["config"]
    cfg = demo_config("cpu").to_dict()  # JSON types, as in the records
    assert all(cfg[k] == v for k, v in DEMO_LEVERS.items())


def test_run_trains_the_demo_as_it_stood_plus_overrides(tmp_path):
    """The reference run is the demo without DEMO_LEVERS (they are reset to DEMO_BASE's or the cpu preset's values); the record
    holds the whole Config, and an existing record is not overwritten."""
    from rgsiam.config import Config
    from rgsiam.demo import DEMO_BASE, DEMO_LEVERS, demo_config

    m = _module()
    seen = []

    def fake_fit(cfg, out_dir=None, progress=True):
        seen.append(cfg)
        s = {"median_pos": 0.5, "median_rot": 9.0}
        return {"metrics": {**s, "train": s, "val": s, "train_seconds": 1.0}, "history": {"evals": []}}

    rec = m.run("ref", {}, 3, 1, tmp_path, fit=fake_fit)
    cpu = Config.preset("cpu")
    before = Config.preset("cpu", seed=3, **DEMO_BASE)  # the demo without its levers
    assert DEMO_LEVERS and seen[0] == before
    assert set(seen[0].diff(demo_config("cpu", seed=3), ignore=())) == set(DEMO_LEVERS)
    assert Config.from_dict(rec["config"]) == seen[0] and rec["seed"] == 3 and len(rec["commit"]) >= 7
    m.run("pool", {"pool": 2}, 3, 1, tmp_path, fit=fake_fit)
    assert seen[1].pool == 2 and seen[1].freeze_blocks == cpu.freeze_blocks
    with pytest.raises(FileExistsError):
        m.run("ref", {}, 3, 1, tmp_path, fit=fake_fit)


def test_the_committed_report_is_the_records():
    """benchmarks/demo_levers.md quotes the table that --report prints from the committed records."""
    m = _module()
    text = (ROOT / "benchmarks" / "demo_levers.md").read_text()
    lines = m.report(m.OUT).splitlines()
    for folder in (m.ROUND10, m.ROUND10_AMD):
        lines += m.report(folder, m.ROUND10_BASE).splitlines()
    lines += m.report(m.ROUND11, m.ROUND11_BASE, m.ROUND11_SPEED).splitlines()
    for line in lines:
        if line.startswith("|"):
            assert line in text, line


def test_round10_command_line_reports_its_folder_with_its_rule(capsys):
    m = _module()
    assert m.main(["--round10", "--report"]) == 0
    text = capsys.readouterr().out
    assert "| base | (round 9's demo) |" in text and "base-amd" not in text and "(`choose_speed`)" in text
    assert m.main(["--round10", "--out", str(m.ROUND10_AMD), "--report"]) == 0
    assert "| base-amd | (round 9's demo) |" in capsys.readouterr().out


def test_round11_command_line_reports_its_folder_with_both_rules(capsys, tmp_path):
    m = _module()
    assert m.main(["--round11", "--out", str(tmp_path), "--report"]) == 0
    text = capsys.readouterr().out
    assert "(`choose_speed` over scene_params, epochs)" in text and "(`choose_quick`, rounds 11-12), best first: none." in text
    assert "Round 13's rule (`choose_lr`): lr unchanged." in text
    with pytest.raises(SystemExit):
        m.main(["--round10", "--round11", "--report"])


def test_the_quick_demo_is_the_committed_r12_lr_runs():
    """demo --quick trains exactly the configuration of the committed records r12-lr4e-3 (round 12, seeds 0-2),
    whose validation and test medians the --quick help and the README quote; round 11's quick runs are it at
    lr 2e-3."""
    import json

    from rgsiam.demo import demo_config

    m = _module()
    for seed, name in enumerate(("r12-lr4e-3", "r12-lr4e-3-s1", "r12-lr4e-3-s2")):
        rec = json.loads((m.ROUND11 / f"{name}.json").read_text())
        assert demo_config("cpu", quick=True, seed=seed).to_dict() == rec["config"]
        assert 0.38 < rec["val"]["pos"] < 0.40 and 0.48 < rec["test"]["pos"] < 0.52
        before = json.loads((m.ROUND11 / f"{name.replace('r12-lr4e-3', 'quick')}.json").read_text())["config"]
        assert demo_config("cpu", quick=True, seed=seed, lr=2e-3).to_dict() == before
    with pytest.raises(ValueError, match="--quick shortens the cpu demo"):
        demo_config("tiny", quick=True)


def test_set_given_twice_adds_up_and_a_key_twice_is_refused(monkeypatch, tmp_path, capsys):
    """argparse kept only the last --set: a run would have been recorded without its first overrides."""
    mod = _module()
    seen = []
    monkeypatch.setattr(mod, "run", lambda name, over, seed, threads, out: seen.append(over) or
                        {"name": name, "train": {}, "val": {}, "test": {}, "train_seconds": 0})
    assert mod.main(["--name", "x", "--out", str(tmp_path), "--set", "pool=2", "--set", "jitter=0.2"]) == 0
    assert seen == [{"pool": 2, "jitter": 0.2}]
    with pytest.raises(SystemExit) as e:
        mod.main(["--name", "y", "--out", str(tmp_path), "--set", "pool=2", "--set", "pool=3"])
    assert e.value.code == 2 and "--set pool given twice" in capsys.readouterr().err and len(seen) == 1
