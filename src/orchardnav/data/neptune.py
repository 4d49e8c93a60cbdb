"""Import the authors' extracted flights: a folder per flight with ``color/*.png`` and
``states.csv`` (one row per image).

Their ``control_cmd`` is ``-yaw_rate_setpoint / 45°`` with the setpoint in ENU, so their
positive command turns right; ours is the opposite sign (+ turns left, REP 103).
``ai_mode`` True means the agent flew; False, the pilot (whose command it then is).
Their columns that have no place in our state are kept as extra per-tick columns.
"""

from __future__ import annotations

import csv
import logging
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.data import codec as codecs
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.data.staging import imported_sources, same_path, staged
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT, STATE_NAMES
from orchardnav.progress import progress_bar
from orchardnav.tick import EncodedFrame, Tick

STATES_FILE = "states.csv"
IMAGES_DIR = "color"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

STATE_COLUMNS: dict[str, str] = {
    "roll": "roll_rad",
    "pitch": "pitch_rad",
    "body_vx": "body_linear_x",
    "body_vy": "body_linear_y",
    "yaw_rate": "body_angular_z",
    "height": "odom_rel_height",
}
"""Our state name → their ``states.csv`` column."""
TIME_COLUMN = "time"
COMMAND_COLUMN = "control_cmd"
MODE_COLUMN = "ai_mode"
REQUIRED_COLUMNS: tuple[str, ...] = (
    TIME_COLUMN, *STATE_COLUMNS.values(), COMMAND_COLUMN, MODE_COLUMN
)
_TRUE = {"true", "1", "yes"}
_FALSE = {"false", "0", "no"}
_ITER = re.compile(r"^iter(?:ation)?[_-]?(\d+)$", re.IGNORECASE)

log = logging.getLogger(__name__)


def _flight_of(episode: Any) -> list[str]:
    """The flight folder an imported episode came from (``extra.imported_from``)."""
    return [str(episode.extra.get("imported_from") or "")]


def find_flights(src: Path) -> list[Path]:
    """Flight folders under ``src`` (itself, or any folder below holding ``states.csv``)."""
    if not src.is_dir():
        raise OrchardNavError(f"{src}: no such directory")
    if (src / STATES_FILE).is_file():
        return [src]
    flights = sorted(p.parent for p in src.rglob(STATES_FILE) if p.is_file())
    if not flights:
        raise OrchardNavError(f"{src}: no flight folder (a folder with {STATES_FILE}) found")
    return flights


def iteration_from_path(path: Path) -> int | None:
    """The imitation iteration named by a folder like ``iter2`` in ``path``, if any."""
    for part in reversed(path.parts):
        m = _ITER.match(part)
        if m:
            return int(m.group(1))
    return None


def read_states(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Read and check a ``states.csv``.

    Returns:
        (column names, values float64 (N, C) without ``ai_mode``, agent flags bool (N,)).

    Raises:
        OrchardNavError: naming the file and line of a truncated row, a value that is not
            a finite number, a bad ``ai_mode``, or missing columns.
    """
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise OrchardNavError(f"{path}: cannot read ({exc})") from exc
    if not rows:
        raise OrchardNavError(f"{path}: empty file (expected a header and one row per image)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise OrchardNavError(f"{path}: line 1: missing columns {missing}")
    if len(set(header)) != len(header):
        raise OrchardNavError(f"{path}: line 1: duplicate column names")
    mode_at = header.index(MODE_COLUMN)
    names = [h for h in header if h != MODE_COLUMN]
    values = np.empty((len(rows) - 1, len(names)), np.float64)
    agent = np.empty(len(rows) - 1, bool)
    for i, row in enumerate(rows[1:]):
        line = i + 2
        if len(row) != len(header):
            raise OrchardNavError(
                f"{path}: line {line}: {len(row)} fields, expected {len(header)} "
                f"(truncated or malformed row)"
            )
        mode = row[mode_at].strip().lower()
        if mode in _TRUE:
            agent[i] = True
        elif mode in _FALSE:
            agent[i] = False
        else:
            raise OrchardNavError(
                f"{path}: line {line}: {MODE_COLUMN} is {row[mode_at]!r}, expected True/False"
            )
        j = 0
        for k, cell in enumerate(row):
            if k == mode_at:
                continue
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise OrchardNavError(
                    f"{path}: line {line}: column {header[k]} is {cell!r}, expected a finite "
                    f"number"
                )
            values[i, j] = v
            j += 1
    if len(values) == 0:
        raise OrchardNavError(f"{path}: no data rows")
    t = values[:, names.index(TIME_COLUMN)]
    back = np.nonzero(np.diff(t) < 0)[0]
    if back.size:
        raise OrchardNavError(
            f"{path}: line {back[0] + 3}: time goes backwards ({t[back[0] + 1]} after "
            f"{t[back[0]]})"
        )
    return names, values, agent


def list_images(flight: Path, n_rows: int, states: Path) -> list[Path]:
    """The flight's images in order, checked against the number of rows."""
    folder = flight / IMAGES_DIR
    if not folder.is_dir():
        raise OrchardNavError(f"{folder}: missing (expected one image per row of {states})")
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if all(p.stem.isdigit() for p in images):
        images.sort(key=lambda p: int(p.stem))
        numbers = [int(p.stem) for p in images]
        first = numbers[0] if numbers else 0
        for k, num in enumerate(numbers):
            if num != first + k:
                width = len(images[k].stem)
                raise OrchardNavError(
                    f"{folder / (str(first + k).zfill(width) + images[k].suffix)}: missing "
                    f"(images jump from {first + k - 1} to {num})"
                )
    if len(images) != n_rows:
        raise OrchardNavError(
            f"{flight}: {len(images)} images in {IMAGES_DIR}/ but {n_rows} rows in {states}"
        )
    return images


def import_neptune(
    src: str | Path,
    dst: str | Path,
    append: bool = False,
    iteration: int | None = None,
    tags: Sequence[str] = (),
    codec: str | None = None,
    progress: bool = True,
) -> int:
    """Import a folder of the authors' flight folders as one dataset.

    Args:
        src: a flight folder, or a folder with flight folders anywhere below it.
        dst: the dataset to create (or to add to, with ``append``).
        append: add to an existing dataset.
        iteration: imitation iteration of every flight; default: from a folder named like
            ``iter2`` on the flight's path, else 0.
        tags: tags for every imported episode.
        codec: frame codec; default keeps each source file as it is (PNG, lossless).
        progress: show a progress bar.

    Returns:
        The number of episodes imported. With ``append``, a flight folder already imported
        into ``dst`` is skipped (importing the same folder twice adds it once).

    Raises:
        OrchardNavError: on any bad input, naming the file and row; ``dst`` is unchanged.
    """
    src = Path(src)
    flights = find_flights(src)
    if append:
        done = imported_sources(dst, "neptune", _flight_of)
        kept = [f for f in flights if same_path(f) not in done]
        if len(kept) < len(flights):
            log.info("%d flight(s) of %s already in %s, skipped", len(flights) - len(kept), src, dst)
        flights = kept
    with staged(dst, append=append) as tmp, Recorder(tmp, fsync_interval_s=None) as rec:
        for flight in progress_bar(flights, desc="flights", unit="flight", disable=not progress):
            _import_flight(rec, src, flight, iteration, tuple(tags), codec, progress)
    return len(flights)


def _import_flight(
    rec: Recorder,
    src: Path,
    flight: Path,
    iteration: int | None,
    tags: tuple[str, ...],
    codec: str | None,
    progress: bool,
) -> None:
    states_path = flight / STATES_FILE
    names, values, agent = read_states(states_path)
    images = list_images(flight, len(values), states_path)
    col = {n: k for k, n in enumerate(names)}
    used = {TIME_COLUMN, COMMAND_COLUMN, *STATE_COLUMNS.values()}
    extra_columns = tuple(n for n in names if n not in used)
    rel = flight.relative_to(src) if flight != src else Path(flight.name)
    it = iteration if iteration is not None else (iteration_from_path(rel) or 0)
    first, first_bytes, first_fmt = codecs.load_image_file(str(images[0]))
    ep_codec = codec or first_fmt or "png"
    meta = EpisodeMeta(
        source="neptune", iteration=it, tags=tags,
        config={"flight": str(rel), "source_root": str(src.absolute())},
    )
    rec.begin_episode(meta, extra_columns=extra_columns, codec=ep_codec)
    state_idx = [col[STATE_COLUMNS[n]] for n in STATE_NAMES]
    extra_idx = [col[n] for n in extra_columns]
    shape = first.shape
    for i, path in enumerate(progress_bar(images, desc=str(rel), unit="frame", leave=False,
                                  disable=not progress)):
        if i == 0:
            image, data, fmt = first, first_bytes, first_fmt
        else:
            image, data, fmt = codecs.load_image_file(str(path))
        if image.shape != shape:
            raise OrchardNavError(f"{path}: {image.shape[1]}×{image.shape[0]} px, the flight's "
                                  f"first image is {shape[1]}×{shape[0]}")
        row = values[i]
        # Theirs: control_cmd = -yaw_rate_setpoint / 45° (+ turns right); ours: + turns left.
        command = -float(row[col[COMMAND_COLUMN]])
        by = AGENT if agent[i] else PILOT
        # The source file's bytes when they are already in the episode's codec.
        frame = (EncodedFrame(data, image.shape[0], image.shape[1], fmt) if fmt == ep_codec
                 else image)
        rec.append(
            Tick(
                timestamp=float(row[col[TIME_COLUMN]]),
                image=frame,
                state=row[state_idx].astype(np.float32),
                command=command,
                controlled_by=by,
                pilot_command=command if by == PILOT else math.nan,
            ),
            extra={n: float(row[k]) for n, k in zip(extra_columns, extra_idx, strict=True)},
        )
    rec.end_episode(extra={"imported_from": str(flight.absolute())})
