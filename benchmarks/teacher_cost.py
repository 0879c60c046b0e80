"""Benchmark: what the recipe's privileged teacher costs per decision, against the search as it was.

    python benchmarks/teacher_cost.py [--config configs/imitation.yaml] [--episodes 6] [--first-seed 500]
        [--decisions 240] [--jobs 2] [--set horizon=20 ...]

Drives episodes of the config's training mixture (its ``mixture`` and ``env`` sections, seeded
``first-seed + k`` as the recipe seeds its own) twice with the ``lookahead`` teacher: as the
search ran before its shortcuts (``configs/lookahead.yaml`` with ``drop_merged: false``, the
peer) and as the recipe runs it (the config's ``imitation.teacher_config`` merged over
``configs/lookahead.yaml``, then ``--set``). Per episode it prints the CPU ms per decision of
each, the ratio, the decision periods driven on the copy per decision, and whether the two chose
the same behaviour at every decision; then the totals. CPU times are per process (less noisy
under load than wall times, not free of it). Both variants keep ``confirm`` as configured, so
both keep the search's guarantee (no episode ends slower than the rollout driver's).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

RECIPE = Path(__file__).resolve().parents[1] / "configs" / "imitation.yaml"
PEER = {"drop_merged": False}
"""The search before its shortcuts: what the recipe's teacher was."""


def drive(task: tuple) -> dict:
    """One episode of the mixture driven by the teacher with ``config``: its cost and its choices."""
    import agents
    from envs.mixture import ScenarioMixtureEnv
    from training.processes import limit_threads

    limit_threads()
    label, mixture, overrides, config, seed, decisions = task
    env = ScenarioMixtureEnv(mixture, overrides)
    obs, info = env.reset(seed=seed)
    teacher = agents.make("lookahead", config=config, env=env.env)
    teacher.reset(seed)
    actions = []
    started = time.process_time()
    for _ in range(decisions):
        actions.append(int(teacher.act(obs, info)))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            break
    cpu = time.process_time() - started
    return {"label": label, "seed": seed, "scenario": str(info.get("scenario", "?")), "cpu_s": cpu,
            "actions": actions, **{k: teacher.stats[k] for k in ("decisions", "periods", "rollouts", "merged")}}


def main() -> None:
    from training.imitation import resolve_imitation
    from training.overrides import assign, parse_assignments
    from training.train import load_config_file

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(RECIPE),
                        help="a training config with a lookahead teacher (default: configs/imitation.yaml)")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--first-seed", type=int, default=500, help="the mixture's reset seeds first-seed + k")
    parser.add_argument("--decisions", type=int, default=240, help="most decisions per episode")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a lookahead key for the teacher, over the config's teacher_config")
    args = parser.parse_args()
    if args.episodes < 1 or args.decisions < 1 or args.jobs < 1:
        parser.error("--episodes, --decisions and --jobs must be >= 1")
    cfg = load_config_file(args.config, None)
    imitation = resolve_imitation(cfg.get("imitation"))
    if imitation is None or imitation["teacher"] != "lookahead":
        parser.error(f"--config {args.config}: its imitation section has no lookahead teacher")
    teacher = dict(imitation["teacher_config"] or {})
    for path, value in parse_assignments(args.set, "--set"):
        assign(teacher, path, value)
    mixture, overrides = cfg.get("mixture"), dict(cfg.get("env") or {})
    tasks = [(label, mixture, overrides, config, args.first_seed + k, args.decisions)
             for k in range(args.episodes) for label, config in (("peer", PEER), ("teacher", teacher))]
    print(f"teacher: configs/lookahead.yaml + {teacher or '{}'}; peer: configs/lookahead.yaml + {PEER}")
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(drive, tasks)
    by = {(r["label"], r["seed"]): r for r in results}
    print("| seed | scenario | decisions | peer ms / decision | teacher ms / decision | ratio | peer periods / decision "
          "| teacher periods / decision | same choices |")
    print("|---|---|--:|--:|--:|--:|--:|--:|:--|")
    total = {"peer": [0.0, 0], "teacher": [0.0, 0]}
    for k in range(args.episodes):
        seed = args.first_seed + k
        peer, mine = by["peer", seed], by["teacher", seed]
        for label, r in (("peer", peer), ("teacher", mine)):
            total[label][0] += r["cpu_s"]
            total[label][1] += r["decisions"]
        ms = [1e3 * r["cpu_s"] / r["decisions"] for r in (peer, mine)]
        print(f"| {seed} | {mine['scenario']} | {mine['decisions']} | {ms[0]:.1f} | {ms[1]:.1f} | {ms[0] / ms[1]:.2f} | "
              f"{peer['periods'] / peer['decisions']:.1f} | {mine['periods'] / mine['decisions']:.1f} | "
              f"{'yes' if peer['actions'] == mine['actions'] else 'no'} |")
    per = {label: 1e3 * cpu / n for label, (cpu, n) in total.items()}
    print(f"\nall: peer {per['peer']:.1f} ms / decision, teacher {per['teacher']:.1f} ms / decision: "
          f"{per['peer'] / per['teacher']:.2f}x cheaper")


if __name__ == "__main__":
    main()
