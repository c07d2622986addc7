"""Pose geometry: quaternions, rotation matrices, Euler angles, relative poses and error metrics.

Conventions (the whole project follows them, see docs/design.md):

* A quaternion is a tensor of shape ``(..., 4)``, **scalar first** ``(w, x, y, z)``, multiplied with the
  Hamilton product. Every function is batched over any number of leading dimensions.
* A pose is ``(x, q)``: ``x`` ``(..., 3)`` is the camera centre in world coordinates and ``q`` ``(..., 4)`` its
  orientation, camera-to-world for every dataset (7-Scenes stores it so; Cambridge stores world-to-camera and
  its loader conjugates on read). Ground-truth quaternions are unit length and lie on the hemisphere
  ``w >= 0`` (``q`` and ``-q`` are the same rotation, the "double cover").
* The rotation matrix of ``q`` is the ``R`` with ``R @ v == q * (0, v) * conj(q)`` (active rotation).
* Euler angles are ``(yaw, pitch, roll)`` in **radians**, intrinsic Z-Y'-X'' ("aerospace" order):
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. This equals ``scipy.spatial.transform.Rotation.from_euler("ZYX",
  [yaw, pitch, roll])``. Gimbal lock happens at ``pitch = +-pi/2``.

Paper equations implemented here: relative position ``e:rel_pos`` and relative orientation ``e:rel_ort``.
The orientation error is ``2 * acos(|<q1, q2>|)`` in degrees, with both quaternions normalised first. The factor
2 is there because a unit quaternion holds half the rotation angle (``w = cos(theta / 2)``); a script that drops
it reports half of every error.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "qnormalize",
    "qconj",
    "qmul",
    "qhemisphere",
    "qrotate",
    "quat_to_matrix",
    "matrix_to_quat",
    "relative_pose",
    "compose_pose",
    "position_error",
    "rotation_error_deg",
    "quat_distance",
    "euler_to_quat",
    "quat_to_euler",
    "euler_to_matrix",
    "axis_angle_to_quat",
    "quat_to_axis_angle",
    "gimbal_lock_demo",
]


def _check_last(t: Tensor, n: int, name: str) -> None:
    """Raise ``ValueError`` unless ``t`` is a tensor of shape ``(..., n)``."""
    if not isinstance(t, Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape (..., {n}), got {type(t).__name__}")
    if t.dim() == 0 or t.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {tuple(t.shape)}")


def _check_same(a: Tensor, b: Tensor, na: str, nb: str) -> None:
    """Raise ``ValueError`` unless ``a`` and ``b`` have the same shape."""
    if a.shape != b.shape:
        raise ValueError(f"{na} and {nb} must have the same shape, got {tuple(a.shape)} and {tuple(b.shape)}")


def _check_two_poses(tensors: tuple[Tensor, Tensor, Tensor, Tensor], names: tuple[str, str, str, str]) -> None:
    """Raise ``ValueError`` unless ``(x_a, q_a, x_b, q_b)`` are ``(..., 3)``, ``(..., 4)``, ``(..., 3)``, ``(..., 4)``
    (positions checked first, then quaternions)."""
    x_a, q_a, x_b, q_b = tensors
    for t, n, name in ((x_a, 3, names[0]), (x_b, 3, names[2]), (q_a, 4, names[1]), (q_b, 4, names[3])):
        _check_last(t, n, name)


def _check_broadcast(a: Tensor, b: Tensor, na: str, nb: str) -> None:
    """Raise ``ValueError`` unless the shapes of ``a`` and ``b`` broadcast against each other."""
    try:
        torch.broadcast_shapes(a.shape, b.shape)
    except RuntimeError:
        raise ValueError(f"{na} {tuple(a.shape)} and {nb} {tuple(b.shape)} do not broadcast") from None


# ----------------------------------------------------------------------------------------------------------
# Quaternion algebra
# ----------------------------------------------------------------------------------------------------------


def qnormalize(q: Tensor, eps: float = 1e-8) -> Tensor:
    """Scale quaternions to unit length.

    Args:
        q: ``(..., 4)`` quaternions, any norm.
        eps: the smallest norm divided by; a zero quaternion stays zero (no NaN). The gradient there is finite
            but of order ``1 / eps`` (``1e8`` for the default): ``q / eps`` is differentiated.

    Returns:
        ``(..., 4)`` unit quaternions (zero where ``q`` is zero).
    """
    _check_last(q, 4, "q")
    return q / torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(eps)


def qconj(q: Tensor) -> Tensor:
    """Conjugate ``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion.

    Args:
        q: ``(..., 4)`` scalar-first quaternions.

    Returns:
        ``(..., 4)`` conjugates.
    """
    _check_last(q, 4, "q")
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def qmul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a * b``. Rotating by ``a * b`` applies ``b`` first, then ``a``.

    Args:
        a: ``(..., 4)`` scalar-first quaternions.
        b: ``(..., 4)`` scalar-first quaternions; leading dimensions broadcast against ``a``'s.

    Returns:
        ``(..., 4)`` products.
    """
    _check_last(a, 4, "a")
    _check_last(b, 4, "b")
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def qhemisphere(q: Tensor) -> Tensor:
    """Put quaternions on the hemisphere ``w >= 0`` (flip the sign where ``w < 0``). ``q`` and ``-q`` are one
    rotation; this picks one representative of each (ground-truth labels are stored that way). On the boundary
    ``w = 0`` (rotations by exactly 180°) both signs have ``w >= 0``; there the first nonzero of ``x, y, z`` is made
    positive, so that ``q`` and ``-q`` still map to one quaternion.

    Args:
        q: ``(..., 4)`` scalar-first quaternions.

    Returns:
        ``(..., 4)`` quaternions with ``w >= 0`` (and ``(x, y, z)``'s first nonzero ``> 0`` where ``w = 0``).
    """
    _check_last(q, 4, "q")
    w, x, y, z = q.unbind(-1)
    lead = torch.where(w != 0, w, torch.where(x != 0, x, torch.where(y != 0, y, z)))  # the first nonzero
    return torch.where(lead.unsqueeze(-1) < 0, -q, q)


def qrotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors by unit quaternions: ``q * (0, v) * conj(q)`` (active rotation).

    Args:
        q: ``(..., 4)`` unit quaternions.
        v: ``(..., 3)`` vectors; leading dimensions broadcast against ``q``'s.

    Returns:
        ``(..., 3)`` rotated vectors.
    """
    _check_last(q, 4, "q")
    _check_last(v, 3, "v")
    qv = torch.cat((torch.zeros_like(v[..., :1]), v), dim=-1)
    return qmul(qmul(q, qv), qconj(q))[..., 1:]


# ----------------------------------------------------------------------------------------------------------
# Rotation matrices
# ----------------------------------------------------------------------------------------------------------


def quat_to_matrix(q: Tensor) -> Tensor:
    """Rotation matrix ``R`` with ``R @ v == q * (0, v) * conj(q)``.

    Args:
        q: ``(..., 4)`` scalar-first quaternions, normalised here first.

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    _check_last(q, 4, "q")
    w, x, y, z = qnormalize(q).unbind(-1)
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(R: Tensor) -> Tensor:
    """Quaternion of a rotation matrix (inverse of :func:`quat_to_matrix`).

    Shepperd's method: of the four algebraically equal formulas (one per largest component among
    ``|w|, |x|, |y|, |z|``), each row uses the one that divides by the largest component, so the result is
    accurate for every rotation, 180-degree ones (``w = 0``) included.

    Args:
        R: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., 4)`` unit quaternions, scalar first, on the hemisphere ``w >= 0``.
    """
    if not isinstance(R, Tensor) or R.dim() < 2 or R.shape[-2:] != (3, 3):
        shape = tuple(R.shape) if isinstance(R, Tensor) else type(R).__name__
        raise ValueError(f"R must have shape (..., 3, 3), got {shape}")
    m = R.unbind(-1)
    m00, m10, m20 = m[0].unbind(-1)
    m01, m11, m21 = m[1].unbind(-1)
    m02, m12, m22 = m[2].unbind(-1)
    # 4 * (component)^2 for w, x, y, z
    sq = torch.stack(
        (
            1 + m00 + m11 + m22,
            1 + m00 - m11 - m22,
            1 - m00 + m11 - m22,
            1 - m00 - m11 + m22,
        ),
        dim=-1,
    )
    # Row k of `cand` is 4 * c_k * (w, x, y, z), where c_k is component k.
    cand = torch.stack(
        (
            torch.stack((sq[..., 0], m21 - m12, m02 - m20, m10 - m01), dim=-1),
            torch.stack((m21 - m12, sq[..., 1], m10 + m01, m02 + m20), dim=-1),
            torch.stack((m02 - m20, m10 + m01, sq[..., 2], m21 + m12), dim=-1),
            torch.stack((m10 - m01, m20 + m02, m21 + m12, sq[..., 3]), dim=-1),
        ),
        dim=-2,
    )
    best = sq.argmax(dim=-1, keepdim=True)  # (...,1)
    q = torch.gather(cand, -2, best.unsqueeze(-1).expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    return qhemisphere(qnormalize(q))


# ----------------------------------------------------------------------------------------------------------
# Poses
# ----------------------------------------------------------------------------------------------------------


def relative_pose(x: Tensor, q: Tensor, x_ref: Tensor, q_ref: Tensor) -> tuple[Tensor, Tensor]:
    """Relative pose of ``(x, q)`` with respect to a reference ``(x_ref, q_ref)`` (eq. ``e:rel_pos``,
    ``e:rel_ort``). With camera-to-world ``q``, ``q_rel`` is the current camera's rotation in the reference
    camera's frame. The relative position stays in world coordinates, as in the paper. ``q_rel`` is put on the
    hemisphere ``w >= 0``, like every ground-truth quaternion; the losses that compare relative rotations are
    sign-invariant (docs/design.md), so the flip never changes a loss.

    Args:
        x: ``(..., 3)`` position of the current image.
        q: ``(..., 4)`` unit quaternion of the current image (a predicted one must be normalised by the caller
            first, as the paper notes).
        x_ref: ``(..., 3)`` position of the reference image.
        q_ref: ``(..., 4)`` unit quaternion of the reference image.

    Returns:
        ``x_rel`` ``(..., 3)`` and ``q_rel`` ``(..., 4)``.
    """
    _check_two_poses((x, q, x_ref, q_ref), ("x", "q", "x_ref", "q_ref"))
    return x - x_ref, qhemisphere(qmul(qconj(q_ref), q))  # e:rel_pos: x_rel = x - x_ref; e:rel_ort: q_rel = conj(q_ref) * q


def compose_pose(x_ref: Tensor, q_ref: Tensor, x_rel: Tensor, q_rel: Tensor) -> tuple[Tensor, Tensor]:
    """Inverse of :func:`relative_pose`: ``x = x_ref + x_rel``, ``q = q_ref * q_rel`` put on ``w >= 0``.

    Args:
        x_ref: ``(..., 3)``, q_ref: ``(..., 4)``: the reference pose.
        x_rel: ``(..., 3)``, q_rel: ``(..., 4)``: the pose relative to it.

    Returns:
        ``x`` ``(..., 3)`` and ``q`` ``(..., 4)``.
    """
    _check_two_poses((x_ref, q_ref, x_rel, q_rel), ("x_ref", "q_ref", "x_rel", "q_rel"))
    return x_ref + x_rel, qhemisphere(qmul(q_ref, q_rel))


def position_error(x_pred: Tensor, x: Tensor) -> Tensor:
    """Euclidean position error ``||x_pred - x||`` in the dataset's unit (metres).

    Args:
        x_pred: ``(..., 3)`` positions.
        x: ``(..., 3)`` positions; leading dimensions broadcast (``(N, 1, 3)`` against ``(1, M, 3)`` gives all
            ``(N, M)`` distances).

    Returns:
        ``(...)`` errors, in the inputs' floating dtype (the default one for integer inputs).
    """
    _check_last(x_pred, 3, "x_pred")
    _check_last(x, 3, "x")
    _check_broadcast(x_pred, x, "x_pred", "x")
    return torch.linalg.vector_norm((x_pred - x).to(_float_dtype(x_pred, x)), dim=-1)


def rotation_error_deg(q_pred: Tensor, q: Tensor) -> Tensor:
    """Angle in degrees of the rotation between ``q_pred`` and ``q``: the orientation error.

    ``2 * acos(clamp(|<q1, q2>|, 0, 1)) * 180 / pi`` after normalising both; ``q`` and ``-q`` give 0. Computed in
    float64 (acos is ill-conditioned near 1). A zero quaternion has no orientation: its error is NaN, so that it
    cannot silently look accurate. Differentiable except where the rotations are equal or 180 degrees apart.

    Args:
        q_pred: ``(..., 4)`` scalar-first quaternions, any norm.
        q: ``(..., 4)`` scalar-first quaternions, any norm; leading dimensions broadcast.

    Returns:
        ``(...)`` angles in ``[0, 180]``, in the inputs' floating dtype (the default one for integer inputs).
    """
    _check_last(q_pred, 4, "q_pred")
    _check_last(q, 4, "q")
    _check_broadcast(q_pred, q, "q_pred", "q")
    a, b = q_pred.double(), q.double()
    na, nb = torch.linalg.vector_norm(a, dim=-1), torch.linalg.vector_norm(b, dim=-1)
    dot = (a * b).sum(-1).abs() / (na * nb)
    err = torch.rad2deg(2 * torch.acos(dot.clamp(0.0, 1.0)))  # theta = 2 acos |<q1, q2>| (w = cos(theta / 2))
    err = torch.where((na > 0) & (nb > 0), err, torch.full_like(err, float("nan")))
    return err.to(_float_dtype(q_pred, q))


def _float_dtype(a: Tensor, b: Tensor) -> torch.dtype:
    """The floating dtype of an error between ``a`` and ``b``: their promoted dtype, or the default float dtype when
    both are integer tensors (an error in degrees or metres is not a whole number)."""
    dt = torch.promote_types(a.dtype, b.dtype)
    return dt if dt.is_floating_point else torch.get_default_dtype()


def quat_distance(q1: Tensor, q2: Tensor) -> Tensor:
    """Sign-invariant chordal distance ``min(||q1 - q2||, ||q1 + q2||)``, the ``d_q`` of MDLoss
    (eq. ``e:metric_distance_loss``, :func:`rgsiam.losses.metric_distance_loss`).

    ``q`` and ``-q`` are the same rotation, so the plain ``||q1 - q2||`` can be near 2 for two almost equal
    orientations stored on opposite hemispheres. For unit inputs the result is ``2 sin(theta / 4)``, theta being
    :func:`rotation_error_deg` in radians. Differentiable except where ``<q1, q2> = 0`` (the two branches meet)
    and where ``q1 = +-q2``.

    Args:
        q1: ``(..., 4)`` unit quaternions.
        q2: ``(..., 4)`` unit quaternions; leading dimensions broadcast.

    Returns:
        ``(...)`` distances in ``[0, sqrt(2)]``.
    """
    _check_last(q1, 4, "q1")
    _check_last(q2, 4, "q2")
    _check_broadcast(q1, q2, "q1", "q2")
    return torch.minimum(torch.linalg.vector_norm(q1 - q2, dim=-1), torch.linalg.vector_norm(q1 + q2, dim=-1))


# ----------------------------------------------------------------------------------------------------------
# Other representations (taught in notebook 01)
# ----------------------------------------------------------------------------------------------------------


def _axis_quat(angle: Tensor, axis: int) -> Tensor:
    """Quaternion ``(..., 4)`` of a rotation by ``angle`` ``(...)`` radians about coordinate axis ``axis`` (0 = x)."""
    half = angle / 2
    parts = [torch.cos(half), torch.zeros_like(half), torch.zeros_like(half), torch.zeros_like(half)]
    parts[axis + 1] = torch.sin(half)
    return torch.stack(parts, dim=-1)


def euler_to_quat(euler: Tensor) -> Tensor:
    """Quaternion of Euler angles, intrinsic Z-Y'-X'': ``q = qz(yaw) * qy(pitch) * qx(roll)``, i.e.
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Args:
        euler: ``(..., 3)`` ``(yaw, pitch, roll)`` in radians.

    Returns:
        ``(..., 4)`` unit quaternions with ``w >= 0``.
    """
    _check_last(euler, 3, "euler")
    yaw, pitch, roll = euler.unbind(-1)
    q = qmul(qmul(_axis_quat(yaw, 2), _axis_quat(pitch, 1)), _axis_quat(roll, 0))
    return qhemisphere(q)


def euler_to_matrix(euler: Tensor) -> Tensor:
    """Rotation matrix of Euler angles (see :func:`euler_to_quat`).

    Args:
        euler: ``(..., 3)`` ``(yaw, pitch, roll)`` in radians.

    Returns:
        ``(..., 3, 3)`` rotation matrices.
    """
    return quat_to_matrix(euler_to_quat(euler))


def quat_to_euler(q: Tensor) -> Tensor:
    """Euler angles (intrinsic Z-Y'-X'') of a quaternion (inverse of :func:`euler_to_quat`, up to the
    tolerance below and the ambiguity at gimbal lock).

    At gimbal lock (``|pitch| = pi/2``) only ``yaw - roll`` (pitch up) or ``yaw + roll`` (pitch down) is defined;
    this function then returns ``roll = 0`` and puts the whole rotation about the vertical axis into ``yaw``.
    "At lock" means ``1 - |sin(pitch)| <= 4 eps`` of the dtype (``torch.finfo``), the rounding noise of
    ``sin(pitch)`` at an exact lock: within ``sqrt(8 eps)`` radians of +-pi/2 (float64: 4e-8 rad; float32:
    1e-3 rad, 0.06 degrees). Inside that band the angles describe the rotation only to about twice that angle
    (roll is set to 0); outside it the general formulas hold, with errors of order ``eps / cos(pitch)``
    radians (the two ``atan2`` arguments shrink with ``cos(pitch)``). So float64 angles describe the rotation
    to about 1e-7 rad everywhere, while in float32 the general formulas themselves lose accuracy near the lock.

    Args:
        q: ``(..., 4)`` scalar-first quaternions, normalised here first.

    Returns:
        ``(..., 3)`` ``(yaw, pitch, roll)`` in radians: pitch in ``[-pi/2, pi/2]``, yaw and roll in ``(-pi, pi]``.
    """
    _check_last(q, 4, "q")
    w, x, y, z = qnormalize(q).unbind(-1)
    sinp = (2 * (w * y - x * z)).clamp(-1.0, 1.0)
    pitch = torch.asin(sinp)
    yaw = torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    roll = torch.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    # Near gimbal lock the two atan2 above are 0/0; use the one combination that is still defined.
    locked = 1 - sinp.abs() <= 4 * torch.finfo(sinp.dtype).eps  # rounding noise of sinp at an exact lock
    yaw_locked = torch.where(sinp > 0, -2 * torch.atan2(x, w), 2 * torch.atan2(x, w))
    yaw_locked = torch.atan2(torch.sin(yaw_locked), torch.cos(yaw_locked))
    yaw = torch.where(locked, yaw_locked, yaw)
    roll = torch.where(locked, torch.zeros_like(roll), roll)
    return torch.stack((yaw, pitch, roll), dim=-1)


def axis_angle_to_quat(rotvec: Tensor) -> Tensor:
    """Quaternion of a rotation vector (unit axis times angle). Stable at angle 0 (``sin(t/2)/t`` through
    ``torch.sinc``).

    Args:
        rotvec: ``(..., 3)`` axis times angle in radians.

    Returns:
        ``(..., 4)`` unit quaternions with ``w >= 0``.
    """
    _check_last(rotvec, 3, "rotvec")
    angle = torch.linalg.vector_norm(rotvec, dim=-1, keepdim=True)
    # sin(angle/2) / angle = 0.5 * sinc(angle / (2 pi)) with torch.sinc(x) = sin(pi x) / (pi x)
    scale = 0.5 * torch.sinc(angle / (2 * math.pi))
    q = torch.cat((torch.cos(angle / 2), rotvec * scale), dim=-1)
    return qhemisphere(q)


def quat_to_axis_angle(q: Tensor) -> Tensor:
    """Rotation vector of a quaternion (inverse of :func:`axis_angle_to_quat`).

    Args:
        q: ``(..., 4)`` scalar-first quaternions, normalised here first.

    Returns:
        ``(..., 3)`` unit axis times angle, the angle in ``[0, pi]``.
    """
    _check_last(q, 4, "q")
    q = qhemisphere(qnormalize(q))
    v = q[..., 1:]
    s = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    angle = 2 * torch.atan2(s, q[..., :1])
    # angle / s -> 2 when s -> 0 (small rotations)
    factor = torch.where(s > 1e-8, angle / s.clamp_min(1e-12), torch.full_like(s, 2.0))
    return v * factor


def gimbal_lock_demo(pitch_deg: float = 90.0, yaw_deg: float = 30.0, roll_deg: float = 10.0,
                     shift_deg: float = 25.0) -> dict:
    """Show gimbal lock numerically.

    At ``pitch = +-90`` degrees, turning yaw and roll by the same ``shift`` (pitch up: same sign; pitch down:
    opposite signs) leaves the rotation unchanged, so the Euler angles cannot be recovered and one degree of
    freedom is lost: the Jacobian of the map (yaw, pitch, roll) -> rotation drops from rank 3 to rank 2.

    Args:
        pitch_deg, yaw_deg, roll_deg: the first Euler triplet, degrees.
        shift_deg: how far yaw and roll of the second triplet are turned.

    Returns:
        dict with ``euler_a_deg``, ``euler_b_deg`` (the two triplets), ``R_a``, ``R_b`` (their ``(3, 3)``
        matrices), ``max_abs_diff`` (largest entry-wise difference of the matrices) and ``jacobian_rank`` (of the
        map at the first triplet).
    """
    sign = 1.0 if pitch_deg >= 0 else -1.0
    e1 = torch.tensor([yaw_deg, pitch_deg, roll_deg], dtype=torch.float64)
    e2 = torch.tensor([yaw_deg + shift_deg, pitch_deg, roll_deg + sign * shift_deg], dtype=torch.float64)
    R1, R2 = euler_to_matrix(torch.deg2rad(e1)), euler_to_matrix(torch.deg2rad(e2))
    jac = torch.autograd.functional.jacobian(lambda e: euler_to_matrix(e).reshape(9), torch.deg2rad(e1))
    rank = int(torch.linalg.matrix_rank(jac, atol=1e-9).item())
    return {
        "euler_a_deg": e1.tolist(),
        "euler_b_deg": e2.tolist(),
        "R_a": R1,
        "R_b": R2,
        "max_abs_diff": float((R1 - R2).abs().max()),
        "jacobian_rank": rank,
    }
