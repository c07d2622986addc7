"""The ablation protocol (rgsiam.protocol, rgsiam.evidence, rgsiam.protocol_report): which runs, how settings are
chosen, the statistics and the per-run evidence. The end-to-end run uses the tiny preset cut to one step."""

import json
import math
import shlex
from types import SimpleNamespace

import pytest
import torch

from rgsiam import evidence, protocol_report
from rgsiam.config import Config
from rgsiam.protocol import PROTOCOL, Protocol, choose, protocol_jobs, run_protocol, selection_id
from rgsiam.suite import FULL, GCR, Run, run_id


def test_the_protocol_has_the_runs_of_protocol_md():
    jobs = protocol_jobs(["indoor", "outdoor"])
    assert len(jobs) == len(set(jobs)) == 70  # 4 configs x 2 scenes x 5 seeds + 5 x 2 x 3
    seeds = {}
    for _, r, s in jobs:
        seeds[r] = max(seeds.get(r, -1), s)
    assert {r for r, s in seeds.items() if s == 4} == {Run("G"), Run("G+C"), GCR, FULL}
    assert all(s == 2 for r, s in seeds.items() if r not in (Run("G"), Run("G+C"), GCR, FULL))
    assert len(PROTOCOL.stage_a) == 6 and len(PROTOCOL.stage_b) == 2 and PROTOCOL.selection_seed not in range(5)
    assert {(r, s) for _, r, s in jobs[:12]} == {(r, s) for r in (Run("G"), FULL) for s in range(3)}  # change 1
    with pytest.raises(ValueError, match="unknown tables"):
        protocol_jobs(["indoor"], Protocol(seeds={"losses": 2}))


def _sel(stage, kind, vals, test=None):
    """A selection.json: validation medians ``vals``; ``test`` (optional) the record's own top-level
    ``median_pos``, the test-split median that a selection run also stores."""
    runs = {selection_id(stage, kind, s): {"val": {"median_pos": v}} for s, v in vals}
    for s, t in test or ():
        runs[selection_id(stage, kind, s)]["median_pos"] = t
    return {"runs": runs}


def test_choose_takes_the_lowest_validation_error_and_the_earlier_entry_on_a_tie():
    grid = [{"lr": 1e-3}, {"lr": 2e-3}, {"lr": 5e-4}]
    assert choose(_sel("A", "indoor", zip(grid, [0.6, 0.5, 0.7])), "A", "indoor", grid) == {"lr": 2e-3}
    # 0.5004 and 0.5001 are both 0.500 to the millimetre: a tie, which the earlier entry wins although the later
    # one is lower before rounding
    assert choose(_sel("A", "indoor", zip(grid, [0.5004, 0.5001, 0.7])), "A", "indoor", grid) == {"lr": 1e-3}
    # one millimetre apart is no tie: the later, lower one wins
    assert choose(_sel("A", "indoor", zip(grid, [0.5014, 0.5001, 0.7])), "A", "indoor", grid) == {"lr": 2e-3}
    # the test-split median of a record is never looked at: lr 5e-4 has by far the lowest test error
    sel = _sel("A", "indoor", zip(grid, [0.6, 0.5, 0.7]), test=zip(grid, [0.9, 0.8, 0.1]))
    assert choose(sel, "A", "indoor", grid) == {"lr": 2e-3}
    assert choose(_sel("A", "indoor", zip(grid[:2], [0.6, 0.5])), "A", "indoor", grid) is None  # one missing
    assert selection_id("A", "outdoor", {"pretrained": True, "lr": 5e-4}) == "A/outdoor/lr0.0005-pretrained"


def test_t_interval_by_hand():
    m, sd, lo, hi = protocol_report.t_interval([1.0, 2.0, 3.0])
    # Student's t with 2 dof has CDF 1/2 + t / (2 sqrt(2 + t^2)): at 0.975, t / sqrt(2 + t^2) = 0.95, so
    # t = 0.95 sqrt(2 / (1 - 0.95^2)) = 4.3027; the half-width is t * std / sqrt(n), std = 1
    half = 0.95 * math.sqrt(2 / (1 - 0.95**2)) / math.sqrt(3)
    assert (m, sd) == (2.0, 1.0) and lo == pytest.approx(2 - half) and hi == pytest.approx(2 + half)
    assert math.isnan(protocol_report.t_interval([0.9])[2])


def test_paired_ratios_pair_by_seed_and_split():
    def rec(pos, look, val):
        return {"median_pos": pos, "median_rot": 10.0, "val": {"median_pos": val, "median_rot": 1.0},
                "evidence": {"lookalike": {"median_pos": look, "median_rot": 5.0}}}

    runs = {run_id("indoor", FULL, 0): rec(0.8, 1.0, 0.5), run_id("indoor", Run("G"), 0): rec(1.0, 2.0, 0.25),
            run_id("indoor", FULL, 1): rec(0.9, 1.0, 0.5)}  # seed 1 has no G: not paired
    res = {"runs": runs}
    assert protocol_report.paired(res, "indoor", FULL, Run("G")) == ([0], [0.8])
    assert protocol_report.paired(res, "indoor", FULL, Run("G"), "lookalike") == ([0], [0.5])
    assert protocol_report.paired(res, "indoor", FULL, Run("G"), "val") == ([0], [2.0])
    rows = protocol_report.ratio_rows(res, "indoor")
    assert rows[0][:3] == ["full / G", "all", "1"] and rows[0][6] == "one seed"
    assert protocol_report._verdict(0.7, 0.9, 3) == "helps" and protocol_report._verdict(1.1, 1.3, 3) == "hurts"
    assert protocol_report._verdict(0.9, 1.1, 3) == "cannot tell"
    # an interval that reaches 1 does not exclude it: neither "helps" nor "hurts"
    assert protocol_report._verdict(0.5, 1.0, 3) == protocol_report._verdict(1.0, 1.2, 3) == "cannot tell"
    zero_g = {"runs": {**runs, run_id("indoor", Run("G"), 0): rec(0.0, 2.0, 0.25)}}
    assert protocol_report.paired(zero_g, "indoor", FULL, Run("G")) == ([], [])  # a zero denominator: no ratio
    nan = float("nan")
    assert protocol_report._verdict(nan, nan, 1) == "one seed" and protocol_report._verdict(nan, nan, 3) == "not finite"
    runs_inf = {**runs, **{k.replace("seed0", "seed1"): v for k, v in runs.items()}}
    runs_inf[run_id("indoor", FULL, 1)] = {**runs_inf[run_id("indoor", FULL, 1)], "median_pos": float("inf")}
    rows = protocol_report.ratio_rows({"runs": runs_inf}, "indoor")
    assert rows[0][:3] == ["full / G", "all", "2"] and rows[0][6] == "not finite"


def test_loss_shares_are_means_over_the_steps():
    """The share of a part is the mean of its per-step shares (three steps, so the median would differ)."""
    steps = [{"L_x": 1.0, "L_Cx": v} for v in (0.1, 0.2, 0.9)]
    assert evidence.loss_shares(steps) == pytest.approx({"L_Cx": 0.4})


def test_loss_shares_and_the_active_share():
    steps = [{"L_x": 2.0, "L_Gx": 1.0, "L_Cx": 0.5, "L_Rx": 0.5, "L_metric": 0.0},
             {"L_x": 4.0, "L_Gx": 3.0, "L_Cx": 1.0, "L_Rx": 0.0, "L_metric": 0.2}]
    assert evidence.loss_shares(steps) == pytest.approx({"L_Gx": 0.625, "L_Cx": 0.25, "L_Rx": 0.125})
    assert evidence.active_share(steps) == 0.5
    assert evidence.active_share([{"L_x": 1.0}]) is None and evidence.loss_shares([]) == {}


class _FeatModel(torch.nn.Module):
    """feat = the first pixel's value repeated: features chosen by the test."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))

    def forward(self, img):
        return SimpleNamespace(feat=img[:, :1, 0, 0].repeat(1, 2))


class _Frames(list):
    """A list of items with the pose-dataset attributes feature_margins reads."""

    def __init__(self, items, **attrs):
        super().__init__(items)
        self.__dict__.update(attrs)


def test_feature_margins_by_hand():
    # one sequence of 3 frames, next pairs 0->1, 1->2, 2->1; same orientation, positions 0, 1, 3 m on x
    feats = [0.0, 3.0, 3.5]
    x, q = torch.tensor([[0.0, 0, 0], [1, 0, 0], [3, 0, 0]]), torch.tensor([[1.0, 0, 0, 0]] * 3)
    items = [{"image": torch.full((3, 4, 4), f), "x": x[i], "q": q[i]} for i, f in enumerate(feats)]
    test = _Frames(items, x=x, q=q, seq=[1, 1, 1], frame=[0, 1, 2])  # lists, as the loaders hold them
    fm = evidence.feature_margins(_FeatModel(), test, alpha=10.0)
    # d = |3-0|*sqrt2, |3.5-3|*sqrt2, 0.5*sqrt2; margins 1, 2, 2 -> below: 0.71 < 2 twice
    assert fm["below_margin"] == pytest.approx(2 / 3)
    assert fm["median_d"] == pytest.approx(0.5 * math.sqrt(2)) and fm["median_margin"] == pytest.approx(2.0)
    model = _FeatModel()
    model.frozen = torch.nn.BatchNorm1d(2)  # a frozen stem's BatchNorm inside a training model
    model.train()
    model.frozen.eval()
    evidence.feature_margins(model, test, alpha=10.0)
    assert model.training and not model.frozen.training  # each module's own mode back


def test_feature_margins_weigh_the_orientation_by_alpha():
    """Two frames 1 m and 90 degrees apart (about z): the margin is d_x + alpha d_q with d_q = ||q - q_ref||."""
    c = math.cos(math.radians(45))
    x, q = torch.tensor([[0.0, 0, 0], [1, 0, 0]]), torch.tensor([[1.0, 0, 0, 0], [c, 0, 0, c]])
    items = [{"image": torch.zeros(3, 4, 4), "x": x[i], "q": q[i]} for i in range(2)]
    test = _Frames(items, x=x, q=q, seq=[1, 1], frame=[0, 1])
    d_q = math.sqrt((1 - c) ** 2 + c ** 2)  # 0.7654
    for alpha in (10.0, 100.0):
        fm = evidence.feature_margins(_FeatModel(), test, alpha=alpha)
        assert fm["median_margin"] == pytest.approx(1 + alpha * d_q, rel=1e-6)


def test_run_evidence_reads_the_training_frames_unaugmented_and_keys_the_mask_by_split(monkeypatch):
    """The look-alike mask compares the test frames with the training part as evaluated (centre crops,
    ``splits.train_eval``), not as trained on (random crops), and is memoised per validation split: two runs on
    one scene with other validation sequences must not share a mask."""
    seen = []
    monkeypatch.setattr(evidence, "lookalike_mask", lambda kind, train, test, key: seen.append((train, key)) or
                        torch.tensor([True, False]))
    monkeypatch.setattr(evidence, "feature_margins", lambda model, test, alpha: {})
    cfg = Config.preset("tiny")
    result = {"config": cfg, "model": None, "history": {"steps": []},
              "evaluation": {"pos": torch.ones(2), "rot": torch.ones(2)}}
    for val in ((2,), (1,)):
        splits = SimpleNamespace(train="augmented", train_eval="centre crops", test=[0, 1], val_sequences=val)
        ev = evidence.run_evidence(result, splits)
    assert [t for t, _ in seen] == ["centre crops"] * 2 and seen[0][1] != seen[1][1]
    assert (ev["lookalike_share"], ev["n_lookalike"]) == (0.5, 1)  # one of the two test frames


def test_compact_history_means_per_epoch():
    hist = {"steps": [{"epoch": 0, "L_x": 1.0, "L_metric": 0.0}, {"epoch": 0, "L_x": 3.0, "L_metric": 1.0},
                      {"epoch": 1, "L_x": 0.5}],
            "evals": [{"epoch": 1, "median_pos": 0.123456789, "median_rot": 3.0, "split": "val"}]}
    c = evidence.compact_history(hist)
    assert c["epochs"][0] == {"epoch": 1, "steps": 2, "L_x": 2.0, "L_metric": 0.5, "metric_active": 0.5}
    assert c["epochs"][1] == {"epoch": 2, "steps": 1, "L_x": 0.5}
    assert c["evals"] == [{"epoch": 1, "median_pos": 0.12346, "median_rot": 3.0}]


SMALL = Protocol(stage_a=({"pretrained": False, "lr": 1e-3}, {"pretrained": False, "lr": 2e-3}),
                 stage_b=({"alpha": 10.0},), seeds={"loss": 1})


def test_run_protocol_end_to_end(tmp_path, monkeypatch):
    out = tmp_path / "out"
    searched = []  # what each look-alike search compared the test frames with
    real_mask = evidence.lookalike_mask

    def recording_mask(kind, train, test, key):
        searched.append((train, test))
        return real_mask(kind, train, test, key)

    monkeypatch.setattr(evidence, "lookalike_mask", recording_mask)
    res = run_protocol("tiny", scenes=["indoor"], out=out, runs_dir=tmp_path / "runs", root=None,
                       progress=False, overrides={"max_steps": 1}, protocol=SMALL, scene_checks=False)
    assert not any(res.get(k) for k in ("baseline", "aliasing", "similarity"))  # left out: the run below adds them
    sel = json.loads((out / "selection.json").read_text())
    vals = {r["setting"]["lr"]: r["val"]["median_pos"] for r in sel["runs"].values() if r["stage"] == "A"}
    chosen = res["meta"]["protocol"]["chosen"]["indoor"]
    assert chosen["lr"] == min(vals, key=lambda lr: (round(vals[lr], 3), lr != 1e-3)) and chosen["alpha"] == 10.0
    assert set(res["runs"]) == {run_id("indoor", r, 0) for r in (Run("G"), Run("G+C"), GCR, FULL)}
    for rid, rec in res["runs"].items():
        assert rec["config"]["lr"] == chosen["lr"] and rec["config"]["seed"] == 0
        assert 0 <= rec["evidence"]["lookalike_share"] <= 1 and "feature_margins" in rec["evidence"]
        assert json.loads((out / "histories" / f"{rid}.json").read_text())["epochs"]
    assert searched
    for train, test in searched:  # the training part: no validation or test sequence
        seqs = {int(v) for v in train.seq}
        assert not seqs & {int(v) for v in test.seq} and not seqs & {2}  # the tiny scene validates on sequence 2
    assert res["runs"][run_id("indoor", FULL, 0)]["evidence"]["metric_active"] is not None
    md = (out / "ablation.md").read_text()
    assert "## Paired ratios" in md and "## Mechanism" in md and "chosen pretrained=False" in md
    n = len(protocol_jobs(["indoor"], SMALL))  # the progress line counts the jobs of the protocol that ran
    assert f"Stage C: {n} of the protocol's {n} runs" in md and "Not run yet" not in md
    before = (out / "ablation.json").read_text()
    run_protocol("tiny", scenes=["indoor"], out=out, runs_dir=tmp_path / "runs", root=None, progress=False,
                 overrides={"max_steps": 1}, protocol=SMALL)  # resumed: nothing is trained again
    resumed = json.loads((out / "ablation.json").read_text())
    assert resumed["runs"] == json.loads(before)["runs"]
    assert all("indoor" in resumed.get(k, {}) for k in ("baseline", "aliasing", "similarity"))
    # the report's "Written by" is this run's command, not the committed cpu suite's
    command = f"python -m rgsiam ablate --protocol --preset tiny --out {shlex.quote(str(out))} --scenes indoor"
    assert resumed["meta"]["command"] == command + " --set max_steps=1"  # --out too: another folder than results
    assert f"Written by `{command}" in (out / "ablation.md").read_text()
    # a rebuild elsewhere, with nothing to train, keeps the training machine's description
    import rgsiam.ablate as ablate_module

    import rgsiam.protocol as protocol_module

    trained_on = resumed["meta"]["cpu"]
    monkeypatch.setattr(ablate_module, "machine_meta", lambda: {"cpu": "another machine", "threads": 99})
    monkeypatch.setattr(protocol_module, "protocol_command", lambda *a: "a rebuilding command")
    run_protocol("tiny", scenes=["indoor"], out=out, runs_dir=tmp_path / "runs", root=None, progress=False,
                 overrides={"max_steps": 1}, protocol=SMALL)
    rebuilt = json.loads((out / "ablation.json").read_text())["meta"]
    assert rebuilt["cpu"] == trained_on != "another machine" and rebuilt["command"] == resumed["meta"]["command"]
    # another preset into the same folder is refused before anything trains
    with pytest.raises(ValueError, match="holds runs of the 'tiny' preset, not 'cpu'"):
        run_protocol("cpu", scenes=["indoor"], out=out, runs_dir=tmp_path / "runs", root=None, progress=False,
                     overrides={"max_steps": 1}, protocol=SMALL)


def test_the_protocol_and_a_plain_suite_never_share_a_folder(tmp_path):
    """A plain suite's folder is refused by the protocol before stage A trains anything, and the protocol's
    (here the committed results/) by a plain suite, unless --replace."""
    from pathlib import Path

    from rgsiam.ablate import run_suite, save_results

    plain = tmp_path / "plain"
    plain.mkdir()
    save_results({"meta": {"preset": "tiny"}, "runs": {"indoor/G-next/seed0": {"config": {}}}}, plain / "ablation.json",
                 written=["indoor/G-next/seed0"])
    with pytest.raises(ValueError, match="holds a plain suite's runs: write the protocol to another --out"):
        run_protocol("tiny", scenes=["indoor"], out=plain, runs_dir=tmp_path / "runs", progress=False,
                     overrides={"max_steps": 1}, protocol=SMALL, scene_checks=False)
    assert not (plain / "selection.json").exists() and not (tmp_path / "runs").exists()
    committed = Path(__file__).resolve().parents[1] / "results"
    with pytest.raises(ValueError, match="holds the protocol's runs: write a plain suite to another --out"):
        run_suite("cpu", seeds=1, scenes=["outdoor"], tables=["loss"], out=committed, runs_dir=tmp_path / "r",
                  progress=False)


@pytest.mark.parametrize("overrides, match", [
    ({"lr": 3e-4}, "lr: the protocol chooses or sets these itself"),
    ({"log_every": 7, "alpha": 1.0}, "alpha, log_every: the protocol chooses"),
    ({"val_sequences": []}, "indoor scene's runs have no validation split"),
])
def test_the_protocol_refuses_what_it_cannot_honour_before_any_run(tmp_path, overrides, match):
    """Overrides of what stages A and B choose (they would be overwritten and still recorded as given), and runs
    without a validation split (every choice is made on it): refused before stage A trains anything."""
    with pytest.raises(ValueError, match=match):
        run_protocol("tiny", scenes=["indoor"], out=tmp_path / "out", runs_dir=tmp_path / "runs", progress=False,
                     overrides={"max_steps": 1, **overrides}, protocol=SMALL, scene_checks=False)
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out" / "selection.json").exists()


def test_a_plain_suite_replacing_the_protocols_runs_writes_a_plain_report(tmp_path):
    """--replace lets a plain suite write into the protocol's folder; its report is then a plain suite's, not one
    that names the protocol's choices over runs that no longer have them."""
    from rgsiam.ablate import load_results, run_suite, save_results
    from rgsiam.config import Config

    out = tmp_path / "out"
    out.mkdir()
    rec = {"config": Config.preset("tiny", lr=2e-3).to_dict(), "median_pos": 1.0, "median_rot": 10.0}
    save_results({"meta": {"preset": "tiny", "seeds": 1, "protocol": {"chosen": {"indoor": {"lr": 2e-3}},
                                                                       "seeds": {"loss": 1}}},
                  "runs": {"indoor/G-next/seed0": rec}}, out / "ablation.json", written=["indoor/G-next/seed0"])
    run_suite("tiny", seeds=1, scenes=["indoor"], tables=["loss"], out=out, runs_dir=tmp_path / "runs",
              progress=False, overrides={"max_steps": 1}, replace=True)
    res = load_results(out / "ablation.json")
    assert res["meta"]["protocol"] is None and res["runs"]["indoor/G-next/seed0"]["config"]["lr"] == 1e-3
    assert "How much has run" not in (out / "ablation.md").read_text()


def test_a_save_keeps_records_in_memory_that_the_file_lacks(tmp_path):
    from rgsiam.ablate import load_results, save_results

    path = tmp_path / "ablation.json"
    res = {"meta": {}, "runs": {"a": {"steps": 1}}}
    save_results(res, path)  # not listed as written, but not in the file either: kept
    assert load_results(path)["runs"] == {"a": {"steps": 1}} == res["runs"]


def test_the_committed_report_is_what_the_code_writes_from_the_committed_records(tmp_path):
    """results/ablation.md, rebuilt from results/ablation.json and selection.json without training (figures
    left out, so its image lines are compared apart): every number and sentence is the code's."""
    import shutil
    from pathlib import Path

    from rgsiam.ablate import load_results, write_report
    from rgsiam.suite import TABLES

    results = Path(__file__).resolve().parents[1] / "results"
    for name in ("ablation.json", "selection.json"):
        shutil.copy(results / name, tmp_path / name)
    tables = [t for t in TABLES if t in PROTOCOL.seeds or t == "similarity"]
    write_report(load_results(tmp_path / "ablation.json"), tmp_path, tables=tables, scenes=["indoor", "outdoor"],
                 seeds=PROTOCOL.max_seeds, figures=False)
    committed = (results / "ablation.md").read_text().splitlines()
    no_images = [ln for i, ln in enumerate(committed) if not ln.startswith("![")
                 and not (ln == "" and i > 0 and committed[i - 1].startswith("!["))]
    assert (tmp_path / "ablation.md").read_text().splitlines() == no_images


def test_a_shard_waits_for_the_others_and_says_so(tmp_path):
    with pytest.raises(TimeoutError, match="start the other shards"):
        run_protocol("tiny", scenes=["indoor"], out=tmp_path / "out", runs_dir=tmp_path / "runs", root=None,
                     progress=False, overrides={"max_steps": 1}, protocol=SMALL, shard=(0, 2), timeout=0.5, poll=0.1)
    sel = json.loads((tmp_path / "out" / "selection.json").read_text())
    assert list(sel["runs"]) == [selection_id("A", "indoor", SMALL.stage_a[0])]  # its half of stage A only


def test_a_save_keeps_meta_that_another_process_wrote(tmp_path):
    from rgsiam.ablate import load_results, save_results

    path = tmp_path / "ablation.json"
    save_results({"meta": {"protocol": {"chosen": {}}}, "runs": {"a": {}}}, path, written=["a"])
    save_results({"meta": {"preset": "cpu"}, "runs": {"b": {}}}, path, written=["b"])  # loaded the file before
    disk = load_results(path)
    assert disk["meta"]["protocol"] == {"chosen": {}} and disk["meta"]["preset"] == "cpu"
    assert set(disk["runs"]) == {"a", "b"}


def test_a_shard_never_writes_back_a_stale_record(tmp_path):
    """Shard P loaded record a (8 steps) at its start; shard Q has since replaced it (12 steps). When P saves its
    own new record b, the file keeps Q's a: a process's earlier reads never override the file, only its own
    writes do, and its in-memory records are brought up to date."""
    from rgsiam.ablate import load_results, save_results

    path = tmp_path / "ablation.json"
    save_results({"meta": {}, "runs": {"a": {"steps": 8}}}, path, written=["a"])
    p = load_results(path)
    save_results({"meta": {}, "runs": {"a": {"steps": 12}}}, path, written=["a"])  # shard Q
    p["runs"]["b"] = {"steps": 12}
    save_results(p, path, written=["b"])
    assert load_results(path)["runs"] == {"a": {"steps": 12}, "b": {"steps": 12}} == p["runs"]


def test_the_report_reads_every_seed_recorded_not_the_first_ten(tmp_path):
    """A protocol of more than 10 seeds: the ratios, the per-split rows and the curves take all of them."""
    seeds = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 25]  # twelve: more than ten, some above 10
    runs = {run_id("indoor", r, s): {"median_pos": pos * (1 + s / 100), "median_rot": 1.0}
            for s in seeds for r, pos in ((FULL, 0.5), (Run("G"), 1.0))}
    res = {"runs": runs}
    assert protocol_report._seeds(res) == seeds
    got, ratios = protocol_report.paired(res, "indoor", FULL, Run("G"))
    assert got == seeds and ratios == pytest.approx([0.5] * 12)
    assert len(protocol_report._records(res, "indoor", FULL)) == 12
    assert protocol_report.ratio_rows(res, "indoor")[0][2] == "12"  # the seed count the ratio table prints
    for s in (12, 2):  # histories of seeds above 10, and none at seed 0
        path = tmp_path / "histories" / f"{run_id('indoor', FULL, s)}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"evals": [{"epoch": 1, "median_pos": 0.9}, {"epoch": 2, "median_pos": 0.7 + s}]}))
    assert [p.stem for p in protocol_report._history_paths(tmp_path, "indoor", FULL)] == ["seed2", "seed12"]
    fig = protocol_report.curves_figure(tmp_path, "indoor")
    lines = fig.axes[0].get_lines()
    assert [line.get_ydata()[-1] for line in lines] == pytest.approx([2.7, 12.7])
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [FULL.slug]  # one entry, without seed 0
    import matplotlib.pyplot as plt

    plt.close(fig)
