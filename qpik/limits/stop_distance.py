"""Distances along the certified stop: the stop after a command never closes on the arm itself or the scene.

:mod:`qpik.limits.certified_stop` simulates the stop after each command; this module checks
its joint trajectory q_0 … q_n (one row per tick) against the same capsule pairs as the
distance rows (:mod:`qpik.limits.distance`): every pair p keeps

    d_p(q_k) ≥ floor_p = min(FLOOR_SHARE · d_m,p, d_p(q_prev))

(half its margin d_m,p; a pair already closer at the previous command may not get closer
than it is). Half, not all of it: the distance rows keep the margin by steering the next
command, a stop cannot steer — held against the body at the margin, the stop after a command
drifts further before it is at rest (with the floor at d_m − 0.5 mm the probes of
tests/test_stream_collision.py had stops refused for that, 26 ticks in 2.5 s held against the
body). So the rows keep d_m, and the certified stop, whatever happens, keeps d_m/2: never
contact.

**The cheap bound first.** Over a stretch of the stop joint j moves at most
s_j = max_k |q_k,j − q_first,j| (rad). In modified DH, joint j turns about the z axis of
frame j through its origin o_j, and a point p fixed to link F ≥ j sits at most

    L_j,c = Σ_{j < k ≤ min(F, 7)} √(a_k² + d_k²) + [F = 8] d_flange + max(|p0_c|, |p1_c|)   (m)

from o_j whatever the configuration (the chain's translations, then the capsule's ends in
frame F; a segment's points are convex combinations of its ends), so the point moves at most
Σ_j L_j,c s_j. A distance between capsule a on link F_a and capsule b on link F_b > F_a does
not change under the joints both share, so it changes by at most
δ_p = Σ_{F_a < j ≤ F_b} L_j,b s_j (against an obstacle: Σ_{j ≤ F} L_j,c s_j): the pair's
lever row ``lever[p]`` (m/rad) dotted with s. A pair with d_p − δ_p ≥ floor_p (d_p at the
stretch's first tick) cannot reach its floor in it. The bound is applied to the whole stop
first (one exact evaluation of every pair: the usual case, far from everything); the pairs
it cannot clear are evaluated exactly at a tick, and next at the first tick where the bound
from there reaches their slack d_p − floor_p — every tick when close and fast, seldom when
far or slow.
"""

from __future__ import annotations

import numba
import numpy as np

from qpik.collision import capsule_world, link_frames, segment_segment
from qpik.scene import capsule_obstacle

EVALUATION_BUDGET = 200  # exact evaluations of the suspect pairs per tick, all stops tried together
FLOOR_SHARE = 0.5  # the share of a pair's margin the stop after a command always keeps (module doc)


class StopDistances:
    """The capsule pairs of one controller's :class:`qpik.limits.distance.DistanceRows`, in the
    form :func:`distance_failure` takes."""

    def __init__(self, rows):
        self.dh = rows.dh_table
        self.cap_frame = np.ascontiguousarray(rows.model.frame, dtype=np.int64)
        self.cap_geometry = rows.cap_geometry
        self.pairs, self.pair_margin = rows.pairs, rows.pair_margin
        self.kinds, self.params = rows.kinds, rows.params
        self.names = rows.names
        self.lever = pair_levers(self.dh, self.cap_frame, self.cap_geometry, self.pairs)
        C, K = len(self.cap_frame), len(self.pairs)
        self.frames = np.empty((9, 4, 4))
        self.w0, self.w1 = np.empty((C, 3)), np.empty((C, 3))
        # floor, last exact distance, two cached distance rows each followed by its configuration
        self.work = np.full((6, max(K, 7)), np.nan)


def pair_levers(dh, cap_frame, cap_geometry, pairs) -> np.ndarray:
    """The lever rows L (K, 7), m/rad, of the module doc: a pair's distance changes by at most
    L[p] · s when the joints move by at most s (rad)."""
    a, d, flange_d = dh[0], dh[1], dh[3, 0]
    links = np.hypot(a, d)  # |o_k − o_{k−1}| for k = 1 … 7 (0-based k − 1)
    lever = np.zeros((max(len(pairs), 1), 7))
    for p, (i, j, obstacle) in enumerate(pairs):
        if obstacle:
            moving, shared = int(i), 0
        else:
            moving = int(i) if cap_frame[i] > cap_frame[j] else int(j)
            shared = int(min(cap_frame[i], cap_frame[j]))
        F = int(cap_frame[moving])
        end = max(np.linalg.norm(cap_geometry[moving, 0:3]), np.linalg.norm(cap_geometry[moving, 3:6]))
        end += flange_d if F == 8 else 0.0
        for joint in range(shared + 1, min(F, 7) + 1):  # 1-based joints that move the pair
            lever[p, joint - 1] = np.sum(links[joint:min(F, 7)]) + end
    return lever


@numba.njit(cache=True)
def _pair_distance(p, w0, w1, cap_geometry, pairs, kinds, params, witness, normal):
    a, b = pairs[p, 0], pairs[p, 1]
    if pairs[p, 2]:
        return capsule_obstacle(w0[a], w1[a], cap_geometry[a, 6], kinds[b], params[b], witness, normal)
    _, _, dist = segment_segment(w0[a], w1[a], w0[b], w1[b])
    return dist - cap_geometry[a, 6] - cap_geometry[b, 6]


@numba.njit(cache=True)
def _all_distances(q, dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0, w1, out):
    link_frames(q, dh[0], dh[1], dh[2], dh[3, 0], frames)
    capsule_world(frames, cap_frame, cap_geometry[:, 0:3], cap_geometry[:, 3:6], w0, w1)
    witness, normal = np.empty(3), np.empty(3)
    for p in range(pairs.shape[0]):
        out[p] = _pair_distance(p, w0, w1, cap_geometry, pairs, kinds, params, witness, normal)


@numba.njit(cache=True)
def _cached_distances(q, keep, dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0, w1, work):
    """The row of ``work`` holding every pair's distance at q: the cache slots are rows 2 and
    4, their configurations rows 3 and 5 (the previous command and the command being checked:
    every ladder entry and the next tick ask for them again); a miss is computed into the
    slot that is not ``keep``."""
    for row in (2, 4):
        hit = True
        for i in range(7):
            hit = hit and work[row + 1, i] == q[i]
        if hit:
            return row
    row = 2 if keep != 2 else 4
    _all_distances(q, dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0, w1, work[row])
    for i in range(7):
        work[row + 1, i] = q[i]
    return row


@numba.njit(cache=True)
def distance_failure(traj, n, q_prev, dh, cap_frame, cap_geometry, pairs, lever, pair_margin, kinds, params,
                     frames, w0, w1, work, budget):
    """Check the stop's joint trajectory ``traj[:n]`` (module doc); returns (tick, pair) of the
    first pair below its floor, (−1, −1) if none, (−2, −1) past ``budget`` exact evaluations
    (the caller refuses the command: unverified is not safe), and the evaluations used. The bound is tried over the whole stop
    first; the pairs it cannot clear are evaluated exactly at a tick k, and again at the first
    later tick whose bound from k reaches the smallest slack d_p(q_k) − floor_p among them
    (so near contact and fast, every tick; far or slow, seldom)."""
    K = pairs.shape[0]
    floor, dist = work[0], work[1]
    at_prev = _cached_distances(q_prev, -1, dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0, w1, work)
    at_command = _cached_distances(traj[0], at_prev, dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0,
                                   w1, work)
    span = np.empty(7)
    for p in range(K):
        floor[p] = min(FLOOR_SHARE * pair_margin[p], work[at_prev, p])
        dist[p] = work[at_command, p]
    for i in range(7):
        s = 0.0
        for k in range(1, n):
            s = max(s, abs(traj[k, i] - traj[0, i]))
        span[i] = s
    suspects = np.empty(K, dtype=np.int64)
    m = 0
    for p in range(K):
        if dist[p] < floor[p]:
            return 0, p, 0
        if dist[p] - _moved(lever[p], span) < floor[p]:
            suspects[m] = p
            m += 1
    if m == 0:
        return -1, -1, 0
    witness, normal = np.empty(3), np.empty(3)
    k = 0
    evaluations = 0
    while True:
        # the next tick at which some suspect pair's bound from tick k reaches its slack
        span[:] = 0.0
        nxt = n
        for t in range(k + 1, n):
            for i in range(7):
                span[i] = max(span[i], abs(traj[t, i] - traj[k, i]))
            reached = False
            for s_ in range(m):
                p = suspects[s_]
                if _moved(lever[p], span) >= dist[p] - floor[p]:
                    reached = True
                    break
            if reached:
                nxt = t
                break
        if nxt >= n:
            return -1, -1, evaluations
        k = nxt
        evaluations += 1
        if evaluations > budget:
            return -2, -1, evaluations
        link_frames(traj[k], dh[0], dh[1], dh[2], dh[3, 0], frames)
        capsule_world(frames, cap_frame, cap_geometry[:, 0:3], cap_geometry[:, 3:6], w0, w1)
        for s_ in range(m):
            p = suspects[s_]
            dist[p] = _pair_distance(p, w0, w1, cap_geometry, pairs, kinds, params, witness, normal)
            if dist[p] < floor[p]:
                return k, p, evaluations


@numba.njit(cache=True)
def _moved(lever, span):
    """The bound Σ_j L_j s_j (m) on a pair's change of distance (module doc)."""
    total = 0.0
    for j in range(7):
        total += lever[j] * span[j]
    return total
