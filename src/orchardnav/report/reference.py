"""`fly_straight_reference`: how a controller that never steers does on a reproduction's flights.

`ConstantController(0.0)` flies the last iteration's training flights and every evaluation
flight of `report.plan` (speeds aside), with the same pilot watching, the same conditions and
seeds. It tells whether a place asks for steering at all: where flying straight gets a low
intervention rate or far before a failure, those numbers cannot separate the controllers.

`fly_straight_reference` flies in this process and writes nothing; `write_reference` keeps its
result as ``W/seed_S/reference.json``, which `orchardnav reproduce` flies once per seed after the
seed is done and the report shows beside the controllers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from orchardnav.controller import ConstantController
from orchardnav.eval.metrics import distance_before_failure, flight_metrics, sample_summary
from orchardnav.eval.rollout import FlightSpec, one_torch_thread
from orchardnav.imitation.loop import write_json
from orchardnav.imitation.plan import flight_specs
from orchardnav.pilot.shared_control import SimulatedPilot, fly
from orchardnav.report.plan import section_specs, sections
from orchardnav.report.profile import ReproduceProfile
from orchardnav.report.run import loop_profile, seed_dir, timed

REFERENCE_FILE = "reference.json"
"""``W/seed_S/reference.json``: `fly_straight_reference` of the seed."""
STRAIGHT = "straight"
"""The reference's name in the result."""
_NO_RUN = Path("unused")  # the plan's specs name a run; the reference flies its own controller


def fly_straight_reference(profile: ReproduceProfile, seed: int) -> dict[str, Any]:
    """``{"intervention_rate": `sample_summary` of the per-flight rates on the last iteration's
    training flights, "distance_before_failure": place → `sample_summary` (m)}`` of the
    fly-straight reference, for ``seed``'s flight plan."""
    from orchardnav.sim.env import OrchardRowEnv

    loop = loop_profile(profile, "vae", seed)
    env = OrchardRowEnv(sim_config=loop.sim)

    def flown(spec: FlightSpec) -> tuple[float, float]:
        pilot = SimulatedPilot(loop.pilot, seed=spec.seed, ctrl_dt=loop.sim.ctrl_dt)
        log = fly(env, ConstantController(0.0), pilot, spec.seed, spec.reset_options())
        metrics = flight_metrics(log.xy_world[:, 0], log.pilot, log.outcome, log.distance)
        return float(np.mean(log.pilot)), distance_before_failure(metrics)

    try:
        with one_torch_thread():
            rates = [flown(s)[0] for s in flight_specs(loop, loop.iterations, _NO_RUN)]
            places = {part: [flown(s)[1] for s in section_specs(profile, seed, experiment, part, STRAIGHT,
                                                                _NO_RUN)]
                      for experiment, part, _ in sections(profile) if experiment != "speeds"}
    finally:
        env.close()
    return {"intervention_rate": sample_summary(rates),
            "distance_before_failure": {part: sample_summary(v) for part, v in places.items()}}


def write_reference(workdir: str | Path, profile: ReproduceProfile, seed: int) -> Path:
    """``W/seed_S/reference.json``: the seed's `fly_straight_reference`, flown once (its wall time
    under ``fly-straight reference`` in ``timings.json``)."""
    here = seed_dir(Path(workdir), seed)
    path = here / REFERENCE_FILE
    if not path.is_file():
        with timed(here, "fly-straight reference"):
            write_json(path, fly_straight_reference(profile, seed))
    return path
