"""The watching pilot fitted to a recorded sitting, read from a dataset, and ``--pilot`` names.

A sitting is a dataset of flights in which a person watched and took over (``orchardnav sim
fly --controller RUN --record DS``). Its episodes carry, per tick, the row geometry the
simulated pilot's rules read (`orchardnav.pilot.fit.ROW_COLUMNS`); `orchardnav.pilot.fit`
explains the person's take-overs with those rules, scaled and delayed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.data.reader import FlightDataset
from orchardnav.errors import OrchardNavError
from orchardnav.pilot.fit import ROW_COLUMNS, PilotFit, fit_watching_pilot
from orchardnav.pilot.models import PILOT_MODELS, pilot_model
from orchardnav.pilot.shared_control import PilotConfig

FITTED_PREFIX = "fitted:"
"""``--pilot fitted:DATASET``: the watching pilot fitted to that sitting."""


def fit_pilot_to_dataset(path: str | Path) -> PilotFit:
    """Fit the watching pilot to every episode of ``path`` that has the row columns."""
    path = Path(path)
    if not path.is_dir():
        raise OrchardNavError(f"{path}: no such dataset folder (a sitting recorded with `sim fly --record`)")
    ds = FlightDataset(path)
    flights: list[dict[str, Any]] = []
    speeds, periods = set(), []
    for info in ds.episodes:
        ticks = ds.episode_ticks(info.id)
        if not set(ROW_COLUMNS) <= set(ticks.columns) or len(ticks) < 2:
            continue
        flights.append({c: ticks[c].to_numpy(np.float64) for c in ROW_COLUMNS}
                       | {"controlled_by": ticks["controlled_by"].astype(str).to_numpy()})
        if info.meta.conditions is not None:
            speeds.add(float(info.meta.conditions.speed))
        periods.append(float(np.median(np.diff(ticks["timestamp"].to_numpy(np.float64)))))
    if not flights:
        raise OrchardNavError(f"{path}: no episode has the row columns {', '.join(ROW_COLUMNS)} per tick "
                              f"(record a sitting with `orchardnav sim fly --controller RUN --record`)")
    if len(speeds) != 1:
        raise OrchardNavError(f"{path}: the sitting's flights must share one speed, got {sorted(speeds)}")
    return fit_watching_pilot(flights, speeds.pop(), float(np.median(periods)))


def pilot_config(name: str, base: PilotConfig | None = None) -> PilotConfig:
    """The simulated pilot ``--pilot name`` asks for: a `PILOT_MODELS` variant or ``fitted:DATASET``."""
    base = base or PilotConfig()
    if name.startswith(FITTED_PREFIX):
        fit = fit_pilot_to_dataset(name[len(FITTED_PREFIX):])
        return dataclasses.replace(base, intervention=fit.intervention(base.intervention))
    if name not in PILOT_MODELS:
        raise OrchardNavError(f"unknown pilot {name!r}; expected one of {', '.join(PILOT_MODELS)} or "
                              f"{FITTED_PREFIX}DATASET")
    return pilot_model(name, base)
