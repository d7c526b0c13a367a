"""The validator: would a Franka robot accept this 1 kHz joint command trajectory?

Given the commands ``q[0..N-1]`` (rad, N×7) sent at ticks ``0..N-1`` and the rest state
``q_start`` the robot holds before tick 0, the robot's own finite differences are
recomputed (backward differences, ``q[-1] = q[-2] = q[-3] = q_start``)::

    dq[k]   = (q[k]   - q[k-1])   / dt        (rad/s)
    ddq[k]  = (dq[k]  - dq[k-1])  / dt        (rad/s²)
    dddq[k] = (ddq[k] - ddq[k-1]) / dt        (rad/s³)

and every condition of the FCI specification is checked against the SPEC limits
(``robot.joint_limits``, ``robot.cartesian_limits``, ``robot.velocity_bounds(q)``), never
against qpik's safe margins. Each condition yields a ratio value/limit per tick (and joint);
the spec's inequalities are strict, so a ratio ≥ 1 is a violation.

Conditions (id, kind, libfranka error):

* ``joint_position``: q_min < q < q_max; ratio |q − centre| / half-range.
* ``joint_velocity``: lower(q) < dq[k] < upper(q) evaluated at the previous command
  ``q[k-1]`` (what libfranka does) and at the new one ``q[k]``; ratio dq/upper for dq > 0,
  dq/lower for dq < 0 (a zero bound with a nonzero velocity gives ratio ∞).
* ``joint_acceleration``, ``joint_jerk``: |ddq| / ddq_max, |dddq| / dddq_max.
* ``cartesian_translation_{velocity,acceleration,jerk}``: norms of the finite differences of
  the end-effector position p[k] = fk(q[k]) (m/s, m/s², m/s³) with p[-1] = fk(q_start).
* ``cartesian_rotation_{velocity,acceleration,jerk}``: ω[k] = log(R[k] R[k-1]ᵀ) / dt
  (rad/s, base frame), then backward differences of ω; norms.
* ``elbow_{velocity,acceleration,jerk}``: joint 3 (the elbow signal of libfranka's Cartesian
  interface) against the Cartesian table's elbow column.
* ``elbow_flip``: joint 4 stays strictly on the side of ``robot.q_elbow_flip`` where q_start
  is; ratio 1 − d/D with d the distance to q_elbow_flip on the start side and D the distance
  from q_elbow_flip to the joint-4 limit on that side (0 far from the flip, ≥ 1 on or
  across it).
* ``torque`` (recommended): |τ_jd| / τ_max with τ_jd = M(q) ddq + C(q, dq) dq (gravity
  excluded) at each tick.
* ``torque_rate`` (recommended): |τ[k] − τ[k-1]| / dt / dτ_max with τ[-1] = 0.
* ``start``: q_start strictly inside the position limits and |q[0] − q_start| ≤
  dddq_max · dt³ on every joint (ratio: the larger of the position ratio and that step
  ratio; the step may reach 1, the position may not).
* ``end``: at rest after the last command: |dq[N-1]| ≤ rest_tolerance.velocity and
  |ddq[N-1]| ≤ rest_tolerance.acceleration (ratio: the larger of the two quotients).

* ``self_collision`` (necessary, always when the robot's config has a ``[collision]`` model):
  the smallest distance d between the checked capsule pairs of the arm and its tool
  (:mod:`qpik.collision`) at each command stays > 0 — what the robot's own self-collision
  check would stop; ratio max(0, 1 − d / 0.1 m) (≥ 1 at contact), with the pair and the
  smallest distance reported.
* ``scene_collision`` (kind ``scene``, only with ``scene=``; counted in ``ok``, no robot error:
  the robot does not know the scene, the motion ends in a crash): the smallest distance
  between the robot's capsules and the obstacles (:mod:`qpik.scene`) stays > 0; same ratio.

The collision conditions judge contact of the unmargined capsules (safety_distance = 0);
the controllers keep the config's ``[margins]`` distances on top.

``Report.ok`` is true when every necessary, start, end and scene condition passes;
``Report.recommended_ok`` when the torque conditions pass too.

``limits="safe"`` judges the same conditions against the limits qpik's controllers claim to
keep instead (``robot.safe_joint_limits``, ``robot.safe_cartesian_limits``,
``robot.velocity_bounds(q, safe=True)``), each widened by the relative ``SAFE_TOLERANCE``
(1e-9: solver round-off, not a margin; position: the half-range around the centre); the
elbow flip and the rest tolerance are the same as under the spec.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.errors import QpikError
from qpik.geometry import so3_log

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.scene import Scene

NECESSARY = "necessary"
RECOMMENDED = "recommended"
START = "start"
END = "end"
SCENE = "scene"
CLEARANCE_SCALE = 0.1  # m: distance at which a collision condition's ratio is 0 (1 at contact)

#: condition id -> (kind, libfranka error name)
CONDITIONS: dict[str, tuple[str, str]] = {
    "joint_position": (NECESSARY, "joint_motion_generator_position_limits_violation"),
    "joint_velocity": (NECESSARY, "joint_motion_generator_velocity_limits_violation"),
    "joint_acceleration": (NECESSARY, "joint_motion_generator_velocity_discontinuity"),
    "joint_jerk": (NECESSARY, "joint_motion_generator_acceleration_discontinuity"),
    "cartesian_translation_velocity": (NECESSARY, "cartesian_motion_generator_velocity_limits_violation"),
    "cartesian_translation_acceleration": (NECESSARY, "cartesian_motion_generator_velocity_discontinuity"),
    "cartesian_translation_jerk": (NECESSARY, "cartesian_motion_generator_acceleration_discontinuity"),
    "cartesian_rotation_velocity": (NECESSARY, "cartesian_motion_generator_velocity_limits_violation"),
    "cartesian_rotation_acceleration": (NECESSARY, "cartesian_motion_generator_velocity_discontinuity"),
    "cartesian_rotation_jerk": (NECESSARY, "cartesian_motion_generator_acceleration_discontinuity"),
    "elbow_velocity": (NECESSARY, "cartesian_motion_generator_elbow_limit_violation"),
    "elbow_acceleration": (NECESSARY, "cartesian_motion_generator_elbow_limit_violation"),
    "elbow_jerk": (NECESSARY, "cartesian_motion_generator_elbow_limit_violation"),
    "elbow_flip": (NECESSARY, "cartesian_motion_generator_elbow_sign_inconsistent"),
    "torque": (RECOMMENDED, "(recommended, no abort) tau_J_d beyond tau_max: the robot modifies the motion"),
    "torque_rate": (RECOMMENDED, "controller_torque_discontinuity"),
    "self_collision": (NECESSARY, "self_collision_avoidance_violation"),
    "scene_collision": (SCENE, "(no robot error: the robot does not know the scene) contact with an obstacle"),
    "start": (START, "joint_position_motion_generator_start_pose_invalid"),
    "end": (END, "Motion finished commanded, but the robot is still moving!"),
}

SAFE_TOLERANCE = 1e-9  # relative widening of every safe limit under limits="safe" (round-off)
ELBOW_JOINT = 2  # joint 3 (0-based index) is libfranka's elbow signal
FLIP_JOINT = 3  # joint 4 decides the elbow flip sign


class TrajectoryInputError(QpikError, ValueError):
    """The arguments of :func:`check_trajectory` are malformed (shape, NaN, dt)."""


@dataclass(frozen=True)
class ConditionResult:
    """Outcome of one condition over the whole trajectory.

    ``worst_ratio`` is max(value/limit) over ticks and joints (≥ 1 means violated, ∞ for a
    nonzero velocity against a zero bound). Ticks are 0-based command indices; joints are
    1-based (None for Cartesian conditions)."""

    name: str
    kind: str
    passed: bool
    violations: int
    first_tick: int | None
    joint: int | None
    worst_ratio: float
    worst_tick: int
    worst_joint: int | None
    error: str
    pair: tuple[str, str] | None = None  # collision conditions: the pair at the first violation, else at the closest
    distance: float | None = None  # collision conditions: the smallest distance over the trajectory (m)

    @property
    def detail(self) -> str:
        """Collision conditions: the smallest distance and its pair; empty otherwise."""
        if self.distance is None:
            return ""
        where = f" ({self.pair[0]}-{self.pair[1]})" if self.pair and self.pair[0] else ""
        return f"smallest distance {self.distance * 1e3:.1f} mm{where}"

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["worst_ratio"] = _json_float(self.worst_ratio)
        if self.distance is not None:
            out["distance"] = _json_float(self.distance)
        return out


class Report:
    """All condition results of one trajectory plus the recomputed signals.

    Attributes: ``conditions`` (list of :class:`ConditionResult`), ``n_ticks``, ``robot``,
    ``dt``, ``frame``, ``limits`` ("spec" or "safe"), ``q_start``, ``q`` (N×7), ``dq``, ``ddq``, ``dddq`` (N×7, rad/s,
    rad/s², rad/s³), ``tau`` (N×7, Nm, gravity excluded), ``tau_rate`` (N×7, Nm/s),
    ``translation_velocity|acceleration|jerk`` and ``rotation_velocity|acceleration|jerk``
    (N-vectors of norms), ``velocity_lower``/``velocity_upper`` (N×7, the tighter of the
    bounds at the previous and the new command)."""

    def __init__(self, robot: "Robot", conditions: list[ConditionResult], signals: dict[str, Any],
                 masks: dict[str, np.ndarray], ratios: dict[str, np.ndarray] | None = None):
        self.robot = robot
        self.conditions = conditions
        self._masks = masks
        self._ratios = ratios or {}
        self._by_name = {c.name: c for c in conditions}
        for key, value in signals.items():
            setattr(self, key, value)
        self.n_ticks: int = len(signals["q"])

    @property
    def ok(self) -> bool:
        """Every necessary, start and end condition passes: the robot would run the motion."""
        return all(c.passed for c in self.conditions if c.kind != RECOMMENDED)

    @property
    def recommended_ok(self) -> bool:
        """The recommended (torque) conditions pass."""
        return all(c.passed for c in self.conditions if c.kind == RECOMMENDED)

    def failed(self) -> list[ConditionResult]:
        return [c for c in self.conditions if not c.passed]

    def __getitem__(self, name: str) -> ConditionResult:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"unknown condition {name!r}; known: {', '.join(self._by_name)}") from None

    def __iter__(self):
        return iter(self.conditions)

    def mask(self, name: str) -> np.ndarray:
        """Per-tick violation mask of condition ``name``: (N, 7) for joint conditions, (N, 1)
        for Cartesian, elbow and end/start ones (start: row 0 only; end: the last row only)."""
        self[name]  # KeyError with the known names
        return self._masks[name]

    def ratio(self, name: str) -> np.ndarray:
        """Per-tick ratio value/limit of condition ``name``, shaped as :meth:`mask` (start: row 0
        only, end: the last row only, 0 elsewhere); ≥ 1 violates (see the module docstring)."""
        self[name]  # KeyError with the known names
        return self._ratios[name]

    def table(self) -> str:
        """Aligned text table: one row per condition, then a verdict line."""
        head = ("condition", "kind", "result", "viol.", "first", "joint", "worst", "at tick", "joint", "error")
        rows = [head]
        for c in self.conditions:
            rows.append((c.name, c.kind, "ok" if c.passed else "FAIL", str(c.violations), _opt(c.first_tick),
                         _opt(c.joint), f"{c.worst_ratio:.4f}", str(c.worst_tick), _opt(c.worst_joint),
                         "; ".join(x for x in ("" if c.passed else c.error, c.detail) if x)))
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        verdict = "ACCEPTED" if self.ok else "REJECTED"
        lines.append(f"{self.robot.name} ({self.frame}), {self.n_ticks} ticks at dt = {self.dt:g} s: {verdict}"
                     f" (necessary/start/end {'ok' if self.ok else 'violated'}; recommended "
                     f"{'ok' if self.recommended_ok else 'violated'}); ratio = value/limit, >= 1 violates")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (infinite ratios as the string "inf")."""
        return {"robot": self.robot.name, "frame": self.frame, "n_ticks": self.n_ticks, "dt": self.dt,
                "ok": self.ok, "recommended_ok": self.recommended_ok,
                "conditions": [c.to_dict() for c in self.conditions]}

    def __repr__(self) -> str:
        bad = ", ".join(c.name for c in self.failed()) or "none"
        return f"Report({self.robot.name!r}, n_ticks={self.n_ticks}, ok={self.ok}, failed: {bad})"


def _opt(x: int | None) -> str:
    return "-" if x is None else str(x)


def _json_float(x: float) -> float | str:
    return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")


# ---------------------------------------------------------------------- input
def _as_float_array(x: Any, what: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryInputError(f"{what} is not numeric: {exc}") from None
    return arr


def _validate(q: Any, q_start: Any, dt: Any) -> tuple[np.ndarray, np.ndarray, float]:
    if isinstance(q, np.ndarray) and np.iscomplexobj(q):
        raise TrajectoryInputError("q is complex; expected real joint positions (rad)")
    q = _as_float_array(q, "q")
    if q.ndim != 2 or q.shape[1] != 7:
        raise TrajectoryInputError(f"q has shape {q.shape}, expected (N, 7) joint commands (rad)")
    if q.shape[0] == 0:
        raise TrajectoryInputError("q is empty: at least one command is needed")
    bad = np.argwhere(~np.isfinite(q))
    if len(bad):
        tick, joint = bad[0]
        raise TrajectoryInputError(f"q is not finite at tick {tick}, joint {joint + 1} (value {q[tick, joint]}); "
                                   f"{len(bad)} non-finite entries in total")
    q_start = _as_float_array(q_start, "q_start")
    if q_start.shape != (7,):
        raise TrajectoryInputError(f"q_start has shape {q_start.shape}, expected (7,)")
    bad_start = np.flatnonzero(~np.isfinite(q_start))
    if len(bad_start):
        raise TrajectoryInputError(f"q_start is not finite at joint {bad_start[0] + 1} (value {q_start[bad_start[0]]})")
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise TrajectoryInputError(f"dt must be a number of seconds, got {dt!r}") from None
    if not (math.isfinite(dt) and dt > 0):
        raise TrajectoryInputError(f"dt must be finite and > 0 s, got {dt}")
    return q, q_start, dt


# ---------------------------------------------------------------------- signals
def _backward_differences(x: np.ndarray, x_start: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First, second and third backward differences of x (N×m), with three rest samples x_start
    before tick 0. Each output is N×m, row k belonging to tick k."""
    padded = np.concatenate([np.broadcast_to(x_start, (3,) + x.shape[1:]), x])
    d1 = np.diff(padded, axis=0) / dt  # rows: ticks -2 .. N-1
    d2 = np.diff(d1, axis=0) / dt  # ticks -1 .. N-1
    d3 = np.diff(d2, axis=0) / dt  # ticks 0 .. N-1
    return d1[2:], d2[1:], d3


def _rotation_velocity(R: np.ndarray, R_start: np.ndarray, dt: float) -> np.ndarray:
    """ω[k] = log(R[k] R[k-1]ᵀ) / dt (rad/s, base frame) with R[-1] = R_start; (N, 3)."""
    prev = np.concatenate([R_start[None], R[:-1]])
    rel = R @ np.swapaxes(prev, 1, 2)
    axis_sin = 0.5 * np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]], 1)
    sin = np.linalg.norm(axis_sin, axis=1)
    cos = 0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0)
    angle = np.arctan2(sin, cos)
    # angle/sin(angle) with its series near 0 (relative error < 1e-16 for angle < 1e-4)
    scale = np.where(angle < 1e-4, 1.0 + angle**2 / 6.0, angle / np.where(sin > 0, sin, 1.0))
    omega = axis_sin * scale[:, None]
    near_pi = np.flatnonzero(np.pi - angle < 1e-3)
    for k in near_pi:  # the skew part vanishes near π: use the robust scalar log
        omega[k] = so3_log(rel[k])
    return omega / dt


def _velocity_ratio(dq: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """dq/upper where dq > 0, dq/lower where dq < 0, 0 where dq == 0; ∞ against a zero bound."""
    bound = np.where(dq > 0, upper, lower)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dq == 0, 0.0, dq / bound)
    ratio = np.where((dq != 0) & (bound == 0), np.inf, ratio)
    # a bound of the wrong sign (only possible for hand-made configs) is a violation too
    return np.where(ratio < 0, np.inf, ratio)


def _result(name: str, ratio: np.ndarray, violated: np.ndarray | None = None, joint_offset: int | None = 1,
            tick_offset: int = 0) -> tuple[ConditionResult, np.ndarray, np.ndarray]:
    """Summarise per-tick ratios (N,) or (N, J) into a ConditionResult; also returns the
    violation mask and the ratios, both (N, J). ``joint_offset`` maps column j to joint
    j + joint_offset (None: Cartesian, no joint)."""
    kind, error = CONDITIONS[name]
    ratio = ratio.reshape(len(ratio), -1)
    if violated is None:
        violated = ratio >= 1.0
    violated = violated.reshape(ratio.shape)
    bad_ticks = np.flatnonzero(violated.any(axis=1))
    worst = int(np.argmax(ratio))
    worst_tick, worst_col = divmod(worst, ratio.shape[1])

    def joint_of(col: int) -> int | None:
        return None if joint_offset is None else int(col) + joint_offset

    if len(bad_ticks):
        first = int(bad_ticks[0])
        first_tick, joint = first + tick_offset, joint_of(int(np.argmax(violated[first])))
    else:
        first_tick, joint = None, None
    result = ConditionResult(name=name, kind=kind, passed=not len(bad_ticks), violations=int(len(bad_ticks)),
                             first_tick=first_tick, joint=joint, worst_ratio=float(ratio[worst_tick, worst_col]),
                             worst_tick=int(worst_tick) + tick_offset, worst_joint=joint_of(worst_col), error=error)
    return result, violated, ratio


def _distance_result(name: str, d: np.ndarray, pairs: list[tuple[str, str]]
                     ) -> tuple[ConditionResult, np.ndarray, np.ndarray]:
    """A collision condition from the smallest distance per tick (m) and its pair: violated
    where d ≤ 0; ratio max(0, 1 − d / CLEARANCE_SCALE)."""
    ratio = np.maximum(0.0, 1.0 - d / CLEARANCE_SCALE)
    result, violated, ratio = _result(name, ratio, d <= 0.0, joint_offset=None)
    tick = result.first_tick if result.first_tick is not None else int(np.argmin(d))
    return replace(result, pair=tuple(pairs[tick]), distance=float(np.min(d))), violated, ratio


# ---------------------------------------------------------------------- main entry
def _safe_limits(robot: "Robot") -> tuple[Any, Any, Any]:
    """The safe joint and Cartesian limits and velocity bounds, widened by SAFE_TOLERANCE."""
    s, c, w = robot.safe_joint_limits, robot.safe_cartesian_limits, 1.0 + SAFE_TOLERANCE
    centre, half = 0.5 * (s.position_max + s.position_min), 0.5 * (s.position_max - s.position_min) * w
    jl = replace(s, position_min=centre - half, position_max=centre + half,
                 **{k: getattr(s, k) * w for k in ("velocity_max", "acceleration_max", "jerk_max", "torque_max",
                                                   "torque_rate_max")})
    cl = replace(c, **{k: getattr(c, k) * w for k in c.__dataclass_fields__})

    def bounds(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, up = robot.velocity_bounds(q, safe=True)
        return lo * w, up * w

    return jl, cl, bounds


def check_trajectory(robot: "Robot", q: Any, q_start: Any, dt: float = 1e-3, frame: str | None = None,
                     limits: str = "spec", scene: "Scene | None" = None) -> Report:
    """Validate the joint commands ``q`` (N×7, rad) sent every ``dt`` seconds, starting from rest
    at ``q_start`` (7,), against ``robot``'s SPEC limits (``limits="safe"``: the safe limits
    the controllers claim to keep, see the module docstring). Cartesian conditions use ``frame``
    (default ``robot.ee_frame``). Self-collision is always checked when the robot has a
    collision model (the capsules of its tool included); ``scene`` (a :class:`qpik.Scene`) adds
    the scene condition. Raises :class:`TrajectoryInputError` (a ``ValueError``) on
    malformed input. See the module docstring for the conditions and ratios."""
    q, q_start, dt = _validate(q, q_start, dt)
    frame = frame or robot.ee_frame
    kin = robot.kinematics
    kin.frame_id(frame)  # unknown frame -> ValueError before any work
    if limits == "spec":
        jl, cl, velocity_bounds = robot.joint_limits, robot.cartesian_limits, robot.velocity_bounds
    elif limits == "safe":
        jl, cl, velocity_bounds = _safe_limits(robot)
    else:
        raise TrajectoryInputError(f"limits must be 'spec' or 'safe', got {limits!r}")
    n = len(q)

    dq, ddq, dddq = _backward_differences(q, q_start, dt)
    q_prev = np.concatenate([q_start[None], q[:-1]])

    # joint position
    centre = 0.5 * (jl.position_max + jl.position_min)
    half = 0.5 * (jl.position_max - jl.position_min)
    position_ratio = np.abs(q - centre) / half
    position_violated = (q >= jl.position_max) | (q <= jl.position_min)  # exact, no rounding in the ratio

    # joint velocity, bounds at the previous and at the new command
    lo_prev, up_prev = velocity_bounds(q_prev)
    lo_new, up_new = velocity_bounds(q)
    velocity_ratio = np.maximum(_velocity_ratio(dq, lo_prev, up_prev), _velocity_ratio(dq, lo_new, up_new))

    # Cartesian signals of the checked frame
    pos, rot = kin.fk_many(q, frame)
    T_start = kin.fk(q_start, frame)
    v, a, j = _backward_differences(pos, T_start[:3, 3], dt)
    omega = _rotation_velocity(rot, T_start[:3, :3], dt)
    omega_d1 = np.diff(np.concatenate([np.zeros((2, 3)), omega]), axis=0) / dt  # ω[-2] = ω[-1] = 0
    alpha, omega_d2 = omega_d1[1:], np.diff(omega_d1, axis=0) / dt
    norm = lambda x: np.linalg.norm(x, axis=1)  # noqa: E731
    v_n, a_n, j_n = norm(v), norm(a), norm(j)
    w_n, al_n, wj_n = norm(omega), norm(alpha), norm(omega_d2)

    # elbow flip: joint 4 stays strictly on q_start's side of q_elbow_flip
    flip = robot.q_elbow_flip
    side = np.sign(q_start[FLIP_JOINT] - flip)
    span = (flip - jl.position_min[FLIP_JOINT]) if side <= 0 else (jl.position_max[FLIP_JOINT] - flip)
    distance = side * (q[:, FLIP_JOINT] - flip)  # > 0 on the start side
    flip_ratio = np.maximum(0.0, 1.0 - distance / span)
    flip_violated = distance <= 0

    # torques (gravity excluded) and their rate, τ[-1] = 0
    tau = kin.inverse_dynamics_many(q, dq, ddq).reshape(n, 7)
    tau_rate = np.diff(np.concatenate([np.zeros((1, 7)), tau]), axis=0) / dt

    # start: q_start strictly inside the limits, first command within one jerk-limited step
    start_position = np.abs(q_start - centre) / half
    start_outside = (q_start >= jl.position_max) | (q_start <= jl.position_min)
    start_step = np.abs(q[0] - q_start) / (jl.jerk_max * dt**3)
    start_ratio = np.maximum(start_position, start_step)[None]
    start_violated = (start_outside | (start_position >= 1.0) | (start_step > 1.0))[None]

    # end: at rest after the last command
    rest = robot.rest_tolerance
    end_ratio = np.maximum(np.abs(dq[-1]) / rest.velocity, np.abs(ddq[-1]) / rest.acceleration)[None]

    results = [
        _result("joint_position", position_ratio, position_violated | (position_ratio >= 1.0)),
        _result("joint_velocity", velocity_ratio),
        _result("joint_acceleration", np.abs(ddq) / jl.acceleration_max),
        _result("joint_jerk", np.abs(dddq) / jl.jerk_max),
        _result("cartesian_translation_velocity", v_n / cl.translation_velocity_max, joint_offset=None),
        _result("cartesian_translation_acceleration", a_n / cl.translation_acceleration_max, joint_offset=None),
        _result("cartesian_translation_jerk", j_n / cl.translation_jerk_max, joint_offset=None),
        _result("cartesian_rotation_velocity", w_n / cl.rotation_velocity_max, joint_offset=None),
        _result("cartesian_rotation_acceleration", al_n / cl.rotation_acceleration_max, joint_offset=None),
        _result("cartesian_rotation_jerk", wj_n / cl.rotation_jerk_max, joint_offset=None),
        _result("elbow_velocity", np.abs(dq[:, ELBOW_JOINT]) / cl.elbow_velocity_max, joint_offset=ELBOW_JOINT + 1),
        _result("elbow_acceleration", np.abs(ddq[:, ELBOW_JOINT]) / cl.elbow_acceleration_max,
                joint_offset=ELBOW_JOINT + 1),
        _result("elbow_jerk", np.abs(dddq[:, ELBOW_JOINT]) / cl.elbow_jerk_max, joint_offset=ELBOW_JOINT + 1),
        _result("elbow_flip", flip_ratio, flip_violated, joint_offset=FLIP_JOINT + 1),
        _result("torque", np.abs(tau) / jl.torque_max),
        _result("torque_rate", np.abs(tau_rate) / jl.torque_rate_max),
        _result("start", start_ratio, start_violated),
        _result("end", end_ratio, end_ratio > 1.0, tick_offset=n - 1),
    ]
    distance_signals = {}
    if robot.has_collision_model and robot.urdf is None:
        d, pairs = robot.self_collision_distance(q)
        results.insert(-2, _distance_result("self_collision", d, pairs))
        distance_signals["self_collision_distance"] = d
    if scene is not None:
        d, pairs = scene.smallest_distance(robot, q)
        results.insert(-2, _distance_result("scene_collision", d, pairs))
        distance_signals["scene_distance"] = d
    masks, ratios = {}, {}
    for result, violated, ratio in results:
        if result.name in ("start", "end"):  # one row, placed at the first / last tick
            row = 0 if result.name == "start" else -1
            full, full_ratio = np.zeros((n, violated.shape[1]), dtype=bool), np.zeros((n, ratio.shape[1]))
            full[row], full_ratio[row] = violated[0], ratio[0]
            violated, ratio = full, full_ratio
        masks[result.name] = violated
        ratios[result.name] = ratio
    signals = dict(
        dt=dt, frame=frame, limits=limits, q_start=q_start, q=q, dq=dq, ddq=ddq, dddq=dddq, tau=tau, tau_rate=tau_rate,
        velocity_lower=np.maximum(lo_prev, lo_new), velocity_upper=np.minimum(up_prev, up_new),
        translation_velocity=v_n, translation_acceleration=a_n, translation_jerk=j_n,
        rotation_velocity=w_n, rotation_acceleration=al_n, rotation_jerk=wj_n, **distance_signals,
    )
    return Report(robot, [r for r, _, _ in results], signals, masks, ratios)
