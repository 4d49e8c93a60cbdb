"""The onboard loop's settings (`OnboardConfig`) and what it reports (`OnboardSummary`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from orchardnav.deploy.watchdog import WatchdogConfig
from orchardnav.errors import OrchardNavError
from orchardnav.world.conditions import SPEED_RANGE


@dataclass(frozen=True)
class OnboardConfig:
    """Settings of the onboard loop (s, m, m/s)."""

    rate_hz: float = 30.0
    """Ticks per second."""
    speed: float = 0.6
    """Forward speed while the agent flies, m/s."""
    height: float | None = None
    """Height to hold, m above the autopilot's origin; None: the height where the policy takes
    over (each hand-over)."""
    min_height: float = 1.0
    """The agent mode is asked for, and kept, only at or above this height, m: never a ground
    hold (`orchardnav.deploy.authority`)."""
    engage: bool = True
    """Ask for the agent mode after streaming ``stream_s``; False leaves it to the pilot's switch."""
    stream_s: float = 1.5
    """Setpoints streamed before asking for the agent mode (PX4 wants > 1 s)."""
    arm: bool = False
    """Arm and take off first (the simulator, a bench test); a pilot takes a real drone off."""
    rc_channel: int | None = None
    """1-based RC channel of the pilot's "AI mode" switch (the authors: 7); None: the mode alone."""
    rc_threshold: int = 1500
    """Above this, µs, the switch says agent."""
    rc_timeout_s: float = 0.5
    """With ``rc_channel``: RC_CHANNELS older than this and no tick is recorded, s."""
    engage_tries: int = 5
    """Times the agent mode is asked for (1 s apart) before the loop gives up and says why."""
    telemetry_timeout_s: float = 0.5
    """ATTITUDE or LOCAL_POSITION_NED older than this: hold."""
    max_time_s: float | None = None
    """Stop after this long; None: until stopped."""
    heartbeat_wait_s: float = 10.0
    """How long to wait for the autopilot's first HEARTBEAT."""
    camera_wait_s: float = 5.0
    """How long to wait for the camera's first frame."""
    warn_every_s: float = 2.0
    """With a risk monitor: while its alarm stays on, the ground station is warned again this
    often, s."""
    hold_risk: float | None = None
    """With a risk monitor: at or above this score, while the agent flies, the drone holds
    position (no forward speed, no turn) and the ground station is told why, until the score
    drops below it or the pilot takes over; None: never."""
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0 or not self.stream_s > 1.0:
            raise OrchardNavError(f"onboard loop needs rate_hz > 0 and stream_s > 1 s, got {self}")
        if not 0.0 <= self.speed <= SPEED_RANGE[1]:
            raise OrchardNavError(f"speed must be in 0–{SPEED_RANGE[1]:g} m/s, got {self.speed}")
        if self.height is not None and not (math.isfinite(self.height) and self.height >= self.min_height):
            raise OrchardNavError(f"height must be at least the minimum {self.min_height:g} m, "
                                  f"got {self.height}")
        if not (math.isfinite(self.min_height) and self.min_height >= 0.3):
            raise OrchardNavError(f"min_height must be ≥ 0.3 m (off the ground), got {self.min_height}")
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise OrchardNavError(f"max_time_s must be > 0 s, got {self.max_time_s}")
        if self.hold_risk is not None and not math.isfinite(self.hold_risk):
            raise OrchardNavError(f"hold_risk must be a finite score or None, got {self.hold_risk}")
        if self.rc_channel is not None and not 1 <= self.rc_channel <= 18:
            raise OrchardNavError(f"rc_channel must be in 1–18, got {self.rc_channel}")


@dataclass
class OnboardSummary:
    """What happened, counted by tick."""

    ticks: int = 0
    agent_ticks: int = 0
    pilot_ticks: int = 0
    hold_ticks: int = 0
    stop_ticks: int = 0
    recorded: int = 0
    takeovers: int = 0
    handbacks: int = 0
    warnings: int = 0
    """STATUSTEXT warnings of the risk monitor sent to the ground station."""
    risk_holds: int = 0
    """Times the risk monitor's second threshold (``hold_risk``) made the drone hold position."""
    lanes_done: int = 0
    """With a mission: lanes ended (by the camera or the geofence)."""
    turn_ticks: int = 0
    """With a mission: ticks the planner's turns flew (position setpoints)."""
    silent_ticks: int = 0
    """Ticks no setpoint went out because a failsafe was pending (`orchardnav.deploy.authority`)."""
    engage: str = ""
    """How the loop's request for the agent mode ended: ``accepted``, the refusal's reason, or
    empty (never asked)."""
    events: list[tuple[float, str]] = field(default_factory=list)
    """(time since start, s; what) for every change: mode, who flies, watchdog verdict."""
    setpoints: list[tuple[float, float, float]] = field(default_factory=list)
    """(time since start, s; forward speed, m/s; yaw rate NED, rad/s) of every setpoint sent."""
    outcome: str = ""




def summary_dict(s: OnboardSummary) -> dict[str, Any]:
    """The summary as JSON-ready numbers (events and setpoints left out)."""
    return {k: getattr(s, k) for k in ("outcome", "ticks", "agent_ticks", "pilot_ticks", "hold_ticks",
                                       "stop_ticks", "recorded", "takeovers", "handbacks", "warnings",
                                       "risk_holds", "lanes_done", "turn_ticks", "silent_ticks", "engage")}
