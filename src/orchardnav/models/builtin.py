"""Built-in reference controllers, flown wherever a controller run is (``--controller
builtin:NAME``): controllers that fly badly on purpose, to test the simulated pilot and the
orchards as an instrument (with the pilot watching no flight may end in a tree) and to give every
number a floor.

* ``builtin:straight`` — command 0: never steers (the fly-straight reference).
* ``builtin:weave[:AMPLITUDE[:PERIOD_S]]`` — a sinusoidal yaw command, ``AMPLITUDE`` (command
  units, default 0.8 = 36 °/s) with period ``PERIOD_S`` (default 6 s), its phase counted in
  control ticks from the flight's start (30 Hz): the heading swings ±34°, the drone ±0.3 m
  across the lane at 0.6 m/s.
* ``builtin:random[:SEED]`` — a seeded random walk: an Ornstein–Uhlenbeck command of standard
  deviation 0.5 and correlation time 1 s, clipped to [-1, 1]. Each flight's walk is seeded by
  ``SEED`` and the flight's first frame, so the same flight gets the same walk in any process
  and order, and two flights get different ones.

None has a memory across flights; ``reset`` starts each anew. None looks at the camera but the
random walk's seed.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping

import numpy as np

from orchardnav.controller import ConstantController
from orchardnav.errors import OrchardNavError
from orchardnav.keys import BUILTIN_PREFIX, OBS_IMAGE

PREFIX = BUILTIN_PREFIX
"""What names a built-in controller where a run folder is expected."""
NAMES = ("straight", "weave", "random")
TICK_S = 1.0 / 30.0
"""The control tick the built-ins count their time in, s (`orchardnav.sim.config.SimConfig`)."""


def is_builtin(controller: object) -> bool:
    """Whether ``controller`` (a string or path) names a built-in controller."""
    return str(controller).startswith(PREFIX)


class Weave:
    """``amplitude · sin(2π t / period_s)``, t from the flight's first tick."""

    def __init__(self, amplitude: float = 0.8, period_s: float = 6.0) -> None:
        if not (0.0 < amplitude <= 1.0 and period_s > 0.0):
            raise OrchardNavError(f"builtin:weave needs an amplitude in (0, 1] and a period > 0 s, got "
                                  f"{amplitude}, {period_s}")
        self.amplitude, self.period_s = float(amplitude), float(period_s)
        self.ticks = 0

    def reset(self) -> None:
        """Phase 0 again."""
        self.ticks = 0

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """This tick's command."""
        t = self.ticks * TICK_S
        self.ticks += 1
        return self.amplitude * math.sin(2.0 * math.pi * t / self.period_s)


class RandomWalk:
    """An Ornstein–Uhlenbeck command (module docstring), seeded per flight."""

    def __init__(self, seed: int = 0, std: float = 0.5, tau_s: float = 1.0) -> None:
        self.seed, self.std, self.tau_s = int(seed), float(std), float(tau_s)
        self._rng: np.random.Generator | None = None
        self.command = 0.0

    def reset(self) -> None:
        """A new walk, seeded at the flight's first frame."""
        self._rng = None
        self.command = 0.0

    def select_action(self, obs: Mapping[str, np.ndarray]) -> float:
        """This tick's command."""
        if self._rng is None:
            frame = np.ascontiguousarray(obs[OBS_IMAGE])
            self._rng = np.random.default_rng([self.seed, zlib.crc32(frame.tobytes())])
        a = math.exp(-TICK_S / self.tau_s)
        kick = self.std * math.sqrt(1.0 - a * a) * float(self._rng.standard_normal())
        self.command = a * self.command + kick
        return max(-1.0, min(1.0, self.command))


def builtin_controller(name: str) -> ConstantController | Weave | RandomWalk:
    """The controller ``builtin:NAME[:ARG…]`` names (module docstring); a clear error otherwise."""
    kind, *args = str(name).removeprefix(PREFIX).split(":")
    try:
        values = [float(a) for a in args]
    except ValueError:
        raise OrchardNavError(f"{name!r}: its arguments must be numbers, got {args}") from None
    if kind == "straight" and not values:
        return ConstantController(0.0)
    if kind == "weave" and len(values) <= 2:
        return Weave(*values)
    if kind == "random" and len(values) <= 1 and all(v == int(v) for v in values):
        return RandomWalk(*(int(v) for v in values))
    raise OrchardNavError(f"{name!r} is not a built-in controller: expected builtin:straight, "
                          "builtin:weave[:AMPLITUDE[:PERIOD_S]] or builtin:random[:SEED]")
