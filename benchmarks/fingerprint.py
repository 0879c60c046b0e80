"""Fingerprints of seeded episodes: a hash of every executed tick, to prove a refactor changed nothing.

Drives each (driver, traffic, seed) for a number of decision steps with ``record_trace`` on and
prints one SHA-256 per episode over the ego and traffic trace, the rewards and the behaviours
executed. Run it before and after a change; identical lines mean bit-for-bit identical episodes.

    python benchmarks/fingerprint.py --steps 120 > before.txt
"""

from __future__ import annotations

import argparse
import hashlib

import gymnasium as gym
import numpy as np

import agents
import envs  # noqa: F401  (registers HighwayLoop-v0)


def fingerprint(driver: str, traffic: str, seed: int, steps: int, task_features: bool = True) -> str:
    """SHA-256 of one seeded episode's executed ticks, rewards and executed behaviours."""
    env = gym.make("HighwayLoop-v0", config={"traffic": traffic, "record_trace": True,
                                             "observation": {"task_features": task_features}})
    agent = agents.make(driver, seed=seed) if driver == "random" else agents.make(driver)
    agent.reset(seed)
    obs, info = env.reset(seed=seed)
    digest = hashlib.sha256(np.ascontiguousarray(obs, dtype=np.float64).tobytes())
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(agent.act(obs, info))
        trace = info["trace"]
        for key in ("t", "x", "y", "yaw", "s", "d", "speed"):
            digest.update(trace[key].tobytes())
        for key in ("x", "y", "s", "d"):
            digest.update(trace["others"][key].tobytes())
        digest.update(np.float64(reward).tobytes())
        digest.update(np.ascontiguousarray(obs, dtype=np.float64).tobytes())
        digest.update(bytes([int(info["behaviour_executed"]), int(info["overridden"])]))
        if terminated or truncated:
            break
    env.close()
    return digest.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drivers", nargs="+", default=["fsm", "mobil", "idm", "random"])
    parser.add_argument("--traffic", nargs="+", default=["medium", "heavy"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--steps", type=int, default=120, help="decision steps per episode")
    parser.add_argument("--without-task-features", action="store_true",
                        help="observe without the task's entries (to compare with code from before them)")
    args = parser.parse_args()
    for driver in args.drivers:
        for traffic in args.traffic:
            for seed in args.seeds:
                print(f"{driver:8s} {traffic:7s} seed {seed:3d}  {fingerprint(driver, traffic, seed, args.steps, not args.without_task_features)}",
                      flush=True)


if __name__ == "__main__":
    main()
