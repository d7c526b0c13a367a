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

**The cheap bound first.** Over a stretch of the stop joint i moves at most
s_i = max_k |q_k,i − q_first,i|, and a point fixed to link F moves at most R · Σ_{i ≤ F} s_i
(R, m: the reach — a bound on the distance of any capsule point from any joint axis,
Σ (|a_i| + |d_i|) + |d_F| + the largest capsule end in its link frame). A distance between
two links F_a < F_b does not change under the joints both share, so it changes by at most
δ_p = R · Σ_{F_a < i ≤ F_b} s_i (against an obstacle: R · Σ_{i ≤ F} s_i). A pair with
d_p − δ_p ≥ floor_p (d_p at the stretch's first tick) cannot reach its floor in it. The
bound is applied to the whole stop first (one exact evaluation of every pair: the usual
case, far from everything); the pairs it cannot clear are evaluated exactly at a tick, and
next at the first tick where the bound from there reaches their slack d_p − floor_p — every
tick when close and fast, seldom when far or slow.
"""

from __future__ import annotations

import math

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
        a, d = self.dh[0], self.dh[1]
        ends = np.concatenate([self.cap_geometry[:, 0:3], self.cap_geometry[:, 3:6]])
        self.reach = float(np.sum(np.abs(a) + np.abs(d)) + abs(self.dh[3, 0]) + np.max(np.linalg.norm(ends, axis=1)))
        C, K = len(self.cap_frame), len(self.pairs)
        # the joints (0-based, [first, last)) that move pair p's distance (module doc)
        self.pair_joints = np.zeros((max(K, 1), 2), dtype=np.int64)
        for p, (i, j, obstacle) in enumerate(self.pairs):
            fa, fb = sorted((int(self.cap_frame[i]), int(self.cap_frame[j]))) if not obstacle else (0, int(self.cap_frame[i]))
            self.pair_joints[p] = (fa if not obstacle else 0, min(fb, 7))
        self.frames = np.empty((9, 4, 4))
        self.w0, self.w1 = np.empty((C, 3)), np.empty((C, 3))
        # floor, last exact distance, suspect, distances at the last command checked, that command
        self.work = np.full((5, max(K, 7)), np.nan)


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
def _spread(traj, first, last, out):
    """out[i + 1] = Σ_{j ≤ i} max_{first ≤ k < last} |traj[k, j] − traj[first, j]| (out[0] = 0)."""
    out[0] = 0.0
    for i in range(traj.shape[1]):
        s = 0.0
        for k in range(first + 1, last):
            s = max(s, abs(traj[k, i] - traj[first, i]))
        out[i + 1] = out[i] + s


@numba.njit(cache=True)
def distance_failure(traj, n, q_prev, dh, cap_frame, cap_geometry, pairs, pair_joints, pair_margin, kinds, params,
                     reach, frames, w0, w1, work, budget):
    """Check the stop's joint trajectory ``traj[:n]`` (module doc); returns (tick, pair) of the
    first pair below its floor, (−1, −1) if none, (−2, −1) past ``budget`` exact evaluations
    (the caller refuses the command: unverified is not safe), and the evaluations used. The bound is tried over the whole stop
    first; the pairs it cannot clear are evaluated exactly at a tick k, and again at the first
    later tick whose bound from k reaches the smallest slack d_p(q_k) − floor_p among them
    (so near contact and fast, every tick; far or slow, seldom)."""
    K = pairs.shape[0]
    floor, dist, suspect, cached = work[0], work[1], work[2], work[3]
    same = True  # work[3] holds the distances at work[4][:7], the last command checked
    for i in range(7):
        same = same and work[4, i] == q_prev[i]
    if not same:
        _all_distances(q_prev, dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0, w1, cached)
    for p in range(K):
        floor[p] = min(FLOOR_SHARE * pair_margin[p], cached[p])
    spread = np.empty(8)
    _all_distances(traj[0], dh, cap_frame, cap_geometry, pairs, kinds, params, frames, w0, w1, dist)
    for p in range(K):  # the command checked now is the next call's previous one, if emitted
        cached[p] = dist[p]
    for i in range(7):
        work[4, i] = traj[0, i]
    _spread(traj, 0, n, spread)
    any_suspect = False
    for p in range(K):
        if dist[p] < floor[p]:
            return 0, p, 0
        suspect[p] = 1.0 if dist[p] - reach * (spread[pair_joints[p, 1]] - spread[pair_joints[p, 0]]) < floor[p] else 0.0
        any_suspect = any_suspect or suspect[p] > 0.0
    if not any_suspect:
        return -1, -1, 0
    witness, normal = np.empty(3), np.empty(3)
    span = np.empty(7)
    k = 0
    evaluations = 0
    while True:
        # the next tick at which some suspect pair's bound from tick k reaches its slack
        for i in range(7):
            span[i] = 0.0
        nxt = n
        for t in range(k + 1, n):
            spread[0] = 0.0
            for i in range(7):
                span[i] = max(span[i], abs(traj[t, i] - traj[k, i]))
                spread[i + 1] = spread[i] + span[i]
            reached = False
            for p in range(K):
                if suspect[p] > 0.0 and reach * (spread[pair_joints[p, 1]] - spread[pair_joints[p, 0]]) >= \
                        dist[p] - floor[p]:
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
        for p in range(K):
            if suspect[p] > 0.0:
                dist[p] = _pair_distance(p, w0, w1, cap_geometry, pairs, kinds, params, witness, normal)
                if dist[p] < floor[p]:
                    return k, p, evaluations
