"""PX4 and ArduPilot modes and setpoints: the numbers PX4's and ArduPilot's docs give."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from orchardnav.deploy.autopilot import (
    ARDUPILOT_SETPOINT_MASK,
    PX4_SETPOINT_MASK,
    get_autopilot,
    px4_custom_mode,
    px4_mode_name,
)
from orchardnav.errors import OrchardNavError


@pytest.mark.parametrize("name", ["OFFBOARD", "POSCTL", "AUTO.LOITER", "AUTO.LAND", "MANUAL"])
def test_px4_modes_round_trip_and_agree_with_pymavlink(name):
    custom = px4_custom_mode(name)
    assert px4_mode_name(custom) == name
    assert mavutil.interpret_px4_mode(mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom) == \
        name.split(".")[-1]


def test_px4_mode_numbers_are_the_documented_ones():
    assert px4_custom_mode("OFFBOARD") == 6 << 16
    assert px4_custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    assert get_autopilot("px4").set_mode_params("POSCTL") == (1.0, 3.0, 0.0)
    assert get_autopilot("ardupilot").set_mode_params("GUIDED") == (1.0, 4.0, 0.0)
    assert get_autopilot("ardupilot").mode_name(4) == "GUIDED"
    assert px4_mode_name(99 << 16).startswith("UNKNOWN")
    with pytest.raises(OrchardNavError, match="POSCTL.X"):
        px4_custom_mode("POSCTL.X")
    with pytest.raises(OrchardNavError, match="autopilot 'inav'"):
        get_autopilot("inav")


def test_px4_setpoint_holds_z_rotates_the_speed_by_yaw_and_flips_the_turn():
    sp = get_autopilot("px4").setpoint(yaw_ned=math.pi / 2, speed=0.6, z_hold_ned=-1.8, z_ned=-1.7,
                                      yaw_rate_flu=0.3)
    assert sp.type_mask == PX4_SETPOINT_MASK == 1507 and sp.frame == mavutil.mavlink.MAV_FRAME_LOCAL_NED
    assert sp.z == -1.8 and sp.vx == pytest.approx(0.0, abs=1e-12) and sp.vy == pytest.approx(0.6)
    assert sp.yaw_rate == -0.3  # + left in FLU is − in NED


def test_ardupilot_setpoint_is_body_velocity_with_a_height_term():
    sp = get_autopilot("ardupilot").setpoint(yaw_ned=1.0, speed=0.6, z_hold_ned=-1.8, z_ned=-1.6,
                                            yaw_rate_flu=-0.2)
    assert sp.type_mask == ARDUPILOT_SETPOINT_MASK and sp.frame == mavutil.mavlink.MAV_FRAME_BODY_OFFSET_NED
    assert (sp.vx, sp.vy) == (0.6, 0.0) and sp.vz == pytest.approx(-0.2) and sp.yaw_rate == 0.2


def test_a_nan_reaching_the_setpoint_is_refused():
    with pytest.raises(OrchardNavError, match="NaN"):
        get_autopilot("px4").setpoint(0.0, 0.6, -1.8, float("nan"), 0.0)


def test_takeoff_params_px4_altitude_amsl_and_ardupilot_height_above_home():
    """PX4 reads NAV_TAKEOFF param7 as AMSL (NaN: MIS_TAKEOFF_ALT); ArduPilot as the height above
    home, where NaN would be no height at all."""
    import math

    px4 = get_autopilot("px4").takeoff_params(1.8, home_amsl=16.0)
    assert px4[6] == pytest.approx(17.8) and all(math.isnan(v) for v in px4[3:6])
    assert math.isnan(get_autopilot("px4").takeoff_params(1.8, home_amsl=None)[6])
    assert get_autopilot("ardupilot").takeoff_params(1.8, home_amsl=None) == (0, 0, 0, 0, 0, 0, 1.8)
    with pytest.raises(OrchardNavError, match="take-off height"):
        get_autopilot("ardupilot").takeoff_params(math.nan, None)
