"""Distance rows of the per-tick QP: the arm never closes on itself or the scene faster than it can stop.

For a pair (two capsules of the arm, or a capsule and an obstacle) with distance d(q) (m,
:mod:`qpik.collision`, :mod:`qpik.scene`) and unit normal n between the closest points, the
gradient is ∇d = n·(J_a(c_a) − J_b(c_b)) (J_b = 0 for an obstacle). The next command is
q' = q₀ + Δ with q₀ the zero-jerk prediction, so to first order d(q') = d(q₀) + ∇d(q₀)·Δ: a
row linear in Δ, like the Cartesian rows.

**The bound (braking distance in d).** Let g = d − d_m be the gap to the pair's margin
d_m (config ``[margins]``). A stop of the distance with deceleration a_d reached by a
jerk-limited ramp of duration τ = a_d / j_d covers at most s(v) = v τ + v²/(2 a_d) from a
closing speed v (m/s). So a stop before the margin exists while v ≤ v_max(g), the inverse,

    v_max(g) = √((a_d τ)² + 2 a_d g) − a_d τ          (0 at g = 0, concave, increasing),

and the row asks the next distance to keep it: with d the distance at the current command,

    d(q') ≥ d_floor = max(d_m, d − dt · v_max(g))      (d ≥ d_m; d_floor = d below the margin).

Following the curve takes a distance deceleration v a_d/(a_d τ + v) ≤ a_d and a jerk
≤ a_d/τ = j_d, which is what the row budgets for. **Why a_d = 2 m/s² and j_d = 100 m/s³ are
producible:** the closest points of a pair that can meet sit ≥ 0.2 m from at least one of
joints 1, 2 or 4 that moves them apart (the capsules are on links 5–7 and the hand against
links 0–3), and every joint of both arms has ≥ 7.5 rad/s² (Panda joint 2; FR3 10) and
≥ 3750 rad/s³: 0.2 m × 7.5 rad/s² = 1.5 m/s² from a single joint, 2 m/s² with two; 0.2 m ×
3750 rad/s³ ≫ 100 m/s³. Both stay well below the Cartesian limits (FR3 9 m/s²; the
controller's reference uses half of them). This is an argument about the capsules, not a
proof for every configuration: where it fails, the floor is lowered to what one corner of
the joint intervals delivers to all rows at once (``clipped``: the rows then ask for the
fastest common separation the joint box allows, and stay jointly feasible), the reason says
so, and the tests measure the distances through the validator.

**Which pairs get rows (the cheap bound first).** Each capsule's bounding sphere (centre c
of its segment, radius ρ = half-length + r) gives a lower bound lb ≤ d for a pair in a few
flops; every point of a capsule moves at its centre's velocity v_c = J_c v plus at most
|ω| ρ (v the joint velocities, ω its frame's angular velocity), so a pair closes at most at
|v_c,a − v_c,b| + |ω_a| ρ_a + |ω_b| ρ_b (|v_c,a| + |ω_a| ρ_a against an obstacle). A pair whose bound exceeds the margin by more than
the braking distance s(closing bound) plus ``LOOKAHEAD`` cannot bind this tick (nor, within
the look-ahead, the next ones): it gets no row. Only the rest are evaluated exactly (closest
points, Jacobians), and only the components (:func:`_component`) within that reach become
rows; at most ``max_rows`` are kept (the ones with the least slack), rows that repeat a kept
one (parallel gradient, no tighter) are dropped, and the remainder keep a zero row with open
bounds.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qpik.collision import capsule_world, link_frames, point_jacobian, point_segment, segment_segment
from qpik.qp import INFINITY
from qpik.scene import BOX, CAPSULE, PLANE, SPHERE, capsule_obstacle

DECELERATION = 2.0  # a_d, m/s²: distance deceleration the rows budget for (module doc)
DISTANCE_JERK = 100.0  # j_d, m/s³
LOOKAHEAD = 0.02  # m: pairs this much beyond their braking distance still get a row
MAX_ROWS = 24
# entries of ``settings``
S_DT, S_DECELERATION, S_TAU, S_LOOKAHEAD = range(4)
# columns of the candidate table
C_FLOOR, C_CURRENT, C_PREDICTED, C_SLACK = range(4)


@numba.njit(cache=True)
def braking_speed(gap, deceleration, tau):
    """v_max(g) = √((a τ)² + 2 a g) − a τ (m/s): the closing speed from which a stop within
    the gap g (m) exists (0 for g ≤ 0)."""
    if gap <= 0.0:
        return 0.0
    at = deceleration * tau
    return math.sqrt(at * at + 2.0 * deceleration * gap) - at


@numba.njit(cache=True)
def braking_distance(speed, deceleration, tau):
    """s(v) = v τ + v²/(2 a) (m): the inverse of :func:`braking_speed`."""
    return speed * tau + speed * speed / (2.0 * deceleration)


@numba.njit(cache=True)
def _bound(kind, w0, w1, par, half, scratch):
    """Lower bound (m) of the capsule–obstacle distance from the capsule's bounding sphere
    (centre of its segment, radius ``half`` = half-length + r)."""
    for i in range(3):
        scratch[i] = 0.5 * (w0[i] + w1[i])
    cx, cy, cz = scratch[0], scratch[1], scratch[2]
    if kind == PLANE:
        return par[0] * cx + par[1] * cy + par[2] * cz - par[3] - half
    if kind == SPHERE:
        return math.sqrt((cx - par[0]) ** 2 + (cy - par[1]) ** 2 + (cz - par[2]) ** 2) - half - par[3]
    if kind == CAPSULE:
        _, dist = point_segment(scratch, par[0:3], par[3:6])
        return dist - half - par[6]
    # BOX: centre distance minus the half-diagonal
    return (math.sqrt((cx - par[0]) ** 2 + (cy - par[1]) ** 2 + (cz - par[2]) ** 2) - half
            - math.sqrt(par[3] ** 2 + par[4] ** 2 + par[5] ** 2))


@numba.njit(cache=True)
def _component(p, variant, frames, w0, w1, cap_frame, cap_r, pair_a, pair_b, pair_obstacle, kinds, params,
               grad, jac_a, jac_b, work, check):  # check: at the current command (no gradient needed)
    """Value (m) of one smooth component of pair p's distance and its gradient (7,) at the
    frames' configuration; with ``check``, instead of the gradient, whether the component is
    needed (else it is dominated by, or equal to, another one and gets no row). Returns
    (value, needed).
    ``work``: scratch (≥ 9).

    A capsule pair's distance is the minimum of its components — 0: the interior closest
    pair of the segments (needed only when both parameters are strictly inside (0, 1)); 1, 2:
    ends 0 / 1 of capsule a against segment b; 3, 4: ends 0 / 1 of b against segment a (needed
    only when the foot on a is inside). Each component has a continuous gradient, where the
    minimum's gradient jumps (parallel segments, a closest pair switching ends): one row per
    component keeps the braking bound continuous. Planes: the two ends (1, 2); boxes: the
    interior minimum (0) and the two ends; spheres: one component."""
    a = pair_a[p]
    n, ca, cb = work[0:3], work[3:6], work[6:9]
    needed = True
    if pair_obstacle[p]:
        o = pair_b[p]
        kind = kinds[o]
        par = params[o]
        if kind == PLANE or (kind == BOX and variant > 0):
            end = w0[a] if variant == 1 else w1[a]
            for i in range(3):
                ca[i] = end[i]
            d = capsule_obstacle(ca, ca, cap_r[a], kind, par, cb, n)
        elif kind == CAPSULE:
            dist, needed = _segment_component(variant, w0[a], w1[a], par[0:3], par[3:6], ca, cb, n, check)
            d = dist - cap_r[a] - par[6]
        else:
            d = capsule_obstacle(w0[a], w1[a], cap_r[a], kind, par, ca, n)
            if check and kind == BOX:
                needed = _distinct(ca, w0[a]) and _distinct(ca, w1[a])
        if check:
            return d, needed
        point_jacobian(frames, cap_frame[a], ca, jac_a)
        for j in range(7):
            grad[j] = n[0] * jac_a[0, j] + n[1] * jac_a[1, j] + n[2] * jac_a[2, j]
        return d, needed
    b = pair_b[p]
    dist, needed = _segment_component(variant, w0[a], w1[a], w0[b], w1[b], ca, cb, n, check)
    if check:
        return dist - cap_r[a] - cap_r[b], needed
    point_jacobian(frames, cap_frame[a], ca, jac_a)
    point_jacobian(frames, cap_frame[b], cb, jac_b)
    for j in range(7):
        grad[j] = (n[0] * (jac_a[0, j] - jac_b[0, j]) + n[1] * (jac_a[1, j] - jac_b[1, j])
                   + n[2] * (jac_a[2, j] - jac_b[2, j]))
    return dist - cap_r[a] - cap_r[b], needed


@numba.njit(cache=True)
def _distinct(x, y):
    return abs(x[0] - y[0]) + abs(x[1] - y[1]) + abs(x[2] - y[2]) > 1e-12


@numba.njit(cache=True)
def _segment_component(variant, a0, a1, b0, b1, ca, cb, n, check):
    """Component ``variant`` of the segment–segment distance (see :func:`_component`): the
    points ca (on a), cb (on b), their distance and unit normal n = (ca − cb)/|ca − cb|."""
    interior = 1e-9
    needed = True
    if variant == 0:
        s, t, dist = segment_segment(a0, a1, b0, b1)
        needed = interior < s < 1.0 - interior and interior < t < 1.0 - interior
        for i in range(3):
            ca[i] = a0[i] + s * (a1[i] - a0[i])
            cb[i] = b0[i] + t * (b1[i] - b0[i])
    elif variant <= 2:
        end = a0 if variant == 1 else a1
        t, dist = point_segment(end, b0, b1)
        for i in range(3):
            ca[i] = end[i]
            cb[i] = b0[i] + t * (b1[i] - b0[i])
    else:
        end = b0 if variant == 3 else b1
        s, dist = point_segment(end, a0, a1)
        needed = interior < s < 1.0 - interior
        for i in range(3):
            cb[i] = end[i]
            ca[i] = a0[i] + s * (a1[i] - a0[i])
    if dist > 1e-12:
        for i in range(3):
            n[i] = (ca[i] - cb[i]) / dist
    else:  # the axes touch: no unique normal; a zero gradient (the row then only holds d)
        n[0] = n[1] = n[2] = 0.0
    if not check:
        needed = True
    return dist, needed


@numba.njit(cache=True)
def _duplicate(grad, floor, d0, order, r, k):
    """Whether candidate k (at rank r) repeats an earlier-ranked one: gradients parallel
    within 1e-6 (cos > 1 − 1e-12) and its requirement per unit gradient no tighter. Near-equal
    rows (a capsule level with a plane: both ends) make the active-set solver's working set
    degenerate; the tighter of them alone is the same constraint."""
    nk = 0.0
    for j in range(7):
        nk += grad[k, j] ** 2
    nk = math.sqrt(nk)
    if nk == 0.0:
        return False
    for e in range(r):
        i = order[e]
        ni, dot = 0.0, 0.0
        for j in range(7):
            ni += grad[i, j] ** 2
            dot += grad[i, j] * grad[k, j]
        ni = math.sqrt(ni)
        if ni > 0.0 and dot > (1.0 - 1e-12) * ni * nk and \
                (floor[k] - d0[k]) / nk <= (floor[i] - d0[i]) / ni + 1e-15:
            return True
    return False


@numba.njit(cache=True)
def _capsule_motion(frames, cap_frame, w0, w1, cap_half, v, velocity, spin):
    """Velocity (m/s) of each capsule's segment centre c, Σ_j v_j z_j × (c − o_j) over the
    joints j ≤ L moving its frame L, into ``velocity`` (C, 3), and |ω_L| ρ into ``spin`` (C,)
    (ω_L = Σ_j z_j v_j, ρ the bounding radius): every point of the capsule moves at
    velocity + at most spin."""
    for k in range(cap_frame.shape[0]):
        cx, cy, cz = 0.5 * (w0[k, 0] + w1[k, 0]), 0.5 * (w0[k, 1] + w1[k, 1]), 0.5 * (w0[k, 2] + w1[k, 2])
        vx, vy, vz, wx, wy, wz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for j in range(min(cap_frame[k], 7)):
            if v[j] == 0.0:
                continue
            T = frames[j + 1]
            zx, zy, zz = T[0, 2] * v[j], T[1, 2] * v[j], T[2, 2] * v[j]
            rx, ry, rz = cx - T[0, 3], cy - T[1, 3], cz - T[2, 3]
            vx += zy * rz - zz * ry
            vy += zz * rx - zx * rz
            vz += zx * ry - zy * rx
            wx += zx
            wy += zy
            wz += zz
        velocity[k, 0], velocity[k, 1], velocity[k, 2] = vx, vy, vz
        spin[k] = math.sqrt(wx * wx + wy * wy + wz * wz) * cap_half[k]


@numba.njit(cache=True)
def distance_rows(q, q0, v, dh, cap_frame, cap_geometry, pairs, pair_margin, kinds, params, settings, lower, upper,
                  S, s_ref, A, lo, hi, row0, max_rows, frames, w0, w1, cand, cand_grad, cand_index, out_pair,
                  out_values, work):
    """Write this tick's distance rows into A[row0:row0+max_rows, :7], lo, hi (scaled like the
    Cartesian rows: ∇d·S/s̄ ≥ (d_floor − d(q₀))/s̄), one per needed component
    (:func:`_component`) of every pair the cheap bound keeps, and return how many were written.

    ``q`` (rad): the current command (d there decides the floor), ``q0``: the zero-jerk
    prediction (linearisation point), ``v`` (rad/s): the current joint velocity (cheap bound).
    ``dh`` (4, 7): a, d, alpha and [flange_d, 0…]; ``cap_geometry`` (C, 8): p0, p1, r, ρ;
    ``pairs`` (P, 3): a, b, is-obstacle. ``lower``/``upper`` (rad): this tick's joint
    intervals on Δ. The rows are made jointly feasible with them: a box corner Δ_w is picked
    (below) and a floor beyond what Δ_w delivers is lowered to 80 % of it (``out_values[:, 1]``
    = 1: clipped), so the QP with soft Cartesian rows always has a solution. ``out_pair``,
    ``out_values[:, 0]`` / ``[:, 2]`` (m, the component at the current command / at q₀): per
    written row."""
    dt, a_d, tau = settings[S_DT], settings[S_DECELERATION], settings[S_TAU]
    C = cap_frame.shape[0]
    cap_p0, cap_p1, cap_r, cap_half = cap_geometry[:, 0:3], cap_geometry[:, 3:6], cap_geometry[:, 6], cap_geometry[:, 7]
    pair_a, pair_b, pair_obstacle = pairs[:, 0], pairs[:, 1], pairs[:, 2]
    jac_a, jac_b = work[0:21].reshape((3, 7)), work[21:42].reshape((3, 7))
    grad, scratch, spin = work[42:49], work[49:61], work[61:61 + C]
    velocity = work[68 + C:68 + 4 * C].reshape((C, 3))
    link_frames(q, dh[0], dh[1], dh[2], dh[3, 0], frames)
    capsule_world(frames, cap_frame, cap_p0, cap_p1, w0, w1)
    _capsule_motion(frames, cap_frame, w0, w1, cap_half, v, velocity, spin)
    count = 0
    for p in range(pair_a.shape[0]):
        a = pair_a[p]
        if pair_obstacle[p]:
            o = pair_b[p]
            lb = _bound(kinds[o], w0[a], w1[a], params[o], cap_half[a], scratch)
            closing = math.sqrt(velocity[a, 0] ** 2 + velocity[a, 1] ** 2 + velocity[a, 2] ** 2) + spin[a]
        else:
            b = pair_b[p]
            lb = math.sqrt((0.5 * (w0[a, 0] + w1[a, 0] - w0[b, 0] - w1[b, 0])) ** 2
                           + (0.5 * (w0[a, 1] + w1[a, 1] - w0[b, 1] - w1[b, 1])) ** 2
                           + (0.5 * (w0[a, 2] + w1[a, 2] - w0[b, 2] - w1[b, 2])) ** 2) - cap_half[a] - cap_half[b]
            closing = (math.sqrt((velocity[a, 0] - velocity[b, 0]) ** 2 + (velocity[a, 1] - velocity[b, 1]) ** 2
                                 + (velocity[a, 2] - velocity[b, 2]) ** 2) + spin[a] + spin[b])
        reach = braking_distance(closing, a_d, tau) + settings[S_LOOKAHEAD]
        if lb - pair_margin[p] > reach:
            continue
        for variant in range(5):
            if pair_obstacle[p]:
                kind = kinds[pair_b[p]]
                if (kind == PLANE and variant not in (1, 2)) or (kind == SPHERE and variant > 0) or \
                        (kind == BOX and variant > 2):
                    continue
            d, needed = _component(p, variant, frames, w0, w1, cap_frame, cap_r, pair_a, pair_b, pair_obstacle,
                                   kinds, params, grad, jac_a, jac_b, scratch, True)
            if not needed or d - pair_margin[p] > reach:
                continue
            gap = d - pair_margin[p]
            cand[count, C_FLOOR] = d if gap <= 0.0 else max(pair_margin[p], d - dt * braking_speed(gap, a_d, tau))
            cand[count, C_CURRENT] = d
            cand_index[count, 0] = p
            cand_index[count, 1] = variant
            count += 1
    n_rows = 0
    if count > 0:
        link_frames(q0, dh[0], dh[1], dh[2], dh[3, 0], frames)
        capsule_world(frames, cap_frame, cap_p0, cap_p1, w0, w1)
        for k in range(count):
            cand[k, C_PREDICTED] = _component(cand_index[k, 0], cand_index[k, 1], frames, w0, w1, cap_frame, cap_r,
                                              pair_a, pair_b, pair_obstacle, kinds, params, cand_grad[k], jac_a,
                                              jac_b, scratch, False)[0]
            cand[k, C_SLACK] = cand[k, C_PREDICTED] - cand[k, C_FLOOR]
        order = np.argsort(cand[:count, C_SLACK])
        n_rows = min(count, max_rows)
        # a witness Δ_w in the joint intervals for every row at once: the box corner that moves
        # the rows asking for separation (need > 0) apart fastest, each weighted by 1/|∇d|;
        # a row asking for more than Δ_w gives is lowered to 80 % of it (room for the solver).
        combined, witness = scratch[0:7], work[61 + C:68 + C]
        combined[:] = 0.0
        for r in range(n_rows):
            k = order[r]
            if cand[k, C_FLOOR] - cand[k, C_PREDICTED] > 0.0:
                norm = 0.0
                for j in range(7):
                    norm += cand_grad[k, j] ** 2
                if norm > 0.0:
                    for j in range(7):
                        combined[j] += cand_grad[k, j] / math.sqrt(norm)
        for j in range(7):
            witness[j] = upper[j] if combined[j] > 0.0 else (lower[j] if combined[j] < 0.0 else
                                                              min(max(0.0, lower[j]), upper[j]))
        written = 0
        floor, predicted = cand[:, C_FLOOR], cand[:, C_PREDICTED]
        for r in range(n_rows):
            k = order[r]
            if _duplicate(cand_grad, floor, predicted, order, r, k):
                continue
            gives = 0.0
            for j in range(7):
                gives += cand_grad[k, j] * witness[j]
            need = cand[k, C_FLOOR] - cand[k, C_PREDICTED]
            limit = gives - 0.2 * abs(gives) - 1e-12
            clipped = need > limit
            if clipped:
                need = limit
            for j in range(7):
                A[row0 + written, j] = cand_grad[k, j] * S[j] / s_ref
            lo[row0 + written] = need / s_ref
            hi[row0 + written] = INFINITY
            out_pair[written] = cand_index[k, 0]
            out_values[written, 0] = cand[k, C_CURRENT]
            out_values[written, 1] = 1.0 if clipped else 0.0
            out_values[written, 2] = cand[k, C_PREDICTED]
            written += 1
        n_rows = written
    for r in range(n_rows, max_rows):
        for j in range(A.shape[1]):
            A[row0 + r, j] = 0.0
        lo[row0 + r] = -INFINITY
        hi[row0 + r] = INFINITY
    return n_rows


class DistanceRows:
    """The distance rows of one controller: the pairs (self-collision pairs of ``robot`` if
    ``self_collision``, every capsule against every obstacle of ``scene``), their margins,
    and the buffers the kernel fills. ``write(q, q0, v, lower, upper, S, s_ref, A, lo, hi)``
    fills rows ``row0 … row0 + max_rows`` and returns the number used; ``describe(count)``
    names the pairs that hold the arm."""

    def __init__(self, robot, scene=None, self_collision: bool = True, dt: float = 1e-3, row0: int = 0,
                 max_rows: int = MAX_ROWS):
        from qpik.collision import dh_arrays

        model = robot.collision
        self.model, self.scene, self.row0, self.max_rows = model, scene, row0, max_rows
        self.dh = dh_arrays(robot)
        pa, pb, po, margin, names = [], [], [], [], []
        if self_collision:
            for i, j, k in zip(model.pair_a, model.pair_b, model.pair_link):
                pa.append(i)
                pb.append(j)
                po.append(False)
                margin.append(robot.margins.self_collision)
                names.append("-".join(model.link_pairs[k]))
        if scene is not None and len(scene):
            kinds, params, pc, pob = scene.arrays(model)
            for c, o in zip(pc, pob):
                pa.append(c)
                pb.append(o)
                po.append(True)
                margin.append(robot.margins.scene)
                names.append(f"{model.names[c]}-{scene.obstacles[o].name}")
        else:
            kinds, params = np.zeros(1, dtype=np.int64), np.zeros((1, 16))
        self.kinds, self.params = kinds, np.ascontiguousarray(params)
        self.pairs = np.array([pa, pb, po], dtype=np.int64).T.reshape(-1, 3).copy()
        self.pair_margin = np.asarray(margin, dtype=float)
        self.names = names
        a, d, alpha, flange_d = self.dh
        self.dh_table = np.zeros((4, 7))
        self.dh_table[0], self.dh_table[1], self.dh_table[2], self.dh_table[3, 0] = a, d, alpha, flange_d
        half = 0.5 * np.linalg.norm(model.p1 - model.p0, axis=1) + model.radius
        self.cap_geometry = np.ascontiguousarray(np.column_stack([model.p0, model.p1, model.radius, half]))
        self.settings = np.zeros(4)
        self.settings[S_DT], self.settings[S_DECELERATION] = dt, DECELERATION
        self.settings[S_TAU], self.settings[S_LOOKAHEAD] = DECELERATION / DISTANCE_JERK, LOOKAHEAD
        n, C = 5 * max(len(pa), 1), len(model.names)  # up to 5 components per pair
        self.frames = np.empty((9, 4, 4))
        self.w0, self.w1 = np.empty((C, 3)), np.empty((C, 3))
        self.cand, self.cand_grad = np.empty((n, 4)), np.empty((n, 7))
        self.cand_index = np.empty((n, 2), dtype=np.int64)
        self.out_pair = np.zeros(max_rows, dtype=np.int64)
        self.out_values = np.zeros((max_rows, 3))  # distance at q, clipped, distance at q₀
        self.work = np.empty(68 + 4 * C)
        self.count = 0

    def __len__(self) -> int:
        return len(self.pairs)

    def write(self, q, q0, v, lower, upper, S, s_ref, A, lo, hi) -> int:
        self.count = distance_rows(q, q0, v, self.dh_table, self.model.frame, self.cap_geometry, self.pairs,
                                   self.pair_margin, self.kinds, self.params, self.settings, lower, upper, S, s_ref,
                                   A, lo, hi, self.row0, self.max_rows, self.frames, self.w0, self.w1, self.cand,
                                   self.cand_grad, self.cand_index, self.out_pair, self.out_values, self.work)
        return self.count

    def active(self, A, lo, z, tolerance: float = 1e-6) -> list[int]:
        """Rows (0-based among this tick's) whose bound the solution z touches."""
        out = []
        for r in range(self.count):
            row = self.row0 + r
            if float(A[row] @ z) <= lo[row] + tolerance * max(1.0, abs(lo[row])):
                out.append(r)
        return out

    def describe(self, rows: list[int]) -> str:
        parts = []
        for r in rows:
            p = int(self.out_pair[r])
            text = f"{self.names[p]} at {self.out_values[r, 0] * 1e3:.1f} mm (margin {self.pair_margin[p] * 1e3:.0f} mm)"
            if self.out_values[r, 1]:
                text += ", braking as hard as the joint limits allow"
            parts.append(text)
        return "keeping distance: " + "; ".join(parts)
