"""The onboard loop's setting up: the autopilot's first answers, its streams, the camera, and
with ``--arm`` the take-off; and each tick's `VehicleView` read from the telemetry.

Take-off: PX4 reads ``MAV_CMD_NAV_TAKEOFF``'s param7 as altitude AMSL, so the home's altitude is
asked for first (``HOME_POSITION``); ArduPilot takes off only in GUIDED and reads param7 as the
height above home (`Autopilot.takeoff_params`). The loop returns once the vehicle is up, so the
held height is never taken on the ground.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

from orchardnav.deploy.authority import VehicleView
from orchardnav.deploy.autopilot import Autopilot
from orchardnav.deploy.camera import CameraSource
from orchardnav.deploy.link import MavLink, mav
from orchardnav.deploy.onboard_config import OnboardConfig
from orchardnav.errors import OrchardNavError

TAKEOFF_HEIGHT = 1.8
"""Height ``--arm`` takes off to without ``--height``, m (the paper's 1.6–2.0 m)."""
CURRENT_MODE_ID = 436
"""``CURRENT_MODE``'s message id (PX4 ≥ 1.15 sends the pilot's intended mode in it)."""


def connect(link: MavLink, camera: CameraSource, autopilot: Autopilot, cfg: OnboardConfig,
            event: Callable[[str], None]) -> bool:
    """Wait for the autopilot, its telemetry and the camera, each wait bounded by
    ``cfg.max_time_s`` too; arm and take off if ``cfg.arm``. Returns whether the loop already
    holds the agent mode (ArduPilot takes off in GUIDED)."""
    c = cfg
    limit = math.inf if c.max_time_s is None else c.max_time_s
    link.wait_for("HEARTBEAT", min(c.heartbeat_wait_s, limit),
                  " (is the autopilot on this address, and sending?)")
    hb = link.telemetry.get("HEARTBEAT")
    if hb.autopilot != autopilot.mav_autopilot:
        raise OrchardNavError(f"{link.url}: HEARTBEAT says autopilot {hb.autopilot}, not "
                              f"{autopilot.name} ({autopilot.mav_autopilot}); see --autopilot")
    streams = [(mav.MAVLINK_MSG_ID_ATTITUDE, c.rate_hz), (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, c.rate_hz),
               (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0), (CURRENT_MODE_ID, 2.0)]
    if c.rc_channel is not None:
        streams.append((mav.MAVLINK_MSG_ID_RC_CHANNELS, c.rate_hz))
    for msg_id, hz in streams:
        link.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
    for name in ("ATTITUDE", "LOCAL_POSITION_NED"):
        link.wait_for(name, min(3.0, limit), " (the state the policy needs)")
    if c.rc_channel is not None:
        link.wait_for("RC_CHANNELS", min(3.0, limit), f" (--rc-channel {c.rc_channel} is read from it)")
    camera.wait_first(min(c.camera_wait_s, limit))
    return take_off(link, autopilot, c, event, limit) if c.arm else False


def take_off(link: MavLink, ap: Autopilot, c: OnboardConfig, event: Callable[[str], None],
             limit: float = math.inf) -> bool:
    """Arm and climb to ``c.height`` (else `TAKEOFF_HEIGHT`) m, ArduPilot in GUIDED, which it takes
    off in; returns once there (within ``limit`` s and 30 s), whether the agent mode is held."""
    height = c.height if c.height is not None else TAKEOFF_HEIGHT
    granted = False
    if ap.name == "ardupilot":
        result = link.command_wait(mav.MAV_CMD_DO_SET_MODE, *ap.set_mode_params(ap.agent_mode))
        if result != mav.MAV_RESULT_ACCEPTED:
            raise OrchardNavError(f"{link.url}: {ap.agent_mode} refused before take-off "
                                  f"(MAV_RESULT {result})")
        granted = True
    home = None
    if ap.name == "px4":
        link.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
        with contextlib.suppress(OrchardNavError):
            home = link.wait_for("HOME_POSITION", min(2.0, limit)).altitude / 1e3
    result = link.command_wait(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    if result != mav.MAV_RESULT_ACCEPTED:
        raise OrchardNavError(f"{link.url}: arming refused (MAV_RESULT {result}){_status_text(link)}")
    result = link.command_wait(mav.MAV_CMD_NAV_TAKEOFF, *ap.takeoff_params(height, home))
    if result != mav.MAV_RESULT_ACCEPTED:
        raise OrchardNavError(f"{link.url}: take-off refused (MAV_RESULT {result}){_status_text(link)}")
    event(f"armed, taking off to {height:g} m")
    deadline = time.monotonic() + min(30.0, limit)
    while time.monotonic() < deadline:
        link.poll()
        if -float(link.telemetry.get("LOCAL_POSITION_NED").z) >= min(height - 0.2, c.min_height + 0.1):
            event("took off")
            return granted
        time.sleep(0.02)
    raise OrchardNavError(f"{link.url}: the vehicle did not climb to {height:g} m in {min(30.0, limit):g} s")


def _status_text(link: MavLink) -> str:
    """The vehicle's newest STATUSTEXT, for an error message."""
    text = link.telemetry.status_text()
    return f': "{text}"' if text else ""


def heartbeat_mode(hb: Any, autopilot: Autopilot) -> tuple[str, bool]:
    """A HEARTBEAT's flight mode, as ``autopilot`` names it, and whether the vehicle is armed."""
    return autopilot.mode_name(int(hb.custom_mode)), bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def vehicle_view(link: MavLink, autopilot: Autopilot, c: OnboardConfig, now: float) -> VehicleView:
    """What this tick's telemetry says (`orchardnav.deploy.authority.VehicleView`)."""
    tel = link.telemetry
    hb = tel.get("HEARTBEAT")
    pos = tel.get("LOCAL_POSITION_NED")
    ext = tel.get("EXTENDED_SYS_STATE")
    on_ground = None
    if ext is not None and tel.age("EXTENDED_SYS_STATE", now) < 3.0:
        on_ground = int(ext.landed_state) == mav.MAV_LANDED_STATE_ON_GROUND
    cur = tel.get("CURRENT_MODE")
    intended = None
    if cur is not None and tel.age("CURRENT_MODE", now) < 3.0 and int(cur.intended_custom_mode) \
            and int(cur.intended_custom_mode) != int(cur.custom_mode):  # a failsafe's mode
        intended = autopilot.mode_name(int(cur.intended_custom_mode))
    rc = tel.get("RC_CHANNELS")
    rc_value = getattr(rc, f"chan{c.rc_channel}_raw", None) if (rc and c.rc_channel) else None
    mode, armed = heartbeat_mode(hb, autopilot)
    return VehicleView(mode=mode, armed=armed, height_m=-float(pos.z),
                       failsafe=int(hb.system_status) in (mav.MAV_STATE_CRITICAL, mav.MAV_STATE_EMERGENCY),
                       intended_mode=intended, on_ground=on_ground, rc_value=rc_value,
                       rc_fresh=tel.age("RC_CHANNELS", now) <= c.rc_timeout_s)
