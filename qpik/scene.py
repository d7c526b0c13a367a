"""What the robot stands in: planes, boxes, spheres and capsules, in the base frame (m).

The robot's controller knows nothing about them (``shared/spec/geometry-notes.md``): an arm
driven through its mounting surface is stopped only by the contact. qpik keeps the robot's
capsules (:mod:`qpik.collision`) away from every obstacle of a :class:`Scene`.

Distances between a capsule (segment [w0, w1], radius r) and an obstacle, each with the
witness point w on the capsule's segment and the unit normal n (from the obstacle towards
the capsule, so that moving w along n increases the distance at rate 1):

* plane {x : n·x = o} (free side n·x > o): d = min(n·w0, n·w1) − o − r — exact; the witness
  is the lower end (the middle of the segment when both are level within 1e-12 m);
* sphere (c, R): d = |w − c| − r − R with w the closest point of the segment to c — exact;
* capsule (p0, p1, ρ): d = |w − v| − r − ρ with the closed-form segment–segment closest
  points (:func:`qpik.collision.segment_segment`) — exact;
* box (c, half extents h, rotation R): d = min over t ∈ [0, 1] of sdf(w0 + t (w1 − w0)) − r,
  sdf the box's signed distance (x = Rᵀ(p − c), e = |x| − h: |max(e, 0)| + min(max eᵢ, 0)).
  Outside the box, sdf² = Σᵢ max(|xᵢ| − hᵢ, 0)², and along the segment x(t) = x₀ + t u each
  term is a quadratic in t between the (at most six) breakpoints where xᵢ(t) = ±hᵢ: on each
  of the ≤ 7 intervals the sum is one quadratic, minimised in closed form — exact. Only a
  segment that enters the box (sdf² = 0 somewhere) needs the signed value inside; the sdf is
  convex, so along the segment it is a convex function of t and golden-section search finds
  its minimum (tolerance 0.618⁵⁰ = 3.5e-11 of the segment's length), negative inside.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np

from qpik.collision import N_FRAMES, capsule_world, dh_arrays, link_frames, point_segment, segment_segment
from qpik.errors import QpikError

PLANE, SPHERE, CAPSULE, BOX = 0, 1, 2, 3
KIND_NAMES = {PLANE: "plane", SPHERE: "sphere", CAPSULE: "capsule", BOX: "box"}
N_PARAMS = 16  # plane: n, o; sphere: c, R; capsule: p0, p1, ρ; box: c, h, R (row-major)
GOLDEN_ITERATIONS = 50


class SceneError(QpikError, ValueError):
    """A scene obstacle or scene file is malformed (the message names it)."""


# ---------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def _box_sdf(px, py, pz, par, normal):
    """Signed distance (m) of the point (px, py, pz) to the box in ``par``; writes the outward
    unit normal of the nearest surface point (the gradient of the sdf) to ``normal``."""
    dx, dy, dz = px - par[0], py - par[1], pz - par[2]
    x0 = par[6] * dx + par[9] * dy + par[12] * dz  # x = Rᵀ (p − c)
    x1 = par[7] * dx + par[10] * dy + par[13] * dz
    x2 = par[8] * dx + par[11] * dy + par[14] * dz
    e0, e1, e2 = abs(x0) - par[3], abs(x1) - par[4], abs(x2) - par[5]
    o0, o1, o2 = max(e0, 0.0), max(e1, 0.0), max(e2, 0.0)
    outside = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    if outside > 0.0:
        n0, n1, n2 = math.copysign(o0, x0) / outside, math.copysign(o1, x1) / outside, math.copysign(o2, x2) / outside
        sdf = outside
    else:
        n0 = n1 = n2 = 0.0
        if e0 >= e1 and e0 >= e2:
            n0, sdf = math.copysign(1.0, x0), e0
        elif e1 >= e2:
            n1, sdf = math.copysign(1.0, x1), e1
        else:
            n2, sdf = math.copysign(1.0, x2), e2
    for r in range(3):
        normal[r] = par[6 + 3 * r] * n0 + par[7 + 3 * r] * n1 + par[8 + 3 * r] * n2
    return sdf


@numba.njit(cache=True)
def capsule_obstacle(w0, w1, r, kind, par, witness, normal):
    """Distance (m) between the capsule (w0, w1, r) and one obstacle (module doc); writes the
    witness point on the capsule's segment and the unit normal from the obstacle to it."""
    if kind == PLANE:
        h0 = par[0] * w0[0] + par[1] * w0[1] + par[2] * w0[2]
        h1 = par[0] * w1[0] + par[1] * w1[1] + par[2] * w1[2]
        t = 0.0 if h0 < h1 - 1e-12 else (1.0 if h1 < h0 - 1e-12 else 0.5)
        for i in range(3):
            witness[i] = w0[i] + t * (w1[i] - w0[i])
            normal[i] = par[i]
        return min(h0, h1) - par[3] - r
    if kind == SPHERE:
        t, dist = point_segment(par[:3], w0, w1)
        for i in range(3):
            witness[i] = w0[i] + t * (w1[i] - w0[i])
        _unit(witness, par[:3], dist, w1, w0, normal)
        return dist - r - par[3]
    if kind == CAPSULE:
        s, t, dist = segment_segment(w0, w1, par[0:3], par[3:6])
        for i in range(3):
            witness[i] = w0[i] + s * (w1[i] - w0[i])
            normal[i] = par[i] + t * (par[3 + i] - par[i])  # the obstacle's closest point, for now
        _unit(witness, normal, dist, w1, w0, normal)
        return dist - r - par[6]
    t = _box_outside_parameter(w0, w1, par)
    if t < 0.0:  # the segment enters the box: the signed distance inside, by golden section
        t = _box_inside_parameter(w0, w1, par, witness, normal)
    return _box_sdf_at(w0, w1, t, par, witness, normal) - r


@numba.njit(cache=True)
def _box_outside_parameter(w0, w1, par):
    """The t ∈ [0, 1] of the segment point nearest the box (module doc: the piecewise
    quadratic sdf² minimised per interval), or −1 if the segment touches or enters it."""
    d0, d1, d2 = w0[0] - par[0], w0[1] - par[1], w0[2] - par[2]
    e0, e1, e2 = w1[0] - w0[0], w1[1] - w0[1], w1[2] - w0[2]
    x = (par[6] * d0 + par[9] * d1 + par[12] * d2, par[7] * d0 + par[10] * d1 + par[13] * d2,
         par[8] * d0 + par[11] * d1 + par[14] * d2)  # x(t) = Rᵀ (w0 + t (w1 − w0) − c) = x + t u
    u = (par[6] * e0 + par[9] * e1 + par[12] * e2, par[7] * e0 + par[10] * e1 + par[13] * e2,
         par[8] * e0 + par[11] * e1 + par[14] * e2)
    cuts = np.empty(8)
    cuts[0], n = 0.0, 1
    for i in range(3):
        if u[i] != 0.0:
            for side in (-1.0, 1.0):
                t = (side * par[3 + i] - x[i]) / u[i]
                if 0.0 < t < 1.0:
                    cuts[n] = t
                    n += 1
    cuts[n] = 1.0
    n += 1
    for k in range(1, n):  # insertion sort of ≤ 8 values
        v, j = cuts[k], k - 1
        while j >= 0 and cuts[j] > v:
            cuts[j + 1] = cuts[j]
            j -= 1
        cuts[j + 1] = v
    best, best_t = np.inf, 0.0
    for k in range(n - 1):
        lo, hi = cuts[k], cuts[k + 1]
        mid = 0.5 * (lo + hi)
        o0, a0 = _slab(x[0], u[0], par[3], mid)  # f(t) = Σ aᵢ (oᵢ + t uᵢ)², aᵢ = 1 outside slab i
        o1, a1 = _slab(x[1], u[1], par[4], mid)
        o2, a2 = _slab(x[2], u[2], par[5], mid)
        quad = a0 * u[0] * u[0] + a1 * u[1] * u[1] + a2 * u[2] * u[2]
        lin = a0 * o0 * u[0] + a1 * o1 * u[1] + a2 * o2 * u[2]
        t = min(max(-lin / quad, lo), hi) if quad > 0.0 else lo
        f = a0 * (o0 + t * u[0]) ** 2 + a1 * (o1 + t * u[1]) ** 2 + a2 * (o2 + t * u[2]) ** 2
        if f < best:
            best, best_t = f, t
    return best_t if best > 0.0 else -1.0


@numba.njit(cache=True)
def _slab(x, u, h, t):
    """(offset, 1.0) of the coordinate x + t u beyond its slab [−h, h] (x − h above, x + h
    below), (0.0, 0.0) inside it."""
    xm = x + t * u
    if xm > h:
        return x - h, 1.0
    if xm < -h:
        return x + h, 1.0
    return 0.0, 0.0


@numba.njit(cache=True)
def _box_inside_parameter(w0, w1, par, p, g):
    """Golden-section search of the convex sdf along a segment that enters the box (module
    doc); ``p``, ``g``: scratch (3,)."""
    inv_phi = 0.6180339887498949
    lo, hi = 0.0, 1.0
    a = hi - inv_phi * (hi - lo)
    b = lo + inv_phi * (hi - lo)
    fa = _box_sdf_at(w0, w1, a, par, p, g)
    fb = _box_sdf_at(w0, w1, b, par, p, g)
    for _ in range(GOLDEN_ITERATIONS):
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = hi - inv_phi * (hi - lo)
            fa = _box_sdf_at(w0, w1, a, par, p, g)
        else:
            lo, a, fa = a, b, fb
            b = lo + inv_phi * (hi - lo)
            fb = _box_sdf_at(w0, w1, b, par, p, g)
    t = 0.5 * (lo + hi)
    best = _box_sdf_at(w0, w1, t, par, p, g)
    for end in (0.0, 1.0):  # the minimum of a convex function on [0, 1] may sit on an end
        f = _box_sdf_at(w0, w1, end, par, p, g)
        if f < best:
            best, t = f, end
    return t


@numba.njit(cache=True)
def _box_sdf_at(w0, w1, t, par, p, normal):
    """sdf at p = w0 + t (w1 − w0), written to ``p``; the normal to ``normal``."""
    for i in range(3):
        p[i] = w0[i] + t * (w1[i] - w0[i])
    return _box_sdf(p[0], p[1], p[2], par, normal)


@numba.njit(cache=True)
def _unit(a, b, dist, w1, w0, out):
    """(a − b)/dist, or — when the two points coincide — a unit vector normal to the segment
    (any direction is a valid normal of a contact at a point: the gradient is not unique)."""
    if dist > 1e-12:
        for i in range(3):
            out[i] = (a[i] - b[i]) / dist
        return
    ux, uy, uz = w1[0] - w0[0], w1[1] - w0[1], w1[2] - w0[2]
    cx, cy, cz = -uy, ux, 0.0  # u × z
    if cx * cx + cy * cy < 1e-24:
        cx, cy, cz = 0.0, -uz, uy  # u × x
    n = math.sqrt(cx * cx + cy * cy + cz * cz)
    if n < 1e-300:
        out[0], out[1], out[2] = 0.0, 0.0, 1.0
        return
    out[0], out[1], out[2] = cx / n, cy / n, cz / n


@numba.njit(cache=True)
def scene_distances_many(Q, a, d, alpha, flange_d, cap_frame, cap_p0, cap_p1, cap_r, kinds, params, pair_cap,
                         pair_obs, out):
    """Distances (m) of the (capsule, obstacle) pairs at every row of Q (N, 7) → out (N, K)."""
    frames = np.empty((N_FRAMES, 4, 4))
    C = cap_frame.shape[0]
    w0, w1 = np.empty((C, 3)), np.empty((C, 3))
    witness, normal = np.empty(3), np.empty(3)
    for n in range(Q.shape[0]):
        link_frames(Q[n], a, d, alpha, flange_d, frames)
        capsule_world(frames, cap_frame, cap_p0, cap_p1, w0, w1)
        for k in range(pair_cap.shape[0]):
            c, o = pair_cap[k], pair_obs[k]
            out[n, k] = capsule_obstacle(w0[c], w1[c], cap_r[c], kinds[o], params[o], witness, normal)


@numba.njit(cache=True)
def scene_smallest_many(Q, a, d, alpha, flange_d, cap_frame, cap_p0, cap_p1, cap_r, kinds, params, pair_cap,
                        pair_obs, best, which):
    """Smallest (capsule, obstacle) distance (m) at every row of Q → best (N,), and its pair
    index → which (N,). A box pair is evaluated only when its cheap lower bound (segment to
    the box's centre, minus the half-diagonal and the radius) is below the best so far."""
    frames = np.empty((N_FRAMES, 4, 4))
    C = cap_frame.shape[0]
    w0, w1 = np.empty((C, 3)), np.empty((C, 3))
    witness, normal = np.empty(3), np.empty(3)
    for n in range(Q.shape[0]):
        link_frames(Q[n], a, d, alpha, flange_d, frames)
        capsule_world(frames, cap_frame, cap_p0, cap_p1, w0, w1)
        best[n], which[n] = np.inf, -1
        for k in range(pair_cap.shape[0]):
            c, o = pair_cap[k], pair_obs[k]
            if kinds[o] == BOX:
                _, to_centre = point_segment(params[o, :3], w0[c], w1[c])
                half = math.sqrt(params[o, 3] ** 2 + params[o, 4] ** 2 + params[o, 5] ** 2)
                if to_centre - half - cap_r[c] >= best[n]:
                    continue
            dist = capsule_obstacle(w0[c], w1[c], cap_r[c], kinds[o], params[o], witness, normal)
            if dist < best[n]:
                best[n], which[n] = dist, k


# ---------------------------------------------------------------------- the scene
@dataclass(frozen=True)
class Obstacle:
    """One obstacle: ``kind`` (PLANE, SPHERE, CAPSULE, BOX), its parameter row (N_PARAMS),
    a ``name`` and the robot links it is not checked against (``exempt``)."""

    kind: int
    params: np.ndarray
    name: str
    exempt: tuple[str, ...] = ()

    def describe(self) -> str:
        p = self.params
        v = lambda x: "(" + ", ".join(f"{y:+.3f}" for y in x) + ")"  # noqa: E731
        if self.kind == PLANE:
            text = f"plane normal {v(p[:3])}, offset {p[3]:+.3f} m"
        elif self.kind == SPHERE:
            text = f"sphere centre {v(p[:3])}, radius {p[3]:.3f} m"
        elif self.kind == CAPSULE:
            text = f"capsule {v(p[:3])} – {v(p[3:6])}, radius {p[6]:.3f} m"
        else:
            text = f"box centre {v(p[:3])}, half extents {v(p[3:6])}"
        return f"{self.name}: {text}" + (f"; exempt: {', '.join(self.exempt)}" if self.exempt else "")


@dataclass
class Scene:
    """Obstacles in the robot's base frame. Build with ``Scene.empty()`` / ``Scene.default()``
    (the mounting surface, plane z = 0, links 0 and 1 exempt: they stand on it) /
    ``Scene.load(path.toml)`` and the ``add_*`` methods (each returns the scene)."""

    obstacles: list[Obstacle] = field(default_factory=list)

    @classmethod
    def empty(cls) -> "Scene":
        return cls()

    @classmethod
    def default(cls) -> "Scene":
        """The plane z = 0 of the base frame (what the arm is mounted on); link0 and link1 are
        exempt (link0 stands on it, link1's capsule reaches below the base's top)."""
        return cls().add_plane((0.0, 0.0, 1.0), 0.0, name="mounting_plane", exempt=("link0", "link1"))

    def _add(self, kind: int, values: list[float], name: str | None, exempt) -> "Scene":
        params = np.zeros(N_PARAMS)
        params[:len(values)] = values
        if not np.all(np.isfinite(params)):
            raise SceneError(f"{KIND_NAMES[kind]} {name or ''}: parameters must be finite")
        if isinstance(exempt, str) or not all(isinstance(x, str) for x in exempt):
            raise SceneError(f"{name or KIND_NAMES[kind]}: exempt must be a list of link names, got {exempt!r}")
        name = name or f"{KIND_NAMES[kind]}{len(self.obstacles)}"
        if any(o.name == name for o in self.obstacles):
            raise SceneError(f"obstacle name {name!r} is used twice")
        self.obstacles.append(Obstacle(kind, params, name, tuple(str(x) for x in exempt)))
        return self

    def add_plane(self, normal, offset: float, name: str | None = None, exempt=()) -> "Scene":
        """The half-space n·x ≤ offset is solid (n normalised here; the robot is on n·x > offset)."""
        n = _vector(normal, 3, "plane normal")
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            raise SceneError("plane normal must be nonzero")
        return self._add(PLANE, [*(n / norm), float(offset) / norm], name, exempt)

    def add_box(self, center, half_extents, rotation=None, name: str | None = None, exempt=()) -> "Scene":
        """A box: centre (m), half extents (m, > 0), rotation (3×3, box axes in the base frame)."""
        c, h = _vector(center, 3, "box center"), _vector(half_extents, 3, "box half_extents")
        if np.any(h <= 0):
            raise SceneError(f"box half_extents must be > 0, got {h.tolist()}")
        R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise SceneError("box rotation must be a 3×3 rotation matrix")
        return self._add(BOX, [*c, *h, *R.ravel()], name, exempt)

    def add_sphere(self, center, radius: float, name: str | None = None, exempt=()) -> "Scene":
        c = _vector(center, 3, "sphere center")
        if not float(radius) > 0:
            raise SceneError(f"sphere radius must be > 0, got {radius}")
        return self._add(SPHERE, [*c, float(radius)], name, exempt)

    def add_capsule(self, p0, p1, radius: float, name: str | None = None, exempt=()) -> "Scene":
        a, b = _vector(p0, 3, "capsule p0"), _vector(p1, 3, "capsule p1")
        if not float(radius) > 0:
            raise SceneError(f"capsule radius must be > 0, got {radius}")
        return self._add(CAPSULE, [*a, *b, float(radius)], name, exempt)

    @classmethod
    def load(cls, path: str | Path) -> "Scene":
        """A TOML scene: arrays of tables ``[[plane]]`` (normal, offset), ``[[box]]`` (center,
        half_extents, optional rotation 3×3), ``[[sphere]]`` (center, radius), ``[[capsule]]``
        (p0, p1, radius); each may have ``name`` and ``exempt`` (link names)."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise SceneError(f"{path}: {exc}") from None
        scene = cls()
        known = {"plane": ("normal", "offset"), "box": ("center", "half_extents"), "sphere": ("center", "radius"),
                 "capsule": ("p0", "p1", "radius")}
        unknown = set(data) - set(known) - {"description"}
        if unknown:
            raise SceneError(f"{path}: unknown obstacle kind(s) {sorted(unknown)}; known: {sorted(known)}")
        for kind, keys in known.items():
            entries = data.get(kind, [])
            if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
                raise SceneError(f"{path}: {kind} must be an array of tables, [[{kind}]] (got [{kind}] or a value)")
            allowed = set(keys) | {"name", "exempt"} | ({"rotation"} if kind == "box" else set())
            for k, entry in enumerate(entries):
                typo = sorted(set(entry) - allowed)
                if typo:  # a misspelt key (exmept, radus) was ignored: its obstacle silently differed
                    raise SceneError(f"{path}: {kind} {k}: unknown key(s) {typo}; known: {sorted(allowed)}")
                try:
                    args = [entry[key] for key in keys]
                except KeyError as exc:
                    raise SceneError(f"{path}: {kind} {k}: missing key {exc}") from None
                extra = {"name": entry.get("name"), "exempt": entry.get("exempt", ())}
                if kind == "box":
                    extra["rotation"] = entry.get("rotation")
                try:
                    getattr(scene, f"add_{kind}")(*args, **extra)
                except SceneError as exc:
                    raise SceneError(f"{path}: {kind} {k}: {exc}") from None
        return scene

    def __len__(self) -> int:
        return len(self.obstacles)

    def summary(self) -> str:
        if not self.obstacles:
            return "scene: empty"
        return "scene:\n" + "\n".join("  " + o.describe() for o in self.obstacles)

    # ------------------------------------------------------------------ arrays for the kernels
    def arrays(self, model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(kinds (O,), params (O, N_PARAMS), pair_cap (K,), pair_obs (K,)): every capsule of
        ``model`` (a :class:`qpik.collision.CapsuleModel`) against every obstacle that does
        not exempt its link. SceneError for an exempted link the robot does not have (a typo
        exempted nothing: the arm's base then sat on the table at 0 mm, every command refused)."""
        for o in self.obstacles:
            unknown = sorted(set(o.exempt) - model.known_links) if model.known_links else []
            if unknown:
                raise SceneError(f"obstacle {o.name!r} exempts unknown link(s) {unknown}; the robot's links: "
                                 f"{sorted(model.known_links)}")
        kinds = np.array([o.kind for o in self.obstacles], dtype=np.int64)
        params = np.array([o.params for o in self.obstacles]).reshape(-1, N_PARAMS)
        pc, po = [], []
        for j, o in enumerate(self.obstacles):
            for i, name in enumerate(model.names):
                if name not in o.exempt:
                    pc.append(i)
                    po.append(j)
        return kinds, params, np.asarray(pc, dtype=np.int64), np.asarray(po, dtype=np.int64)

    def distances(self, robot, q) -> np.ndarray:
        """Distances (m) of every (capsule, obstacle) pair of :meth:`arrays` at q ((7,) → (K,),
        (N, 7) → (N, K))."""
        from qpik.collision import _as_q

        model = robot.collision
        Q, single = _as_q(q)
        kinds, params, pc, po = self.arrays(model)
        out = np.empty((len(Q), len(pc)))
        if len(pc):
            scene_distances_many(Q, *dh_arrays(robot), model.frame, model.p0, model.p1, model.radius, kinds, params,
                                 pc, po, out)
        return out[0] if single else out

    def pair_names(self, robot) -> list[tuple[str, str]]:
        """(link, obstacle name) of each pair of :meth:`arrays`, in order."""
        model = robot.collision
        _, _, pc, po = self.arrays(model)
        return [(model.names[c], self.obstacles[o].name) for c, o in zip(pc, po)]

    def smallest_distance(self, robot, q):
        """Smallest capsule–obstacle distance (m) at q and its (link, obstacle) pair:
        (7,) → (float, pair); (N, 7) → (distances (N,), list of N pairs)."""
        from qpik.collision import _as_q

        Q, single = _as_q(q)
        model = robot.collision
        kinds, params, pc, po = self.arrays(model)
        if len(pc) == 0:
            return (math.inf, ("", "")) if single else (np.full(len(Q), np.inf), [("", "")] * len(Q))
        best, k = np.empty(len(Q)), np.empty(len(Q), dtype=np.int64)
        scene_smallest_many(Q, *dh_arrays(robot), model.frame, model.p0, model.p1, model.radius, kinds, params, pc, po,
                            best, k)
        names = self.pair_names(robot)
        pairs = [names[i] for i in k]
        return (float(best[0]), pairs[0]) if single else (best, pairs)


def _vector(x: Any, n: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SceneError(f"{what}: expected {n} numbers, got {x!r}") from None
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise SceneError(f"{what}: expected {n} finite numbers, got {x!r}")
    return arr
