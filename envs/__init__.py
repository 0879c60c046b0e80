"""highway-loop environments: the Gymnasium shell over the simulator and the planner.

``import envs`` registers ``HighwayLoop-v0`` with Gymnasium, and one id per scenario of the suite
(``HighwayLoop-slow-v0``, ...; ``envs/scenarios.py``). The layers are folders:
``envs/sim`` (road, traffic, world, scene, shared numeric primitives), ``envs/planning``
(behaviours, JMT, candidates, safety, the pure planner, the executor), and the shell here
(``env.py``, ``observation.py``, ``render.py``, ``config.py`` over ``schema.py``, ``units.py``).

``envs.HighwayLoopEnv`` and ``envs.EnvState`` are loaded at first use (a module ``__getattr__``,
the one import inside a function here): ``import envs`` stays free of numba and scipy, so that a
process can still choose numba's thread count after it (``training.train.limit_threads``).
"""

from gymnasium.envs.registration import register, registry

from envs.planning.behaviour import Behaviour
from envs.scenarios import register_scenarios

__all__ = ["Behaviour", "EnvState", "HighwayLoopEnv"]

if "HighwayLoop-v0" not in registry:
    register(id="HighwayLoop-v0", entry_point="envs.env:HighwayLoopEnv", disable_env_checker=False)
register_scenarios()  # HighwayLoop-<name>-v<version>, one id per scenario of configs/scenarios.yaml


def __getattr__(name: str) -> object:  # the env class, without importing the whole stack at package import
    if name in ("HighwayLoopEnv", "EnvState"):
        from envs import env
        return getattr(env, name)
    raise AttributeError(name)
