"""Exercise checks of notebook 07, metric distance loss (``notebooks/07_metric_distance_loss.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import (
    _late_close, _late_first_match, _late_gen, _late_grad_hint, _late_gradcheck, _late_number,
    _late_scalar, _late_unit_quats, _near_miss,
)


def _late_md_batch(seed: int) -> tuple:
    """A float64 batch for MDLoss: some pairs inside their margin, some outside, an antipodal reference
    quaternion (d_q = 0), a nearly antipodal one (d_q small, literal ||q - q_ref|| near 2), a close pair on both
    sides of w = 0 (d_q small, its hemisphere distance near 2), identical features."""
    import torch

    from ..geometry import qnormalize

    g = _late_gen(seed)
    B, D = 8, 5
    f = torch.randn(B, D, generator=g, dtype=torch.float64)
    step = torch.randn(B, D, generator=g, dtype=torch.float64)
    step[:4] *= 0.05  # close features: inside the margin
    step[4:] *= 5.0   # far features: outside the margin, the hinge is 0
    f_ref = f + step
    f_ref[1] = f[1]   # identical features: d = 0
    x = torch.randn(B, 3, generator=g, dtype=torch.float64)
    x_ref = x + 0.3 * torch.randn(B, 3, generator=g, dtype=torch.float64)
    q = _late_unit_quats(B, g)
    q_ref = qnormalize(q + 0.2 * torch.randn(B, 4, generator=g, dtype=torch.float64))
    q_ref[0] = -q[0]                                                              # antipodal: the same rotation
    q_ref[2] = -qnormalize(q[2] + 0.02 * torch.randn(4, generator=g, dtype=torch.float64))  # nearly antipodal
    # a pair across w = 0: close rotations whose stored signs differ, so the hemisphere w >= 0 puts them ~2 apart
    q[3] = qnormalize(torch.tensor([0.05, 0.6, -0.5, 0.62], dtype=torch.float64))
    q_ref[3] = qnormalize(torch.tensor([-0.05, 0.6, -0.5, 0.62], dtype=torch.float64))
    return f, f_ref, x, q, x_ref, q_ref


@register("07.1", "07_metric_distance_loss", "implement",
          "Write md_loss(f, f_ref, x, q, x_ref, q_ref, alpha=10.0), eq. e:metric_distance_loss, "
          "with the sign-invariant d_q")
def _check_07_1(fn: Any) -> Optional[str]:
    import torch

    from ..geometry import qhemisphere
    from ..losses import metric_distance_loss as ref_fn

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for seed, alpha in ((0, 10.0), (1, 3.0)):
        f, f_ref, x, q, x_ref, q_ref = _late_md_batch(seed)
        got = _late_scalar(fn(f, f_ref, x, q, x_ref, q_ref, alpha), "metric_distance_loss")
        want = ref_fn(f, f_ref, x, q, x_ref, q_ref, alpha=alpha)
        if torch.allclose(got, want, rtol=1e-6, atol=1e-12):
            continue
        n = f.shape[0]
        d = (f - f_ref).norm(dim=1)
        d_x = (x - x_ref).norm(dim=1)
        d_q = torch.minimum((q - q_ref).norm(dim=1), (q + q_ref).norm(dim=1))
        lit = (q - q_ref).norm(dim=1)
        hemi = (qhemisphere(q) - qhemisphere(q_ref)).norm(dim=1)
        m = d_x + alpha * d_q
        h = torch.clamp(m - d, min=0)
        return _late_first_match(float(got), [
            (0.0, "your loss is 0, but some pairs have features closer than their margin d_x + alpha d_q"),
            (float(h.pow(2).mean()), "the paper divides the sum by 2N: the mean is twice too large"),
            (float(h.pow(2).sum()), "divide the sum of squared hinges by 2N"),
            (float(h.sum() / (2 * n)), "square the hinge: max(d_x + alpha d_q - d, 0)^2"),
            (float((m - d).pow(2).sum() / (2 * n)),
             "pairs whose features are already further apart than the margin must add 0: clamp at 0 first"),
            (float(torch.clamp(d - m, min=0).pow(2).sum() / (2 * n)),
             "wrong sign: the hinge is max(margin - d, 0), it acts on pairs whose features are too close"),
            (float(torch.clamp(d_x + alpha * lit - d, min=0).pow(2).sum() / (2 * n)),
             "q and -q are one rotation: d_q = min(||q - q_ref||, ||q + q_ref||) (see geometry.quat_distance)"),
            (float(torch.clamp(d_x + alpha * hemi - d, min=0).pow(2).sum() / (2 * n)),
             "the hemisphere w >= 0 does not make d_q sign-invariant: two close rotations on both sides of w = 0 "
             "end up about 2 apart; take min(||q - q_ref||, ||q + q_ref||)"),
            (float(torch.clamp(d_x + 10.0 * d_q - d, min=0).pow(2).sum() / (2 * n)),
             "use the alpha argument; you kept alpha = 10"),
        ]) or "your value differs from 1/(2N) sum max(d_x + alpha d_q - d, 0)^2 on a random batch"
    f, f_ref, x, q, x_ref, q_ref = _late_md_batch(0)
    try:
        default = _late_scalar(fn(f, f_ref, x, q, x_ref, q_ref), "metric_distance_loss")
    except TypeError:
        return "give alpha a default value of 10.0 (the paper's)"
    if not torch.allclose(default, ref_fn(f, f_ref, x, q, x_ref, q_ref), rtol=1e-6, atol=1e-12):
        return "the default alpha must be 10.0 (the paper's)"
    hint = _late_grad_hint(lambda a, b: fn(a, b, x, q, x_ref, q_ref), f, f_ref)  # row 1 has d = 0
    if hint:
        return hint
    f_ref = f_ref.clone()
    f_ref[1] = f[1] + 0.03  # gradcheck away from d = 0
    if not _late_gradcheck(lambda a, b: fn(a, b, x, q, x_ref, q_ref), f, f_ref):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("07.2", "07_metric_distance_loss", "implement",
          "Write triplet(f_a, f_p, f_n, margin=1e-3), eq. triplet: squared distances, summed over the batch")
def _check_07_2(fn: Any) -> Optional[str]:
    import torch

    from ..losses import triplet_loss as ref_fn

    if not callable(fn):
        return "pass your function itself (its name, no parentheses)"
    for seed, margin in ((0, 0.5), (1, 2.0)):
        g = _late_gen(10 + seed)
        f_a = torch.randn(8, 4, generator=g, dtype=torch.float64)
        f_p = f_a + 0.7 * torch.randn(8, 4, generator=g, dtype=torch.float64)
        f_n = f_a + 0.7 * torch.randn(8, 4, generator=g, dtype=torch.float64)
        got = _late_scalar(fn(f_a, f_p, f_n, margin), "triplet_loss")
        want = ref_fn(f_a, f_p, f_n, margin=margin)
        if torch.allclose(got, want, rtol=1e-6, atol=1e-12):
            continue
        pos2, neg2 = (f_a - f_p).pow(2).sum(1), (f_a - f_n).pow(2).sum(1)
        pos, neg = pos2.sqrt(), neg2.sqrt()
        return _late_first_match(float(got), [
            (0.0, "your loss is 0, but some triplets have the negative closer than the positive plus the margin"),
            (float(torch.clamp(pos2 - neg2 + margin, min=0).mean()), "eq. triplet sums over the batch; you averaged"),
            (float(torch.clamp(pos - neg + margin, min=0).sum()),
             "eq. triplet uses squared distances ||f_a - f_p||^2, not the distances"),
            (float((pos2 - neg2 + margin).sum()), "keep the hinge [.]_+: satisfied triplets add 0"),
            (float(torch.clamp(neg2 - pos2 + margin, min=0).sum()),
             "wrong sign: the positive (the reference) should be the closer one, [d_p^2 - d_n^2 + m]_+"),
            (float(torch.clamp(pos2 - neg2 + 1e-3, min=0).sum()), "use the margin argument"),
        ]) or "your value differs from sum_n [||f_a - f_p||^2 - ||f_a - f_n||^2 + m]_+ on a random batch"
    g = _late_gen(13)
    f_a = torch.randn(8, 4, generator=g, dtype=torch.float64)
    f_p, f_n = f_a + 0.01 * torch.randn(8, 4, generator=g, dtype=torch.float64), f_a.clone()  # hinge ~ margin
    f_n[:4] += 0.01 * torch.randn(4, 4, generator=g, dtype=torch.float64)
    try:
        default = _late_scalar(fn(f_a, f_p, f_n), "triplet_loss")
    except TypeError:
        return "give margin a default value of 1e-3 (the paper's)"
    if not torch.allclose(default, ref_fn(f_a, f_p, f_n), rtol=1e-6, atol=1e-12):
        return "the default margin must be 1e-3 (the paper's)"
    g = _late_gen(12)
    f_a = torch.randn(6, 4, generator=g, dtype=torch.float64)
    f_p, f_n = f_a + torch.randn(6, 4, generator=g, dtype=torch.float64), f_a + torch.randn(6, 4, generator=g, dtype=torch.float64)
    if not _late_gradcheck(lambda a, p, n_: fn(a, p, n_, 0.1), f_a, f_p, f_n):
        return "the values are right but the gradient is not (float64 gradcheck): keep everything in torch"
    return None


@register("07.3", "07_metric_distance_loss", "value",
          "Duplicate every sample of a batch (the batch doubles, the per-sample values stay): by what factor do "
          "the triplet loss and MDLoss change? Answer (triplet, MDLoss)")
def _check_07_3(answer: Any) -> Optional[str]:
    import torch

    from ..losses import metric_distance_loss, triplet_loss

    values = answer.tolist() if hasattr(answer, "tolist") and not isinstance(answer, (tuple, list)) else answer
    if not isinstance(values, (tuple, list)) or len(values) != 2:
        return "answer with a pair of numbers: (factor for the triplet loss, factor for MDLoss)"
    t, m = _late_number(values[0]), _late_number(values[1])
    if t is None or m is None:
        return "both factors must be numbers"
    f, f_ref, x, q, x_ref, q_ref = _late_md_batch(3)
    def dbl(*ts):
        return [torch.cat([a, a]) for a in ts]
    r_t = float(triplet_loss(*dbl(f, f_ref, x.new_zeros(f.shape)), margin=1.0) / triplet_loss(f, f_ref, x.new_zeros(f.shape), margin=1.0))
    r_m = float(metric_distance_loss(*dbl(f, f_ref, x, q, x_ref, q_ref)) / metric_distance_loss(f, f_ref, x, q, x_ref, q_ref))
    ok_t, ok_m = _late_close(t, r_t), _late_close(m, r_m)
    if ok_t and ok_m:
        return None
    if not ok_t:
        return "the triplet loss is a plain sum over the batch: twice as many equal terms"
    return "MDLoss divides its sum by 2N: the sum and N both double"


@register("07.4", "07_metric_distance_loss", "value",
          "The MDLoss margin d_x + alpha d_q (alpha = 10) of a pair taken 0.1 m apart whose orientations differ "
          "by a 60 degree rotation, to three significant digits")
def _check_07_4(answer: Any) -> Optional[str]:
    import math

    import torch

    from ..geometry import axis_angle_to_quat, qmul, quat_distance

    v = _late_number(answer)
    if v is None:
        return "give one number (the margin, in the loss's units)"
    theta = math.radians(60.0)  # large enough that d_q (0.518) and the half angle in radians (0.524) differ
    axis = torch.tensor([0.48, -0.6, 0.64], dtype=torch.float64)  # a unit axis
    q = axis_angle_to_quat(torch.tensor([0.2, 0.1, -0.3], dtype=torch.float64))
    q_ref = qmul(q, axis_angle_to_quat(theta * axis))  # q rotated by a further 60 degrees
    want = 0.1 + 10.0 * float(quat_distance(q, q_ref))  # the reference, from the module
    if _late_close(v, want):
        return None
    return _late_first_match(round(v, 3), [
        (round(0.1 + 10 * theta, 3), "d_q is the distance between the two unit quaternions, not the angle"),
        (round(0.1 + 10 * theta / 2, 3), "d_q is the distance between the two unit quaternions, not the half angle"),
        (round(0.1 + 10 * 60.0, 3), "d_q is the distance between the two unit quaternions, not the angle"),
        (round(0.1 + 10 * 2 * math.sin(theta / 2), 3),
         "a unit quaternion holds cos and sin of *half* the rotation angle: write both quaternions for rotations "
         "about one axis and subtract"),
        (round(10 * 2 * math.sin(theta / 4), 3), "add the position part d_x = 0.1 m"),
    ], rtol=2e-3) or _near_miss(v, want, "three significant digits") or (
        "margin = d_x + alpha d_q, d_q the distance between the two unit quaternions (section 1): write both for "
        "rotations about one axis and take the length of the difference")
