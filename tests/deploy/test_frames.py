"""MAVLink's frames (NED, FRD) against the project's (ENU, FLU): one orientation, two descriptions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchardnav.deploy import frames as F


def _euler_matrix(roll, pitch, yaw):
    """ZYX rotation body → world, the same formula for both conventions."""
    return F.rotation_ned_frd(roll, pitch, yaw)


@pytest.mark.parametrize("seed", range(5))
def test_attitude_in_ned_is_the_same_rotation_as_in_enu(seed):
    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-math.pi, math.pi)
    r_enu_flu = _euler_matrix(roll, pitch, yaw)
    expected = F.ENU_NED @ r_enu_flu @ F.FLU_FRD
    np.testing.assert_allclose(_euler_matrix(*F.attitude_frd(roll, pitch, yaw)), expected, atol=1e-12)
    # and back
    back = F.attitude_frd(*F.attitude_frd(roll, pitch, yaw))
    np.testing.assert_allclose(back, (roll, pitch, F.wrap_angle(yaw)), atol=1e-12)


def test_heading_east_is_ninety_degrees_in_ned():
    assert F.yaw_ned(0.0) == pytest.approx(math.pi / 2)
    assert F.yaw_ned(math.pi / 2) == pytest.approx(0.0)


@pytest.mark.parametrize("seed", range(5))
def test_policy_state_from_mavlink_is_the_simulators_state(seed):
    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-math.pi, math.pi)
    vel_enu = rng.normal(size=3)
    rate_flu = rng.normal(size=3)
    height = rng.uniform(1.0, 3.0)
    body = _euler_matrix(roll, pitch, yaw).T @ vel_enu
    expected = np.array([roll, pitch, body[0], body[1], rate_flu[2], height], dtype=np.float32)

    att = F.attitude_frd(roll, pitch, yaw)
    rates = F.rates_frd(*rate_flu)
    vel_ned = tuple(F.ENU_NED @ vel_enu)
    got = F.policy_state(att[0], att[1], att[2], rates[2], vel_ned, -height)
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_a_left_turn_is_a_negative_yaw_rate_in_frd():
    assert F.rates_frd(0.0, 0.0, 0.5) == (0.0, -0.0, -0.5)


def test_velocity_in_the_heading_frame():
    fwd, left = F.velocity_heading_frame((0.0, 1.0), yaw_enu=0.0)  # east, heading east
    assert (fwd, left) == pytest.approx((1.0, 0.0))
    fwd, left = F.velocity_heading_frame((1.0, 0.0), yaw_enu=0.0)  # north, heading east: to the left
    assert (fwd, left) == pytest.approx((0.0, 1.0))
