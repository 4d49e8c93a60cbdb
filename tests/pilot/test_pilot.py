import math
import zlib

import numpy as np
import pytest

from orchardnav.controller import ConstantController
from orchardnav.pilot.expert import ExpertConfig, expert_yaw_rate
from orchardnav.pilot.intervention import (
    RULE_COLLISION,
    RULE_HEADING,
    RULE_OBSTACLE,
    RULE_PATH,
    RULE_SIDE,
    RULES,
    InterventionConfig,
    WatchingPilot,
    is_safe,
    is_unsafe,
    unsafe_reasons,
)
from orchardnav.pilot.shared_control import (
    DemoNoiseConfig,
    PilotConfig,
    SimulatedPilot,
    fly,
    fly_expert,
    free_width_ahead,
)
from orchardnav.sim import OrchardSim, SimConfig
from orchardnav.sim import constants as C
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.sim.geometry import RowState
from orchardnav.world import PRESETS, SEASONS, TIMES_OF_DAY, make_orchard


def _row(**kw):
    base = dict(
        progress=10.0,
        lateral_offset=0.0,
        heading_error=0.0,
        obstacle_ahead=math.inf,
        clearance=2.0,
        left_margin=1.5,
        right_margin=1.5,
        collided=False,
    )
    return RowState(**{**base, **kw})


def test_expert_steers_away_from_a_branch_on_the_left():
    # An obstacle on the left tree row reaching into the lane, 3 m ahead.
    circles = np.array([[3.0, 1.2, 0.4, 3.05]])
    rate = expert_yaw_rate(
        np.array([0.0, 0.0, 1.8]), np.array([0.6, 0.0, 0.0]), 0.0, circles, 0.0, 3.05, ExpertConfig(), 0.3
    )
    assert rate < 0  # turn right


def test_expert_returns_to_centre():
    rate = expert_yaw_rate(
        np.array([0.0, 1.0, 1.8]),
        np.array([0.6, 0.0, 0.0]),
        0.0,
        np.zeros((0, 4)),
        0.0,
        3.05,
        ExpertConfig(),
        0.3,
    )
    assert rate < 0


def test_danger_rules():
    cfg = InterventionConfig()
    assert not is_unsafe(_row(), 0.6, cfg) and is_safe(_row(), 0.6, cfg)
    assert is_unsafe(_row(obstacle_ahead=0.5), 0.6, cfg)
    assert is_unsafe(_row(left_margin=0.1), 0.6, cfg)
    assert is_unsafe(_row(heading_error=math.radians(50)), 0.6, cfg)
    assert is_unsafe(_row(path_clearance=0.0), 0.6, cfg)  # turning into a tree: seen before the nose
    assert not is_safe(_row(path_clearance=0.2), 0.6, cfg)  # hysteresis: safe again above path_safe


def test_unsafe_reasons_name_each_rule_that_holds():
    cfg = InterventionConfig()
    assert RULES == (RULE_OBSTACLE, RULE_SIDE, RULE_HEADING, RULE_PATH) and RULE_COLLISION not in RULES
    assert unsafe_reasons(_row(), 0.6, cfg) == ()
    assert unsafe_reasons(_row(obstacle_ahead=0.5), 0.6, cfg) == (RULE_OBSTACLE,)
    assert unsafe_reasons(_row(obstacle_ahead=0.5), 0.1, cfg) == ()  # 5 s away at 0.1 m/s
    assert unsafe_reasons(_row(right_margin=0.1), 0.6, cfg) == (RULE_SIDE,)
    assert unsafe_reasons(_row(heading_error=-math.radians(50)), 0.6, cfg) == (RULE_HEADING,)
    assert unsafe_reasons(_row(path_clearance=0.05), 0.6, cfg) == (RULE_PATH,)
    every = _row(obstacle_ahead=0.5, left_margin=0.1, heading_error=math.radians(50), path_clearance=-0.2)
    assert unsafe_reasons(every, 0.6, cfg) == RULES
    # On the thresholds the rules do not hold yet (strict comparisons, as before).
    edge = _row(obstacle_ahead=cfg.ttc_takeover, left_margin=cfg.side_takeover,
                heading_error=cfg.heading_takeover)
    assert unsafe_reasons(edge, 1.0, cfg) == () and not is_unsafe(edge, 1.0, cfg)
    for row in (_row(), _row(obstacle_ahead=0.5), _row(left_margin=0.1), every):
        assert is_unsafe(row, 0.6, cfg) == bool(unsafe_reasons(row, 0.6, cfg))


def test_takeover_after_reaction_delay_and_handback():
    cfg = InterventionConfig(reaction_delay=(0.3, 0.0), handback_delay=(1.0, 0.0))
    w = WatchingPilot(cfg, np.random.default_rng(0), 1 / 30)
    steps = [w.update(_row(obstacle_ahead=0.5), 0.6) for _ in range(12)]
    assert steps.index(True) == 8  # 9 ticks = 0.3 s
    back = [w.update(_row(), 0.6) for _ in range(40)]
    assert back.index(False) == 29


def _fly_expert(preset, lane, season, tod, seed):
    spec = make_orchard(preset=preset, seed=seed, season=season, time_of_day=tod)
    sim = OrchardSim(spec, SimConfig())
    log = fly_expert(sim, SimulatedPilot(seed=seed), lane, np.random.default_rng(seed))
    sim.close()
    return log


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_expert_flies_a_row_of_each_preset(preset):
    log = _fly_expert(preset, 3, None, "noon", 5)
    assert log.outcome == "complete", log.summary()


@pytest.mark.slow
@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("season", SEASONS)
@pytest.mark.parametrize("tod", TIMES_OF_DAY)
def test_expert_flies_every_season_and_time(preset, season, tod):
    # The preset's full row (no row_length override), row 3 as `sim expert` flies, without the
    # camera: the pilot's ability, which every evaluation takes as its reference.
    log = _fly_expert(preset, 3, season, tod, zlib.crc32(f"{preset}/{season}/{tod}".encode()) % 1000)
    assert log.outcome == "complete", log.summary()
    full = make_orchard(preset=preset, season=season).row_length  # the last whole tree spacing
    assert full > PRESETS[preset].row_length - PRESETS[preset].tree_spacing
    assert log.distance >= full + C.END_MARGIN - C.START_X, log.summary()


def test_demo_perturbation_fades_out_where_the_lane_narrows():
    cfg = DemoNoiseConfig()
    wide = np.zeros((0, 4))
    # Two canopies facing each other 3 m ahead leave 0.6 m for the hull's centre.
    tight = np.array([[3.0, 2.0, 1.4, 3.05], [3.0, -2.0, 1.4, -3.05]])
    assert free_width_ahead(wide, 0.0, 0.0, 3.05, cfg.lookahead) > cfg.open_width
    assert free_width_ahead(tight, 0.0, 0.0, 3.05, cfg.lookahead) < cfg.closed_width
    assert free_width_ahead(tight, 10.0, 0.0, 3.05, cfg.lookahead) > cfg.open_width  # behind the drone


def test_shared_control_pilot_rescues_a_straight_flyer():
    env = OrchardRowEnv(sim_config=SimConfig(image_width=32, image_height=32))
    ticks = []
    log = fly(
        env,
        ConstantController(0.4),
        SimulatedPilot(seed=1),
        seed=0,
        options={"row": 2, "row_length": 20.0},
        on_tick=ticks.append,
    )
    env.close()
    assert log.outcome == "complete"
    assert log.interventions >= 1 and 0 < log.pilot_ticks < log.ticks
    assert len(ticks) == log.ticks
    assert {t.controlled_by for t in ticks} == {"agent", "pilot"}
    # Each take-over: its first pilot tick, where, why, and the frame the agent saw then.
    assert len(log.takeovers) == log.interventions
    assert [t.x_m for t in log.takeovers] == log.failure_distances
    starts = np.flatnonzero(log.pilot[1:] & ~log.pilot[:-1]) + 1
    assert [t.tick for t in log.takeovers] == starts.tolist()
    for t in log.takeovers:
        assert t.rules and set(t.rules) <= set(RULES)
        assert t.frame.shape == (32, 32, 3) and t.frame.dtype == np.uint8
        assert np.array_equal(t.frame, ticks[t.tick].image)
        assert t.frame is not ticks[t.tick].image


def test_a_monitor_watches_every_tick_but_alerts_only_while_the_agent_flies():
    env = OrchardRowEnv(sim_config=SimConfig(image_width=16, image_height=16))
    seen = []

    def alert(obs):
        seen.append(obs)
        return True  # alarms on every tick

    log = fly(env, ConstantController(0.4), SimulatedPilot(seed=1), seed=0,
              options={"row": 2, "row_length": 20.0}, alert=alert)
    env.close()
    assert log.pilot_ticks > 0 and len(seen) == log.ticks  # the pilot's ticks are scored too
    stretches = int(np.sum(~log.pilot[1:] & log.pilot[:-1])) + (not log.pilot[0])  # agent stretches
    assert log.alarms == stretches  # one alarm per stretch the agent flew, none while the pilot flew


def _demonstration(std: float, seed: int) -> tuple[np.ndarray, np.ndarray, object]:
    env = OrchardRowEnv(sim_config=SimConfig(image_width=16, image_height=16))
    ticks: list[dict] = []
    cfg = PilotConfig(demo_noise=DemoNoiseConfig(std=std))
    log = fly(env, None, SimulatedPilot(cfg, seed=seed), seed=seed,
              options={"row": 2, "row_length": 20.0}, on_tick=ticks.append)
    env.close()
    flown = np.array([t.command for t in ticks])
    meant = np.array([t.pilot_command for t in ticks])
    return flown, meant, log


def test_demonstrations_are_perturbed_and_the_pilot_corrects():
    flown, meant, log = _demonstration(0.3, seed=3)
    assert log.outcome == "complete"
    noise = flown - meant
    assert 0.1 < noise.std() < 0.5
    # The pilot steers against the drift the perturbation causes.
    assert np.corrcoef(meant, noise)[0, 1] < -0.1  # ≈ -0.2 to -0.4 over 20 m rows
    again, _, _ = _demonstration(0.3, seed=3)
    np.testing.assert_array_equal(flown, again)


def test_demo_noise_off_flies_the_pilots_command():
    flown, meant, _ = _demonstration(0.0, seed=3)
    np.testing.assert_array_equal(flown, meant)


def test_demo_noise_config_rejects_bad_values():
    with pytest.raises(ValueError, match="demo noise"):
        DemoNoiseConfig(std=-0.1)
    with pytest.raises(ValueError, match="demo noise"):
        DemoNoiseConfig(tau_s=0.0)
    with pytest.raises(ValueError, match="demo noise"):
        DemoNoiseConfig(closed_width=1.5, open_width=1.0)


def test_a_flight_that_turns_back_counts_its_furthest_point():
    env = OrchardRowEnv(sim_config=SimConfig(image_width=16, image_height=16, max_time_s=12.0),
                        row_length=10.0)
    try:
        log = fly(env, ConstantController(1.0), None, seed=0)  # full left turn: it circles
    finally:
        env.close()
    x = log.xy_world[:, 0]
    assert x[-1] < x.max() - 0.3  # it came back
    assert log.distance >= x.max() - x[0] - 1e-9 and log.distance >= 0
    assert log.takeovers == []  # a timeout alone is no take-over


def test_a_collision_while_the_agent_flies_is_recorded_as_a_takeover():
    env = OrchardRowEnv(sim_config=SimConfig(image_width=16, image_height=16), row_length=10.0)
    ticks = []
    try:
        log = fly(env, ConstantController(0.4), None, seed=0, options={"row": 2}, on_tick=ticks.append)
    finally:
        env.close()
    assert log.outcome == "collision", log.summary()
    (t,) = log.takeovers
    assert t.rules == (RULE_COLLISION,) and t.tick == log.ticks - 1
    assert t.x_m == log.failure_distances[-1]
    assert np.array_equal(t.frame, ticks[-1].image) and t.frame.shape == (16, 16, 3)


def test_an_alerted_pilot_takes_over_after_the_shorter_alerted_delay():
    cfg = InterventionConfig(reaction_delay=(1.0, 0.0), alerted_reaction_delay=(0.2, 0.0))
    unsafe = _row(heading_error=math.radians(60))
    for alerted, ticks in ((False, 10), (True, 2)):
        watch = WatchingPilot(cfg, np.random.default_rng(0), ctrl_dt=0.1)
        flown = [watch.update(unsafe, 0.6, alerted) for _ in range(12)]
        assert flown.index(True) == ticks - 1
        assert watch.reaction_s == pytest.approx(ticks * 0.1)


def test_the_alerted_delay_leaves_an_unassisted_pilots_draws_as_they_were():
    cfg = InterventionConfig()
    watch = WatchingPilot(cfg, np.random.default_rng(7), ctrl_dt=1 / 30)
    ref = np.random.default_rng(7)
    expected = max(1, math.ceil(max(0.1, ref.normal(*cfg.reaction_delay)) * 30 - 1e-9))
    assert watch._delay == expected
    assert watch.stick_noise() == pytest.approx(
        cfg.command_noise * math.sqrt(1 - math.exp(-2 / 30 / cfg.noise_time_constant)) * ref.normal())
    with pytest.raises(ValueError, match="≥ 0"):
        InterventionConfig(alerted_reaction_delay=(-0.1, 0.0))


def test_the_pilot_does_not_steer_into_a_tree_it_sees_coming():
    """PilotConfig.avoid_clearance: the expert's command, unless its path over the next 2 s runs
    into a tree; then the nearest command whose path keeps clear."""
    from types import SimpleNamespace

    from orchardnav.pilot.shared_control import PilotConfig, SimulatedPilot
    from orchardnav.sim.geometry import path_clearance, predicted_path

    pilot = SimulatedPilot(PilotConfig())
    tree = np.array([[1.2, 0.8, 0.15, 1.0]])  # ahead and to the left
    view = SimpleNamespace(pos=np.array([0.0, 0.0, 1.8]), vel_world=np.array([0.6, 0.0, 0.0]), yaw=0.0,
                           circles=tree)
    rate = math.radians(45.0)
    assert path_clearance(tree, predicted_path(view.pos, view.vel_world, 0.6 * rate)) < 0.15  # into it
    chosen = pilot._clear_of_trees(0.6, view)
    kept = path_clearance(tree, predicted_path(view.pos, view.vel_world, chosen * rate))
    assert chosen < 0.6 and kept >= 0.15
    assert pilot._clear_of_trees(-0.2, view) == -0.2  # clear already: the expert's own
    off = SimulatedPilot(PilotConfig(avoid_clearance=0.0))
    assert off._clear_of_trees(0.6, view) == 0.6


def test_to_dodge_a_tree_the_pilot_never_turns_the_drone_across_the_lane():
    """57° off the lane at 1 m/s, a canopy 2.4 m away on the right front (a calibration flight
    of builtin:random at 1 m/s, mixed, spring, row 4, as the pilot saw it): a spin further from
    the lane predicts the clearest path (it curls up on itself; flown, it hit the tree), but a
    nose this far off the lane is not turned further away past ±90° at the horizon
    (`AVOID_MAX_HEADING`): the pilot turns back along the lane (flown, that passed it)."""
    from types import SimpleNamespace

    from orchardnav.pilot.shared_control import AVOID_COMMANDS, AVOID_MAX_HEADING, SimulatedPilot
    from orchardnav.sim.geometry import PATH_HORIZON_S, path_clearance, predicted_path

    tree = np.array([[18.417, 24.459, 0.906, 24.448]])
    view = SimpleNamespace(pos=np.array([17.177, 26.478, 1.805]), vel_world=np.array([0.39, -0.922, 0.023]),
                           yaw=-0.9887, circles=tree)
    rate = math.radians(45.0)

    def clear(c: float) -> float:
        return path_clearance(tree, predicted_path(view.pos, view.vel_world, c * rate))

    assert max(AVOID_COMMANDS, key=clear) == -1.0  # the spin away looks clearest
    assert abs(view.yaw - rate * PATH_HORIZON_S) > AVOID_MAX_HEADING  # and turns it across the lane
    chosen = SimulatedPilot()._clear_of_trees(1.0, view)  # the expert turns back along the lane
    assert chosen > 0 and abs(view.yaw + chosen * rate * PATH_HORIZON_S) <= AVOID_MAX_HEADING


def test_from_a_nose_along_the_lane_a_full_turn_away_is_still_a_dodge():
    """Only a nose already `AVOID_OFF_LANE` off the lane is kept from turning further away: from
    3° off, a full turn (90° more at the horizon) is allowed, as it must be to dodge a branch
    straight ahead; from 57° off, it is not, and a turn that ends within 90° still is."""
    from orchardnav.pilot.shared_control import _across_the_lane

    rate = math.radians(45.0)
    assert not _across_the_lane(math.radians(3.0), rate)
    assert not _across_the_lane(math.radians(3.0), -rate)
    assert _across_the_lane(math.radians(-57.0), -rate)
    assert not _across_the_lane(math.radians(-57.0), -0.25 * rate)  # ends at −79.5°
    assert not _across_the_lane(math.radians(-57.0), rate)  # the turn back


@pytest.mark.parametrize("preset, season, controller", [
    ("walnut", "autumn", "builtin:straight"),
    ("almond", "spring", "builtin:random"),
])
def test_at_1_m_s_the_pilot_saves_flights_that_ended_in_a_tree(preset, season, controller):
    """Two calibration flights at 1.0 m/s that ended in a tree with the pilot watching
    (``docs/dagger.md``; seed 15838, 30 m of row 2, 64 px): walnut, a branch 1.35 m ahead of the
    start, a full turn away was ruled out; almond, the random walk turns the drone 48° towards a
    tree row and no turn keeps the clearance. The pilot flies both to the row's end, and the
    almond flight only because it slows the drone while it dodges (`PilotConfig.brake_speed`)."""
    from orchardnav.config import to_dict
    from orchardnav.models.builtin import builtin_controller
    from orchardnav.sim.env import OrchardRowEnv
    from orchardnav.world import FlightConditions

    cond = FlightConditions(preset=preset, season=season, row=2, row_length=30.0, speed=1.0)
    cfg = SimConfig(image_width=64, image_height=64)
    outcomes = []
    for pilot_cfg in (PilotConfig(), PilotConfig(brake_speed=None)):
        env = OrchardRowEnv(sim_config=cfg, conditions=cond)
        pilot = SimulatedPilot(pilot_cfg, seed=15838, ctrl_dt=cfg.ctrl_dt)
        log = fly(env, builtin_controller(controller), pilot, seed=15838, options=to_dict(cond))
        outcomes.append(log.outcome)
        env.close()
    assert outcomes[0] == "complete"
    if preset == "almond":
        assert outcomes[1] == "collision"
