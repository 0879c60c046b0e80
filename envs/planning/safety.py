"""The safety filter: candidate trajectories vetted against the predicted traffic.

Traffic is predicted from the moment the new trajectory starts: constant speed along the road,
and a car in mid lane change finishing it at its current lateral rate. For every candidate and
every sample time the ego's box (with a margin) must not overlap a car's, a car ahead in the same
lane must stay at a time gap (TIV) of at least ``tiv_min``, and a car the ego moves in front of
(a new follower) must keep at least ``tiv_min`` behind it. All candidates at once,
numba-compiled. (Keeping the comfortable headway is the executor's cost, not a safety rule.)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from envs.sim.primitives import held_position_velocity


@njit(cache=True)
def vet_candidates(cs: np.ndarray, cd: np.ndarray, T_s: np.ndarray, T_d: np.ndarray,
                   times: np.ndarray, car_s: np.ndarray, car_d: np.ndarray, car_v: np.ndarray,
                   car_d_dot: np.ndarray, car_d_goal: np.ndarray, car_length: np.ndarray,
                   car_width: np.ndarray, car_in_ego_lane: np.ndarray, ego_length: float,
                   ego_width: float, loop_length: float, margin_s: float, margin_d: float,
                   tiv_min: float, min_gap: float):
    """Safety verdict of every candidate.

    ``car_s`` etc. describe the nearby cars at the start of the candidates (t = 0);
    ``car_in_ego_lane`` marks cars behind the ego in its own lane at the start, whose following
    distance is their own business (the ego cannot make room behind itself).
    Returns (safe bool (K,), first unsafe car index (K,) or −1).
    """
    K = cs.shape[0]
    safe = np.ones(K, dtype=np.bool_)
    culprit = -np.ones(K, dtype=np.int64)
    half_loop = 0.5 * loop_length
    for k in range(K):
        for ti in range(times.shape[0]):
            t = times[ti]
            es, ev = held_position_velocity(cs[k], T_s[k], t)
            ed, _ = held_position_velocity(cd[k], T_d[k], t)
            for c in range(car_s.shape[0]):
                cs_t = car_s[c] + car_v[c] * t
                cd_t = car_d[c] + car_d_dot[c] * t
                # a changing car stops at its target lane centre
                if (car_d_dot[c] > 0.0 and cd_t > car_d_goal[c]) or (car_d_dot[c] < 0.0 and cd_t < car_d_goal[c]):
                    cd_t = car_d_goal[c]
                ds = (cs_t - es + half_loop) % loop_length - half_loop
                lateral = abs(cd_t - ed) - 0.5 * (car_width[c] + ego_width)
                if lateral >= margin_d:
                    continue
                gap = abs(ds) - 0.5 * (car_length[c] + ego_length)
                if gap < margin_s:
                    safe[k] = False
                    culprit[k] = c
                    break
                if ds > 0.0:  # a car ahead of the ego in its path
                    if gap < min_gap + tiv_min * ev:
                        safe[k] = False
                        culprit[k] = c
                        break
                elif not car_in_ego_lane[c] and gap < min_gap + tiv_min * car_v[c]:
                    safe[k] = False  # cutting in ahead of a car too closely
                    culprit[k] = c
                    break
            if not safe[k]:
                break
    return safe, culprit
