"""The road: loop length, Frenet round trips, curvature, smoothness, and the Udacity-format loader."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.sim.road import DEFAULT_LENGTH, Road, read_udacity_map, write_udacity_map

DT = 0.02


def circle_waypoints(radius: float, n: int = 60, clockwise: bool = False) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    if clockwise:
        a = -a
    return np.column_stack([radius * np.cos(a), radius * np.sin(a)])


def test_default_loop_is_6946_m(road):
    assert abs(road.length - DEFAULT_LENGTH) < 1.0
    assert road.lanes == 3 and road.lane_width == 4.0


def test_default_loop_has_motorway_curves(road):
    radius = 1.0 / np.abs(road.kappa_grid).max()
    # tight enough that 50 mph in the outer lane is several m/s² of lateral acceleration
    lateral = (50 * 0.44704) ** 2 * np.abs(road.kappa_grid) / (1 + road.kappa_grid * 10.0)
    assert 100.0 < radius < 200.0
    assert lateral.max() > 3.0
    # and curves of both hands
    assert road.kappa_grid.min() < -1e-3 and road.kappa_grid.max() > 1e-3


def test_round_trip_under_1_cm_on_a_dense_grid(road):
    s = np.linspace(0.0, road.length, 20001)
    d = np.linspace(0.8, 11.2, 14)
    S, D = np.meshgrid(s, d)
    x, y = road.to_xy(S, D)
    s2, d2 = road.to_frenet(x, y)
    assert np.abs(road.ds(s2, S)).max() < 0.01
    assert np.abs(d2 - D).max() < 0.01
    # and from the map side: a point's Frenet image maps back onto the point
    x3, y3 = road.to_xy(s2, d2)
    assert np.hypot(x3 - x, y3 - y).max() < 0.01


def test_curvature_and_heading_of_a_circle():
    radius = 400.0
    ccw = Road(circle_waypoints(radius), step=1.0)
    assert ccw.length == pytest.approx(2 * math.pi * radius, rel=1e-5)
    s = np.linspace(0, ccw.length, 500, endpoint=False)
    assert np.allclose(ccw.curvature(s), 1.0 / radius, rtol=1e-4)
    cw = Road(circle_waypoints(radius, clockwise=True), step=1.0)
    assert np.allclose(cw.curvature(s), -1.0 / radius, rtol=1e-4)
    # heading: the direction of travel, perpendicular to the radius
    x, y = ccw.to_xy(s, 0.0)
    assert np.allclose(np.cos(ccw.heading(s)), -y / radius, atol=1e-4)
    # right normal points outward on a counter-clockwise circle
    xo, yo = ccw.to_xy(s, 5.0)
    assert np.allclose(np.hypot(xo, yo), radius + 5.0, atol=1e-6)


def test_lane_speed_factor_is_one_plus_kappa_d(road):
    """Driving constant ṡ along lane 2, the Cartesian speed is ṡ·(1 + κ·d)."""
    s_dot, d = 22.0, 10.0
    s = np.arange(0.0, road.length, s_dot * DT)
    x, y = road.to_xy(s, d)
    measured = np.hypot(np.diff(x), np.diff(y)) / DT
    mid = s[:-1] + 0.5 * s_dot * DT
    predicted = s_dot * (1.0 + road.curvature(mid) * d)
    assert np.abs(measured - predicted).max() < 1e-3
    assert measured.max() / 0.44704 > 51.0  # ṡ under the limit is not speed under the limit


def test_lane_lengths(road):
    for lane in range(3):
        assert road.lane_length(lane) == pytest.approx(road.length + 2 * math.pi * road.lane_center(lane), abs=0.05)


def test_quintic_reference_line_gives_smooth_cartesian_jerk(road):
    """Constant ṡ along each lane: per-tick jerk on the map points stays small (no knot spikes)."""
    for d in (2.0, 6.0, 10.0):
        s = np.arange(0.0, road.length + 10, 22.0 * DT)
        x, y = road.to_xy(s, d)
        jerk = np.hypot(np.diff(x, 3), np.diff(y, 3)) / DT**3
        assert jerk.max() < 7.0, d


# --- the Udacity-format loader -------------------------------------------------------------

def write_rows(path, rows):
    path.write_text("\n".join(" ".join(str(v) for v in row) for row in rows) + "\n")
    return path


def test_udacity_file_round_trip(tmp_path, road):
    path = tmp_path / "highway_map.csv"
    write_udacity_map(road, path)
    xy, s, normal = read_udacity_map(path)
    assert 170 <= len(xy) <= 190 and np.all(np.diff(s) > 0)
    loaded = Road.from_udacity_file(path)
    assert loaded.length == pytest.approx(road.length, abs=1.0)
    sq = np.linspace(0, loaded.length, 5000, endpoint=False)
    x, y = loaded.to_xy(sq, 6.0)
    s2, d2 = loaded.to_frenet(x, y)
    assert np.abs(loaded.ds(s2, sq)).max() < 0.01 and np.abs(d2 - 6.0).max() < 0.01
    # the waypoints lie on the loaded reference line
    s_w, d_w = loaded.to_frenet(xy[:, 0], xy[:, 1])
    assert np.abs(d_w).max() < 0.01


def good_rows():
    xy = circle_waypoints(300.0, n=12)
    heading = np.arctan2(np.roll(xy, -1, 0)[:, 1] - xy[:, 1], np.roll(xy, -1, 0)[:, 0] - xy[:, 0])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return [[x, y, si, math.sin(h), -math.cos(h)] for (x, y), si, h in zip(xy, s, heading)]


@pytest.mark.parametrize("mutate, message", [
    (lambda rows: rows[:3], "at least 4 waypoints"),
    (lambda rows: rows[:2] + [rows[2][:4]] + rows[3:], ":3: expected 5 columns"),
    (lambda rows: rows[:4] + [rows[4] + [1.0]] + rows[5:], ":5: expected 5 columns"),
    (lambda rows: rows[:1] + [["abc"] + rows[1][1:]] + rows[2:], ":2: non-numeric"),
    (lambda rows: rows[:3] + [[rows[3][0], rows[3][1], "nan", rows[3][3], rows[3][4]]] + rows[4:], ":4: non-finite"),
    (lambda rows: rows[:5] + [[rows[5][0], rows[5][1], rows[4][2], rows[5][3], rows[5][4]]] + rows[6:], ":6: s must increase"),
    (lambda rows: rows[:2] + [[*rows[2][:3], 2.0, 0.0]] + rows[3:], ":3: (dx, dy) must be a unit normal"),
    (lambda rows: [[*r[:3], -r[3], -r[4]] for r in rows], "point to the left of travel"),
])
def test_malformed_udacity_files_name_the_problem(tmp_path, mutate, message):
    path = write_rows(tmp_path / "map.txt", mutate(good_rows()))
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Road.from_udacity_file(path)


def test_good_small_file_loads(tmp_path):
    path = write_rows(tmp_path / "map.txt", good_rows())
    loaded = Road.from_udacity_file(path)
    assert loaded.length == pytest.approx(2 * math.pi * 300.0, rel=2e-3)


def test_missing_map_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        Road.from_udacity_file(tmp_path / "nope.csv")


def test_the_pieces_are_the_reference_line(road):
    """``road.pieces`` (what compiled kernels read) evaluates to the road's own map points."""
    from envs.sim.primitives import horner, locate
    pieces = road.pieces
    assert pieces.length == road.length and pieces.step == road.step
    assert pieces.cx.shape == pieces.cy.shape == (round(road.length / road.step), 6)
    s = np.linspace(0.0, road.length, 997, endpoint=False)
    x, y = road.to_xy(s, np.zeros_like(s))
    for k in range(0, s.size, 37):
        i, t = locate(s[k], pieces.step, pieces.cx.shape[0])
        assert horner(pieces.cx, i, t)[0] == pytest.approx(x[k], abs=1e-9)
        assert horner(pieces.cy, i, t)[0] == pytest.approx(y[k], abs=1e-9)


def test_max_curvature_bounds_the_curvature_between_samples(road):
    s = np.arange(0.0, road.length, 0.05)
    assert np.abs(road.curvature(s)).max() <= road.max_curvature * 1.001
    assert road.max_curvature == pytest.approx(np.abs(road.curvature(s)).max(), rel=1e-3)
