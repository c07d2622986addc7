"""Tidy executed notebooks so that they open clean: run after every ``jupyter nbconvert --execute``.

    python notebooks/tidy.py notebooks/05_relative_pose_loss.ipynb solutions/05_relative_pose_loss.ipynb

For each notebook, in place:
- the kernelspec becomes the installed one (``python3``, "Python 3 (ipykernel)"), so JupyterLab does not mark
  the notebook unsaved the moment it opens;
- adjacent stream outputs of the same name (stdout, stderr) are merged into one, so a plain save does not
  duplicate them;
- a saved tqdm progress bar gets its final state as its text (``desc: finished|##########| 40/40 [...]``; an
  unfinished one keeps its percentage), rebuilt from the widget state nbconvert stored, instead of the ``0%|``
  it had when it was first displayed (the sanitize file maps every bar line, with a percentage or "finished",
  to one token, so strict nbval compares bars by position only).
"""
from __future__ import annotations

import html
import re
import sys
from pathlib import Path

import nbformat

KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}
_VIEW = "application/vnd.jupyter.widget-view+json"
_STATE = "application/vnd.jupyter.widget-state+json"


def merge_streams(outputs: list) -> list:
    """Outputs with each run of adjacent same-name stream outputs joined into one."""
    merged = []
    for out in outputs:
        prev = merged[-1] if merged else None
        if (out.get("output_type") == "stream" and prev is not None and prev.get("output_type") == "stream"
                and prev.get("name") == out.get("name")):
            prev["text"] = "".join(prev["text"]) + "".join(out["text"])
        else:
            merged.append(out)
    return merged


def _plain(value: str) -> str:
    return html.unescape(value).replace("\u2007", " ").replace("\xa0", " ")


def bar_text(model_id: str, state: dict) -> str | None:
    """The final text of the tqdm bar whose HBox is ``model_id``, or None if it is not a tqdm bar."""
    box = state.get(model_id, {})
    kids = [c.removeprefix("IPY_MODEL_") for c in box.get("state", {}).get("children", [])]
    if box.get("model_name") != "HBoxModel" or len(kids) != 3:
        return None
    left, bar, right = (state.get(k, {}) for k in kids)
    if bar.get("model_name") != "FloatProgressModel" or left.get("model_name") != "HTMLModel":
        return None
    b = bar["state"]
    frac = min(max(b.get("value", 0) / b["max"], 0.0), 1.0) if b.get("max") else 0.0
    filled = "#" * round(10 * frac)
    label = _plain(left["state"].get("value", ""))
    if frac == 1.0:  # "desc: 100%" -> "desc: finished": the saved page says the run is done in words
        label = re.sub(r"\s*100%$", " finished", label)
    return f"{label}|{filled:<10}|{_plain(right['state'].get('value', ''))}"


def tidy(nb) -> None:
    """Tidy a notebook node in place (kernelspec, merged streams, final progress-bar text)."""
    nb.metadata["kernelspec"] = dict(KERNELSPEC)
    state = nb.metadata.get("widgets", {}).get(_STATE, {}).get("state", {})
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        cell.outputs = merge_streams(cell.outputs)
        for out in cell.outputs:
            data = out.get("data", {})
            if _VIEW in data and "text/plain" in data:
                text = bar_text(data[_VIEW].get("model_id", ""), state)
                if text is not None:
                    data["text/plain"] = text


def main(paths: list[str]) -> int:
    if not paths:
        print("usage: python notebooks/tidy.py NOTEBOOK.ipynb ...")
        return 2
    for p in paths:
        nb = nbformat.read(p, as_version=4)
        tidy(nb)
        nbformat.write(nb, p)
        print(f"tidied {Path(p)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
