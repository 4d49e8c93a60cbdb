"""Keyboard and joystick readers: pygame's events and joysticks → `pilot.human.PilotInput`.

Keys: the Left/Right arrows or A/D steer (a held key ramps, `pilot.human.KeyRamp`), SPACE takes
over and hands back (a toggle), P pauses, R restarts the row, Esc (or closing the window) ends. A
joystick's yaw axis and buttons go through a `pilot.human.GamepadMap`; the keys other than
steering work beside it. Of pygame only ``pygame.display`` (events need it, `window`), its font
module and ``pygame.joystick`` are initialised, never audio.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from orchardnav.errors import OrchardNavError
from orchardnav.pilot.human import GamepadCalibration, GamepadMap, KeyRamp, PilotInput


def require_pygame() -> Any:
    """The ``pygame`` module (pygame-ce), imported now; missing, an error saying how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout
    try:
        import pygame
    except ImportError:
        raise OrchardNavError("the simulator's window needs pygame-ce: "
                              "pip install 'orchardnav[teleop]'") from None
    return pygame


def default_map_path() -> Path:
    """Where the gamepad map lives by default: ``$XDG_CONFIG_HOME/orchardnav/gamepad.yaml``
    (``~/.config/orchardnav/gamepad.yaml`` without it)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "orchardnav" / "gamepad.yaml"


class InputReader(Protocol):
    """What `session.fly_row` reads every frame."""

    takeover_label: str
    """The take-over binding as the window shows it (``SPACE``, ``SPACE / button 0``)."""
    steering: str
    """How to steer, for the window's help line."""

    def poll(self) -> PilotInput:
        """What the person did since the last call (reads the pending window events)."""
        ...


class KeyboardReader:
    """The keyboard as the pilot's sticks.

    Held keys are tracked from KEYDOWN/KEYUP events (not the key-state array), so events posted
    by a script steer as real ones do; losing the window's focus releases them.

    Args:
        ctrl_dt: control period, s (the ramp's step).
        steer: False: the arrows and A/D do nothing (yaw 0; another device or pilot steers).
        rate_per_s: ramp rate of a held key, per s.
    """

    takeover_label = "SPACE"
    steering = "Left/Right or A/D: steer"

    def __init__(self, ctrl_dt: float, steer: bool = True, rate_per_s: float = 2.5) -> None:
        self.pg = require_pygame()
        self.ramp = KeyRamp(ctrl_dt, rate_per_s)
        self.steer = steer
        pg = self.pg
        self._left = {pg.K_LEFT, pg.K_a}
        self._right = {pg.K_RIGHT, pg.K_d}
        self._keys = {pg.K_SPACE: "takeover", pg.K_p: "pause", pg.K_r: "restart", pg.K_ESCAPE: "quit"}
        self._held: set[int] = set()

    def poll(self) -> PilotInput:
        presses = dict.fromkeys(("takeover", "pause", "restart", "quit"), False)
        for event in self.pg.event.get():
            self._event(event, presses)
        return PilotInput(self._yaw(), **presses)

    def _event(self, e: Any, presses: dict[str, bool]) -> None:
        pg = self.pg
        if e.type == pg.QUIT:
            presses["quit"] = True
        elif e.type == pg.KEYDOWN:
            self._held.add(e.key)
            what = self._keys.get(e.key)
            if what:
                presses[what] = True
        elif e.type == pg.KEYUP:
            self._held.discard(e.key)
        elif e.type == getattr(pg, "WINDOWFOCUSLOST", None):
            self._held.clear()

    def _yaw(self) -> float:
        if not self.steer:
            return 0.0
        left, right = bool(self._held & self._left), bool(self._held & self._right)
        return self.ramp.update(int(left) - int(right))

    def close(self) -> None:
        """Nothing to release."""


def open_joystick(index: int = 0) -> Any:
    """SDL joystick ``index`` (a ``pygame.joystick.JoystickType``); none there, an error saying so."""
    pg = require_pygame()
    pg.joystick.init()
    count = pg.joystick.get_count()
    if count == 0:
        raise OrchardNavError("--pilot gamepad: SDL sees no joystick; plug in a gamepad (or an RC "
                              "transmitter in USB-joystick mode), or fly with --pilot keyboard")
    if not 0 <= index < count:
        raise OrchardNavError(f"joystick {index}: SDL sees {count} (0–{count - 1})")
    return pg.joystick.Joystick(index)


class GamepadReader(KeyboardReader):
    """A joystick as the pilot's sticks, through a `GamepadMap`; the keys still pause, restart, end
    and take over. A joystick pulled out mid-flight pauses the flight and steers 0.

    Args:
        joystick: an open pygame joystick (`open_joystick`).
        gamepad_map: its axis and buttons.
        ctrl_dt: control period, s.
    """

    steering = "stick: steer"

    def __init__(self, joystick: Any, gamepad_map: GamepadMap, ctrl_dt: float) -> None:
        super().__init__(ctrl_dt, steer=False)
        self.joystick = joystick
        self.map = gamepad_map
        self.connected = True
        self._id = joystick.get_instance_id()
        name, n_axes, n_buttons = joystick.get_name(), joystick.get_numaxes(), joystick.get_numbuttons()
        if gamepad_map.yaw_axis >= n_axes:
            raise OrchardNavError(f"gamepad map: yaw_axis {gamepad_map.yaw_axis}, but {name!r} has {n_axes} "
                                  f"axes; run `orchardnav sim fly --pilot gamepad --calibrate`")
        for what in ("takeover_button", "pause_button", "restart_button"):
            b = getattr(gamepad_map, what)
            if b is not None and b >= n_buttons:
                raise OrchardNavError(f"gamepad map: {what} {b}, but {name!r} has {n_buttons} buttons; "
                                      f"run `orchardnav sim fly --pilot gamepad --calibrate`")
        pairs = ((gamepad_map.takeover_button, "takeover"), (gamepad_map.pause_button, "pause"),
                 (gamepad_map.restart_button, "restart"))
        self._buttons = {b: what for b, what in pairs if b is not None}
        self.takeover_label = f"SPACE / button {gamepad_map.takeover_button}"

    def _event(self, e: Any, presses: dict[str, bool]) -> None:
        pg = self.pg
        if e.type == pg.JOYBUTTONDOWN and e.instance_id == self._id:
            what = self._buttons.get(e.button)
            if what:
                presses[what] = True
        elif e.type == pg.JOYDEVICEREMOVED and e.instance_id == self._id:
            if self.connected:
                presses["pause"] = True
            self.connected = False
        else:
            super()._event(e, presses)

    def _yaw(self) -> float:
        if not self.connected:
            return 0.0
        return self.map.apply(self.joystick.get_axis(self.map.yaw_axis))


def read_axes(joystick: Any) -> list[float]:
    """Every axis of ``joystick`` now, raw SDL values in [-1, 1]."""
    return [float(joystick.get_axis(i)) for i in range(joystick.get_numaxes())]


class CalibrationScreen(Protocol):
    """Where the calibration walk is shown (`window.Window`)."""

    def draw_calibration(self, prompt: str, step: int, steps: int, axes: list[float]) -> None: ...


def calibrate(
    joystick: Any,
    screen: CalibrationScreen,
    say: Callable[[str], None] = print,
    deadzone: float = GamepadMap.deadzone,
    frame_dt: float = 1.0 / 30.0,
    on_frame: Callable[[int], None] | None = None,
) -> GamepadMap:
    """Walk the person through `GamepadCalibration`'s steps, in the window and on ``say``.

    Args:
        joystick: an open pygame joystick.
        screen: draws each step with the live axes.
        say: prints each step's prompt.
        deadzone: the new map's dead band.
        frame_dt: how often the window is redrawn, s.
        on_frame: called with the frame's index before each frame is read (scripted tests).

    Returns:
        The calibrated map (not saved). Esc or closing the window cancels: an `OrchardNavError`.
    """
    pg = require_pygame()
    cal = GamepadCalibration(deadzone)
    steps = len(GamepadCalibration.PROMPTS)
    me = joystick.get_instance_id()
    say(f"calibrating {joystick.get_name()!r} ({joystick.get_numaxes()} axes, "
        f"{joystick.get_numbuttons()} buttons); Esc cancels")
    say(f"step 1/{steps}: {cal.prompt}")
    frame = 0
    while not cal.done:
        if on_frame is not None:
            on_frame(frame)
        frame += 1
        for e in pg.event.get():
            if e.type == pg.QUIT or (e.type == pg.KEYDOWN and e.key == pg.K_ESCAPE):
                raise OrchardNavError("gamepad calibration cancelled; no map written")
            if e.type == pg.JOYBUTTONDOWN and e.instance_id == me and not cal.done:
                before = cal.step
                cal.press(e.button, read_axes(joystick))
                if cal.step != before and not cal.done:
                    say(f"step {cal.step + 1}/{steps}: {cal.prompt}")
        screen.draw_calibration(cal.prompt, cal.step, steps, read_axes(joystick))
        if frame_dt > 0:
            time.sleep(frame_dt)
    return cal.result()
