"""Jerk-minimising trajectories: boundary conditions, costs, holding the end state, and the
Cartesian limit check against an independent numpy computation on the default road."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy.integrate import simpson

from envs.planning import jmt

DT = 0.02
V_MAX, A_MAX, J_MAX = 50 * 0.44704, 10.0, 50.0
D_MIN, D_MAX = 0.8, 11.2


# --- polynomials ------------------------------------------------------------------------------

def random_states(rng, k):
    start = np.column_stack([rng.uniform(0, 7000, k), rng.uniform(-5, 30, k), rng.uniform(-8, 8, k)])
    end = np.column_stack([start[:, 0] + rng.uniform(-50, 150, k), rng.uniform(-5, 30, k),
                           rng.uniform(-8, 8, k)])
    return start, end, rng.uniform(0.5, 6.0, k)


def test_quintic_boundary_conditions():
    rng = np.random.default_rng(1)
    start, end, T = random_states(rng, 1000)
    c = jmt.quintic(start, end, T)
    assert c.shape == (1000, 6)
    no_hold = np.full(1000, np.inf)
    p0, v0, a0, _ = jmt.evaluate(c, np.zeros(1), no_hold)
    p1, v1, a1, _ = jmt.evaluate(c, T[:, None], no_hold)
    for got, want in ((p0, start[:, 0]), (v0, start[:, 1]), (a0, start[:, 2]),
                      (p1, end[:, 0]), (v1, end[:, 1]), (a1, end[:, 2])):
        np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-9)


def test_quartic_boundary_conditions():
    rng = np.random.default_rng(2)
    start, end, T = random_states(rng, 1000)
    c = jmt.quartic(start, end[:, 1], end[:, 2], T)
    assert c.shape == (1000, 6) and np.all(c[:, 5] == 0.0)
    no_hold = np.full(1000, np.inf)
    p0, v0, a0, _ = jmt.evaluate(c, np.zeros(1), no_hold)
    _, v1, a1, _ = jmt.evaluate(c, T[:, None], no_hold)
    for got, want in ((p0, start[:, 0]), (v0, start[:, 1]), (a0, start[:, 2]),
                      (v1, end[:, 1]), (a1, end[:, 2])):
        np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-9)


def test_quintic_is_the_minimum_jerk_one():
    """Adding any polynomial b with b, b', b'' zero at both ends (here t³(T − t)³) keeps the
    boundary conditions and adds exactly ε²·∫(b''')² to ∫j²: the cross term vanishes at the
    optimum (integrate by parts three times; the sixth derivative of a quintic is zero)."""
    rng = np.random.default_rng(3)
    start, end, T = random_states(rng, 50)
    c = jmt.quintic(start, end, T)
    base = jmt.jerk_cost(c, T)

    def integral_of_square(poly, upper):
        return P.polyval(upper, P.polyint(P.polymul(poly, poly)))

    for k in range(50):
        j = P.polyder(c[k], 3)
        bump = P.polyder(P.polymul([0, 0, 0, 1], P.polypow([T[k], -1], 3)), 3)
        extra = integral_of_square(bump, T[k])
        eps = math.sqrt(base[k] / extra)  # a change the size of the cost itself
        other = integral_of_square(P.polyadd(j, eps * bump), T[k])
        assert integral_of_square(j, T[k]) == pytest.approx(base[k], rel=1e-9)
        assert other - base[k] == pytest.approx(eps ** 2 * extra, rel=1e-6)


def test_jerk_cost_matches_numeric_integration():
    rng = np.random.default_rng(4)
    start, end, T = random_states(rng, 200)
    for c in (jmt.quintic(start, end, T), jmt.quartic(start, end[:, 1], end[:, 2], T)):
        cost = jmt.jerk_cost(c, T)
        for k in range(0, 200, 7):
            t = np.linspace(0.0, T[k], 2001)
            _, _, _, j = jmt.evaluate(c[k:k + 1], t, T[k:k + 1])
            numeric = simpson(j[0] ** 2, x=t)
            assert cost[k] == pytest.approx(numeric, rel=1e-8, abs=1e-9)


def test_evaluate_holds_the_end_state_past_T():
    rng = np.random.default_rng(5)
    start, end, T = random_states(rng, 100)
    c = jmt.quintic(start, end, T)
    pT, vT, _, _ = jmt.evaluate(c, T[:, None], T)
    later = T[:, None] + np.array([[1e-6, 0.3, 2.0, 10.0]])
    p, v, a, j = jmt.evaluate(c, later, T)  # t given per candidate: (K, n)
    np.testing.assert_allclose(p, pT + vT * (later - T[:, None]), atol=1e-9)
    np.testing.assert_allclose(v, np.broadcast_to(vT, v.shape), atol=1e-12)
    assert np.all(a == 0.0) and np.all(j == 0.0)
    # and before T it is the bare polynomial
    t = np.linspace(0.0, 0.5, 7)
    p_hold, _, _, _ = jmt.evaluate(c, t, T)
    np.testing.assert_allclose(p_hold, P.polyval(t[None, :], c.T[:, :, None], tensor=False), atol=1e-9)


def test_bad_input_raises():
    start = np.zeros((2, 3))
    with pytest.raises(ValueError, match="T"):
        jmt.quintic(start, start, np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="start"):
        jmt.quintic(np.zeros((2, 2)), start, np.ones(2))
    with pytest.raises(ValueError, match="end_vel"):
        jmt.quartic(start, np.ones(3), np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="coef"):
        jmt.evaluate(np.zeros((2, 5)), np.ones(3), np.ones(2))


# --- the Cartesian check against an independent computation -----------------------------------

def held(c, T, t):
    """Independent evaluation: numpy.polynomial up to T, then p(T) + v(T)(t − T)."""
    tt = np.minimum(t, T[:, None])
    p = P.polyval(tt, c.T[:, :, None], tensor=False)
    p_end = P.polyval(T, c.T, tensor=False)
    v_end = P.polyval(T, P.polyder(c.T, axis=0), tensor=False)
    return np.where(t > T[:, None], p_end[:, None] + v_end[:, None] * (t - T[:, None]), p)


def reference(road, cs, cd, T_s, T_d, n, history):
    """Verdicts by np.diff on road.to_xy points, every tick computed (no early exit).

    history is (3, 2) for all candidates or (K, 3, 2). Returns feasible, first tick (−1),
    maxima up to the first violation, and the cause of the first violation."""
    k = cs.shape[0]
    t = np.arange(1, n + 1) * DT
    s, d = held(cs, T_s, t[None, :]), held(cd, T_d, t[None, :])
    x, y = road.to_xy(s, d)
    hist = np.broadcast_to(history, (k, 3, 2))
    pts = np.concatenate([hist, np.stack([x, y], axis=-1)], axis=1)  # (K, n + 3, 2)
    speed = np.linalg.norm(np.diff(pts, 1, axis=1), axis=-1)[:, 2:] / DT
    accel = np.linalg.norm(np.diff(pts, 2, axis=1), axis=-1)[:, 1:] / DT ** 2
    jerk = np.linalg.norm(np.diff(pts, 3, axis=1), axis=-1) / DT ** 3
    causes = {"speed": speed > V_MAX, "accel": accel > A_MAX, "jerk": jerk > J_MAX,
              "d": (d <= D_MIN) | (d >= D_MAX)}
    bad = np.any(list(causes.values()), axis=0)
    feasible = ~bad.any(axis=1)
    first = np.where(feasible, -1, bad.argmax(axis=1) + 1)
    upto = np.where(feasible, n, first)
    mask = np.arange(n)[None, :] < upto[:, None]
    maxima = [np.where(mask, q, 0.0).max(axis=1) for q in (speed, accel, jerk)]
    cause = np.full(k, "", dtype=object)
    for name, flag in causes.items():
        hit = ~feasible & (cause == "") & flag[np.arange(k), np.maximum(first - 1, 0)]
        cause[hit] = name
    return feasible, first, maxima, cause


def random_candidates(rng, road, k):
    """A mix like the executor's: lane keeping and changes, gentle to violent, some off-road."""
    s0 = rng.uniform(0.0, road.length, k)
    v0 = rng.uniform(5.0, 22.0, k)
    a0 = rng.uniform(-2.0, 2.0, k)
    d0 = road.lane_center(rng.integers(0, 3, k)) + rng.uniform(-0.5, 0.5, k)
    T_s = rng.uniform(0.6, 5.0, k)
    T_d = rng.uniform(0.6, 5.0, k)
    v1 = np.clip(v0 + rng.normal(0.0, 5.0, k), 0.0, 26.0)
    a1 = np.where(rng.random(k) < 0.7, 0.0, rng.uniform(-2, 2, k))
    quartic = rng.random(k) < 0.5
    s1 = s0 + 0.5 * (v0 + v1) * T_s + rng.normal(0.0, 4.0, k)
    cs = np.where(quartic[:, None], jmt.quartic(np.column_stack([s0, v0, a0]), v1, a1, T_s),
                  jmt.quintic(np.column_stack([s0, v0, a0]), np.column_stack([s1, v1, a1]), T_s))
    d1 = np.where(rng.random(k) < 0.85, road.lane_center(rng.integers(0, 3, k)),
                  rng.uniform(-1.0, 13.0, k))
    cd = jmt.quintic(np.column_stack([d0, rng.uniform(-0.5, 0.5, k), np.zeros(k)]),
                     np.column_stack([d1, np.zeros(k), np.zeros(k)]), T_d)
    return cs, cd, T_s, T_d


def consistent_history(road, cs, cd):
    """The three points before each candidate on its own polynomials (t = −2dt, −dt, 0)."""
    t = np.array([-2 * DT, -DT, 0.0])
    s = P.polyval(t[None, :], cs.T[:, :, None], tensor=False)
    d = P.polyval(t[None, :], cd.T[:, :, None], tensor=False)
    x, y = road.to_xy(s, d)
    return np.stack([x, y], axis=-1)  # (K, 3, 2)


LIMITS = jmt.Limits(V_MAX, A_MAX, J_MAX, D_MIN, D_MAX)


def run_kernel(road, cs, cd, T_s, T_d, n, history):
    return jmt.check_candidates(jmt.CandidateSet(cs, cd, T_s, T_d), n, DT, history, jmt.road_pieces(road),
                                LIMITS)


def kernel_each(road, cs, cd, T_s, T_d, n, histories):
    """The kernel run candidate by candidate (each with its own history)."""
    out = [run_kernel(road, cs[i:i + 1], cd[i:i + 1], T_s[i:i + 1], T_d[i:i + 1], n, histories[i])
           for i in range(cs.shape[0])]
    return tuple(np.concatenate([o[j] for o in out]) for j in range(5))


@pytest.fixture(scope="module")
def mix(road):
    rng = np.random.default_rng(11)
    cs, cd, T_s, T_d = random_candidates(rng, road, 1500)
    return cs, cd, T_s, T_d, consistent_history(road, cs, cd)


def test_check_agrees_with_independent_numpy(road, mix):
    cs, cd, T_s, T_d, hist = mix
    n = 150
    feasible, first, vmax, amax, jmax = kernel_each(road, cs, cd, T_s, T_d, n, hist)
    r_feasible, r_first, (r_v, r_a, r_j), cause = reference(road, cs, cd, T_s, T_d, n, hist)
    np.testing.assert_array_equal(feasible, r_feasible)
    np.testing.assert_array_equal(first, r_first)
    np.testing.assert_allclose(vmax, r_v, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(amax, r_a, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(jmax, r_j, rtol=1e-6, atol=1e-4)
    # the mix exercises every limit, and has plenty of feasible candidates
    counts = {c: int(np.sum(cause == c)) for c in ("speed", "accel", "jerk", "d")}
    assert all(v >= 10 for v in counts.values()), counts
    assert 100 < feasible.sum() < 1400


def test_batch_equals_one_by_one(road, mix):
    cs, cd, T_s, T_d, hist = mix
    one_history = hist[0]  # the batch kernel takes one history for all candidates
    batch = run_kernel(road, cs, cd, T_s, T_d, 120, one_history)
    single = kernel_each(road, cs, cd, T_s, T_d, 120, np.broadcast_to(one_history, hist.shape))
    for b, s in zip(batch, single, strict=True):
        np.testing.assert_array_equal(b, s)


def test_early_exit_does_not_change_verdicts(road, mix):
    """A shorter horizon gives the verdict of the longer one cut at that horizon, and the
    maxima of a feasible candidate cover every tick (the reference computes all of them)."""
    cs, cd, T_s, T_d, hist = mix
    long_f, long_first, *_ = kernel_each(road, cs, cd, T_s, T_d, 150, hist)
    short_f, short_first, v, a, j = kernel_each(road, cs, cd, T_s, T_d, 60, hist)
    early = (long_first >= 1) & (long_first <= 60)
    np.testing.assert_array_equal(short_f, ~early)
    np.testing.assert_array_equal(short_first[early], long_first[early])
    assert np.all(short_first[~early] == -1)
    _, _, (r_v, r_a, r_j), _ = reference(road, cs, cd, T_s, T_d, 60, hist)
    np.testing.assert_allclose(a[short_f], r_a[short_f], rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(j[short_f], r_j[short_f], rtol=1e-6, atol=1e-4)


def test_start_inconsistent_with_history_is_rejected_at_once(road, mix):
    cs, cd, T_s, T_d, hist = mix
    feasible, *_ = kernel_each(road, cs, cd, T_s, T_d, 150, hist)
    ok = np.flatnonzero(feasible)[:100]
    cases = {
        "shifted 0.3 m back": hist[ok] - 0.3 * _unit_heading(hist[ok]),
        "a slower past (−1 m/s)": _reparameterised(road, cs[ok], cd[ok], -1.0),
        "a sideways jolt of 5 cm": hist[ok] + np.array([0.0, 0.05]) * np.array([[0], [0], [1]]),
    }
    for name, bad in cases.items():
        f, first, *_ = kernel_each(road, cs[ok], cd[ok], T_s[ok], T_d[ok], 150, bad)
        assert not f.any(), name
        assert np.all((first >= 1) & (first <= 3)), (name, first)
        r_f, r_first, _, _ = reference(road, cs[ok], cd[ok], T_s[ok], T_d[ok], 150, bad)
        np.testing.assert_array_equal(first, r_first)


def _unit_heading(hist):
    step = hist[:, 2] - hist[:, 1]
    return (step / np.linalg.norm(step, axis=1, keepdims=True))[:, None, :]


def _reparameterised(road, cs, cd, dv):
    """History of points driven dv m/s faster (slower if dv < 0) than the candidate starts."""
    t = np.array([-2 * DT, -DT, 0.0])[None, :]
    s = cs[:, :1] + (cs[:, 1:2] + dv) * t
    d = cd[:, :1] + cd[:, 1:2] * t
    x, y = road.to_xy(s, d)
    return np.stack([x, y], axis=-1)


def test_sampled_points_are_the_checked_points(road, mix):
    cs, cd, T_s, T_d, hist = mix
    pieces = jmt.road_pieces(road)
    no_limits = jmt.Limits(1e9, 1e9, 1e9, -1e9, 1e9)
    n = 150
    t = np.arange(1, n + 1) * DT
    for k in range(0, 300, 13):
        s, d = jmt.sample_candidate(cs[k], cd[k], T_s[k], T_d[k], n, DT)
        p_s, _, _, _ = jmt.evaluate(cs[k:k + 1], t, T_s[k:k + 1])
        p_d, _, _, _ = jmt.evaluate(cd[k:k + 1], t, T_d[k:k + 1])
        np.testing.assert_allclose(s, p_s[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(d, p_d[0], rtol=0, atol=1e-12)
        x, y = road.to_xy(s, d)
        pts = np.vstack([hist[k], np.column_stack([x, y])])
        one = jmt.CandidateSet(cs, cd, T_s, T_d).take(slice(k, k + 1))
        f, first, v, a, j = jmt.check_candidates(one, n, DT, hist[k], pieces, no_limits)
        assert f[0] and first[0] == -1
        # map coordinates reach ~1e3 m, whose rounding (~1e-13 m) over a 0.02 s tick is ~1e-11 m/s
        assert v[0] == pytest.approx(np.linalg.norm(np.diff(pts, axis=0), axis=1)[2:].max() / DT, rel=1e-10)
        assert j[0] == pytest.approx(np.linalg.norm(np.diff(pts, 3, axis=0), axis=1).max() / DT ** 3,
                                     rel=1e-6)


def test_committed_states_are_the_checked_points(road, mix):
    """What the executor commits (``sample_states``) is what ``check_candidates`` checked: the
    same positions bit for bit as ``sample_candidate``, rates that are the polynomials' own, and
    the checker's verdict and maxima are those of finite differences of the committed map points."""
    cs, cd, T_s, T_d, hist = mix
    pieces = jmt.road_pieces(road)
    n = 150
    t = np.arange(1, n + 1) * DT
    compared = {True: 0, False: 0}
    for k in range(0, 600, 7):
        states = jmt.sample_states(cs[k], cd[k], T_s[k], T_d[k], n, DT)
        assert states.shape == (n, 6)
        s, d = jmt.sample_candidate(cs[k], cd[k], T_s[k], T_d[k], n, DT)
        assert np.array_equal(states[:, 0], s) and np.array_equal(states[:, 3], d)
        for col, c, T in ((0, cs, T_s), (3, cd, T_d)):
            _, v, a, _ = jmt.evaluate(c[k:k + 1], t, T[k:k + 1])
            np.testing.assert_allclose(states[:, col + 1], v[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(states[:, col + 2], a[0], rtol=0, atol=1e-9)
        pts = np.vstack([hist[k], np.column_stack(road.to_xy(states[:, 0], states[:, 3]))])
        speed = np.linalg.norm(np.diff(pts, axis=0), axis=1)[2:] / DT
        accel = np.linalg.norm(np.diff(pts, 2, axis=0), axis=1)[1:] / DT ** 2
        jerk = np.linalg.norm(np.diff(pts, 3, axis=0), axis=1) / DT ** 3
        margins = np.array([V_MAX - speed.max(), A_MAX - accel.max(), J_MAX - jerk.max(),
                            d.min() - D_MIN, D_MAX - d.max()])
        if np.min(np.abs(margins)) < 1e-3 or not np.all(np.isfinite(margins)):
            continue  # too close to a limit for a verdict on points that agree to ~1e-12 m
        one = jmt.CandidateSet(cs, cd, T_s, T_d).take(slice(k, k + 1))
        verdict = jmt.check_candidates(one, n, DT, hist[k], pieces, LIMITS)
        legal = bool(np.all(margins > 0))
        assert verdict.feasible[0] == legal, k
        compared[legal] += 1
        if legal:
            assert verdict.max_speed[0] == pytest.approx(speed.max(), rel=1e-9)
            assert verdict.max_accel[0] == pytest.approx(accel.max(), rel=1e-6)
            assert verdict.max_jerk[0] == pytest.approx(jerk.max(), rel=1e-5)
    assert compared[True] >= 10 and compared[False] >= 10, compared


def test_nan_candidate_is_infeasible(road, mix):
    cs, cd, T_s, T_d, hist = mix
    cd_nan = cd[:3].copy()
    cd_nan[:, 3] = np.nan
    f, first, *_ = run_kernel(road, cs[:3], cd_nan, T_s[:3], T_d[:3], 100, hist[0])
    assert not f.any() and np.all(first == 1)


# --- lane changes on the default road ---------------------------------------------------------

def lane_change(road, s0, speed, d0, d1, T, history_ticks):
    cs = jmt.quintic([[s0, speed, 0.0]], [[s0 + speed * T, speed, 0.0]], [T])
    cd = jmt.quintic([[d0, 0.0, 0.0]], [[d1, 0.0, 0.0]], [T])
    t_hist = np.arange(-history_ticks + 1, 1) * DT  # driving the lane at constant speed before
    hist = np.column_stack(road.to_xy(s0 + speed * t_hist, np.full(history_ticks, d0)))
    return cs, cd, np.array([T]), hist


def tightest_curve(road):
    return float(np.argmax(np.abs(road.kappa_grid)) * road.grid_step)


@pytest.mark.parametrize("where", ["straight", "tightest curve", "elsewhere", "across the loop's end"])
def test_lane_change_6_to_2_in_3_s_is_feasible_and_in_half_a_second_is_not(road, where):
    s0 = {"straight": 20.0, "tightest curve": tightest_curve(road) - 30.0, "elsewhere": 3333.0,
          "across the loop's end": road.length - 25.0}[where]
    n = 200
    cs, cd, T, hist = lane_change(road, s0, 20.0, 6.0, 2.0, 3.0, 3)
    f, first, v, a, j = run_kernel(road, cs, cd, T, T, n, hist)
    assert f[0] and first[0] == -1, (v, a, j)
    assert v[0] < V_MAX and a[0] < A_MAX and j[0] < J_MAX
    r_f, r_first, (r_v, r_a, r_j), _ = reference(road, cs, cd, T, T, n, hist)
    assert r_f[0] and (v[0], a[0], j[0]) == pytest.approx((r_v[0], r_a[0], r_j[0]), rel=1e-6)

    # the simulator's smoothed forms hold too, with 2.4 s of lane keeping before
    cs, cd, T, long_hist = lane_change(road, s0, 20.0, 6.0, 2.0, 3.0, 150)
    s, d = jmt.sample_candidate(cs[0], cd[0], T[0], T[0], n, DT)
    acc, jerk = jmt.smoothed_accel_jerk(long_hist, np.column_stack(road.to_xy(s, d)), DT)
    assert 0.5 < acc < 10.0 and 0.5 < jerk < 10.0

    cs, cd, T, hist = lane_change(road, s0, 20.0, 6.0, 2.0, 0.5, 3)
    f, first, v, a, j = run_kernel(road, cs, cd, T, T, n, hist)
    assert not f[0] and 1 <= first[0] <= 25


# --- the smoothed acceleration and jerk -------------------------------------------------------

def test_smoothed_on_a_circle_is_v2_over_r():
    r, v = 150.0, 20.0
    ang = v / r * np.arange(400) * DT
    xy = r * np.column_stack([np.cos(ang), np.sin(ang)])
    acc, jerk = jmt.smoothed_accel_jerk(xy[:200], xy[200:], DT)
    assert acc == pytest.approx(v * v / r, rel=2e-3)
    assert jerk < 1e-6


def test_smoothed_on_a_straight_with_constant_jerk():
    t = np.arange(600) * DT
    j0 = 4.0
    x = 10.0 * t + j0 * t ** 3 / 6  # a = j0·t, so the smoothed jerk is j0 and accel j0·t
    xy = np.column_stack([x, np.zeros_like(x)])
    acc, jerk = jmt.smoothed_accel_jerk(xy[:300], xy[300:], DT)
    assert jerk == pytest.approx(j0, rel=1e-6)
    assert acc == pytest.approx(j0 * (t[-1] - 0.2), rel=1e-9)  # the 0.2 s windows lag by 0.2 s


def test_smoothed_only_measures_the_candidate_ticks():
    """A violent history (already driven) does not count; a violent candidate does."""
    t = np.arange(400) * DT
    x = np.where(t < 2.0, 5.0 * t ** 2, 20.0 * t - 20.0)  # 10 m/s² until 2 s, then cruising
    xy = np.column_stack([x, np.zeros_like(x)])
    acc_late, _ = jmt.smoothed_accel_jerk(xy[:300], xy[300:], DT)
    acc_early, _ = jmt.smoothed_accel_jerk(xy[:60], xy[60:], DT)
    assert acc_late < 1e-9 and acc_early == pytest.approx(10.0, rel=1e-6)
    assert jmt.smoothed_accel_jerk(xy[:5], xy[5:10], DT) == (0.0, 0.0)  # too short to measure


def test_smoothed_agrees_with_the_judge(road):
    """The executor's gate and the outside judge measure the same thing on a lane change."""
    from training.evaluation import judge
    for T in (1.5, 2.0, 3.0):
        cs, cd, Ta, hist = lane_change(road, tightest_curve(road) - 40.0, 20.0, 10.0, 6.0, T, 150)
        s, d = jmt.sample_candidate(cs[0], cd[0], T, T, 200, DT)
        xy = np.column_stack(road.to_xy(s, d))
        acc, jerk = jmt.smoothed_accel_jerk(hist, xy, DT)
        pts = np.vstack([hist, xy])
        trace = {"x": pts[:, 0], "y": pts[:, 1], "yaw": np.zeros(len(pts)),
                 "d": np.r_[np.full(len(hist), 10.0), d]}
        verdict = judge.judge(trace, (4.8, 1.9))
        assert acc == pytest.approx(verdict.max_smoothed_accel, rel=0.02, abs=0.05)
        assert jerk == pytest.approx(verdict.max_smoothed_jerk, rel=0.02, abs=0.05)
        assert math.isfinite(acc) and math.isfinite(jerk)


# --- the first legal candidate ----------------------------------------------------------------

def test_first_legal_is_the_first_in_order_that_passes_every_check(road):
    """From one state, candidates gentle to violent in a random order: ``first_legal`` returns the
    first that ``check_candidates`` passes and ``smoothed_accel_jerk`` keeps under its bounds, with
    the points of ``sample_states`` and ``Road.to_xy`` bit for bit; with that one and those before
    it left out, the next such one."""
    rng = np.random.default_rng(5)
    s0, v0, d0, k = 2000.0, 20.0, 6.0, 400
    history = np.column_stack(road.to_xy(s0 + v0 * DT * np.arange(-127, 1), np.full(128, d0)))
    T_s, T_d = rng.uniform(0.8, 5.0, k), rng.uniform(1.0, 4.0, k)
    cs = jmt.quartic(np.tile([s0, v0, 0.0], (k, 1)), rng.uniform(0.0, 30.0, k), np.zeros(k), T_s)
    d_goal = road.lane_center(rng.integers(0, 3, k)) + rng.normal(0.0, 0.1, k)
    cd = jmt.quintic(np.tile([d0, 0.0, 0.0], (k, 1)), np.column_stack([d_goal, np.zeros(k), np.zeros(k)]), T_d)
    candidates = jmt.CandidateSet(cs, cd, T_s, T_d)
    limits = jmt.Limits(V_MAX, A_MAX, J_MAX, D_MIN, D_MAX, 0.95, 125)
    bound = 3.0  # m/s², m/s³: tight, so that some candidates fail on the smoothed limits alone
    checks = jmt.PlanChecks(200, DT, jmt.road_pieces(road), limits, 10, 50, bound, bound)
    order = rng.permutation(k)
    feasible = jmt.check_candidates(candidates.take(order), 200, DT, history[-3:], jmt.road_pieces(road),
                                    limits).feasible
    passing = []
    for j in np.flatnonzero(feasible):
        i = order[j]
        states = jmt.sample_states(cs[i], cd[i], T_s[i], T_d[i], 200, DT)
        xy = np.column_stack(road.to_xy(states[:, 0], states[:, 3]))
        accel, jerk = jmt.smoothed_accel_jerk(history, xy, DT)
        if accel < bound and jerk < bound:
            passing.append((j, states, xy))
    # the mix has candidates failing per tick, failing only the smoothed limits, and passing
    assert len(passing) >= 5 and (~feasible).sum() >= 50 and feasible.sum() - len(passing) >= 5
    for (j, states, xy), (after, _, _) in zip(passing[:3], passing[1:4], strict=True):
        got, got_states, got_xy = jmt.first_legal(candidates, order[j:], history, 0, checks)
        assert got == order[j]
        assert np.array_equal(got_states, states) and np.array_equal(got_xy, xy)
        assert jmt.first_legal(candidates, order[j + 1:], history, 0, checks)[0] == order[after]
    none, empty_states, empty_xy = jmt.first_legal(candidates, order[~feasible], history, 0, checks)
    assert none == -1 and empty_states.shape == (0, 6) and empty_xy.shape == (0, 2)


@pytest.mark.parametrize("offsets, run, expected", [
    ([6.0, 6.0, 6.0], 7, 0),        # inside the lane all along: no run
    ([4.2, 4.5, 4.0], 7, 10),       # across the line all along: the run goes on
    ([4.2, 6.0, 4.1, 7.9], 7, 2),   # across, clear, then across twice: the trailing run only
    ([], 7, 7),                     # nothing kept: the run as it is now
])
def test_straddle_run_counts_the_trailing_ticks_across_a_lane_line(offsets, run, expected):
    assert jmt.straddle_run(run, np.array(offsets, dtype=np.float64), 4.0, 3, 0.95) == expected
