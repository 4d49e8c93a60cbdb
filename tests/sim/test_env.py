import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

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
    assert env.unwrapped.sim.cfg.speed == 0.8


def test_unknown_option_rejected(env):
    with pytest.raises(ValueError, match="colour"):
        env.reset(seed=0, options={"colour": "red"})
