"""A person as the pilot: the take-over toggle, reaction timing, keys and gamepad maps.

Device-independent: what a keyboard or a joystick reports reaches here as plain numbers (a
`PilotInput`, a raw axis value), so the same logic runs in the simulator's window
(`orchardnav.teleop`) and is tested without one. Commands are normalised yaw rates in [-1, 1];
+ turns left (REP 103), as everywhere in the project.

The take-over is a **toggle**: one press takes the drone from the policy, the next hands it back.
Users of other tools missed that a take-over button there had to be held down; a toggle has
nothing to hold, and the window shows its binding at all times.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from orchardnav.config import load_yaml, save_yaml
from orchardnav.errors import OrchardNavError


@dataclass(frozen=True)
class PilotInput:
    """What the person did since the last control tick."""

    yaw: float = 0.0
    """Yaw command from the stick or the keys, in [-1, 1]; + turns left; 0 inside the deadzone."""
    takeover: bool = False
    """The take-over button was pressed (an edge: once per press): take over, or hand back."""
    pause: bool = False
    """The pause button was pressed: pause, or go on."""
    restart: bool = False
    """The restart button was pressed: fly the row again from its start."""
    quit: bool = False
    """End the session (Esc, the window closed)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.yaw) and -1.0 <= self.yaw <= 1.0):
            raise ValueError(f"PilotInput.yaw must be in [-1, 1], got {self.yaw!r}")


class KeyRamp:
    """A held key as a yaw command: it ramps towards ±1, and drops to 0 when the key is released.

    A key is all or nothing; ramping lets a tap make a small correction and a held key a full
    turn. Reversing starts the new direction from 0.

    Args:
        ctrl_dt: control period, s.
        rate_per_s: how fast a held key moves the command, per s (2.5: full in 0.4 s).
    """

    def __init__(self, ctrl_dt: float, rate_per_s: float = 2.5) -> None:
        if not ctrl_dt > 0 or not rate_per_s > 0:
            raise ValueError(f"KeyRamp needs ctrl_dt > 0 and rate_per_s > 0, got {ctrl_dt}, {rate_per_s}")
        self.ctrl_dt = ctrl_dt
        self.rate_per_s = rate_per_s
        self.value = 0.0

    def reset(self) -> None:
        """No key held."""
        self.value = 0.0

    def update(self, direction: int) -> float:
        """One tick with ``direction`` held (+1 left, -1 right, 0 none); returns the command."""
        if direction not in (-1, 0, 1):
            raise ValueError(f"direction must be -1, 0 or 1, got {direction!r}")
        if direction == 0:
            self.value = 0.0
            return self.value
        if self.value * direction < 0:
            self.value = 0.0
        step = self.rate_per_s * self.ctrl_dt
        self.value = max(-1.0, min(1.0, self.value + direction * step))
        return self.value


class HumanPilot:
    """The person's side of a shared-control flight: who flies, take-overs, reaction times.

    With a policy (``shared``) the policy flies until the person presses take-over, and gets the
    drone back at the next press. Without one the person flies every tick (a demonstration) and
    the take-over button does nothing.

    Reaction time: after a take-over, the seconds until the first tick on which the stick is out
    of its deadzone (``yaw != 0``; keys: one held), the take-over tick included (0 s when the
    stick was already deflected). A hand-back before that measures nothing.

    Args:
        shared: a policy flies when the person does not.
    """

    def __init__(self, shared: bool) -> None:
        self.shared = shared
        self.reset()

    def reset(self) -> None:
        """A new flight: the policy flies (a demonstration: the person)."""
        self.in_control = not self.shared
        self.takeovers = 0
        self.reactions_s: list[float] = []
        self._since: float | None = None

    def update(self, inp: PilotInput, time_s: float) -> float:
        """One control tick at flight time ``time_s`` (s): apply a take-over press, time the reaction.

        Returns:
            This tick's reaction time, s, on the tick that ends one; NaN on every other tick.
        """
        if self.shared and inp.takeover:
            self.in_control = not self.in_control
            if self.in_control:
                self.takeovers += 1
                self._since = time_s
            else:
                self._since = None
        if self.in_control and self._since is not None and inp.yaw != 0.0:
            reaction = time_s - self._since
            self.reactions_s.append(reaction)
            self._since = None
            return reaction
        return math.nan

    @property
    def mean_reaction_s(self) -> float | None:
        """Mean of the flight's reaction times, s; None when none was measured."""
        return sum(self.reactions_s) / len(self.reactions_s) if self.reactions_s else None


# -- gamepad map ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class GamepadMap:
    """How a joystick's axis and buttons fly the drone (an SDL joystick: a gamepad, or an RC
    transmitter in USB-joystick mode). Axis values are SDL's, in [-1, 1]."""

    yaw_axis: int = 0
    """Index of the axis that steers."""
    invert: bool = True
    """Negate the axis: SDL reports a stick pushed left as negative, and + turns left."""
    deadzone: float = 0.05
    """Half-width of the dead band around the centre, as a fraction of full deflection, in [0, 1)."""
    axis_min: float = -1.0
    """Raw axis value at one end of the stick's travel (calibrated)."""
    axis_centre: float = 0.0
    """Raw axis value with the stick let go (calibrated)."""
    axis_max: float = 1.0
    """Raw axis value at the other end (calibrated)."""
    takeover_button: int = 0
    """Button that takes over and hands back (a toggle: press once each way)."""
    pause_button: int | None = None
    """Button that pauses and resumes; None: the P key only."""
    restart_button: int | None = None
    """Button that restarts the row; None: the R key only."""

    def __post_init__(self) -> None:
        if isinstance(self.yaw_axis, bool) or not isinstance(self.yaw_axis, int) or self.yaw_axis < 0:
            raise ValueError(f"yaw_axis must be an axis index ≥ 0, got {self.yaw_axis!r}")
        if not 0.0 <= self.deadzone < 1.0:
            raise ValueError(f"deadzone must be in [0, 1), got {self.deadzone!r}")
        if not (all(math.isfinite(v) for v in (self.axis_min, self.axis_centre, self.axis_max))
                and self.axis_min < self.axis_centre < self.axis_max):
            raise ValueError(f"axis_min < axis_centre < axis_max needed, got {self.axis_min!r}, "
                             f"{self.axis_centre!r}, {self.axis_max!r}")
        buttons = [b for b in (self.takeover_button, self.pause_button, self.restart_button) if b is not None]
        if any(isinstance(b, bool) or not isinstance(b, int) or b < 0 for b in buttons):
            raise ValueError(f"buttons must be indices ≥ 0 (pause, restart: or None), got {buttons}")
        if len(set(buttons)) != len(buttons):
            raise ValueError(f"take-over, pause and restart need different buttons, got {buttons}")

    def apply(self, raw: float) -> float:
        """The yaw command, in [-1, 1] (+ left), of a raw axis value.

        Piecewise linear: the calibrated centre → 0, each end → ±1 (so an off-centre stick still
        reaches both ends); then the sign flip; then the dead band, outside which the command is
        rescaled to start from 0 (no jump at its edge).
        """
        raw = float(raw)
        if not math.isfinite(raw):
            raise ValueError(f"axis value must be finite, got {raw!r}")
        c = self.axis_centre
        v = (raw - c) / (self.axis_max - c) if raw >= c else (raw - c) / (c - self.axis_min)
        v = max(-1.0, min(1.0, v))
        if self.invert:
            v = -v
        if abs(v) <= self.deadzone:
            return 0.0
        return math.copysign((abs(v) - self.deadzone) / (1.0 - self.deadzone), v)

    def save(self, path: str | Path) -> Path:
        """Write the map as YAML (its folder created); returns the path."""
        path = Path(path).expanduser()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            save_yaml(self, path)
        except OSError as exc:
            raise OrchardNavError(f"{path}: cannot write the gamepad map ({exc.strerror or exc})") from exc
        return path

    @classmethod
    def load(cls, path: str | Path) -> GamepadMap:
        """Read a map written by `save` (or by hand); a missing or broken file is one error naming it."""
        path = Path(path).expanduser()
        if not path.exists():
            raise OrchardNavError(f"{path}: no gamepad map there; make one with "
                                  f"`orchardnav sim fly --pilot gamepad --calibrate --map {path}`")
        try:
            return load_yaml(cls, path)
        except OrchardNavError as exc:
            raise OrchardNavError(f"{exc} (a gamepad map: yaw_axis, invert, deadzone, axis_min, "
                                  f"axis_centre, axis_max, takeover_button, pause_button, "
                                  f"restart_button)") from None


MIN_TRAVEL = 0.5
"""Least change of the yaw axis between the two ends for a calibration to count (SDL units)."""


def calibrated_map(
    centre: Sequence[float],
    left: Sequence[float],
    right: Sequence[float],
    takeover_button: int,
    pause_button: int | None = None,
    restart_button: int | None = None,
    deadzone: float = GamepadMap.deadzone,
) -> GamepadMap:
    """The map from three readings of every axis: the stick let go, held fully left, fully right.

    The yaw axis is the one that moved most between left and right; its two ends are the map's
    min and max, and ``invert`` is set so that full left gives +1.

    Args:
        centre, left, right: (n_axes,) raw axis values, SDL units in [-1, 1].
        takeover_button, pause_button, restart_button: button indices (None: none).
        deadzone: the map's dead band.
    """
    n = len(centre)
    if n == 0 or len(left) != n or len(right) != n:
        raise OrchardNavError(f"calibration needs the same axes in every reading, got "
                              f"{len(centre)}, {len(left)}, {len(right)}")
    travel = [abs(float(a) - float(b)) for a, b in zip(left, right, strict=True)]
    axis = max(range(n), key=travel.__getitem__)
    if travel[axis] < MIN_TRAVEL:
        raise OrchardNavError(f"calibration: no axis moved between full left and full right (most: "
                              f"axis {axis} by {travel[axis]:.2f}, expected ≥ {MIN_TRAVEL}); "
                              f"hold the yaw stick at each end while pressing the button")
    lo, hi = sorted((float(left[axis]), float(right[axis])))
    mid = float(centre[axis])
    if not lo < mid < hi:
        raise OrchardNavError(f"calibration: axis {axis} let go ({mid:+.2f}) is not between its ends "
                              f"({lo:+.2f}, {hi:+.2f}); let the stick centre itself at the first step")
    try:
        return GamepadMap(yaw_axis=axis, invert=float(left[axis]) < float(right[axis]), deadzone=deadzone,
                          axis_min=lo, axis_centre=mid, axis_max=hi, takeover_button=takeover_button,
                          pause_button=pause_button, restart_button=restart_button)
    except ValueError as exc:
        raise OrchardNavError(f"calibration: {exc}") from exc


class GamepadCalibration:
    """The calibration walk, one button press at a time (the device side shows `prompt`).

    Steps: let the stick go and press the button to take over with (it becomes the take-over
    button); hold the yaw stick fully left and press it; fully right and press it; press the
    pause button, then the restart button (the take-over button there: none).
    """

    PROMPTS: tuple[str, ...] = (
        "let the yaw stick go (centred) and press the button you want for TAKE-OVER",
        "hold the yaw stick fully LEFT and press the take-over button",
        "hold the yaw stick fully RIGHT and press the take-over button",
        "press the button you want for PAUSE (the take-over button: none)",
        "press the button you want for RESTART (the take-over button: none)",
    )

    def __init__(self, deadzone: float = GamepadMap.deadzone) -> None:
        self.deadzone = deadzone
        self._axes: list[tuple[float, ...]] = []
        self._buttons: list[int] = []

    @property
    def step(self) -> int:
        """Index of the step now (``len(PROMPTS)`` when done)."""
        return len(self._buttons)

    @property
    def done(self) -> bool:
        return self.step >= len(self.PROMPTS)

    @property
    def prompt(self) -> str:
        """What the person should do now ("" when done)."""
        return "" if self.done else self.PROMPTS[self.step]

    def press(self, button: int, axes: Sequence[float]) -> None:
        """A button was pressed with the axes at ``axes`` (raw, SDL units)."""
        if self.done:
            raise OrchardNavError("calibration is already complete")
        if 1 <= self.step <= 2 and button != self._buttons[0]:
            return  # the ends are read only with the take-over button
        if self.step == 4 and button != self._buttons[0] and button == self._buttons[3]:
            return  # pause and restart on one button: wait for another
        self._axes.append(tuple(float(a) for a in axes))
        self._buttons.append(int(button))

    def result(self) -> GamepadMap:
        """The map of a complete walk."""
        if not self.done:
            raise OrchardNavError(f"calibration is not complete: {self.prompt}")
        take = self._buttons[0]
        pause, restart = (None if b == take else b for b in self._buttons[3:5])
        return calibrated_map(self._axes[0], self._axes[1], self._axes[2], take, pause, restart,
                              self.deadzone)
