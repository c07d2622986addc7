"""Exercise checks of notebook 08, full training (``notebooks/08_full_training.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import (
    _late_close, _late_first_match, _late_gen, _late_gradcheck, _late_number, _late_scalar, _late_text, _near_miss,
)


@register("08.1", "08_full_training", "value",
          "With s_x = 0.5 and s_q = -2, by what factor does eq. final_loss weight L_q relative to L_x? (three "
          "significant digits)")
def _check_08_1(answer: Any) -> Optional[str]:
    import math

    import torch

    from ..losses import LearnedWeighting

    s_x, s_q = 0.5, -2.0
    w = LearnedWeighting(s_x, s_q)  # the reference: the module's weights of L_x and L_q, as its gradients
    L_x, L_q = torch.zeros((), requires_grad=True), torch.zeros((), requires_grad=True)
    g_x, g_q = torch.autograd.grad(w(L_x, L_q), (L_x, L_q))
    want = float(g_q / g_x)
    v = _late_number(answer)
    if v is None:
        return "give one number"
    if _late_close(v, want, rtol=5e-3):  # three significant digits are enough
        return None
    if _late_close(v, 1 / want):
        return "the inverse: L_q is multiplied by exp(-s_q), L_x by exp(-s_x); divide the first by the second"
    if _late_close(v, s_x - s_q) or _late_close(v, s_q - s_x):
        return "the weights are exponentials: exp(-s_q) / exp(-s_x)"
    if _late_close(v, math.exp(-s_q)):
        return "that is the weight of L_q alone; L_x has a weight too, exp(-s_x), which is not 1 here"
    if _late_close(v, math.exp(-s_q) * math.exp(-s_x)):
        return "that is the product of the two weights; the question asks for their ratio"
    return _near_miss(v, want, "three significant digits") or (
        "L_x is multiplied by exp(-s_x), L_q by exp(-s_q): take the ratio")


@register("08.2", "08_full_training", "value",
          "The cosine schedule from lr 4e-3 to 0 over 10,200 steps (the demo's): its lr at step 9,180, 90 % in? (three "
          "significant digits)")
def _check_08_2(answer: Any) -> Optional[str]:
    import math

    import torch

    from ..build import build_scheduler
    from ..config import Config

    lr0, total, k = 4e-3, 10_200, 9_180
    opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=lr0)
    sched = build_scheduler(Config.preset("cpu", schedule="cosine"), opt, total)
    want = sched.base_lrs[0] * sched.lr_lambdas[0](k)  # the reference: the trainer's own schedule at step k
    v = _late_number(answer)
    if v is None:
        return "give one number, the learning rate itself"
    if _late_close(v, want, rtol=5e-3, atol=1e-9):  # three significant digits are enough
        return None
    t = k / total
    return _late_first_match(v, [
        (want / lr0, "that is the factor (1 + cos(pi k / T)) / 2; multiply it by the start lr 4e-3"),
        (lr0 * (1 - t), "that is a linear decay; the schedule is a half cosine, (1 + cos(pi k / T)) / 2"),
        (lr0 * math.cos(math.pi * t / 2), "that is a quarter cosine; the schedule runs over half a period: "
                                          "lr0 (1 + cos(pi k / T)) / 2"),
        (lr0 * (1 + math.cos(math.pi * t)), "halve it: the factor (1 + cos) / 2 runs from 1 to 0"),
        (lr0 * (1 + math.cos(math.pi * (1 - t))) / 2, "that is the lr 10 % into the run; k / T is 0.9 here"),
        # the start lr, and the cosine taken in degrees ((1 + cos 2.83 degrees) / 2 = 0.9994): one hint for both
        (lr0, "that is about the start lr; by step 9,180 the schedule has decayed it (if you computed the cosine, "
              "it takes radians: cos(pi k / T))"),
    ], rtol=5e-3) or _near_miss(v, want, "three significant digits") or (
        "lr_k = lr0 (1 + cos(pi k / T)) / 2 with k / T = 0.9 (rgsiam.build.build_scheduler)")


@register("08.3", "08_full_training", "implement",
          "Write comprehensive_loss(L_x, L_q, L_md, s_x, s_q), eq. final_loss")
def _check_08_3(fn: Any) -> Optional[str]:
    import math

    import torch

    from ..losses import LearnedWeighting

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for L_x, L_q, L_md, s_x, s_q in ((1.7, 0.3, 0.02, 0.4, -2.5), (0.6, 0.9, 0.5, -1.0, 0.7)):
        t = [torch.tensor(v, dtype=torch.float64) for v in (L_x, L_q, L_md, s_x, s_q)]
        got = _late_scalar(fn(*t), "comprehensive_loss")
        with torch.no_grad():
            want = float(LearnedWeighting(s_x, s_q).double()(t[0], t[1]) + t[2])
        if abs(float(got) - want) < 1e-6:
            continue
        ex, eq = math.exp(-s_x), math.exp(-s_q)
        return _late_first_match(float(got), [
            (L_x * ex + L_q * eq + L_md, "add the regularisers + s_x + s_q: without them s runs to +infinity"),
            (L_x / ex + s_x + L_q / eq + s_q + L_md, "the weights are exp(-s), not exp(s)"),
            (L_x * ex + s_x + L_q * eq + s_q, "add MDLoss, unweighted"),
            ((L_x * ex + s_x + L_q * eq + s_q) + L_md * eq, "MDLoss is added unweighted"),
        ], rtol=1e-6) or "L = L_x exp(-s_x) + s_x + L_q exp(-s_q) + s_q + L_MD"
    args = [torch.tensor(v, dtype=torch.float64) for v in (1.2, 0.4, 0.1, 0.2, -2.0)]
    if not _late_gradcheck(fn, *args):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("08.4", "08_full_training", "choice",
          "Which image transform does testing apply: 'random crop' or 'centre crop'?")
def _check_08_4(answer: Any) -> Optional[str]:
    import torch

    from ..data import small_transforms

    a = _late_text(answer)
    if a not in ("randomcrop", "centrecrop", "centercrop"):
        return "answer 'random crop' or 'centre crop'"
    img = torch.rand(3, 48, 64, generator=_late_gen(8))
    tf = small_transforms(32, train=False)
    deterministic = torch.equal(tf(img), tf(img))  # the reference: the test transform gives one answer per image
    if (a != "randomcrop") == deterministic:
        return None
    return "a test image must always give the same prediction: random crops are data augmentation for training"
