"""StreamingIK: every tick, the next joint command for the current Cartesian target.

Per tick (dt = 1 ms), with the last command's state (q, v, a) as the robot differences it:

1. the raw target is validated; a bad one is rejected (status ``invalid_target``) and the
   last good target is held instead;
2. the Cartesian reference (:mod:`qpik.reference`) moves one jerk-limited tick towards the
   target; if the arm has fallen behind it (a limit, a singularity, an unreachable pose),
   it is re-seeded from the arm's own pose and motion, so it never runs away;
3. the QP (:mod:`qpik.qp`) picks Δ = q' − (q + v dt + a dt²) to land on the reference, with
   a posture term that damps null-space motion (stronger near singularities), subject to the
   joint intervals (:mod:`qpik.limits.joint`) — which include the stopping envelope
   (:mod:`qpik.limits.braking`): from every state the controller produces, a stop within the
   acceleration and jerk limits exists before any position or velocity bound — the Cartesian
   rows (:mod:`qpik.limits.cartesian`) and soft torque rows (:mod:`qpik.limits.torque`);
4. the solution is clipped to the exact joint intervals, so the solver's tolerance never
   decides whether a limit holds.

If the QP fails, the joints brake instead (status ``fallback``); ``step`` never raises.
After ``stop()`` the joints brake to rest and then repeat the same command (``at_rest``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from qpik.geometry import pose_distance, pose_error, pose_problem
from qpik.limits.cartesian import CartesianHistory, CartesianRows
from qpik.limits.joint import ELBOW_JOINT, JointMotionBounds, JointState
from qpik.limits.torque import TorqueRows
from qpik.qp import TickProblem, fill_tick_problem, make_solver, smallest_singular_value
from qpik.reference import CartesianReference, ReferenceLimits
from qpik.robot import Robot

N = 7
TORQUE_SLACK_REPORTED = 1e-3  # torque-row slack (in units of the per-tick rate limit) worth reporting
RESEED_MEMORY_TICKS = 100  # an arm that fell behind the reference this recently is held back by a limit
ELBOW_REQUEST_WEIGHT = 100.0  # joint 3's posture weight relative to the others under an elbow request


class Status(str, Enum):
    TRACKING = "tracking"  # on the target within tolerance
    LIMITED = "limited"  # moving towards the target, a limit or the reference's shaping is active
    UNREACHABLE = "unreachable"  # as close as the limits allow; the target cannot be reached
    INVALID_TARGET = "invalid_target"  # the target was rejected; holding the last good one
    STOPPING = "stopping"  # braking to rest after stop()
    AT_REST = "at_rest"  # stopped: the command repeats exactly
    FALLBACK = "fallback"  # the QP failed; braking


@dataclass
class Command:
    """The next joint command and what happened computing it.

    q (rad), dq (rad/s), ddq (rad/s²): the command and its backward differences as the robot
    computes them. position_error (m) / orientation_error (rad): fk(q) against the target
    handed in at this tick (NaN for an invalid target). solve_time (s): the QP alone;
    step_time (s): the whole ``step`` call."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    status: Status
    reason: str
    position_error: float
    orientation_error: float
    solve_time: float
    step_time: float
    tick: int
    qp_iterations: int = 0
    restricted_joints: tuple[int, ...] = field(default=())


@dataclass
class Weights:
    """QP weights: orientation error (m/rad, relative to position), posture (relative to the
    task, per rad²), the extra posture/damping weight at a singularity, slack of the torque
    rows, and the posture loop's bandwidth (rad/s)."""

    orientation: float = 0.3
    posture: float = 1e-4
    singular_damping: float = 1e-1
    singular_threshold: float = 0.05  # smallest singular value of J (m) where damping starts
    torque_slack: float = 1e5
    posture_bandwidth: float = 8.0


@dataclass
class Tolerances:
    """When the command counts as on target (m, rad) and when the arm has fallen behind the
    reference far enough to re-seed it (m, rad)."""

    position: float = 1e-4
    orientation: float = 1e-3
    reseed_position: float = 2e-4
    reseed_orientation: float = 2e-3
    unreachable_ticks: int = 200  # no progress towards a still target for this long: unreachable
    progress: float = 1e-4  # m (orientation counted at 0.1 m/rad) that counts as progress


class StreamingIK:
    """Per-tick Cartesian-to-joint controller whose commands meet every necessary FCI condition.

    Parameters: ``robot`` (qpik.Robot), ``q_start`` (7, rad; the arm at rest there), ``dt``
    (s), ``frame`` (end-effector frame, default robot.ee_frame), ``solver`` ("daqp" (default),
    "osqp", or any qpsolvers backend name; the other of daqp/osqp is the backup), ``posture`` (7, rad; null-space target, default q_start),
    ``reference_limits`` (the target shaping, default half of the Cartesian limits),
    ``enforce_torque`` (soft recommended torque rows), ``elbow_flip_margin`` (rad).
    """

    def __init__(self, robot: Robot, q_start, dt: float = 1e-3, frame: str | None = None, solver: str = "daqp",
                 posture=None, reference_limits: ReferenceLimits | None = None, enforce_torque: bool = True,
                 elbow_flip_margin: float = 0.05, weights: Weights | None = None, tolerances: Tolerances | None = None):
        q_start = np.asarray(q_start, dtype=float)
        if q_start.shape != (N,) or not np.all(np.isfinite(q_start)):
            raise ValueError(f"q_start must be 7 finite joint angles (rad), got {q_start!r}")
        lim = robot.joint_limits
        outside = np.flatnonzero((q_start <= lim.position_min) | (q_start >= lim.position_max))
        if outside.size:
            raise ValueError(f"q_start is outside the joint position limits at joint(s) {(outside + 1).tolist()}")
        if dt <= 0:
            raise ValueError("dt must be positive")
        self.robot, self.dt = robot, dt
        self.frame = frame or robot.ee_frame
        self.kin = robot.kinematics
        self.weights = weights or Weights()
        self.tol = tolerances or Tolerances()
        self.enforce_torque = enforce_torque
        self.bounds = JointMotionBounds(robot, q_start, dt, elbow_flip_margin=elbow_flip_margin)
        self.cartesian = CartesianRows(robot, dt)
        self.torque = TorqueRows(robot, dt)
        self.scale = self.bounds.jerk * dt**3  # rad per unit of x
        self._scale_ref = float(np.mean(self.scale))
        self.solver = make_solver(solver, 2 * N, N + 6 + N, N)
        self.backup_solver = make_solver("osqp" if solver == "daqp" else "daqp", 2 * N, N + 6 + N, N)
        self.posture = q_start.copy() if posture is None else np.asarray(posture, dtype=float).copy()
        self.state = JointState(q_start.copy(), np.zeros(N), np.zeros(N))
        pose = self.kin.fk(q_start, self.frame)
        self.history = CartesianHistory(pose)
        self.torque_prev = np.zeros(N)
        self.reference = CartesianReference(pose, reference_limits or ReferenceLimits.for_robot(robot), dt)
        self._target = pose.copy()
        self._stopping = False
        self._tick = 0
        self._best_error = np.inf  # closest approach to the current target (m, 0.1 m/rad)
        self._stalled_ticks = 0  # ticks since the last progress towards it
        self._ticks_since_reseed = 10**9  # ticks since the arm last fell behind the reference
        self._flip_sign = self.bounds.flip_side
        self._posture_weights = np.ones(N)  # per joint; an elbow request raises joint 3's
        self._allocate_problem()
        _warm_up_kernels(self)

    # ------------------------------------------------------------------ public API
    @property
    def at_rest(self) -> bool:
        return bool(np.all(self.state.v == 0.0) and np.all(self.state.a == 0.0))

    @property
    def q(self) -> np.ndarray:
        return self.state.q.copy()

    def stop(self) -> None:
        """Brake to rest within every limit on the following ``step`` calls."""
        self._stopping = True

    def resume(self) -> None:
        """Track targets again after ``stop()``; the reference restarts from the arm's pose."""
        self._stopping = False
        self._reseed_reference()

    def step(self, target=None, elbow=None, *, q_d=None, dq_d=None, ddq_d=None, period: float | None = None) -> Command:
        """The next command for ``target`` (4×4 pose in the base frame). Never raises.

        ``elbow``: optional libfranka-style ``(q3, flip)``: q3 becomes joint 3's posture
        target; flip must be the side the motion started on (±1). ``q_d, dq_d, ddq_d``: the
        robot-reported previous desired state and ``period`` (s) since the last call: after a
        lost packet the robot has extrapolated at constant acceleration; the controller
        continues from what the robot reports."""
        t_start = time.perf_counter()
        reasons: list[str] = []
        if q_d is not None:
            self._sync_to_robot(q_d, dq_d, ddq_d, period, reasons)
        target_ok = True
        if not self._stopping:
            problem = pose_problem(target)
            if problem is None:
                target = np.asarray(target, dtype=float)
                if np.max(np.abs(target - self._target)) > 1e-3:  # a new target: progress restarts
                    self._best_error, self._stalled_ticks = np.inf, 0
                self._target = target
            else:
                target_ok = False
                reasons.append(f"invalid target rejected ({problem}); holding the last valid target")
            self._apply_elbow(elbow, reasons)
        if self._stopping:
            delta, status, solve_time, iterations, restricted = self._brake_tick(reasons)
        else:
            delta, status, solve_time, iterations, restricted = self._track_tick(reasons)
        if not target_ok:
            status = Status.INVALID_TARGET
        self._commit(delta)
        if target_ok and not self._stopping:
            h = self.history
            pos_err, rot_err = pose_distance(self._target[:3, 3], self._target[:3, :3], h.position, h.rotation)
        else:
            pos_err = rot_err = float("nan")
        self._track_progress(pos_err + 0.1 * rot_err)
        if status == Status.LIMITED and pos_err <= self.tol.position and rot_err <= self.tol.orientation:
            status = Status.TRACKING
        self._tick += 1
        s = self.state
        return Command(s.q.copy(), s.v.copy(), s.a.copy(), status, "; ".join(reasons), pos_err, rot_err,
                       solve_time, time.perf_counter() - t_start, self._tick, iterations,
                       tuple(int(j) + 1 for j in np.flatnonzero(restricted)))

    # ------------------------------------------------------------------ one tick
    def _constraints(self, reasons: list[str]):
        """Everything the next command must satisfy, at the zero-jerk prediction q₀."""
        dt, s = self.dt, self.state
        q0 = s.q + s.v * dt + s.a * dt * dt
        pose0 = self.kin.fk(q0, self.frame)
        J = self.kin.jacobian(q0, self.frame)
        lower, upper, restricted, consistent = self.bounds.box(s)
        if not consistent:
            reasons.append("joint limits contradict at this state (robot-reported state?); relaxed position first")
        if restricted.any():
            reasons.append(f"stopping envelope active on joint(s) {(np.flatnonzero(restricted) + 1).tolist()}")
        c_lo, c_hi = self.cartesian.bounds(self.history, pose0)
        bad_rows = c_lo > c_hi
        if bad_rows.any():
            reasons.append("Cartesian rows contradict each other; keeping their midpoint")
            mid = 0.5 * (c_lo + c_hi)
            c_lo, c_hi = np.where(bad_rows, mid, c_lo), np.where(bad_rows, mid, c_hi)
        return q0, pose0, J, lower, upper, c_lo, c_hi, restricted

    def _solve(self, prob: TickProblem, lower, upper, reasons: list[str]):
        """Solve; clip to the exact joint intervals (solver tolerance never decides safety)."""
        t0 = time.perf_counter()
        sol = self.solver.solve(prob)
        if sol.z is None:
            reasons.append(f"{self.solver.name} failed ({sol.status}); retried with {self.backup_solver.name}")
            sol = self.backup_solver.solve(prob)
        solve_time = time.perf_counter() - t0
        if sol.z is None:
            reasons.append(f"QP failed ({sol.status}); braking joint by joint")
            return np.clip(self.bounds.brake_delta(self.state), lower, upper), False, solve_time, sol.iterations
        relaxed = np.flatnonzero(np.abs(sol.z[N:]) > TORQUE_SLACK_REPORTED) if self.enforce_torque else []
        if len(relaxed):
            reasons.append(f"recommended torque / torque-rate limit relaxed on joint(s) {(relaxed + 1).tolist()}")
        return np.clip(sol.z[:N] * self.scale, lower, upper), True, solve_time, sol.iterations

    def _track_tick(self, reasons: list[str]):
        w = self.weights
        if self._arm_behind():
            self._reseed_reference()
            self._ticks_since_reseed = 0
        else:
            self._ticks_since_reseed += 1
        q0, pose0, J, lower, upper, c_lo, c_hi, restricted = self._constraints(reasons)
        ref = self.reference.update(self._target)
        e = pose_error(ref, pose0)
        sigma_min = smallest_singular_value(J[:3])
        damping = w.posture
        if sigma_min < w.singular_threshold:
            damping += w.singular_damping * (1.0 - sigma_min / w.singular_threshold) ** 2
        prob = self._assemble(J, e, 1.0, self._posture_delta(), damping, lower, upper, c_lo, c_hi, q0)
        delta, solved, solve_time, iterations = self._solve(prob, lower, upper, reasons)
        if not solved:
            status = Status.FALLBACK
        elif self._stalled_ticks > self.tol.unreachable_ticks and self._ticks_since_reseed < RESEED_MEMORY_TICKS:
            status = Status.UNREACHABLE
            reasons.append("target out of reach within the limits; holding as close as possible")
        else:
            status = Status.LIMITED
            if not self.reference.locked:
                reasons.append("target moves faster than the reference limits; approaching smoothly")
        return delta, status, solve_time, iterations, restricted

    def _brake_tick(self, reasons: list[str]):
        """After stop(): follow the joints' brake as closely as every constraint allows; once
        velocity and acceleration are (numerically) zero, repeat the command exactly."""
        s = self.state
        if np.all(np.abs(s.v) < 1e-9) and np.all(np.abs(s.a) < 1e-6):
            self.state = JointState(s.q, np.zeros(N), np.zeros(N))
            return np.zeros(N), Status.AT_REST, 0.0, 0, np.zeros(N, bool)
        q0, pose0, J, lower, upper, c_lo, c_hi, restricted = self._constraints(reasons)
        brake = self.bounds.brake_delta(s)
        prob = self._assemble(J, np.zeros(6), 0.0, brake, 1.0, lower, upper, c_lo, c_hi, q0)
        delta, solved, solve_time, iterations = self._solve(prob, lower, upper, reasons)
        return delta, (Status.STOPPING if solved else Status.FALLBACK), solve_time, iterations, restricted

    def _assemble(self, J, e, task_weight, delta_des, damping, lower, upper, c_lo, c_hi, q0) -> TickProblem:
        """Fill the preallocated QP arrays (see qpik.qp for the scaled formulation)."""
        if self.enforce_torque:
            torque_rows, t_lo, t_hi = self.torque.rows(q0, self.state.v, self.state.a, self.torque_prev)
        else:
            torque_rows, t_lo, t_hi = self._no_torque_rows
        fill_tick_problem(self._P, self._q, self._A, self._lo, self._hi, np.ascontiguousarray(J), e,
                          self._task_weights * np.sqrt(task_weight), self.scale, self._scale_ref,
                          damping * self._posture_weights, delta_des, lower, upper, c_lo, c_hi,
                          torque_rows, t_lo, t_hi, self._rate_scale, self.enforce_torque)
        return TickProblem(self._P, self._q, self._A, self._lo, self._hi)

    def _allocate_problem(self) -> None:
        """The QP arrays, reused every tick; the constant blocks are filled once."""
        m = N + 6 + N
        self._task_weights = np.repeat([1.0, self.weights.orientation], 3)
        self._diag = np.arange(N)
        self._rate_scale = self.torque.torque_rate_max * self.dt  # Nm per tick: torque row scale
        self._P = np.zeros((2 * N, 2 * N))
        self._P[N:, N:] = np.eye(N) * self.weights.torque_slack / 1e2
        self._q = np.zeros(2 * N)
        self._A = np.zeros((m, 2 * N))
        self._A[:N, :N] = np.eye(N)
        self._A[N + 6:, N:] = -np.eye(N) if self.enforce_torque else np.eye(N)
        self._lo = np.full(m, -np.inf)
        self._hi = np.full(m, np.inf)
        self._no_torque_rows = (np.zeros((N, N)), np.zeros(N), np.zeros(N))

    def _posture_delta(self) -> np.ndarray:
        """Δ (rad) of a critically damped third-order pull towards the posture:
        jerk = −3ω a − 3ω² v − ω³ (q − q_posture), clipped to the jerk box."""
        s, wb = self.state, self.weights.posture_bandwidth
        jerk = -3 * wb * s.a - 3 * wb**2 * s.v - wb**3 * (s.q - self.posture)
        return np.clip(jerk, -self.bounds.jerk, self.bounds.jerk) * self.dt**3

    def _commit(self, delta: np.ndarray) -> None:
        """Apply Δ and record the command's pose and torque for the next tick's rows."""
        new = self.state.advanced(delta, self.dt)
        self.state = new
        self.history.push(self.kin.fk(new.q, self.frame), self.dt)
        self.torque_prev = self.kin.inverse_dynamics(new.q, new.v, new.a)

    # ------------------------------------------------------------------ helpers
    def _track_progress(self, error: float) -> None:
        if not np.isfinite(error):
            return
        if error < self._best_error - self.tol.progress or error <= self.tol.position:
            self._best_error, self._stalled_ticks = min(error, self._best_error), 0
        else:
            self._stalled_ticks += 1

    def _arm_behind(self) -> bool:
        """The last command's pose is further from the reference than the re-seed tolerance."""
        ref, h = self.reference, self.history
        pos, rot = pose_distance(ref.position, ref.rotation, h.position, h.rotation)
        return pos > self.tol.reseed_position or rot > self.tol.reseed_orientation

    def _reseed_reference(self) -> None:
        """Restart the reference at the last command's pose, with its Cartesian motion."""
        pose = self.history.pose
        ref = self.reference
        lim = ref.limits
        ref.position, ref.rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
        ref.velocity = np.clip(self.history.velocity, -lim.velocity, lim.velocity)
        ref.acceleration = np.clip(self.history.acceleration, -lim.acceleration, lim.acceleration)

    def _apply_elbow(self, elbow, reasons: list[str]) -> None:
        if elbow is None:
            return
        try:
            q3, flip = float(elbow[0]), float(elbow[1])
        except (TypeError, ValueError, IndexError):
            reasons.append("elbow request ignored: expected (q3, flip)")
            return
        if not np.isfinite(q3) or flip not in (-1.0, 1.0):
            reasons.append("elbow request ignored: q3 must be finite and flip exactly ±1")
            return
        if flip != self._flip_sign:
            reasons.append(f"elbow flip {flip:+.0f} refused: the motion started on side {self._flip_sign:+.0f} "
                           "(crossing q_elbow_flip means passing the stretched-arm singularity)")
        lim = self.robot.safe_joint_limits
        self.posture[ELBOW_JOINT] = float(np.clip(q3, lim.position_min[ELBOW_JOINT], lim.position_max[ELBOW_JOINT]))
        self._posture_weights[ELBOW_JOINT] = ELBOW_REQUEST_WEIGHT

    def _sync_to_robot(self, q_d, dq_d, ddq_d, period, reasons: list[str]) -> None:
        """Continue from the robot-reported desired state; replay its constant-acceleration
        extrapolation of lost ticks so the Cartesian history stays exactly as it differenced."""
        try:
            q_d, dq_d, ddq_d = (np.asarray(x, dtype=float).reshape(N) for x in (q_d, dq_d, ddq_d))
        except (TypeError, ValueError):
            reasons.append("robot state ignored: q_d, dq_d, ddq_d must each have 7 entries")
            return
        if not (np.all(np.isfinite(q_d)) and np.all(np.isfinite(dq_d)) and np.all(np.isfinite(ddq_d))):
            reasons.append("robot state ignored: not finite")
            return
        missed = 0 if period is None else max(0, int(round(period / self.dt)) - 1)
        for _ in range(min(missed, 100)):
            self.state = self.state.advanced(np.zeros(N), self.dt)
            self.history.push(self.kin.fk(self.state.q, self.frame), self.dt)
        if missed:
            reasons.append(f"{missed} tick(s) lost; continuing from the robot's extrapolation")
        if np.max(np.abs(self.state.q - q_d)) > 1e-9 or np.max(np.abs(self.state.v - dq_d)) > 1e-6:
            self.state = JointState(q_d.copy(), dq_d.copy(), ddq_d.copy())
            self.history.position = self.kin.fk(q_d, self.frame)[:3, 3].copy()
            self.history.rotation = self.kin.fk(q_d, self.frame)[:3, :3].copy()
            J = self.kin.jacobian(q_d, self.frame)
            self.history.velocity, self.history.acceleration = J @ dq_d, J @ ddq_d


_KERNELS_WARM = False


def _warm_up_kernels(ik: "StreamingIK") -> None:
    """Compile (or load from numba's cache) every per-tick kernel once per process, on copies
    of the controller's state, so no 1 ms tick ever pays for it."""
    global _KERNELS_WARM
    if _KERNELS_WARM:
        return
    pose = ik.history.pose
    pose_problem(pose)
    pose_error(pose, pose)
    history = CartesianHistory(pose)
    # the layouts step() uses: a target's slices against the history, history against reference
    pose_distance(pose[:3, 3], pose[:3, :3], history.position, history.rotation)
    pose_distance(history.position, history.rotation, history.position, history.rotation)
    CartesianReference(pose, ik.reference.limits, ik.dt).update(pose)
    ik.cartesian.bounds(history, pose)
    history.push(pose, ik.dt)
    J = ik.kin.jacobian(ik.state.q, ik.frame)
    smallest_singular_value(J[:3])
    zeros = np.zeros(N)
    ik._assemble(J, np.zeros(6), 1.0, zeros, 1.0, zeros, zeros, np.zeros(6), np.zeros(6), ik.state.q)
    _KERNELS_WARM = True
