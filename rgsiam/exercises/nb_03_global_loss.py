"""Exercise checks of notebook 03, global loss (``notebooks/03_global_loss.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _as_tuple, _close, _gradcheck, _near_miss, _number, _numbers, _rand_quats, _tensor_like


@register("03.1", "03_global_loss", "value",
          "L_Gq for a unit prediction rotated by 90° from the truth (with <q, q_hat> >= 0), to three decimals.")
def _check_03_1(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G
    from rgsiam import losses as L

    theta = math.radians(90)  # large enough that the chord and the half angle differ (0.765 against 0.785)
    q = _rand_quats(1, 31)[:1]
    q_hat = G.qmul(q, G.axis_angle_to_quat(torch.tensor([[0.0, 0.0, theta]], dtype=torch.float64)))
    ref = L.global_loss(torch.zeros(1, 3), q_hat, torch.zeros(1, 3), q)[1].item()
    a = _number(answer)
    if _close(a, ref, 5e-4):  # half a unit of the three decimals asked for: 0.765 passes, 0.764 and 0.766 do not
        return None
    if _close(a, 2 * math.sin(theta / 2), 1e-3):
        return ("that is the chord of the rotation angle itself; a unit quaternion holds cos and sin of *half* the "
                "angle: write q and q_hat for rotations about one axis and subtract")
    if _close(a, theta, 1e-3) or _close(a, theta / 2, 1e-3):
        return "L_Gq is a Euclidean distance between quaternions, ||q - q_hat||, not an angle (nor half of one)"
    if _close(a, 90.0, 1e-3) or _close(a, 45.0, 1e-3):
        return "L_Gq is a distance between two unit 4-vectors, at most 2, not an angle in degrees"
    return _near_miss(a, ref, "three decimals") or (
        "L_Gq = ||q - q_hat|| with q_hat = q * (rotation by 90°): write both for rotations about one axis and take "
        "the length of the difference")


@register("03.2", "03_global_loss", "value",
          "The minimum of L exp(-s) + s for L = 0.2, and where it is: answer (minimum value, argmin s), each to three "
          "decimals.")
def _check_03_2(answer: Any) -> Optional[str]:

    import torch

    def f_and_slope(s_value: float) -> tuple:
        s = torch.tensor(s_value, dtype=torch.float64, requires_grad=True)
        f = 0.2 * torch.exp(-s) + s
        (grad,) = torch.autograd.grad(f, s)
        return f.item(), grad.item()

    value, where = _numbers(answer, 2)
    f, slope = f_and_slope(where)
    # three decimals, rounded correctly, put both within 4.4e-4 of the truth (the slope 1 - L exp(-s) is about
    # s - argmin); two decimals, (-0.61, -1.61), are 5.6e-4 off
    if abs(slope) < 5e-4 and _close(value, f, 5e-4):
        return None
    f_swapped, slope_swapped = f_and_slope(value)
    if abs(slope_swapped) < 5e-4 and _close(where, f_swapped, 5e-4):
        return "the two numbers are in the other order: answer (minimum value, argmin s)"
    if _close(where, 0.2, 1e-3) or _close(value, 0.2, 1e-3):
        return ("the minimum is not at s = L (nor is its value L): set the derivative of L exp(-s) + s with respect "
                "to s to zero, solve for s, and put that s back into the sum")
    if abs(slope) < 1e-2:
        return _near_miss(value, f, "both numbers to three decimals") or (
            "the argmin is right; now evaluate L exp(-s) + s at it for the minimum value")
    return "set the derivative 1 - L exp(-s) to zero and put that s back into f"


@register("03.3", "03_global_loss", "value",
          "The beta of eq. loss:beta that balances the mean-pose predictor's two terms on the tiny outdoor scene built "
          "five times larger (positions x 5, same orientations).")
def _check_03_3(answer: Any) -> Optional[str]:
    from rgsiam import geometry as G
    from rgsiam import losses as L
    from rgsiam.data import SyntheticScene

    sc = SyntheticScene("outdoor", "tiny")
    sc.ensure()
    train = sc.dataset("train")  # as section 3: the official train split, sequences 1 and 2 (a setting never reads test)
    scale = 5.0  # every camera position times 5: the mean position and every position error scale with it
    xm = scale * train.x.mean(0).expand_as(train.x)
    qm = G.qnormalize(train.q.mean(0)).expand_as(train.q)
    lx, lq = L.global_loss(xm, qm, scale * train.x, train.q)
    ref = (lx / lq).item()
    a = _number(answer)
    if _close(a, ref, 0.05 * ref):
        return None
    if _close(a, 1 / ref, 0.05 / ref):
        return "beta multiplies L_Gq: it must make beta * L_Gq as large as L_Gx (you have the inverse)"
    if _close(a, ref / scale, 0.05 * ref / scale):
        return ("that balances the street as it is; five times larger, L_Gx grows with it while L_Gq (a rotation) "
                "does not")
    if _close(a, ref * scale, 0.05 * ref * scale):
        return "L_Gx is a distance, not a squared one: it grows as fast as the scene, not as its square"
    return "beta balances when beta * L_Gq = L_Gx for the mean-pose predictor of the enlarged street (section 3)"


@register("03.4", "03_global_loss", "implement",
          "Write global_loss(x_pred, q_pred, x, q) -> (L_Gx, L_Gq): eqs. global_pos_loss, global_ort_loss, batch mean.")
def _check_03_4(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import losses as L

    if not callable(fn):
        return "the answer is a function: def global_loss(x_pred, q_pred, x, q): ... returning (L_Gx, L_Gq)"
    g = torch.Generator().manual_seed(34)
    q = _rand_quats(7, 5)
    n = len(q)
    x = 3 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    x_pred = x + torch.randn(n, 3, generator=g, dtype=torch.float64)
    q_pred = 2.5 * (q + 0.2 * torch.randn(n, 4, generator=g, dtype=torch.float64))  # raw: not unit
    q_pred[-1] = -q[-1]
    ref = L.global_loss(x_pred, q_pred, x, q)
    out = _as_tuple(fn(x_pred, q_pred, x, q), 2, "global_loss")
    lx, lq = (_tensor_like(t, (), "each loss") for t in out)
    if not torch.allclose(lx, ref[0], atol=1e-8):
        if torch.allclose(lx, ((x - x_pred) ** 2).sum(-1).mean(), atol=1e-8):
            return "L_Gx is squared: the paper's loss is the Euclidean distance, not its square"
        if torch.allclose(lx, (x - x_pred).norm(dim=-1).sum(), atol=1e-8):
            return "L_Gx is summed over the batch: take the mean"
        return "L_Gx is wrong: the mean over the batch of ||x - x_pred||"
    if not torch.allclose(lq, ref[1], atol=1e-8):
        if torch.allclose(lq, (q - q_pred).norm(dim=-1).mean(), atol=1e-8):
            return "q_pred is compared without normalising: divide it by its length first"
        unit = q_pred / q_pred.norm(dim=-1, keepdim=True)
        if torch.allclose(lq, (q - unit).norm(dim=-1).sum(), atol=1e-8):
            return "L_Gq is summed over the batch: take the mean"
        if torch.allclose(lq, torch.minimum((q - unit).norm(dim=-1), (q + unit).norm(dim=-1)).mean(), atol=1e-8):
            return ("that L_Gq is sign-invariant; GlobalLoss compares with q itself, as eq. global_ort_loss writes "
                    "it (the labels sit on w >= 0, section 2): only the relative terms take the smaller distance")
        return "L_Gq is wrong: the mean of ||q - q_pred / ||q_pred|| ||"
    return _gradcheck(lambda a, b: torch.stack(fn(a, b, x[:4], q[:4])), (x_pred[:4], q_pred[:4]))


@register("03.5", "03_global_loss", "choice",
          "Why does the paper fine-tune its ImageNet-initialised backbone at lr 1e-5 rather than 1e-3? Answer "
          "'preserve' (the weights stay near the pretrained ones), 'diverge' (Adam diverges at 1e-3) or 'speed' "
          "(a small lr needs fewer steps).")
def _check_03_5(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam.model import CompactCNN
    from rgsiam.weights import load_shipped

    a = answer.strip().lower() if isinstance(answer, str) else None
    if a not in ("preserve", "diverge", "speed"):
        return "answer 'preserve', 'diverge' or 'speed'"
    # the reference: fine-tune the shipped (pretrained) compact backbone for 20 Adam steps at each lr on one
    # fixed batch and target, and see which of the three statements holds
    start = load_shipped("compact")
    g = torch.Generator().manual_seed(35)
    img = torch.randn(8, 3, 32, 32, generator=g)
    target = torch.randn(8, 7, generator=g)
    head_w = 0.05 * torch.randn(7, 256, generator=g)
    moved, loss = {}, {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny network: one thread is fastest, also on a busy machine
    try:
        with torch.random.fork_rng(devices=[]):  # CompactCNN() draws its (overwritten) initial weights
            for lr in (1e-5, 1e-3):
                net = CompactCNN()
                net.load_state_dict(start)
                w0 = [p.detach().clone() for p in net.parameters()]
                opt = torch.optim.Adam(net.parameters(), lr=lr)
                for _ in range(20):
                    opt.zero_grad()
                    (net(img) @ head_w.T - target).norm(dim=1).mean().backward()
                    opt.step()
                with torch.no_grad():
                    loss[lr] = (net(img) @ head_w.T - target).norm(dim=1).mean().item()
                moved[lr] = (sum(((p.detach() - q) ** 2).sum() for p, q in zip(net.parameters(), w0))
                             / sum((q ** 2).sum() for q in w0)).sqrt().item()
    finally:
        torch.set_num_threads(threads)
    holds = {"preserve": moved[1e-5] < 0.01 and moved[1e-3] > 10 * moved[1e-5],
             "diverge": not math.isfinite(loss[1e-3]), "speed": loss[1e-5] < loss[1e-3]}
    if holds[a]:
        return None
    if a == "diverge":
        return ("Adam's step is about one lr whatever the size of the gradient: at 1e-3 the loss stays finite "
                "(the cpu preset trains at 1e-3)")
    if a == "speed":
        return "a smaller step needs more steps, not fewer: after the same 20 steps the loss at 1e-5 has moved less"
    return "compare how far the weights move away from the pretrained ones at each lr"
