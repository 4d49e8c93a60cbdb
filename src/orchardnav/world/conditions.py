"""`FlightConditions`: everything one flight varies, declared once.

The orchard (preset, season, light, weather, layout seed, row length, gaps), the row flown and
the flight's setpoints (forward speed, height). The env's ``reset`` options, a rollout's
`FlightSpec`, episode metadata, the evaluation and the CLI flags all read these fields from here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from orchardnav.world.generate import OrchardOptions
from orchardnav.world.lanes import HEIGHT_RANGE

__all__ = ["FIELDS", "HEIGHT_RANGE", "SPEED_RANGE", "FlightConditions"]

SPEED_RANGE = (0.0, 3.0)
"""Forward-speed setpoints accepted, m/s (exclusive of 0)."""
# HEIGHT_RANGE (1.6–2.0 m, paper Sec. 4.1) lives in `world.lanes`: the generator keeps the lanes
# open at exactly those heights.


@dataclass(frozen=True)
class FlightConditions:
    """Where and how one flight is flown."""

    preset: str = "mixed"
    """Orchard preset: mixed (the training orchard), walnut or almond."""
    row: int = 0
    """Flight row: the lane between two tree rows, 0-based (mixed: 0–5 train, 6–7 unseen)."""
    season: str | None = None
    """spring, summer, autumn or winter; None: the preset's."""
    time_of_day: str = "noon"
    """morning, noon or afternoon (sun elevation and colour)."""
    weather: str = "sunny"
    """sunny, cloudy (diffuse light) or windy (sunny light, gusts stronger; sim.DisturbanceConfig)."""
    orchard_seed: int = 0
    """Seed of the orchard's layout (trees, sizes, branches)."""
    row_length: float | None = None
    """Row length, m; None: the preset's."""
    missing_rate: float | None = None
    """Probability that a tree is missing, in [0, 1); None: the preset's."""
    protrude_rate: float | None = None
    """Expected protruding branches per tree, ≥ 0; None: the preset's."""
    speed: float = 0.6
    """Forward-speed setpoint, m/s (paper: 0.6; also flown at 0.8 and 1.0)."""
    height: float = 1.8
    """Height setpoint above the ground, m, in [1.6, 2.0]."""

    def __post_init__(self) -> None:
        self.orchard_options()  # checks the orchard's fields, naming a bad one
        if isinstance(self.row, bool) or not isinstance(self.row, int) or self.row < 0:
            raise ValueError(f"row must be an integer ≥ 0, got {self.row!r}")
        lo, hi = SPEED_RANGE
        if not lo < self.speed <= hi:
            raise ValueError(f"speed must be in ({lo}, {hi}] m/s, got {self.speed}")
        lo, hi = HEIGHT_RANGE
        if not lo <= self.height <= hi:
            raise ValueError(f"height must be in [{lo}, {hi}] m, got {self.height}")

    def orchard_options(self) -> OrchardOptions:
        """The orchard these conditions fly in (what `world.make_orchard` builds)."""
        return OrchardOptions(
            preset=self.preset, season=self.season, time_of_day=self.time_of_day,
            weather=self.weather, seed=self.orchard_seed, missing_rate=self.missing_rate,
            protrude_rate=self.protrude_rate, row_length=self.row_length,
        )

    def replace(self, **changes: Any) -> FlightConditions:
        """A copy with ``changes``; an unknown field is an error naming the known ones."""
        unknown = set(changes) - FIELDS
        if unknown:
            raise ValueError(
                f"unknown flight conditions {sorted(unknown)}; expected some of {sorted(FIELDS)}"
            )
        return dataclasses.replace(self, **changes)


FIELDS: frozenset[str] = frozenset(f.name for f in dataclasses.fields(FlightConditions))
"""The names of `FlightConditions`' fields (the env's ``reset`` options)."""
