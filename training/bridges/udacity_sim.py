"""The Udacity simulator's side of the protocol, to drive ``highway-loop serve`` without the binary.

Written from what is known of the simulator's side (its plugin's decoder, its controller's
path following, its gating flags):

* :func:`simulator_floats` what the plugin keeps of a number it is sent: float32, printed with 7
  significant digits, parsed again; :func:`format_number` how it prints one (7
  significant digits, integral values without a point, exponents as ``1E-05``).
* :func:`resync` the simulator's ``setControlPath``: the nearest point to the car, the points
  before it dropped; the car then jumps to one point per 0.02 s tick, and the last point of
  a path is never driven (:meth:`Path.tick`).
* :class:`Gating` the ``server_process`` / ``simulator_process`` flags: a full telemetry only
  after a tick since the last one, ``null`` otherwise, and only ``null`` before the first control
  but the very first telemetry.
* :func:`telemetry_frame` and :func:`fragments` the frames as websocket-sharp sends them (text,
  fragmented at 1016 bytes); :func:`plugin_problem` whether the plugin could decode a frame
  the server sent.
* :class:`WorldSimulator` this project's :class:`~envs.sim.world.World` playing the simulator:
  its ego driven by the points it is sent, its traffic reported as ``sensor_fusion``;
  :func:`write_loop_map` the project's default loop as a Udacity-format map for it.
* :func:`drive_lockstep` the request/response loop in lock-step: each telemetry is answered, and
  0-2 ticks pass while the answer is "in flight" (so 1-3 points are driven per full telemetry).

``python -m training.bridges.udacity_sim --map FILE [--port 4567] [--seconds 60]`` drives a running
server with the World for a while and prints what it measured.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path as FilePath
from typing import Any, NamedTuple, Protocol, Sequence

import numpy as np

from envs.config import env_config
from envs.sim.road import load_road
from envs.sim.world import World
from envs.units import MPH

TICK = 0.02
"""s, the simulator's physics step (one path point per tick)."""

FRAGMENT = 1016
"""bytes: websocket-sharp sends longer messages as several frames."""

SENSOR_RANGE = 200.0
"""m: the World's cars this near the ego are reported (the simulator recycles cars beyond 200 m)."""

URI_PATH = "/socket.io/?EIO=4&transport=websocket"
"""The path and query the simulator's plugin connects to."""


def _printed(values) -> list[str]:
    """float.ToString() of float32 numbers: 7 significant digits (Python's %g agrees with .NET's
    "G" on when to use an exponent for these magnitudes; .NET writes it 1E-05)."""
    single = np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64).ravel().tolist()
    return [("%.7g" % v).replace("e", "E") for v in single]


def simulator_floats(values) -> np.ndarray:
    """What the simulator keeps of numbers: float32, 7 significant digits, float32 again (as float64)."""
    shape = np.shape(values)
    return np.array([float(t) for t in _printed(values)]).reshape(shape).astype(np.float32).astype(np.float64)


def format_number(value: float) -> str:
    """``float.ToString()`` of a float32: 7 significant digits, ``0`` not ``0.0``, ``1E-05``."""
    return _printed([value])[0]


def resync(points: np.ndarray, car: np.ndarray) -> np.ndarray:
    """The path the simulator keeps of ``points`` (n, 2) with its car at ``car`` (2,): from the
    first nearest point on, that point dropped (the car is taken to be at it), unless it is the
    first point and the car is not exactly on it."""
    if len(points) == 0:
        return points
    distance = np.hypot(points[:, 0] - car[0], points[:, 1] - car[1])
    nearest = int(np.argmin(distance))  # the first of equal distances, as the strict < keeps it
    if nearest == 0 and distance[0] > 0.0:
        return points
    rest = points[nearest:]
    return rest[1:] if len(rest) >= 2 else rest[:0]


class Gating:
    """The simulator's two flags that decide whether a telemetry is full or ``null``."""

    def __init__(self, locked: bool = False) -> None:
        self.server_process = not locked  # the first telemetry of a scene is full (unless it went elsewhere)
        self.simulator_process = False

    def emit(self) -> bool:
        """Whether the telemetry emitted now is full (it consumes the flag)."""
        full, self.server_process = self.server_process, False
        return full

    def on_control(self) -> None:
        self.simulator_process = True

    def on_tick(self) -> None:
        if self.simulator_process:
            self.server_process = True


class Path:
    """The points the simulator's car follows, as it keeps them (float32, 7 digits)."""

    def __init__(self) -> None:
        self.points = np.empty((0, 2))

    def replace(self, xs: Sequence[float], ys: Sequence[float], car: np.ndarray) -> None:
        self.points = resync(np.column_stack([simulator_floats(xs), simulator_floats(ys)]).reshape(-1, 2), car)

    def tick(self) -> np.ndarray | None:
        """The point the car moves onto at this tick, or None (fewer than two points: it stops
        and the path is cleared, so the last point is never driven)."""
        if len(self.points) < 2:
            self.points = self.points[:0]
            return None
        point, self.points = self.points[0], self.points[1:]
        return point


def telemetry_frame(x: float, y: float, yaw_deg: float, speed_mph: float, s: float, d: float,
                    previous: np.ndarray, end_s: float, end_d: float, sensor_fusion: np.ndarray) -> str:
    """A full ``42["telemetry",{...}]`` as the plugin prints it (keys in its order, compact)."""
    f = format_number
    px, py = ",".join(_printed(previous[:, 0])), ",".join(_printed(previous[:, 1]))
    printed = np.array(_printed(sensor_fusion[:, 1:]), dtype=object).reshape(-1, 6)
    rows = ",".join(f"[{int(r[0])},{','.join(p)}]" for r, p in zip(sensor_fusion, printed, strict=True))
    return (f'42["telemetry",{{"x":{f(x)},"y":{f(y)},"yaw":{f(yaw_deg)},"speed":{f(speed_mph)},"s":{f(s)},'
            f'"d":{f(d)},"previous_path_x":[{px}],"previous_path_y":[{py}],"end_path_s":{f(end_s)},'
            f'"end_path_d":{f(end_d)},"sensor_fusion":[{rows}]}}]')


NULL_TELEMETRY = '42["telemetry",null]'


def fragments(text: str, size: int = FRAGMENT) -> list[str]:
    """``text`` cut as websocket-sharp fragments a message (by bytes; a UTF-8 character is never split
    here because the frames are ASCII)."""
    return [text[k:k + size] for k in range(0, len(text), size)] or [""]


def plugin_problem(text: Any) -> str | None:
    """Why the simulator's plugin could not use a frame a server sent (None: it can). A ``0``
    open packet counts as a problem too: it starts a second loop."""
    if not isinstance(text, str) or not text:
        return "not a non-empty text frame"
    if not text[0].isdigit():
        return "no leading packet-type digit"
    if text[0] == "0":
        return "an Engine.IO open packet (the plugin would start a second loop)"
    if not text.startswith("42"):
        return None if text in ("2", "3", "40", "41", "1", "5", "6") else f"an unexpected packet {text[:10]!r}"
    try:
        packet = json.loads(text[2:])
    except ValueError:
        return "a 42 event that is not JSON"
    if not (isinstance(packet, list) and len(packet) == 2 and isinstance(packet[0], str)
            and isinstance(packet[1], dict)):
        return "a 42 event that is not [name, object]"
    if packet[0] != "control":
        return None
    xs, ys = packet[1].get("next_x"), packet[1].get("next_y")
    if not (isinstance(xs, list) and isinstance(ys, list) and len(ys) >= len(xs)):
        return "a control without next_x and next_y lists of one length"
    for v in xs + ys:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return f"a control point that is not a finite number: {v!r}"
    return None


def write_loop_map(path, spacing: float = 15.0, offset: tuple[float, float] = (1000.0, 500.0)) -> str:
    """The project's default loop as a Udacity-format map file (``x y s dx dy``), moved by
    ``offset`` to where the simulator's map lies (so float32 keeps ~1e-4 m, as there), with
    ``s`` the cumulative chord length as in ``highway_map.csv``. ``spacing`` m between waypoints
    (the simulator's are 16-93 m apart; at 15 m its linear lane frame and the quintic road agree
    within 0.25 m on this loop's tightest curves). Returns the path as a string."""
    road = load_road("default")
    n = int(round(road.length / spacing))
    x, y, heading, _ = road.frame(np.arange(n) * road.length / n, np.zeros(n))
    x, y = x + offset[0], y + offset[1]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    rows = np.column_stack([x, y, s, np.sin(heading), -np.cos(heading)])
    FilePath(path).write_text("\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows) + "\n", encoding="utf-8")
    return str(path)


# --- the World as the simulator -------------------------------------------------------------

class WorldSimulator:
    """This project's World playing the simulator: the ego moves onto the points it is sent (as
    the simulator keeps them), its traffic is reported as ``sensor_fusion`` within 200 m.

    :param road: the map's road (the server's, built from the same file).
    :param config: a resolved env config (its traffic and ego); ``record_trace`` makes the World
        keep the executed trace (:meth:`take_trace`).
    :param seed: the World's traffic seed (the env's ``reset(seed=...)`` draws the same traffic).
    """

    def __init__(self, road, config: dict, seed: int) -> None:
        self.road = road
        self.world = World(road, config, np.random.default_rng(seed))
        self.gating = Gating()
        self.path = Path()
        self.collisions = self.off_road = 0
        self._stand()

    @property
    def ticks(self) -> int:
        return self.world.ticks

    def _stand(self) -> None:
        """No path: the car stays where it is (the World needs a point to tick its traffic)."""
        w = self.world
        self.world.commit(np.array([w.s]), np.array([w.d]), keep=0, xy=np.array([[w.x, w.y]]))

    def on_control(self, xs: Sequence[float], ys: Sequence[float]) -> None:
        w = self.world
        self.path.replace(xs, ys, np.array([w.x, w.y]))
        self.gating.on_control()

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            point = self.path.tick()
            w = self.world
            if point is None:
                self._stand()
            else:
                s, d = self.road.to_frenet(point[0], point[1])
                w.commit(np.array([float(s)]), np.array([float(d)]), keep=0, xy=point[None, :])
            events = w.advance(1)
            self.collisions += events.collision
            self.off_road += events.off_road
            self.gating.on_tick()

    def sensor_fusion(self) -> np.ndarray:
        """Rows [id, x, y, vx, vy, s, d] of the cars within :data:`SENSOR_RANGE` of the ego."""
        w, tr = self.world, self.world.traffic
        near = np.flatnonzero(np.abs(self.road.ds(tr.s, w.s)) < SENSOR_RANGE)
        x, y, yaw = w.traffic_poses(near)
        v = tr.v[near]
        return np.column_stack([near, x, y, v * np.cos(yaw), v * np.sin(yaw), tr.s[near], tr.d[near]])

    def telemetry(self) -> str:
        """The telemetry the simulator emits now (full or ``null``, as the gating says)."""
        if not self.gating.emit():
            return NULL_TELEMETRY
        w = self.world
        previous = self.path.points
        end_s, end_d = (0.0, 0.0) if not len(previous) else (float(v) for v in self.road.to_frenet(*previous[-1]))
        return telemetry_frame(w.x, w.y, math.degrees(w.yaw) % 360.0, w.speed / MPH, w.s, w.d, previous, end_s, end_d,
                               self.sensor_fusion())


# --- the loop ---------------------------------------------------------------------------------

class Simulator(Protocol):
    """What :func:`drive_lockstep` drives (:class:`WorldSimulator`, or a test's double)."""

    ticks: int

    def telemetry(self) -> str: ...

    def on_control(self, xs: Sequence[float], ys: Sequence[float]) -> None: ...

    def tick(self, n: int = 1) -> None: ...


class LockstepStats(NamedTuple):
    """What the loop saw."""

    full: int                   # full telemetries sent
    nulls: int                  # null telemetries sent
    consumed: list[int]         # points driven between consecutive full telemetries
    reply_ms: list[float]       # per full telemetry: sent to control received (the simulator's view)
    problems: list[str]         # frames the plugin could not have used, and unexpected replies


IN_FLIGHT_TICKS = (0, 1, 1, 2)
"""Ticks that pass while an answer is in flight, drawn uniformly (0: the next telemetry is null)."""


def drive_lockstep(sim: Simulator, uri: str, ticks: int, rng: np.random.Generator, *,
                   in_flight: Sequence[int] = IN_FLIGHT_TICKS, timeout: float = 10.0, connection=None) -> LockstepStats:
    """Drive the server at ``uri`` with ``sim`` until ``ticks`` simulated ticks, in lock-step: send
    the telemetry, wait for the answer, let 0-2 ticks pass (drawn from ``in_flight``), apply it.
    ``connection``: an open websockets sync client to use (else one is opened and closed here)."""
    if connection is not None:
        return _lockstep(sim, connection, ticks, rng, in_flight, timeout)
    from websockets.sync.client import connect

    with connect(uri, compression=None, user_agent_header="websocket-sharp/1.0", open_timeout=timeout,
                 max_size=None) as ws:
        return _lockstep(sim, ws, ticks, rng, in_flight, timeout)


def _lockstep(sim: Simulator, ws, ticks: int, rng: np.random.Generator, in_flight: Sequence[int],
              timeout: float) -> LockstepStats:
    stats = LockstepStats(0, 0, [], [], [])
    full = nulls = 0
    last_full_tick = sim.ticks
    while sim.ticks < ticks:
        text = sim.telemetry()
        is_full = text != NULL_TELEMETRY
        if is_full:
            full += 1
            if full > 1:
                stats.consumed.append(sim.ticks - last_full_tick)
            last_full_tick = sim.ticks
        else:
            nulls += 1
        start = time.perf_counter()
        ws.send(fragments(text) if len(text) > FRAGMENT else text)
        reply = ws.recv(timeout=timeout)
        elapsed = (time.perf_counter() - start) * 1e3
        problem = plugin_problem(reply)
        expected = '42["control"' if is_full else '42["manual"'
        if problem is None and not reply.startswith(expected):
            problem = f"answered {reply[:20]!r} to a {'full' if is_full else 'null'} telemetry"
        if problem is not None:
            stats.problems.append(problem)
        sim.tick(int(rng.choice(in_flight)))
        if problem is None and reply.startswith('42["control"'):
            if is_full:
                stats.reply_ms.append(elapsed)
            packet = json.loads(reply[2:])[1]
            sim.on_control(packet["next_x"], packet["next_y"])
    return stats._replace(full=full, nulls=nulls)


def main(argv: Sequence[str] | None = None) -> int:
    """Drive a running ``highway-loop serve`` with the World for a while; print what it measured."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--map", required=True, help="the Udacity-format map file the server was given")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=4567)
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds to drive")
    parser.add_argument("--traffic", default="light", help="the World's traffic preset")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    config = env_config({"map": args.map, "traffic": args.traffic})
    sim = WorldSimulator(load_road(args.map), config, args.seed)
    stats = drive_lockstep(sim, f"ws://{args.host}:{args.port}{URI_PATH}", int(round(args.seconds / TICK)),
                           np.random.default_rng(args.seed))
    w = sim.world
    p50, p99 = np.percentile(stats.reply_ms, [50, 99]) if stats.reply_ms else (math.nan, math.nan)
    print(f"{w.time:.1f} s driven, {w.distance:.0f} m ({w.distance / max(w.time, 1e-9) / MPH:.1f} mph mean), "
          f"{sim.collisions} collision ticks, {sim.off_road} off-road ticks; {stats.full} full and {stats.nulls} null "
          f"telemetries; reply p50 {p50:.2f} ms, p99 {p99:.2f} ms; {len(stats.problems)} bad replies")
    return 0 if not stats.problems else 1


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["FRAGMENT", "Gating", "LockstepStats", "NULL_TELEMETRY", "Path", "TICK", "URI_PATH", "WorldSimulator",
           "drive_lockstep", "format_number", "fragments", "plugin_problem", "resync", "simulator_floats",
           "telemetry_frame", "write_loop_map"]
