import math

import numpy as np
import pytest

from orchardnav.sim import constants as C
from orchardnav.sim.control import (
    ControlConfig,
    ControllerMemory,
    allocation_matrix,
    cascaded_control,
    euler_to_quat,
    mix,
    quat_to_euler,
    world_to_heading,
)


def test_hover_thrust_is_weight():
    f = cascaded_control(
        ControlConfig(),
        ControllerMemory(),
        1 / 240,
        1.8,
        np.zeros(3),
        (0.0, 0.0, 0.0),
        np.zeros(3),
        1.8,
        0.0,
        0.0,
    )
    assert f.sum() == pytest.approx(C.MASS * C.GRAVITY, rel=1e-6)
    assert np.allclose(f, f[0])


def test_mixer_inverts_allocation():
    wrench = np.array([20.0, 0.1, -0.2, 0.03])
    f = mix(wrench[0], tuple(wrench[1:]))
    assert allocation_matrix() @ f == pytest.approx(wrench)


@pytest.mark.parametrize("rpy", [(0.1, -0.2, 0.3), (-0.4, 0.3, -2.5), (0.0, 0.0, math.pi - 0.01)])
def test_euler_quaternion_round_trip(rpy):
    assert quat_to_euler(euler_to_quat(*rpy)) == pytest.approx(rpy, abs=1e-9)


def test_heading_frame():
    assert world_to_heading(0.0, 1.0, math.pi / 2) == pytest.approx((1.0, 0.0), abs=1e-12)


def test_forward_speed_error_pitches_nose_down():
    # Positive pitch (FLU, about +y) tilts thrust forward: rear rotors push harder.
    f = cascaded_control(
        ControlConfig(),
        ControllerMemory(),
        1 / 240,
        1.8,
        np.zeros(3),
        (0.0, 0.0, 0.0),
        np.zeros(3),
        1.8,
        1.0,
        0.0,
    )
    rear = f[1] + f[2]
    front = f[0] + f[3]
    assert rear > front


def test_yaw_rate_command_is_clipped():
    cfg = ControlConfig()
    big = cascaded_control(
        cfg, ControllerMemory(), 1 / 240, 1.8, np.zeros(3), (0, 0, 0), np.zeros(3), 1.8, 0.0, 10.0
    )
    lim = cascaded_control(
        cfg, ControllerMemory(), 1 / 240, 1.8, np.zeros(3), (0, 0, 0), np.zeros(3), 1.8, 0.0, cfg.max_yaw_rate
    )
    assert big == pytest.approx(lim)


def test_bad_gain_rejected():
    with pytest.raises(ValueError, match="kp_rate"):
        ControlConfig(kp_rate=0.0)


def _hover(mem, vel_world, cfg=None):
    return cascaded_control(cfg or ControlConfig(), mem, 1 / 240, 1.8, np.asarray(vel_world, float),
                            (0.0, 0.0, 0.0), np.zeros(3), 1.8, 0.0, 0.0)


def test_lateral_integral_leans_against_a_steady_drift():
    # Drifting right (−y) for 1 s: the integral keeps rolling left after the drift has stopped.
    mem = ControllerMemory()
    for _ in range(240):
        _hover(mem, [0.0, -0.1, 0.0])
    assert mem.int_vy == pytest.approx(0.1, rel=1e-6)  # m, heading frame
    f = _hover(mem, np.zeros(3))
    right, left = f[2] + f[3], f[0] + f[1]
    assert right > left  # right rotors harder: roll left, towards +y
    p_only = _hover(ControllerMemory(int_vy=0.1), np.zeros(3), ControlConfig(ki_vy=0.0))
    assert np.allclose(p_only, p_only[0])  # no integral: level


def test_lateral_integral_is_bounded_and_gain_checked():
    mem = ControllerMemory()
    for _ in range(5000):
        _hover(mem, [0.0, -5.0, 0.0])
    assert mem.int_vy == pytest.approx(2.0)
    with pytest.raises(ValueError, match="ki_vy"):
        ControlConfig(ki_vy=-1.0)
