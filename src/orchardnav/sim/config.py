"""`SimConfig`: how the simulated drone and camera work (rates, camera, limits, disturbances, gains).

Kept apart from the simulator so that configs and CLI flags are read without loading MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from orchardnav.keys import MAX_YAW_RATE_DEG
from orchardnav.sim.control import ControlConfig
from orchardnav.sim.disturbances import DisturbanceConfig


@dataclass(frozen=True)
class SimConfig:
    """How the simulated drone and its camera work (the same for every flight of a batch).

    What varies from flight to flight, the speed and height setpoints included, is a
    `world.FlightConditions`.
    """

    ctrl_hz: float = 30.0
    """Control tick rate: camera frame and command, Hz (the paper's 30 Hz; 15 Hz selectable)."""
    physics_hz: float = 240.0
    """Physics rate, Hz; must be a whole multiple of ``ctrl_hz``."""
    image_width: int = 128
    """Camera image width, pixels."""
    image_height: int = 128
    """Camera image height, pixels."""
    camera_pitch_deg: float = 5.0
    """Downward tilt of the front camera, degrees."""
    max_time_s: float | None = None
    """Time limit of a flight, s; None: twice the time to fly the row at the speed setpoint, plus 20 s."""
    max_yaw_rate_deg: float = MAX_YAW_RATE_DEG
    """Yaw rate at command ±1, deg/s."""
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    """Wind, imbalance, state noise."""
    control: ControlConfig = field(default_factory=ControlConfig)
    """Cascaded controller gains."""

    def __post_init__(self) -> None:
        if self.ctrl_hz <= 0 or self.physics_hz <= 0:
            raise ValueError(f"rates must be > 0, got ctrl_hz={self.ctrl_hz}, physics_hz={self.physics_hz}")
        ratio = self.physics_hz / self.ctrl_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a whole multiple of ctrl_hz ({self.ctrl_hz})"
            )
        if self.physics_hz < 200:
            raise ValueError(f"physics_hz must be ≥ 200, got {self.physics_hz}")
        if self.max_time_s is not None and self.max_time_s <= 0:
            raise ValueError(f"max_time_s must be > 0, got {self.max_time_s}")
        if not 0 < self.max_yaw_rate_deg <= 180:
            raise ValueError(f"max_yaw_rate_deg must be in (0, 180], got {self.max_yaw_rate_deg}")

    @property
    def n_substeps(self) -> int:
        """Physics steps per control tick."""
        return round(self.physics_hz / self.ctrl_hz)

    @property
    def ctrl_dt(self) -> float:
        """Control period, s."""
        return 1.0 / self.ctrl_hz
