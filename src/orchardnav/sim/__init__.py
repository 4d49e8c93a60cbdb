"""MuJoCo quadrotor in a procedural orchard: dynamics, cascaded control, camera, Gymnasium env."""

from gymnasium.envs.registration import register, registry

from orchardnav.sim.disturbances import DisturbanceConfig
from orchardnav.sim.flight import OrchardSim, SimConfig

ENV_ID = "orchardnav/OrchardRow-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="orchardnav.sim.env:OrchardRowEnv")

__all__ = ["ENV_ID", "DisturbanceConfig", "OrchardSim", "SimConfig"]
