"""The traffic kernels' named state: the groups of arrays one tick reads and writes.

:func:`envs.sim.traffic_tick.tick` reads five named groups instead of a long positional list, each
built in one place (``Traffic.__init__``): ``cars`` (:class:`CarState`), ``drivers``
(:class:`DriverParams`), ``geometry`` (:class:`LaneGeometry`, built by :func:`lane_geometry`),
``model`` (:class:`ModelConstants`) and ``scratch`` (:class:`Scratch`); a task's closed lanes and
ramps come in as :class:`Closures`. Per-vehicle arrays that the kernel also reads for the ego have
N+1 entries, index N being the ego; the others have N.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from envs.errors import require
from envs.sim.lanes import lane_centre

# --- compiled without numba's runtime -----------------------------------------------------------
#
# The kernels that run ticks are compiled without numba's runtime (``_nrt=False``): they allocate
# nothing, and with the runtime every array taken out of a named group at a use site costs a
# reference-count increment and decrement (calls, with atomic updates) - measured, about a quarter
# of a tick. Without it an allocation in such a kernel fails to compile, loudly.

NO_RUNTIME = {"_nrt": False}
"""numba options of a kernel that allocates nothing: compiled without numba's runtime (above)."""


# --- the kernels' named state ---------------------------------------------------------------------
#
# The tick kernel reads five groups instead of a long positional list, each built in one place
# (Traffic.__init__). Per-vehicle arrays that the kernel also reads for the ego have N+1 entries,
# index N being the ego; the others have N.


class LaneGeometry(NamedTuple):
    """The road as the traffic sees it: lane offsets and the θ(s), κ(s) tables along the loop."""

    loop_length: float        # m, length L of the reference line; s wraps there
    lane_width: float         # m
    centre: np.ndarray        # (lanes,) m, d of each lane's centre
    total: np.ndarray         # (lanes,) m, length of each lane's centre line round the loop
    grid_step: float          # m, spacing of the node tables (the loop holds M of them exactly)
    kappa_nodes: np.ndarray   # (M+1,) 1/m, reference-line curvature at s = i·grid_step (node M = node 0)
    theta_nodes: np.ndarray   # (M+1,) rad, heading change θ(s) = ∫κ ds from s = 0 at the nodes
    closed_lane: np.ndarray   # (m,) int64, the lane of each closed stretch (a task's closures; m = 0: none) ...
    closed_start: np.ndarray  # (m,) m, ... where it starts, in [0, L) ...
    closed_length: np.ndarray  # (m,) m, ... and its length along the reference line
    ramp_lane: int            # index of the ramp lane beside the right edge (the road's lane count; -1: no
    #                           ramps); the lane after it holds the cars parked off the road
    on_s: np.ndarray          # (r,) m, where each on-ramp's acceleration lane begins ...
    on_length: np.ndarray     # (r,) m, ... its length ...
    on_speed: np.ndarray      # (r,) m/s, ... the speed at which a car enters it ...
    on_interval: np.ndarray   # (r,) s, ... and the time between two entries (inf: none)
    off_s: np.ndarray         # (q,) m, where each off-ramp leaves the road (its deceleration lane's end) ...
    off_length: np.ndarray    # (q,) m, ... the deceleration lane's length ...
    off_share: np.ndarray     # (q,) the share of the cars passing its approach point that want to leave ...
    off_approach: np.ndarray  # (q,) m, ... that point's distance before the ramp


class CarState(NamedTuple):
    """What changes as the cars drive, plus their bodies (length, width)."""

    s: np.ndarray                 # (N+1,) m, station in [0, L); [N] is the ego's, set each tick
    v: np.ndarray                 # (N+1,) m/s, true speed along the lane; [N] the ego's
    length: np.ndarray            # (N+1,) m; [N] the ego's
    d: np.ndarray                 # (N,) m, lateral offset
    a: np.ndarray                 # (N,) m/s², acceleration of the last tick
    lane: np.ndarray              # (N,) int64, the lane the car is in or heading to
    lane_from: np.ndarray         # (N,) int64, the lane it is leaving (= lane unless changing)
    changing: np.ndarray          # (N,) bool, in a lane change
    began_change: np.ndarray      # (N,) bool, began a change in the last tick
    lane_change_time: np.ndarray  # (N,) s of the nominal quintic done in the current change (its pace
    #                               falls with the speed, see lane_change_pace)
    cooldown_left: np.ndarray     # (N,) s, until the car may change again
    next_decision: np.ndarray     # (N,) s, until the car next considers a change
    width: np.ndarray             # (N,) m
    lane_changes: np.ndarray      # (1,) int64, lane changes begun since reset
    exit_wish: np.ndarray         # (N,) int64, the off-ramp a car wants to leave by (-1: none)
    ramp_clock: np.ndarray        # (r,) s until each on-ramp lets its next car in
    ramp_seed: np.ndarray         # (1,) uint64, state of the ramps' random draws (the exit wishes)


class DriverParams(NamedTuple):
    """Each driver's IDM / MOBIL parameters, fixed at reset; [N] is the model of the ego."""

    desired_speed: np.ndarray         # (N+1,) m/s, IDM v0
    time_headway: np.ndarray          # (N+1,) s, IDM T
    min_gap: np.ndarray               # (N+1,) m, IDM s0
    max_accel: np.ndarray             # (N+1,) m/s², IDM a
    comfort_decel: np.ndarray         # (N+1,) m/s², IDM b
    politeness: np.ndarray            # (N,) MOBIL p
    lane_change_duration: np.ndarray  # (N,) s, lateral motion of a change
    lowest_lane: np.ndarray           # (N,) int64: the innermost lane the car may use (0: any; trucks keep right)
    keep_right_bias: np.ndarray       # (N,) m/s² added to the incentive of a change rightwards, taken off leftwards


class ModelConstants(NamedTuple):
    """The constants of the traffic model shared by every car (configs/traffic.yaml idm, mobil)."""

    delta: float              # IDM acceleration exponent
    max_decel: float          # m/s², physical braking cap
    threshold: float          # m/s², MOBIL incentive threshold
    safe_decel: float         # m/s², the most a new follower may be made to brake
    ego_safe_decel: float     # m/s², the same when the new follower is the ego
    decision_interval: float  # s between a car's lane-change considerations
    cooldown: float           # s after a change before the next
    min_speed: float          # m/s, slower cars start no change
    max_lateral_slope: float  # tan of the largest yaw of a change: lateral rate <= speed x this
    first_block: int          # index of the first stationary block of a closure (N: none); blocks never move
    closure_bias: float       # m/s², MOBIL's mandatory incentive to leave a lane closed within ...
    closure_lookahead: float  # m ahead


class Scratch(NamedTuple):
    """Work space of the kernel, all of it derived from the state (zeros until the first tick, so
    that two copies compare equal). Some of it is kept between ticks while what it derives from
    is unchanged: ``order`` stays sorted by s (a warm start for the insertion sort), ``lists`` /
    ``counts`` stay while the order and every lane set stay (``lane_sets``, ``lists_key``),
    ``leader`` / ``leader_from`` while the lists do, and ``two_root_ab`` while the drivers'
    a_max, b do (``root_of``). The rest is rewritten every tick before it is read."""

    order: np.ndarray   # (N,) int64, car indices by increasing s
    lists: np.ndarray   # (lanes, N+1) int64, s-sorted occupants of each lane
    counts: np.ndarray  # (lanes,) int64, occupants of each lane
    theta: np.ndarray   # (N+1,) rad, θ(s) of every vehicle this tick
    kappa: np.ndarray   # (N,) 1/m, κ(s) of every car this tick
    d_dot: np.ndarray   # (N,) m/s, lateral rates after the tick (the lateral phase writes them; see lateral_rates)
    lane_sets: np.ndarray    # (N,) int64, bit k set for each lane k a car occupied at the last fill of the lists ...
    lists_key: np.ndarray    # (3,) int64, ... and [filled yet (1), the ego's place in order, its lane set]
    two_root_ab: np.ndarray  # (N+1,) m/s², 2 √(a_max b) of each driver, for the IDM's interaction term ...
    root_of: np.ndarray      # (2, N+1) m/s², ... kept from the (a_max, b) here (renewed where they differ)
    travel: np.ndarray       # (N,) m each car moved along s in the last tick: how far the tick may have
    #                          unsorted ``order`` (the world's watch walks the order near the ego)
    leader: np.ndarray       # (N,) int64, the vehicle ahead of each car in the list of its lane (-1: alone) ...
    leader_from: np.ndarray  # (N,) int64, ... and, for a car changing lanes, in the list of the lane it leaves:
    #                          both kept while the lists are (they derive from nothing else)
    gap: np.ndarray          # (N,) m, bumper-to-bumper gap of each car to its leader this tick (inf: alone) ...
    closing: np.ndarray      # (N,) m/s, ... and the speed at which it closes in


NO_VALUES = np.zeros(0)
NO_INDICES = np.zeros(0, dtype=np.int64)


class Closures(NamedTuple):
    """What a task (``envs.task``) changes of the road as the traffic sees it: closed stretches of
    lanes and the stationary blocks that close them, and the ramps. With ramps the traffic has
    two lanes beyond the right edge: the ramp lane (closed but along the ramps' acceleration and
    deceleration lanes, its closed stretches given here too) and the parking lane, where the cars
    that left by an off-ramp wait for an on-ramp."""

    lane: np.ndarray          # (m,) int64, the lane of each closed stretch
    start: np.ndarray         # (m,) m, its start in [0, L)
    length: np.ndarray        # (m,) m along the reference line
    block_s: np.ndarray       # (b,) m, the centre of each block
    block_lane: np.ndarray    # (b,) int64
    block_length: np.ndarray  # (b,) m
    block_width: np.ndarray   # (b,) m
    on_s: np.ndarray = NO_VALUES           # (r,) m, each on-ramp's start (LaneGeometry has the meanings)
    on_length: np.ndarray = NO_VALUES      # (r,) m
    on_speed: np.ndarray = NO_VALUES       # (r,) m/s
    on_interval: np.ndarray = NO_VALUES    # (r,) s
    on_queue: np.ndarray = NO_INDICES   # (r,) int64, the cars of N that wait for it at reset
    off_s: np.ndarray = NO_VALUES          # (q,) m
    off_length: np.ndarray = NO_VALUES     # (q,) m
    off_share: np.ndarray = NO_VALUES      # (q,)
    off_approach: np.ndarray = NO_VALUES   # (q,) m

    @property
    def has_ramps(self) -> bool:
        return bool(self.on_s.size or self.off_s.size)


NO_CLOSURES = Closures(NO_INDICES, NO_VALUES, NO_VALUES, NO_VALUES, NO_INDICES, NO_VALUES, NO_VALUES)


def lane_geometry(road, lanes: int, lane_width: float, closures: Closures = NO_CLOSURES) -> LaneGeometry:
    """Curvature and heading change θ = ∫κ ds at the grid nodes, node M closing the loop; the
    closed stretches."""
    loop_length = float(road.length)
    kappa = np.asarray(road.kappa_grid, dtype=np.float64)
    m = kappa.shape[0]
    grid_step = loop_length / m  # the grid covers the loop exactly
    require(abs(grid_step - float(road.grid_step)) <= 1e-6 * grid_step, "road.grid_step",
            f"kappa_grid of {m} samples at {road.grid_step} m does not cover {loop_length} m")
    kappa_nodes = np.append(kappa, kappa[0])
    theta_nodes = np.concatenate([[0.0], np.cumsum(0.5 * (kappa_nodes[1:] + kappa_nodes[:-1]) * grid_step)])
    ramps = closures.has_ramps
    centres = lane_centre(np.arange(lanes + 2 * ramps), float(lane_width))  # the ramp and parking lanes beyond the edge
    require(bool(np.all(1.0 + np.outer(centres, kappa) > 0.0)), "road",
            "a lane centre lies beyond a centre of curvature (1 + kappa*d <= 0)")

    def floats(values) -> np.ndarray:
        return np.asarray(values, dtype=np.float64)

    return LaneGeometry(loop_length=loop_length, lane_width=lane_width, centre=centres,
                        total=loop_length + centres * theta_nodes[-1], grid_step=grid_step,
                        kappa_nodes=kappa_nodes, theta_nodes=theta_nodes,
                        closed_lane=np.asarray(closures.lane, dtype=np.int64),
                        closed_start=floats(closures.start), closed_length=floats(closures.length),
                        ramp_lane=lanes if ramps else -1, on_s=floats(closures.on_s),
                        on_length=floats(closures.on_length), on_speed=floats(closures.on_speed),
                        on_interval=floats(closures.on_interval), off_s=floats(closures.off_s),
                        off_length=floats(closures.off_length), off_share=floats(closures.off_share),
                        off_approach=floats(closures.off_approach))
