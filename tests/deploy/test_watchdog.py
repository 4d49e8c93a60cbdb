"""The onboard loop's watchdogs and take-over rules, on a clock the test sets."""

from __future__ import annotations

import math

import pytest

from orchardnav.deploy.watchdog import FLY, HOLD, STOP, Watchdog, WatchdogConfig, pilot_command, who_flies
from orchardnav.keys import AGENT, PILOT


def test_a_camera_stall_holds_within_100_ms_and_flies_again_on_a_fresh_frame():
    dog = Watchdog()
    assert dog.check(10.0, frame_time=9.95, heartbeat_time=9.9).action == FLY
    stalled = dog.check(10.0, frame_time=9.89, heartbeat_time=9.9)
    assert stalled.action == HOLD and "camera stalled" in stalled.reason and "0.110 s old" in stalled.reason
    assert dog.check(10.2, frame_time=10.19, heartbeat_time=10.1).action == FLY


def test_link_loss_stops_commanding_and_outranks_a_stall():
    dog = Watchdog()
    v = dog.check(10.0, frame_time=5.0, heartbeat_time=8.9)
    assert v.action == STOP and "1.10 s" in v.reason
    assert dog.check(0.0, frame_time=0.0, heartbeat_time=None).action == STOP


def test_an_inference_overrun_holds_for_that_tick():
    dog = Watchdog(WatchdogConfig(inference_budget_s=0.02))
    v = dog.check(1.0, 0.99, 0.9, inference_s=0.025)
    assert v.action == HOLD and "25.0 ms" in v.reason
    assert dog.check(1.0, 0.99, 0.9, inference_s=0.01).action == FLY


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="frame_timeout_s"):
        WatchdogConfig(frame_timeout_s=0)


def test_the_agent_flies_only_in_its_mode_and_with_the_switch_on():
    assert who_flies("OFFBOARD", "OFFBOARD") == AGENT
    assert who_flies("POSCTL", "OFFBOARD") == PILOT
    assert who_flies("OFFBOARD", "OFFBOARD", rc_value=1900, rc_threshold=1500) == AGENT
    assert who_flies("OFFBOARD", "OFFBOARD", rc_value=1100, rc_threshold=1500) == PILOT  # a failsafe too
    assert who_flies("OFFBOARD", "OFFBOARD", rc_value=None, rc_threshold=1500) == PILOT


def test_the_pilots_command_is_the_measured_yaw_rate_scaled():
    assert pilot_command(math.radians(22.5)) == pytest.approx(0.5)
    assert pilot_command(math.radians(-90.0)) == -1.0
    assert math.isnan(pilot_command(float("nan")))
