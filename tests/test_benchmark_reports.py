"""benchmarks/: every script imports against the current rgsiam, and each committed report that a script writes
from its records is what the script writes from them today (a report edited by hand, or records that moved,
fail here)."""

import re

import pytest
from benchmark_script import ROOT, load

SCRIPTS = sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py"))


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_imports(name):
    mod = load(name)
    assert callable(getattr(mod, "main", None)), f"benchmarks/{name}.py has no main()"


def _table_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("|")]


def test_regime_sweep_tables_are_the_records():
    """Every table row regime_report.py makes from benchmarks/regime_runs/ stands in regime_sweep.md."""
    rows = _table_lines(load("regime_report").main([str(ROOT / "benchmarks" / "regime_runs")]))
    committed = set(_table_lines((ROOT / "benchmarks" / "regime_sweep.md").read_text()))
    missing = [r for r in rows if r not in committed and not re.fullmatch(r"\|[:\-|]+", r)]
    assert len(rows) > 20 and not missing, missing[:3]


def test_regime_report_is_the_records():
    """results/regime.md opens with what regime_seeds.py writes from its records; the reading after it is prose."""
    text = load("regime_seeds").report()
    assert len(text) > 500 and (ROOT / "results" / "regime.md").read_text().startswith(text.rstrip())


def test_regime_report_keeps_the_hand_written_reading(tmp_path, monkeypatch):
    """--report rewrites the records' part of results/regime.md and keeps the reading after it."""
    mod = load("regime_seeds")
    committed = (ROOT / "results" / "regime.md").read_text()
    assert mod.READING in committed
    assert mod.with_reading(mod.report(), committed) == committed
    assert mod.with_reading("new table\n", "old table\n" + mod.READING + " (prose)\n") == "new table\n" + mod.READING + " (prose)\n"
    assert mod.with_reading("new table\n", "") == "new table\n"


def test_siamese_margin_report_is_the_records(tmp_path, monkeypatch):
    mod = load("siamese_margin")
    committed = (ROOT / "results" / "siamese_margin.md").read_text()
    monkeypatch.setattr(mod, "REPORT", tmp_path / "siamese_margin.md")  # report() writes its file
    assert mod.report().strip() == committed.strip()


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_script_answers_help_without_running(name, capsys):
    """``--help`` prints the usage and exits before any rendering or training."""
    with pytest.raises(SystemExit) as exit_:
        load(name).main(["--help"])
    assert exit_.value.code == 0 and "usage" in capsys.readouterr().out.lower()


def test_weights_rerun_report_is_the_records():
    """benchmarks/weights_rerun.md's tables are what weights_rerun.py writes from its committed records."""
    text = load("weights_rerun").report()
    assert text.count("| rerun |") == 3 and text.count("| shipped |") == 3
    assert text in (ROOT / "benchmarks" / "weights_rerun.md").read_text()
