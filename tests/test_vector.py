"""HighwayLoop-v0 in Gymnasium's vector envs (sync and async): episodes end and autoreset, the
per-env infos merge, the same seed gives the same vector rollout, and every env of a vector env
drives exactly the episode a single env drives with the same seed and actions."""

from __future__ import annotations

import enum
from collections.abc import Mapping

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

import envs  # noqa: F401  (registers HighwayLoop-v0)
from envs.vector import PerEnvDict

SHORT = {"traffic": "light", "time_limit": 3.0}   # 3 steps an episode: ends come quickly
STEPS = 8                                          # two episode ends and their autoresets


def actions(n_envs: int, steps: int = STEPS, seed: int = 5) -> np.ndarray:
    """A fixed sequence of random behaviours, one row per step."""
    return np.random.default_rng(seed).integers(0, 5, size=(steps, n_envs))


def vector(mode: str, configs: list[dict], autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP):
    """A vector env of ``gym.make`` thunks, one config each."""
    cls = SyncVectorEnv if mode == "sync" else AsyncVectorEnv
    return cls([(lambda c=c: gym.make("HighwayLoop-v0", config=c)) for c in configs], autoreset_mode=autoreset_mode)


def rollout(envs_, acts: np.ndarray, seed: int) -> list[tuple]:
    """reset(seed) then one vector step per row of ``acts``: everything the vector env returned."""
    seen = [envs_.reset(seed=seed)]
    for a in acts:
        seen.append(envs_.step(a))
    envs_.close()
    return seen


def single_rollout(config: dict, acts: np.ndarray, seed: int) -> list[tuple]:
    """What a vector env's env does in NEXT_STEP autoreset: after an episode's end the next step
    ignores its action and resets (unseeded: the env's generator draws the next traffic)."""
    env = gym.make("HighwayLoop-v0", config=config)
    seen, done = [env.reset(seed=seed)], False
    for a in acts:
        if done:
            obs, info = env.reset()
            seen.append((obs, 0.0, False, False, info))
            done = False
        else:
            seen.append(env.step(int(a)))
            done = seen[-1][2] or seen[-1][3]
    env.close()
    return seen


def env_info(infos: dict, i: int) -> dict:
    """Env ``i``'s info out of a merged vector info (the keys whose ``_key`` mask has ``i``)."""
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or not infos[f"_{key}"][i]:
            continue
        out[key] = env_info(value, i) if isinstance(value, dict) else value[i]
    return out


def assert_equal(a, b, where: str = "info") -> None:
    """Equal bit for bit through mappings, sequences and arrays; a float array's NaN stands for
    None (the merge of a float in one env and None in another); numpy scalars equal Python ones."""
    if isinstance(a, Mapping):
        assert isinstance(b, Mapping) and set(a) == set(b), f"{where}: keys {sorted(a, key=str)} vs {sorted(b, key=str)}"
        for key in a:
            assert_equal(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (tuple, list)) or isinstance(a, np.ndarray) and a.dtype == object:
        assert type(b) is type(a) and len(a) == len(b), f"{where}: {a!r} vs {b!r}"
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_equal(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray) and a.dtype != object:
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{where}: arrays differ"
    elif a is None or b is None:
        assert (a is None or np.isnan(a)) and (b is None or np.isnan(b)), f"{where}: {a!r} vs {b!r}"
    else:
        assert a == b and np.asarray(a).dtype.kind == np.asarray(b).dtype.kind, f"{where}: {a!r} vs {b!r}"
        if isinstance(a, enum.Enum) or isinstance(b, enum.Enum):
            assert a is b, where


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("record_trace", [False, True])
def test_make_vec_runs_through_episode_ends_with_merged_infos(mode, record_trace):
    n = 3 if mode == "sync" else 2
    single = gym.make("HighwayLoop-v0", config={**SHORT, "record_trace": record_trace})
    keys = set(single.reset(seed=0)[1])
    envs_ = gym.make_vec("HighwayLoop-v0", num_envs=n, vectorization_mode=mode,
                         config={**SHORT, "record_trace": record_trace})
    assert envs_.num_envs == n and envs_.single_observation_space == single.observation_space
    obs, infos = envs_.reset(seed=0)
    assert obs.shape == (n, *single.observation_space.shape) and obs.dtype == single.observation_space.dtype
    ended, ends = np.zeros(n, dtype=bool), 0
    for a in actions(n):
        after_end = ended
        obs, reward, terminated, truncated, infos = envs_.step(a)
        assert obs.shape == (n, *single.observation_space.shape) and np.all(np.isfinite(obs))
        assert reward.shape == terminated.shape == truncated.shape == (n,) and reward.dtype == np.float64
        assert set(k for k in infos if not k.startswith("_")) == keys
        assert all(infos[f"_{k}"].all() for k in keys)
        assert infos["speed"].shape == (n,) and infos["speed"].dtype == np.float64
        assert infos["action_mask"].shape == (n, 5) and infos["action_mask"].dtype == bool
        assert infos["rewards"]["progress"].shape == (n,)
        for i in range(n):
            assert isinstance(infos["scene"][i], PerEnvDict) and set(infos["scene"][i]) == {-1, 0, 1}
            if record_trace:  # a reset drove nothing; a step its 50 ticks (fewer at a collision)
                ticks = len(infos["trace"][i]["t"])
                assert ticks == 0 if infos["time"][i] == 0.0 else 0 < ticks <= 50
                assert infos["trace"][i]["others"]["x"].shape[0] == ticks
        # the step after an episode's end resets that env (NEXT_STEP autoreset): reward 0, time 0
        assert np.all(infos["time"][after_end] == 0.0) and np.all(reward[after_end] == 0.0)
        assert not np.any((terminated | truncated)[after_end])
        assert np.all(infos["termination_reason"][truncated] == "time limit")
        ended = terminated | truncated
        ends += int(ended.sum())
    envs_.close()
    single.close()
    assert ends == 2 * n  # every env: 3 steps, the reset, 3 steps, the reset


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_same_seed_same_vector_rollout(mode):
    configs = [{**SHORT, "record_trace": True}, {**SHORT, "record_trace": True, "time_limit": 4.0}]
    first, second = (rollout(vector(mode, configs), actions(2), seed=11) for _ in range(2))
    for k, (a, b) in enumerate(zip(first, second, strict=True)):
        assert_equal(list(a), list(b), f"step {k}")
    other = rollout(vector(mode, configs), actions(2), seed=12)
    assert not np.array_equal(first[1][0], other[1][0])  # another seed, another traffic


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_each_env_of_a_vector_env_drives_what_a_single_env_drives(mode):
    # episodes of 3, 4 and 5 steps: the ends fall on different steps, so a merged info mixes
    # an env's reset info (an empty trace) with the others' step infos
    configs = [{**SHORT, "record_trace": True, "time_limit": t} for t in (3.0, 4.0, 5.0)][: 3 if mode == "sync" else 2]
    acts, seed = actions(len(configs), steps=11), 21
    seen = rollout(vector(mode, configs), acts, seed)
    ends = 0
    for i, config in enumerate(configs):
        alone = single_rollout(config, acts[:, i], seed + i)  # the vector env seeds env i with seed + i
        for k, (vec, one) in enumerate(zip(seen, alone, strict=True)):
            where = f"env {i} step {k}"
            assert np.array_equal(vec[0][i], one[0]), f"{where}: observation"
            assert_equal(env_info(vec[-1], i), one[-1], f"{where}: info")
            if k > 0:
                assert (vec[1][i], vec[2][i], vec[3][i]) == one[1:4], f"{where}: reward, terminated, truncated"
                ends += bool(one[2] or one[3])
    assert ends >= 2 * len(configs)


def test_same_step_autoreset_keeps_the_final_info_whole():
    configs = [{**SHORT, "record_trace": True}, {**SHORT, "record_trace": True, "time_limit": 4.0}]
    envs_ = vector("sync", configs, AutoresetMode.SAME_STEP)
    envs_.reset(seed=3)
    for a in actions(2, steps=3):
        _, _, terminated, truncated, infos = envs_.step(a)
    envs_.close()
    assert list(truncated) == [True, False]
    assert list(infos["_final_info"]) == [True, False]
    final = env_info(infos["final_info"], 0)
    assert final["termination_reason"] == "time limit" and len(final["trace"]["t"]) == 50
    assert infos["time"][0] == 0.0 and len(infos["trace"][0]["t"]) == 0  # env 0 already reset
    assert infos["time"][1] == pytest.approx(3.0) and len(infos["trace"][1]["t"]) == 50


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_action_masks_reachable_through_the_vector_env(mode):
    envs_ = vector(mode, [SHORT, SHORT])
    _, infos = envs_.reset(seed=0)
    for a in actions(2, steps=4):
        masks = np.stack(envs_.call("action_masks"))
        assert masks.shape == (2, 5) and masks.dtype == bool
        assert np.array_equal(masks, infos["action_mask"])  # the info's mask is the one for the next step
        _, _, _, _, infos = envs_.step(a)
    envs_.close()


def test_per_env_dict_reads_and_pickles_like_the_dict_it_wraps():
    import copy
    import pickle
    data = {-1: {"leader": None}, 0: {"leader": {"gap": 12.5}}, "t": np.arange(3.0)}
    wrapped = PerEnvDict(data)
    assert not isinstance(wrapped, dict) and wrapped.data is data
    assert wrapped[0]["leader"]["gap"] == 12.5 and wrapped.get(-1) == {"leader": None} and set(wrapped) == set(data)
    for twin in (pickle.loads(pickle.dumps(wrapped)), copy.deepcopy(wrapped)):
        assert type(twin) is PerEnvDict and twin.data is not data
        assert_equal(twin, wrapped)
    plain = dict(wrapped)
    assert type(plain) is dict and all(plain[k] is data[k] for k in data)
