"""rgsiam.geometry against scipy's Rotation (scalar-last!) and against algebraic properties."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from rgsiam import geometry as g

N = 4000


def scipy_quats(n=N, seed=0):
    r = Rotation.random(n, random_state=seed)
    q = torch.tensor(r.as_quat()[:, [3, 0, 1, 2]])  # scipy is (x, y, z, w) -> ours (w, x, y, z)
    return r, g.qhemisphere(q)


def rand_q(*shape, dtype=torch.float64):
    return g.qnormalize(torch.randn(*shape, 4, dtype=dtype))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_quat_to_matrix_matches_scipy(dtype):
    r, q = scipy_quats()
    R = g.quat_to_matrix(q.to(dtype))
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(R.double(), torch.tensor(r.as_matrix()), atol=tol)


def test_matrix_to_quat_matches_scipy_and_hemisphere():
    r, q = scipy_quats()
    q2 = g.matrix_to_quat(torch.tensor(r.as_matrix()))
    assert (q2[:, 0] >= 0).all()
    assert torch.allclose(q2, q, atol=1e-10)


def test_matrix_round_trip_including_180_degrees():
    axes = torch.nn.functional.normalize(torch.randn(500, 3, dtype=torch.float64), dim=-1)
    axes = torch.cat([axes, torch.eye(3, dtype=torch.float64), -torch.eye(3, dtype=torch.float64)])
    for angle in (0.0, 1e-7, math.pi / 2, math.pi - 1e-9, math.pi):
        q = g.axis_angle_to_quat(axes * angle)
        R = g.quat_to_matrix(q)
        q2 = g.matrix_to_quat(R)
        assert torch.allclose(g.quat_to_matrix(q2), R, atol=1e-9), angle
        assert (q2[:, 0] >= 0).all()
        ref = Rotation.from_matrix(R.numpy()).as_quat()[:, [3, 0, 1, 2]]
        assert np.allclose(np.abs((q2.numpy() * ref).sum(-1)), 1.0, atol=1e-9)
    # exactly 180 degrees about x, y, z: w = 0 and the axis is recovered
    for i in range(3):
        R = torch.diag(torch.tensor([-1.0, -1.0, -1.0], dtype=torch.float64))
        R[i, i] = 1.0
        q = g.matrix_to_quat(R)
        expected = torch.zeros(4, dtype=torch.float64)
        expected[i + 1] = 1.0
        assert torch.allclose(q.abs(), expected)


def test_qmul_matches_scipy_composition():
    ra, qa = scipy_quats(seed=1)
    rb, qb = scipy_quats(seed=2)
    ours = g.qhemisphere(g.qmul(qa, qb))
    ref = g.qhemisphere(torch.tensor((ra * rb).as_quat()[:, [3, 0, 1, 2]]))
    assert torch.allclose(ours, ref, atol=1e-10)


def test_qrotate_matches_matrix_and_scipy():
    r, q = scipy_quats(500)
    v = torch.randn(500, 3, dtype=torch.float64)
    assert torch.allclose(g.qrotate(q, v), (g.quat_to_matrix(q) @ v[..., None])[..., 0], atol=1e-12)
    assert torch.allclose(g.qrotate(q, v), torch.tensor(r.apply(v.numpy())), atol=1e-12)


def test_conjugate_is_inverse_and_batched_any_rank():
    q = rand_q(3, 5, 7)
    ident = g.qmul(q, g.qconj(q))
    assert ident.shape == (3, 5, 7, 4)
    assert torch.allclose(ident, torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand_as(ident), atol=1e-12)


def test_relative_pose_with_itself_is_identity_and_composes_back():
    x, q = torch.randn(100, 3, dtype=torch.float64), rand_q(100)
    xr, qr = torch.randn(100, 3, dtype=torch.float64), rand_q(100)
    x0, q0 = g.relative_pose(x, q, x, q)
    assert torch.allclose(x0, torch.zeros_like(x0))
    assert torch.allclose(q0, torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand_as(q0), atol=1e-12)
    x_rel, q_rel = g.relative_pose(x, q, xr, qr)
    assert torch.allclose(x_rel, x - xr)  # eq. e:rel_pos
    assert (q_rel[:, 0] >= 0).all()  # ground-truth relative rotations on the w >= 0 hemisphere (DESIGN.md)
    x2, q2 = g.compose_pose(xr, qr, x_rel, q_rel)
    assert torch.allclose(x2, x) and torch.allclose(q2, g.qhemisphere(q), atol=1e-12)
    assert (q[:, 0] < 0).any()  # the case above where q2 = -q before the flip is exercised
    # eq. e:rel_ort against scipy: R_rel = R_ref^T R
    r, rr = Rotation.from_quat(q[:, [1, 2, 3, 0]].numpy()), Rotation.from_quat(qr[:, [1, 2, 3, 0]].numpy())
    assert torch.allclose(g.quat_to_matrix(q_rel), torch.tensor((rr.inv() * r).as_matrix()), atol=1e-12)


def test_hemisphere_and_normalize():
    q = torch.tensor([[-0.5, 0.5, 0.5, 0.5], [0.5, -0.5, 0.5, 0.5], [0.0, 2.0, 0.0, 0.0]])
    h = g.qhemisphere(q)
    assert (h[:, 0] >= 0).all() and torch.equal(h[0], -q[0]) and torch.equal(h[1], q[1])
    assert torch.allclose(g.qnormalize(q[2:]), torch.tensor([[0.0, 1.0, 0.0, 0.0]]))
    z = torch.zeros(2, 4, requires_grad=True)
    n = g.qnormalize(z)
    n.sum().backward()
    assert torch.equal(n, torch.zeros(2, 4)) and torch.isfinite(z.grad).all()


def test_hemisphere_picks_one_sign_on_the_boundary_w_0():
    """180° rotations (w = 0): q and -q both have w >= 0; the first nonzero of (x, y, z) decides, so both map to
    one quaternion and a literal ||q - q_hat|| of a correct prediction is 0, not 2. Off the boundary, w decides."""
    q = torch.tensor([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -0.6, 0.8], [0.0, 0.0, 0.0, -1.0], [0.0, -0.0, 0.6, -0.8],
                      [1e-9, -1.0, 0.0, 0.0], [-1e-9, 1.0, 0.0, 0.0]], dtype=torch.float64)
    h, hn = g.qhemisphere(q), g.qhemisphere(-q)
    assert torch.equal(h, hn)  # q and -q: one representative
    expected = torch.tensor([[0.0, 1.0, 0, 0], [0, 0, 0.6, -0.8], [0, 0, 0, 1.0], [0, 0, 0.6, -0.8]], dtype=torch.float64)
    assert torch.equal(h[:4], expected) and (h[:, 0] >= 0).all()
    assert torch.equal(h[4], q[4]) and torch.equal(h[5], -q[5])  # a tiny w still decides
    x, y = g.qhemisphere(torch.tensor([[0.0, 0.0, 1.0, 0.0]])), g.qhemisphere(torch.tensor([[-0.0, -0.0, -1.0, -0.0]]))
    assert (x - y).norm() == 0


def test_rotation_error_matches_scipy_and_is_double_cover_invariant():
    ra, qa = scipy_quats(seed=3)
    rb, qb = scipy_quats(seed=4)
    ref = np.degrees((ra.inv() * rb).magnitude())
    err = g.rotation_error_deg(qa, qb)
    assert np.allclose(err.numpy(), ref, atol=1e-6)
    assert torch.allclose(g.rotation_error_deg(qa, -qa), torch.zeros(N, dtype=torch.float64), atol=1e-5)
    assert torch.allclose(g.rotation_error_deg(qa, qa), torch.zeros(N, dtype=torch.float64), atol=1e-5)
    # unnormalised inputs are normalised first; factor 2: a 90-degree turn is 90, not 45
    q90 = torch.tensor([[math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]]) * 3
    assert torch.allclose(g.rotation_error_deg(q90, torch.tensor([[2.0, 0, 0, 0]])), torch.tensor([90.0]))
    # float32: stays finite near identical quaternions (clamped acos), and a zero quaternion is NaN, not 0
    q32 = qa.float()
    assert torch.isfinite(g.rotation_error_deg(q32, q32 * (1 + 1e-7))).all()
    assert torch.isnan(g.rotation_error_deg(torch.zeros(1, 4), torch.tensor([[1.0, 0, 0, 0]]))).all()


def test_quat_distance_is_sign_invariant_chord_of_the_rotation_angle():
    ra, qa = scipy_quats(seed=5)
    rb, qb = scipy_quats(seed=6)
    theta = (ra.inv() * rb).magnitude()  # scipy's rotation angle, radians
    d = g.quat_distance(qa, qb)
    assert np.allclose(d.numpy(), 2 * np.sin(theta / 4), atol=1e-9)
    for sa in (1, -1):
        for sb in (1, -1):
            assert torch.allclose(g.quat_distance(sa * qa, sb * qb), d, atol=1e-12)
    assert d.max() <= math.sqrt(2) + 1e-12 and torch.allclose(g.quat_distance(qa, -qa), torch.zeros(N, dtype=d.dtype))
    # where the labels agree in sign it is the plain ||q1 - q2|| of the paper's eq. e:metric_distance_loss
    same = (qa * qb).sum(-1) >= 0
    assert same.any() and torch.allclose(d[same], (qa - qb).norm(dim=-1)[same])
    assert g.quat_distance(qa[:3, None], qb[None, :5]).shape == (3, 5)


def test_errors_broadcast_over_leading_dimensions():
    _, qa = scipy_quats(5, seed=7)
    _, qb = scipy_quats(4, seed=8)
    all_pairs = g.rotation_error_deg(qa[:, None], qb[None, :])
    assert all_pairs.shape == (5, 4)
    assert torch.allclose(all_pairs[2, 3], g.rotation_error_deg(qa[2], qb[3]))
    xa, xb = torch.randn(5, 1, 3), torch.randn(1, 4, 3)
    assert torch.allclose(g.position_error(xa, xb), torch.cdist(xa[:, 0], xb[0]), atol=1e-5)


def test_position_error():
    a = torch.tensor([[0.0, 0, 0], [1.0, 2.0, 2.0]])
    b = torch.tensor([[3.0, 4.0, 0.0], [1.0, 2.0, 2.0]])
    assert torch.allclose(g.position_error(a, b), torch.tensor([5.0, 0.0]))


def test_errors_of_integer_inputs_are_not_truncated():
    assert torch.allclose(g.position_error(torch.tensor([3, 4, 0]), torch.tensor([0, 0, 1])), torch.tensor(26.0).sqrt())
    err = g.rotation_error_deg(torch.tensor([2, 1, 0, 0]), torch.tensor([1, 0, 0, 0]))
    assert err.dtype == torch.get_default_dtype() and abs(err.item() - 2 * math.degrees(math.atan(0.5))) < 1e-4
    assert g.rotation_error_deg(torch.ones(4, dtype=torch.float64), torch.ones(4)).dtype == torch.float64


def test_euler_matches_scipy_intrinsic_zyx():
    r, q = scipy_quats(seed=5)
    e = torch.tensor(r.as_euler("ZYX"))  # (yaw, pitch, roll)
    assert torch.allclose(g.euler_to_quat(e), q, atol=1e-10)
    assert torch.allclose(g.quat_to_euler(q), e, atol=1e-8)
    assert torch.allclose(g.euler_to_matrix(e), torch.tensor(r.as_matrix()), atol=1e-12)


def test_axis_angle_matches_scipy():
    r, q = scipy_quats(seed=6)
    rv = torch.tensor(r.as_rotvec())
    assert torch.allclose(g.quat_to_axis_angle(q), rv, atol=1e-9)
    assert torch.allclose(g.axis_angle_to_quat(rv), q, atol=1e-10)
    small = torch.tensor([[1e-9, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    assert torch.allclose(g.quat_to_axis_angle(g.axis_angle_to_quat(small)), small, atol=1e-15)


def test_gimbal_lock_is_real():
    for pitch in (90.0, -90.0):
        demo = g.gimbal_lock_demo(pitch_deg=pitch)
        assert demo["euler_a_deg"] != demo["euler_b_deg"]
        assert demo["max_abs_diff"] < 1e-12  # two different Euler triplets, one rotation
        assert demo["jacobian_rank"] == 2
        # and quat_to_euler returns one valid triplet of that rotation
        qa = g.euler_to_quat(torch.deg2rad(torch.tensor(demo["euler_a_deg"], dtype=torch.float64)))
        back = g.euler_to_quat(g.quat_to_euler(qa))
        assert g.rotation_error_deg(back, qa).item() < 1e-4
    ok = g.gimbal_lock_demo(pitch_deg=40.0)
    assert ok["jacobian_rank"] == 3 and ok["max_abs_diff"] > 0.1


def test_gradcheck_float64():
    q = torch.randn(5, 4, dtype=torch.float64, requires_grad=True)
    R = torch.linalg.qr(torch.randn(5, 3, 3, dtype=torch.float64))[0]
    assert torch.autograd.gradcheck(lambda a: g.quat_to_matrix(a), (q,))
    assert torch.autograd.gradcheck(lambda a, b: g.qmul(a, b), (q, torch.randn(5, 4, dtype=torch.float64, requires_grad=True)))
    assert torch.autograd.gradcheck(lambda a: g.quat_to_euler(a), (q,))
    assert torch.autograd.gradcheck(lambda m: g.matrix_to_quat(m), (R.requires_grad_(),))


def test_gradcheck_rotations_compose_and_conversions_float64():
    """Float64 gradcheck of qrotate, compose_pose, euler_to_quat, axis_angle_to_quat and quat_to_axis_angle.

    The conversions to and from a rotation vector are smooth away from the angles where the hemisphere flips
    (pi: w = 0) and, for quat_to_axis_angle, from the identity (|v| = 0, where its norm has infinite slope): the
    rotation vectors here are 0.3 to 2.8 rad long, the quaternions 20 to 160 degrees from the identity, and the
    Euler angles keep the pitch inside (-80, 80) degrees so that w stays away from 0."""
    gen = torch.Generator().manual_seed(2)
    d = dict(generator=gen, dtype=torch.float64)
    q, q_ref = torch.randn(5, 4, **d).requires_grad_(), torch.randn(5, 4, **d).requires_grad_()
    v, x_ref, x_rel = (torch.randn(5, 3, **d).requires_grad_() for _ in range(3))
    assert torch.autograd.gradcheck(g.qrotate, (q, v))
    assert torch.autograd.gradcheck(g.compose_pose, (x_ref, q_ref, x_rel, q))
    euler = (torch.rand(5, 3, **d) - 0.5) * torch.tensor([2.0, 2.6, 2.0], dtype=torch.float64)  # rad
    assert torch.autograd.gradcheck(g.euler_to_quat, (euler.requires_grad_(),))
    axis = torch.nn.functional.normalize(torch.randn(5, 3, **d), dim=-1)
    rotvec = axis * (0.3 + 2.5 * torch.rand(5, 1, **d))
    assert torch.autograd.gradcheck(g.axis_angle_to_quat, (rotvec.requires_grad_(),))
    angle = torch.deg2rad(20 + 140 * torch.rand(5, 1, **d))
    qa = torch.cat((torch.cos(angle / 2), axis * torch.sin(angle / 2)), -1) * (0.5 + torch.rand(5, 1, **d))
    assert torch.autograd.gradcheck(g.quat_to_axis_angle, (qa.requires_grad_(),))
    # and the round trip is the identity, so the two gradients are each other's inverse
    torch.testing.assert_close(g.quat_to_axis_angle(g.axis_angle_to_quat(rotvec)), rotvec)


def _pairs_between(lo_deg: float, hi_deg: float, n: int = 6, seed: int = 0):
    """Unnormalised float64 quaternions q1, q2 ``(n, 4)`` whose rotations are lo..hi degrees apart, with random
    signs (so both hemispheres occur)."""
    gen = torch.Generator().manual_seed(seed)
    q1 = torch.randn(n, 4, generator=gen, dtype=torch.float64)
    axis = g.qnormalize(torch.cat((torch.zeros(n, 1, dtype=torch.float64),
                                   torch.randn(n, 3, generator=gen, dtype=torch.float64)), -1))[:, 1:]
    angle = torch.deg2rad(lo_deg + (hi_deg - lo_deg) * torch.rand(n, 1, generator=gen, dtype=torch.float64))
    sign = torch.where(torch.rand(n, 1, generator=gen) < 0.5, -1.0, 1.0).double()
    scale = 0.5 + torch.rand(n, 1, generator=gen, dtype=torch.float64)
    q2 = g.qmul(q1, g.axis_angle_to_quat(axis * angle)) * sign * scale
    return q1.requires_grad_(), q2.requires_grad_()


def test_gradcheck_relative_pose_and_errors_float64():
    """Float64 gradcheck of relative_pose (a polynomial: smooth everywhere), quat_distance and rotation_error_deg.

    The last two are not differentiable everywhere, so the inputs stay 20 to 160 degrees apart: away from equal
    rotations (q2 = +-q1: the norm in d_q and acos at |<q1, q2>| = 1 have infinite slope), from 180 degrees apart
    (<q1, q2> = 0: where d_q switches between ||q1 - q2|| and ||q1 + q2|| and |<q1, q2>| has a kink) and from the
    zero quaternion."""
    gen = torch.Generator().manual_seed(1)
    x, x_ref = (torch.randn(5, 3, generator=gen, dtype=torch.float64).requires_grad_() for _ in range(2))
    q, q_ref = (torch.randn(5, 4, generator=gen, dtype=torch.float64).requires_grad_() for _ in range(2))
    assert torch.autograd.gradcheck(g.relative_pose, (x, q, x_ref, q_ref))
    q1, q2 = _pairs_between(20.0, 160.0)
    dot = (g.qnormalize(q1) * g.qnormalize(q2)).sum(-1).abs()
    assert dot.min() > 0.15 and dot.max() < 0.99  # the inputs really avoid the non-differentiable points
    assert torch.autograd.gradcheck(g.rotation_error_deg, (q1, q2))
    u1, u2 = g.qnormalize(q1.detach()).requires_grad_(), g.qnormalize(q2.detach()).requires_grad_()
    assert torch.autograd.gradcheck(g.quat_distance, (u1, u2))
    assert torch.autograd.gradcheck(g.quat_distance, (q1, q2))  # unnormalised inputs too
    # the gradient of the angle is the one of 2 acos|<u1, u2>| (radians -> degrees): check a value, not only a shape
    err = g.rotation_error_deg(u1, u2).sum()
    (grad,) = torch.autograd.grad(err, u1)
    d = (u1 * u2).sum(-1, keepdim=True)
    tangent = torch.sign(d) * (u2 - d * u1)  # the derivative of |<u1, u2>| along the unit sphere at u1
    want = -2 * 180 / math.pi * tangent / torch.sqrt(1 - d**2)
    assert torch.allclose(grad, want, atol=1e-9)


@pytest.mark.parametrize(
    "fn, args",
    [
        (g.qnormalize, (torch.zeros(3),)),
        (g.qconj, (torch.zeros(2, 3),)),
        (g.qmul, (torch.zeros(4), torch.zeros(5))),
        (g.qhemisphere, (torch.zeros(4, 3),)),
        (g.quat_to_matrix, (torch.zeros(2, 3),)),
        (g.matrix_to_quat, (torch.zeros(3, 4),)),
        (g.matrix_to_quat, (torch.zeros(3),)),
        (g.relative_pose, (torch.zeros(2, 4), torch.zeros(2, 4), torch.zeros(2, 3), torch.zeros(2, 4))),
        (g.position_error, (torch.zeros(2, 3), torch.zeros(3, 3))),
        (g.rotation_error_deg, (torch.zeros(2, 4), torch.zeros(3, 4))),
        (g.rotation_error_deg, (torch.zeros(2, 3), torch.zeros(2, 3))),
        (g.quat_distance, (torch.zeros(2, 4), torch.zeros(3, 4))),
        (g.quat_distance, (torch.zeros(2, 3), torch.zeros(2, 3))),
        (g.euler_to_quat, (torch.zeros(4),)),
        (g.axis_angle_to_quat, (torch.zeros(2, 4),)),
        (g.qnormalize, (np.zeros(4),)),
    ],
)
def test_bad_shapes_raise_value_error_with_shape(fn, args):
    with pytest.raises(ValueError, match=r"shape|Tensor|broadcast"):
        fn(*args)


def test_quat_to_euler_near_gimbal_lock_matches_scipy_and_the_rotation():
    # float64, 1e-3 .. 1e-7 rad from pitch = +-90 degrees: these used to take the gimbal-lock branch (any
    # 1 - |sin(pitch)| < 1e-6, i.e. within 0.08 degrees) and return roll = 0, a rotation up to 0.1 degrees off
    gen = torch.Generator().manual_seed(11)
    n = 64
    yaw = (torch.rand(n, generator=gen, dtype=torch.float64) * 2 - 1) * 3.0
    roll = (torch.rand(n, generator=gen, dtype=torch.float64) * 2 - 1) * 3.0
    sign = torch.where(torch.rand(n, generator=gen) < 0.5, 1.0, -1.0).double()
    for d in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
        e = torch.stack((yaw, sign * (math.pi / 2 - d), roll), -1)
        q = g.euler_to_quat(e)
        back = g.quat_to_euler(q)
        assert g.rotation_error_deg(g.euler_to_quat(back), q).max().item() < 1e-4  # the same rotation
        if d < 1e-6:
            continue  # scipy's own gimbal-lock tolerance is 1e-7 rad on the angle: it sets roll = 0 here
        ref = torch.from_numpy(Rotation.from_quat(q[:, [1, 2, 3, 0]].numpy()).as_euler("ZYX"))
        # each angle alone is conditioned as 1 / cos(pitch) near the lock: compare to that precision
        assert torch.allclose(back, ref, atol=1e-14 / d, rtol=0)


def test_quat_to_euler_at_an_exact_lock_still_sets_roll_zero_in_both_dtypes():
    for dtype in (torch.float32, torch.float64):
        for pitch in (90.0, -90.0):
            e = torch.deg2rad(torch.tensor([[30.0, pitch, 10.0], [-120.0, pitch, 75.0]], dtype=dtype))
            q = g.euler_to_quat(e)
            back = g.quat_to_euler(q)
            assert torch.equal(back[:, 2], torch.zeros(2, dtype=dtype))
            tol = 0.1 if dtype == torch.float32 else 1e-5  # degrees; float32 rounds q itself near the lock
            assert g.rotation_error_deg(g.euler_to_quat(back.double()), q.double()).max().item() < tol
