"""highway-loop environments: the Gymnasium shell over the simulator and the planner.

``import envs`` registers ``HighwayLoop-v0`` with Gymnasium, and one id per scenario of the suite
(``HighwayLoop-slow-v0``, ...; ``envs/scenarios.py``). The layers are folders:
``envs/sim`` (road, traffic, world, scene, shared numeric primitives), ``envs/planning``
(behaviours, JMT, candidates, safety, the pure planner, the executor), and the shell here
(``env.py``, ``observation.py``, ``render.py``, ``config.py`` over ``schema.py``, ``units.py``).

The env class lives in ``envs.env`` (``from envs.env import HighwayLoopEnv, EnvState``) and the
ids name it as a string, Gymnasium's way: ``import envs`` stays free of numba and scipy until an
env is made, so that a process can still choose numba's thread count after it
(``training.processes.limit_threads``).
"""

from gymnasium.envs.registration import register, registry

from envs.planning.behaviour import Behaviour
from envs.scenarios import register_scenarios

__all__ = ["Behaviour"]

if "HighwayLoop-v0" not in registry:
    register(id="HighwayLoop-v0", entry_point="envs.env:HighwayLoopEnv", disable_env_checker=False)
register_scenarios()  # HighwayLoop-<name>-v<version>, one id per scenario of configs/scenarios.yaml
