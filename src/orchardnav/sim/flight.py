"""`OrchardSim`: the quadrotor flying a row of an orchard, one control tick at a time.

Each tick (``ctrl_hz``, 30 Hz by default) takes a yaw-rate command in [-1, 1], runs the physics
(``physics_hz``) under the cascaded height/speed hold, and can render the front camera.
World ENU, body FLU, quaternions (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from orchardnav.sim import constants as C
from orchardnav.sim.camera import FrontCamera
from orchardnav.sim.config import SimConfig
from orchardnav.sim.control import (
    ControllerMemory,
    cascaded_control,
    euler_to_quat,
    quat_to_euler,
)
from orchardnav.sim.disturbances import DisturbanceConfig, Disturbances
from orchardnav.sim.geometry import LaneView, ObstacleField, RowState, lane_view, row_state
from orchardnav.sim.scene import build_model
from orchardnav.world.conditions import FlightConditions
from orchardnav.world.spec import OrchardSpec


@dataclass(frozen=True)
class DroneState:
    """True state of the drone.

    Attributes:
        pos: (3,) world ENU, m.  vel_world: (3,) world ENU, m/s.
        rpy: (3,) roll, pitch, yaw, rad.  rate_body: (3,) body FLU angular velocity, rad/s.
        vel_body: (3,) body FLU velocity, m/s.
    """

    pos: np.ndarray
    vel_world: np.ndarray
    rpy: np.ndarray
    rate_body: np.ndarray
    vel_body: np.ndarray

    def policy_state(self) -> np.ndarray:
        """(6,) float32 [roll, pitch, body_vx, body_vy, yaw_rate, height] (``keys.STATE_NAMES``)."""
        return np.array(
            [self.rpy[0], self.rpy[1], self.vel_body[0], self.vel_body[1], self.rate_body[2], self.pos[2]],
            dtype=np.float32,
        )


class OrchardSim:
    """The quadrotor in one orchard.

    Args:
        spec: the orchard.
        cfg: flight settings.
    """

    def __init__(self, spec: OrchardSpec, cfg: SimConfig | None = None) -> None:
        self.spec = spec
        self.cfg = cfg or SimConfig()
        self.model = build_model(spec, 1.0 / self.cfg.physics_hz, math.radians(self.cfg.camera_pitch_deg))
        self.data = mujoco.MjData(self.model)
        self.field = ObstacleField(spec)
        self._body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, C.DRONE_BODY)
        self._hull = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, C.DRONE_GEOM)
        self._ground = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, C.GROUND_GEOM)
        self.landing_gear = False
        """Touching the ground is standing on it, not a collision (a vehicle on the ground, taking
        off or landing); off, every contact of the hull is one."""
        self._cameras: dict[tuple[int, int], FrontCamera] = {}
        self._memory = ControllerMemory()
        self._dist = Disturbances(DisturbanceConfig.off(), np.random.default_rng(0))
        self.lane = 0
        self.lane_y = spec.lane_center_y(0)
        self.direction = 1
        """The way the current lane is flown: +1 towards +x (every single-row flight), −1 back."""
        self.speed = FlightConditions.speed
        """Forward-speed setpoint of the current flight, body frame, m/s."""
        self.height = FlightConditions.height
        """Height setpoint of the current flight, m."""
        self.slow_to: float | None = None
        """A pilot at the sticks slowing the drone: `step` flies at most this forward speed, m/s,
        instead of ``speed``; None: the flight's speed (set by `pilot.step.SharedControl`)."""
        self.time = 0.0
        self.collided = False
        self.last_command = 0.0

    # --- flight -------------------------------------------------------------------------
    @property
    def max_time(self) -> float:
        """Time limit of a flight, s."""
        if self.cfg.max_time_s is not None:
            return self.cfg.max_time_s
        return 2.0 * (self.spec.row_length - C.START_X) / self.speed + 20.0

    @property
    def end_x(self) -> float:
        """World x where the flight counts as complete, m."""
        return self.spec.row_length + C.END_MARGIN

    def reset(
        self,
        lane: int,
        rng: np.random.Generator,
        speed: float = FlightConditions.speed,
        height: float = FlightConditions.height,
        lateral_jitter: float = 0.3,
        yaw_jitter: float = math.radians(5.0),
        direction: int = 1,
    ) -> None:
        """Put the drone at the start of flight row ``lane`` with a small random offset, moving
        forward at ``speed`` (m/s) at ``height`` (m): the setpoints the cascaded control holds.
        ``direction`` −1 starts at the row's far end, flying towards −x."""
        self.enter_lane(lane, direction)
        self.speed, self.height = float(speed), float(height)
        self.slow_to = None
        mujoco.mj_resetData(self.model, self.data)
        y = self.lane_y + rng.uniform(-lateral_jitter, lateral_jitter)
        yaw = rng.uniform(-yaw_jitter, yaw_jitter) + (0.0 if direction == 1 else math.pi)
        x = C.START_X if direction == 1 else self.spec.row_length - C.START_X
        self.data.qpos[:3] = (x, y, self.height)
        self.data.qpos[3:7] = euler_to_quat(0.0, 0.0, yaw)
        self.data.qvel[:3] = (self.speed * math.cos(yaw), self.speed * math.sin(yaw), 0.0)
        hover = C.MASS * C.GRAVITY / 4.0
        self.data.act[:] = hover
        self.data.ctrl[:] = hover
        mujoco.mj_forward(self.model, self.data)
        self._memory = ControllerMemory()
        self._dist = Disturbances(self.cfg.disturbances.for_weather(self.spec.weather), rng)
        self.time = 0.0
        self.collided = False
        self.landing_gear = False
        self.last_command = 0.0

    def enter_lane(self, lane: int, direction: int = 1) -> None:
        """Fly lane ``lane`` from now on, towards +x (``direction`` 1) or −x (−1): what the row's
        geometry and the pilot read (`lane_view`); the drone itself is not moved."""
        if direction not in (1, -1):
            raise ValueError(f"direction must be 1 or -1, got {direction}")
        self.lane_y = self.spec.lane_center_y(lane)
        self.lane, self.direction = lane, direction

    def drone_state(self) -> DroneState:
        """The true state now."""
        d = self.data
        rpy = np.array(quat_to_euler(d.qpos[3:7]))
        rot = d.xmat[self._body].reshape(3, 3)  # body → world
        vel_world = d.qvel[:3].copy()
        return DroneState(d.qpos[:3].copy(), vel_world, rpy, d.qvel[3:6].copy(), rot.T @ vel_world)

    def _touching(self) -> bool:
        d = self.data
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 == self._hull or c.geom2 == self._hull:
                if self.landing_gear and self._ground in (c.geom1, c.geom2):
                    continue
                return True
        return False

    def rest_on_ground(self) -> None:
        """Put the drone on the ground where it is, level, still and motors at hover thrust (so a
        take-off starts from rest); `landing_gear` on."""
        d = self.data
        yaw = quat_to_euler(d.qpos[3:7])[2]
        d.qpos[2] = C.COLLISION_HALF_HEIGHT
        d.qpos[3:7] = euler_to_quat(0.0, 0.0, yaw)
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        self._memory = ControllerMemory()
        self.landing_gear = True

    def step(self, command: float) -> None:
        """Fly one control tick with the yaw-rate ``command`` in [-1, 1] (clipped), holding the
        flight's forward speed (or ``slow_to``, when lower) and height."""
        if not math.isfinite(command):
            raise ValueError(f"command must be finite, got {command}")
        command = max(-1.0, min(1.0, float(command)))
        self.last_command = command
        speed = self.speed if self.slow_to is None else min(self.speed, self.slow_to)
        self.fly(command * math.radians(self.cfg.max_yaw_rate_deg), speed, 0.0, self.height)

    def fly(self, yaw_rate: float, speed: float, lateral: float, height: float) -> None:
        """Fly one control tick on explicit setpoints: ``yaw_rate`` rad/s (+ left), ``speed``
        forward and ``lateral`` sideways (+ left), m/s in the heading frame, ``height`` m.

        What an autopilot's velocity setpoint comes down to (`step` is the policy's case).
        """
        if not all(math.isfinite(v) for v in (yaw_rate, speed, lateral, height)):
            raise ValueError(f"setpoints must be finite, got {(yaw_rate, speed, lateral, height)}")
        cfg, m, d = self.cfg, self.model, self.data
        dt = 1.0 / cfg.physics_hz
        self._dist.advance(cfg.ctrl_dt)
        for _ in range(cfg.n_substeps):
            roll, pitch, yaw = quat_to_euler(d.qpos[3:7])
            vel = d.qvel[:3]
            d.ctrl[:] = cascaded_control(
                cfg.control,
                self._memory,
                dt,
                float(d.qpos[2]),
                vel,
                (roll, pitch, yaw),
                d.qvel[3:6],
                height,
                speed,
                yaw_rate,
                lateral,
            )
            d.xfrc_applied[self._body, :3] = self._dist.force_world(vel, yaw)
            mujoco.mj_step(m, d)
            if d.ncon and self._touching():
                self.collided = True
        self.time += cfg.ctrl_dt

    # --- sensing ------------------------------------------------------------------------
    def policy_state(self) -> np.ndarray:
        """(6,) float32 state handed to policies, with measurement noise."""
        return self._dist.noisy_state(self.drone_state().policy_state())

    def row_state(self) -> RowState:
        """Privileged geometry now (for the pilot and for metrics), in the lane's direction."""
        s = self.drone_state()
        return row_state(self.field, self.lane_y, s.pos, float(s.rpy[2]), self.collided, self.direction,
                         s.vel_world, float(s.rate_body[2]))

    def lane_view(self, behind: float = 2.0, ahead: float = 12.0) -> LaneView:
        """The drone and the obstacles near it as if the lane were flown towards +x (`LaneView`)."""
        s = self.drone_state()
        return lane_view(self.field, self.lane_y, s.pos, s.vel_world, float(s.rpy[2]), self.direction,
                         behind, ahead)

    def camera(self, width: int | None = None, height: int | None = None) -> FrontCamera:
        """The front camera at a resolution (made once per resolution)."""
        key = (width or self.cfg.image_width, height or self.cfg.image_height)
        if key not in self._cameras:
            self._cameras[key] = FrontCamera(self.model, *key, fog_rgb=self.spec.lighting.sky_horizon_rgb)
        return self._cameras[key]

    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """Front camera frame, uint8 (H, W, 3) RGB."""
        return self.camera(width, height).render(self.data)

    def close(self) -> None:
        """Free rendering contexts."""
        for cam in self._cameras.values():
            cam.close()
        self._cameras.clear()
