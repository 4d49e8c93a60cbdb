"""The flight dataset's on-disk schema: layout, version, columns, episode metadata.

A dataset is one directory (see ``docs/dataset-format.md``)::

    dataset.json               format name and version
    episodes/000007.json       one episode's metadata, status, image codec, tick count
    ticks/000007.parquet       one episode's per-tick table (columnar; pandas/pyarrow)
    frames/000007.bin          one episode's camera frames, encoded, concatenated
    journal/000007.bin         fixed-size tick records of an episode still being written
    cache/                     resized frames for training (derived; safe to delete)

The journal's record format is in ``data.journal``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchardnav.config import from_dict as config_from_dict
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT, STATE_NAMES
from orchardnav.world.conditions import FlightConditions

FORMAT_NAME = "orchardnav-flight-dataset"
FORMAT_VERSION = 2
"""On-disk version. Bump when a reader of the previous version would misread the new one.
Version 2: an episode's flight conditions are one ``meta.conditions`` mapping
(`world.FlightConditions`); version 1 held some of them as top-level keys, read as version 2."""

DATASET_FILE = "dataset.json"
EPISODES_DIR = "episodes"
TICKS_DIR = "ticks"
FRAMES_DIR = "frames"
JOURNAL_DIR = "journal"
CACHE_DIR = "cache"
LOCK_FILE = ".lock"

STATUS_RECORDING = "recording"
"""Episode status while a recorder writes it (or after the recorder died mid-flight)."""
STATUS_COMPLETE = "complete"
"""Episode status after ``end_episode``."""
STATUS_INCOMPLETE = "incomplete"
"""Episode status after recovery: the recorder stopped before ``end_episode``."""

CONTROLLERS: tuple[str, ...] = (AGENT, PILOT)
"""``controlled_by`` values; the journal stores the index into this tuple
(``journal.controller_code``)."""

CODECS: tuple[str, ...] = ("jpeg", "png", "raw")
"""Frame codecs: ``jpeg`` (lossy, ~2 ms a 640×480 frame, ~10× smaller), ``png`` (lossless,
slow to write), ``raw`` (uncompressed uint8 H×W×3, memory-mappable)."""

STATE_COLUMNS: tuple[str, ...] = STATE_NAMES

RESERVED_COLUMNS: frozenset[str] = frozenset(
    {"episode", "index", "timestamp", "command", "controlled_by", "pilot_command", "iteration",
     "frame_offset", "frame_nbytes", "frame_height", "frame_width", "state", *STATE_NAMES}
)


def episode_name(episode_id: int) -> str:
    """File stem of an episode: zero-padded id (``7`` → ``000007``)."""
    return f"{episode_id:06d}"


@dataclass(frozen=True)
class EpisodeMeta:
    """How an episode was flown; written once when it begins."""

    source: str = "sim"
    """Where the flight comes from: ``sim``, ``neptune`` (the authors' folders), ``rosbag``."""
    conditions: FlightConditions | None = None
    """Where and how a simulated flight was flown (orchard, row, season, light, weather, speed,
    height); None for real flights."""
    controller: str | None = None
    """Who flew when the pilot did not: ``expert``, ``vae``, ``ross2013``, ``dronet``, …"""
    checkpoint: str | None = None
    """Checkpoint of the learned controller, if any."""
    seed: int | None = None
    """Seed of the flight (world, disturbances, pilot)."""
    iteration: int = 0
    """Imitation iteration the episode was collected in (0 = initial demonstrations)."""
    tags: tuple[str, ...] = ()
    """Free labels to filter by (``demo``, ``eval``, …)."""
    config: dict[str, Any] = field(default_factory=dict)
    """The configuration that produced the flight (plain JSON-safe data)."""

    def __post_init__(self) -> None:
        if not isinstance(self.source, str) or not self.source:
            raise ValueError(f"source must be a non-empty string, got {self.source!r}")
        if self.conditions is not None and not isinstance(self.conditions, FlightConditions):
            raise ValueError(f"conditions must be FlightConditions or None, got {self.conditions!r}")
        if not isinstance(self.iteration, int) or self.iteration < 0:
            raise ValueError(f"iteration must be an int ≥ 0, got {self.iteration!r}")
        tags = (self.tags,) if isinstance(self.tags, str) else tuple(self.tags)
        if not all(isinstance(t, str) and t for t in tags):
            raise ValueError(f"tags must be non-empty strings, got {self.tags!r}")
        object.__setattr__(self, "tags", tags)
        if not isinstance(self.config, dict):
            raise ValueError(f"config must be a mapping, got {type(self.config).__name__}")
        try:
            json.dumps(self.config)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"config must be JSON-serialisable: {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-safe data."""
        d = dataclasses.asdict(self)
        d["tags"] = list(self.tags)
        return d

    @classmethod
    def simulated(cls, conditions: FlightConditions, **fields: Any) -> EpisodeMeta:
        """The metadata of a simulated flight in ``conditions``."""
        return cls(source="sim", conditions=conditions, **fields)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeMeta:
        """Inverse of ``to_dict``; unknown keys are an error naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        data = _v1_meta(data)
        unknown = set(data) - names
        if unknown:
            raise OrchardNavError(f"EpisodeMeta: unknown keys {sorted(unknown)}")
        kwargs = dict(data)
        if "tags" in kwargs:
            kwargs["tags"] = tuple(kwargs["tags"])
        try:
            if isinstance(kwargs.get("conditions"), dict):
                kwargs["conditions"] = config_from_dict(FlightConditions, kwargs["conditions"])
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            raise OrchardNavError(f"EpisodeMeta: {exc}") from exc


V1_CONDITION_KEYS = ("preset", "row", "season", "time_of_day", "weather", "speed")
"""Version-1 episode metadata held these flight conditions as top-level keys."""


def _v1_meta(data: dict[str, Any]) -> dict[str, Any]:
    """Version-1 metadata (flat condition keys) as version 2 (a ``conditions`` mapping)."""
    if not any(k in data for k in V1_CONDITION_KEYS):
        return data
    data = dict(data)
    old = {k: data.pop(k, None) for k in V1_CONDITION_KEYS}
    if old["preset"] is not None and "conditions" not in data:  # a simulated flight
        data["conditions"] = {k: v for k, v in old.items() if v is not None}
    return data


@dataclass(frozen=True)
class EpisodeInfo:
    """An episode as a reader sees it."""

    id: int
    """Episode id, unique in its dataset."""
    meta: EpisodeMeta
    """How it was flown."""
    n_ticks: int
    """Number of ticks readable."""
    complete: bool
    """True when the recorder ended it; False when it was cut (crash) or is still recording."""
    status: str
    """``complete``, ``incomplete`` (recovered after a cut) or ``recording``."""
    codec: str
    """Frame codec (``CODECS``)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Metadata given at the end (``outcome``, ``distance_m``, …)."""
    extra_columns: tuple[str, ...] = ()
    """Per-tick float64 columns beyond the standard ones."""


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON so that a reader sees the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1, allow_nan=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_json(path: Path) -> Any:
    """Read a JSON file; a missing or broken one is an ``OrchardNavError`` naming it."""
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise OrchardNavError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:
        raise OrchardNavError(f"{path}: not readable JSON ({exc})") from exc


def new_dataset_header() -> dict[str, Any]:
    """Contents of ``dataset.json`` for a new dataset."""
    return {"format": FORMAT_NAME, "version": FORMAT_VERSION}


def check_dataset_header(root: Path) -> dict[str, Any]:
    """Read and check ``dataset.json``; raise ``OrchardNavError`` when it isn't ours."""
    path = root / DATASET_FILE
    if not root.is_dir():
        raise OrchardNavError(f"{root}: no such dataset directory")
    if not path.is_file():
        raise OrchardNavError(f"{root}: not a flight dataset (no {DATASET_FILE})")
    header = read_json(path)
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise OrchardNavError(f"{path}: not an {FORMAT_NAME} header")
    version = header.get("version")
    if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
        raise OrchardNavError(
            f"{path}: format version {version!r}; this reader reads versions 1..{FORMAT_VERSION}"
        )
    return header
