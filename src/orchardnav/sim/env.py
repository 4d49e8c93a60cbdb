"""The Gymnasium environment ``orchardnav/OrchardRow-v0``."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from orchardnav.errors import OrchardNavError
from orchardnav.keys import OBS_IMAGE, OBS_STATE, STATE_DIM
from orchardnav.sim.config import SimConfig
from orchardnav.sim.flight import OrchardSim
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.generate import OrchardOptions, make_orchard

STATE_BOUND = np.array([math.pi, math.pi / 2, 10.0, 10.0, 10.0, 20.0], dtype=np.float32)
"""Bounds of the policy state's observation space (rad, m/s, rad/s, m)."""


class OrchardRowEnv(gym.Env):
    """Fly a quadrotor down one orchard row, steering by yaw rate.

    ## Description
    A ≈1.8 kg quadrotor flies along a flight row (the lane between two tree rows) of a
    procedural orchard. Height (1.6–2.0 m) and forward speed (0.6 m/s by default) are held by
    cascaded control; the agent only steers, by a yaw-rate command, from its front camera and
    its state, as in Wei et al., "Vision-based Navigation of UAVs in Orchards".

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: normalised yaw rate; ±1 = ±45 °/s, positive turns left.

    ## Observation Space
    ``Dict``:

    | key | shape | dtype | content | unit | frame |
    |-----|-------|-------|---------|------|-------|
    | ``image`` | (H, W, 3) | uint8 | front camera, RGB, 70° horizontal FOV | – | camera |
    | ``state`` [0] | (6,) | float32 | roll | rad | body FLU |
    | ``state`` [1] | | | pitch | rad | body FLU |
    | ``state`` [2] | | | forward velocity | m/s | body FLU |
    | ``state`` [3] | | | lateral velocity | m/s | body FLU |
    | ``state`` [4] | | | yaw rate | rad/s | body FLU |
    | ``state`` [5] | | | height above ground | m | world |

    The state carries measurement noise (``DisturbanceConfig.state_noise_std``).

    ## Rewards
    Progress along the row this tick, m. Imitation learning does not use it; it is there so
    the env is a complete Gymnasium env.

    ## Episode End
    Terminated on a collision with a tree or the ground, or past the end of the row;
    truncated at the time limit (``SimConfig.max_time_s``). ``info`` carries the privileged
    geometry (``sim.geometry.RowState``: progress, lateral offset, heading error, distance to
    the nearest obstacle ahead, clearance, collision) and ``outcome`` at the end.

    ## Arguments
    ``gym.make("orchardnav/OrchardRow-v0", sim_config=SimConfig(), conditions=None, **fields)``:
    the flights' default `world.FlightConditions` (preset, row, season, time_of_day,
    weather, orchard_seed, row_length, missing_rate, protrude_rate, speed, height), given whole
    as ``conditions`` or field by field, e.g. ``preset="walnut", speed=0.8``.
    ``reset(seed=…, options={...})`` takes any of those fields for this flight and the ones
    after it that don't name them (the defaults stand for fields not given).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        sim_config: SimConfig | None = None,
        render_mode: str | None = None,
        conditions: FlightConditions | None = None,
        **fields: Any,
    ) -> None:
        cfg = sim_config or SimConfig()
        self.sim_config = cfg
        try:
            self.defaults: FlightConditions = (conditions or FlightConditions()).replace(**fields)
        except ValueError as exc:
            raise OrchardNavError(f"OrchardRowEnv: {exc}") from exc
        self.render_mode = render_mode
        self.observation_space = spaces.Dict(
            {
                OBS_IMAGE: spaces.Box(0, 255, (cfg.image_height, cfg.image_width, 3), np.uint8),
                OBS_STATE: spaces.Box(-STATE_BOUND, STATE_BOUND, (STATE_DIM,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.sim: OrchardSim | None = None
        self._orchard_key: OrchardOptions | None = None
        self.conditions: FlightConditions = self.defaults
        """The conditions of the current flight."""
        self._last_image: np.ndarray | None = None

    def _orchard(self, conditions: FlightConditions) -> OrchardSim:
        options = conditions.orchard_options()
        if self.sim is None or options != self._orchard_key:
            if self.sim is not None:
                self.sim.close()
            self.sim = OrchardSim(make_orchard(options), self.sim_config)
            self._orchard_key = options
        return self.sim

    def _obs(self) -> dict[str, np.ndarray]:
        assert self.sim is not None
        self._last_image = self.sim.render()
        return {OBS_IMAGE: self._last_image, OBS_STATE: self.sim.policy_state()}

    def _info(self) -> dict[str, Any]:
        assert self.sim is not None
        info: dict[str, Any] = self.sim.row_state().as_dict()
        info["time"] = self.sim.time
        info["row"] = self.sim.lane
        return info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a flight at the entrance of the row; ``options``: `FlightConditions` fields."""
        super().reset(seed=seed)
        try:
            conditions = self.defaults.replace(**(options or {}))
        except ValueError as exc:
            raise OrchardNavError(f"reset options: {exc}") from exc
        self.conditions = conditions
        sim = self._orchard(conditions)
        sim.reset(conditions.row, self.np_random, speed=conditions.speed, height=conditions.height)
        return self._obs(), self._info()

    def step(self, action):
        """Fly one control tick with ``action`` (1,) in [-1, 1]."""
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        command = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(command):
            raise ValueError(f"action must be finite, got {action}")
        x0 = float(self.sim.data.qpos[0])
        self.sim.step(command)
        obs = self._obs()
        info = self._info()
        x1 = float(self.sim.data.qpos[0])
        collided = self.sim.collided
        complete = x1 > self.sim.end_x
        timeout = self.sim.time >= self.sim.max_time - 1e-9
        terminated = collided or complete
        truncated = timeout and not terminated
        if terminated or truncated:
            info["outcome"] = "collision" if collided else ("complete" if complete else "timeout")
        return obs, x1 - x0, terminated, truncated, info

    def render(self):
        """The last camera frame (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array":
            return self._last_image
        return None

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None
