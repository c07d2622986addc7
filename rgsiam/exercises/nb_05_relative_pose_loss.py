"""Exercise checks of notebook 05, relative pose loss (``notebooks/05_relative_pose_loss.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _as_bool, _as_tuple, _close, _gradcheck, _number, _rand_quats, _tensor_like


@register("05.1", "05_relative_pose_loss", "value",
          "L_Cx for predictions x_hat = x + d, x_ref_hat = x_ref + d (constant d, exact orientations).")
def _check_05_1(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    q, q_ref = _rand_quats(3, 51), _rand_quats(3, 52)
    g = torch.Generator().manual_seed(51)
    x, x_ref = torch.randn(len(q), 3, generator=g, dtype=torch.float64), torch.randn(len(q), 3, generator=g, dtype=torch.float64)
    d = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    x_rel, q_rel = G.relative_pose(x, q, x_ref, q_ref)
    ref = L.relative_pose_loss(x + d, q, x_ref + d, q_ref, x_rel, q_rel)[0].item()
    a = _number(answer)
    if _close(a, ref, 1e-6):
        return None
    if _close(a, d.norm().item(), 1e-3) or _close(a, 2 * d.norm().item(), 1e-3):
        return "the offset is common to both predictions: (x + d) - (x_ref + d) = x - x_ref"
    return "write x_rel_hat = x_hat - x_ref_hat with the offsets and compare it with x_rel"


@register("05.2", "05_relative_pose_loss", "value",
          "With q_ref_hat exact and q_hat off by 7°, by how many degrees is q_rel_hat off?")
def _check_05_2(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G

    q, q_ref = _rand_quats(4, 53), _rand_quats(4, 54)
    err = G.axis_angle_to_quat(torch.tensor([0.3, -0.5, 0.2], dtype=torch.float64) / math.sqrt(0.38) * math.radians(7))
    _, q_rel = G.relative_pose(torch.zeros(len(q), 3), q, torch.zeros(len(q), 3), q_ref)
    _, q_rel_hat = G.relative_pose(torch.zeros(len(q), 3), G.qmul(q, err), torch.zeros(len(q), 3), q_ref)
    ref = G.rotation_error_deg(q_rel_hat, q_rel)
    a = _number(answer)
    if torch.allclose(ref, torch.full_like(ref, a), atol=1e-2):
        return None
    if _close(a, 14.0, 0.05) or _close(a, 3.5, 0.05):
        return "conj(q_ref) multiplies both q and q_hat the same way: the error is neither doubled nor halved"
    if _close(a, math.radians(ref.mean().item()), 1e-3):
        return "that is in radians: give the angle in degrees"
    return ("write q_hat = q e with e the 7° error rotation, form q_rel_hat = conj(q_ref) q_hat, and compare it "
            "with q_rel = conj(q_ref) q")


@register("05.3", "05_relative_pose_loss", "choice",
          "True or False: rotating both predictions in the camera frame (q -> q r) leaves L_Cq unchanged in general.")
def _check_05_3(answer: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    answer = _as_bool(answer)
    if answer is None:
        return "answer True or False"
    q, q_ref = _rand_quats(6, 55), _rand_quats(6, 56)
    g = torch.Generator().manual_seed(55)
    qp = q + 0.1 * torch.randn(q.shape, generator=g, dtype=torch.float64)
    qrp = q_ref + 0.1 * torch.randn(q.shape, generator=g, dtype=torch.float64)
    r = G.qnormalize(torch.tensor([0.9, 0.2, -0.3, 0.1], dtype=torch.float64))
    z = torch.zeros(len(q), 3, dtype=torch.float64)
    _, q_rel = G.relative_pose(z, q, z, q_ref)
    cq0 = L.relative_pose_loss(z, qp, z, qrp, z, q_rel)[1]
    cq1 = L.relative_pose_loss(z, G.qmul(G.qnormalize(qp), r), z, G.qmul(G.qnormalize(qrp), r), z, q_rel)[1]
    ref = bool(abs(cq1 - cq0) < 1e-9)
    if answer == ref:
        return None
    return ("conj(q_ref r) (q r) = conj(r) q_rel r: same angle, rotated axis; L_Cq compares components, not angles"
            if answer else "try it: a common world rotation r q cancels in conj(r q_ref) (r q); a camera-frame one does not")


@register("05.4", "05_relative_pose_loss", "implement",
          "Write relative_pose(x, q, x_ref, q_ref) -> (x_rel, q_rel): eqs. e:rel_pos and e:rel_ort, q_rel on w >= 0.")
def _check_05_4(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    if not callable(fn):
        return "the answer is a function: def relative_pose(x, q, x_ref, q_ref): ... returning (x_rel, q_rel)"
    q, q_ref = _rand_quats(7, 57), _rand_quats(7, 58)
    q_ref[-1] = -q[-1]  # antipodal pair: the product is -identity, which the hemisphere w >= 0 makes identity
    # a pair 180° apart: the product has w = 0 exactly, where a hemisphere written with sign(w) would zero it
    q_ref[-2] = q[-2]
    q[-2] = G.qmul(q_ref[-2], torch.tensor([0.0, 0.0, -0.6, 0.8], dtype=torch.float64))
    g = torch.Generator().manual_seed(57)
    x, x_ref = torch.randn(len(q), 3, generator=g, dtype=torch.float64), torch.randn(len(q), 3, generator=g, dtype=torch.float64)
    rx, rq = G.relative_pose(x, q, x_ref, q_ref)
    out = _as_tuple(fn(x, q, x_ref, q_ref), 2, "relative_pose")
    ox, oq = _tensor_like(out[0], rx.shape, "x_rel"), _tensor_like(out[1], rq.shape, "q_rel")
    if not torch.allclose(ox, rx, atol=1e-9):
        if torch.allclose(ox, -rx, atol=1e-9):
            return "x_rel has the wrong sign: eq. e:rel_pos is x - x_ref"
        return "x_rel is wrong: eq. e:rel_pos is x - x_ref, in world coordinates"
    at_180 = rq[..., :1] == 0  # w = 0: both signs lie on w >= 0, and the exercise asks no more than that
    if not (torch.allclose(oq, rq, atol=1e-9) or torch.allclose(oq, torch.where(at_180, -rq, rq), atol=1e-9)):
        if torch.allclose(oq, torch.where(at_180, torch.zeros_like(rq), rq), atol=1e-9):
            return ("a rotation by exactly 180° (w = 0) came back as zero: torch.sign(0) is 0; flip where w < 0 "
                    "instead (torch.where, or G.qhemisphere)")
        if torch.allclose(oq, G.qmul(G.qconj(q_ref), q), atol=1e-9):
            return "the right product, but put q_rel on the hemisphere w >= 0 (G.qhemisphere), like every label"
        wrong = ((G.qmul(q, G.qconj(q_ref)), "that is q * conj(q_ref): the order is wrong, eq. e:rel_ort conjugates "
                                             "the reference and puts it first"),
                 (G.qmul(G.qconj(q), q_ref), "that is conj(q) * q_ref, the inverse: eq. e:rel_ort conjugates the "
                                             "reference"),
                 (G.qmul(q_ref, q), "the conjugate of q_ref is missing in eq. e:rel_ort"))
        for product, hint in wrong:  # with or without the hemisphere, which the exercise asks for
            if torch.allclose(oq, product, atol=1e-9) or torch.allclose(oq, G.qhemisphere(product), atol=1e-9):
                return hint
        return "q_rel is wrong: eq. e:rel_ort is a Hamilton product of q and the reference's conjugate"
    return _gradcheck(lambda a, b, c, d: torch.cat(fn(a, b, c, d), -1), (x[:3], q[:3], x_ref[:3], q_ref[:3]))


_SIGN_HINT = ("q and -q are one rotation, and q_rel_hat, q_rel can lie on opposite sides of w = 0 (rotations near "
              "180°): take min(||q_rel_hat - q_rel||, ||q_rel_hat + q_rel||) (G.quat_distance)")


def _rel_loss_hint(lq, qp, qrp, q_rel) -> Optional[str]:
    """The hint for an L_Cq value ``lq`` that one of the likely mistakes gives, each alone or combined: raw
    (unnormalised) predictions, the product in the wrong order, and a plain or hemisphere distance in place of the
    sign-invariant one. None if no combination gives ``lq``."""
    import itertools

    import torch

    from rgsiam import geometry as G

    def dist(a, kind):
        plain = (a - q_rel).norm(dim=-1)
        if kind == "plain":
            return plain
        if kind == "hemisphere":
            return (G.qhemisphere(a) - q_rel).norm(dim=-1)
        return torch.minimum(plain, (a + q_rel).norm(dim=-1))

    for unit, order, kind in itertools.product((True, False), ("right", "reversed"), ("min", "hemisphere", "plain")):
        a, b = (G.qnormalize(qp), G.qnormalize(qrp)) if unit else (qp, qrp)
        prod = G.qmul(G.qconj(b), a) if order == "right" else G.qmul(a, G.qconj(b))
        if not torch.allclose(lq, dist(prod, kind).mean(), atol=1e-8):
            continue
        if not unit:
            return "the predicted quaternions are used raw: normalise q_pred and q_ref_pred before eq. e:rel_ort"
        if order == "reversed":
            return "q_pred * conj(q_ref_pred) is the wrong order: eq. e:rel_ort puts the reference's conjugate first"
        return _SIGN_HINT
    return None


@register("05.5", "05_relative_pose_loss", "implement",
          "Write rel_loss(x_pred, q_pred, x_ref_pred, q_ref_pred, x_rel, q_rel) -> (L_Cx, L_Cq) (RelLoss, sign-invariant).")
def _check_05_5(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    if not callable(fn):
        return "the answer is a function: def rel_loss(x_pred, q_pred, x_ref_pred, q_ref_pred, x_rel, q_rel): ..."
    q, q_ref = _rand_quats(7, 59), _rand_quats(7, 60)
    n = len(q)
    g = torch.Generator().manual_seed(59)
    x, x_ref = torch.randn(n, 3, generator=g, dtype=torch.float64), torch.randn(n, 3, generator=g, dtype=torch.float64)
    x_rel, q_rel = G.relative_pose(x, q, x_ref, q_ref)
    xp, xrp = x + 0.3 * torch.randn(n, 3, generator=g, dtype=torch.float64), x_ref + 0.3 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    qp = 1.8 * (q + 0.2 * torch.randn(n, 4, generator=g, dtype=torch.float64))
    qrp = 0.6 * (q_ref + 0.2 * torch.randn(n, 4, generator=g, dtype=torch.float64))
    ref = L.relative_pose_loss(xp, qp, xrp, qrp, x_rel, q_rel)
    out = _as_tuple(fn(xp, qp, xrp, qrp, x_rel, q_rel), 2, "rel_loss")
    lx, lq = (_tensor_like(t, (), "each loss") for t in out)
    if not torch.allclose(lx, ref[0], atol=1e-8):
        if torch.allclose(lx, (xp - xrp - x_rel).norm(dim=-1).sum(), atol=1e-8):
            return "L_Cx is summed over the batch: take the mean"
        return "L_Cx is wrong: the mean of ||(x_pred - x_ref_pred) - x_rel||"
    if not torch.allclose(lq, ref[1], atol=1e-8):
        if torch.allclose(lq, ref[1] * n, atol=1e-8):
            return "L_Cq is summed over the batch: take the mean"
        hint = _rel_loss_hint(lq, qp, qrp, q_rel)
        if hint:
            return hint
        return ("L_Cq is wrong: the mean of min(||q_rel_hat - q_rel||, ||q_rel_hat + q_rel||), q_rel_hat = "
                "conj(q_ref_hat) q_hat of the normalised predictions")
    return _gradcheck(lambda a, b, c, d: torch.stack(fn(a, b, c, d, x_rel[:3], q_rel[:3])),
                      (xp[:3], qp[:3], xrp[:3], qrp[:3]))
