"""Exercise checks of notebook 09, ablations (``notebooks/09_ablations.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _late_close, _late_number, _late_text, _near_miss


@register("09.1", "09_ablations", "value",
          "How many training runs does the suite need for the loss-analysis and reference tables only, on both "
          "scenes with 3 seeds?")
def _check_09_1(answer: Any) -> Optional[str]:
    from ..ablate import TABLES, suite_runs

    want = len(suite_runs(["loss", "reference"], ["indoor", "outdoor"], 3))
    v = _late_number(answer)
    if v is None:
        return "give a whole number"
    if v == want:
        return None
    columns = len(TABLES["loss"][2]) + len(TABLES["reference"][2])
    if v == 2 * 3 * columns:
        return "a configuration that appears in both tables is trained once per scene and seed: count unique ones"
    if v * 6 == want or v * 3 == want or v * 2 == want:
        return "multiply the unique configurations by scenes and seeds"
    return "count the unique configurations of the two tables, times 2 scenes, times 3 seeds"


@register("09.2", "09_ablations", "value",
          "In the paper's tab:loss analysis:7Scene, the ratio G+C+R / G of the Average median position errors, to "
          "three decimals")
def _check_09_2(answer: Any) -> Optional[str]:
    from ..evaluate import PAPER_RESULTS

    t = PAPER_RESULTS["tab:loss analysis:7Scene"]
    want = t["G+C+R"]["Average"][0] / t["G"]["Average"][0]
    v = _late_number(answer)
    if v is None:
        return "give one number"
    if _late_close(v, want, rtol=0, atol=5e-4):  # three decimals, rounded correctly (0.86 is 8.7e-4 off)
        return None
    if _late_close(v, 1 / want, rtol=2e-3):
        return "the other way round: G+C+R divided by G (below 1 means the relative terms help)"
    if _late_close(v, t["G+C+R"]["Average"][1] / t["G"]["Average"][1], rtol=2e-3):
        return "that is the orientation ratio; the question asks for position (metres)"
    if _late_close(v, t["Ours"]["Average"][0] / t["G"]["Average"][0], rtol=2e-3):
        return "that is the full model's ratio (Ours / G, with MDLoss); the question asks for G+C+R, without it"
    return _near_miss(v, want, "three decimals") or "read the Average row: G+C+R's position error divided by G's"


@register("09.3", "09_ablations", "choice",
          "In the paper's tab:dataset_details, which scene has the largest difference Random - Next of its GIST "
          "distances?")
def _check_09_3(answer: Any) -> Optional[str]:
    from ..evaluate import PAPER_RESULTS

    d = PAPER_RESULTS["tab:dataset_details"]
    key = {_late_text(k): k for k in d["Random"]}
    a = _late_text(answer)
    if a not in key:
        return f"answer with a scene name of the table: {', '.join(d['Random'])}"
    gap = {s: d["Random"][s] - d["Next"][s] for s in d["Random"]}
    best = max(gap, key=gap.get)
    if key[a] == best:
        return None
    if key[a] == max(d["Random"], key=d["Random"].get):
        return ("that scene has the largest Random distance, but its Next pairs are far apart too: subtract the "
                "Next column from the Random column")
    return "compute Random - Next for every scene of the table, Cambridge's included, and take the largest"


@register("09.4", "09_ablations", "choice",
          "Which columns of the reference table can reuse the runs of a finished loss-analysis suite in the same "
          "folder? Answer a set of column names")
def _check_09_4(answer: Any) -> Optional[str]:
    from ..ablate import TABLES

    names = {c: r.key for c, r, *_ in TABLES["reference"][2]}
    loss_keys = {r.key for _, r, *_ in TABLES["loss"][2]}
    want = {c for c, k in names.items() if k in loss_keys}  # the reference: the same training configuration
    if not isinstance(answer, (set, frozenset, list, tuple)) or not all(isinstance(a, str) for a in answer):
        example = next(c for c in names if c not in want)  # a wrong column: the example gives nothing away
        return f"answer with a set of column names, e.g. {{'{example}'}}"
    got = {a.strip() for a in answer}
    unknown = got - set(names)
    if unknown:
        return f"{', '.join(sorted(unknown))}: not a column of the reference table ({', '.join(names)})"
    if got == want:
        return None
    if want - got:
        return ("a column is reused when its configuration (terms, metric, pairs) is one of the loss table's: "
                "compare Run keys, not names (the full model appears under two names)")
    return "Random pairs are not in the loss-analysis table: that column must be trained"
