"""Every committed notebook (notebooks/ and solutions/) opens clean in JupyterLab: the installed kernelspec (no
"unsaved" mark on opening), no widget or progress-bar text standing in for a figure, every widget view backed by
the saved widget state (else "Error displaying widget: model not found"), no split stream outputs (a plain save
would duplicate them), every code cell executed, no errors, result tables as Markdown.

Fix a failure with ``jupyter nbconvert --to notebook --execute --inplace NB`` then ``python notebooks/tidy.py NB``.
"""

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb")) + sorted((ROOT / "solutions").glob("*.ipynb"))
_INITIAL_BAR = re.compile(r"(?<!\d)0%\|")  # a tqdm bar saved as first displayed (100%| is fine)
IDS = [f"{p.parent.name}/{p.name}" for p in NOTEBOOKS]
_VIEW = "application/vnd.jupyter.widget-view+json"
_STATE = "application/vnd.jupyter.widget-state+json"


def _load(path):
    return json.loads(path.read_text(encoding="utf-8"))


def _texts(out):
    """The text an output shows when no widget renders: stream text and every text/* representation."""
    if out.get("output_type") == "stream":
        yield "".join(out.get("text", ""))
    for mime, value in out.get("data", {}).items():
        if mime.startswith("text/"):
            yield "".join(value) if isinstance(value, list) else str(value)


def _code_cells(nb):
    return [(i, c) for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"]


def test_there_are_notebooks_and_solutions():
    assert any(p.parent.name == "notebooks" for p in NOTEBOOKS)
    assert any(p.parent.name == "solutions" for p in NOTEBOOKS)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_installed_kernelspec(path):
    ks = _load(path)["metadata"].get("kernelspec", {})
    assert ks.get("name") == "python3" and ks.get("display_name") == "Python 3 (ipykernel)", ks


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_no_widget_or_progress_bar_text(path):
    bad = [(i, t[:60]) for i, c in _code_cells(_load(path)) for o in c.get("outputs", []) for t in _texts(o)
           if "VBox(children=" in t or "HBox(children=" in t or _INITIAL_BAR.search(t)]
    assert not bad, f"widget / initial progress-bar text stored (cell, text): {bad}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_widget_views_have_saved_state(path):
    """Every widget view's model is in the notebook's saved widget state: JupyterLab renders the view from it."""
    nb = _load(path)
    state = nb["metadata"].get("widgets", {}).get(_STATE, {}).get("state", {})
    bad = [(i, o["data"][_VIEW].get("model_id")) for i, c in _code_cells(nb) for o in c.get("outputs", [])
           if _VIEW in o.get("data", {}) and o["data"][_VIEW].get("model_id") not in state]
    assert not bad, f"widget views without saved state (cell, model_id): {bad}; re-execute with nbconvert and tidy"


def _binds_check(source: str) -> bool:
    """Whether a cell's code binds the name ``check`` (assignment of any form, for/with/except targets, a def or
    class, an import); IPython magics and shell lines are left out before parsing."""
    code = "\n".join(ln for ln in source.splitlines() if not ln.lstrip().startswith(("%", "!")))
    for node in ast.walk(ast.parse(code)):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and node.id == "check":
            return True
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == "check":
            return True
        if isinstance(node, ast.alias) and (node.asname or node.name.split(".")[0]) == "check":
            return True
        if isinstance(node, ast.ExceptHandler) and node.name == "check":
            return True
    return False


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_exercise_grader_imported_in_the_setup_cell(path):
    """check comes from the first code cell, so any exercise cell runs after a restart, and no cell rebinds it."""
    cells = _code_cells(_load(path))
    srcs = ["".join(c["source"]) for _, c in cells]
    if not any("check(" in s for s in srcs):
        return
    assert "from rgsiam.exercises import check" in srcs[0], "import check in the first code cell"
    rebinds = [i for k, ((i, _), s) in enumerate(zip(cells, srcs)) if _binds_check(s)
               and not (k == 0 and "from rgsiam.exercises import check" in s)]
    assert not rebinds, f"cells {rebinds} rebind the name check"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_no_adjacent_streams_of_the_same_name(path):
    bad = []
    for i, c in _code_cells(_load(path)):
        outs = c.get("outputs", [])
        bad += [i for a, b in zip(outs, outs[1:]) if a["output_type"] == b["output_type"] == "stream"
                and a.get("name") == b.get("name")]
    assert not bad, f"split stream outputs in cells {bad}: run python notebooks/tidy.py"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_every_code_cell_executed_without_error(path):
    cells = _code_cells(_load(path))
    assert cells
    unrun = [i for i, c in cells if "".join(c["source"]).strip() and c.get("execution_count") is None]
    errors = [i for i, c in cells for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert not unrun, f"code cells never executed: {unrun}"
    assert not errors, f"error outputs in cells {errors}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_result_tables_render_as_markdown(path):
    bad = [i for i, c in _code_cells(_load(path)) for o in c.get("outputs", []) if o["output_type"] == "stream"
           and any(line.startswith("| Scene |") for line in "".join(o.get("text", "")).splitlines())]
    assert not bad, f"raw '| Scene | ...' table text in cells {bad}: display(Markdown(...)) instead"


def test_clean_checks_catch_a_dirty_notebook(tmp_path):
    """The checks above are not vacuous: a notebook with each defect fails each of them."""
    dirty = {"metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3"}}, "cells": [
        {"cell_type": "code", "source": "x", "execution_count": None, "outputs": [
            {"output_type": "stream", "name": "stdout", "text": "a"},
            {"output_type": "stream", "name": "stdout", "text": "| Scene | G |\n"},
            {"output_type": "display_data", "data": {"text/plain": "  0%|          | 0/40"}},
            {"output_type": "display_data", "data": {"text/plain": "100%|##########| 40/40"}},
            {"output_type": "display_data", "data": {_VIEW: {"model_id": "gone", "version_major": 2}}},
            {"output_type": "error", "ename": "E", "evalue": "", "traceback": []}]}]}
    p = tmp_path / "dirty.ipynb"
    p.write_text(json.dumps(dirty))
    for check in (test_installed_kernelspec, test_no_widget_or_progress_bar_text, test_widget_views_have_saved_state,
                  test_no_adjacent_streams_of_the_same_name, test_every_code_cell_executed_without_error,
                  test_result_tables_render_as_markdown):
        with pytest.raises(AssertionError):
            check(p)


def test_widget_state_check_accepts_a_saved_view(tmp_path):
    """A view whose model is in metadata.widgets passes (the check above is not failing everything)."""
    nb = {"metadata": {"widgets": {_STATE: {"state": {"abc": {"model_name": "HBoxModel", "state": {}}}}}},
          "cells": [{"cell_type": "code", "source": "x", "execution_count": 1, "outputs": [
              {"output_type": "display_data", "data": {_VIEW: {"model_id": "abc"}, "text/plain": "bar"}}]}]}
    p = tmp_path / "saved.ipynb"
    p.write_text(json.dumps(nb))
    test_widget_views_have_saved_state(p)


def test_grader_check_catches_a_late_import_and_a_rebinding(tmp_path):
    def nb(*sources):
        return {"metadata": {}, "cells": [{"cell_type": "code", "source": s, "execution_count": 1, "outputs": []}
                                          for s in sources]}
    cases = {"late": nb("import torch", "from rgsiam.exercises import check\n_ = check('01.1', None)"),
             "rebound": nb("from rgsiam.exercises import check", "check = 0.5", "_ = check('01.1', None)")}
    setup = "%matplotlib inline\nfrom rgsiam.exercises import check"
    for k, rebind in enumerate(("check: float = 0.5", "check += 1", "a, check = 1, 2", "import numpy as check",
                                "with open('f') as check:\n    pass", "(check := 3)", "for check in []:\n    pass",
                                "def check():\n    pass", "from rgsiam.exercises import check")):
        cases[f"rebind{k}"] = nb(setup, rebind, "_ = check('01.1', None)")
    for name, content in cases.items():
        p = tmp_path / f"{name}.ipynb"
        p.write_text(json.dumps(content))
        with pytest.raises(AssertionError):
            test_exercise_grader_imported_in_the_setup_cell(p)
    p = tmp_path / "good.ipynb"
    p.write_text(json.dumps(nb(setup, "sim_check = 0.5\nif check == 1:\n    pass", "_ = check('01.1', None)")))
    test_exercise_grader_imported_in_the_setup_cell(p)
