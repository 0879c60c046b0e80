"""Benchmark: how long ``highway-loop serve`` takes to answer a telemetry (the simulator runs in real time).

    python benchmarks/serve_latency.py [--seconds 120] [--agents fsm idm] [--traffic medium]
                                       [--map FILE] [--seed 0]

For each driver, starts ``highway-loop serve`` in its own process (as a user does) and drives it
through the socket with the project's World playing the simulator
(``training.bridges.udacity_sim``) in lock-step for ``--seconds`` simulated seconds. Prints, per
full telemetry [ms], from the server's ``--log`` file: its reply time (receipt to reply sent) at
p50, p99 and max, and at p50 and p99 for the telemetries that planned (a decision or a replan;
the others send the previous path back); the CPU time the server's thread spent on it (the part a
loaded machine cannot stretch); and the round trip the simulator sees. The server runs as a user
runs it with ``--record``: after each reply it also judges the drive as the simulator would and
writes the exchange. Without ``--map`` the map is the project's default loop as a Udacity-format
file; ``--map configs/maps/bends.txt`` has waypoints as far apart as the simulator's map. ``--seconds 2 --agents idm --traffic light``
runs in seconds (after the server's start-up).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from envs.config import env_config  # noqa: E402
from envs.sim.road import load_road  # noqa: E402
from training.bridges.udacity_sim import TICK, URI_PATH, WorldSimulator, drive_lockstep, write_loop_map  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(map_file: str, agent: str, port: int, log: Path, errors: Path) -> subprocess.Popen:
    """``highway-loop serve`` in its own process (its log into ``errors``); returns once it listens."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    with errors.open("w") as sink:
        proc = subprocess.Popen([sys.executable, "-m", "training.cli", "serve", "--map", map_file, "--agent", agent,
                                 "--port", str(port), "--log", str(log), "--record", str(log.with_suffix(".record"))],
                                cwd=ROOT, env=env, stderr=sink)
    deadline = time.monotonic() + 300
    while "listening on" not in errors.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"highway-loop serve did not start:\n{errors.read_text()}")
        time.sleep(0.1)
    return proc


def quantiles(values, which=(50, 99)) -> list[str]:
    """The percentiles ``which`` of ``values``, formatted (— for none)."""
    if not len(values):
        return ["—"] * len(which)
    return [f"{v:.2f}" for v in np.percentile(values, which)]


def run(agent: str, map_file: str, traffic: str, seconds: float, seed: int) -> str:
    """One driver's row of the table."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "serve.jsonl"
        proc = start_server(map_file, agent, port, log, Path(tmp) / "serve.log")
        try:
            sim = WorldSimulator(load_road(map_file), env_config({"map": map_file, "traffic": traffic}), seed)
            stats = drive_lockstep(sim, f"ws://127.0.0.1:{port}{URI_PATH}", int(round(seconds / TICK)),
                                   np.random.default_rng(seed), timeout=60)
        finally:
            proc.send_signal(signal.SIGTERM)  # the server prints its summary and exits
            proc.wait(timeout=60)
        rows = [json.loads(line) for line in log.read_text().splitlines()]
    planned = [r for r in rows if r["new"]]
    cells = [agent, traffic, str(len(rows)), str(len(planned)),
             *quantiles([r["reply_ms"] for r in rows], (50, 99, 100)), *quantiles([r["reply_ms"] for r in planned]),
             *quantiles([r["cpu_ms"] for r in rows]), *quantiles([r["cpu_ms"] for r in planned], (99,)),
             *quantiles(stats.reply_ms), f"{sim.world.distance / max(sim.world.time, 1e-9) / 0.44704:.1f}",
             str(sim.collisions), str(len(stats.problems))]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per driver")
    parser.add_argument("--agents", nargs="+", default=["fsm", "idm"], help="drivers, as serve --agent takes them")
    parser.add_argument("--traffic", default="medium", help="the World's traffic preset")
    parser.add_argument("--map", default=None, help="a Udacity-format map (default: the project's loop as one)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        map_file = args.map or write_loop_map(Path(tmp) / "highway_map.csv")
        print(f"reply time per full telemetry [ms], {args.seconds:g} simulated s per driver, {os.cpu_count()} cores, "
              f"load average {os.getloadavg()[0]:.1f}")
        print("| driver | traffic | telemetries | planned | reply p50 | p99 | max | planned p50 | p99 | CPU p50 | "
              "CPU p99 | planned CPU p99 | round trip p50 | p99 | mean mph | collision ticks | bad replies |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        start = time.perf_counter()
        for agent in args.agents:
            print(run(agent, map_file, args.traffic, args.seconds, args.seed), flush=True)
        print(f"{time.perf_counter() - start:.1f} s wall")


if __name__ == "__main__":
    main()
