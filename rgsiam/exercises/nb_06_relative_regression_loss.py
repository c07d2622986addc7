"""Exercise checks of notebook 06, relative regression loss (``notebooks/06_relative_regression_loss.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import (
    _late_first_match, _late_gen, _late_grad_hint, _late_gradcheck, _late_number, _late_scalar,
    _late_text, _late_unit_quats,
)


@register("06.1", "06_relative_regression_loss", "value",
          "How many inputs does the RPRU's first layer have with the paper's ResNet50 backbone?")
def _check_06_1(answer: Any) -> Optional[str]:
    import torch

    from ..model import SiameseNet

    with torch.device("meta"):  # the reference network, built without allocating its weights
        net = SiameseNet("resnet50")
    d, want = net.feat_dim, net.rpru.fc.in_features
    v = _late_number(answer)
    if v is None:
        return "give a whole number (the length of the RPRU's input vector)"
    if v == want:
        return None
    if v == d:
        return f"{d} is one image's feature; the RPRU reads the two features of the pair, concatenated"
    if v == 1024:
        return "1024 is the width of the RPRU's hidden layer, its output; the question asks for its input"
    return "the RPRU's input is [f, f_ref]: count the numbers in both ResNet50 features"


@register("06.2", "06_relative_regression_loss", "choice",
          "Which parameter groups does MDLoss (L_MD, computed on the features f and f_ref) send a gradient to? "
          "'backbone', 'backbone+gpru', 'backbone+rpru' or 'gpru+rpru'")
def _check_06_2(answer: Any) -> Optional[str]:
    import torch

    from ..losses import metric_distance_loss
    from ..model import SiameseNet

    options = ("backbone", "backbone+gpru", "backbone+rpru", "gpru+rpru")
    a = _late_text(answer)
    if a not in options:
        return f"answer with one of {', '.join(repr(o) for o in options)}"
    with torch.random.fork_rng(devices=[]):  # leave the student's random state as it was
        torch.manual_seed(0)
        model = SiameseNet("compact").eval()  # the reference: which groups get a gradient on a random pair batch
    img, img_ref = torch.rand(2, 3, 32, 32, generator=_late_gen(6)), torch.rand(2, 3, 32, 32, generator=_late_gen(7))
    out = model(img, img_ref)
    q = torch.tensor([[1.0, 0, 0, 0]] * 2)
    x, x_ref = torch.zeros(2, 3), torch.full((2, 3), 10.0)  # poses 17 m apart: a margin no feature distance meets
    metric_distance_loss(out.cur.feat, out.ref.feat, x, q, x_ref, q).backward()
    got = [p for p in ("backbone", "gpru", "rpru")
           if any(w.grad is not None and bool(w.grad.abs().sum() > 0) for w in getattr(model, p).parameters())]
    if a == "+".join(got):
        return None
    if "gpru" in a:
        return "L_MD is computed on the features f, f_ref, before any head: does its graph pass through the GPRU?"
    if "rpru" in a:
        return "the RPRU reads the features, but L_MD does not read the RPRU: where does its graph end?"
    return "follow the graph of L_MD back from the loss, through f and f_ref"


@register("06.3", "06_relative_regression_loss", "implement",
          "Write rel_r_loss(x_rel_pred, q_rel_pred, x_rel, q_rel) -> (L_Rx, L_Rq), "
          "eqs. direc_rel_pos_loss and direc_rel_ort_loss")
def _check_06_3(fn: Any) -> Optional[str]:
    import torch

    from ..geometry import qhemisphere, qnormalize
    from ..losses import relative_regression_loss as ref_fn

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for seed, scale in ((0, 3.0), (1, 0.2)):
        g = _late_gen(seed)
        x_rel = 0.3 * torch.randn(5, 3, generator=g, dtype=torch.float64)
        q_rel = _late_unit_quats(5, g)
        x_pred = x_rel + 0.2 * torch.randn(5, 3, generator=g, dtype=torch.float64)
        q_pred = scale * (q_rel + 0.3 * torch.randn(5, 4, generator=g, dtype=torch.float64))  # raw, not unit
        x_pred[0], q_pred[0] = x_rel[0], scale * q_rel[0]  # an exact prediction: zero distances
        q_pred[1] = -scale * q_rel[1]  # the same rotation with the other sign: zero in the sign-invariant L_Rq
        out = fn(x_pred, q_pred, x_rel, q_rel)
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            return "return a pair (L_Rx, L_Rq)"
        lx, lq = _late_scalar(out[0], "L_Rx"), _late_scalar(out[1], "L_Rq")
        rx, rq = ref_fn(x_pred, q_pred, x_rel, q_rel)
        dx, dq = (x_rel - x_pred).norm(dim=1), (q_rel - qnormalize(q_pred)).norm(dim=1)
        dq_min = torch.minimum(dq, (q_rel + qnormalize(q_pred)).norm(dim=1))  # the sign-invariant distance
        if abs(lx - rq) < 1e-9 and abs(lq - rx) < 1e-9:
            return "the two losses are swapped: return (L_Rx, L_Rq), position first"
        if not torch.allclose(lx, rx, rtol=1e-6, atol=1e-9):
            return _late_first_match(float(lx), [
                (0.0, "L_Rx is 0: compute the distance ||x_rel - x_rel_pred|| for each pair"),
                (float(dx.sum()), "L_Rx is summed over the batch; the module averages it (mean over pairs)"),
                (float(dx.pow(2).mean()), "L_Rx uses the L2 norm itself, not its square"),
                (float((x_rel - x_pred).norm()), "take the norm per pair (dim=1), then the mean over the batch"),
            ]) or "L_Rx differs from mean_n ||x_rel - x_rel_pred||_2 on a random batch"
        if not torch.allclose(lq, rq, rtol=1e-6, atol=1e-9):
            return _late_first_match(float(lq), [
                (0.0, "L_Rq is 0: compute ||q_rel - q_rel_pred / ||q_rel_pred|| || for each pair"),
                (float(dq.mean()), "q and -q are one rotation: take the smaller of the distances to q_rel and "
                                   "-q_rel for each pair (pair 1 is predicted with the other sign)"),
                (float((q_rel - q_pred).norm(dim=1).mean()),
                 "normalise the predicted quaternion first: the RPRU outputs a raw 4-vector, not a unit quaternion"),
                (float(dq_min.sum()), "L_Rq is summed over the batch; the module averages it (mean over pairs)"),
                (float(dq_min.pow(2).mean()), "L_Rq uses the L2 norm itself, not its square"),
                (float((q_rel - qhemisphere(qnormalize(q_pred))).norm(dim=1).mean()),
                 "flipping the prediction onto w >= 0 is not sign-invariance: two close rotations can lie on both "
                 "sides of w = 0; take the smaller of the distances to q_rel and -q_rel for each pair"),
            ]) or "L_Rq differs from mean_n min(||q_rel -+ q_rel_pred/||q_rel_pred|| ||_2) on a random batch"
    g = _late_gen(2)
    x_rel, q_rel = torch.randn(4, 3, generator=g, dtype=torch.float64), _late_unit_quats(4, g)
    x_pred = x_rel + torch.randn(4, 3, generator=g, dtype=torch.float64)
    q_pred = 2.0 * (q_rel + 0.5 * torch.randn(4, 4, generator=g, dtype=torch.float64))
    hint = _late_grad_hint(lambda a, b: sum(fn(a, b, x_rel, q_rel)), x_rel, q_rel)  # exact: zero distances
    if hint:
        return hint
    if not _late_gradcheck(lambda a, b: sum(fn(a, b, x_rel, q_rel)), x_pred, q_pred):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("06.4", "06_relative_regression_loss", "choice",
          "The pair (cur, ref) has relative pose (x_rel, q_rel). What is the relative pose of the swapped pair "
          "(ref, cur)? 'a': (-x_rel, conj(q_rel)), 'b': (x_rel, conj(q_rel)), 'c': (-x_rel, q_rel), 'd': (x_rel, q_rel)")
def _check_06_4(answer: Any) -> Optional[str]:
    import torch

    from ..geometry import qconj, quat_distance, relative_pose

    a = _late_text(answer)
    if a not in ("a", "b", "c", "d"):
        return "answer with one letter: 'a', 'b', 'c' or 'd'"
    g = _late_gen(4)
    x, x_ref = torch.randn(6, 3, generator=g, dtype=torch.float64), torch.randn(6, 3, generator=g, dtype=torch.float64)
    q, q_ref = _late_unit_quats(6, g), _late_unit_quats(6, g)
    x_rel, q_rel = relative_pose(x, q, x_ref, q_ref)
    x_sw, q_sw = relative_pose(x_ref, q_ref, x, q)  # the reference: eqs. e:rel_pos, e:rel_ort on the swapped pair
    options = {"a": (-x_rel, qconj(q_rel)), "b": (x_rel, qconj(q_rel)), "c": (-x_rel, q_rel), "d": (x_rel, q_rel)}
    xo, qo = options[a]
    same_q = bool((quat_distance(qo, q_sw) < 1e-9).all())  # q and -q are one rotation
    if torch.allclose(xo, x_sw) and same_q:
        return None
    if not torch.allclose(xo, x_sw):
        return "x_rel = x - x_ref: swapping the two images swaps the terms of the difference"
    return "the position part is right; for the rotation, write eq. e:rel_ort for the swapped pair and compare it with q_rel"
