"""The onboard loop's rules of who may fly (`orchardnav.deploy.authority`), tick by tick, each
against the real autopilot's behaviour it guards against."""

from __future__ import annotations

from dataclasses import replace

import pytest

from orchardnav.deploy.authority import Authority, AuthorityConfig, VehicleView
from orchardnav.deploy.autopilot import get_autopilot
from orchardnav.keys import AGENT, PILOT

PX4, ARDUPILOT = get_autopilot("px4"), get_autopilot("ardupilot")
AIR = VehicleView(mode="POSCTL", armed=True, height_m=1.8, on_ground=False)
"""Flying in POSCTL at 1.8 m, no failsafe."""


def _fly(authority: Authority, views: list[VehicleView], dt: float = 1 / 30, streamed: bool = True):
    """Step through ``views`` one tick apart (setpoints sent every tick when ``streamed``); the
    decisions."""
    out, last = [], None
    for i, v in enumerate(views):
        d = authority.step(v, i * dt, last)
        if streamed and d.stream:
            last = i * dt
        out.append(d)
    return out


def _seen_on_ground(ap=PX4, **kw) -> Authority:
    a = Authority(ap, AuthorityConfig(**kw))
    a.step(replace(AIR, armed=False, height_m=0.0, on_ground=True, mode="POSCTL"), 0.0, None)
    return a


def test_the_policy_flies_once_the_agent_mode_is_entered_and_holds_its_label():
    a = _seen_on_ground()
    d = _fly(a, [AIR, replace(AIR, mode="OFFBOARD"), replace(AIR, mode="OFFBOARD")])
    assert [x.agent for x in d] == [False, True, True]
    assert [x.label for x in d] == [PILOT, AGENT, AGENT]


def test_a_loop_started_with_the_vehicle_in_the_agent_mode_does_not_take_control():
    """ArduPilot stays in GUIDED after GUID_TIMEOUT; a restarted loop must not fly its first command
    (and PX4 in OFFBOARD alike): hold until the pilot selects the mode again."""
    for ap in (PX4, ARDUPILOT):
        events: list[str] = []
        a = Authority(ap, event=events.append)
        agent = replace(AIR, mode=ap.agent_mode)
        d = _fly(a, [agent, agent, replace(AIR, mode=ap.pilot_modes[0]), agent])
        assert [x.agent for x in d] == [False, False, False, True]
        assert d[0].stream and d[0].label is None
        assert any("already in" in e for e in events)


def test_a_gap_in_the_stream_longer_than_the_setpoint_timeout_ends_the_policys_turn():
    """ArduPilot GUID_TIMEOUT (3 s): the vehicle stops but stays in GUIDED; the loop must not
    believe the agent still flies."""
    events: list[str] = []
    a = Authority(ARDUPILOT, event=events.append)
    a.step(replace(AIR, mode="LOITER"), 0.0, None)
    guided = replace(AIR, mode="GUIDED")
    assert a.step(guided, 0.1, 0.0).agent
    assert a.step(guided, 2.9, 0.1).agent  # 2.8 s without a setpoint: still within GUID_TIMEOUT
    d = a.step(guided, 3.5, 0.1)
    assert not d.agent and d.label is None and d.stream  # hold setpoints, nothing recorded
    assert any("select GUIDED again" in e for e in events)
    assert a.step(replace(AIR, mode="LOITER"), 3.6, 3.5).label == PILOT
    assert a.step(guided, 3.7, 3.6).agent


def test_no_setpoint_while_an_offboard_loss_failsafe_is_pending():
    """PX4 ≥ 1.14: after the offboard-loss fallback OFFBOARD stays the intended mode and PX4
    returns to it by itself when setpoints resume; so the loop stays silent until the pilot
    chooses a mode."""
    a = _seen_on_ground()
    fallback = replace(AIR, mode="POSCTL", failsafe=True, intended_mode="OFFBOARD")
    d = _fly(a, [replace(AIR, mode="OFFBOARD"), fallback, fallback])
    assert [x.stream for x in d] == [True, False, False]
    assert d[1].label is None  # a failsafe's POSCTL is not the pilot's flying
    chosen = a.step(AIR, 1.0, None)  # the pilot selected POSCTL: cleared
    assert chosen.stream and chosen.label == PILOT
    # the failsafe flag alone (no CURRENT_MODE, an older PX4) blocks as well, but not in OFFBOARD
    assert not a.step(replace(AIR, failsafe=True), 1.1, 1.0).stream
    assert a.step(replace(AIR, mode="OFFBOARD", failsafe=True), 1.2, 1.0).stream


def test_the_agent_mode_entered_below_the_minimum_height_is_handed_back():
    events: list[str] = []
    a = Authority(PX4, AuthorityConfig(min_height=1.0), event=events.append)
    low = replace(AIR, height_m=0.2)
    d = _fly(a, [low, replace(low, mode="OFFBOARD")])
    assert d[1].request == "POSCTL" and not d[1].agent
    assert any("below the minimum" in e for e in events)


@pytest.mark.parametrize(("view", "ok"), [
    (AIR, True),
    (replace(AIR, height_m=0.5), False),  # below min_height
    (replace(AIR, on_ground=True), False),
    (replace(AIR, armed=False), False),
    (replace(AIR, mode="AUTO.TAKEOFF"), False),  # still climbing
    (replace(AIR, failsafe=True), False),
    (replace(AIR, mode="AUTO.LOITER"), True),
])
def test_the_loop_asks_for_the_agent_mode_only_in_the_air_above_the_minimum(view, ok):
    assert _seen_on_ground().may_engage(view) is ok


def test_the_loop_never_engages_a_vehicle_it_did_not_see_on_the_ground():
    """A loop started mid-air (restarted) leaves the hand-over to the pilot."""
    assert not Authority(PX4).may_engage(AIR)
    assert Authority(PX4, took_off=True).may_engage(AIR)


def test_with_an_rc_switch_the_switch_labels_and_a_stale_rc_records_nothing():
    cfg = {"rc_threshold": 1500}
    a = _seen_on_ground(**cfg)
    high, low = replace(AIR, rc_value=2000, rc_fresh=True), replace(AIR, rc_value=1000, rc_fresh=True)
    d = _fly(a, [low, replace(high, mode="OFFBOARD"), replace(high, mode="OFFBOARD", rc_fresh=False)])
    assert [x.label for x in d] == [PILOT, AGENT, None]
    # a pilot mode with the switch high is a fallback, not the pilot
    assert a.step(high, 1.0, 0.9).label is None


def test_the_switch_low_in_the_agent_mode_asks_for_the_hand_back_and_records_nothing():
    """The policy's own flying is never recorded as the pilot's."""
    a = _seen_on_ground(rc_threshold=1500)
    high = replace(AIR, mode="OFFBOARD", rc_value=2000, rc_fresh=True)
    d = _fly(a, [replace(AIR, rc_value=1000, rc_fresh=True), high, replace(high, rc_value=1000)])
    assert d[1].agent and not d[2].agent
    assert d[2].request == "POSCTL" and d[2].label is None


def test_auto_loiter_and_other_auto_modes_are_nobodys():
    a = _seen_on_ground()
    d = _fly(a, [replace(AIR, mode="AUTO.LOITER"), replace(AIR, mode="AUTO.RTL")])
    assert all(x.label is None and not x.agent for x in d)
