"""The teacher kept in view while PPO fine-tunes a cloned policy: an imitation anchor.

Fine-tuning on the reward alone lets a cloned student drift from the teacher where the reward
says little: where one decision, rare in the mixture, decides a task (leave the fast lane before
an exit behind a closure), and where a lane change buys a little speed at the cost of the comfort
and courtesy that the benchmark scores and the reward does not. The anchor interleaves the two
objectives, as demonstration-augmented policy gradients do (Rajeswaran et al., 2018): after every
PPO update, ``anchor_steps`` minibatches of the cloning loss on the run's demonstrations (the
teacher's choices, :func:`training.imitation.choice_loss`, and what the filter refused,
:func:`training.imitation.let_through`), with an optimiser of their own at PPO's learning rate.
The next rollout is then collected by the anchored policy, so PPO's ratios stay those of the
policy that acted.

``imitation.anchor_steps: 0`` (the default) leaves fine-tuning as it was.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from training.imitation import (Demonstrations, choice_loss, let_through, policy_forward, refusals_and_weights,
                                takes_masks)


def anchor_callback(demos: Demonstrations, im: Mapping[str, Any], seed: int):
    """An SB3 callback that takes ``im["anchor_steps"]`` cloning steps on ``demos`` after every
    PPO update (minibatches of ``im["batch_size"]`` rows, ``im["change_weight"]`` and
    ``im["refusal_weight"]`` as in the warm start); it logs ``anchor/loss``."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    obs, masks = torch.as_tensor(demos.obs), torch.as_tensor(demos.masks)
    actions = torch.as_tensor(demos.actions)
    refused, weights = refusals_and_weights(demos, im["change_weight"])
    steps, batch, refusal_weight = int(im["anchor_steps"]), int(im["batch_size"]), float(im["refusal_weight"])

    class Anchor(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rng = np.random.default_rng(seed)
            self.updated = False      # a PPO update has run since the last anchor steps
            self.optimiser = None

        def _on_training_start(self) -> None:
            policy = self.model.policy
            self.masked = takes_masks(policy)
            self.optimiser = torch.optim.Adam(policy.parameters(), lr=float(self.model.lr_schedule(1.0)))

        def _on_rollout_end(self) -> None:
            self.updated = True       # train() runs next

        def _on_rollout_start(self) -> None:
            if not (self.updated and steps):
                return
            self.updated = False
            policy = self.model.policy
            policy.set_training_mode(True)
            total = 0.0
            for _ in range(steps):
                rows = torch.as_tensor(self.rng.integers(0, len(actions), size=batch))
                log_probs, _ = policy_forward(policy, self.masked, obs[rows], masks[rows])
                loss = choice_loss(log_probs, actions[rows], weights[rows])
                if refusal_weight:
                    loss = loss - refusal_weight * let_through(log_probs, refused[rows])
                self.optimiser.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), float(self.model.max_grad_norm))
                self.optimiser.step()
                total += loss.item()
            policy.set_training_mode(False)
            self.logger.record("anchor/loss", total / steps)

        def _on_step(self) -> bool:
            return True

    return Anchor()

