"""Behaviour found untested by a mutation review of rgsiam/geometry (each test fails on a planted mistake there)."""

import math
import torch
from rgsiam import geometry as g


def test_exact_lock_in_float32_sets_roll_zero_even_when_sinp_rounds_below_one():
    # at pitch = +-90 deg float32 rounding leaves 1 - |sin(pitch)| at 0.5..4 eps for many yaw/roll pairs
    yaw, roll = torch.meshgrid(torch.arange(-180.0, 181.0, 5.0), torch.arange(-180.0, 181.0, 5.0), indexing="ij")
    for pitch in (90.0, -90.0):
        e = torch.deg2rad(torch.stack((yaw.flatten(), torch.full_like(yaw.flatten(), pitch), roll.flatten()), -1))
        q = g.euler_to_quat(e)
        back = g.quat_to_euler(q)
        assert torch.equal(back[:, 2], torch.zeros_like(back[:, 2]))
        assert g.rotation_error_deg(g.euler_to_quat(back.double()), q.double()).max().item() < 0.1


def test_axis_angle_of_q_and_minus_q_is_the_short_rotation_vector():
    q = g.qnormalize(torch.randn(200, 4, dtype=torch.float64))
    a, b = g.quat_to_axis_angle(q), g.quat_to_axis_angle(-q)
    torch.testing.assert_close(a, b)
    assert (a.norm(dim=-1) <= math.pi + 1e-12).all()
