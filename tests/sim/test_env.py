import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from orchardnav.errors import OrchardNavError
from orchardnav.sim import ENV_ID


@pytest.fixture()
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()


def test_env_checker(env):
    check_env(env.unwrapped, skip_render_check=True)


def test_same_seed_same_frames_and_trajectory(env):
    def run():
        obs, info = env.reset(seed=11, options={"row": 2, "season": "autumn"})
        frames, states = [obs["image"]], [obs["state"]]
        for k in range(20):
            obs, _, term, trunc, info = env.step(np.array([0.5 * np.sin(k)], dtype=np.float32))
            frames.append(obs["image"])
            states.append(obs["state"])
        return np.stack(frames), np.stack(states), info["lateral_offset"]

    a, b = run(), run()
    assert np.array_equal(a[0], b[0])
    assert np.array_equal(a[1], b[1])
    assert a[2] == b[2]


def test_info_and_spaces(env):
    obs, info = env.reset(seed=0, options={"preset": "walnut", "row": 1, "speed": 0.8})
    assert env.observation_space.contains(obs)
    for key in ("progress", "lateral_offset", "heading_error", "obstacle_ahead", "clearance", "collided"):
        assert key in info
    assert env.unwrapped.sim.speed == 0.8 and env.unwrapped.conditions.speed == 0.8


def test_unknown_option_rejected(env):
    with pytest.raises(OrchardNavError, match="colour"):
        env.reset(seed=0, options={"colour": "red"})


def test_make_takes_flight_conditions_field_by_field():
    e = gym.make(ENV_ID, preset="almond", row=1, weather="windy", height=1.7)
    try:
        obs, info = e.reset(seed=0)
        cond = e.unwrapped.conditions
        assert (cond.preset, cond.row, cond.weather, cond.height) == ("almond", 1, "windy", 1.7)
        assert e.unwrapped.sim.spec.preset == "almond" and info["row"] == 1
        assert abs(float(e.unwrapped.sim.data.qpos[2]) - 1.7) < 1e-9
    finally:
        e.close()


def test_windy_weather_strengthens_the_gusts():
    from orchardnav.sim import DisturbanceConfig

    d = DisturbanceConfig()
    assert d.for_weather("windy").gust_std == d.gust_std * d.windy_gust_scale
    assert d.for_weather("sunny") == d and d.for_weather("cloudy") == d
