"""A copy of the env is the env: deepcopy, pickle and get_state / set_state continue bit for bit.

Search-based drivers, tree-search planners, Ray workers and ``SubprocVecEnv`` users copy, pickle
or snapshot the env and step the copy. Every test here steps the original and its copies side by
side (each drawing its own random actions from its own action space) and compares everything a
step returns: observation, reward, the end flags and every entry of ``info``, the per-tick trace
included. The drivers are copied mid-episode and fed what the original was fed.
"""

from __future__ import annotations

import copy
import enum
import os
import pickle
import subprocess
import sys
import textwrap
from collections.abc import Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
from envs.env import EnvState, HighwayLoopEnv
from envs.sim.road import Road, load_road, road_from_recipe, write_udacity_map

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "maskable_ppo_medium.zip"
HEAVY = {"traffic": "heavy", "record_trace": True}


def pickled(obj):
    return pickle.loads(pickle.dumps(obj))


def make(**config) -> gym.Env:
    return gym.make("HighwayLoop-v0", config={**HEAVY, **config})


def assert_same(a, b, where: str = "step") -> None:
    """Equal bit for bit, recursively through mappings, tuples and arrays (NaN equals NaN)."""
    if isinstance(a, Mapping):  # info dicts, and the scene and trace (envs.vector.PerEnvDict)
        assert type(b) is type(a) and a.keys() == b.keys(), f"{where}: keys {sorted(a)} vs {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), f"{where}: {a!r} vs {b!r}"
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{where}: arrays differ"
    elif isinstance(a, float) and isinstance(b, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} vs {b!r}"
        if isinstance(a, enum.Enum):
            assert a is b, where


def step_random(env: gym.Env) -> tuple:
    """One step with an action drawn from the env's own action space; reset (unseeded: the
    env's generator draws the next traffic) at the end of an episode. Returns what was seen."""
    action = int(env.action_space.sample())
    obs, reward, terminated, truncated, info = env.step(action)
    seen = (action, obs, reward, terminated, truncated, info)
    if terminated or truncated:
        seen += env.reset()
    return seen


def into_manoeuvre(env: gym.Env, steps: int = 200) -> None:
    """Step randomly until the ego is in a lane change (the hardest moment to copy)."""
    for _ in range(steps):
        step_random(env)
        if env.unwrapped.executor.in_manoeuvre:
            return
    raise AssertionError("no lane change began")


# --- deepcopy and pickle of the env -------------------------------------------------------------

def test_copies_of_the_env_run_1000_steps_like_the_original():
    """The target: deepcopy (of the wrapper stack and of the unwrapped env) and pickle (of both)
    taken mid-lane-change in heavy traffic, then 1,000 steps of random actions, episodes ending
    and restarting on the env's own generator: every step the same, bit for bit."""
    original = make()
    original.reset(seed=0)
    original.action_space.seed(1)
    into_manoeuvre(original)
    copies = {"deepcopy": copy.deepcopy(original), "deepcopy unwrapped": copy.deepcopy(original.unwrapped),
              "pickle": pickled(original), "pickle unwrapped": pickled(original.unwrapped)}
    resets = 0
    for k in range(1000):
        seen = step_random(original)
        resets += len(seen) > 6
        for name, twin in copies.items():
            assert_same(seen, step_random(twin), f"{name}, step {k}")
    assert resets >= 2  # episodes ended and the traffic was drawn again from the copied generator
    for twin in copies.values():
        assert twin.unwrapped.road is original.unwrapped.road


def test_a_copy_is_independent_of_the_original():
    env = make()
    env.reset(seed=3)
    for _ in range(5):
        env.step(0)
    before = copy.deepcopy(env.unwrapped)
    twin = copy.deepcopy(env.unwrapped)
    for _ in range(20):
        twin.step(1)
    assert twin.world.time > env.unwrapped.world.time
    assert_same(env.unwrapped.world.pending(), before.world.pending())
    assert_same(env.unwrapped.world.traffic.s, before.world.traffic.s)
    assert_same(env.unwrapped.step(0), before.step(0))  # stepping the copy left the original alone


def test_copies_share_the_road_and_what_never_changes():
    env = make()
    env.reset(seed=0)
    u = env.unwrapped
    for twin in (copy.deepcopy(u), copy.deepcopy(env).unwrapped, pickled(u)):
        assert twin.road is u.road and twin.world.road is u.road and twin.world.traffic.road is u.road
        assert twin.executor.planner.road is u.road
    twin = copy.deepcopy(u)
    assert twin.executor.planner is u.executor.planner  # a pure function of road and config
    assert np.shares_memory(twin.executor.planner.pieces.cx, u.road.pieces.cx)
    assert twin.world.traffic.geometry is u.world.traffic.geometry
    assert twin.world is not u.world and twin.world.traffic.cars.s is not u.world.traffic.cars.s
    assert twin.config == u.config and twin.config is not u.config
    # pickle writes the road's recipe, not its tables
    tables = sum(a.nbytes for a in (*u.road.pieces[:2], u.road.kappa_grid))
    assert len(pickle.dumps(u.road)) < 0.05 * tables
    unpickled = pickled(u)
    assert np.shares_memory(unpickled.executor.planner.pieces.cx, u.road.pieces.cx)


def test_a_pickled_env_continues_in_another_process_that_rebuilds_the_road():
    """What SubprocVecEnv and Ray workers do: the road is rebuilt from its recipe there."""
    env = make()
    env.reset(seed=5)
    env.action_space.seed(2)
    into_manoeuvre(env)
    payload = pickle.dumps(env)
    script = textwrap.dedent("""
        import pickle, sys, warnings
        warnings.simplefilter("error", RuntimeWarning)   # a road that differs in its last bits fails
        env = pickle.loads(sys.stdin.buffer.read())
        out = []
        for _ in range(60):
            action = int(env.action_space.sample())
            obs, reward, terminated, truncated, info = env.step(action)
            out.append((action, obs, reward, terminated, truncated, info))
            if terminated or truncated:
                break
        sys.stdout.buffer.write(pickle.dumps(out))
    """)
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", script], input=payload, capture_output=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=path))
    assert proc.returncode == 0, proc.stderr.decode()
    theirs = pickle.loads(proc.stdout)
    assert len(theirs) > 10
    for k, seen in enumerate(theirs):  # the original, stepped here, went the same way
        action = int(env.action_space.sample())
        assert_same(seen, (action, *env.step(action)), f"step {k}")


def test_the_road_survives_pickle_by_recipe():
    road = load_road("default")
    assert pickled(road) is road and copy.deepcopy(road) is road and copy.copy(road) is road
    rebuilt = Road(road.recipe.waypoints, lanes=road.lanes, lane_width=road.lane_width, step=road.recipe.step,
                   name=road.name)  # what an unpickling process without the road builds
    assert rebuilt is not road and rebuilt.recipe_key == road.recipe_key
    for a, b in ((road.pieces.cx, rebuilt.pieces.cx), (road.pieces.cy, rebuilt.pieces.cy),
                 (road.kappa_grid, rebuilt.kappa_grid)):
        assert np.array_equal(a, b)
    assert (road.length, road.max_curvature, road.step) == (rebuilt.length, rebuilt.max_curvature, rebuilt.step)
    assert road_from_recipe(road.recipe, road.pieces_digest) in (road, rebuilt)
    with pytest.warns(RuntimeWarning, match="will not run bit for bit"):
        road_from_recipe(road.recipe, "0" * 64)


def test_a_road_of_a_map_file_pickles_without_the_file(tmp_path):
    path = tmp_path / "loop.txt"
    write_udacity_map(Road.default(), path)
    road = load_road(path)
    data = pickle.dumps(road)
    path.unlink()
    assert pickle.loads(data) is road
    assert road.recipe.name == str(path)


# --- get_state / set_state ------------------------------------------------------------------------

def run(env: HighwayLoopEnv, actions) -> list:
    return [env.step(a) for a in actions]


def test_a_state_restores_the_future_any_number_of_times():
    env = make()
    env.reset(seed=7)
    into_manoeuvre(env)
    sim = env.unwrapped
    actions = np.random.default_rng(4).integers(0, 5, 40).tolist()
    reference = copy.deepcopy(sim)
    state = sim.get_state()
    expected = run(reference, actions)
    for attempt in range(3):
        assert_same(run(sim, actions), expected, f"attempt {attempt}")
        run(sim, [2, 1, 0, 4, 3] * 4)  # wander off before restoring again
        sim.set_state(state)


def test_stepping_the_env_leaves_a_saved_state_as_it_was():
    env = make()
    env.reset(seed=8)
    sim = env.unwrapped
    for _ in range(5):
        sim.step(1)
    state = sim.get_state()
    frozen = copy.deepcopy(state.episode)
    run(sim, [3, 4, 0, 1, 2] * 10)  # the live world's arrays move on
    assert_same(frozen["world"].traffic.cars._asdict(), state.episode["world"].traffic.cars._asdict(), "cars")
    assert_same(frozen["world"].pending(), state.episode["world"].pending(), "committed points")
    assert frozen["executor"].manoeuvre == state.episode["executor"].manoeuvre
    sim.set_state(state)
    run(sim, [0] * 5)  # nor does stepping the restored env
    assert_same(frozen["world"].traffic.cars._asdict(), state.episode["world"].traffic.cars._asdict(), "cars")


def test_a_state_restores_the_generators():
    env = make()
    env.reset(seed=9)
    sim = env.unwrapped
    state = sim.get_state()
    draws = (sim.np_random.random(3), [sim.action_space.sample() for _ in range(5)], sim.reset()[0])
    sim.set_state(state)
    assert_same((sim.np_random.random(3), [sim.action_space.sample() for _ in range(5)], sim.reset()[0]), draws)


def test_a_state_moves_to_an_env_of_an_equal_config_and_through_pickle():
    env = make()
    env.reset(seed=10)
    env.action_space.seed(3)
    into_manoeuvre(env)
    state = env.unwrapped.get_state()
    other = make()
    other.reset(seed=99)  # another episode, then the state
    other.unwrapped.set_state(pickled(state))
    assert isinstance(state, EnvState)
    for k in range(60):
        assert_same(step_random(env), step_random(other), f"step {k}")


def test_a_state_restores_into_an_env_never_reset():
    env = make()
    env.reset(seed=12)
    into_manoeuvre(env)
    state = env.unwrapped.get_state()
    fresh = make().unwrapped
    fresh.set_state(state)
    actions = [0, 3, 1, 0, 4] * 6
    assert_same(run(fresh, actions), run(env.unwrapped, actions))


def test_a_copy_of_a_rendering_env_renders_like_the_original():
    env = gym.make("HighwayLoop-v0", config={"traffic": "heavy"}, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    frame = env.render()
    for twin in (copy.deepcopy(env), pickled(env)):
        assert_same(twin.render(), frame)


def test_set_state_refuses_a_state_of_another_config():
    env = make()
    env.reset(seed=0)
    state = env.unwrapped.get_state()
    other = make(traffic="medium", safety_filter=False)
    other.reset(seed=0)
    with pytest.raises(ValueError, match=r"another config \(differing at safety_filter, traffic\)"):
        other.unwrapped.set_state(state)
    with pytest.raises(TypeError, match="needs a state from get_state"):
        other.unwrapped.set_state({"world": None})
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        make().unwrapped.get_state()


def test_set_state_refuses_a_state_of_another_road(tmp_path):
    path = tmp_path / "loop.txt"
    write_udacity_map(Road.default(), path)
    env = make(map=str(path))
    env.reset(seed=0)
    state = env.unwrapped.get_state()
    xy = np.loadtxt(path)
    xy[:, :2] *= 1.01
    np.savetxt(path, xy, fmt="%.6f")  # the same config, another road
    other = make(map=str(path))
    other.reset(seed=0)
    with pytest.raises(ValueError, match="another road"):
        other.unwrapped.set_state(state)


def test_the_docstring_example_runs():
    example = textwrap.dedent(HighwayLoopEnv.__doc__.split("::\n", 1)[1])
    scope = {"gymnasium": gym}
    exec(compile(example, "HighwayLoopEnv docstring", "exec"), scope)
    assert scope["info"]["time"] == pytest.approx(1.0) and len(scope["returns"]) == 5


# --- the drivers ---------------------------------------------------------------------------------

DRIVERS = [("fsm", {}), ("mobil", {}), ("idm", {}), ("random", {"seed": 11}),
           ("ppo", {"path": str(MODEL)}), ("maskable_ppo", {"path": str(MODEL)})]


@pytest.mark.parametrize("make_copy", [copy.deepcopy, pickled], ids=["deepcopy", "pickle"])
@pytest.mark.parametrize("name, kwargs", DRIVERS, ids=[d[0] for d in DRIVERS])
def test_a_copied_driver_acts_like_the_original(name, kwargs, make_copy):
    """Copied mid-episode, fed what the original is fed: the same behaviours, 60 decisions."""
    env = gym.make("HighwayLoop-v0", config={"traffic": "medium"})
    driver = agents.make(name, **kwargs)
    driver.reset(seed=0)
    obs, info = env.reset(seed=1)
    for _ in range(10):
        obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
    twin = make_copy(driver)
    assert twin is not driver
    acted = []
    for k in range(60):
        action = driver.act(obs, info)
        assert twin.act(obs, info) == action, f"decision {k}"
        acted.append(int(action))
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    if name == "random":
        assert len(set(acted)) == 5  # its generator's state came along, not a constant
