"""Every loss of the paper, one function per equation, and the comprehensive loss ``RGSiamLoss``.

Equation labels refer to the paper's LaTeX source. Conventions (docs/design.md):

* Quaternions are scalar first ``(w, x, y, z)``, camera-to-world for every dataset. *Predicted* quaternions are
  raw network outputs and are normalised here; ground-truth ones (``q`` and ``q_rel``) are unit and on the
  hemisphere ``w >= 0``.
* Departures from the letter of the paper, each stated where it is made: the orientation terms that compare two
  quaternions of *relative* rotations or of a pair of labels (``L_Cq``, ``L_Rq`` and MDLoss's ``d_q``) use the
  sign-invariant distance :func:`rgsiam.geometry.quat_distance`, ``min(||a - b||, ||a + b||)``, one definition for
  all three. ``L_Gq`` stays literal: its labels are continuous on ``w >= 0`` except at ``w = 0``, and the
  network learns that hemisphere; a sequence that turns through ``w = 0`` asks it to learn a jump of about 2
  between nearly equal views (how many synthetic labels lie near the cut: benchmarks/hemisphere_cut.md).
  Reading ``L_Gx``/``L_Gq`` over both twins: see :class:`RGSiamLoss`.
* Every per-sample L2 norm loss is averaged over the batch. The metric distance loss (eq.
  ``e:metric_distance_loss``) and the Siamese loss (eq. ``siamese``) keep the paper's ``1/(2N)`` sum; the
  triplet loss (eq. ``triplet``) is the paper's plain sum over the batch.
* Norms use ``torch.linalg.vector_norm``, whose gradient at a zero vector is 0 (its subgradient), so a
  prediction that is exactly right gives finite losses and gradients. A zero predicted quaternion gives finite
  losses too, but :func:`rgsiam.geometry.qnormalize` divides it by ``eps = 1e-8`` there, so its gradient is
  finite yet of order ``1/eps`` (``-1e8`` times the label, over the batch size, for ``L_Gq``).
"""

from __future__ import annotations

from typing import Any, Mapping

import torch
from torch import Tensor, nn

from .config import METRICS, TERMS, parse_terms  # the valid choices, defined once (config is a leaf)
from .geometry import _check_last, _check_same, qnormalize, quat_distance, relative_pose

__all__ = [
    "global_loss",
    "relative_pose_loss",
    "relative_regression_loss",
    "metric_distance_loss",
    "metric_margin",
    "contrastive_loss",
    "triplet_loss",
    "LearnedWeighting",
    "RGSiamLoss",
    "parse_terms",
    "TERMS",
    "METRICS",
]

def _l2(a: Tensor, b: Tensor) -> Tensor:
    """Per-sample Euclidean distance ``(B,)`` between ``(B, D)`` tensors."""
    return torch.linalg.vector_norm(a - b, dim=-1)


def _check_pose(x: Tensor, q: Tensor, nx: str, nq: str) -> None:
    _check_last(x, 3, nx)
    _check_last(q, 4, nq)
    if x.shape[:-1] != q.shape[:-1]:
        raise ValueError(f"{nx} {tuple(x.shape)} and {nq} {tuple(q.shape)} must have the same batch shape")


# ----------------------------------------------------------------------------------------------------------
# Global pose (PoseNet-style) and its learned weighting
# ----------------------------------------------------------------------------------------------------------


def global_loss(x_pred: Tensor, q_pred: Tensor, x: Tensor, q: Tensor) -> tuple[Tensor, Tensor]:
    """GlobalLoss components, eq. ``global_pos_loss`` and ``global_ort_loss``.

    ``L_Gx = mean ||x - x_pred||``, ``L_Gq = mean ||q - q_pred / ||q_pred|| ||``, literally as in the paper
    (not sign-invariant: the network regresses the labels' hemisphere ``w >= 0``).

    Args:
        x_pred, x: ``(B, 3)`` predicted and true camera centres.
        q_pred: ``(B, 4)`` raw predicted quaternions; q: ``(B, 4)`` unit camera-to-world labels, ``w >= 0``.

    Returns:
        ``(L_Gx, L_Gq)``: two scalar tensors, batch means.
    """
    _check_pose(x_pred, q_pred, "x_pred", "q_pred")
    _check_pose(x, q, "x", "q")
    _check_same(x_pred, x, "x_pred", "x")
    # eq. global_pos_loss: L_Gx = mean ||x - x_pred||;
    # eq. global_ort_loss: L_Gq = mean ||q - q_pred / ||q_pred|| ||
    return _l2(x, x_pred).mean(), _l2(q, qnormalize(q_pred)).mean()


class LearnedWeighting(nn.Module):
    """Learned balance of position and orientation losses (PoseNet2), eq. ``final_Globalloss``/``final_loss``:

    ``L = L_x exp(-s_x) + s_x + L_q exp(-s_q) + s_q``.

    ``s_x`` and ``s_q`` are learnable scalars (log-variances), initialised to 0 and -3 as in the paper's Setup.
    At the optimum ``exp(s) = L``, so ``exp(-s_x)`` and ``exp(-s_q)`` track the inverse size of each loss.
    """

    def __init__(self, s_x: float = 0.0, s_q: float = -3.0):
        super().__init__()
        self.s_x = nn.Parameter(torch.tensor(float(s_x)))
        self.s_q = nn.Parameter(torch.tensor(float(s_q)))

    def forward(self, L_x: Tensor, L_q: Tensor) -> Tensor:
        """The weighted sum of eq. ``final_Globalloss``.

        Args:
            L_x, L_q: position and orientation losses, scalar (0-dim) tensors (any shape broadcasting against
                the scalar ``s_x``, ``s_q``).

        Returns:
            ``L_x exp(-s_x) + s_x + L_q exp(-s_q) + s_q``, a tensor of the inputs' (broadcast) shape.
        """
        # eq. final_Globalloss: L = L_x exp(-s_x) + s_x + L_q exp(-s_q) + s_q
        return L_x * torch.exp(-self.s_x) + self.s_x + L_q * torch.exp(-self.s_q) + self.s_q

    def extra_repr(self) -> str:
        return f"s_x={self.s_x.item():.3f}, s_q={self.s_q.item():.3f}"


# ----------------------------------------------------------------------------------------------------------
# Relative geometry losses
# ----------------------------------------------------------------------------------------------------------


def relative_pose_loss(x_pred: Tensor, q_pred: Tensor, x_ref_pred: Tensor, q_ref_pred: Tensor,
                       x_rel: Tensor, q_rel: Tensor) -> tuple[Tensor, Tensor]:
    """RelLoss components, eq. ``loss:relativeConstancy_pos`` and ``loss:relativeConstancy_ort``.

    The predicted relative pose is computed from the two *predicted global* poses with eq. ``e:rel_pos`` /
    ``e:rel_ort`` (predicted quaternions normalised first, as the paper requires), then
    ``L_Cx = mean ||x_rel_hat - x_rel||`` and ``L_Cq = mean min(||q_rel_hat - q_rel||, ||q_rel_hat + q_rel||)``.

    Departure from the letter of eq. ``loss:relativeConstancy_ort`` (which reads ``||q_rel_hat - q_rel||``):
    the distance is sign-invariant (:func:`rgsiam.geometry.quat_distance`, the ``d_q`` of MDLoss). ``q`` and
    ``-q`` are one rotation. :func:`~rgsiam.geometry.relative_pose` puts ``q_rel_hat`` on ``w >= 0`` like the
    label, which removes the arbitrary signs of the two network outputs, but near ``w = 0`` (relative rotations
    near 180 degrees, which Random pairs can give) a nearly right ``q_rel_hat`` and its label land on opposite
    sides: the literal formula then gives nearly 2 instead of nearly 0, and jumps as the prediction crosses
    ``w = 0``. The sign-invariant distance is continuous there. Where ``<q_rel_hat, q_rel> >= 0`` the two
    formulas agree.

    Args:
        x_pred, x_ref_pred: ``(B, 3)`` predicted camera centres of the current and reference images.
        q_pred, q_ref_pred: ``(B, 4)`` raw predicted quaternions (any length, any sign).
        x_rel: ``(B, 3)`` ground-truth ``x - x_ref``; q_rel: ``(B, 4)`` ground-truth ``conj(q_ref) * q``.

    Returns:
        ``(L_Cx, L_Cq)``: two scalar tensors, batch means.
    """
    _check_pose(x_pred, q_pred, "x_pred", "q_pred")
    _check_pose(x_ref_pred, q_ref_pred, "x_ref_pred", "q_ref_pred")
    _check_pose(x_rel, q_rel, "x_rel", "q_rel")
    _check_same(x_pred, x_ref_pred, "x_pred", "x_ref_pred")  # no silent broadcasting of one reference
    _check_same(q_pred, q_ref_pred, "q_pred", "q_ref_pred")
    # eq. e:rel_pos: x_rel_hat = x_pred - x_ref_pred; eq. e:rel_ort: q_rel_hat = conj(q_ref_pred) * q_pred
    x_rel_hat, q_rel_hat = relative_pose(x_pred, qnormalize(q_pred), x_ref_pred, qnormalize(q_ref_pred))
    _check_same(x_rel_hat, x_rel, "x_pred", "x_rel")
    # eq. loss:relativeConstancy_pos: L_Cx = mean ||x_rel_hat - x_rel||;
    # eq. loss:relativeConstancy_ort (sign-invariant): L_Cq = mean min(||q_rel_hat -+ q_rel||)
    return _l2(x_rel_hat, x_rel).mean(), quat_distance(q_rel_hat, q_rel).mean()


def relative_regression_loss(x_rel_pred: Tensor, q_rel_pred: Tensor, x_rel: Tensor,
                             q_rel: Tensor) -> tuple[Tensor, Tensor]:
    """RelRLoss components, eq. ``direc_rel_pos_loss`` and ``direc_rel_ort_loss``, on the RPRU's direct output.

    ``L_Rx = mean ||x_rel - x_rel_pred||``,
    ``L_Rq = mean min(||q_rel - q_rel_pred / ||q_rel_pred|| ||, ||q_rel + q_rel_pred / ||q_rel_pred|| ||)``.

    Departure from the letter of eq. ``direc_rel_ort_loss`` (``||q_rel - q_rel_pred / ||q_rel_pred|| ||``): the
    distance is sign-invariant (:func:`rgsiam.geometry.quat_distance`), as for ``L_Cq`` and MDLoss's ``d_q``.
    The labels ``q_rel`` lie on ``w >= 0``; a relative rotation near 180 degrees (``w`` near 0, common for
    Random pairs) has two labels of opposite sign for almost the same rotation, and the literal formula would
    ask the RPRU to jump between them.

    Args:
        x_rel_pred: ``(B, 3)`` and q_rel_pred: ``(B, 4)`` raw: the RPRU's output.
        x_rel: ``(B, 3)`` and q_rel: ``(B, 4)``: the ground-truth relative pose.

    Returns:
        ``(L_Rx, L_Rq)``: two scalar tensors, batch means.
    """
    _check_pose(x_rel_pred, q_rel_pred, "x_rel_pred", "q_rel_pred")
    _check_pose(x_rel, q_rel, "x_rel", "q_rel")
    _check_same(x_rel_pred, x_rel, "x_rel_pred", "x_rel")
    # eq. direc_rel_pos_loss: L_Rx = mean ||x_rel - x_rel_pred||;
    # eq. direc_rel_ort_loss (sign-invariant): L_Rq = mean min(||q_rel -+ q_rel_pred / ||q_rel_pred|| ||)
    return _l2(x_rel, x_rel_pred).mean(), quat_distance(q_rel, qnormalize(q_rel_pred)).mean()


def metric_margin(x: Tensor, q: Tensor, x_ref: Tensor, q_ref: Tensor, alpha: float = 10.0) -> Tensor:
    """The adaptive margin ``d_x + alpha d_q`` of MDLoss (eq. ``e:metric_distance_loss``), ``(B,)`` for ``(B, 3)``
    positions and ``(B, 4)`` unit quaternions, with the sign-invariant ``d_q`` of
    :func:`metric_distance_loss` (:func:`rgsiam.geometry.quat_distance`)."""
    return _l2(x, x_ref) + alpha * quat_distance(q, q_ref)  # q and -q are one rotation


def metric_distance_loss(f: Tensor, f_ref: Tensor, x: Tensor, q: Tensor, x_ref: Tensor, q_ref: Tensor,
                         alpha: float = 10.0) -> Tensor:
    """Adaptive metric distance loss (MDLoss), eq. ``e:metric_distance_loss``:

    ``L_MD = 1/(2N) sum_n max(d_x + alpha d_q - d, 0)^2`` with feature distance ``d = ||f - f_ref||``,
    ``d_x = ||x - x_ref||`` and ``d_q = ||q - q_ref||`` from the *ground-truth* poses. The margin adapts to the
    pair: images taken far apart must have features at least that far apart.

    One departure from the letter of the equation: ``d_q = min(||q - q_ref||, ||q + q_ref||)``
    (:func:`rgsiam.geometry.quat_distance`, the same distance as in ``L_Cq`` and ``L_Rq``). ``q`` and ``-q``
    are the same rotation, and labels kept on the ``w >= 0`` hemisphere (docs/design.md) put two almost equal
    orientations on opposite sides when ``w`` is near 0: the literal formula then gives them ``d_q`` near 2 (a
    margin near 20 with alpha = 10) instead of near 0. Where both labels are on the same side
    (``<q, q_ref> >= 0``) the two formulas agree.

    When ``f == f_ref`` exactly (and the margin is positive) the hinge is active, yet the gradient with respect
    to ``f`` is 0: it is the norm's subgradient at a zero vector, so such a pair is not pushed apart.

    Args:
        f, f_ref: ``(B, D)`` backbone features of the current and reference images.
        x, x_ref: ``(B, 3)`` ground-truth camera centres; q, q_ref: ``(B, 4)`` ground-truth unit quaternions.
            Exactly these 2-D shapes (``ValueError`` otherwise): ``(B, 1, 3)`` poses would broadcast the
            ``(B, 1)`` margin against the ``(B,)`` feature distances into a ``(B, B)`` hinge.
        alpha: weight of ``d_q`` in the margin (10 in the paper).

    Returns:
        A scalar tensor.
    """
    _check_features(f, f_ref, "f", "f_ref")
    _check_pose(x, q, "x", "q")
    _check_pose(x_ref, q_ref, "x_ref", "q_ref")
    for t, n, name in ((x, 3, "x"), (q, 4, "q"), (x_ref, 3, "x_ref"), (q_ref, 4, "q_ref")):
        if t.dim() != 2:
            raise ValueError(f"{name} must have shape (B, {n}), got {tuple(t.shape)}")
    if x.shape[0] != f.shape[0]:
        raise ValueError(f"features {tuple(f.shape)} and poses {tuple(x.shape)} have different batch sizes")
    _check_same(x, x_ref, "x", "x_ref")  # with the two _check_pose calls, q and q_ref then match too
    margin = metric_margin(x, q, x_ref, q_ref, alpha)
    hinge = torch.clamp(margin - _l2(f, f_ref), min=0)  # max(d_x + alpha d_q - ||f - f_ref||, 0)
    return hinge.pow(2).sum() / (2 * f.shape[0])  # L_MD = 1/(2N) sum_n hinge^2


def contrastive_loss(f: Tensor, f_ref: Tensor, margin: float = 1e-3, y: Tensor | float = 1.0) -> Tensor:
    """Siamese (contrastive) loss, eq. ``siamese``:

    ``1/(2N) sum_n (1 - y) d^2 + y max(m - d, 0)^2`` with ``d = ||f - f_ref||``. In the paper ``y = 1`` always
    (the two images of a pair are never from the same place), so only the hinge acts, with a *fixed* margin
    ``m`` (0.001 in the paper) instead of MDLoss's pose-dependent one.

    Args:
        f, f_ref: ``(B, D)`` features of the two images of each pair.
        margin: the fixed margin ``m``.
        y: scalar or ``(B,)`` in {0, 1}: 1 for a pair of different places.

    Returns:
        A scalar tensor.
    """
    _check_features(f, f_ref, "f", "f_ref")
    d = _l2(f, f_ref)
    y = torch.as_tensor(y, dtype=d.dtype, device=d.device).expand_as(d)
    # eq. siamese: (1 - y) d^2 + y max(m - d, 0)^2 per pair
    per = (1 - y) * d.pow(2) + y * torch.clamp(margin - d, min=0).pow(2)
    return per.sum() / (2 * f.shape[0])  # eq. siamese: 1/(2N) sum_n


def triplet_loss(f_a: Tensor, f_p: Tensor, f_n: Tensor, margin: float = 1e-3) -> Tensor:
    """Triplet loss, eq. ``triplet``: ``sum_n [ ||f_a - f_p||^2 - ||f_a - f_n||^2 + m ]_+``.

    Anchor = the current image, positive = its reference, negative = the image after the reference (the
    paper's choice). Squared distances and a plain sum over the batch, exactly as written; this differs from
    ``torch.nn.TripletMarginLoss`` (unsquared distances, mean), which agrees only up to those two changes.

    Args:
        f_a, f_p, f_n: ``(B, D)`` features of the anchor, positive and negative images.
        margin: the margin ``m``.

    Returns:
        A scalar tensor.
    """
    _check_features(f_a, f_p, "f_a", "f_p")
    _check_features(f_a, f_n, "f_a", "f_n")
    pos = (f_a - f_p).pow(2).sum(-1)
    neg = (f_a - f_n).pow(2).sum(-1)
    # eq. triplet: sum_n [ ||f_a - f_p||^2 - ||f_a - f_n||^2 + m ]_+
    return torch.clamp(pos - neg + margin, min=0).sum()


def _check_features(a: Tensor, b: Tensor, na: str, nb: str) -> None:
    for t, n in ((a, na), (b, nb)):
        if not isinstance(t, Tensor) or t.dim() != 2:
            shape = tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__
            raise ValueError(f"{n} must have shape (B, D), got {shape}")
    _check_same(a, b, na, nb)


# ----------------------------------------------------------------------------------------------------------
# The comprehensive loss
# ----------------------------------------------------------------------------------------------------------


class RGSiamLoss(nn.Module):
    """The comprehensive loss, eq. ``final_loss``:

    ``L = L_x exp(-s_x) + s_x + L_q exp(-s_q) + s_q + L_MD`` with ``L_x = L_Gx + L_Cx + L_Rx`` (eq. ``loss_pos``)
    and ``L_q = L_Gq + L_Cq + L_Rq`` (eq. ``loss_ort``), each sum over the terms selected. ``L_Cq``, ``L_Rq``
    and MDLoss's ``d_q`` are sign-invariant (see the module docstring and each function: a stated departure).

    ``terms`` picks the components of the paper's ablations: G (GlobalLoss), C (RelLoss), R (RelRLoss), M (the
    metric loss), e.g. ``"G"``, ``"G+C"``, ``"G+C+R"``, ``"G+M"``, ``"G+R"``, ``"G+C+R+M"``. ``metric`` chooses
    what M is: ``"md"`` (MDLoss, eq. ``e:metric_distance_loss``, with ``alpha``), ``"siamese"`` (eq.
    ``siamese``) or ``"triplet"`` (eq. ``triplet``), the last two with the fixed ``margin`` (0.001 in the paper).

    Reading of the paper: in training both twins predict a global pose and both images are training images,
    so GlobalLoss is averaged over the current *and* the reference image (2B samples). The metric loss is
    added unweighted, as in eq. ``final_loss``.

    ``forward(out, batch) -> (total, parts)``: ``out`` is a ``PairOut`` (or, for ``terms="G"`` only, a single
    stream ``PoseOut``); ``batch`` a mapping with ``x``, ``q``, and for pairs ``x_ref``, ``q_ref``, ``x_rel``,
    ``q_rel``. ``parts`` holds every component as a float, for logging (one host transfer a step).
    """

    def __init__(self, terms: str = "G+C+R+M", metric: str = "md", alpha: float = 10.0, margin: float = 1e-3,
                 s_x: float = 0.0, s_q: float = -3.0):
        super().__init__()
        if metric not in METRICS:
            raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
        if alpha < 0 or margin < 0:
            raise ValueError(f"alpha and margin must be >= 0, got alpha={alpha}, margin={margin}")
        self.terms = parse_terms(terms)
        self.metric = metric
        self.alpha = float(alpha)
        self.margin = float(margin)
        self.weighting = LearnedWeighting(s_x, s_q)

    @property
    def needs_negative(self) -> bool:
        """True when the triplet loss is active: the trainer must feed a third image (``img_neg``)."""
        return "M" in self.terms and self.metric == "triplet"

    @property
    def needs_pairs(self) -> bool:
        """True unless the terms are G alone: every other term reads a pair (``model(img, img_ref)``)."""
        return self.terms != ("G",)

    def extra_repr(self) -> str:
        return f"terms={'+'.join(self.terms)}, metric={self.metric}, alpha={self.alpha}, margin={self.margin}"

    def forward(self, out: Any, batch: Mapping[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """The comprehensive loss of one batch, eq. ``final_loss``.

        Args:
            out: a ``PairOut`` whose ``cur``/``ref`` (and ``neg`` for the triplet metric) are ``PoseOut`` with
                ``x`` ``(B, 3)``, ``q`` ``(B, 4)`` and ``feat`` ``(B, D)``, and ``x_rel`` ``(B, 3)``, ``q_rel``
                ``(B, 4)`` from the RPRU; or, for ``terms="G"`` only, one ``PoseOut``.
            batch: ``x`` ``(B, 3)``, ``q`` ``(B, 4)``; for pairs also ``x_ref``, ``x_rel`` ``(B, 3)`` and
                ``q_ref``, ``q_rel`` ``(B, 4)``.

        Returns:
            ``(total, parts)``: ``total`` a scalar tensor (with gradient); ``parts`` each component, ``L_x``,
            ``L_q``, ``s_x``, ``s_q`` and ``total`` as floats.
        """
        single = not hasattr(out, "cur")
        if single and self.needs_pairs:
            raise ValueError(f"terms {'+'.join(self.terms)} need a pair output (model(img, img_ref))")
        comps: dict[str, Tensor] = {}
        if "G" in self.terms:
            if single:
                comps["L_Gx"], comps["L_Gq"] = global_loss(out.x, out.q, batch["x"], batch["q"])
            else:
                comps["L_Gx"], comps["L_Gq"] = global_loss(
                    torch.cat((out.cur.x, out.ref.x)), torch.cat((out.cur.q, out.ref.q)),
                    torch.cat((batch["x"], batch["x_ref"])), torch.cat((batch["q"], batch["q_ref"])),
                )
        if "C" in self.terms:
            comps["L_Cx"], comps["L_Cq"] = relative_pose_loss(
                out.cur.x, out.cur.q, out.ref.x, out.ref.q, batch["x_rel"], batch["q_rel"])
        if "R" in self.terms:
            comps["L_Rx"], comps["L_Rq"] = relative_regression_loss(
                out.x_rel, out.q_rel, batch["x_rel"], batch["q_rel"])
        L_x = sum(v for k, v in comps.items() if k.endswith("x"))  # eq. loss_pos: L_x = L_Gx + L_Cx + L_Rx
        L_q = sum(v for k, v in comps.items() if k.endswith("q"))  # eq. loss_ort: L_q = L_Gq + L_Cq + L_Rq
        total = self.weighting(L_x, L_q)  # eq. final_loss: L_x e^-s_x + s_x + L_q e^-s_q + s_q (+ L_MD below)
        if "M" in self.terms:
            if self.metric == "md":
                L_m = metric_distance_loss(out.cur.feat, out.ref.feat, batch["x"], batch["q"],
                                           batch["x_ref"], batch["q_ref"], self.alpha)
            elif self.metric == "siamese":
                L_m = contrastive_loss(out.cur.feat, out.ref.feat, self.margin)
            else:
                if getattr(out, "neg", None) is None:
                    raise ValueError("metric='triplet' needs out.neg: call model(img, img_ref, img_neg)")
                L_m = triplet_loss(out.cur.feat, out.ref.feat, out.neg.feat, self.margin)
            comps["L_metric"] = L_m
            total = total + L_m
        # Floats, read in one transfer (a float() per part would be a host sync each on a GPU), before the
        # optimiser's in-place update changes s_x and s_q.
        parts = {"total": total, **comps, "L_x": L_x, "L_q": L_q,
                 "s_x": self.weighting.s_x, "s_q": self.weighting.s_q}
        values = torch.stack([v.detach().to(total.device) for v in parts.values()]).tolist()
        return total, dict(zip(parts, values))
