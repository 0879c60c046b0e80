"""highway-loop environments: the road, the traffic, the world, the executor and HighwayLoop-v0.

``import envs`` registers ``HighwayLoop-v0`` with Gymnasium.
"""

from gymnasium.envs.registration import register, registry

from envs.planning.behaviour import Behaviour

__all__ = ["Behaviour", "HighwayLoopEnv"]

if "HighwayLoop-v0" not in registry:
    register(id="HighwayLoop-v0", entry_point="envs.env:HighwayLoopEnv", disable_env_checker=False)


def __getattr__(name):  # the env class, without importing the whole stack at package import
    if name == "HighwayLoopEnv":
        from envs.env import HighwayLoopEnv
        return HighwayLoopEnv
    raise AttributeError(name)
