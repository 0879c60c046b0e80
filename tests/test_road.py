"""The road: loop length, Frenet round trips, curvature, smoothness, and the Udacity-format loader."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs.config import ConfigError
from envs.sim.road import DEFAULT_LENGTH, Road, load_road, read_udacity_map, write_udacity_map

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
    # drawn to cross the waypoint polygon, not through the waypoints: a few metres shorter
    assert abs(loaded.sim_frame.length - loaded.length) < 5.0 and 0.0 < road.length - loaded.length < 5.0
    sq = np.linspace(0, loaded.length, 5000, endpoint=False)
    x, y = loaded.to_xy(sq, 6.0)
    s2, d2 = loaded.to_frenet(x, y)
    assert np.abs(loaded.ds(s2, sq)).max() < 0.01 and np.abs(d2 - 6.0).max() < 0.01
    # the waypoints lie within the simulator frame's tolerance of the loaded reference line, on both sides
    s_w, d_w = loaded.to_frenet(xy[:, 0], xy[:, 1])
    assert np.abs(d_w).max() < 0.8 and d_w.min() < -0.05 and d_w.max() > 0.05
    assert road.sim_frame is None  # the generated loop has no simulator frame


def good_rows():
    xy = circle_waypoints(300.0, n=12)
    heading = np.arctan2(np.roll(xy, -1, 0)[:, 1] - xy[:, 1], np.roll(xy, -1, 0)[:, 0] - xy[:, 0])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return [[x, y, si, math.sin(h), -math.cos(h)] for (x, y), si, h in zip(xy, s, heading, strict=True)]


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
    # a 12-gon inscribed in a 300 m circle: the line crosses its sides, halfway between the circles
    # through its corners and touching its sides
    assert loaded.length == pytest.approx(2 * math.pi * 300.0 * (1 + math.cos(math.pi / 12)) / 2, rel=2e-3)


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


# --- maps the road refuses, and the ones it keeps ---------------------------------------------

def udacity_rows(xy: np.ndarray) -> list[list[float]]:
    """Rows ``x y s dx dy`` of a loop through ``xy`` with its normals to the right of travel."""
    ahead = np.roll(xy, -1, 0) - np.roll(xy, 1, 0)
    heading = np.arctan2(ahead[:, 1], ahead[:, 0])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return [[x, y, si, math.sin(h), -math.cos(h)] for (x, y), si, h in zip(xy, s, heading, strict=True)]


def figure_eight(n: int = 81, size: float = 200.0) -> np.ndarray:
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([size * np.sin(t), size * np.sin(t) * np.cos(t)])


def dumbbell(waist: float, n: int = 120) -> np.ndarray:
    """A counter-clockwise loop of two lobes whose sides come within ``waist`` metres of each
    other at x = 0 (curvature radius there ≈ 270 m; the lanes, to the right, face outwards)."""
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([400.0 * np.cos(t), np.sin(t) * (0.5 * waist + 300.0 * np.cos(t) ** 2)])


def test_a_self_crossing_map_is_refused_with_the_lines_of_both_parts(tmp_path):
    path = write_rows(tmp_path / "eight.txt", udacity_rows(figure_eight()))
    with pytest.raises(ConfigError, match="overlaps itself") as err:
        Road.from_udacity_file(path)
    message = str(err.value)
    assert message.startswith(str(path)) and message.count("near line") == 2
    # the lines named are those of the waypoints next to the crossing (x = 0: rows 1 and 42)
    lines = sorted(int(part.split()[0]) for part in message.split("near line ")[1:])
    assert lines == [1, 42]


@pytest.mark.parametrize("waist, clockwise, legal", [
    (30.0, True, True),     # lanes facing each other: 2 × (12 m + 2 m) = 28 m needed
    (26.0, True, False),
    (5.0, False, True),     # reference lines facing each other: 2 × 2 m = 4 m needed
    (3.8, False, False),
])
def test_parts_of_the_loop_must_stay_a_lane_width_apart_lanes_included(waist, clockwise, legal):
    xy = dumbbell(waist)[::-1] if clockwise else dumbbell(waist)
    if legal:
        road = Road(xy)
        # the two parts at the waist are distinct in Frenet too: each point maps back onto itself
        s = np.linspace(0.0, road.length, 4000, endpoint=False)
        for d in (0.0, road.width):
            x, y = road.to_xy(s, np.full_like(s, d))
            s2, d2 = road.to_frenet(x, y)
            assert np.abs(road.ds(s2, s)).max() < 0.01 and np.abs(d2 - d).max() < 0.01
    else:
        with pytest.raises(ConfigError, match=r"overlaps itself.*come within a lane width \(4 m\)"):
            Road(xy)


def test_a_curve_tighter_than_the_road_is_refused_and_a_30_m_circle_is_legal():
    for clockwise in (False, True):   # lanes outside, then inside, the 30 m circle
        road = Road(circle_waypoints(30.0, clockwise=clockwise))
        assert road.length == pytest.approx(2 * math.pi * 30.0, rel=1e-4)
    with pytest.raises(ConfigError, match=r"turns right with a radius of 13 m, tighter than the road's width "
                                          r"plus half a lane \(14 m\)"):
        Road(circle_waypoints(13.0, clockwise=True))
    with pytest.raises(ConfigError, match=r"turns left with a radius of 1.5 m"):
        Road(circle_waypoints(1.5))


@pytest.mark.parametrize("xy, message", [
    ([[0, 0], [1, 0], [2, 0], [3, 0]], "all 4 waypoints lie on one line"),
    ([[0, 0], [100, 0], [200, 0], [300, 1], [200, 0.5], [100, 0.5]], ":4: the loop turns by 180 degrees"),
    ([[0, 0], [100, 0], [100, 0], [100, 100], [0, 100]], ":3: repeats line 2"),
    ([[0, 0], [100, 0], [100, 100], [100, 0], [0, 100]], ":4: repeats line 2"),
    ([[0, 0], [300, 0], [300, 300], [1e300, 300], [0, 300]], ":4: x and y must be within ±1e+07 m"),
])
def test_degenerate_maps_are_refused_naming_the_line(tmp_path, xy, message):
    rows = [[x, y, i * 10.0, dx, dy] for i, (x, y, _, dx, dy) in enumerate(udacity_rows(np.array(xy, float)))]
    path = write_rows(tmp_path / "map.txt", rows)
    with pytest.raises(ConfigError) as err:
        Road.from_udacity_file(path)
    assert str(err.value).startswith(str(path)) and message in str(err.value), str(err.value)


def test_absurd_sizes_are_refused_before_building():
    import time
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"the loop is 1\.0\d+e\+06 m long; at most 100000 m"):
        Road(circle_waypoints(1.6e5, n=2000))
    with pytest.raises(ConfigError, match=r"cut every 0\.001 m is 1\.88e\+06 pieces; at most 1000000"):
        Road(circle_waypoints(300.0), step=1e-3)
    with pytest.raises(ConfigError, match=r"waypoint 1: coordinates must be finite and within ±1e\+07 m"):
        Road(np.vstack([[0.0, 0.0], [1e300, 0.0], circle_waypoints(300.0, n=10)[2:]]))
    assert time.perf_counter() - started < 2.0   # refused, not built (a 1e6 m loop took minutes)


def test_undecodable_and_oversized_files_name_the_file(tmp_path, monkeypatch):
    import envs.sim.road as road_module
    import envs.sim.road_checks as road_checks
    binary = tmp_path / "map.bin"
    binary.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(ConfigError, match=r"map\.bin:1: a binary file"):
        Road.from_udacity_file(binary)
    text = "\n".join(" ".join(str(v) for v in row) for row in good_rows()) + "\n"
    latin = tmp_path / "latin.txt"
    latin.write_bytes(text.encode() + "caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=rf"latin\.txt:{len(good_rows()) + 1}: not UTF-8 text"):
        read_udacity_map(latin)
    huge = tmp_path / "huge.txt"
    with huge.open("wb") as f:
        f.truncate(road_module.MAX_MAP_BYTES + 1)
    with pytest.raises(ConfigError, match=r"huge\.txt' is 16\.0 MiB; at most 16 MiB"):
        read_udacity_map(huge)
    monkeypatch.setattr(road_checks, "MAX_WAYPOINTS", 5)
    with pytest.raises(ConfigError, match=r"map\.txt:6: more than 5 waypoints"):
        read_udacity_map(write_rows(tmp_path / "map.txt", good_rows()))
    with pytest.raises(ConfigError, match="is not a file"):
        read_udacity_map(tmp_path)


def test_a_bom_and_a_pathlib_path_are_accepted(tmp_path):
    plain = write_rows(tmp_path / "plain.txt", good_rows())
    bom = tmp_path / "bom.txt"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = Road.from_udacity_file(plain), Road.from_udacity_file(str(bom))
    assert np.array_equal(a.pieces.cx, b.pieces.cx) and np.array_equal(a.pieces.cy, b.pieces.cy)
    assert np.array_equal(read_udacity_map(bom)[0], read_udacity_map(plain)[0])


def test_every_map_error_is_a_config_error_naming_the_file(tmp_path):
    cases = {"short.txt": good_rows()[:3], "eight.txt": udacity_rows(figure_eight()),
             "line.txt": [[i, 0.0, float(i), 0.0, -1.0] for i in range(6)]}
    for name, rows in cases.items():
        path = write_rows(tmp_path / name, rows)
        with pytest.raises(ConfigError) as err:
            load_road(path)
        assert str(path) in str(err.value)


def test_load_road_is_keyed_on_the_resolved_path_and_the_content(tmp_path, monkeypatch):
    path = write_rows(tmp_path / "map.txt", good_rows())
    first = load_road(path)
    assert load_road(str(path)) is first and load_road(path, 3, 4.0, 1.0) is first
    assert load_road(path, lanes=2) is not first
    # the same file rewritten: a new road, of the new loop
    write_rows(path, udacity_rows(circle_waypoints(400.0, n=12)))
    rewritten = load_road(path)
    assert rewritten is not first and rewritten.length == pytest.approx(first.length * 4.0 / 3.0, rel=2e-3)
    # the same relative path in another folder: that folder's file
    other = tmp_path / "other"
    other.mkdir()
    write_rows(other / "map.txt", good_rows())
    monkeypatch.chdir(tmp_path)
    here = load_road("map.txt")
    monkeypatch.chdir(other)
    there = load_road("map.txt")
    assert here is rewritten and there is not here and there.length == pytest.approx(first.length)
    default = load_road("default")
    assert load_road("default") is default and np.array_equal(default.pieces.cx, Road.default().pieces.cx)


def test_compiled_folds_along_the_loop_are_numpys_bit_for_bit(road):
    """``Road.wrap`` and ``loop_ds`` (what the compiled kernels use) skip the modulo's division
    where they can, and still give numpy's bits: on the loop, laps away, and at the edges."""
    from numba import njit

    from envs.sim.road import loop_ds

    @njit
    def all_ds(a, b, length):
        return np.array([loop_ds(a[i], b[i], length) for i in range(a.shape[0])])

    L = road.length
    rng = np.random.default_rng(2)
    edges = np.array([0.0, -0.0, L, -L, 0.5 * L, -0.5 * L, 2 * L, np.nextafter(L, 0.0), np.nextafter(0.5 * L, 0.0),
                      1e-300, -1e-300, np.inf, -np.inf, np.nan])
    s = np.concatenate([rng.uniform(0.0, L, 50000), rng.uniform(-3 * L, 4 * L, 50000), edges])
    with np.errstate(invalid="ignore"):
        want_wrap = np.mod(s, L)
        a, b = np.meshgrid(np.concatenate([s[:300], edges]), np.concatenate([s[50000:50300], edges]))
        a, b = a.ravel(), b.ravel()
        want_ds = np.mod(a - b + 0.5 * L, L) - 0.5 * L
    for got, want in ((road.wrap(s), want_wrap), (all_ds(a, b, L), want_ds)):
        assert np.array_equal(got.view(np.int64), want.view(np.int64)) or \
            np.array_equal(got, want, equal_nan=True) and np.array_equal(np.signbit(got), np.signbit(want))


def test_the_frame_of_one_point_is_the_frame_of_an_array(road):
    s = np.array([0.0, 123.4, road.length - 1e-9, 5000.5])
    d = np.array([2.0, 6.0, 10.0, -1.0])
    x, y, heading, kappa = road.frame(s, d)
    for k in range(len(s)):
        assert road.frame(float(s[k]), float(d[k])) == (x[k], y[k], heading[k], kappa[k])
    assert np.array_equal(road.curvature(s), road.frame(s, np.zeros(4))[3])  # s an array, d a number
    assert np.array_equal(road.to_xy(s, 6.0)[0], road.frame(s, np.full(4, 6.0))[0])
