"""``highway-loop serve``: the websocket server that drives the Udacity term-3 simulator.

It behaves as the simulator expects: a plain websocket (the ``websockets`` library: any path, no subprotocol, no compression, so the
handshake passes websocket-sharp's checks), no Engine.IO open packet; every full
``42["telemetry",{...}]`` answered with one ``42["control",{"next_x":[...],"next_y":[...]}]``,
every ``42["telemetry",null]`` with ``42["manual",{}]``; text frames only; fragmented frames
reassembled by the library; ``2`` (the plugin's one ping) ignored. Nothing it sends can break the
plugin's decoder: a control holds two lists of one length of finite numbers, and anything that
cannot be answered with one is answered with ``manual``.

Robustness (each problem is logged once, with what was wrong, and counted in the summary):

* a frame that does not decode, an unknown event, a binary frame: ignored;
* a telemetry with a missing or wrong field, or a failure inside the planner: ``manual`` (the car
  drives on along its path);
* a stalled simulator: after ``watchdog`` seconds without a telemetry, ``manual`` is sent again
  (and every ``watchdog`` seconds while the silence lasts), which restarts the simulator's loop;
* a simulator locked out by its gating (its first telemetry of the scene went unanswered by a
  control, so it sends only ``null``): after :data:`UNLOCK_AFTER` seconds of nothing but ``null``
  from a simulator this server never sent a control, one empty control unlocks it (its car is at
  rest with no path then, so the empty path changes nothing);
* a reconnect: the :class:`~training.bridges.udacity.UdacitySession` outlives connections, so a
  simulator that reconnects with its car and path carries on.

What the simulator would judge of the drive (:mod:`training.bridges.udacity_judge`: its speed,
smoothed acceleration and jerk, lanes in its own frame, the collisions it saw coming) is worked
out after each reply is sent, logged with every status line and at the end; ``--record FILE``
keeps every telemetry and reply so that ``highway-loop replay FILE`` judges the drive again.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import signal
import threading
import time
import traceback
from collections import deque
from http import HTTPStatus
from pathlib import Path
from typing import Any, Callable, NamedTuple, TextIO

import numpy as np

from gymnasium import spaces

import agents
from envs.config import ConfigError, env_config
from envs.observation import SceneObservation
from envs.planning.behaviour import Behaviour
from envs.sim.road import load_road
from envs.units import MPH
from training.bridges.udacity import TelemetryError, UdacitySession, parse_telemetry, warm_up
from training.bridges.udacity_judge import DriveJudge
from training.bridges.udacity_record import drive_judge, open_record, write_exchange, write_header
from training.processes import limit_threads

MANUAL = '42["manual",{}]'
"""The answer to a ``null`` telemetry (and to one the bridge cannot plan from)."""

EMPTY_CONTROL = '42["control",{"next_x":[],"next_y":[]}]'
"""A control with no points: unlocks a simulator's gating (it takes any control)."""

UNLOCK_AFTER = 0.25
"""s of nothing but ``null`` telemetry, from a simulator never sent a control, before unlocking it."""

STATUS_EVERY = 10.0
"""s of simulated time between status lines in the log."""

REPLY_TIMES_KEPT = 100_000
"""Reply times the summary's percentiles are taken over (the last half hour at 50 Hz)."""

LOGGER = logging.getLogger("highway_loop.serve")


class Frame(NamedTuple):
    """A received message, classified."""

    kind: str       # "telemetry", "null", "bad-telemetry", "ping", "engine", "event", "malformed"
    data: Any       # the telemetry's object; the event's name; or what was wrong


def read_frame(message: str | bytes) -> Frame:
    """Classify one websocket message the way the plugin frames them: the first
    digit is the Engine.IO type, ``42`` a Socket.IO event whose JSON array is [name, data]."""
    if isinstance(message, bytes):
        return Frame("malformed", f"a binary frame of {len(message)} bytes (the simulator sends text)")
    if message == "2":
        return Frame("ping", None)
    if not message or not message[0].isdigit():
        return Frame("malformed", "not an Engine.IO packet (no leading packet-type digit)")
    if not message.startswith("42"):
        return Frame("engine", message[:2])
    try:
        packet = json.loads(message[2:])
    except ValueError:
        return Frame("malformed", "the event is not JSON")
    except RecursionError:  # json gives up on nesting deeper than the interpreter's stack
        return Frame("malformed", "the event nests too deep to read")
    if not isinstance(packet, list) or not 1 <= len(packet) <= 2 or not isinstance(packet[0], str):
        return Frame("malformed", "the event is not a JSON array [name, data]")
    if packet[0] != "telemetry":
        return Frame("event", packet[0])
    data = packet[1] if len(packet) == 2 else None
    if data is None:
        return Frame("null", None)
    if not isinstance(data, dict):
        return Frame("bad-telemetry", f"its data is a {type(data).__name__}, not an object or null")
    return Frame("telemetry", data)


def control_frame(next_x: list[float], next_y: list[float]) -> str:
    """``42["control",{...}]``, compact; ValueError if the lists differ in length or hold a
    non-finite number (the plugin would teleport the car or drop the connection)."""
    if len(next_x) != len(next_y):
        raise ValueError(f"next_x and next_y differ in length ({len(next_x)} and {len(next_y)})")
    body = json.dumps({"next_x": next_x, "next_y": next_y}, allow_nan=False, separators=(",", ":"))
    return f'42["control",{body}]'


class OnceLog:
    """Each kind of note (a problem, a reconnect, a restart) logged once, with the first one's detail,
    then only counted."""

    def __init__(self, logger: logging.Logger = LOGGER) -> None:
        self.logger = logger
        self.counts: dict[str, int] = {}

    def note(self, kind: str, detail: str, level: int = logging.WARNING) -> None:
        first = kind not in self.counts
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if first:
            self.logger.log(level, "%s (logged once; later ones are counted)", detail)

    def summary(self) -> str:
        return "; ".join(f"{kind} ×{n}" for kind, n in self.counts.items()) or "none"


def _percentiles(values) -> tuple[float, float]:
    """p50 and p99 of ``values`` (nan, nan for none)."""
    if not len(values):
        return math.nan, math.nan
    p50, p99 = np.percentile(np.asarray(values), [50, 99])
    return float(p50), float(p99)


class _Peer:
    """One connection's clock: when its last telemetry came."""

    def __init__(self, now: float) -> None:
        self.last_telemetry = now


class BridgeServer:
    """The websocket server around one :class:`~training.bridges.udacity.UdacitySession`.

    :param session: the planning session (it outlives connections).
    :param host: the address to listen on; the simulator dials ``127.0.0.1`` (IPv4).
    :param port: the port (the simulator's is 4567; 0 picks a free one).
    :param watchdog: s without a telemetry after which ``manual`` is sent again.
    :param record: a text file to write one JSON line per full telemetry answered (or None).
    :param recorder: a ``--record`` file (:mod:`training.bridges.udacity_record`, its header
        written): every full telemetry and the control answered to it (or None).
    :param judge: what the simulator would judge of the drive (None: none is kept).
    """

    def __init__(self, session: UdacitySession, *, host: str = "127.0.0.1", port: int = 4567,
                 watchdog: float = 0.5, record: TextIO | None = None, logger: logging.Logger = LOGGER,
                 recorder: TextIO | None = None, judge: DriveJudge | None = None) -> None:
        self.session, self.host, self.port = session, host, int(port)
        self.watchdog, self.record, self.logger = float(watchdog), record, logger
        self.recorder, self.judge = recorder, judge
        self.notes = OnceLog(logger)
        self.reply_ms: deque[float] = deque(maxlen=REPLY_TIMES_KEPT)  # per full telemetry: receipt to reply sent
        self._window: list[float] = []    # the reply times since the last status line
        self.controls = self.nulls = self.connections = 0
        self._nulls_since: float | None = None  # when the unbroken run of null telemetries began
        self._next_status = STATUS_EVERY
        self._planned: tuple | None = None  # the telemetry and reply of the control just made

    # --- one message ------------------------------------------------------------------------

    def answer(self, message: str | bytes) -> str | None:
        """The reply to one message (None: no reply). Never raises: a problem is logged once."""
        frame = read_frame(message)
        if frame.kind == "telemetry":
            self._nulls_since = None
            return self._control(frame.data)
        if frame.kind == "null":
            self.nulls += 1
            return self._null()
        if frame.kind == "bad-telemetry":
            self.notes.note("telemetry data", f"a telemetry the bridge cannot use: {frame.data}; answered manual")
            return MANUAL
        if frame.kind == "event":
            self.notes.note(f"event {frame.data!r}", f"an unknown event {frame.data!r} ignored "
                                                    "(the simulator sends only telemetry)")
        elif frame.kind == "malformed":
            self.notes.note(f"malformed: {frame.data}", f"a frame ignored: {frame.data}: {str(message)[:80]!r}")
        elif frame.kind == "engine":
            self.notes.note(f"engine {frame.data}", f"an Engine.IO packet {frame.data!r} ignored", logging.INFO)
        return None  # the plugin's ping '2' needs no answer (the plugin never needs a pong)

    def _null(self) -> str:
        """``manual``, unless a simulator never sent a control has sent only ``null`` for a while."""
        if self.controls:
            return MANUAL
        now = time.monotonic()
        if self._nulls_since is None:
            self._nulls_since = now
        if now - self._nulls_since < UNLOCK_AFTER:
            return MANUAL
        self._nulls_since = now
        self.notes.note("locked out", "the simulator sends only null telemetry: its gating is locked (its first "
                                      "telemetry of the scene got no control); sent an empty control to unlock it")
        return EMPTY_CONTROL

    def _control(self, data: dict) -> str:
        """The control for a full telemetry, or ``manual`` when it cannot be planned from."""
        try:
            tel = parse_telemetry(data)
        except TelemetryError as err:
            self.notes.note(f"telemetry field {err.field}",
                            f"{err}; answered manual (the car drives on along its path)")
            return MANUAL
        if tel.bad_rows:
            self.notes.note("sensor_fusion rows", f"{tel.bad_rows} sensor_fusion row(s) not seven finite numbers "
                                                  "were dropped")
        try:
            reply = self.session.answer(tel)
            text = control_frame(reply.next_x, reply.next_y)
        except Exception:  # a bug must not stop the car's loop: manual keeps it going
            self.notes.note("planner failure", f"the planner failed; answered manual:\n{traceback.format_exc()}",
                            logging.ERROR)
            return MANUAL
        self.controls += 1
        self._planned = (tel, reply, data)
        if reply.restart:
            self.notes.note(f"restart: {reply.restart}", f"planning afresh from the car's telemetry: {reply.restart}",
                            logging.INFO)
            if self.session.off_map is not None:
                self.notes.note("off the map", f"the car is at d = {self.session.off_map:.1f} m from this map's "
                                               "reference line, off its road: is --map the simulator's map "
                                               "(CarND-Path-Planning-Project's data/highway_map.csv)?")
        if reply.reason and reply.executed is not None:
            self.notes.note(f"override: {reply.reason}", f"the safety filter overrode the driver: {reply.reason}",
                            logging.INFO)
        self._report(tel, reply)
        return text

    def _report(self, tel, reply) -> None:
        """A status line every :data:`STATUS_EVERY` simulated seconds."""
        s = self.session
        t = s.ticks * s.dt
        if t >= self._next_status:
            self._next_status += STATUS_EVERY * math.ceil((t - self._next_status + 1e-9) / STATUS_EVERY)
            p50, p99 = _percentiles(self._window)
            self._window = []
            lane = s.home_lane if s.manoeuvre is None else f"{s.manoeuvre.from_lane}->{s.manoeuvre.to_lane}"
            self.logger.info("t %7.1f s  %5.1f mph  lane %s  plans %d  decisions %d  reply p50 %.2f ms p99 %.2f ms",
                             t, tel.speed / MPH, lane, s.plans, s.decisions, p50, p99)
            if self.judge is not None:
                self.logger.info("%s", self.judge.verdict().line())

    def after_reply(self) -> None:
        """After a control went out: the simulator's judge fed, the exchange recorded."""
        if self._planned is None:
            return
        tel, reply, data = self._planned
        if self.judge is not None:
            try:
                self.judge.feed(tel.x, tel.y, tel.previous_x, tel.previous_y, tel.sensor_fusion, reply.next_x,
                                reply.next_y)
            except Exception:  # the measure must never stop the drive
                self.notes.note("judge failure", f"the simulator's judge failed:\n{traceback.format_exc()}",
                                logging.ERROR)
                self.judge = None
        if self.recorder is not None:
            write_exchange(self.recorder, data, reply.next_x, reply.next_y)

    def _write_record(self, tel, reply, ms: float, cpu_ms: float) -> None:
        """One JSON line: the car, what was sent, the reply time and the CPU time it took [ms]."""
        s = self.session
        row = {"t": round(s.ticks * s.dt, 2), "x": tel.x, "y": tel.y, "speed_mph": round(tel.speed / MPH, 3),
               "lane": s.home_lane, "consumed": reply.consumed, "kept": reply.kept, "new": reply.new,
               "requested": None if reply.requested is None else reply.requested.name,
               "executed": None if reply.executed is None else reply.executed.name, "reason": reply.reason,
               "restart": reply.restart, "cars": int(len(tel.sensor_fusion)), "reply_ms": round(ms, 3),
               "cpu_ms": round(cpu_ms, 3)}
        self.record.write(json.dumps(row) + "\n")

    def latency(self) -> tuple[float, float]:
        """p50 and p99 of the reply time per full telemetry [ms] (nan before any)."""
        return _percentiles(self.reply_ms)

    # --- connections ------------------------------------------------------------------------

    async def _watch(self, connection, peer: _Peer) -> None:
        """Send ``manual`` after ``watchdog`` seconds without a telemetry (and again after each more)."""
        import websockets

        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(self.watchdog / 4)
            if loop.time() - peer.last_telemetry >= self.watchdog:
                self.notes.note("stall", f"no telemetry for {self.watchdog:g} s: sent manual to restart the "
                                         "simulator's loop")
                peer.last_telemetry = loop.time()
                try:
                    await connection.send(MANUAL)
                except websockets.ConnectionClosed:
                    return

    async def _handle(self, connection) -> None:
        import websockets

        loop = asyncio.get_running_loop()
        self.connections += 1
        where = f"{connection.remote_address} {connection.request.path if connection.request else ''}"
        if self.connections == 1:
            self.logger.info("simulator connected: %s", where)
        else:
            self.notes.note("reconnect", f"the simulator connected again ({where}); the drive goes on", logging.INFO)
        peer = _Peer(loop.time())
        watchdog = asyncio.create_task(self._watch(connection, peer))
        try:
            async for message in connection:
                start, cpu = time.perf_counter(), time.thread_time()
                if isinstance(message, str) and message.startswith('42["telemetry"'):
                    peer.last_telemetry = loop.time()
                self._planned = None
                reply = self.answer(message)
                if reply is not None:
                    await connection.send(reply)
                if self._planned is not None:  # a control for a full telemetry: timed, recorded
                    ms = (time.perf_counter() - start) * 1e3
                    self.reply_ms.append(ms)
                    self._window.append(ms)
                    if self.record is not None:
                        self._write_record(*self._planned[:2], ms, (time.thread_time() - cpu) * 1e3)
                    self.after_reply()
        except websockets.ConnectionClosed as err:
            self.notes.note("abnormal close", f"the connection closed abnormally ({err}); the simulator "
                                              "reconnects by itself", logging.INFO)
        finally:
            watchdog.cancel()
            self.notes.note("disconnect", f"the simulator disconnected ({where})", logging.INFO)

    @staticmethod
    def _process_request(connection, request):
        """A plain HTTP request (a browser, a polling client) gets a line of text, not an error."""
        if request.headers.get("Upgrade", "").lower() != "websocket":
            return connection.respond(HTTPStatus.OK, "highway-loop serve: the Udacity simulator bridge "
                                                     "(connect with a websocket)\n")
        return None

    async def serve(self, started: Callable[[int], None] | None = None, stop: asyncio.Event | None = None) -> None:
        """Listen until ``stop`` is set (forever without one); ``started(port)`` once listening."""
        from websockets.asyncio.server import serve

        async with serve(self._handle, self.host, self.port, compression=None, process_request=self._process_request,
                         max_size=2 ** 22) as server:
            port = server.sockets[0].getsockname()[1]
            self.logger.info("listening on ws://%s:%d (any path); waiting for the simulator", self.host, port)
            if started is not None:
                started(port)
            await (stop.wait() if stop is not None else asyncio.Future())

    def summary(self) -> str:
        """What the server did, in one paragraph."""
        s = self.session
        p50, p99 = self.latency()
        judged = "" if self.judge is None else f"; {self.judge.verdict().line()}"
        return (f"{s.ticks * s.dt:.1f} s driven over {self.connections} connection(s); {self.controls} controls "
                f"({s.plans} plans, {s.decisions} decisions), {self.nulls} null telemetries; reply time per "
                f"telemetry p50 {p50:.2f} ms, p99 {p99:.2f} ms; logged once each, then counted: "
                f"{self.notes.summary()}{judged}")


class ServerThread:
    """A :class:`BridgeServer` listening in a background thread (tests, benchmarks)::

        with ServerThread(server) as running:
            uri = f"ws://127.0.0.1:{running.port}/socket.io/?EIO=4&transport=websocket"
    """

    def __init__(self, server: BridgeServer) -> None:
        self.server = server
        self.port: int | None = None
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="highway-loop-serve", daemon=True)

    def _run(self) -> None:
        async def main() -> None:
            self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
            await self.server.serve(started=self._started, stop=self._stop)
        try:
            asyncio.run(main())
        except BaseException as err:  # reported to the thread that started it
            self._error = err
            self._ready.set()

    def _started(self, port: int) -> None:
        self.port = port
        self._ready.set()

    def __enter__(self) -> "ServerThread":
        self._thread.start()
        self._ready.wait(60)
        if self._error is not None:
            raise self._error
        return self

    def __exit__(self, *exc) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(10)


# --- the command ------------------------------------------------------------------------------

REFUSED_AGENTS = {"lookahead": "it searches on copies of the env, and the simulator cannot be copied"}
"""Drivers the bridge cannot run, and why."""


def make_driver(text: str):
    """The driver ``--agent`` names: ``fsm``, ``mobil``, ``idm``, ``random``, ``ppo=PATH.zip`` or
    ``maskable_ppo=PATH.zip``; ConfigError naming the problem."""
    kind, sep, path = text.partition("=")
    if kind in REFUSED_AGENTS:
        raise ConfigError(f"--agent {kind}: not available on the simulator: {REFUSED_AGENTS[kind]}")
    names = [n for n in agents.available() if n not in REFUSED_AGENTS]
    if kind not in names:
        choices = [n for n in names if n not in agents.MODEL_AGENTS] + [f"{n}=PATH.zip" for n in agents.MODEL_AGENTS]
        raise ConfigError(f"--agent: unknown driver {text!r}; choose one of {', '.join(choices)}")
    if kind in agents.MODEL_AGENTS:
        if not (sep and path):
            raise ConfigError(f"--agent {kind} needs its model file: --agent {kind}=PATH.zip")
        if not Path(path).is_file() and not Path(path + ".zip").is_file():
            raise ConfigError(f"--agent {text}: the model file {path!r} does not exist")
        return agents.make(kind, path=path)
    if sep:
        raise ConfigError(f"--agent {text!r}: {kind} takes no model file")
    return agents.make(kind)


def build_server(map_file: str, agent_text: str, *, host: str = "127.0.0.1", port: int = 4567,
                 decision_period: float | None = None, watchdog: float = 0.5, record: TextIO | None = None,
                 overrides: dict | None = None, recorder: TextIO | None = None) -> BridgeServer:
    """The server of ``highway-loop serve``: the env config (with ``overrides`` and the decision
    period) checked, the map's road, the driver, the session. ConfigError naming a bad argument."""
    if not 0 <= int(port) <= 65535:
        raise ConfigError(f"--port must be in 0..65535, got {port}")
    if not (math.isfinite(watchdog) and watchdog > 0):
        raise ConfigError(f"--watchdog must be a number of seconds > 0, got {watchdog}")
    cfg = dict(overrides or {})
    cfg["map"] = map_file
    if decision_period is not None:
        cfg["decision_period"] = decision_period
    config = env_config(cfg)
    agent = make_driver(agent_text)
    if hasattr(agent, "check_env"):  # a trained policy: it must take this observation
        obs = SceneObservation(config, float(config["road"]["speed_limit_mph"]) * MPH)
        agent.check_env(obs.space, spaces.Discrete(len(Behaviour)), "HighwayLoop-v0")
    road_cfg = config["road"]
    road = load_road(config["map"], road_cfg["lanes"], float(road_cfg["lane_width"]), float(road_cfg["reference_step"]))
    warm_up(road, config, agent)
    if recorder is not None:
        write_header(recorder, map_file, agent_text)
    return BridgeServer(UdacitySession(road, config, agent), host=host, port=port, watchdog=watchdog, record=record,
                        recorder=recorder, judge=drive_judge(road, config))


def run_server(map_file: str, agent_text: str, *, host: str = "127.0.0.1", port: int = 4567,
               decision_period: float | None = None, watchdog: float = 0.5, log: str | None = None,
               record: str | None = None) -> int:
    """``highway-loop serve``: listen until Ctrl-C, then print the summary. ConfigError for a bad
    argument (including a port that cannot be listened on, and a ``--log`` or ``--record`` file
    that cannot be written, refused before the server starts)."""
    limit_threads()  # one session, latency first: no thread pools handing work back and forth
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
    LOGGER.addHandler(handler)
    LOGGER.setLevel(logging.INFO)
    log_file = open_record(log, "--log")
    try:
        recorder = open_record(record)
    except ConfigError:
        if log_file is not None:
            log_file.close()
        raise
    try:
        server = build_server(map_file, agent_text, host=host, port=port, decision_period=decision_period,
                              watchdog=watchdog, record=log_file, recorder=recorder)
        LOGGER.info("highway-loop serve: driver %s on %s", agent_text, map_file)
        try:
            asyncio.run(_serve_until_signalled(server))
        except OSError as err:
            raise ConfigError(f"--host/--port: cannot listen on {host}:{port} ({err.strerror or err})") from None
        except KeyboardInterrupt:  # where signal handlers cannot be set (Windows), Ctrl-C lands here
            pass
        LOGGER.info("stopped: %s", server.summary())
        return 0
    finally:
        LOGGER.removeHandler(handler)
        for file in (log_file, recorder):
            if file is not None:
                file.close()


async def _serve_until_signalled(server: BridgeServer) -> None:
    """Serve until SIGINT (Ctrl-C) or SIGTERM, which stop the server cleanly."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # not on this platform's event loop
            pass
    await server.serve(stop=stop)


__all__ = ["BridgeServer", "EMPTY_CONTROL", "MANUAL", "OnceLog", "ServerThread", "build_server", "control_frame",
           "make_driver", "read_frame", "run_server"]
