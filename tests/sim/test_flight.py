import math

import numpy as np
import pytest

from orchardnav.sim import DisturbanceConfig, OrchardSim, SimConfig
from orchardnav.sim.control import ControlConfig
from orchardnav.world import make_orchard


@pytest.fixture(scope="module")
def still_sim():
    spec = make_orchard(preset="mixed", seed=1, missing_rate=0.0, protrude_rate=0.0)
    sim = OrchardSim(spec, SimConfig(disturbances=DisturbanceConfig.off()))
    yield sim
    sim.close()


def test_holds_height_and_speed_in_still_air(still_sim):
    sim = still_sim
    sim.reset(2, np.random.default_rng(0), lateral_jitter=0.0, yaw_jitter=0.0)
    heights, speeds = [], []
    for i in range(300):  # 10 s
        sim.step(0.0)
        if i >= 90:  # after 3 s of settling
            s = sim.drone_state()
            heights.append(s.pos[2])
            speeds.append(s.vel_body[0])
    assert max(abs(h - 1.8) for h in heights) < 0.1
    assert max(abs(v - 0.6) for v in speeds) < 0.05
    assert not sim.collided


def test_yaw_rate_step_response(still_sim):
    sim = still_sim
    sim.reset(2, np.random.default_rng(0), lateral_jitter=0.0, yaw_jitter=0.0)
    for _ in range(30):
        sim.step(0.0)
    target = math.radians(45.0) * 0.8
    reached = None
    for i in range(30):
        sim.step(0.8)
        if reached is None and sim.drone_state().rate_body[2] >= 0.9 * target:
            reached = (i + 1) / sim.cfg.ctrl_hz
    assert reached is not None and reached <= 0.5


def test_flying_into_a_trunk_is_a_collision():
    spec = make_orchard(preset="mixed", seed=1, season="winter", missing_rate=0.0, protrude_rate=0.0)
    sim = OrchardSim(spec, SimConfig(disturbances=DisturbanceConfig.off()))
    sim.reset(2, np.random.default_rng(0), lateral_jitter=0.0, yaw_jitter=0.0)
    # Aim at the trunk of a tree of row 2 (on the right of lane 2): put the drone on its line.
    tree = next(t for t in spec.trees if t.row == 2 and t.index == 0)
    sim.data.qpos[1] = tree.base[1]
    for _ in range(int(20 * sim.cfg.ctrl_hz)):
        sim.step(0.0)
        if sim.collided:
            break
    assert sim.collided
    assert abs(sim.drone_state().pos[0] - tree.base[0]) < 1.0
    assert sim.row_state().collided


def test_same_seed_same_trajectory():
    spec = make_orchard(preset="mixed", seed=4)
    runs = []
    for _ in range(2):
        sim = OrchardSim(spec, SimConfig())
        sim.reset(1, np.random.default_rng(7))
        for k in range(60):
            sim.step(0.3 * math.sin(k / 10))
        runs.append((sim.drone_state().pos, sim.policy_state()))
        sim.close()
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("control, drifts",
                         [(ControlConfig(kp_vy=1.0, ki_vy=0.0), True), (ControlConfig(), False)])
def test_imbalance_pushes_it_sideways_and_the_lateral_integral_holds_it(control, drifts):
    spec = make_orchard(preset="mixed", seed=1)
    cfg = SimConfig(
        disturbances=DisturbanceConfig(gust_std=0.0, imbalance_force=0.3, state_noise_std=(0.0,) * 6),
        control=control,
    )
    sim = OrchardSim(spec, cfg)
    sim.reset(2, np.random.default_rng(0), lateral_jitter=0.0, yaw_jitter=0.0)
    for _ in range(300):
        sim.step(0.0)
    offset = abs(sim.row_state().lateral_offset)
    assert offset > 0.5 if drifts else offset < 0.15
    assert abs(sim.drone_state().vel_body[1]) > 0.05 if drifts else abs(sim.drone_state().vel_body[1]) < 0.01


@pytest.mark.parametrize(
    "bad", [{"physics_hz": 250.0}, {"max_time_s": 0.0}, {"max_yaw_rate_deg": 0.0},
            {"physics_hz": 150.0, "ctrl_hz": 15.0}]
)
def test_bad_config_rejected(bad):
    with pytest.raises(ValueError):
        SimConfig(**bad)


def test_nan_command_rejected(still_sim):
    still_sim.reset(0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="finite"):
        still_sim.step(float("nan"))
