"""What the onboard loop needs to know of each autopilot: its flight modes over MAVLink and the
setpoint that makes it fly forward at a held height while the policy steers.

Frames: MAVLink speaks NED, the project ENU and FLU (`orchardnav.deploy.frames`): a + (left)
yaw rate of the policy is a − yaw rate in NED.

* **PX4.** ``HEARTBEAT.custom_mode`` packs the main mode in bits 16–23 and the sub mode in bits
  24–31 (main 6 = OFFBOARD, 3 = POSCTL; AUTO = 4 with subs 1 READY … 6 LAND). It drops the
  position in ``BODY_NED``, so the setpoint is in ``LOCAL_NED``: z held, vx/vy the forward speed
  rotated by the current yaw, and the yaw rate (type mask 0x5E3).
* **ArduPilot (Copter).** ``custom_mode`` is the mode number (4 = GUIDED). Its velocity
  setpoints want all three axes: ``BODY_OFFSET_NED`` vx forward, vy 0, vz from the height error,
  and the yaw rate (type mask 1479); resend at ≥ 1 Hz (``GUID_TIMEOUT``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from orchardnav.deploy.link import mav, mavutil
from orchardnav.errors import OrchardNavError

PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
"""PX4's main modes (``custom_mode`` bits 16–23)."""
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
"""PX4's AUTO sub modes (``custom_mode`` bits 24–31)."""
PX4_SETPOINT_MASK = 0x5E3
"""z, vx, vy and yaw rate used; x, y, vz, accelerations and yaw ignored."""
ARDUPILOT_SETPOINT_MASK = 1479
"""vx, vy, vz and yaw rate used; positions, accelerations and yaw ignored."""
ARDUPILOT_HEIGHT_GAIN = 1.0
"""ArduPilot's vz per metre of height error, 1/s (its setpoint has no z to hold)."""


def px4_custom_mode(name: str) -> int:
    """``custom_mode`` of a PX4 mode: a main mode (``"OFFBOARD"``) or ``"AUTO.LOITER"``."""
    main, _, sub = name.upper().partition(".")
    if main not in PX4_MAIN or (sub and (main != "AUTO" or sub not in PX4_AUTO_SUB)):
        raise OrchardNavError(f"unknown PX4 mode {name!r}; expected one of {sorted(PX4_MAIN)} or "
                              f"AUTO.{{{', '.join(PX4_AUTO_SUB)}}}")
    return (PX4_MAIN[main] << 16) | ((PX4_AUTO_SUB[sub] if sub else 0) << 24)


def px4_mode_name(custom_mode: int) -> str:
    """PX4 mode of a ``custom_mode``: ``"OFFBOARD"``, ``"POSCTL"``, ``"AUTO.LOITER"``, or
    ``"UNKNOWN(n)"``."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    names = {v: k for k, v in PX4_MAIN.items()}
    if main not in names:
        return f"UNKNOWN({custom_mode})"
    if names[main] == "AUTO":
        subs = {v: k for k, v in PX4_AUTO_SUB.items()}
        return f"AUTO.{subs.get(sub, sub)}"
    return names[main]


POSITION_SETPOINT_MASK = 0x9F8
"""Type mask of a position setpoint: x, y, z and yaw used; velocity, acceleration and yaw rate
ignored (PX4 and ArduPilot alike, in ``MAV_FRAME_LOCAL_NED``)."""


@dataclass(frozen=True)
class Setpoint:
    """The fields of one ``SET_POSITION_TARGET_LOCAL_NED`` (m, m/s, rad/s; NED)."""

    frame: int
    type_mask: int
    z: float
    vx: float
    vy: float
    vz: float
    yaw_rate: float
    x: float = 0.0
    """North, m (position setpoints)."""
    y: float = 0.0
    """East, m (position setpoints)."""
    yaw: float = 0.0
    """Heading, rad, clockwise from north (position setpoints)."""


@dataclass(frozen=True)
class Autopilot:
    """One autopilot's side of the onboard loop."""

    name: str
    """``px4`` or ``ardupilot``."""
    mav_autopilot: int
    """``HEARTBEAT.autopilot`` it sends."""
    agent_mode: str
    """The mode the policy flies in (PX4 OFFBOARD, ArduPilot GUIDED)."""
    pilot_modes: tuple[str, ...]
    """Modes in which the pilot flies with the transmitter: their ticks are the pilot's data."""
    hand_back_mode: str
    """The mode the loop leaves the vehicle in when it stops: the transmitter flies, centred
    sticks hold position (PX4 POSCTL, ArduPilot LOITER)."""
    setpoint_timeout_s: float
    """Setpoints older than this and the autopilot stops following them, s: PX4 leaves OFFBOARD
    after ``COM_OF_LOSS_T`` (1 s); ArduPilot stops after ``GUID_TIMEOUT`` (3 s) but stays in
    GUIDED."""

    def mode_name(self, custom_mode: int) -> str:
        """The mode a heartbeat's ``custom_mode`` says."""
        if self.name == "px4":
            return px4_mode_name(custom_mode)
        copter = mavutil.mode_mapping_bynumber(mav.MAV_TYPE_QUADROTOR)
        return copter.get(custom_mode, f"UNKNOWN({custom_mode})")

    def set_mode_params(self, mode: str) -> tuple[float, float, float]:
        """``MAV_CMD_DO_SET_MODE``'s param1–3 for ``mode`` (custom mode enabled)."""
        if self.name == "px4":
            custom = px4_custom_mode(mode)
            enabled = float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            return enabled, float((custom >> 16) & 0xFF), float(custom >> 24)
        numbers = {v: k for k, v in mavutil.mode_mapping_bynumber(mav.MAV_TYPE_QUADROTOR).items()}
        if mode.upper() not in numbers:
            raise OrchardNavError(f"unknown ArduPilot Copter mode {mode!r}")
        return float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(numbers[mode.upper()]), 0.0

    def takeoff_params(self, height: float, home_amsl: float | None) -> tuple[float, ...]:
        """``MAV_CMD_NAV_TAKEOFF``'s param1–7 to climb to ``height`` m above the origin: PX4 reads
        param7 as altitude AMSL (NaN: its ``MIS_TAKEOFF_ALT``), so it needs the home's
        ``home_amsl`` m; ArduPilot reads param7 as the height above home."""
        if not (math.isfinite(height) and height > 0):
            raise OrchardNavError(f"take-off height must be > 0 m, got {height}")
        nan = math.nan
        if self.name == "px4":
            alt = nan if home_amsl is None else home_amsl + height
            return 0.0, 0.0, 0.0, nan, nan, nan, alt
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, height

    def setpoint(self, yaw_ned: float, speed: float, z_hold_ned: float, z_ned: float,
                 yaw_rate_flu: float) -> Setpoint:
        """Forward at ``speed`` (m/s) along the heading ``yaw_ned`` (rad), height held at
        ``z_hold_ned`` (m, NED: negative up), turning at ``yaw_rate_flu`` (rad/s, + left)."""
        if not all(math.isfinite(v) for v in (yaw_ned, speed, z_hold_ned, z_ned, yaw_rate_flu)):
            raise OrchardNavError("setpoint inputs must be finite (a NaN state or command reached the loop)")
        yaw_rate_ned = -yaw_rate_flu
        if self.name == "px4":
            return Setpoint(mav.MAV_FRAME_LOCAL_NED, PX4_SETPOINT_MASK, z_hold_ned,
                            speed * math.cos(yaw_ned), speed * math.sin(yaw_ned), 0.0, yaw_rate_ned)
        vz = ARDUPILOT_HEIGHT_GAIN * (z_hold_ned - z_ned)
        return Setpoint(mav.MAV_FRAME_BODY_OFFSET_NED, ARDUPILOT_SETPOINT_MASK, 0.0, speed, 0.0, vz,
                        yaw_rate_ned)


def position_setpoint(north: float, east: float, z_hold_ned: float, yaw_ned: float) -> Setpoint:
    """Go to (``north``, ``east``) m in the local NED frame at ``z_hold_ned`` m, facing ``yaw_ned``
    rad: a waypoint leg as either autopilot flies it (its own position controller)."""
    if not all(math.isfinite(v) for v in (north, east, z_hold_ned, yaw_ned)):
        raise OrchardNavError("position setpoint inputs must be finite")
    return Setpoint(mav.MAV_FRAME_LOCAL_NED, POSITION_SETPOINT_MASK, z_hold_ned, 0.0, 0.0, 0.0, 0.0,
                    north, east, yaw_ned)


AUTOPILOTS = {
    "px4": Autopilot("px4", mav.MAV_AUTOPILOT_PX4, "OFFBOARD",
                     ("POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "ACRO"), "POSCTL", 1.0),
    "ardupilot": Autopilot("ardupilot", mav.MAV_AUTOPILOT_ARDUPILOTMEGA, "GUIDED",
                           ("LOITER", "POSHOLD", "ALT_HOLD", "STABILIZE", "ACRO"), "LOITER", 3.0),
}
"""The autopilots the onboard loop speaks to, by ``--autopilot`` name."""


def get_autopilot(name: str) -> Autopilot:
    """`AUTOPILOTS` entry; an unknown name is an error naming the known ones."""
    if name not in AUTOPILOTS:
        raise OrchardNavError(f"unknown autopilot {name!r}; expected one of {sorted(AUTOPILOTS)}")
    return AUTOPILOTS[name]
