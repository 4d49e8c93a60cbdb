"""A recorded sitting as a dataset → the fitted watching pilot, and ``--pilot fitted:DATASET``."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.errors import OrchardNavError
from orchardnav.eval.pilot_fit import fit_pilot_to_dataset, pilot_config
from orchardnav.pilot.fit import ROW_COLUMNS, fit_watching_pilot
from orchardnav.pilot.intervention import InterventionConfig
from orchardnav.tick import Tick
from orchardnav.world.conditions import FlightConditions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "pilot"))
from test_fit import DT, SPEED, _sitting  # noqa: E402

TRUTH = dataclasses.replace(InterventionConfig().scaled(0.7), reaction_delay=(0.8, 0.05),
                            handback_delay=(1.2, 0.1))


def _record(path: Path, flights) -> Path:
    frame = np.zeros((8, 8, 3), np.uint8)
    with Recorder(path, codec="raw", fsync_interval_s=None) as rec:
        for flight in flights:
            rec.begin_episode(EpisodeMeta.simulated(FlightConditions(speed=SPEED)), extra_columns=ROW_COLUMNS)
            for i, who in enumerate(flight["controlled_by"]):
                rec.append(Tick(i * DT, frame, np.zeros(6, np.float32), 0.0, str(who)),
                           extra={c: float(flight[c][i]) for c in ROW_COLUMNS})
            rec.end_episode()
    return path


def test_a_recorded_sitting_fits_as_its_arrays_do(tmp_path):
    flights = _sitting(TRUTH, flights=6)
    fit = fit_pilot_to_dataset(_record(tmp_path / "sitting", flights))
    direct = fit_watching_pilot(flights, SPEED, DT)
    assert fit.threshold_scale == direct.threshold_scale and fit.takeovers == direct.takeovers
    assert fit.reaction_delay == pytest.approx(direct.reaction_delay)
    cfg = pilot_config(f"fitted:{tmp_path / 'sitting'}")
    assert cfg.intervention.reaction_delay == fit.reaction_delay


def test_a_dataset_without_row_columns_or_folder_is_refused(tmp_path):
    with pytest.raises(OrchardNavError, match="no such dataset folder"):
        fit_pilot_to_dataset(tmp_path / "nowhere")
    frame = np.zeros((8, 8, 3), np.uint8)
    with Recorder(tmp_path / "plain", codec="raw") as rec:
        rec.begin_episode(EpisodeMeta.simulated(FlightConditions()))
        rec.append(Tick(0.0, frame, np.zeros(6, np.float32), 0.0, "agent"))
        rec.end_episode()
    with pytest.raises(OrchardNavError, match="no episode has the row columns"):
        fit_pilot_to_dataset(tmp_path / "plain")


def test_dagger_takes_a_fitted_pilot(tmp_path):
    from orchardnav.cli.dagger import PROFILE_STYLE, chosen_profile

    data = _record(tmp_path / "sitting", _sitting(TRUTH, flights=6))
    kw = {"profile": "tiny", "camera": None, "paper_policy": False, "pilot": f"fitted:{data}"}
    profile = chosen_profile(kw, {}, PROFILE_STYLE)
    assert profile.pilot.intervention.reaction_delay == fit_pilot_to_dataset(data).reaction_delay
