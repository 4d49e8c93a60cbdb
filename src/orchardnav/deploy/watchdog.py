"""The onboard loop's decisions each tick, apart from any link or camera: who flies, and whether
the policy's command may go out.

* **Who flies.** The agent while the autopilot is in its agent mode (PX4 OFFBOARD, ArduPilot
  GUIDED) and, where an RC channel is configured as the switch, that channel says agent (the
  authors: channel 7 above 1500 µs). Otherwise the pilot: a failsafe also leaves OFFBOARD for
  POSCTL, so the mode alone cannot tell a pilot from a failsafe, and the switch can.
* **The pilot's command.** While the pilot flies, the recorded ``pilot_command`` is the measured
  yaw rate scaled to the command's range (±45 °/s = ±1): what the drone did, whatever sticks,
  mode or failsafe made it turn.
* **Watchdogs** (`Watchdog.check`): no HEARTBEAT for ``link_timeout_s`` → stop commanding (the
  autopilot's own failsafe takes over); a camera frame older than ``frame_timeout_s``, or an
  inference that overran its budget → yaw rate 0 and hold until fresh frames return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from orchardnav.keys import AGENT, MAX_YAW_RATE_DEG, PILOT

FLY = "fly"
"""Send the policy's command."""
HOLD = "hold"
"""Send yaw rate 0 and no forward speed: hold where it is."""
STOP = "stop"
"""Send nothing: the link is gone."""


@dataclass(frozen=True)
class WatchdogConfig:
    """Limits of the onboard loop, s."""

    frame_timeout_s: float = 0.1
    """A frame older than this is stale: hold."""
    link_timeout_s: float = 1.0
    """No HEARTBEAT for this long: the link is lost, stop commanding."""
    inference_budget_s: float = 1.0 / 30.0
    """An inference longer than one 30 Hz tick overran: hold for that tick."""

    def __post_init__(self) -> None:
        for name in ("frame_timeout_s", "link_timeout_s", "inference_budget_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Verdict:
    """What the loop does this tick, and why (empty when it flies)."""

    action: str
    reason: str = ""


class Watchdog:
    """`check` each tick with the times of the last frame and heartbeat (one clock, s)."""

    def __init__(self, cfg: WatchdogConfig | None = None) -> None:
        self.cfg = cfg or WatchdogConfig()

    def check(self, now: float, frame_time: float | None, heartbeat_time: float | None,
              inference_s: float = 0.0) -> Verdict:
        """The verdict for this tick: `STOP` before `HOLD` before `FLY`."""
        c = self.cfg
        if heartbeat_time is None or now - heartbeat_time > c.link_timeout_s:
            age = "none yet" if heartbeat_time is None else f"none for {now - heartbeat_time:.2f} s"
            return Verdict(STOP, f"link lost: HEARTBEAT {age} (limit {c.link_timeout_s:g} s)")
        if frame_time is None or now - frame_time > c.frame_timeout_s:
            age = "none yet" if frame_time is None else f"{now - frame_time:.3f} s old"
            return Verdict(HOLD, f"camera stalled: frame {age} (limit {c.frame_timeout_s:g} s)")
        if inference_s > c.inference_budget_s:
            return Verdict(HOLD, f"inference overran: {1e3 * inference_s:.1f} ms "
                                 f"(budget {1e3 * c.inference_budget_s:.1f} ms)")
        return Verdict(FLY)


def who_flies(mode: str, agent_mode: str, rc_value: int | None = None,
              rc_threshold: int | None = None) -> str:
    """`AGENT` or `PILOT` (the module's docstring); ``rc_value`` in µs, ``rc_threshold`` None
    when no switch channel is configured."""
    if mode != agent_mode:
        return PILOT
    if rc_threshold is not None and (rc_value is None or rc_value <= rc_threshold):
        return PILOT
    return AGENT


def pilot_command(yaw_rate_flu: float) -> float:
    """The pilot's command from the measured yaw rate (rad/s, + left): in [-1, 1], NaN unknown."""
    if not math.isfinite(yaw_rate_flu):
        return math.nan
    return max(-1.0, min(1.0, math.degrees(yaw_rate_flu) / MAX_YAW_RATE_DEG))
