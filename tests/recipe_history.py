"""What the recipe (configs/imitation.yaml) was when the shipped baseline rows were trained: their
configs keep those settings, so that each reproduces its own policy in models/."""

from __future__ import annotations

PREVIOUS_DEMONSTRATIONS = {"teacher_config": {"horizon": 15.0}, "dagger_rounds": 2, "dagger_episodes": 80,
                           "dagger_beta_decay": 0.6}
"""The recipe's imitation keys before its teacher's confirmations were cut and its DAgger rounds grew."""


def previous_env(recipe: dict) -> dict:
    """The recipe's env section before it charged a lane change more than the env's default."""
    reward = {k: v for k, v in recipe["env"]["reward"].items() if k != "lane_change"}
    return {**recipe["env"], "reward": reward}
