"""Orchard presets with the paper's geometry, and the look of each tree species.

Row and tree spacings and row lengths are the paper's (Sec. 3.4 and 4.1): the mixed-species
training orchard, and the unseen walnut and almond orchards.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SpeciesLook:
    """Shape and colour of one species, before per-tree jitter.

    Attributes:
        trunk_height: trunk from the ground to the canopy's base, m.
        trunk_radius: m.
        canopy_radius: horizontal semi-axis of the main canopy lobe, m.
        canopy_height: vertical semi-axis of the main canopy lobe, m.
        lobes: extra canopy lobes around the main one.
        leaf_rgb: summer foliage colour.  autumn_rgb: autumn foliage colour.
        bark_rgb: trunk colour.
    """

    trunk_height: float
    trunk_radius: float
    canopy_radius: float
    canopy_height: float
    lobes: int
    leaf_rgb: tuple[float, float, float]
    autumn_rgb: tuple[float, float, float]
    bark_rgb: tuple[float, float, float]


SPECIES: dict[str, SpeciesLook] = {
    # Young (three-year-old) trees of the mixed orchard: distinct shapes and colours.
    "almond": SpeciesLook(0.9, 0.07, 1.05, 0.85, 2, (0.36, 0.55, 0.22), (0.78, 0.62, 0.2), (0.36, 0.27, 0.2)),
    "walnut": SpeciesLook(
        1.1, 0.09, 1.25, 0.95, 3, (0.18, 0.42, 0.16), (0.66, 0.52, 0.14), (0.45, 0.42, 0.38)
    ),
    "plum": SpeciesLook(0.8, 0.06, 0.95, 0.8, 2, (0.42, 0.2, 0.24), (0.7, 0.3, 0.15), (0.3, 0.2, 0.18)),
    "pistachio": SpeciesLook(
        0.9, 0.06, 0.75, 1.05, 1, (0.47, 0.55, 0.38), (0.85, 0.45, 0.18), (0.5, 0.44, 0.36)
    ),
    "peach": SpeciesLook(0.7, 0.07, 1.15, 0.7, 3, (0.45, 0.65, 0.25), (0.9, 0.7, 0.25), (0.4, 0.25, 0.2)),
}


@dataclass(frozen=True)
class Preset:
    """One orchard layout.

    Attributes:
        row_spacing: m.  tree_spacing: m.  row_length: m.  n_tree_rows: rows in the block.
        species: species planted (cycled at random per tree).
        size_scale: canopy and trunk scale over the species' young-tree look.
        missing_rate: probability that a tree is missing.
        protrude_rate: expected protruding branches per tree (into either neighbouring lane).
        protrude_reach: (min, max) reach of a protruding branch past the canopy edge, m.
        default_season: season used when none is given.
    """

    row_spacing: float
    tree_spacing: float
    row_length: float
    n_tree_rows: int
    species: tuple[str, ...]
    size_scale: float
    missing_rate: float
    protrude_rate: float
    protrude_reach: tuple[float, float]
    default_season: str


PRESETS: dict[str, Preset] = {
    # 20 ft rows, 15 ft trees, 240 ft rows; five species (paper, Sec. 3.4).
    "mixed": Preset(
        6.10,
        4.57,
        73.15,
        9,
        ("almond", "walnut", "plum", "pistachio", "peach"),
        1.0,
        0.04,
        0.12,
        (0.3, 0.9),
        "summer",
    ),
    # 20 ft rows, 20 ft trees, 500 ft rows; big canopies (paper, Sec. 4.1).
    "walnut": Preset(6.10, 6.10, 152.4, 9, ("walnut",), 1.45, 0.03, 0.15, (0.3, 1.0), "spring"),
    # 15 ft rows, 20 ft trees, 480 ft rows; dense foliage, protruding branches (paper, Sec. 4.1).
    "almond": Preset(4.57, 6.10, 146.3, 9, ("almond",), 1.1, 0.03, 0.35, (0.3, 0.8), "spring"),
}
