"""`OrchardSpec`: a procedural orchard as plain data (JSON round-trip).

World frame ENU: x along the rows (a row runs from x = 0 to x = ``row_length``), y to the left,
z up, metres. Tree row ``j`` stands at y = ``j * row_spacing``; flight row (lane) ``k`` is the
lane between tree rows ``k`` and ``k + 1``, centred at y = ``(k + 0.5) * row_spacing``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from orchardnav.config import from_dict, to_dict
from orchardnav.errors import OrchardNavError

SEASONS = ("spring", "summer", "autumn", "winter")
TIMES_OF_DAY = ("morning", "noon", "afternoon")
WEATHERS = ("sunny", "cloudy", "windy")


@dataclass(frozen=True)
class Canopy:
    """One canopy lobe: an ellipsoid (collision geometry).

    Attributes:
        center: (3,) centre in world ENU, m.
        radii: (3,) semi-axes along world x, y, z, m.
        rgba: (4,) colour, each in [0, 1].
    """

    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Branch:
    """A woody branch: a capsule from ``start`` to ``end`` (collision geometry).

    Attributes:
        start: (3,) world ENU, m.  end: (3,) world ENU, m.  radius: m.
        protruding: True for a branch that reaches into the flight lane.
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float
    protruding: bool = False


@dataclass(frozen=True)
class Tree:
    """One tree: a trunk (capsule from the ground to ``top``), canopy lobes and branches.

    Attributes:
        row: tree-row index (0 … n_tree_rows − 1).
        index: tree index along the row.
        species: species name (``presets.SPECIES``).
        base: (2,) trunk foot in world ENU (x, y), m.
        top: (3,) trunk top, world ENU, m (differs from the base in x, y by the lean).
        trunk_radius: m.
        bark_rgba: (4,) trunk and branch colour.
    """

    row: int
    index: int
    species: str
    base: tuple[float, float]
    top: tuple[float, float, float]
    trunk_radius: float
    bark_rgba: tuple[float, float, float, float]
    canopies: tuple[Canopy, ...] = ()
    branches: tuple[Branch, ...] = ()


@dataclass(frozen=True)
class Lighting:
    """Sky and sun.

    Attributes:
        sun_direction: (3,) unit vector the sunlight travels along, world ENU.
        sun_rgb: (3,) diffuse colour of the sun, in [0, 1].
        ambient_rgb: (3,) ambient light, in [0, 1].
        sky_top_rgb: (3,) sky colour at the zenith.  sky_horizon_rgb: (3,) at the horizon.
        cloudy: soft, shadow-less light when True.
    """

    sun_direction: tuple[float, float, float]
    sun_rgb: tuple[float, float, float]
    ambient_rgb: tuple[float, float, float]
    sky_top_rgb: tuple[float, float, float]
    sky_horizon_rgb: tuple[float, float, float]
    cloudy: bool


@dataclass(frozen=True)
class Ground:
    """Textured ground: bare soil in the lanes, grass strips along the tree rows.

    Attributes:
        soil_rgb: (3,).  grass_rgb: (3,).  grass_strip_width: m, centred on each tree row.
    """

    soil_rgb: tuple[float, float, float]
    grass_rgb: tuple[float, float, float]
    grass_strip_width: float


@dataclass(frozen=True)
class OrchardSpec:
    """A whole orchard block, reproducible from ``(preset, season, time_of_day, weather, seed)``."""

    preset: str
    season: str
    time_of_day: str
    weather: str
    seed: int
    row_spacing: float
    """Distance between tree rows, m."""
    tree_spacing: float
    """Distance between trees in a row, m."""
    row_length: float
    """Length of a row along x, m."""
    n_tree_rows: int
    """Tree rows in the block; there are ``n_tree_rows - 1`` flight lanes."""
    lighting: Lighting
    ground: Ground
    trees: tuple[Tree, ...] = field(default_factory=tuple)

    @property
    def n_lanes(self) -> int:
        """Flight rows (lanes between neighbouring tree rows)."""
        return self.n_tree_rows - 1

    def lane_center_y(self, lane: int) -> float:
        """World y of the centre line of flight row ``lane``, m."""
        if not 0 <= lane < self.n_lanes:
            raise OrchardNavError(f"row {lane} does not exist; this orchard has rows 0…{self.n_lanes - 1}")
        return (lane + 0.5) * self.row_spacing

    def to_json(self) -> str:
        """The spec as a JSON string."""
        return json.dumps(to_dict(self))

    @classmethod
    def from_json(cls, text: str) -> OrchardSpec:
        """Parse a spec written by ``to_json``."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise OrchardNavError(f"orchard spec: not valid JSON ({exc})") from exc
        return from_dict(cls, data)

    def save(self, path: str | Path) -> None:
        """Write the spec to ``path`` as JSON."""
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> OrchardSpec:
        """Read a spec from a JSON file."""
        path = Path(path)
        if not path.is_file():
            what = "is a directory, not" if path.is_dir() else "not found: expected"
            raise OrchardNavError(f"{path}: {what} an orchard spec (JSON from `world make`)")
        try:
            return cls.from_json(path.read_text())
        except UnicodeDecodeError:
            raise OrchardNavError(f"{path}: not an orchard spec (not text)") from None
        except OrchardNavError as exc:
            raise OrchardNavError(f"{path}: {exc}") from exc
