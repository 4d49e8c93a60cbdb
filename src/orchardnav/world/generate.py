"""Procedural orchards: an `OrchardSpec` from a preset, season, time of day, weather and seed.

World ENU, metres (`world.spec`). A row holds the whole tree spacings that fit in the length
asked for (the preset's: the paper's rows, Sec. 3.4 and 4.1; see `ROW_FIT`). Once drawn, the
trees are made to keep every lane open (`world.clearance` states the rule): at every flight
height (1.6–2.0 m) the free gap across each lane, hull included and measured as the simulator
measures it (`world.lanes`), is at least ``min_gap`` (`LANE_CLEARANCE`, 1.6 m, by default), and
without the protruding branches a drone on the lane's centre line has the pilot's 0.5 m side
take-over margin to each side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orchardnav.errors import OrchardNavError
from orchardnav.world.clearance import open_lanes
from orchardnav.world.lanes import LANE_CLEARANCE
from orchardnav.world.presets import PRESETS, SPECIES
from orchardnav.world.spec import (
    SEASONS,
    TIMES_OF_DAY,
    WEATHERS,
    Branch,
    Canopy,
    Ground,
    Lighting,
    OrchardSpec,
    Tree,
)

# Canopy size by season: dense foliage in late spring, bare trees in winter (paper, Sec. 4.1).
ROW_FIT = 0.02
"""A row holds every whole tree spacing that fits in its length, one short by less than this
fraction of a spacing counted in: the paper's rows are whole 20 ft and 15 ft spacings (500 ft is
25 of 20 ft), which the presets round to the centimetre (152.4 m is 24.98 of 6.10 m)."""

_SEASON_CANOPY_SCALE = {"spring": 1.1, "summer": 1.0, "autumn": 0.95, "winter": 0.0}
# Sun elevation (deg) and azimuth of the light's travel (deg from +x, counter-clockwise).
_SUN = {"morning": (22.0, 170.0), "noon": (65.0, 95.0), "afternoon": (28.0, 15.0)}
_SUN_RGB = {"morning": (1.0, 0.84, 0.68), "noon": (1.0, 0.98, 0.93), "afternoon": (1.0, 0.88, 0.72)}


@dataclass(frozen=True)
class OrchardOptions:
    """What to build; ``None`` rates take the preset's.

    Attributes:
        preset: ``mixed``, ``walnut`` or ``almond``.
        season: one of ``SEASONS``; ``None`` takes the preset's default.
        time_of_day: one of ``TIMES_OF_DAY``.
        weather: ``sunny``, ``cloudy`` or ``windy`` (lit as sunny; the gusts are the simulator's).
        seed: seeds every random choice of the layout.
        missing_rate: probability that a tree is missing, in [0, 1).
        protrude_rate: expected protruding branches per tree, ≥ 0.
        n_tree_rows: tree rows in the block (≥ 3); ``None`` takes the preset's.
        row_length: m, planted as the whole tree spacings that fit (`ROW_FIT`; at least one);
            ``None`` takes the preset's (the paper's rows).
    """

    preset: str = "mixed"
    season: str | None = None
    time_of_day: str = "noon"
    weather: str = "sunny"
    seed: int = 0
    missing_rate: float | None = None
    protrude_rate: float | None = None
    n_tree_rows: int | None = None
    row_length: float | None = None
    min_gap: float = LANE_CLEARANCE
    """Narrowest free gap left in every lane at flight heights, m, hull included, as the simulator
    measures it (`world.clearance` states the rule): canopies are narrowed and protruding branches
    cut back to keep it. The default, 1.6 m, is the hull's 0.6 m and the pilot's 0.5 m side
    take-over margin on each side; at most half the row spacing."""

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise OrchardNavError(f"preset {self.preset!r} unknown; expected one of {sorted(PRESETS)}")
        if self.season is not None and self.season not in SEASONS:
            raise OrchardNavError(f"season {self.season!r} unknown; expected one of {SEASONS}")
        if self.time_of_day not in TIMES_OF_DAY:
            raise OrchardNavError(f"time_of_day {self.time_of_day!r} unknown; expected one of {TIMES_OF_DAY}")
        if self.weather not in WEATHERS:
            raise OrchardNavError(f"weather {self.weather!r} unknown; expected one of {WEATHERS}")
        if self.missing_rate is not None and not 0.0 <= self.missing_rate < 1.0:
            raise OrchardNavError(f"missing_rate must be in [0, 1), got {self.missing_rate}")
        if self.protrude_rate is not None and self.protrude_rate < 0.0:
            raise OrchardNavError(f"protrude_rate must be ≥ 0, got {self.protrude_rate}")
        if self.n_tree_rows is not None and self.n_tree_rows < 3:
            raise OrchardNavError(f"n_tree_rows must be ≥ 3, got {self.n_tree_rows}")
        half = PRESETS[self.preset].row_spacing / 2
        if not 0.0 <= self.min_gap <= half:
            raise OrchardNavError(
                f"min_gap must be in [0, {half:g}] m (half the {self.preset} rows' spacing), "
                f"got {self.min_gap}"
            )
        if self.row_length is not None and self.row_length <= 5.0:
            raise OrchardNavError(f"row_length must be > 5 m, got {self.row_length}")


def _jitter_rgb(rng: np.random.Generator, rgb: tuple[float, ...], amount: float) -> np.ndarray:
    return np.clip(np.asarray(rgb) * (1.0 + rng.normal(0.0, amount, 3)), 0.0, 1.0)


def _rgba(rgb: np.ndarray | tuple[float, ...]) -> tuple[float, float, float, float]:
    r, g, b = (float(v) for v in rgb)
    return (round(r, 4), round(g, 4), round(b, 4), 1.0)


def _r(v: float) -> float:
    return round(float(v), 4)


def _lighting(time_of_day: str, weather: str) -> Lighting:
    elevation, azimuth = (math.radians(a) for a in _SUN[time_of_day])
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        -math.sin(elevation),
    )
    direction = tuple(_r(v) for v in direction)
    if weather == "cloudy":
        return Lighting(
            direction, (0.42, 0.42, 0.44), (0.5, 0.5, 0.52), (0.62, 0.64, 0.67), (0.78, 0.79, 0.8), True
        )
    sun = tuple(0.8 * c for c in _SUN_RGB[time_of_day])
    ambient = (0.32, 0.32, 0.34) if time_of_day == "noon" else (0.28, 0.27, 0.27)
    return Lighting(direction, sun, ambient, (0.32, 0.52, 0.85), (0.72, 0.8, 0.9), False)


def _ground(season: str) -> Ground:
    soil = {
        "spring": (0.52, 0.44, 0.34),
        "summer": (0.62, 0.54, 0.42),
        "autumn": (0.55, 0.46, 0.36),
        "winter": (0.42, 0.36, 0.3),
    }[season]
    grass = {
        "spring": (0.3, 0.52, 0.2),
        "summer": (0.5, 0.52, 0.28),
        "autumn": (0.45, 0.45, 0.26),
        "winter": (0.36, 0.42, 0.28),
    }[season]
    return Ground(soil, grass, 1.6)


def _foliage_rgb(rng: np.random.Generator, species: str, season: str) -> np.ndarray:
    look = SPECIES[species]
    leaf = np.asarray(look.leaf_rgb)
    if season == "spring":
        leaf = np.clip(leaf * 1.12 + np.array([0.0, 0.04, 0.0]), 0, 1)
    elif season == "autumn":
        mix = rng.uniform(0.45, 0.95)
        leaf = (1 - mix) * leaf + mix * np.asarray(look.autumn_rgb)
    return _jitter_rgb(rng, tuple(leaf), 0.08)


def _tree(
    rng: np.random.Generator,
    row: int,
    index: int,
    x: float,
    y: float,
    species: str,
    scale: float,
    season: str,
    protrude_rate: float,
    protrude_reach: tuple[float, float],
) -> Tree:
    look = SPECIES[species]
    size = scale * float(np.exp(rng.normal(0.0, 0.12)))
    trunk_h = look.trunk_height * size * rng.uniform(0.9, 1.1)
    lean = rng.normal(0.0, 0.05 * trunk_h, 2)
    top = (x + lean[0], y + lean[1], trunk_h)
    bark = _rgba(_jitter_rgb(rng, look.bark_rgb, 0.1))
    canopy_scale = _SEASON_CANOPY_SCALE[season]
    canopies: list[Canopy] = []
    branches: list[Branch] = []
    r = look.canopy_radius * size
    h = look.canopy_height * size
    if canopy_scale > 0:
        leaf = _foliage_rgb(rng, species, season)
        rc, hc = r * canopy_scale, h * canopy_scale
        center = (top[0], top[1], trunk_h + 0.85 * hc)
        radii = (rc * rng.uniform(0.9, 1.1), rc * rng.uniform(0.9, 1.1), hc)
        canopies.append(Canopy(tuple(_r(v) for v in center), tuple(_r(v) for v in radii), _rgba(leaf)))
        for _ in range(look.lobes):
            ang = rng.uniform(0, 2 * math.pi)
            off = rng.uniform(0.35, 0.6) * rc
            lobe_r = rng.uniform(0.5, 0.7) * rc
            c = (
                center[0] + off * math.cos(ang),
                center[1] + off * math.sin(ang),
                center[2] + rng.uniform(-0.2, 0.35) * hc,
            )
            lobe_rgb = _jitter_rgb(rng, tuple(leaf), 0.06)
            canopies.append(
                Canopy(tuple(_r(v) for v in c), (_r(lobe_r), _r(lobe_r), _r(lobe_r * 0.85)), _rgba(lobe_rgb))
            )
    else:
        # Bare winter tree: a few scaffold branches up and out from the trunk top.
        for k in range(int(rng.integers(3, 6))):
            ang = rng.uniform(0, 2 * math.pi) + k
            reach = r * rng.uniform(0.6, 1.0)
            end = (
                top[0] + reach * math.cos(ang),
                top[1] + reach * math.sin(ang),
                trunk_h + h * rng.uniform(0.9, 1.6),
            )
            branches.append(
                Branch(
                    tuple(_r(v) for v in top), tuple(_r(v) for v in end), _r(look.trunk_radius * size * 0.5)
                )
            )
    # Branches protruding into a neighbouring lane, at heights the drone flies (1.3–2.3 m).
    for _ in range(int(rng.poisson(protrude_rate))):
        side = 1.0 if rng.random() < 0.5 else -1.0
        z_end = rng.uniform(1.4, 2.3)
        start = (top[0], top[1], min(trunk_h, z_end) * rng.uniform(0.85, 1.0))
        reach = (r * max(canopy_scale, 0.6)) + rng.uniform(*protrude_reach)
        end = (top[0] + rng.normal(0.0, 0.5), top[1] + side * reach, z_end)
        branches.append(
            Branch(tuple(_r(v) for v in start), tuple(_r(v) for v in end), _r(rng.uniform(0.03, 0.05)), True)
        )
        if canopy_scale > 0:
            tuft = rng.uniform(0.22, 0.32)
            canopies.append(
                Canopy(
                    tuple(_r(v) for v in end),
                    (_r(tuft), _r(tuft), _r(tuft * 0.8)),
                    _rgba(_foliage_rgb(rng, species, season)),
                )
            )
    return Tree(
        row,
        index,
        species,
        (_r(x), _r(y)),
        tuple(_r(v) for v in top),
        _r(look.trunk_radius * size),
        bark,
        tuple(canopies),
        tuple(branches),
    )


def make_orchard(options: OrchardOptions | None = None, **kwargs: object) -> OrchardSpec:
    """Build an orchard from ``options`` (or the same fields as keyword arguments).

    The same options give the same spec, tree for tree.
    """
    opts = options if options is not None else OrchardOptions(**kwargs)  # type: ignore[arg-type]
    preset = PRESETS[opts.preset]
    season = opts.season or preset.default_season
    missing = preset.missing_rate if opts.missing_rate is None else opts.missing_rate
    protrude = preset.protrude_rate if opts.protrude_rate is None else opts.protrude_rate
    n_rows = opts.n_tree_rows or preset.n_tree_rows
    length = opts.row_length or preset.row_length
    rng = np.random.default_rng(opts.seed)
    n_trees = max(1, math.floor(length / preset.tree_spacing + ROW_FIT)) + 1
    trees: list[Tree] = []
    for row in range(n_rows):
        for i in range(n_trees):
            if rng.random() < missing:
                continue
            x = i * preset.tree_spacing + rng.normal(0.0, 0.1)
            y = row * preset.row_spacing + rng.normal(0.0, 0.08)
            species = preset.species[int(rng.integers(len(preset.species)))]
            trees.append(
                _tree(rng, row, i, x, y, species, preset.size_scale, season, protrude, preset.protrude_reach)
            )
    trees = open_lanes(trees, preset.row_spacing, n_rows, opts.min_gap)
    return OrchardSpec(
        preset=opts.preset,
        season=season,
        time_of_day=opts.time_of_day,
        weather=opts.weather,
        seed=opts.seed,
        row_spacing=preset.row_spacing,
        tree_spacing=preset.tree_spacing,
        row_length=(n_trees - 1) * preset.tree_spacing,
        n_tree_rows=n_rows,
        lighting=_lighting(opts.time_of_day, opts.weather),
        ground=_ground(season),
        trees=tuple(trees),
    )
