"""orchardnav: vision-based quadrotor navigation in orchard rows by intervention-based imitation.

Importing the package registers its Gymnasium env, so ``gymnasium.make(orchardnav.ENV_ID)`` works
after ``import orchardnav``; without that import, name the module in the id:
``gymnasium.make("orchardnav:orchardnav/OrchardRow-v0")``. (Gymnasium 1.0 removed the
``gymnasium.envs`` entry-point plugins, so an installed package is not registered on its own.)
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "orchardnav/OrchardRow-v0"
"""The orchard-row env's id: `orchardnav.sim.env.OrchardRowEnv`."""


def register_envs() -> None:
    """Register orchardnav's envs with Gymnasium; idempotent.

    Cheap: the entry point names the env's module as a string, so neither MuJoCo nor the
    simulator is imported until an env is made.
    """
    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="orchardnav.sim.env:OrchardRowEnv")


register_envs()
