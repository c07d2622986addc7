"""Exercise checks of notebook 10, image similarity (``notebooks/10_image_similarity.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _late_gen, _late_number, _late_text


@register("10.1", "10_image_similarity", "value",
          "How long is a GIST descriptor with 3 scales of 6 orientations each on a 2 x 2 grid?")
def _check_10_1(answer: Any) -> Optional[str]:
    import torch

    from ..gist import gist

    want = gist(torch.rand(1, 3, 32, 32, generator=_late_gen(10)), size=32, orientations=(6, 6, 6), blocks=2,
                boundary=8).shape[1]
    v = _late_number(answer)
    if v is None:
        return "give a whole number"
    if v == want:
        return None
    if v == 3 * 6:
        return "that is the number of filters; each contributes one number per block of the grid"
    if v == 3 * 6 * 2:
        return "a 2 x 2 grid has 4 blocks"
    return "filters (scales x orientations) times blocks (2 x 2)"


@register("10.2", "10_image_similarity", "choice",
          "In the paper's tab:dataset_details, which Cambridge scene has its Next / Random ratio closest to 1?")
def _check_10_2(answer: Any) -> Optional[str]:
    from ..evaluate import PAPER_RESULTS
    from ..suite import PAPER_SCENES

    d = PAPER_RESULTS["tab:dataset_details"]
    cam = list(PAPER_SCENES["outdoor"])
    key = {_late_text(k): k for k in d["Next"]}
    a = _late_text(answer)
    if a not in key:
        return f"answer with a Cambridge scene name of the table: {', '.join(cam)}"
    if key[a] not in cam:
        return f"{key[a]} is a 7-Scenes scene; the question asks for a Cambridge scene ({', '.join(cam)})"
    best = min(cam, key=lambda s: abs(1 - d["Next"][s] / d["Random"][s]))
    if key[a] == best:
        return None
    if key[a] == max(cam, key=lambda s: d["Next"][s]):
        return ("that scene has the largest Next distance, but also the largest Random one: compare the ratio "
                "Next / Random, not the Next column")
    return ("compute Next / Random for each Cambridge scene: the ratio closest to 1 means Next pairs are hardly more "
            "similar than Random ones")


@register("10.3", "10_image_similarity", "choice",
          "The GIST distance between an image (intensities in [0, 1]) and the same image after a gamma change, "
          "every intensity raised to the power 0.8: 'a': under 0.01, 'b': 0.01 to 0.2, 'c': over 0.2?")
def _check_10_3(answer: Any) -> Optional[str]:
    import torch

    from ..gist import gist_distance

    a = _late_text(answer)
    if a not in ("a", "b", "c"):
        return "answer with one letter: 'a', 'b' or 'c'"
    img = torch.rand(1, 3, 40, 40, generator=_late_gen(11))
    img = torch.nn.functional.avg_pool2d(img, 3, stride=1, padding=1)  # some structure at several scales
    d = float(gist_distance(img, img ** 0.8, size=32, boundary=8))  # the reference, from the module
    want = "a" if d < 0.01 else "b" if d < 0.2 else "c"
    if a == want:
        return None
    if a == "a":
        return ("step 1's min-max stretch undoes a change I -> a I + b (a > 0) and nothing else: is I ** 0.8 a "
                "straight line in I? It brightens dark pixels more than bright ones")
    if a > want:
        return ("a gamma change moves no edge and adds no structure: every block keeps its structure, only the "
                "contrast between dark and bright parts changes a little")
    return "compute gist_distance(img, img ** 0.8) for a frame and compare it with the shifted view's of section 6"


@register("10.4", "10_image_similarity", "implement",
          "Write block_energy(resp, blocks=4): (F, S, S) response magnitudes -> (F * blocks^2,) block means in "
          "LMgist's order")
def _check_10_4(fn: Any) -> Optional[str]:
    import torch

    from ..gist import _block_weights

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for S, blocks in ((16, 4), (10, 3)):
        resp = torch.rand(3, S, S, generator=_late_gen(S), dtype=torch.float64)
        P = _block_weights(S, blocks).double()  # (blocks, S): LMgist's downN averaging weights
        grid = P @ resp @ P.T  # (F, row block, column block)
        want = grid.transpose(-1, -2).reshape(-1)  # per filter, column by column (MATLAB's order)
        got = fn(resp, blocks)
        if not isinstance(got, torch.Tensor) or got.shape != want.shape:
            return f"return a 1-d tensor of F * blocks^2 = {want.numel()} numbers"
        got = got.double()
        if torch.allclose(got, want, atol=1e-9):
            continue
        if torch.allclose(got, grid.reshape(-1), atol=1e-9):
            return "row by row: LMgist (MATLAB) lists the blocks column by column within each filter"
        if torch.allclose(got.sort().values, want.sort().values, atol=1e-9):
            return "the right numbers in the wrong order: filter by filter, and within a filter column by column"
        if S == 10:
            return "with S not divisible by blocks, block k spans floor(linspace(0, S, blocks + 1)) [k : k + 1]"
        return "each number is the mean of one response map over one block of the grid"
    return None
