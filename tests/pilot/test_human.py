"""`pilot.human`: the take-over toggle, reaction timing, the key ramp, the gamepad map and its calibration."""

from __future__ import annotations

import math

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.pilot.human import (
    GamepadCalibration,
    GamepadMap,
    HumanPilot,
    KeyRamp,
    PilotInput,
    calibrated_map,
)

DT = 1.0 / 30.0


def test_pilot_input_refuses_a_yaw_out_of_range():
    assert PilotInput(yaw=-1.0).yaw == -1.0
    for bad in (1.5, math.nan):
        with pytest.raises(ValueError, match="yaw"):
            PilotInput(yaw=bad)


def test_a_held_key_ramps_and_a_released_one_drops_to_zero():
    ramp = KeyRamp(DT, rate_per_s=3.0)
    values = [ramp.update(+1) for _ in range(15)]
    assert values[0] == pytest.approx(0.1) and values[4] == pytest.approx(0.5)
    assert values[-1] == 1.0 and max(values) == 1.0  # saturates
    assert ramp.update(0) == 0.0
    ramp.update(+1)
    assert ramp.update(-1) == pytest.approx(-0.1)  # reversing starts from 0
    with pytest.raises(ValueError):
        ramp.update(2)


def test_the_takeover_is_a_toggle_and_reaction_is_timed_from_it():
    p = HumanPilot(shared=True)
    assert not p.in_control
    assert math.isnan(p.update(PilotInput(yaw=0.5), 0.0))  # the policy flies: no reaction
    p.update(PilotInput(takeover=True), 1.0)
    assert p.in_control and p.takeovers == 1
    assert math.isnan(p.update(PilotInput(), 1.1))  # stick still centred
    assert p.update(PilotInput(yaw=0.2), 1.4) == pytest.approx(0.4)
    assert math.isnan(p.update(PilotInput(yaw=0.3), 1.5))  # only the first tick out of the deadzone
    assert p.in_control  # no press: still the pilot's, nothing to hold down
    p.update(PilotInput(takeover=True), 2.0)
    assert not p.in_control and p.takeovers == 1
    # a take-over with the stick already deflected reacts in 0 s; one handed back unmoved measures nothing
    assert p.update(PilotInput(yaw=-0.5, takeover=True), 3.0) == 0.0
    p.update(PilotInput(takeover=True), 3.5)
    p.update(PilotInput(takeover=True), 4.0)
    p.update(PilotInput(takeover=True), 4.5)
    assert p.takeovers == 3 and p.reactions_s == pytest.approx([0.4, 0.0])
    assert p.mean_reaction_s == pytest.approx(0.2)
    p.reset()
    assert not p.in_control and p.takeovers == 0 and p.mean_reaction_s is None


def test_without_a_policy_the_person_flies_every_tick():
    p = HumanPilot(shared=False)
    assert p.in_control
    assert math.isnan(p.update(PilotInput(takeover=True, yaw=0.4), 0.0))
    assert p.in_control and p.takeovers == 0


def test_gamepad_map_centre_ends_invert_and_deadzone():
    m = GamepadMap()  # SDL: a stick pushed left is negative; + turns left
    assert m.apply(0.0) == 0.0 and m.apply(0.04) == 0.0
    assert m.apply(-1.0) == 1.0 and m.apply(1.0) == -1.0
    assert m.apply(-0.525) == pytest.approx(0.5)  # rescaled outside the dead band: no jump at its edge
    assert m.apply(-0.0501) == pytest.approx(0.0001 / 0.95, abs=1e-9)
    # an off-centre transmitter: its own centre is 0, each end ±1
    rc = GamepadMap(invert=False, deadzone=0.0, axis_min=-0.6, axis_centre=0.1, axis_max=0.9)
    assert rc.apply(0.1) == 0.0 and rc.apply(0.9) == 1.0 and rc.apply(-0.6) == -1.0
    assert rc.apply(0.5) == pytest.approx(0.5) and rc.apply(-0.25) == pytest.approx(-0.5)
    assert rc.apply(1.0) == 1.0  # past the calibrated end: clipped


@pytest.mark.parametrize("fields, match", [
    ({"axis_min": 0.2}, "axis_min < axis_centre"),
    ({"deadzone": 1.0}, "deadzone"),
    ({"pause_button": 0}, "different buttons"),
    ({"yaw_axis": -1}, "yaw_axis"),
])
def test_gamepad_map_refuses_bad_fields(fields, match):
    with pytest.raises(ValueError, match=match):
        GamepadMap(**fields)


def test_gamepad_map_round_trips_through_yaml(tmp_path):
    m = GamepadMap(yaw_axis=3, invert=False, deadzone=0.1, axis_min=-0.8, axis_centre=0.05, axis_max=0.9,
                   takeover_button=4, pause_button=1, restart_button=None)
    path = m.save(tmp_path / "deep" / "gamepad.yaml")
    assert path.is_file() and GamepadMap.load(path) == m


@pytest.mark.parametrize("text, match", [
    ("yaw_axis: [1\n", "not valid YAML"),
    ("yaw_axis: 0\nthrottle: 2\n", "unknown keys"),
    ("axis_min: 0.5\n", "axis_min < axis_centre"),
    ("yaw_axis: one\n", "yaw_axis"),
    ("- 1\n- 2\n", "expected a mapping"),
])
def test_a_broken_map_file_is_one_error_naming_it(tmp_path, text, match):
    path = tmp_path / "gamepad.yaml"
    path.write_text(text)
    with pytest.raises(OrchardNavError, match=match) as err:
        GamepadMap.load(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_missing_map_file_says_how_to_make_one(tmp_path):
    with pytest.raises(OrchardNavError, match="--calibrate"):
        GamepadMap.load(tmp_path / "none.yaml")


def test_calibration_finds_the_yaw_axis_its_ends_and_its_sense():
    centre = [0.02, -0.01, -1.0]
    # a transmitter whose yaw is axis 1, left positive: no invert
    m = calibrated_map(centre, left=[0.05, 0.93, -1.0], right=[0.0, -0.88, -1.0], takeover_button=5)
    assert (m.yaw_axis, m.invert, m.axis_min, m.axis_centre, m.axis_max) == (1, False, -0.88, -0.01, 0.93)
    assert m.apply(0.93) == 1.0 and m.apply(-0.88) == -1.0 and m.takeover_button == 5
    # a gamepad: left negative, so inverted; full left still turns left
    g = calibrated_map(centre, left=[-1.0, 0.0, -1.0], right=[1.0, 0.0, -1.0], takeover_button=0)
    assert g.yaw_axis == 0 and g.invert and g.apply(-1.0) == 1.0


def test_calibration_refuses_a_stick_that_did_not_move():
    with pytest.raises(OrchardNavError, match="no axis moved"):
        calibrated_map([0.0, 0.0], [0.1, 0.0], [-0.1, 0.05], takeover_button=0)
    with pytest.raises(OrchardNavError, match="not between its ends"):
        calibrated_map([0.9, 0.0], [-1.0, 0.0], [0.5, 0.0], takeover_button=0)


def test_the_calibration_walk():
    cal = GamepadCalibration()
    assert "TAKE-OVER" in cal.prompt
    cal.press(2, [0.0, 0.0])  # centred; button 2 takes over
    cal.press(7, [-1.0, 0.0])  # not the take-over button: ignored
    assert cal.step == 1
    cal.press(2, [-1.0, 0.1])
    cal.press(2, [1.0, -0.1])
    cal.press(3, [0.0, 0.0])  # pause on 3
    cal.press(3, [0.0, 0.0])  # restart can't share it: ignored
    cal.press(2, [0.0, 0.0])  # restart: none
    assert cal.done and cal.prompt == ""
    m = cal.result()
    assert (m.yaw_axis, m.invert) == (0, True)
    assert (m.takeover_button, m.pause_button, m.restart_button) == (2, 3, None)
    with pytest.raises(OrchardNavError, match="already complete"):
        cal.press(2, [0.0, 0.0])
    with pytest.raises(OrchardNavError, match="not complete"):
        GamepadCalibration().result()
