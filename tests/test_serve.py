"""`highway-loop serve` against doubles of the Udacity simulator (no simulator binary exists here).

The double (``tests/udacity_double.py``) copies the simulator's side: websocket-sharp's
handshake checks, the ``null`` gating, the nearest-point resync with the last point never driven,
1-3 points driven per full telemetry, float32 numbers with 7 significant digits, parked cars,
respawns (with their inflated velocity) and its own car-following traffic. It drives the server
in lock-step for minutes and judges the points the car actually drove with the simulator's own
rules: 0.2 s-smoothed acceleration and 1 s-smoothed jerk, the lane bands of its piecewise-linear
Frenet frame, 50 mph, and box collisions with its traffic. A second double is the project's own
World (``training.bridges.udacity_sim.WorldSimulator``), so that a drive through the socket can be
compared with the env's own. The rest asserts that every bad input is answered, never a crash.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import os
import socket
import time

import numpy as np
import pytest
from udacity_double import DT, DoubleSimulator, sim_connect, uri

import agents
from envs.config import env_config
from envs.sim.road import load_road
from envs.units import MPH
from training.bridges.udacity import sense_traffic
from training.bridges.udacity_server import EMPTY_CONTROL, MANUAL, ServerThread, build_server, read_frame
from training.bridges.udacity_sim import (NULL_TELEMETRY, URI_PATH, Gating, Path as SimPath, WorldSimulator,
                                          drive_lockstep, fragments, plugin_problem, resync, simulator_floats,
                                          write_loop_map)
from training.cli import main
from training.evaluation.judge import judge, limits_from_config

LOCKSTEP_WATCHDOG = 30.0
"""s: the lock-step runs wait for each reply, so a watchdog's own manual would pair with the
next telemetry; on a loaded machine a reply can take over the default 0.5 s (the watchdog has its own test)."""


# --- the map and the servers --------------------------------------------------------------------

@pytest.fixture(scope="module")
def udacity_map(tmp_path_factory) -> str:
    """The project's default loop as a Udacity-format file where the simulator's map lies."""
    path = write_loop_map(tmp_path_factory.mktemp("map") / "highway_map.csv")
    load_road(path)  # built once; the servers' load_road finds it
    return path


# --- the protocol pieces ------------------------------------------------------------------------

def test_the_simulator_side_pieces_follow_the_protocol():
    # float32 with 7 significant digits: under 1 mm at 2 km, 0.1 mm under 1 km; a printed number parses back to itself
    kept = simulator_floats([2045.123456, 909.4823456, 1e-5])
    assert np.all(np.abs(kept - [2045.123456, 909.4823456, 1e-5]) < [1e-3, 2e-4, 1e-11])
    assert np.array_equal(simulator_floats(kept), kept)
    # resync: from the nearest point on, that point dropped; a first point not exactly under the car is kept
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    assert np.array_equal(resync(pts, np.array([1.0, 0.0])), pts[2:])
    assert np.array_equal(resync(pts, np.array([-0.5, 0.0])), pts)
    assert np.array_equal(resync(pts, np.array([0.0, 0.0])), pts[1:])
    # the last point of a path is never driven
    path = SimPath()
    path.points = pts.copy()
    driven = [path.tick() for _ in range(5)]
    assert [p is None for p in driven] == [False, False, False, True, True]
    # gating: the first telemetry is full, then null until a control and a tick
    gate = Gating()
    assert gate.emit() and not gate.emit()
    gate.on_tick()
    assert not gate.emit()
    gate.on_control()
    gate.on_tick()
    assert gate.emit() and not gate.emit()
    # websocket-sharp's 1016-byte fragments
    assert [len(f) for f in fragments("x" * 2500)] == [1016, 1016, 468]


# --- the handshake, the frames ------------------------------------------------------------------

def test_the_handshake_passes_websocket_sharps_checks_and_nothing_is_sent_first(udacity_map):
    # the watchdog (a "manual" after silence) well past the 0.5 s this test listens, even on a loaded machine
    server = build_server(udacity_map, "idm", port=0, watchdog=30.0)
    with ServerThread(server) as running:
        key = base64.b64encode(os.urandom(16)).decode()
        request = (f"GET {URI_PATH} HTTP/1.1\r\nUser-Agent: websocket-sharp/1.0\r\nUpgrade: websocket\r\n"
                   f"Connection: Upgrade\r\nHost: 127.0.0.1:{running.port}\r\nSec-WebSocket-Key: {key}\r\n"
                   "Sec-WebSocket-Version: 13\r\n\r\n")
        with socket.create_connection(("127.0.0.1", running.port), timeout=10) as sock:
            sock.sendall(request.encode())
            response = b""
            while b"\r\n\r\n" not in response:
                response += sock.recv(4096)
            head, _, rest = response.partition(b"\r\n\r\n")
            lines = head.decode().split("\r\n")
            version, status = lines[0].split()[:2]
            headers = {k.strip().lower(): v.strip() for k, v in (line.split(":", 1) for line in lines[1:])}
            assert version == "HTTP/1.1" and status == "101"
            assert "websocket" in headers["upgrade"].lower() and "upgrade" in headers["connection"].lower()
            accept = base64.b64encode(hashlib.sha1((key + "258EAFA5-E914-47DA-95CA-C5AB0DC85B11").encode()).digest())
            assert headers["sec-websocket-accept"] == accept.decode()
            assert "sec-websocket-protocol" not in headers and "sec-websocket-extensions" not in headers
            assert headers.get("sec-websocket-version", "13") == "13"
            sock.settimeout(0.5)  # the server speaks only when spoken to: no Engine.IO open packet, no 40
            try:
                first = rest or sock.recv(64)
            except socket.timeout:
                first = b""
            assert first == b""


def test_read_frame_classifies_what_the_plugin_can_send():
    assert read_frame('42["telemetry",{"x":1}]') == ("telemetry", {"x": 1})
    assert read_frame('42["telemetry",null]').kind == "null"
    assert read_frame("2").kind == "ping"
    assert read_frame("3").kind == "engine"
    assert read_frame('42["manual",{}]') == ("event", "manual")
    assert read_frame('42["telemetry",[1,2]]').kind == "bad-telemetry"
    for bad in ["", "hello", "42", "42[", "42[]", '42["a",1,2]', "42[1,{}]", b"\x00\x01"]:
        assert read_frame(bad).kind == "malformed", bad
    deep = read_frame('42["telemetry",' + "[" * 100_000 + "]" * 100_000 + "]")  # before: a RecursionError
    assert deep.kind == "malformed" and "deep" in deep.data


# --- the double drives the server for minutes ----------------------------------------------------

def test_the_fsm_drives_the_double_for_minutes_without_an_incident(udacity_map):
    server = build_server(udacity_map, "fsm", port=0, watchdog=LOCKSTEP_WATCHDOG)
    sim = DoubleSimulator(udacity_map, seed=3)
    with ServerThread(server) as running, sim_connect(running.port) as ws:
        headers = ws.response.headers
        assert ws.response.status_code == 101
        assert "Sec-WebSocket-Protocol" not in headers and "Sec-WebSocket-Extensions" not in headers
        stats = drive_lockstep(sim, uri(running.port), int(150 / DT), np.random.default_rng(3), connection=ws,
                               timeout=60)
    assert stats.problems == []  # every reply decodable, control to full and manual to null telemetries
    assert stats.nulls > 0.1 * stats.full  # the gating's null telemetries were there and answered
    consumed = np.bincount(stats.consumed)
    assert consumed[0] == 0 and consumed[1] > 0 and consumed[2] > 0 and consumed[3:].sum() < 0.05 * consumed.sum()
    assert server.controls == stats.full
    assert not server.notes.counts.keys() - {"restart: the first telemetry", "disconnect"}  # no problem at all
    assert sim.judge.incidents == {"speed": 0, "accel": 0, "jerk": 0, "lane": 0, "collision": 0}, (
        sim.judge.max_acc, sim.judge.max_jerk)
    speeds = np.array(sim.judge.speeds)
    assert 44.0 < speeds.mean() / MPH < 50.0  # from rest, among traffic at 40-60 mph
    assert server.session.decisions >= 140 and server.session.restarts == 1
    assert len(sim.judge.lanes) >= 2  # it changed lanes (judged in the simulator's linear frame)
    assert sim.respawns > 3  # with their inflated first velocity (its correction: the next test)


def test_sensor_fusion_parked_cars_respawn_speed_and_wrapping(udacity_map):
    road = load_road(udacity_map)
    s = np.array([5.0, road.length - 20.0, 300.0, 400.0])
    x, y = road.to_xy(s, np.array([6.0, 6.0, -280.0, 10.0]))
    h = road.heading(s)
    v = np.array([20.0, 22.0, 0.0, 45.0 * 1.0])  # the last: a 45 mph respawn read as 45 m/s
    rows = np.column_stack([np.arange(4), x, y, v * np.cos(h), v * np.sin(h), np.zeros(4), np.zeros(4)])
    sensed = sense_traffic(rows, road, 50 * MPH, (5.0, 2.0))
    assert list(sensed.ids) == [0, 1, 3]  # the parked car 280 m off the road is dropped
    assert sensed.v[2] == pytest.approx(45.0 * MPH)
    assert np.allclose(sensed.d_dot, 0.0, atol=1e-6) and np.allclose(sensed.d_goal, [6.0, 6.0, 10.0])
    near = sensed.snapshot(road, 2.0, 120.0)  # the ego just past s = 0: the car 22 m behind it is near
    assert len(near.s) == 2 and road.ds(near.s[1], 2.0) == pytest.approx(-22.0, abs=1e-6)
    # a car moving sideways into another lane is predicted to end there; a slow drift is noise
    lateral = rows[[0, 0]].copy()
    n = np.array([np.sin(h[0]), -np.cos(h[0])])
    lateral[0, 3:5] += 2.5 * n
    lateral[1, 3:5] += 0.3 * n
    sensed = sense_traffic(lateral, road, 50 * MPH, (5.0, 2.0))
    assert sensed.d_goal[0] == 10.0 and sensed.d_dot[0] == pytest.approx(2.5, abs=1e-3)
    assert sensed.d_goal[1] == 6.0 and sensed.d_dot[1] == 0.0


# --- the World plays the simulator through the socket ---------------------------------------------

def test_the_world_as_simulator_drives_like_the_env_on_the_same_seed(udacity_map):
    import gymnasium as gym

    import envs  # noqa: F401

    seconds, seed = 60.0, 1
    config = env_config({"map": udacity_map, "traffic": "medium", "record_trace": True})
    server = build_server(udacity_map, "fsm", port=0, watchdog=LOCKSTEP_WATCHDOG)
    sim = WorldSimulator(load_road(udacity_map), config, seed)
    with ServerThread(server) as running:
        stats = drive_lockstep(sim, uri(running.port), int(seconds / DT), np.random.default_rng(seed), timeout=60)
    assert stats.problems == []
    bridge = judge(sim.world.take_trace(), (sim.world.ego_length, sim.world.ego_width),
                   **limits_from_config(config))
    env = gym.make("HighwayLoop-v0", config={**config, "time_limit": seconds})
    agent = agents.make("fsm")
    obs, info = env.reset(seed=seed)
    chunks, done = [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        chunks.append(info["trace"])
        done = terminated or truncated
    trace = {k: np.concatenate([c[k] for c in chunks]) for k in ("t", "x", "y", "yaw", "s", "d", "speed")}
    trace["others"] = {k: np.concatenate([c["others"][k] for c in chunks]) for k in ("x", "y", "yaw")}
    own = judge(trace, (sim.world.ego_length, sim.world.ego_width), **limits_from_config(config))
    for verdict in (bridge, own):  # per-tick figures aside: float32 points make 100 m/s³ of false jerk
        assert verdict.collisions == verdict.off_road == 0 and verdict.longest_straddle < 3.0
        assert verdict.smoothed_accel_violations == verdict.smoothed_jerk_violations == verdict.speed_violations == 0
    assert sim.collisions == sim.off_road == 0
    bridge_mph = sim.world.distance / sim.world.time / MPH
    own_mph = env.unwrapped.world.distance / env.unwrapped.world.time / MPH
    assert abs(bridge_mph - own_mph) < 0.5, (bridge_mph, own_mph)  # measured: 47.06 and 47.05 mph
    env.close()


# --- bad inputs -------------------------------------------------------------------------------

def test_bad_frames_are_ignored_or_answered_manual_and_logged_once(udacity_map, caplog):
    caplog.set_level(logging.INFO, logger="highway_loop.serve")
    server = build_server(udacity_map, "idm", port=0, watchdog=600.0)  # no manual of its own in between
    sim = DoubleSimulator(udacity_map, seed=0)
    with ServerThread(server) as running, sim_connect(running.port) as ws:
        first = sim.telemetry()
        ws.send(first)
        reply = ws.recv(timeout=30)
        assert reply.startswith('42["control"') and plugin_problem(reply) is None
        sim.on_control(*json.loads(reply[2:])[1].values())
        for bad in ["", "hello", "42[", '42["a",1,2]', b"\x00\x01", "40", "2", '42["foo",{"a":1}]', '42["foo",{}]']:
            ws.send(bad)
        tel = json.loads(first[2:])[1]
        for missing in ({k: v for k, v in tel.items() if k != "previous_path_x"},
                        {k: v for k, v in tel.items() if k != "previous_path_x"},
                        {**tel, "speed": "fast"}, {**tel, "previous_path_y": [1.0]},
                        {**tel, "previous_path_x": [True], "previous_path_y": [1.0]}):
            ws.send('42["telemetry",' + json.dumps(missing) + "]")
            assert ws.recv(timeout=30) == MANUAL
        ws.send('42["telemetry",[1,2]]')
        assert ws.recv(timeout=30) == MANUAL
        ws.send(NULL_TELEMETRY)
        assert ws.recv(timeout=30) == MANUAL  # the garbage got no reply at all: this is the null's
        sim.tick(2)
        ws.send(sim.telemetry())
        assert ws.recv(timeout=30).startswith('42["control"')  # the connection is fine and the drive goes on
    counts = server.notes.counts
    assert sum(n for k, n in counts.items() if k.startswith("malformed")) == 5 and counts["event 'foo'"] == 2
    assert counts["telemetry field previous_path_x"] == 3  # missing twice, then [True]
    assert counts["telemetry field speed"] == 1 and counts["telemetry field previous_path_y"] == 1
    logged = [r.getMessage() for r in caplog.records]
    assert sum("no field 'previous_path_x'" in m for m in logged) == 1  # logged once, counted again
    assert sum("'speed' must be a finite number, got 'fast'" in m for m in logged) == 1
    assert sum("differ in length (0 and 1)" in m for m in logged) == 1
    assert sum("an unknown event 'foo'" in m for m in logged) == 1
    for what in ("a binary frame", "not JSON", "no leading packet-type digit", "not a JSON array"):
        assert sum(what in m for m in logged) == 1, what


def test_a_stalled_simulator_gets_manual_from_the_watchdog(udacity_map):
    server = build_server(udacity_map, "idm", port=0, watchdog=0.3)
    sim = DoubleSimulator(udacity_map, seed=0)
    with ServerThread(server) as running, sim_connect(running.port) as ws:
        ws.send(sim.telemetry())
        assert ws.recv(timeout=30).startswith('42["control"')
        start = time.monotonic()
        assert ws.recv(timeout=5) == MANUAL  # silence: the watchdog restarts the loop
        first = time.monotonic() - start
        assert ws.recv(timeout=5) == MANUAL  # and again while the silence lasts
        assert 0.2 < first < 2.0
    assert server.notes.counts["stall"] >= 2


def test_a_locked_out_simulator_is_unlocked_by_an_empty_control(udacity_map):
    server = build_server(udacity_map, "idm", port=0)
    sim = DoubleSimulator(udacity_map, seed=0, locked=True)  # its first telemetry went to another server
    with ServerThread(server) as running, sim_connect(running.port) as ws:
        replies = []
        deadline = time.monotonic() + 10
        while EMPTY_CONTROL not in replies and time.monotonic() < deadline:
            ws.send(sim.telemetry())
            replies.append(ws.recv(timeout=30))
            time.sleep(0.01)
        assert replies[0] == MANUAL and replies[-1] == EMPTY_CONTROL
        sim.on_control([], [])
        sim.tick(1)
        text = sim.telemetry()
        assert text != NULL_TELEMETRY  # unlocked: a full telemetry after the next tick
        ws.send(text)
        assert ws.recv(timeout=30).startswith('42["control"')
    assert server.notes.counts["locked out"] == 1


def test_a_reconnecting_simulator_carries_on_where_it_was(udacity_map):
    server = build_server(udacity_map, "fsm", port=0, watchdog=LOCKSTEP_WATCHDOG)
    sim = DoubleSimulator(udacity_map, seed=5)
    rng = np.random.default_rng(5)
    with ServerThread(server) as running:
        for k in range(4):  # the simulator drops and reopens its connection (abruptly, no close frame)
            with sim_connect(running.port) as ws:
                drive_lockstep(sim, uri(running.port), int((k + 1) * 10 / DT), rng, connection=ws, timeout=60)
                ws.socket.shutdown(socket.SHUT_RDWR)
            time.sleep(0.05)
        for _ in range(5):  # a tight reconnect loop: connections opened and dropped at once
            with sim_connect(running.port) as ws:
                ws.socket.shutdown(socket.SHUT_RDWR)
        with sim_connect(running.port) as ws:
            drive_lockstep(sim, uri(running.port), int(50 / DT), rng, connection=ws, timeout=60)
    assert server.connections == 10 and server.notes.counts["reconnect"] == 9
    assert server.session.restarts == 1  # the previous path matched every time: no fresh start
    assert sim.judge.incidents == {"speed": 0, "accel": 0, "jerk": 0, "lane": 0, "collision": 0}


def test_a_car_off_the_maps_road_is_answered_and_named(udacity_map):
    server = build_server(udacity_map, "idm", port=0)
    sim = DoubleSimulator(udacity_map, seed=0)
    sim.car = sim.car + 80.0  # a telemetry from another map's coordinates
    reply = server.answer(sim.telemetry())
    assert plugin_problem(reply) is None
    assert server.notes.counts["off the map"] == 1


def test_the_planner_failing_answers_manual(udacity_map, monkeypatch):
    server = build_server(udacity_map, "idm", port=0)
    sim = DoubleSimulator(udacity_map, seed=0)

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(server.session.planner, "decide", broken)
    assert server.answer(sim.telemetry()) == MANUAL
    assert server.notes.counts["planner failure"] == 1


# --- the command line ---------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--map", "/no/such/map.csv"], "does not exist"),
    (["--port", "70000"], "--port must be in 0..65535"),
    (["--port", "x"], "expected a whole number"),
    (["--agent", "teleport"], "unknown driver 'teleport'"),
    (["--agent", "ppo"], "needs its model file: --agent ppo=PATH.zip"),
    (["--agent", "ppo=/no/such/model.zip"], "does not exist"),
    (["--agent", "fsm=x.zip"], "takes no model file"),
    (["--decision-period", "0.03"], "decision_period"),
    (["--watchdog", "0"], "--watchdog"),
    (["--log", "/"], "--log"),
])
def test_bad_serve_arguments_exit_2_with_a_message(udacity_map, args, message, capsys):
    argv = ["serve", "--map", udacity_map, "--port", "0", *args]
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_port_in_use_is_a_clear_error(udacity_map, capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(SystemExit) as exit_:
            main(["serve", "--map", udacity_map, "--port", str(taken.getsockname()[1])])
    assert exit_.value.code == 2
    assert "cannot listen on 127.0.0.1:" in capsys.readouterr().err
