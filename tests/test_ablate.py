"""The ablation suite (rgsiam.ablate): structure, resumption and report, not the numbers.

Runs use the tiny preset cut to one optimiser step, on the indoor scene only, so the file takes seconds."""

import json

import pytest

from rgsiam import ablate, suite
from rgsiam import report as ablate_report
from rgsiam.ablate import FULL, GCR, TABLES, Run


def test_tables_follow_the_paper():
    cols = {k: [c for c, *_ in v[2]] for k, v in TABLES.items()}
    assert cols["loss"] == ["G", "G+C", "G+C+R", "G+C+R+M"]
    assert cols["rel_loss"] == ["G", "G+M", "G+C", "G+R", "G+C+R+M"]
    assert cols["metric"] == ["G+C+R+Siamese", "G+C+R+Triplet", "G+C+R+MDLoss"]
    assert cols["reference"] == ["G+C+R", "Random", "Next"]
    assert TABLES["similarity"][2] == []
    from rgsiam.evaluate import PAPER_RESULTS

    for key, (_, stem, columns) in TABLES.items():  # every paper column we cite exists
        if key == "similarity":
            continue
        for kind in ("indoor", "outdoor"):
            label = suite.paper_label(stem, kind)
            for _, _, p_in, p_out in columns:
                assert (p_in if kind == "indoor" else p_out) in PAPER_RESULTS[label], (label, p_in)


def test_shared_configurations_are_trained_once_per_seed():
    jobs = ablate.suite_runs(list(TABLES), ["indoor", "outdoor"], seeds=3)
    runs = {r for _, r, _ in jobs}
    assert len(runs) == 9 and len(jobs) == 9 * 2 * 3 == len(set(jobs))
    assert FULL in runs and GCR in runs and Run("G+C+R+M", pairs="random") in runs
    assert Run("G+C+R+M", metric="triplet").key == "G+C+R+M|triplet|next" and Run("G+C").key == "G+C|-|next"
    assert len(ablate.suite_runs(["loss", "reference"], ["indoor"], 1)) == 5


@pytest.fixture()
def counted_fit(monkeypatch):
    import rgsiam.train as T

    calls = []
    real = T.fit

    def fit(cfg, *a, **k):
        calls.append((cfg.scene, cfg.terms, cfg.metric, cfg.pairs, cfg.seed))
        return real(cfg, *a, **k)

    monkeypatch.setattr(T, "fit", fit)
    return calls


def test_suite_runs_resumes_and_writes_tables(tmp_path, counted_fit):
    kw = dict(preset="tiny", seeds=1, scenes=["indoor"], tables=["loss", "reference"], out=tmp_path / "results",
              runs_dir=tmp_path / "runs", progress=False, overrides={"max_steps": 1, "eval_every": 0})
    res = ablate.run_suite(**kw)
    assert len(counted_fit) == 5  # G, G+C, G+C+R, full/next, full/random: the shared columns once
    data = json.loads((tmp_path / "results" / "ablation.json").read_text())
    assert set(data) >= {"meta", "runs"} and len(data["runs"]) == 5 == len(res["runs"])
    rec = data["runs"]["indoor/GCRM-md-next/seed0"]
    for k in ("config", "seed", "median_pos", "median_rot", "mean_pos", "mean_rot", "train_seconds"):
        assert k in rec, k
    assert rec["config"]["terms"] == "G+C+R+M" and rec["config"]["max_steps"] == 1
    md = (tmp_path / "results" / "ablation.md").read_text()
    assert "tab:loss analysis:7Scene" in md and "tab:refence performance:7scene" in md
    assert "paper (reference)" in md and "0.177m, 9.39°" in md  # the paper's Average of the full model
    assert (tmp_path / "results" / "ablation_loss_indoor.png").is_file()
    # a finished suite does nothing again; a lost record is re-run alone
    ablate.run_suite(**kw)
    assert len(counted_fit) == 5
    del data["runs"]["indoor/G-next/seed0"]
    (tmp_path / "results" / "ablation.json").write_text(json.dumps(data))
    ablate.run_suite(**kw)
    assert counted_fit[5:] == [("indoor", "G", "md", "next", 0)]


def test_report_formats_mean_and_std_over_seeds(tmp_path):
    runs = {}
    for s, (p, r) in enumerate([(0.10, 5.0), (0.20, 7.0)]):
        runs[f"outdoor/GCRM-md-next/seed{s}"] = {"median_pos": p, "median_rot": r, "train_seconds": 1.0}
    res = {"meta": {"preset": "tiny"}, "runs": runs, "similarity": {
        "outdoor": {"scene": "outdoor", "size": "tiny", "train": 60, "test": 30, "extent": [23.5, 8.9],
                    "next": 0.1, "random": 0.5}}}
    md = ablate.write_report(res, tmp_path, tables=["metric", "similarity"], scenes=["outdoor"], seeds=2,
                             figures=False).read_text()
    assert "0.150±0.071m, 6.00±1.41°" in md  # mean ± sample std of the two seeds
    assert "| synthetic outdoor (Cambridge layout), ours (2 seeds) | — | — |" in md  # columns not run yet
    assert "tab:metric_loss analysis:Cam" in md and "1.242m, 3.23°" in md
    assert "23.5 x 8.9" in md and "KingsCollege (paper)" in md


def test_shards_share_one_results_file(tmp_path, counted_fit):
    kw = dict(preset="tiny", seeds=1, scenes=["indoor"], tables=["loss"], out=tmp_path / "results",
              runs_dir=tmp_path / "runs", progress=False, overrides={"max_steps": 1, "eval_every": 0})
    ablate.run_suite(**kw, shard=(0, 2), notes="A *test* note.")
    assert [c[1] for c in counted_fit] == ["G", "G+C+R"]  # jobs 0 and 2 of G, G+C, G+C+R, full
    ablate.run_suite(**kw, shard=(1, 2))
    assert [c[1] for c in counted_fit[2:]] == ["G+C", "G+C+R+M"]
    data = json.loads((tmp_path / "results" / "ablation.json").read_text())
    assert len(data["runs"]) == 4  # the second shard merged, not overwrote, the first one's runs
    assert data["meta"]["notes"] == "A *test* note." and len(data["meta"]["loadavg_start"]) == 3
    assert data["baseline"]["indoor"]["median_pos"] > 0
    a = data["aliasing"]["indoor"]
    assert a["position_distance"] >= a["min_distance"] and a["i"] != a["j"]
    md = (tmp_path / "results" / "ablation.md").read_text()
    assert md.count("A *test* note.") == 1 and "## Headline ratios" in md and "mean-pose baseline" in md
    assert "indoor/GCRM-md-next/seed0" in md  # every recorded run is listed
    assert (tmp_path / "results" / "ablation_aliasing_indoor.png").is_file()
    with pytest.raises(ValueError, match="shard"):
        ablate.run_suite(**kw, shard=(2, 2))


def test_headline_ratios_per_seed():
    runs = {}
    for s, (g, full) in enumerate([(1.0, 0.8), (2.0, 1.0)]):
        runs[f"indoor/G-next/seed{s}"] = {"median_pos": g, "median_rot": 10.0}
        runs[f"indoor/GCRM-md-next/seed{s}"] = {"median_pos": full, "median_rot": 5.0}
    rs = {r["name"]: r for r in ablate.headline_ratios({"runs": runs}, "indoor", seeds=3)}
    r = rs["full / G (relative geometry vs PoseNet-style global loss)"]
    assert r["seeds"] == [0, 1] and r["pos"] == pytest.approx([0.8, 0.5]) and r["rot"] == pytest.approx([0.5, 0.5])
    assert "Next / Random pairs (full loss)" not in rs  # the random run is missing
    assert ablate.mean_std_text(r["pos"]) == "0.650 ± 0.212"


def test_only_restricts_the_jobs(tmp_path, counted_fit):
    ablate.run_suite(preset="tiny", seeds=2, scenes=["indoor"], tables=["loss"], out=tmp_path / "r",
                     runs_dir=tmp_path / "runs", progress=False, overrides={"max_steps": 1, "eval_every": 0},
                     only=["indoor/G-next/seed1", "G+C|-|next"], shard=(0, 1))
    assert counted_fit == [("indoor", "G+C", "md", "next", 0), ("indoor", "G", "md", "next", 1),
                           ("indoor", "G+C", "md", "next", 1)]


def test_similarity_figure_has_ours_and_the_papers_averages(tmp_path):
    rows = [{"scene": "indoor", "next": 0.17, "random": 0.87}, {"scene": "outdoor", "next": 0.54, "random": 0.96}]
    fig = ablate.similarity_figure(rows)
    ax = fig.axes[0]
    heights = [round(b.get_height(), 4) for b in ax.patches]
    # Next bars of indoor, outdoor, 7-Scenes average, Cambridge average, then the Random bars
    from rgsiam.evaluate import PAPER_RESULTS

    d = PAPER_RESULTS["tab:dataset_details"]
    seven = sum(d["Next"][s] for s in suite.PAPER_SCENES["indoor"]) / 7
    assert heights[:2] == [0.17, 0.54] and heights[4:6] == [0.87, 0.96]
    assert heights[2] == pytest.approx(seven, abs=1e-4)
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert "7-Scenes average\n(paper)" in labels and "Cambridge average\n(paper)" in labels
    # and write_report embeds it
    res = {"meta": {}, "runs": {}, "similarity": {r["scene"]: {**r, "train": 10, "test": 5, "extent": [1.0, 1.0]}
                                                  for r in rows}}
    md = ablate.write_report(res, tmp_path, tables=["similarity"], seeds=1).read_text()
    assert "![Paired-image similarity](ablation_similarity.png)" in md and (tmp_path / "ablation_similarity.png").is_file()


def test_a_record_is_reused_only_for_the_same_training():
    """Reuse ignores where a run reads and writes and how it logs, never its initialisation, precision, length."""
    cfg = suite.job_config("tiny", "indoor", FULL, 0, overrides={"max_steps": 1})
    rec = {"config": cfg.to_dict()}
    assert ablate._is_recorded(rec, cfg.replace(device="cpu", log_every=7, num_workers=0, root="elsewhere"))
    for change in ({"pretrained": not cfg.pretrained}, {"amp": "off" if cfg.amp != "off" else "auto"},
                   {"epochs": cfg.epochs + 1}, {"max_steps": 2}, {"lr": cfg.lr * 2}):
        assert not ablate._is_recorded(rec, cfg.replace(**change)), change
    assert not ablate._is_recorded(None, cfg)


def test_broken_results_files_are_named(tmp_path):
    """A results file cut short names itself; a record without its config says what is wrong, not KeyError."""
    path = tmp_path / "ablation.json"
    path.write_text('{"meta": {}, "runs": {"indoor/G-next/seed0": {"median_pos": 0.5,')
    with pytest.raises(ValueError, match=rf"{path} is not valid JSON"):
        ablate.load_results(path)
    path.write_text("[]")
    with pytest.raises(ValueError, match=rf"{path} holds a JSON list, not a suite's results"):
        ablate.load_results(path)
    cfg = suite.job_config("tiny", "indoor", Run("G"), 0)
    res = {"meta": {}, "runs": {"indoor/G-next/seed0": {"median_pos": 0.5}}}
    with pytest.raises(ValueError, match="a run record without its config"):
        ablate.train_items(res, path, [("indoor/G-next/seed0", {}, cfg)], tmp_path / "runs", False, "test")


def test_only_that_matches_no_job_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"--only indoor/G-next/seed9: no job of this suite.*e\.g\. indoor/G-next/seed0"):
        ablate.run_suite("tiny", seeds=1, scenes=["indoor"], tables=["loss"], out=tmp_path, runs_dir=tmp_path / "r",
                         progress=False, only=["indoor/G-next/seed9"])
    assert not (tmp_path / "ablation.json").exists()


def test_suite_command_names_what_is_not_the_default():
    assert ablate_report.suite_command("cpu", 3) == "python -m rgsiam ablate --preset cpu --seeds 3"
    assert ablate_report.suite_command("tiny", 1, ["indoor"], ["loss"], {"max_steps": 2}, shards=2) == (
        "python -m rgsiam ablate --preset tiny --seeds 1 --scenes indoor --tables loss --set max_steps=2 "
        "--shard I/2 --threads 1 (I = 0, 1 in parallel)")


def test_a_run_folder_of_other_settings_is_trained_afresh(tmp_path, capsys):
    """A finished 3-step run in the job's folder must not be reported as the 2-step job it is asked for; a
    longer budget continues the folder's run instead."""
    from rgsiam.train import fit

    cfg = suite.job_config("tiny", "indoor", Run("G"), 0, overrides={"max_steps": 3, "eval_every": 0})
    rid, path = "indoor/G-next/seed0", tmp_path / "ablation.json"
    res = ablate.load_results(path)

    def train(c, replace=True):
        ablate.train_items(res, path, [(rid, {"seed": 0}, c)], tmp_path / "runs", False, "test", replace=replace)
        return res["runs"][rid]

    train(cfg)
    with pytest.raises(ValueError, match=r"holds indoor/G-next/seed0 trained with other settings \(max_steps 3 "
                                         r"there, 2 here\).*--replace"):
        train(cfg.replace(max_steps=2), replace=False)  # a recorded run is not replaced unasked
    assert res["runs"][rid]["steps"] == 3
    short = train(cfg.replace(max_steps=2))
    assert "training it afresh" in capsys.readouterr().err
    fresh = fit(cfg.replace(max_steps=2), progress=False)["metrics"]
    assert short["steps"] == 2 and short["median_pos"] == fresh["median_pos"] and "resumed" not in short
    longer = train(cfg.replace(max_steps=4))  # the 2-step run is the beginning of the 4-step one: resumed
    assert "afresh" not in capsys.readouterr().err
    assert longer["steps"] == 4 and longer["resumed"] is True  # its wall_seconds time only this last part
    assert longer["median_pos"] == fit(cfg.replace(max_steps=4), progress=False)["metrics"]["median_pos"]


def test_kept_records_are_named_on_stderr(tmp_path, capsys, monkeypatch):
    """A suite that reuses records of the same settings says so, and that they are not redone for new code."""
    cfg = suite.job_config("tiny", "indoor", Run("G"), 0, overrides={"max_steps": 1})
    path = tmp_path / "ablation.json"
    results = {"runs": {"indoor/G-next/seed0": {"config": cfg.to_dict()}}}
    items = [("indoor/G-next/seed0", {}, cfg), ("indoor/G-next/seed1", {}, cfg.replace(seed=1))]
    monkeypatch.setattr(ablate, "_is_recorded", lambda rec, c: rec is not None)  # train nothing
    ablate.train_items(results, path, items[:1], tmp_path / "runs", False, "test")
    err = capsys.readouterr().err
    assert f"{path}: 1 of 1 runs recorded there with these settings kept, not recomputed" in err
    assert "fresh --out" in err
    results["baseline"] = {"indoor": {"size": "tiny", "val_sequences": None}}
    results["aliasing"] = {"indoor": {"size": "tiny"}}
    ablate.record_scene_checks(results, path, "tiny", ["loss"], ["indoor"], None, False)
    assert "the scene checks baseline indoor, aliasing indoor recorded there" in capsys.readouterr().err
    monkeypatch.setattr(ablate, "mean_pose_rows", lambda scenes, **kw: {k: {"size": "cpu"} for k in scenes})
    monkeypatch.setattr(ablate, "aliased_pair", lambda kind, **kw: {"size": "cpu"})
    ablate.record_scene_checks(results, path, "tiny", ["loss"], ["indoor"], None, False, {"scene_size": "cpu"})
    assert "kept" not in capsys.readouterr().err  # rows of another scene are redone, not kept


def test_scene_checks_are_of_the_scene_the_runs_trained_on(tmp_path, monkeypatch):
    """A suite run with ``--set scene_params=...`` trains on another scene than the preset's: its mean-pose
    baseline, aliased pair and similarity rows must be of that scene, and rows of another scene are redone."""
    seen = []

    def fake_rows(scenes, size, root, scene_params=None, val_sequences=None, **kw):
        if scenes:  # called with none left to do too
            seen.append(("baseline", tuple(scenes), scene_params))
        return {k: {"size": size, "val_sequences": val_sequences,
                    **({"scene_params": scene_params} if scene_params else {})} for k in scenes}

    def fake_alias(kind, size, root, scene_params=None, **kw):
        seen.append(("aliasing", kind, scene_params))
        return {"size": size, **({"scene_params": scene_params} if scene_params else {})}

    def fake_similarity(scenes, size, root, scene_params=None, **kw):
        seen.append(("similarity", tuple(scenes), scene_params))
        return [{"scene": k, "size": size, **({"scene_params": scene_params} if scene_params else {})} for k in scenes]

    monkeypatch.setattr(ablate, "mean_pose_rows", fake_rows)
    monkeypatch.setattr(ablate, "aliased_pair", fake_alias)
    monkeypatch.setattr(ablate, "similarity_rows", fake_similarity)
    results, path = {}, tmp_path / "ablation.json"
    small, tables = {"frames": 20}, ["loss", "similarity"]
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"scene_params": small})
    assert seen == [("similarity", ("indoor",), small), ("baseline", ("indoor",), small),
                    ("aliasing", "indoor", small)]
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"scene_params": small})
    assert len(seen) == 3  # done for this scene
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"max_steps": 1})
    assert [c[2] for c in seen[3:]] == [{}, {}, {}]  # the preset's scene again, each check
    assert all("scene_params" not in results[k]["indoor"] for k in ("similarity", "baseline", "aliasing"))
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"scene_size": "cpu"})
    assert len(seen) == 9 and results["baseline"]["indoor"]["size"] == "cpu"  # --set scene_size: that scene
    room = {"room": (5.0, 4.0, 2.5)}  # a tuple, as the Python API may give it, is a list once read back
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"scene_params": room})
    assert len(seen) == 12
    results = json.loads(json.dumps(results))
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"scene_params": room})
    assert len(seen) == 12  # done for this scene, also after the JSON round trip
    # runs that hold out other validation sequences train on another part: only the baseline is redone
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False,
                               {"scene_params": room, "val_sequences": []})
    assert [c[0] for c in seen[12:]] == ["baseline"] and results["baseline"]["indoor"]["val_sequences"] == []
    del results["baseline"]["indoor"]["val_sequences"]  # a row from before the baseline recorded it
    ablate.record_scene_checks(results, path, "tiny", tables, ["indoor"], None, False, {"scene_params": room})
    assert [c[0] for c in seen[13:]] == ["baseline"] and results["baseline"]["indoor"]["val_sequences"] is None


def test_the_baseline_section_says_which_frames_the_mean_is_of():
    from rgsiam import report

    row = {"size": "cpu", "median_pos": 1.0, "median_rot": 50.0, "val_sequences": None, "held_out": [5]}
    text = "\n".join(report._baseline_markdown({"baseline": {"indoor": row}, "runs": {}}, ["indoor"], 3))
    assert "the mean pose of the frames the runs train on (validation sequence 5 held out)" in text
    assert "| 1.000 m, 50.00° |" in text
    every = {**row, "val_sequences": [], "held_out": []}
    text = "\n".join(report._baseline_markdown({"baseline": {"indoor": every}, "runs": {}}, ["indoor"], 3))
    assert "the mean pose of the frames the runs train on, against" in text
    old = {k: v for k, v in row.items() if k not in ("val_sequences", "held_out")}  # a row from before
    text = "\n".join(report._baseline_markdown({"baseline": {"indoor": old}, "runs": {}}, ["indoor"], 3))
    assert "the mean pose of the training set, against" in text


def test_run_time_counts_a_resumed_run_with_its_training_time_and_says_at_least():
    """A resumed record's wall_seconds time only its last process; its train_seconds add up all parts. The sum
    takes the larger of the two for each run and says "at least" when any run was resumed."""
    fresh = {"wall_seconds": 600.0, "train_seconds": 500.0}
    cut = {"wall_seconds": 300.0, "train_seconds": 450.0}  # resumed, found by wall < train
    marked = {"wall_seconds": 700.0, "train_seconds": 400.0, "resumed": True}  # resumed, long last part
    assert ablate_report.run_time([fresh]) == (600.0, 0)
    assert ablate_report.run_time([fresh, cut, marked]) == (600.0 + 450.0 + 700.0, 2)
    assert ablate_report.run_time_text([fresh]) == "10.0 min"
    assert ablate_report.run_time_text([fresh, cut]) == ("at least 17.5 min (1 run was resumed from a checkpoint; its "
                                                         "earlier parts are counted by training time alone, without "
                                                         "their loading and evaluation)")
    assert ablate_report.run_time_text([fresh, cut, marked], unit="h").startswith("at least 0.5 h (2 runs were resumed")
    assert ablate_report.run_time([{"train_seconds": 60.0}]) == (60.0, 0)  # no wall recorded: not "resumed"
    with pytest.raises(ValueError, match="unit must be"):
        ablate_report.run_time_text([fresh], unit="s")
    from rgsiam import protocol_report

    stage_c = " ".join(protocol_report.progress_markdown({"runs": {"indoor/G-next/seed0": cut}}, ["indoor"]))
    assert "run time summed over the processes that ran them: at least 0.1 h (1 run was resumed" in stage_c
    header = "\n".join(ablate_report._header_markdown({"runs": {"a": fresh, "b": cut}}, seeds=1))
    assert ("total training time 15.8 min; wall time of the runs, with data loading and evaluation, summed over "
            "processes: at least 17.5 min (1 run was resumed") in header


# ---- from a mutation review of suite, ablate and report (each test fails on its mutant) ----


@pytest.mark.parametrize("tkey", list(TABLES))
def test_job_config_carries_every_setting_of_the_run(tkey):
    """A column's pairs, metric and terms reach its Config: without ``pairs`` the Random column trained on Next
    pairs and its Next / Random ratio compared a run with itself."""
    for _, run, *_ in TABLES[tkey][2]:
        cfg = suite.job_config("tiny", "indoor", run, 2)
        assert (cfg.terms, cfg.pairs, cfg.seed, cfg.scene) == (run.terms, run.pairs, 2, "indoor")
        if "M" in run.terms.split("+"):
            assert cfg.metric == run.metric


def test_train_items_records_validation_and_training_summaries_under_their_names(tmp_path, monkeypatch):
    """The record's ``val`` is fit's validation summary and ``train`` its training one (swapped, the report's
    overfitting gap val / train would be inverted)."""
    import rgsiam.train as T

    cfg = suite.job_config("tiny", "indoor", Run("G"), 0, overrides={"max_steps": 1})
    summary = dict(median_pos=0.7, median_rot=7.0, mean_pos=0.8, mean_rot=8.0, within={}, n=4)
    metrics = dict(summary, val=dict(summary, median_pos=0.2), train=dict(summary, median_pos=0.1),
                   train_seconds=1.0, steps=1)
    monkeypatch.setattr(T, "fit", lambda c, **k: {"metrics": metrics})
    path = tmp_path / "ablation.json"
    res = ablate.load_results(path)
    ablate.train_items(res, path, [("indoor/G-next/seed0", {"seed": 0}, cfg)], tmp_path / "runs", False, "test")
    rec = json.loads(path.read_text())["runs"]["indoor/G-next/seed0"]
    assert (rec["val"]["median_pos"], rec["train"]["median_pos"], rec["median_pos"]) == (0.2, 0.1, 0.7)


def test_headline_ratios_divide_by_the_column_they_name():
    """MDLoss / Siamese divides by the Siamese run and MDLoss / Triplet by the triplet run."""
    runs = {run_id: {"median_pos": v, "median_rot": 1.0} for run_id, v in [
        ("indoor/GCRM-md-next/seed0", 0.5), ("indoor/GCRM-siamese-next/seed0", 1.0),
        ("indoor/GCRM-triplet-next/seed0", 2.0)]}
    rs = {r["name"]: r["pos"] for r in ablate.headline_ratios({"runs": runs}, "indoor", seeds=1)}
    assert rs["MDLoss / Siamese (G+C+R + metric)"] == [0.5]
    assert rs["MDLoss / Triplet (G+C+R + metric)"] == [0.25]


def test_mean_std_text_of_one_value_has_no_spread():
    assert ablate.mean_std_text([0.5]) == "0.500"
    assert ablate.mean_std_text([0.5, 0.7], digits=2) == "0.60 ± 0.14"
