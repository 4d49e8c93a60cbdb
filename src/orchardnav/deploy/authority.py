"""Who may fly the vehicle, tick by tick: the onboard loop's rules against a real autopilot.

Pure: `Authority.step` takes what one tick's telemetry says (`VehicleView`) and returns what the
loop may do (`Decision`): stream setpoints at all, let the policy's command fly, record the tick
under which label, ask for a mode. Each rule follows what PX4 or ArduPilot does:

* **The policy flies only in a hand-over the loop saw.** The agent mode (PX4 OFFBOARD, ArduPilot
  GUIDED) must be *entered* while the loop watched, or granted to the loop's own request. A loop
  that starts with the vehicle already in the agent mode (a restarted ``fly``) sends hold
  setpoints until the pilot selects the mode again: ArduPilot stays in GUIDED after
  ``GUID_TIMEOUT`` and would otherwise fly the new process's first command at once.
* **A gap in the stream ends the policy's turn.** Setpoints that stopped for longer than the
  autopilot's setpoint timeout (PX4 ``COM_OF_LOSS_T`` 1 s: it leaves OFFBOARD; ArduPilot
  ``GUID_TIMEOUT`` 3 s: it stops but stays in GUIDED) mean the policy no longer flies, even
  where the mode did not change; the pilot re-selects the agent mode to hand back.
* **No setpoint while a failsafe is pending.** After an offboard-loss failsafe PX4 ≥ 1.14 keeps
  OFFBOARD as the pilot's intended mode (``CURRENT_MODE.intended_custom_mode``; the failsafe
  shows as ``HEARTBEAT.system_status`` CRITICAL) and returns to OFFBOARD by itself as soon as
  setpoints arrive again. So outside the agent mode, while the vehicle reports a failsafe or an
  intended agent mode, the loop sends nothing: the pilot clears it by choosing a mode.
* **Height.** The loop asks for the agent mode only in the air, at ``min_height`` or above, off
  the take-off, and only if it saw the vehicle on the ground first (or armed it itself); the
  agent mode entered below ``min_height`` is handed straight back.
* **Labels.** With an RC switch channel the switch decides the label, and only while
  ``RC_CHANNELS`` is fresh: a stale one records nothing. The switch low in the agent mode asks
  for the hand-back mode (the policy's own flying is never recorded as the pilot's). A pilot mode
  with the switch high is a fallback, not the pilot. Without a switch, a pilot mode is the
  pilot's unless the vehicle reports a failsafe. Other modes (AUTO.LOITER, take-off, landing,
  return) are nobody's and not recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from orchardnav.deploy.autopilot import Autopilot
from orchardnav.keys import AGENT, PILOT


@dataclass(frozen=True)
class VehicleView:
    """What one tick's telemetry says of the vehicle."""

    mode: str
    """The mode the HEARTBEAT says (`Autopilot.mode_name`)."""
    armed: bool
    height_m: float
    """Height above the autopilot's origin, m (−z of LOCAL_POSITION_NED)."""
    failsafe: bool = False
    """``HEARTBEAT.system_status`` is CRITICAL or EMERGENCY (PX4: a failsafe is active)."""
    intended_mode: str | None = None
    """The pilot's intended mode where a failsafe flies another (PX4's ``CURRENT_MODE``: its
    ``intended_custom_mode`` differs from its ``custom_mode``); None: no such difference, or the
    vehicle does not say."""
    on_ground: bool | None = None
    """``EXTENDED_SYS_STATE`` says landed; None: not known."""
    rc_value: int | None = None
    """The switch channel, µs (None: no ``RC_CHANNELS`` yet or no channel configured)."""
    rc_fresh: bool = False
    """``RC_CHANNELS`` arrived within the loop's RC timeout."""


@dataclass(frozen=True)
class Decision:
    """What the loop may do this tick."""

    stream: bool
    """Send a setpoint at all."""
    agent: bool
    """The policy's command flies (else a setpoint that holds where the vehicle is)."""
    label: str | None
    """The recorded tick's ``controlled_by``: `AGENT`, `PILOT`, or None (not recorded)."""
    request: str | None = None
    """A mode to ask for this tick (the hand-back mode), or None."""


@dataclass(frozen=True)
class AuthorityConfig:
    """Thresholds of the rules (module docstring)."""

    min_height: float = 1.0
    """The agent mode is asked for, and kept, only at or above this height, m."""
    rc_threshold: int | None = None
    """Above this, µs, the RC switch says agent; None: no switch channel configured."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_height) and self.min_height >= 0.0):
            raise ValueError(f"min_height must be ≥ 0 m, got {self.min_height}")


class Authority:
    """The rules over a flight (module docstring).

    Args:
        autopilot: the `AUTOPILOTS` entry (its agent, pilot and hand-back modes and setpoint
            timeout).
        cfg: thresholds.
        event: where each change of rule goes (a line, e.g. the loop's log).
        granted: the agent mode is the loop's from the first tick (it armed and took off in
            the agent mode itself, as on ArduPilot).
        took_off: the loop armed the vehicle and took it off itself (it may ask for the agent
            mode without having seen the vehicle on the ground).
    """

    def __init__(self, autopilot: Autopilot, cfg: AuthorityConfig | None = None,
                 event: Callable[[str], None] = lambda _: None, granted: bool = False,
                 took_off: bool = False) -> None:
        self.autopilot, self.cfg, self.event = autopilot, cfg or AuthorityConfig(), event
        self.latched = False
        """The policy holds the vehicle (a hand-over the loop saw)."""
        self.saw_ground = granted or took_off
        """The loop saw the vehicle disarmed or landed (or armed it): it may ask for the agent mode."""
        self._granted = granted
        self._prev_mode: str | None = None
        self._blocked = False
        self._rc_stale = False

    def failsafe_pending(self, v: VehicleView) -> bool:
        """Outside the agent mode, streaming would end a failsafe the pilot has not cleared."""
        agent = self.autopilot.agent_mode
        return v.mode != agent and (v.failsafe or v.intended_mode == agent)

    def may_engage(self, v: VehicleView) -> bool:
        """The loop may ask for the agent mode now (module docstring, Height)."""
        return (self.saw_ground and v.armed and v.on_ground is not True and v.height_m >= self.cfg.min_height
                and v.mode != self.autopilot.agent_mode and not v.mode.endswith("TAKEOFF")
                and not self.failsafe_pending(v))

    def step(self, v: VehicleView, now: float, last_sent: float | None) -> Decision:
        """This tick's decision; ``last_sent`` is when the loop last sent a setpoint (s, the same
        clock as ``now``; None: never)."""
        ap, cfg = self.autopilot, self.cfg
        if not v.armed or v.on_ground:
            self.saw_ground = True
        gap = math.inf if last_sent is None else now - last_sent
        if self.latched and gap > ap.setpoint_timeout_s:
            self.latched = False
            self.event(f"setpoints stopped for {gap:.1f} s: the policy no longer flies; select "
                       f"{ap.agent_mode} again to hand it back")
        request = None
        entered = v.mode == ap.agent_mode and self._prev_mode not in (None, ap.agent_mode)
        if v.mode == ap.agent_mode and self._prev_mode is None:
            if self._granted:
                entered = True
            else:
                self.event(f"the vehicle is already in {ap.agent_mode}: select it again to hand it "
                           "to the policy")
        if entered:
            if v.height_m < cfg.min_height:
                self.event(f"{ap.agent_mode} refused: height {v.height_m:.2f} m is below the "
                           f"minimum {cfg.min_height:g} m; asked for {ap.hand_back_mode}")
                request = ap.hand_back_mode
            elif v.armed:
                self.latched = True
        if v.mode != ap.agent_mode:
            self.latched = False
        self._prev_mode = v.mode

        switch = cfg.rc_threshold is not None
        rc_known = switch and v.rc_fresh and v.rc_value is not None
        switch_low = rc_known and v.rc_value <= cfg.rc_threshold  # type: ignore[operator]
        if self.latched and switch_low:
            self.latched = False
            request = ap.hand_back_mode
            self.event(f"the RC switch is low in {ap.agent_mode}: asked for {ap.hand_back_mode}")
        rc_stale = switch and v.armed and not v.rc_fresh
        if rc_stale and not self._rc_stale:
            self.event("RC_CHANNELS stale: ticks are not recorded until it is fresh again")
        self._rc_stale = rc_stale

        pending = self.failsafe_pending(v)
        if pending != self._blocked:
            self.event("failsafe pending: no setpoint until the pilot selects a mode" if pending
                       else "failsafe cleared: streaming setpoints again")
            self._blocked = pending
        agent = self.latched and v.armed
        flying = v.armed and v.on_ground is not True
        label = None
        if flying and agent and (not switch or rc_known):
            label = AGENT
        elif flying and v.mode in ap.pilot_modes:
            if switch:
                label = PILOT if switch_low else None
            elif not v.failsafe:
                label = PILOT
        return Decision(stream=not pending, agent=agent, label=label, request=request)
