"""The robot's own body as capsules, and exact distances between them.

Data: franka_description 1.0.1's self-collision model (``robots_common_franka_arm.xacro``,
``end_effectors_common_franka_hand.xacro``, Apache-2.0, commit in
``shared/data/franka_description/COMMIT``), copied into ``configs/*.toml`` ``[collision]``.
A capsule is the set of points within ``radius`` of a segment [p0, p1]; the xacro macro
``collision_capsule(radius, length, xyz, direction)`` puts the segment's centre at ``xyz``
along the ``direction`` axis of the link's ``*_sc`` frame, length ``length``.

Frames (index ``L``): 0 = link0 (the base), 1…7 = link1…link7, which are qpik's modified-DH
joint frames (^{i-1}T_i = RotX(α_i) TransX(a_i) TransZ(d_i) RotZ(q_i)), 8 = link8 (flange,
TransZ(flange_d) on frame 7). A ``*_sc`` frame rotated relative to its link (link7: RotZ(+π/4))
and the Franka Hand frame (flange · RotZ(−π/4)) are folded into the endpoints at load time,
so every capsule is stored as (frame index, p0, p1, radius) in one of the frames 0…8.

Distance of two capsules = |c_a − c_b| − r_a − r_b with (c_a, c_b) the closest points of
their segments (negative: penetration depth along the segments' closest direction). Its
gradient in q is n·(J_a(c_a) − J_b(c_b)), n = (c_a − c_b)/|c_a − c_b|, J_x(c) the
linear Jacobian of the point c fixed to capsule x's frame:
column j (joint j+1 ≤ L) = z_{j+1} × (c − o_{j+1}).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from qpik.errors import ConfigError

N_FRAMES = 9  # link0 … link7, link8 (flange)
FRAME_INDEX = {f"link{i}": i for i in range(N_FRAMES)}
FRAME_INDEX["flange"] = 8
_AXES = {"x": 0, "y": 1, "z": 2}
# |d1 × d2|² below this fraction of |d1|²|d2|² (sin²θ): treated as parallel. Either branch is then
# within ~1e-8 · length of the exact distance: the parallel one errs by ≤ length·sinθ, the general
# one by its cancellation (~1e-16/sin²θ in s) times the distance's slope along s (≤ length·sinθ).
PARALLEL_TOLERANCE = 1e-16


# ---------------------------------------------------------------------- segment distances
@numba.njit(cache=True)
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@numba.njit(cache=True)
def segment_segment(p0, p1, q0, q1):
    """Closest points of the segments [p0, p1] and [q0, q1] (3-vectors, m), in closed form.

    Minimises |p(s) − q(t)|² over s, t ∈ [0, 1], p(s) = p0 + s d1, q(t) = q0 + t d2
    (Ericson, Real-Time Collision Detection §5.1.9): with a = d1·d1, e = d2·d2, b = d1·d2,
    c = d1·r, f = d2·r, r = p0 − q0, the unconstrained minimum is s = (b f − c e)/(a e − b²),
    then t = (b s + f)/e clamped, and s recomputed from the clamped t. Degenerate segments
    (a or e ≈ 0) reduce to point–segment. Parallel segments (a e − b² ≈ 0) have a whole
    interval of closest pairs with the same distance and direction: the middle of the
    overlap is taken, so the lever arms of the gradient move continuously as the segments
    turn through parallel. Returns (s, t, distance)."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-24
    if a <= eps and e <= eps:
        s, t = 0.0, 0.0
    elif a <= eps:
        s, t = 0.0, _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            s, t = _clamp01(-c / a), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            if denom > PARALLEL_TOLERANCE * a * e:
                s = _clamp01((b * f - c * e) / denom)
            else:  # parallel: middle of the projections of q0 and q1 onto segment p
                s = 0.5 * (_clamp01(-c / a) + _clamp01((b - c) / a))
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = rx + s * d1x - t * d2x
    dy = ry + s * d1y - t * d2y
    dz = rz + s * d1z - t * d2z
    return s, t, math.sqrt(dx * dx + dy * dy + dz * dz)


@numba.njit(cache=True)
def point_segment(p, q0, q1):
    """Closest point of [q0, q1] to p: (t, distance) with q0 + t (q1 − q0), t ∈ [0, 1]."""
    dx, dy, dz = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    e = dx * dx + dy * dy + dz * dz
    t = 0.0
    if e > 1e-24:
        t = _clamp01(((p[0] - q0[0]) * dx + (p[1] - q0[1]) * dy + (p[2] - q0[2]) * dz) / e)
    x, y, z = q0[0] + t * dx - p[0], q0[1] + t * dy - p[1], q0[2] + t * dz - p[2]
    return t, math.sqrt(x * x + y * y + z * z)


# ---------------------------------------------------------------------- forward kinematics
@numba.njit(cache=True)
def link_frames(q, a, d, alpha, flange_d, out):
    """Poses of link0…link8 in the base frame, written to ``out`` (9, 4, 4): modified DH,
    ^{i-1}T_i = [[cq, −sq, 0, a], [cα sq, cα cq, −sα, −sα d], [sα sq, sα cq, cα, cα d]]
    (RotX(α) TransX(a) TransZ(d) RotZ(q)); link8 = link7 · TransZ(flange_d)."""
    out[0, :, :] = 0.0
    for i in range(4):
        out[0, i, i] = 1.0
    loc = np.empty((3, 4))
    for i in range(7):
        cq, sq = math.cos(q[i]), math.sin(q[i])
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        loc[0, 0], loc[0, 1], loc[0, 2], loc[0, 3] = cq, -sq, 0.0, a[i]
        loc[1, 0], loc[1, 1], loc[1, 2], loc[1, 3] = ca * sq, ca * cq, -sa, -sa * d[i]
        loc[2, 0], loc[2, 1], loc[2, 2], loc[2, 3] = sa * sq, sa * cq, ca, ca * d[i]
        for r in range(3):
            for c in range(4):
                acc = out[i, r, 0] * loc[0, c] + out[i, r, 1] * loc[1, c] + out[i, r, 2] * loc[2, c]
                if c == 3:
                    acc += out[i, r, 3]
                out[i + 1, r, c] = acc
        out[i + 1, 3, :] = 0.0
        out[i + 1, 3, 3] = 1.0
    out[8, :, :] = out[7, :, :]
    for r in range(3):
        out[8, r, 3] = out[7, r, 3] + out[7, r, 2] * flange_d


@numba.njit(cache=True)
def capsule_world(frames, cap_frame, cap_p0, cap_p1, w0, w1):
    """World endpoints (C, 3) of every capsule from the link frames (9, 4, 4)."""
    for k in range(cap_frame.shape[0]):
        T = frames[cap_frame[k]]
        for r in range(3):
            w0[k, r] = T[r, 0] * cap_p0[k, 0] + T[r, 1] * cap_p0[k, 1] + T[r, 2] * cap_p0[k, 2] + T[r, 3]
            w1[k, r] = T[r, 0] * cap_p1[k, 0] + T[r, 1] * cap_p1[k, 1] + T[r, 2] * cap_p1[k, 2] + T[r, 3]


@numba.njit(cache=True)
def point_jacobian(frames, link, p, out):
    """Linear Jacobian (3, 7) of the point p (world, m) fixed to frame ``link`` (0…8):
    column j = z_{j+1} × (p − o_{j+1}) for joints j+1 ≤ min(link, 7), zero beyond."""
    out[:, :] = 0.0
    for j in range(min(link, 7)):
        T = frames[j + 1]
        zx, zy, zz = T[0, 2], T[1, 2], T[2, 2]
        rx, ry, rz = p[0] - T[0, 3], p[1] - T[1, 3], p[2] - T[2, 3]
        out[0, j] = zy * rz - zz * ry
        out[1, j] = zz * rx - zx * rz
        out[2, j] = zx * ry - zy * rx


@numba.njit(cache=True)
def self_distances_many(Q, a, d, alpha, flange_d, cap_frame, cap_p0, cap_p1, cap_r, pair_a, pair_b, out):
    """Distances (m) of the capsule pairs (pair_a[k], pair_b[k]) at every row of Q (N, 7),
    written to ``out`` (N, K)."""
    frames = np.empty((N_FRAMES, 4, 4))
    C = cap_frame.shape[0]
    w0, w1 = np.empty((C, 3)), np.empty((C, 3))
    for n in range(Q.shape[0]):
        link_frames(Q[n], a, d, alpha, flange_d, frames)
        capsule_world(frames, cap_frame, cap_p0, cap_p1, w0, w1)
        for k in range(pair_a.shape[0]):
            i, j = pair_a[k], pair_b[k]
            _, _, dist = segment_segment(w0[i], w1[i], w0[j], w1[j])
            out[n, k] = dist - cap_r[i] - cap_r[j]


# ---------------------------------------------------------------------- the model as data
@dataclass(frozen=True)
class CapsuleModel:
    """Capsules (C) of one robot and tool, and the checked pairs.

    ``names[k]``: the link (or tool) the capsule belongs to ("link0"…"link7", "hand");
    ``frame[k]``: its frame index 0…8 (module doc); ``p0``, ``p1`` (C, 3): segment ends in
    that frame (m); ``radius`` (C,) (m). ``link_pairs``: the checked link pairs (names);
    ``pair_a``, ``pair_b`` (K,): the capsule pairs they expand to; ``pair_link`` (K,): index
    into ``link_pairs``. ``source``: where the numbers come from. ``known_links``: every link
    name the robot's config knows, any tool's included (what a scene may exempt)."""

    names: tuple[str, ...]
    frame: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    radius: np.ndarray
    link_pairs: tuple[tuple[str, str], ...]
    pair_a: np.ndarray
    pair_b: np.ndarray
    pair_link: np.ndarray
    source: str
    known_links: frozenset[str] = frozenset()

    @property
    def links(self) -> tuple[str, ...]:
        """The distinct link names, in capsule order."""
        return tuple(dict.fromkeys(self.names))

    def summary(self) -> str:
        rows = [f"self-collision model: {len(self.names)} capsules, {len(self.link_pairs)} checked link pairs "
                f"({len(self.pair_a)} capsule pairs); source: {self.source}",
                f"{'link':>6} {'frame':>6} {'p0 (m)':>26} {'p1 (m)':>26} {'radius':>7}"]
        for k, name in enumerate(self.names):
            rows.append(f"{name:>6} {self.frame[k]:>6} {_fmt(self.p0[k]):>26} {_fmt(self.p1[k]):>26} "
                        f"{self.radius[k]:7.3f}")
        rows.append("checked pairs: " + ", ".join(f"{a}-{b}" for a, b in self.link_pairs))
        return "\n".join(rows)


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:+.4f}" for x in v) + ")"


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rpy(rpy) -> np.ndarray:
    from qpik.robot import rpy_matrix

    return rpy_matrix(np.asarray(rpy, dtype=float))


def build_capsule_model(section: dict, tool_capsules: list[dict] | None, where: str) -> CapsuleModel:
    """The :class:`CapsuleModel` from a config's ``[collision]`` section (and the tool's
    capsule list, or None). Raises :class:`ConfigError` naming the bad entry."""
    try:
        frames = {name: (FRAME_INDEX[spec["parent"]], _rpy(spec["rpy"])) for name, spec in section.get("frames", {}).items()}
        entries = list(section["capsules"]) + list(tool_capsules or [])
        names, frame, p0, p1, radius = [], [], [], [], []
        for k, cap in enumerate(entries):
            link = cap["link"]
            if link in frames:
                index, R = frames[link]
            elif link in FRAME_INDEX:
                index, R = FRAME_INDEX[link], np.eye(3)
            else:
                raise ConfigError(f"{where}: collision capsule {k}: unknown link {link!r}")
            axis = np.zeros(3)
            direction = str(cap["direction"])
            if direction.lstrip("-") not in _AXES:
                raise ConfigError(f"{where}: collision capsule {k}: direction must be x, y or z, got {direction!r}")
            axis[_AXES[direction.lstrip("-")]] = 1.0
            centre = np.asarray(cap["xyz"], dtype=float)
            length, r = float(cap["length"]), float(cap["radius"])
            if centre.shape != (3,) or not np.all(np.isfinite(centre)) or not (length >= 0) or not (r > 0):
                raise ConfigError(f"{where}: collision capsule {k} ({link}): need xyz (3), length >= 0, radius > 0")
            names.append(link)
            frame.append(index)
            p0.append(R @ (centre - 0.5 * length * axis))
            p1.append(R @ (centre + 0.5 * length * axis))
            radius.append(r)
        present = set(names)
        link_pairs, pa, pb, pl = [], [], [], []
        for a, b in section["pairs"]:
            if a not in present or b not in present:
                if a in FRAME_INDEX and b in FRAME_INDEX or a == "hand" or b == "hand":
                    continue  # a pair with the tool's capsules when the tool has none
                raise ConfigError(f"{where}: collision pair ({a}, {b}): unknown link")
            link_pairs.append((a, b))
            for i, na in enumerate(names):
                for j, nb in enumerate(names):
                    if na == a and nb == b:
                        pa.append(i)
                        pb.append(j)
                        pl.append(len(link_pairs) - 1)
        source = str(section.get("source", ""))
    except KeyError as exc:
        raise ConfigError(f"{where}: [collision] is missing key {exc}") from None
    as_int = lambda x: np.asarray(x, dtype=np.int64)  # noqa: E731
    known = set(FRAME_INDEX) | set(frames) | set(names)
    known |= {str(cap.get("link")) for tool in section.get("tools", {}).values() for cap in tool}
    return CapsuleModel(tuple(names), as_int(frame), np.array(p0).reshape(-1, 3), np.array(p1).reshape(-1, 3),
                        np.asarray(radius, dtype=float), tuple(link_pairs), as_int(pa), as_int(pb), as_int(pl),
                        source, frozenset(known))


def dh_arrays(robot) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The DH table as the kernels take it (a, d, alpha, flange_d); ConfigError for URDF robots."""
    if robot.urdf is not None:
        raise ConfigError(f"{robot.source}: collision distances need the DH model (robot loaded from a URDF)")
    dh = robot.dh
    return (np.ascontiguousarray(dh.a, dtype=float), np.ascontiguousarray(dh.d, dtype=float),
            np.ascontiguousarray(dh.alpha, dtype=float), float(dh.flange_d))


def _as_q(q) -> tuple[np.ndarray, bool]:
    arr = np.asarray(q, dtype=float)
    single = arr.ndim == 1
    arr = np.ascontiguousarray(arr.reshape(-1, 7) if arr.size % 7 == 0 and arr.ndim in (1, 2) else arr)
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise ValueError(f"q must have shape (7,) or (N, 7), got {np.shape(q)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("q must be finite")
    return arr, single


def pair_distances(robot, q) -> np.ndarray:
    """Distances (m) of every checked capsule pair at q ((7,) → (K,), (N, 7) → (N, K))."""
    model = robot.collision
    Q, single = _as_q(q)
    out = np.empty((len(Q), len(model.pair_a)))
    self_distances_many(Q, *dh_arrays(robot), model.frame, model.p0, model.p1, model.radius, model.pair_a,
                        model.pair_b, out)
    return out[0] if single else out


def self_collision_distance(robot, q):
    """Smallest distance (m) between any checked pair of the robot's capsules at q, and the
    link pair it belongs to. ``q`` (7,) → (float, (link_a, link_b)); (N, 7) → (distances (N,),
    list of N link pairs)."""
    model = robot.collision
    Q, single = _as_q(q)
    d = pair_distances(robot, Q)
    if d.shape[1] == 0:
        far = np.full(len(Q), np.inf)
        return (math.inf, ("", "")) if single else (far, [("", "")] * len(Q))
    k = np.argmin(d, axis=1)
    best = d[np.arange(len(Q)), k]
    pairs = [model.link_pairs[model.pair_link[i]] for i in k]
    return (float(best[0]), pairs[0]) if single else (best, pairs)


def capsules_world(robot, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World endpoints (C, 3), (C, 3) and radii (C,) of the robot's capsules at q (7,)."""
    model = robot.collision
    frames = np.empty((N_FRAMES, 4, 4))
    link_frames(np.ascontiguousarray(q, dtype=float), *dh_arrays(robot), frames)
    w0, w1 = np.empty((len(model.names), 3)), np.empty((len(model.names), 3))
    capsule_world(frames, model.frame, model.p0, model.p1, w0, w1)
    return w0, w1, model.radius.copy()


def contact_message(report, sample_of_command=None) -> str:
    """For an offline result: "" if the validator's collision conditions passed, else one line
    naming the first command in contact, its path sample (``sample_of_command(k)``), the pair
    and the smallest distance — a path that cannot be followed without contact is reported,
    never returned as a success."""
    parts = []
    for name in ("self_collision", "scene_collision"):
        if name not in [c.name for c in report.conditions]:
            continue
        c = report[name]
        if c.passed:
            continue
        where = "" if sample_of_command is None else f", path sample {sample_of_command(c.first_tick)}"
        parts.append(f"{name.replace('_', ' ')}: contact from command {c.first_tick} (t = {(c.first_tick + 1) * report.dt:.3f} s"
                     f"{where}), {c.pair[0]}-{c.pair[1]}, smallest distance {c.distance * 1e3:.1f} mm")
    return "; ".join(parts)
