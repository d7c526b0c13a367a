"""Self-collision and scene distances as rows of the fixed-mode NLP.

The rows use the **projection bound**: for any unit vector ``n`` and convex sets A, B,
``dist(A, B) ≥ min_{a∈A} n·a − max_{b∈B} n·b`` (projection onto a line is 1-Lipschitz).
For a capsule (segment [a₀, a₁], radius r_a) against a capsule [b₀, b₁], r_b the minimum
and maximum over a segment are at its ends, so

    n·(a_i(q) − b_j(q)) − (r_a + r_b + margin) ≥ 0,   i, j ∈ {0, 1}     (4 rows)

imply ``distance ≥ margin`` whatever ``n`` is; against an obstacle O the rows are
``n·a_i(q) − (h_O(n) + r_a + margin) ≥ 0`` with ``h_O`` its support function: plane
``{x : n_p·x ≤ o}`` with ``n = n_p``: ``h = o`` (exact: the plane distance of a capsule is
its lower end's); sphere (c, R): ``n·c + R``; capsule (p₀, p₁, ρ): ``max(n·p₀, n·p₁) + ρ``;
box (c, half extents h, axes R): ``n·c + Σ_k |n·R_k| h_k``. ``n`` is a parameter per
knot and slot, the unit normal of the pair's closest points at the seed (then at the
previous solution), so the bound is tight where the closest points do not move much and
conservative, never optimistic, elsewhere.

**Where it holds.** The rows are imposed at the knots (every ``M ≤ 50`` ticks). After
each solve every 1 kHz command is checked against the margins with the exact distances
(:mod:`qpik.collision`, :mod:`qpik.scene`); where a command between knots is closer than its
margin by more than 0.1 mm (``DISTANCE_SLACK``), the rows of the pair at the knots around it are tightened by twice the shortfall
and the NLP re-solved (like the velocity rows). The validator then judges contact
(distance ≤ 0) at every command. So: ``≥ margin`` at the knots by the NLP, ``> 0`` at every
command by the check — not a proof between knots.

**Which pairs.** ``SLOTS`` pairs per knot at most: the nearest pairs whose distance along
the seed (at the knot or the knots either side) is below ``margin + NEAR``; a knot with
none has inactive slots. A path whose seed comes near nothing is solved without distance
rows (the cheaper cached NLP); a pair found below its margin by the 1 kHz check is given a
slot where it was found. Knot 0 (``q_start``, fixed) has none.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from qpik.collision import N_FRAMES, pair_distances, segment_segment
from qpik.scene import BOX, CAPSULE, PLANE, SPHERE, capsule_obstacle

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.scene import Scene

SLOTS = 4  # distance pairs per knot with rows
ROWS_PER_SLOT = 4  # the endpoint combinations (i, j) of the projection bound
NEAR = 0.05  # m: a pair within margin + NEAR of contact along the seed gets rows
TIGHTEN_MIN = 1e-4  # m added to a tightening besides twice the shortfall
INACTIVE = 1.0  # m: offset that makes a row always hold (−β with n = 0 or a duplicate row)
# m a command may come closer than its distance margin and still count as keeping it (fixed mode: the
# rows hold the margin at the knots; between them the distance dips by µm where a row is active: Panda
# line past a box, 9.94–10.0 mm against 10 mm, 6 re-solves chasing them); contact (≤ 0) is the validator's
DISTANCE_SLACK = 1e-4


def slot_parameters(n_capsules: int) -> int:
    """Parameters per slot: normal n (3), offsets β₀, β₁ (rows with b's end j = 0, 1), one-hot
    weights of capsule a and b (2C)."""
    return 5 + 2 * n_capsules


def capsule_endpoints_expression(robot: "Robot", q: ca.SX, capsules: tuple[int, ...]) -> tuple[ca.SX, ca.SX]:
    """World endpoints (3×C each, SX) of the ``capsules`` (indices into ``robot.collision``) at
    the symbolic joint angles ``q``: the frames link0…link8 of :func:`qpik.collision.link_frames`
    (modified DH, ``^{i-1}T_i = joint_placement(i)·RotZ(q_i)``, link8 = link7·TransZ(flange_d))."""
    from qpik.offline.symbolic import _rot_z

    model = robot.collision
    frames = [ca.SX.eye(4)]
    for i in range(7):
        frames.append(ca.mtimes([frames[-1], ca.DM(robot.dh.joint_placement(i)), _rot_z(q[i])]))
    flange = np.eye(4)
    flange[2, 3] = robot.dh.flange_d
    frames.append(ca.mtimes(frames[7], ca.DM(flange)))
    assert len(frames) == N_FRAMES
    e0, e1 = [], []
    for k in capsules:
        T = frames[int(model.frame[k])]
        e0.append(ca.mtimes(T[:3, :3], ca.DM(model.p0[k])) + T[:3, 3])
        e1.append(ca.mtimes(T[:3, :3], ca.DM(model.p1[k])) + T[:3, 3])
    return ca.horzcat(*e0), ca.horzcat(*e1)


def distance_rows_expression(robot: "Robot", q: ca.SX, p: ca.SX, n_slots: int,
                             capsules: tuple[int, ...]) -> list[ca.SX]:
    """The ``ROWS_PER_SLOT·n_slots`` rows (m, ≥ 0 when kept) of the slots whose parameters are
    ``p`` (``n_slots·slot_parameters(C)``, per slot: n, β₀, β₁, w_a (C), w_b (C), the weights
    over the ``C`` capsules the rows are built with — those of the pairs the path needs: the
    Hessian of every capsule's endpoints in every row made an iteration 4× dearer):
    ``n·(E w_a)_i − n·(E w_b)_j − β_j`` with ``E`` the capsule endpoints. An obstacle slot has
    ``w_b = 0`` and ``β₁ = −INACTIVE`` (its j = 1 rows would repeat the j = 0 ones: identical
    rows make the multipliers non-unique and IPOPT stall); an inactive slot ``n = 0`` and
    ``β₀ = β₁ = −INACTIVE``."""
    e0, e1 = capsule_endpoints_expression(robot, q, capsules)
    C = e0.shape[1]
    width = slot_parameters(C)
    rows = []
    for s in range(n_slots):
        ps = p[s * width:(s + 1) * width]
        n, beta, wa, wb = ps[0:3], ps[3:5], ps[5:5 + C], ps[5 + C:5 + 2 * C]
        a = [ca.dot(n, ca.mtimes(e, wa)) for e in (e0, e1)]
        b = [ca.dot(n, ca.mtimes(e, wb)) for e in (e0, e1)]
        rows += [a[i] - b[j] - beta[j] for i in (0, 1) for j in (0, 1)]
    return rows


@dataclass
class Pair:
    """One checked pair: capsule ``a`` of the robot against capsule ``b`` (self) or obstacle ``b``."""

    name: tuple[str, str]
    a: int
    b: int
    obstacle: bool
    margin: float


@dataclass
class DistanceModel:
    """The pairs fixed mode keeps apart, their exact distances, and the slot table per knot."""

    robot: "Robot"
    scene: "Scene | None"
    pairs: list[Pair] = field(default_factory=list)

    @classmethod
    def build(cls, robot: "Robot", scene: "Scene | None") -> "DistanceModel | None":
        """None when the robot has no collision model and the scene is empty."""
        if not robot.has_collision_model:
            return None
        model = robot.collision
        out = cls(robot, scene)
        m_self, m_scene = robot.margins.self_collision, robot.margins.scene
        for k, (a, b) in enumerate(zip(model.pair_a, model.pair_b)):
            out.pairs.append(Pair(model.link_pairs[model.pair_link[k]], int(a), int(b), False, m_self))
        if scene is not None and len(scene):
            _, _, pc, po = scene.arrays(model)
            for c, o in zip(pc, po):
                out.pairs.append(Pair((model.names[c], scene.obstacles[o].name), int(c), int(o), True, m_scene))
        return out

    @property
    def n_capsules(self) -> int:
        return len(self.robot.collision.names)

    def distances(self, Q: np.ndarray) -> np.ndarray:
        """Exact distances (m) of every pair at every row of Q (N, 7) → (N, P)."""
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=float)
        parts = [pair_distances(self.robot, Q)]
        if self.scene is not None and len(self.scene):
            parts.append(self.scene.distances(self.robot, Q))
        return np.hstack(parts)

    def margins(self) -> np.ndarray:
        return np.array([p.margin for p in self.pairs])

    def shortfalls(self, Q: np.ndarray, slack: float = DISTANCE_SLACK) -> list[tuple[int, int, float]]:
        """Pairs closer than their margin by more than ``slack`` (m) at some row of Q (N, 7):
        ``(row, pair, distance (m))`` at the pair's closest row, closest (relative to its margin) first."""
        if not self.pairs or not len(Q):
            return []
        below = self.distances(Q) - self.margins()[None]
        rows = np.argmin(below, axis=0)
        worst = below[rows, np.arange(len(self.pairs))]
        order = [int(i) for i in np.argsort(worst) if worst[i] < -slack]
        return [(int(rows[i]), i, float(worst[i] + self.pairs[i].margin)) for i in order]

    def shortfall_text(self, command: int, pair: int, distance: float, sample: int | None = None) -> str:
        """``"link2-hand 7.12 mm (margin 10 mm) at command 812, path sample 41"`` (sample optional)."""
        p = self.pairs[pair]
        where = "" if sample is None else f", path sample {sample}"
        return f"{p.name[0]}-{p.name[1]} {distance * 1e3:.2f} mm (margin {p.margin * 1e3:g} mm) at command {command}{where}"

    def capsules(self, pairs: Any) -> tuple[int, ...]:
        """The robot capsules (sorted indices) that the ``pairs`` (indices, −1 ignored) involve."""
        used: set[int] = set()
        for i in np.unique(np.asarray(pairs)):
            if i >= 0:
                p = self.pairs[int(i)]
                used |= {p.a} if p.obstacle else {p.a, p.b}
        return tuple(sorted(used))

    def slot(self, pair: int, q: np.ndarray, extra: float, capsules: tuple[int, ...]) -> np.ndarray:
        """Slot parameters of ``pair`` at the configuration ``q`` for rows built with
        ``capsules``: the normal of its closest points there and β = radii + margin +
        ``extra`` (+ the obstacle's support)."""
        from qpik.collision import capsules_world

        p = self.pairs[pair]
        w0, w1, r = capsules_world(self.robot, q)
        C = len(capsules)
        out = np.zeros(slot_parameters(C))
        out[5 + capsules.index(p.a)] = 1.0
        if p.obstacle:
            kinds, params, _, _ = self.scene.arrays(self.robot.collision)
            kind, par = int(kinds[p.b]), params[p.b]
            witness, normal = np.empty(3), np.empty(3)
            capsule_obstacle(w0[p.a], w1[p.a], r[p.a], kind, par, witness, normal)
            n = par[:3].copy() if kind == PLANE else normal / max(np.linalg.norm(normal), 1e-12)
            if kind == PLANE:
                support = par[3]
            elif kind == SPHERE:
                support = n @ par[:3] + par[3]
            elif kind == CAPSULE:
                support = max(n @ par[0:3], n @ par[3:6]) + par[6]
            else:  # BOX: centre, half extents, rotation (row-major; columns are the box axes)
                assert kind == BOX
                R = par[6:15].reshape(3, 3)
                support = n @ par[:3] + float(np.sum(np.abs(n @ R) * par[3:6]))
            beta = support + r[p.a]
            out[4] = -INACTIVE  # the j = 1 rows repeat the j = 0 rows for an obstacle
        else:
            out[5 + C + capsules.index(p.b)] = 1.0
            s, t, dist = segment_segment(w0[p.a], w1[p.a], w0[p.b], w1[p.b])
            ca_, cb = w0[p.a] + s * (w1[p.a] - w0[p.a]), w0[p.b] + t * (w1[p.b] - w0[p.b])
            n = ca_ - cb
            if np.linalg.norm(n) < 1e-9:  # touching segments: the direction between their middles
                n = 0.5 * (w0[p.a] + w1[p.a] - w0[p.b] - w1[p.b])
            n = n / max(np.linalg.norm(n), 1e-12)
            beta = r[p.a] + r[p.b]
        out[0:3] = n
        out[3] = beta + p.margin + extra
        if not p.obstacle:
            out[4] = out[3]
        return out

    @staticmethod
    def inactive(C: int) -> np.ndarray:
        out = np.zeros(slot_parameters(C))
        out[3:5] = -INACTIVE
        return out

