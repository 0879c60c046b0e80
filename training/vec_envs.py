"""The vector of training envs' action masks, read from what the envs already return.

MaskablePPO asks its vector env for ``env_method("action_masks")`` before every step; over a
SubprocVecEnv that is one more round trip to every worker process per step (as costly as the
step's own under load: each wakes a process). HighwayLoop-v0 already returns the mask of every
observation in ``info["action_mask"]`` (of ``reset`` and of ``step``), so
:class:`ActionMasksFromInfo` keeps the masks of the latest observations and answers that call
from them: the same masks, with no message to the workers. Importing this module imports
stable-baselines3 (and torch).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

MASK_METHOD = "action_masks"
"""The env method MaskablePPO calls for the masks (sb3-contrib's convention)."""
MASK_KEY = "action_mask"
"""The ``info`` key holding the mask of the observation returned with it."""


def masks_of(infos: Sequence[dict[str, Any]]) -> np.ndarray | None:
    """The masks in ``infos``, one row per env; None unless every info holds one."""
    if not all(MASK_KEY in info for info in infos):
        return None
    return np.stack([np.asarray(info[MASK_KEY], dtype=bool) for info in infos])


class ActionMasksFromInfo(VecEnvWrapper):
    """A vector env whose ``env_method("action_masks")`` answers from the masks its envs returned
    with their latest observations (``info["action_mask"]``; after an episode's end, the info of
    the automatic reset), with no call into the envs. Envs whose info has no mask are asked
    as before. Everything else passes through to ``venv``.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.masks: np.ndarray | None = None

    def reset(self):
        obs = self.venv.reset()
        self.masks = masks_of(self.venv.reset_infos)
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        # a finished env was reset: its next observation is the reset's, and so is its mask
        latest = [reset if done else info for done, info, reset in zip(dones, infos, self.venv.reset_infos)]
        self.masks = masks_of(latest)
        return obs, rewards, dones, infos

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        if method_name == MASK_METHOD and self.masks is not None and not method_args and not method_kwargs:
            return list(self.masks[self._get_indices(indices)])
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)
