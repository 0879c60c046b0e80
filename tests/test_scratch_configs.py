"""The from-scratch rows of the results train what the warm-start recipe trains, with no teacher."""

from __future__ import annotations

from pathlib import Path

import pytest

from recipe_history import previous_env
from training.train import resolve_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name, algo", [("scratch_maskable_ppo", "maskable_ppo"), ("scratch_ppo", "ppo")])
def test_a_from_scratch_config_is_the_recipe_without_its_teacher(name: str, algo: str) -> None:
    recipe = resolve_config(config_file=str(ROOT / "configs" / "imitation.yaml"))
    scratch = resolve_config(config_file=str(ROOT / "configs" / f"{name}.yaml"))
    assert scratch["algo"] == algo
    assert scratch.get("imitation") is None                      # no teacher, no cloning
    assert scratch["mixture"] == recipe["mixture"]                                     # the same tasks
    assert scratch["env"] == previous_env(recipe)   # the same reward, but for the lane-change charge raised since
    assert scratch["training"]["eval_seed"] == recipe["training"]["eval_seed"]         # validation seeds only
    assert scratch["training"]["eval_episodes"] == len(recipe["mixture"]["scenarios"])
    # as many steps of RL as the recipe fine-tunes for, with the default job's exploration
    assert scratch["training"]["timesteps"] == recipe["training"]["timesteps"]
    assert scratch["hyperparameters"]["ent_coef"] > recipe["hyperparameters"]["ent_coef"]
    assert scratch["hyperparameters"]["policy_kwargs"] == recipe["hyperparameters"]["policy_kwargs"]
