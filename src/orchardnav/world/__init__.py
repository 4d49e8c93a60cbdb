"""Procedural orchards: layouts, species, seasons and light → an `OrchardSpec` (plain data)."""

from orchardnav.world.conditions import FlightConditions
from orchardnav.world.generate import OrchardOptions, make_orchard
from orchardnav.world.lanes import LANE_CLEARANCE, lane_gaps
from orchardnav.world.presets import PRESETS, SPECIES
from orchardnav.world.spec import SEASONS, TIMES_OF_DAY, WEATHERS, OrchardSpec
from orchardnav.world.topdown import Track, draw_map, save_map

__all__ = [
    "LANE_CLEARANCE",
    "PRESETS",
    "SEASONS",
    "SPECIES",
    "TIMES_OF_DAY",
    "WEATHERS",
    "FlightConditions",
    "OrchardOptions",
    "OrchardSpec",
    "Track",
    "draw_map",
    "lane_gaps",
    "make_orchard",
    "save_map",
]
