"""The PX4 rules the simulated vehicle (`orchardnav.deploy.vehicle`) follows: which mode change
and which arming it grants, what the offboard-loss failsafe does and when it clears, when the
sticks take over. Pure functions of explicit inputs, each naming the PX4 behaviour it copies
(PX4 ≥ 1.14's commander and failsafe framework; parameters at PX4's defaults unless said).
"""

from __future__ import annotations

from orchardnav.deploy.autopilot import px4_mode_name
from orchardnav.deploy.link import mav

PARAMS: dict[str, tuple[float, int]] = {
    "COM_OF_LOSS_T": (1.0, mav.MAV_PARAM_TYPE_REAL32),
    "COM_OBL_RC_ACT": (0, mav.MAV_PARAM_TYPE_INT32),
    "COM_RC_OVERRIDE": (1, mav.MAV_PARAM_TYPE_INT32),
    "COM_RC_STICK_OV": (30.0, mav.MAV_PARAM_TYPE_REAL32),
    "MIS_TAKEOFF_ALT": (2.5, mav.MAV_PARAM_TYPE_REAL32),
    "MPC_TKO_SPEED": (1.5, mav.MAV_PARAM_TYPE_REAL32),
    "RTL_RETURN_ALT": (60.0, mav.MAV_PARAM_TYPE_REAL32),
    "MPC_MAN_Y_MAX": (45.0, mav.MAV_PARAM_TYPE_REAL32),
    "MPC_VEL_MANUAL": (2.0, mav.MAV_PARAM_TYPE_REAL32),
}
"""The PX4 parameters the vehicle honours, with PX4's defaults (``MPC_MAN_Y_MAX`` set to the
policy's ±45 °/s; the vehicle sets ``MIS_TAKEOFF_ALT`` to its flight's height)."""

OFFBOARD_LOSS_ACTIONS = {0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "AUTO.RTL", 4: "AUTO.LAND",
                         5: "AUTO.LOITER", 6: "TERMINATE", 7: "DISARM"}
"""``COM_OBL_RC_ACT``: the action after offboard loss (PX4: 0 Position, 1 Altitude, 2 Manual,
3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm). TERMINATE and DISARM are not modes: the motors
stop."""
POSITION_MODES = ("POSCTL", "OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL",
                  "AUTO.MISSION")
"""Modes that need a valid local position estimate (PX4's mode requirements)."""
AUTO_MODES = ("AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL", "AUTO.MISSION")
FORCE_DISARM = 21196
"""``MAV_CMD_COMPONENT_ARM_DISARM`` param2 that disarms in the air."""


def offboard_loss_action(com_obl_rc_act: float) -> str:
    """The mode (or TERMINATE / DISARM) ``COM_OBL_RC_ACT`` names; an unknown value is PX4's
    default, Position."""
    return OFFBOARD_LOSS_ACTIONS.get(int(com_obl_rc_act), "POSCTL")


def set_mode_target(base_mode: float, main: float, sub: float) -> str | None:
    """The PX4 mode ``MAV_CMD_DO_SET_MODE`` names, or None. PX4 reads param2/3 as its main and sub
    mode only with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` in param1; without it PX4 derives a mode
    from the base-mode flags, which the vehicle does not copy: it refuses such a request."""
    if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    return px4_mode_name((int(main) << 16) | (int(sub) << 24))


def mode_change(mode: str, *, crashed: bool, offboard_alive: bool, position_valid: bool) -> tuple[int, str]:
    """PX4's answer to a mode change (``MAV_RESULT``, the STATUSTEXT of a refusal, ≤ 50 characters).
    Any mode is allowed while disarmed (OFFBOARD too); a mode whose requirements fail now is
    TEMPORARILY_REJECTED: OFFBOARD without a setpoint within ``COM_OF_LOSS_T``, a position mode
    without a valid local position estimate."""
    if crashed:
        return mav.MAV_RESULT_DENIED, "Mode change denied: vehicle crashed"
    if mode in POSITION_MODES and not position_valid:
        return mav.MAV_RESULT_TEMPORARILY_REJECTED, f"{mode} not available: no local position"
    if mode == "OFFBOARD" and not offboard_alive:
        return mav.MAV_RESULT_TEMPORARILY_REJECTED, "OFFBOARD not available: no setpoints"
    return mav.MAV_RESULT_ACCEPTED, ""


def arming(mode: str, *, crashed: bool, position_valid: bool) -> tuple[int, str]:
    """PX4's pre-arm answer (``MAV_RESULT``, the STATUSTEXT of a refusal): refused after a crash and
    in a mode whose position requirement fails."""
    if crashed:
        return mav.MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: vehicle crashed, reboot"
    if mode in POSITION_MODES and not position_valid:
        return mav.MAV_RESULT_TEMPORARILY_REJECTED, f"Arming denied: no local position for {mode}"
    return mav.MAV_RESULT_ACCEPTED, ""


def sticks_take_over(mode: str, com_rc_override: float, deflection: float, com_rc_stick_ov: float) -> bool:
    """Whether moving the sticks switches to Position mode: ``COM_RC_OVERRIDE`` bit 0 in the auto
    modes, bit 1 in OFFBOARD (PX4's default 1: the auto modes only), once a stick is deflected
    more than ``COM_RC_STICK_OV`` % (``deflection`` in [0, 1])."""
    bits = int(com_rc_override)
    enabled = (mode in AUTO_MODES and bits & 1) or (mode == "OFFBOARD" and bits & 2)
    return bool(enabled) and deflection > com_rc_stick_ov / 100.0


def offboard_loss_clears(failsafe: bool, intended_mode: str, offboard_alive: bool) -> bool:
    """PX4 ≥ 1.14: the offboard-loss failsafe clears when its cause does, and the vehicle returns
    to the pilot's intended mode, OFFBOARD, by itself, unless the pilot chose another mode since."""
    return failsafe and intended_mode == "OFFBOARD" and offboard_alive
