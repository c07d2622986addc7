"""Exercise checks of notebook 01, pose representation (``notebooks/01_pose_representation.ipynb``)."""

from __future__ import annotations

from typing import Any, Optional

from .core import register
from .helpers import _close, _gradcheck, _near_miss, _number, _rand_quats, _tensor_like


@register("01.1", "01_pose_representation", "value",
          "Angle (degrees, one decimal) of the rotation qmul(qz90, qx60): 60° about x, then 90° about z.")
def _check_01_1(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G

    qx = G.axis_angle_to_quat(torch.tensor([math.pi / 3, 0.0, 0.0], dtype=torch.float64))
    qz = G.axis_angle_to_quat(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    ref = math.degrees(G.quat_to_axis_angle(G.qmul(qz, qx)).norm().item())
    a = _number(answer)
    if _close(a, ref, 0.05):  # half a unit of the one decimal asked for: only 104.5 passes, not 104.4
        return None
    if _close(a, 150.0, 0.1):
        return ("two turns add up to their sum only when they share an axis: compute qmul(qz90, qx60) and read "
                "its angle")
    if _close(a, ref / 2, 0.1):
        return "that is half the angle: a unit quaternion (w, v) turns by 2 acos(|w|)"
    if _close(a, math.degrees(2 * math.pi) - ref, 0.1):
        return "that is 360° minus the angle: take the angle in [0°, 180°], 2 acos(|w|)"
    if _close(a, math.radians(ref), 1e-3):
        return "that is in radians: give the angle in degrees"
    return _near_miss(a, ref, "one decimal") or ("not this angle: the angle of a unit quaternion is 2 acos(|w|), w "
                                                 "the scalar part of the product")


@register("01.2", "01_pose_representation", "value",
          "A paper reports a median orientation error of 4.3° computed with PoseNet's script (no factor 2): the true median?")
def _check_01_2(answer: Any) -> Optional[str]:
    import math

    ref = 2 * 4.3  # the script computes acos(|<q1, q2>|): half the rotation angle, so every error is halved
    a = _number(answer)
    if _close(a, ref, 0.05):
        return None
    if _close(a, 4.3 / 2, 0.05):
        return "the script already halves the angle (it omits the 2 of 2 acos|<q1, q2>|): undo it the other way"
    if _close(a, 4.3, 0.05):
        return "the script misses the factor 2 of 2 acos(|<q1, q2>|), so its number is not the true angle"
    if _close(a, math.radians(ref), 1e-3):
        return "that is in radians: give the angle in degrees, as the paper reports it"
    return "the script computes acos(|<q1, q2>|) instead of 2 acos(|<q1, q2>|); the median scales with it"


@register("01.3", "01_pose_representation", "value",
          "At pitch 90°, the roll (degrees) that with yaw 0 gives the same camera as (yaw, pitch, roll) = (30°, 90°, 10°).")
def _check_01_3(answer: Any) -> Optional[str]:
    import math

    import torch

    from rgsiam import geometry as G

    def same_camera(roll_deg: float) -> bool:
        e = torch.deg2rad(torch.tensor([[0.0, 90.0, roll_deg], [30.0, 90.0, 10.0]], dtype=torch.float64))
        R = G.euler_to_matrix(e)
        return torch.allclose(R[0], R[1], atol=1e-6)

    a = _number(answer)
    if same_camera(a):
        return None
    if same_camera(math.degrees(a)):
        return "that is in radians: give the roll in degrees"
    if _close(a, 40.0, 0.1):
        return "at pitch +90° yaw and roll do not simply add: check the sign with which each enters"
    if _close(a, 20.0, 0.1):
        return ("not the same camera: check the signs with which yaw and roll enter at pitch +90° by comparing "
                "the two cameras' rotation matrices (G.euler_to_matrix)")
    return "at pitch ±90° only one combination of yaw and roll matters (see the shift column of the table)"


@register("01.4", "01_pose_representation", "implement",
          "Write hamilton(a, b): the Hamilton product a * b of (..., 4) quaternions (w, x, y, z).")
def _check_01_4(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    if not callable(fn):
        return "the answer is a function: def hamilton(a, b): ... returning a (..., 4) tensor"
    g = torch.Generator().manual_seed(14)
    a = torch.cat((torch.randn(6, 4, generator=g, dtype=torch.float64), _rand_quats(3, 1)[:5]))
    b = torch.cat((torch.randn(6, 4, generator=g, dtype=torch.float64), _rand_quats(3, 2)[:5]))
    b[-1] = -a[-1]                     # an antipodal pair
    a[0] = 0.0                         # a zero quaternion: the product is zero
    ref = G.qmul(a, b)
    # the answer gets copies, so an in-place edit of its inputs cannot change the check's own tensors
    out = _tensor_like(fn(a.clone(), b.clone()), ref.shape, "hamilton(a, b)")
    if torch.allclose(out, ref, atol=1e-9):
        try:
            single = fn(a[1].clone(), b[1].clone())
        except (IndexError, RuntimeError, ValueError):
            single = None
        if (not isinstance(single, torch.Tensor) or single.shape != ref[1].shape
                or not torch.allclose(single, ref[1], atol=1e-9)):  # allclose alone broadcasts a (1, 4)
            return ("batches work but a single (4,) quaternion does not give a (4,) result: index the last "
                    "dimension, q[..., 0]")
        return _gradcheck(fn, (a[:4], b[:4]))
    if torch.allclose(out, G.qmul(b, a), atol=1e-9):
        return "that is b * a: the Hamilton product does not commute, the vector part's cross product changes sign"
    if torch.allclose(out[..., 0], ref[..., 0], atol=1e-9):
        return "w is right but (x, y, z) is not: w_a v_b + w_b v_a + v_a × v_b"
    if torch.allclose(out[..., 1:], ref[..., 1:], atol=1e-9):
        return "(x, y, z) is right but w is not: w = w_a w_b - <v_a, v_b>"
    return "not the Hamilton product: check each of the 16 terms and their signs (i² = j² = k² = ijk = -1)"


@register("01.5", "01_pose_representation", "implement",
          "Write orientation_error_deg(q1, q2): the angle (degrees) between (N, 4) quaternions, sign- and length-invariant.")
def _check_01_5(fn: Any) -> Optional[str]:
    import torch

    from rgsiam import geometry as G

    if not callable(fn):
        return "the answer is a function: def orientation_error_deg(q1, q2): ... returning an (N,) tensor"
    q1 = _rand_quats(8, 3)
    q2 = _rand_quats(8, 4)
    q2[5], q2[6], q2[7] = -q1[5], q1[6], q1[7] + 1e-12  # antipodal (0°), identical (0°) and near-identical
    q2[8] = -q1[8]
    scale = torch.linspace(0.5, 3.0, len(q1), dtype=torch.float64)[:, None]
    ref = G.rotation_error_deg(q1, q2)
    out = _tensor_like(fn(q1, q2), ref.shape, "orientation_error_deg(q1, q2)")
    if torch.isnan(out).any():
        return "NaN: rounding can put <q1, q2> just above 1; clamp it to [0, 1] before acos"
    if not torch.allclose(out, ref, atol=1e-4):
        if torch.allclose(out, ref / 2, atol=1e-4):
            return "every angle is halved: the factor 2 of 2 acos(|<q1, q2>|) is missing (PoseNet's script)"
        if torch.allclose(out, torch.deg2rad(ref), atol=1e-6):
            return "that is in radians: convert to degrees"
        no_abs = torch.rad2deg(2 * torch.acos(((q1 * q2).sum(-1)).clamp(-1, 1)))
        if torch.allclose(out, no_abs, atol=1e-4):
            return "q and -q (the antipodal pair) give 360°: take |<q1, q2>| so both hemispheres count as one rotation"
        return "not the rotation angle: 2 acos(|<q1, q2>|) for unit q1, q2, in degrees"
    for args, what in (((q1 * scale, q2), "c q1, q2"), ((q1, q2 * scale), "q1, c q2")):
        out_scaled = _tensor_like(fn(*args), ref.shape, f"orientation_error_deg({what})")
        if not torch.allclose(out_scaled, ref, atol=1e-4):
            return ("a quaternion of length 2 gives a different angle: normalise q1 and q2 first (c q is the same "
                    "rotation)")
    return None
