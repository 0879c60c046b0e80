"""`highway-loop serve` against the simulator's quirks, and the simulator's judge of a drive (live and replayed).

The double of ``tests/udacity_double.py`` switches each quirk on (:class:`Quirks`): sensor-fusion
``s``/``d`` zeroed or a loop off near the start/finish line, sensor fusion a tick older or newer
than the ego, 1-5 more ticks in flight varying from reply to reply, bursts of ``null`` telemetry,
cars cutting in at 1 s to collision, and a reconnect in the middle. Every drive is on
``configs/maps/bends.txt``, whose waypoints are 38 m apart as the real map's are (so its
piecewise-linear lane frame differs from a smooth one by over a metre), and is judged by the
double's own copy of the simulator's rules.
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest
from udacity_double import DT, EXTRA_DELAY, DoubleSimulator, Quirks, sim_connect, uri

from envs.sim.road import load_road
from training.bridges.udacity_judge import DriveJudge
from training.bridges.udacity_record import replay
from training.bridges.udacity_server import ServerThread, build_server
from training.bridges.udacity_sim import IN_FLIGHT_TICKS, drive_lockstep
from training.cli import main
from envs.units import MPH

BENDS = str(Path(__file__).resolve().parents[1] / "configs" / "maps" / "bends.txt")
WATCHDOG = 30.0
"""s: lock-step runs wait for every reply (the watchdog has its own test)."""
CLEAN = {"speed": 0, "accel": 0, "jerk": 0, "lane": 0, "collision": 0}


@pytest.fixture(scope="module")
def bends():
    return load_road(BENDS)


def drive(sim: DoubleSimulator, seconds: float, seed: int, *, in_flight=IN_FLIGHT_TICKS, record=None,
          reconnect_at: float | None = None):
    """Drive the server with ``sim`` for ``seconds`` simulated seconds; (server, lock-step stats)."""
    server = build_server(BENDS, "fsm", port=0, watchdog=WATCHDOG, recorder=record)
    rng = np.random.default_rng(seed)
    stats = []
    with ServerThread(server) as running:
        legs = [seconds] if reconnect_at is None else [reconnect_at, seconds]
        for end in legs:  # a reconnect: the connection dropped abruptly, a new one opened
            with sim_connect(running.port) as ws:
                stats.append(drive_lockstep(sim, uri(running.port), int(end / DT), rng, in_flight=in_flight,
                                            connection=ws, timeout=60))
                ws.socket.shutdown(socket.SHUT_RDWR)
    return server, stats


@pytest.mark.parametrize("name, quirks, in_flight, start_s", [
    ("zeroed near the wrap", Quirks(zeroed_near_wrap=True), IN_FLIGHT_TICKS, -700.0),
    ("fusion a tick older", Quirks(fusion_lag=-1), IN_FLIGHT_TICKS, 124.8),
    ("fusion a tick newer", Quirks(fusion_lag=1), IN_FLIGHT_TICKS, 124.8),
    ("1-5 ticks more in flight", Quirks(), EXTRA_DELAY, 124.8),
    ("bursts of null", Quirks(null_bursts=True), IN_FLIGHT_TICKS, 124.8),
])
def test_each_quirk_alone_costs_no_incident(bends, name, quirks, in_flight, start_s):
    start = start_s % bends.length
    sim = DoubleSimulator(BENDS, seed=11, quirks=quirks, start_s=start)
    server, (stats,) = drive(sim, 40.0, 11, in_flight=in_flight)
    assert stats.problems == [] and server.controls == stats.full
    assert "planner failure" not in server.notes.counts
    assert sim.judge.incidents == CLEAN, (name, sim.judge.max_acc, sim.judge.max_jerk)
    assert server.judge.verdict().incidents == 0
    if quirks.null_bursts:
        assert stats.nulls > 0.3 * stats.full
    if in_flight is EXTRA_DELAY:
        assert np.mean(stats.consumed) > 3.0  # the points driven per telemetry, 1-5 more than usual


def test_a_car_cutting_in_at_1_s_to_collision_is_met_by_the_filter(bends):
    sim = DoubleSimulator(BENDS, seed=4, quirks=Quirks(cut_in_every=12.0))
    server, (stats,) = drive(sim, 60.0, 4)
    assert sim.cut_ins >= 3 and stats.problems == []
    assert "planner failure" not in server.notes.counts  # the fallback planned every time, never a crash
    assert sim.judge.incidents["collision"] == 0, sim.judge.incidents
    assert server.judge.verdict().close_calls >= 1  # the judge saw them coming


def test_every_quirk_at_once_for_300_s(bends, tmp_path):
    quirks = Quirks(zeroed_near_wrap=True, fusion_lag=-1, null_bursts=True, cut_in_every=30.0)
    sim = DoubleSimulator(BENDS, seed=21, quirks=quirks, start_s=(124.8 - 2000.0) % bends.length)
    record = (tmp_path / "drive.jsonl").open("w", encoding="utf-8")
    server, legs = drive(sim, 300.0, 21, in_flight=EXTRA_DELAY, record=record, reconnect_at=120.0)
    record.close()
    assert all(leg.problems == [] for leg in legs) and server.connections == 2
    assert server.session.restarts == 1  # the reconnect carried on where it was
    assert sim.cut_ins >= 5
    assert sim.judge.incidents == CLEAN, (sim.judge.incidents, sim.judge.max_acc, sim.judge.max_jerk)
    speeds = np.array(sim.judge.speeds)
    assert speeds.mean() / MPH >= 44.0
    live = server.judge.verdict()
    assert live.incidents == 0 and abs(live.mean_mph - speeds.mean() / MPH) < 0.5
    assert live.line() in server.summary()  # what the server prints at the end
    # replayed offline through the same judge: the same verdict
    assert replay(str(tmp_path / "drive.jsonl")) == live
    lines = (tmp_path / "drive.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["map"] == BENDS and len(lines) == 1 + server.controls


def test_the_judge_flags_what_the_simulator_flags(bends):
    """A drive at 55 mph whose last 100 m leave the road in the simulator's frame."""
    judge = DriveJudge(bends.sim_frame, bends)
    s = 500.0 + np.arange(400) * 55 * MPH * DT
    d = np.where(np.arange(400) < 300, 10.0, 12.5)
    x, y = bends.to_xy(s, d)
    for k in range(0, 398, 2):  # a telemetry every other tick, the reply the rest of the drive
        judge.feed(x[k], y[k], x[k + 1:].tolist(), y[k + 1:].tolist(), None, x[k + 1:].tolist(), y[k + 1:].tolist())
    verdict = judge.verdict()
    assert verdict.ticks == 396 and verdict.speed == verdict.ticks
    assert verdict.lane > 50 and verdict.d_range[1] > 12.0 and verdict.incidents > verdict.speed
    driven = np.hypot(np.diff(x[:397]), np.diff(y[:397])).sum()
    assert verdict.mean_mph == pytest.approx(driven / (396 * DT) / MPH)


def test_record_and_replay_refuse_bad_paths_with_a_message(tmp_path, capsys):
    for argv, message in (
        (["serve", "--map", BENDS, "--port", "0", "--record", str(tmp_path)], "--record"),
        (["serve", "--map", BENDS, "--port", "0", "--record", "/no/such/dir/x.jsonl"], "--record: cannot write"),
        (["replay", str(tmp_path / "none.jsonl")], "does not exist"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"record": "highway-loop serve", "version": 1, "map": BENDS}) + "\n{oops\n")
    with pytest.raises(SystemExit) as exit_:
        main(["replay", str(bad)])
    assert exit_.value.code == 2 and f"{bad}:2: not a JSON line" in capsys.readouterr().err


def test_sensor_fusion_is_read_from_x_y_alone(bends):
    """Rows whose s and d read 0 or a loop off (near the start/finish line) sense the same cars as
    true rows; a row too fast to be a car even as the respawn artefact is dropped."""
    from training.bridges.udacity import sense_traffic

    s = np.array([bends.length - 20.0, 15.0, 300.0])
    x, y = bends.to_xy(s, np.array([2.0, 6.0, 10.0]))
    h = bends.heading(s)
    v = np.array([20.0, 21.0, 200.0])
    true = np.column_stack([np.arange(3), x, y, v * np.cos(h), v * np.sin(h), s, [2.0, 6.0, 10.0]])
    quirky = true.copy()
    quirky[0, 5:] = 0.0
    quirky[1, 5] += bends.length
    for rows in (true, quirky):
        sensed = sense_traffic(rows, bends, 50 * MPH, (5.0, 2.0))
        assert list(sensed.ids) == [0, 1]
        assert np.allclose(sensed.s, s[:2], atol=1e-6) and np.allclose(sensed.d, [2.0, 6.0], atol=1e-6)
