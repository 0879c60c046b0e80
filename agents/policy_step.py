"""One step of a MaskablePPO (or PPO) MLP policy on a batch of observations, without SB3's
per-step distribution objects: the behaviours, values and log-probabilities of the policy's own
``forward`` (and ``predict``), bit for bit, for less time.

On a batch of one or two observations SB3's ``forward`` is mostly overhead: each call builds
two torch ``Categorical`` distributions (MaskablePPO's, before and after masking), goes through
``nn.Module.__call__`` for every layer, and ``predict`` also switches the policy to eval mode
and back. :class:`PolicyStep` does the same tensor arithmetic in the same order, so the sampled
behaviours (from the same torch random state), the most likely ones, the values and the
log-probabilities are the policy's own (``tests/test_rollouts.py``). Used by
:class:`agents.ppo.PpoAgent` (so by every evaluation), and by the trainer's rollout collection
(``training.rollouts``) for a policy its numpy copy cannot take. A policy it does
not know how to step (other features extractors or networks than an MLP of plain layers, other
action spaces than Discrete) is stepped by its own ``forward``.
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor

MASKED_LOGIT = -1e8
"""The logit sb3-contrib's MaskableCategorical gives a masked-out behaviour."""


def _layers(net: th.nn.Module) -> list[th.nn.Module] | None:
    """The modules of an MLP to call one by one (their ``forward`` without ``__call__``'s hooks
    machinery), or None if ``net`` is not a plain ``nn.Sequential``."""
    if not isinstance(net, th.nn.Sequential):
        return None
    return list(net)


def _through(layers: list[th.nn.Module], x: th.Tensor) -> th.Tensor:
    for layer in layers:
        x = layer.forward(x)
    return x


class PolicyStep:
    """Steps ``policy`` (an SB3 actor-critic policy: MaskablePPO's, PPO's or A2C's) on batches
    of observations."""

    def __init__(self, policy) -> None:
        self.policy = policy
        extractor = getattr(policy, "mlp_extractor", None)
        self.pi_layers = _layers(getattr(extractor, "policy_net", None))
        self.vf_layers = _layers(getattr(extractor, "value_net", None))
        self.maskable = hasattr(policy, "action_dist") and hasattr(policy.action_dist, "apply_masking")
        self.supported = (isinstance(policy.action_space, spaces.Discrete)
                          and getattr(policy, "share_features_extractor", False)
                          and isinstance(getattr(policy, "features_extractor", None), FlattenExtractor)
                          and self.pi_layers is not None and self.vf_layers is not None)
        self.masked_logit = th.tensor(MASKED_LOGIT)

    def __call__(self, obs: th.Tensor, masks: np.ndarray | None = None, deterministic: bool = False,
                 values: bool = True) -> tuple[th.Tensor, th.Tensor | None, th.Tensor]:
        """The behaviours (sampled, or the most likely with ``deterministic``), values and
        log-probabilities for ``obs`` (a batch), with the behaviours ``masks`` rules out
        (one row per observation; None: all allowed) left out; with ``values=False`` the value
        network is not run and the values are None (a driver needs only the behaviours). Call
        it under ``torch.no_grad``."""
        policy = self.policy
        if not self.supported:
            if self.maskable:
                return policy(obs, deterministic=deterministic, action_masks=masks)
            return policy(obs, deterministic=deterministic)
        features = policy.extract_features(obs)
        state_values = policy.value_net.forward(_through(self.vf_layers, features)) if values else None
        logits = policy.action_net.forward(_through(self.pi_layers, features))
        logits = logits.view(-1, policy.action_space.n)
        # normalised as Categorical(logits=...) does, then masked and normalised again as
        # MaskableCategorical.apply_masking does: the distribution's own numbers
        logits = logits - logits.logsumexp(dim=-1, keepdim=True)
        if masks is not None:
            mask = th.as_tensor(masks, dtype=th.bool).reshape(logits.shape)
            logits = th.where(mask, logits, self.masked_logit.to(logits.dtype))
            logits = logits - logits.logsumexp(dim=-1, keepdim=True)
        probs = th.softmax(logits, dim=-1)
        if deterministic:
            actions = probs.argmax(dim=-1)            # Categorical.mode (ties as it breaks them)
        else:
            actions = th.multinomial(probs, 1, True).T.reshape(-1)   # Categorical.sample
        log_probs = logits.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
        return actions, state_values, log_probs
