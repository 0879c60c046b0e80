"""MaskablePPO with a leaner rollout collection: the same algorithm, for less of the trainer's time.

sb3-contrib's ``collect_rollouts`` spends about 0.4 ms a step of 2 envs beside the envs
themselves, as long as an env step: the policy's torch forward on a batch of two, its two
``Categorical`` distributions, the masks asked of the vector env and stacked. Between the env
steps the CPU's caches hold the simulator, not torch, and every one of the forward's twenty-odd
torch calls pays for that: 0.3 ms a step in the trainer, against 0.1 ms in a tight loop.

:class:`MaskablePPO` here replaces that loop only. At each rollout's start it copies the policy's
MLP into numpy (:class:`RolloutPolicy`, the weights do not change until the next update) and
steps that: the same network and the same masked distribution, in a few numpy calls (about
0.09 ms a step in the trainer). The behaviours are drawn by inverse CDF from a numpy generator
seeded with the run's seed, so a seeded run is the same run every time, but not sb3-contrib's
(its draws come from torch's generator, and its float32 sums are torch's); values and
log-probabilities agree with the policy's own to float32 rounding (``tests/test_rollouts.py``),
which is all PPO's update needs of them. The masks come straight from
``training.vec_envs.ActionMasksFromInfo``. The rollout buffer, the time-limit bootstrap, the
callbacks and the gradient updates are sb3-contrib's. A policy :class:`RolloutPolicy` cannot copy
(another features extractor or network than an MLP of linear layers and the configs'
activations) is stepped in torch by :class:`agents.policy_step.PolicyStep`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import sb3_contrib
import torch as th
from gymnasium import spaces
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import VecEnv

from agents.policy_step import MASKED_LOGIT, PolicyStep
from training.vec_envs import ActionMasksFromInfo


def _activation(module: th.nn.Module) -> Callable[[np.ndarray], np.ndarray] | None:
    """The numpy twin of one of the configs' activations (training.train.ACTIVATIONS), or None."""
    if isinstance(module, th.nn.Tanh):
        return np.tanh
    if isinstance(module, th.nn.ReLU):
        return lambda x: np.maximum(x, 0)
    if isinstance(module, th.nn.ELU):
        alpha = np.float32(module.alpha)
        return lambda x: np.where(x > 0, x, alpha * np.expm1(np.minimum(x, 0)))
    if isinstance(module, th.nn.LeakyReLU):
        slope = np.float32(module.negative_slope)
        return lambda x: np.where(x >= 0, x, x * slope)
    return None


def _numpy_mlp(net: th.nn.Module, head: th.nn.Linear) -> list | None:
    """``net`` (an ``nn.Sequential`` of linear layers and activations) then ``head`` as a list of
    ``(weight.T, bias)`` pairs and activation functions, in float32; None for anything else."""
    if not isinstance(net, th.nn.Sequential):
        return None
    layers = []
    for module in [*net, head]:
        if isinstance(module, th.nn.Linear):
            layers.append((module.weight.detach().numpy().T.copy(), module.bias.detach().numpy().copy()))
        else:
            function = _activation(module)
            if function is None:
                return None
            layers.append(function)
    return layers


def _through(layers: list, x: np.ndarray) -> np.ndarray:
    for layer in layers:
        x = layer(x) if callable(layer) else x @ layer[0] + layer[1]
    return x


class RolloutPolicy:
    """A snapshot of a MaskablePPO MLP policy in numpy, to step during one rollout.

    ``RolloutPolicy.of(policy)`` is None when the policy is not an MLP on flattened observations
    with a discrete action space.
    """

    def __init__(self, pi_layers: list, vf_layers: list) -> None:
        self.pi_layers, self.vf_layers = pi_layers, vf_layers

    @classmethod
    def of(cls, policy) -> RolloutPolicy | None:
        extractor = getattr(policy, "mlp_extractor", None)
        if not (isinstance(policy.action_space, spaces.Discrete) and extractor is not None
                and getattr(policy, "share_features_extractor", False)
                and isinstance(getattr(policy, "features_extractor", None), FlattenExtractor)
                and isinstance(getattr(policy, "observation_space", None), spaces.Box)):
            return None
        pi = _numpy_mlp(extractor.policy_net, policy.action_net)
        vf = _numpy_mlp(extractor.value_net, policy.value_net)
        return None if pi is None or vf is None else cls(pi, vf)

    def __call__(self, obs: np.ndarray, masks: np.ndarray | None,
                 uniforms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Behaviours drawn with ``uniforms`` (one in [0, 1) per observation) from the policy's
        distribution with ``masks`` applied, the values (one column) and the log-probabilities
        of the drawn behaviours, for the batch ``obs``."""
        x = np.asarray(obs, dtype=np.float32).reshape(len(obs), -1)
        values = _through(self.vf_layers, x)
        logits = _through(self.pi_layers, x)
        if masks is not None:
            logits = np.where(masks, logits, np.float32(MASKED_LOGIT))
        shifted = logits - logits.max(axis=1, keepdims=True)
        weights = np.exp(shifted)                       # a masked behaviour's weight is exactly 0
        cumulative = np.cumsum(weights, axis=1)
        total = cumulative[:, -1:]
        # the first behaviour whose cumulative weight passes u * total: never one of weight 0
        actions = (cumulative <= uniforms[:, None] * total).sum(axis=1)
        rows = np.arange(len(actions))
        log_probs = shifted[rows, actions] - np.log(total[:, 0])
        return actions.astype(np.int64), values, log_probs.astype(np.float32)


def _masks(env: VecEnv) -> np.ndarray:
    """The masks of the vector env's latest observations: those ActionMasksFromInfo keeps (no
    call into the envs, no stacking), else asked of the envs."""
    if isinstance(env, ActionMasksFromInfo) and env.masks is not None:
        return env.masks
    return get_action_masks(env)


class MaskablePPO(sb3_contrib.MaskablePPO):
    """sb3-contrib's MaskablePPO whose :meth:`collect_rollouts` steps a numpy copy of the
    policy (:class:`RolloutPolicy`) drawing from its own generator (seeded with ``seed``)."""

    _rollout_rng: np.random.Generator | None = None

    def collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer, n_rollout_steps: int,
                         use_masking: bool = True) -> bool:
        assert self._last_obs is not None, "No previous observation was provided"
        if use_masking and not is_masking_supported(env):
            raise ValueError("Environment does not support action masking. Consider using ActionMasker wrapper")
        self.policy.set_training_mode(False)
        if self._rollout_rng is None:
            self._rollout_rng = np.random.default_rng(self.seed)
        rollout_policy = RolloutPolicy.of(self.policy)
        torch_step = PolicyStep(self.policy) if rollout_policy is None else None
        n_steps = 0
        action_masks = None
        rollout_buffer.reset()
        callback.on_rollout_start()
        discrete = isinstance(self.action_space, spaces.Discrete)
        while n_steps < n_rollout_steps:
            if use_masking:
                action_masks = _masks(env)
            if rollout_policy is not None:
                actions, values, log_probs = rollout_policy(self._last_obs, action_masks,
                                                            self._rollout_rng.random(env.num_envs))
                values, log_probs = th.from_numpy(values), th.from_numpy(log_probs)
            else:
                with th.no_grad():
                    actions, values, log_probs = torch_step(th.as_tensor(self._last_obs, device=self.device),
                                                            action_masks)
                actions = actions.numpy()
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            if discrete:
                actions = actions.reshape(-1, 1)
            for idx in np.flatnonzero(dones):   # a time limit's end: bootstrap with the value (SB3 #633)
                if infos[idx].get("terminal_observation") is not None and infos[idx].get("TimeLimit.truncated", False):
                    terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    with th.no_grad():
                        terminal_value = self.policy.predict_values(terminal_obs)[0]
                    rewards[idx] += self.gamma * terminal_value
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs,
                               action_masks=action_masks)
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.no_grad():
            values = self.policy.predict_values(th.as_tensor(new_obs, device=self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.on_rollout_end()
        return True
