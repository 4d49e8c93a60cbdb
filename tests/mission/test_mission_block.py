"""A whole block flown in the simulator, lanes either way (``orchardnav mission fly``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from orchardnav.controller import ConstantController
from orchardnav.mission.block import AGENT, PLANNER, BlockConfig, fly_block
from orchardnav.mission.plan import PlanConfig
from orchardnav.models.row_end import RowEndConfig, RowEndDetector, save_row_end
from orchardnav.models.vae import VAEConfig
from orchardnav.pilot.shared_control import SimulatedPilot
from orchardnav.sim.config import SimConfig
from orchardnav.sim.flight import OrchardSim
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.generate import make_orchard

CAMERA = SimConfig(image_width=32, image_height=32)


def _detector(logit: float) -> RowEndDetector:
    """A detector whose probability is sigmoid(``logit``) on every frame."""
    det = RowEndDetector(RowEndConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                                      hidden=(4,), confirm_ticks=2))
    with torch.no_grad():
        det.head[-1].weight.zero_()
        det.head[-1].bias.fill_(logit)
    return det


@pytest.mark.parametrize("direction", [1, -1])
def test_the_pilot_flies_a_lane_either_way(direction):
    sim = OrchardSim(make_orchard(preset="mixed", row_length=12.0), CAMERA)
    sim.reset(2, np.random.default_rng(0), direction=direction)
    pilot = SimulatedPilot(seed=0)
    start = sim.row_state()
    assert start.progress == pytest.approx(-2.0, abs=1e-6) and abs(start.heading_error) < 0.1
    while sim.row_state().progress < sim.end_x and sim.time < 40:
        sim.step(pilot.command(sim))
    row = sim.row_state()
    sim.close()
    assert not sim.collided and row.progress >= sim.end_x and abs(row.lateral_offset) < 0.6
    assert float(sim.data.qpos[0]) * direction > 0  # it went the way it was sent


def test_a_block_is_flown_lane_by_lane_with_turns_between():
    cfg = BlockConfig(conditions=FlightConditions(preset="mixed", row_length=8.0),
                      plan=PlanConfig(lanes=(1, 2, 3)), sim=CAMERA)
    never = _detector(-20.0)  # the camera never sees the row's end: the geofence hands over
    result, plan = fly_block(ConstantController(0.0), never, cfg, seed=0)
    s = result.summary()
    assert s["outcome"] == "complete" and s["rows_completed"] == s["rows_planned"] == 3
    assert s["turns_completed"] == 2 and s["ended_by_geofence"] == 3 and s["ended_by_camera"] == 0
    assert all(d == pytest.approx(-cfg.geofence_m, abs=0.05) for d in s["end_before_m"])
    assert [r["direction"] for r in s["rows"]] == [1, -1, 1]
    assert {AGENT, PLANNER} <= set(result.flown_by.tolist()) and len(result.xy_world) == len(result.flown_by)
    ys = result.xy_world[:, 1]
    assert ys.min() < plan.rows[0].lane * 6.1 + 6.1 and ys.max() > (plan.rows[-1].lane + 0.5) * 6.1 - 1.0
    # a camera that sees the row's end at once hands the lane to the planner on its first ticks
    early, _ = fly_block(ConstantController(0.0), _detector(20.0), cfg, seed=0)
    assert early.summary()["ended_by_camera"] == 3 and early.rows[0].ticks == 1


def test_orchardnav_mission_fly_writes_its_summary_and_map(tmp_path):
    from typer.testing import CliRunner

    from orchardnav.cli.main import app
    from orchardnav.config import to_dict
    from orchardnav.models.checkpoint import RunConfig, save_weights, write_run_config
    from orchardnav.models.policy import PolicyConfig
    from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

    cfg = VAEControllerConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                              PolicyConfig(latent_dim=8, hidden=(16, 16)))
    (tmp_path / "c").mkdir()
    save_weights(VAEController(cfg), tmp_path / "c" / "model.safetensors", "vae_controller")
    write_run_config(tmp_path / "c", RunConfig("vae_controller", to_dict(cfg)))
    save_row_end(_detector(-20.0), tmp_path / "d")
    res = CliRunner().invoke(app, ["mission", "fly", "--controller", str(tmp_path / "c"), "--row-end",
                                   str(tmp_path / "d"), "--out", str(tmp_path / "m"), "--preset", "mixed",
                                   "--lanes", "1,2", "--row-length", "6", "--image-size", "32",
                                   "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "rows" in res.output and "by geofence" in res.output
    doc = json.loads((tmp_path / "m" / "mission.json").read_text())
    assert doc["rows_planned"] == 2 and len(doc["rows"]) >= 1 and doc["preset"] == "mixed"
    assert (tmp_path / "m" / "mission.png").stat().st_size > 1000
