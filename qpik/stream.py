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
   decides whether a limit holds;
5. the certified stop (:mod:`qpik.limits.certified_stop`) simulates the stop after the new
   command and checks both, tick by tick, against every necessary condition (and, with
   ``certify_distances``, the distances): only a command with a verified stop after it is
   emitted. A refused command is blended towards the next command of the stop verified at
   the previous tick (the first of a few shares whose own stop verifies; status ``limited``);
   if none verifies — or no QP solution exists — that next command of the kept stop is
   emitted (status ``fallback``): recursive feasibility by construction.

Steps 2–4 run compiled (:mod:`qpik.tick_kernel`), around one Pinocchio pass at the
prediction, the QP solver and one Pinocchio pass at the new command; step 5 is compiled too.
``step`` never raises. After ``stop()`` the joints brake to rest and then repeat the same
command (``at_rest``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import threading
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from qpik import tick_kernel as tk
from qpik.geometry import pose_problem, relative_rotation_log, validate_pose
from qpik.limits.cartesian import CARTESIAN_ROWS as C
from qpik.limits.cartesian import CartesianHistory, CartesianRows
from qpik.limits.certified_stop import CertifiedStop
from qpik.joint_move import JumpPlan, jump_size, warm_up_jump_kernels
from qpik.preview import P_SHARE, PREVIEW_ROWS, Preview
from qpik.limits.joint import ELBOW_JOINT, ENVELOPE_GRID, SPEC_ROOM, JointMotionBounds, JointState
from qpik.qp import INFINITY, TickProblem, make_solver
from qpik.reference import CartesianReference, ReferenceLimits
from qpik.robot import Robot
from qpik.target_stream import SampleResult, StreamStatus, TargetStream

N = 7
TORQUE_SLACK_REPORTED = 1e-3  # torque-row slack (in units of the per-tick rate limit) worth reporting
#: a robot-reported desired state this far (rad, rad/s) off the controller's own is named in the reason
#: (the robot's q_d is the last command bit for bit; a measured q passed for it is off by µrad–mrad)
REPORTED_GAP = (1e-6, 1e-4)
RESEED_MEMORY_TICKS = 100  # an arm that fell behind the reference this recently is held back by a limit
ELBOW_REQUEST_WEIGHT = 100.0  # joint 3's posture weight relative to the others under an elbow request
EXPLAINED = tk.INCONSISTENT | tk.RESTRICTED | tk.CARTESIAN_CONTRADICT  # status bits that add a reason
NEW_TARGET_DISTANCE = 1e-3  # a target differing from the last by more (any entry) restarts the progress count
BLENDED = "of the way from the certified stop's"  # in the reason of a refused command's verified blend
RESCUE = "following a stop verified at the spec limits"  # after a lost packet (CertifiedStop.rescue)
RESERVE = 0.9  # the fallback's stopping envelope brakes at this share of the acceleration and jerk limits
#: a target this far (m, rad) from the arm's pose — the arm at rest, or the target moved this far
#: in one tick (a jump, not motion) — is approached on a joint-space move (``jump_approach="joint"``,
#: :mod:`qpik.joint_move`; from a moving arm over its certified stop); "line": on the reference's straight line
JUMP_DISTANCE = (0.01, 0.1)
JUMP_HOLD = 1e-4  # a target whose entries move this far from the jumped-to pose drops the move
JUMP_REST = (1e-4, 1e-2)  # rad/s, rad/s²: an arm this slow counts as resting (the move starts from rest)
SQRT3 = math.sqrt(3.0)
JUMP_APPROACHES = ("joint", "line")


class Status(str, Enum):
    TRACKING = "tracking"  # on the target within tolerance
    LIMITED = "limited"  # moving towards the target, a limit or the reference's shaping is active
    UNREACHABLE = "unreachable"  # as close as the limits allow; the target cannot be reached
    INVALID_TARGET = "invalid_target"  # the target was rejected; holding the last good one
    STOPPING = "stopping"  # braking to rest after stop()
    AT_REST = "at_rest"  # stopped: the command repeats exactly
    FALLBACK = "fallback"  # no QP command with a verified stop: following the last verified stop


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
    stream: str = ""  # stamped targets only: the TargetStream's status (waiting/following/late/stale)


@dataclass
class Weights:
    """QP weights: orientation error (m/rad, relative to position), posture (relative to the
    task, per rad²), the extra posture/damping weight at a singularity, slack of the torque
    rows, slack of the distance rows in the fallback QP, the posture loop's bandwidth
    (rad/s: it damps the null space's velocity and acceleration), the fraction of that loop's
    pull back to the posture while the flange moves (1: critically damped; at 0.15 the slow
    pole is 0.42 rad/s, so a fast path's null-space motion is damped, not sprung back — the
    full pull swung the Panda's joints 1, 3, 5, 7 at ~2 rad/s on a 1.2 s circle and it fell
    ~80 mm behind, a median over starts 1e-9 rad apart: benchmarks/lag_spread.py), the
    flange speed (m/s) below which the pull rises back to full, and the
    zone next to each position limit (rad) out of which the posture pushes the null space."""

    orientation: float = 0.3
    posture: float = 1e-4
    singular_damping: float = 1e-1
    singular_threshold: float = 0.05  # smallest singular value of J (m) where damping starts
    torque_slack: float = 1e5
    distance_slack: float = 1e6  # only in the fallback QP with soft distance rows
    posture_bandwidth: float = 8.0
    posture_return: float = 0.15
    posture_return_speed: float = 0.05  # m/s: at rest the pull is full, from this flange speed on it is posture_return
    limit_zone: float = 0.3  # rad: inside this distance from a position limit the posture pushes away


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
    ``reference_limits`` (the target shaping: locked on smooth targets within the safe Cartesian limits,
    approaching jumps within gentler bounds; see :class:`qpik.reference.ReferenceLimits`),
    ``enforce_torque`` (soft recommended torque rows), ``elbow_flip_margin`` (rad, in [0, 0.5): the
    distance joint 4 keeps from ``q_elbow_flip`` on the start side).
    ``self_collision`` (default on when the robot has a collision model): distance rows keep
    the checked capsule pairs ``margins.self_collision`` apart; ``scene`` (a :class:`qpik.Scene`,
    e.g. ``Scene.default()``, the mounting plane): rows keep every capsule ``margins.scene``
    from its obstacles (:mod:`qpik.limits.distance`). ``certify_distances`` (default on): the
    certified stop also checks every pair along the stop after each command (at least half
    its margin, :mod:`qpik.limits.stop_distance`). Off, the stop the fallback follows is
    checked against the FCI conditions only and can run into an obstacle (the fuzzer found one:
    tests/cases/fr3_seed5042.npz, 7.9 mm below the mounting plane); on, a tick held against
    the body or a box costs more (benchmarks/geometry_probes.py).
    ``weights`` and ``tolerances`` are copied into the compiled tick's parameter tables at
    construction: build a new controller to change them.
    """

    def __init__(self, robot: Robot, q_start, dt: float = 1e-3, frame: str | None = None, solver: str = "daqp",
                 posture=None, reference_limits: ReferenceLimits | None = None, enforce_torque: bool = True,
                 elbow_flip_margin: float = 0.05, weights: Weights | None = None, tolerances: Tolerances | None = None,
                 scene=None, self_collision: bool = True, certify_distances: bool = True,
                 preview: "Preview | tuple[Any, Any] | None" = None, jump_approach: str = "joint"):
        q_start = np.asarray(q_start, dtype=float)
        if q_start.shape != (N,) or not np.all(np.isfinite(q_start)):
            raise ValueError(f"q_start must be 7 finite joint angles (rad), got {q_start!r}")
        lim = robot.joint_limits
        outside = np.flatnonzero((q_start <= lim.position_min) | (q_start >= lim.position_max))
        if outside.size:
            raise ValueError(f"q_start is outside the joint position limits at joint(s) {(outside + 1).tolist()}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if not (np.isfinite(elbow_flip_margin) and 0.0 <= elbow_flip_margin < 0.5):
            raise ValueError(f"elbow_flip_margin must be in [0, 0.5) rad, got {elbow_flip_margin!r}")
        if posture is not None:
            posture = np.asarray(posture, dtype=float)
            if posture.shape != (N,) or not np.all(np.isfinite(posture)):
                raise ValueError(f"posture must be 7 finite joint angles (rad), got {posture!r}")
        if scene is not None and not hasattr(scene, "obstacles"):
            raise TypeError(f"scene must be a qpik.Scene (e.g. Scene.load(path)), got {type(scene).__name__}")
        if jump_approach not in JUMP_APPROACHES:
            raise ValueError(f"jump_approach must be one of {JUMP_APPROACHES}, got {jump_approach!r}")
        self.robot, self.dt = robot, dt
        self.frame = frame or robot.ee_frame
        self.kin = robot.kinematics
        self.weights = weights or Weights()
        self.tol = tolerances or Tolerances()
        self.enforce_torque = enforce_torque
        self._frame_id = self.kin.frame_id(self.frame)
        self.bounds = JointMotionBounds(robot, q_start, dt, elbow_flip_margin=elbow_flip_margin)
        # the same intervals with the envelope's brake at RESERVE of the limits: used only when the
        # envelope and the Cartesian rows contradict (see _solve_and_apply)
        self.reserve_bounds = JointMotionBounds(robot, q_start, dt, elbow_flip_margin=elbow_flip_margin,
                                                envelope_deceleration_fraction=RESERVE,
                                                envelope_jerk_fraction=RESERVE)
        self.scale = self.bounds.jerk * dt**3  # rad per unit of x
        self.scene = scene if robot.has_collision_model else None
        self.self_collision_checked = self_collision and robot.has_collision_model
        self.jump_approach = jump_approach
        self._jump: JumpPlan | None = None  # the joint-space move to a jumped target being followed
        self._planning = None  # JumpPlan.stages of the move being planned (a generator), if any
        self._rearm = False  # after resume(): the held target is treated as a new one
        self._jumped = ""  # how far the target of that move jumped (for the reason)
        self._distance = _distance_rows(robot, scene, self_collision, dt, N + C + N)
        self._extra_rows = 0 if self._distance is None else self._distance.max_rows
        self.certified = CertifiedStop(self.bounds, robot.safe_cartesian_limits, self.kin, self._frame_id, dt, RESERVE,
                                       self._distance if certify_distances else None)
        # the same check at the spec limits: the rescue after a lost packet (CertifiedStop.rescue)
        self._spec_stop = CertifiedStop(JointMotionBounds(robot, q_start, dt, elbow_flip_margin=elbow_flip_margin,
                                                          spec=True),
                                        _scaled(robot.cartesian_limits, SPEC_ROOM), self.kin, self._frame_id, dt, RESERVE,
                                        self._distance if certify_distances else None)
        self.solver = make_solver(solver, 2 * N, N + C + N + self._extra_rows, N)
        self.backup_solver = make_solver("osqp" if solver == "daqp" else "daqp", 2 * N, N + C + N + self._extra_rows, N)
        self.state = JointState(q_start.copy(), np.zeros(N), np.zeros(N))
        pose = self.kin.fk(q_start, self.frame)
        self.history = CartesianHistory(pose)
        self.torque_prev = np.zeros(N)
        self.reference = CartesianReference(pose, reference_limits or ReferenceLimits.for_robot(robot), dt)
        self._target = pose.copy()  # the last valid target (a copy: callers may reuse their array)
        self._previous_target = pose.copy()  # the one before it
        self._planning_moving = False  # the move being planned starts from a moving arm (it brakes meanwhile)
        lim = self.reference.limits  # stamped targets (qpik.target_stream): stops within half the reference's
        # bounds, the samples' slopes within its locked bounds (the reference could not follow more)
        c = robot.cartesian_limits  # a sample faster than these from the one before is a jump
        self.stream = TargetStream(0.5 * lim.acceleration, 0.5 * lim.jerk, velocity_cap=lim.velocity,
                                   acceleration_cap=lim.acceleration,
                                   jump_speed=(c.translation_velocity_max, c.rotation_velocity_max))
        self._set_target: tuple[np.ndarray, float | None] | None = None  # from set_target(), under _target_lock
        self._target_lock = threading.Lock()
        self._time = 0.0  # the controller's clock (s): the time of the last command
        self._stopping = False
        self._tick = 0
        self._best_error = np.inf  # closest approach to the current target (m, 0.1 m/rad)
        self._stalled_ticks = 0  # ticks since the last progress towards it
        self._ticks_since_reseed = 10**9  # ticks since the arm last fell behind the reference
        self._flip_sign = self.bounds.flip_side
        self.preview = _make_preview(robot, q_start, preview, dt)
        self._preview_table = np.zeros((PREVIEW_ROWS, N))
        self._aim = np.eye(4)  # the pose a previewed step aims at (Preview.write)
        if self.preview is not None:  # compile (or load) its kernel now, not in the first tick
            self.preview.write(0, pose, self._preview_table.copy(), self._aim.copy())
        self._allocate_tables(q_start if posture is None else posture)
        self._allocate_problem()
        _warm_up_kernels(self)
        if self._distance is not None:  # compile/load the distance kernel now, on copies, not in the first tick
            self._distance.write(self.state.q, self.state.q, self.state.v, self._upper * 0, self._upper * 0, self.scale,
                                 self._tuning[tk.T_SCALE_REF], self._A.copy(), self._lo.copy(), self._hi.copy())

    # ------------------------------------------------------------------ public API
    @property
    def cartesian_table(self) -> np.ndarray:
        """The compiled tick's Cartesian bounds (9, 6; rows :data:`qpik.tick_kernel.C_VELOCITY` …
        ``R_APPROACH_JERK``): the rows' box and cube half-widths, the reference's bounds. Read only."""
        return self._cartesian

    @property
    def at_rest(self) -> bool:
        return bool(np.all(self.state.v == 0.0) and np.all(self.state.a == 0.0))

    @property
    def q(self) -> np.ndarray:
        return self.state.q.copy()

    @property
    def time(self) -> float:
        """The controller's clock (s): the sum of the periods of the ``step`` calls so far."""
        return self._time

    def stop(self) -> None:
        """Brake to rest within every limit on the following ``step`` calls."""
        self._stopping = True
        self._drop_jump()

    def resume(self) -> None:
        """Track targets again after ``stop()``; the reference restarts from the arm's pose."""
        self._stopping = False
        self._reseed_reference()
        self._rearm = True  # the held target counts as new: a resting arm far from it plans a joint-space move

    @property
    def posture(self) -> np.ndarray:
        """Null-space posture target (7, rad); a view: writing it changes the target."""
        return self._joint[tk.J_POSTURE]

    def set_target(self, pose, stamp: float | None = None) -> None:
        """Thread-safe: the target that ``step()`` called without one uses (4×4 pose, base frame;
        ``stamp`` as in :meth:`step`). Raises :class:`qpik.InvalidTarget` for a bad pose."""
        pose = validate_pose(pose).copy()
        stamp = None if stamp is None else float(stamp)
        with self._target_lock:
            self._set_target = (pose, stamp)

    def step(self, target=None, elbow=None, *, q_d=None, dq_d=None, ddq_d=None, period: float | None = None,
             stamp: float | None = None) -> Command:
        """The next command for ``target`` (4×4 pose in the base frame). Never raises.

        ``target`` None (and no stamp) uses the latest :meth:`set_target` pose, if any, else,
        once stamped samples have come in, goes on following their stream. With a
        ``stamp`` (s, the caller's clock: when the pose was produced) the target is a sample of
        a stream and the controller follows its smooth interpolation, one sample period late
        (:mod:`qpik.target_stream`); ``Command.stream`` and the reason say when it is late or
        stale.

        ``elbow``: optional libfranka-style ``(q3, flip)``: q3 becomes joint 3's posture
        target; flip must be the side the motion started on (±1). ``q_d, dq_d, ddq_d``: the
        robot-reported previous desired state and ``period`` (s) since the last call: after a
        lost packet the robot has extrapolated at constant acceleration; the controller
        continues from what the robot reports."""
        t_start = time.perf_counter()
        reasons: list[str] = []
        self._time += self.dt if period is None else period
        if target is None and stamp is None and self._set_target is not None:
            with self._target_lock:
                target, stamp = self._set_target
        stream = ""
        if stamp is not None or (target is None and self.stream.started):
            target, stream = self._stream_target(target, stamp, reasons)
        if q_d is not None:
            self._sync_to_robot(q_d, dq_d, ddq_d, period, reasons)
        target_ok = True
        if not self._stopping:
            problem = pose_problem(target)
            if problem is None:
                rearm, self._rearm = self._rearm, False
                if tk.hold_target(np.ascontiguousarray(target, dtype=float), self._target, self._previous_target,
                                  NEW_TARGET_DISTANCE):
                    self._best_error, self._stalled_ticks = np.inf, 0  # a new target: progress restarts
                    self._new_target(reasons)
                elif rearm:
                    self._new_target(reasons)
                elif self._jump is not None and np.max(np.abs(self._target - self._jump.target)) > JUMP_HOLD:
                    self._drop_jump()  # the target left the jumped-to pose: the reference takes over
            else:
                target_ok = False
                reasons.append(f"invalid target rejected ({problem}); holding the last valid target")
            self._apply_elbow(elbow, reasons)
            if self._planning is not None:
                self._advance_planning(reasons)
        if self._stopping:
            status, solve_time, iterations, flags = self._brake_tick(reasons)
        else:
            status, solve_time, iterations, flags = self._track_tick(reasons)
        if not target_ok:
            status = Status.INVALID_TARGET
        pos_err, rot_err = self._commit(target_ok and not self._stopping)
        self._track_progress(pos_err + 0.1 * rot_err)
        if status == Status.LIMITED and pos_err <= self.tol.position and rot_err <= self.tol.orientation:
            status = Status.TRACKING
        self._tick += 1
        s = self.state
        restricted = tuple(int(j) + 1 for j in np.flatnonzero(self._restricted)) if flags & tk.RESTRICTED else ()
        return Command(s.q.copy(), s.v.copy(), s.a.copy(), status, "; ".join(reasons), pos_err, rot_err,
                       solve_time, time.perf_counter() - t_start, self._tick, iterations, restricted, stream)

    def _drop_jump(self) -> None:
        """Stop planning or following the joint-space move: the posture law is the controller's
        own again."""
        self._planning = None
        if self._jump is not None:
            self._jump = None
            self._preview_table[P_SHARE] = 0.0
            self._widen_reference(False)

    def _new_target(self, reasons: list[str]) -> None:
        """A target that moved: the joint-space move to the old one is dropped; one to this one
        is planned when it is far from the arm's pose and either the arm rests or the target
        jumped there in this one tick (a moving target the arm lags is no jump; :mod:`qpik.joint_move`)."""
        self._drop_jump()
        if self.jump_approach != "joint" or self.preview is not None:
            return
        s = self.state
        resting = np.all(np.abs(s.v) <= JUMP_REST[0]) and np.all(np.abs(s.a) <= JUMP_REST[1])
        if not resting and not _far(self._target, self._previous_target):
            return
        jump, turn = jump_size(self, self._target)
        if jump < JUMP_DISTANCE[0] and turn < JUMP_DISTANCE[1]:
            return
        self._planning = JumpPlan.stages(self, self._target, moving=not resting)
        self._planning_moving = not resting
        self._jumped = f"target jumped {jump * 1e3:.0f} mm / {np.degrees(turn):.0f}°"

    def _advance_planning(self, reasons: list[str]) -> None:
        """One stage of the joint-space move being planned (~0.2–0.8 ms); the arm holds (or, from a
        moving arm, follows its certified stop) until the last, whose step emits the move's first
        command. step() never raises: a planner that fails costs the move, not the tick."""
        try:
            next(self._planning)
            meanwhile = "following the certified stop meanwhile" if self._planning_moving else "holding"
            reasons.append(f"{self._jumped}: planning a joint-space move to it ({meanwhile})")
        except StopIteration as done:
            self._planning, self._jump = None, done.value
            if self._jump is not None:
                reasons.append(f"{self._jumped}: approaching it on a {self._jump.duration:.3f} s joint-space move")
                self._widen_reference(True)
        except Exception as error:  # noqa: BLE001 (the control loop's guarantee)
            self._planning = None
            reasons.append(f"{self._jumped}: planning a joint-space move failed ({type(error).__name__}: {error}); "
                           "approaching it on the reference's line")

    def _widen_reference(self, planned: bool) -> None:
        """While a planned move is followed (``planned``), the reference's locked acceleration
        and jerk are the Cartesian rows' cube corners (per axis × √3: the norm limit ×
        CUBE_SHARE), so it locks onto the move, which was checked per axis against the cube
        (:mod:`qpik.joint_move`); else its own bounds (L/√3 in norm)."""
        if planned:
            self._cartesian[tk.R_ACCELERATION] = self._cartesian[tk.C_ACCELERATION] * SQRT3
            self._cartesian[tk.R_JERK] = self._cartesian[tk.C_JERK] * SQRT3
        else:
            self._cartesian[tk.R_ACCELERATION], self._cartesian[tk.R_JERK] = self._locked_bounds

    def _stream_target(self, sample, stamp, reasons: list[str]):
        """Feed a stamped sample to ``self.stream`` (``stamp`` None: no new sample this tick);
        returns (the pose to aim at now, the stream status). A rejected sample is dropped and
        the interpolation goes on; before the first good one there is none, and the sample is
        passed on so that the status says ``invalid_target``."""
        result = None if stamp is None else self.stream.push(sample, stamp, self._time)
        target = self.stream.target(self._time)
        if target is None:
            return sample, self.stream.status(self._time).value
        if result == SampleResult.REJECTED:
            reasons.append("stamped sample rejected (invalid pose or stamp); dropped")
        elif result in (SampleResult.OUT_OF_ORDER, SampleResult.CONFLICT, SampleResult.AHEAD):
            reasons.append(f"stamped sample dropped ({result.value}: stamp {float(stamp):.6f} s)")
        status = self.stream.status(self._time)
        if status != StreamStatus.FOLLOWING:
            reasons.append(self.stream.reason(self._time))
        return target, status.value

    # ------------------------------------------------------------------ one tick
    def _prepare(self, mode: int, reasons: list[str]) -> int:
        """Pinocchio at the zero-jerk prediction, then the compiled QP assembly
        (:func:`qpik.tick_kernel.prepare_tick`); returns its status bits."""
        s, ref, h = self.state, self.reference, self.history
        tk.predict(s.q, s.v, s.a, self.dt, self._q0, self._v0)
        aim, k, guide = self._target, 0, self.preview or self._jump
        if self._planning is not None:  # hold where the last command is until the move is planned
            aim = self.history.pose
        if self.preview is not None:  # step k of the previewed path: the clock of this step, minus one period
            k = int(round(self._time / self.dt)) - 1
        elif self._jump is not None:
            k = self._jump.index(self._time)
        if guide is not None:
            guide.write(k, self._target, self._preview_table, self._aim)
            aim = self._aim
            if guide is self._jump:
                guide.hold_reference(k, ref)
        pose0, J, M, tau_free = self.kin.prediction_terms(self._q0, self._v0, s.a, self._frame_id)
        flags = tk.prepare_tick(mode, s.q, s.v, s.a, pose0, J, M, tau_free, self.torque_prev, aim,
                                ref.position, ref.rotation, ref.velocity, ref.acceleration, ref.last_target,
                                ref.target_velocity, ref.has_last, ref.locked, h.position, h.rotation, h.velocity, h.acceleration,
                                *self._fixed_arguments)
        if guide is not None and flags & tk.RESTRICTED and self._preview_table[P_SHARE, 0] == 1.0:
            self._admit_previewed(guide, k)
        if self._distance is not None:
            self._distance.write(s.q, self._q0, s.v, self._lower, self._upper, self.scale, self._tuning[tk.T_SCALE_REF],
                                 self._A, self._lo, self._hi)
        if flags & EXPLAINED:
            self._explain(flags, reasons)
        return flags

    def _admit_previewed(self, guide: "Preview | JumpPlan", k: int) -> None:
        """On the previewed path, where the stopping envelope cut a joint's interval: widen it
        to the previewed command's Δ (rad). The envelope's gentle brake (half the acceleration
        limit) is what makes the QP's set recursively feasible by itself; the preview's optimum
        only keeps the limits and may run a joint towards its range end faster (random_smooth
        seed 4011 at 0.35 m, FR3). The command is still verified by the certified stop like
        every other: a previewed command whose stop fails is refused, and the kept plan
        followed. (Until the twelfth session the widening stopped at the intervals of an
        envelope braking at RESERVE of the limits: on 3 of 55 trackable random curves the
        stream then left the optimum, 0.97–2.16 mm off the path where it is within 0.06 mm.)
        The widening stays inside the acceleration and jerk limits' own window,
        Δ = jerk dt³ with |jerk| ≤ J and |a + Δ/dt²| ≤ A: an arm a little off the guide would
        otherwise be sent back onto it in one tick, a command the certified stop refuses.
        ``guide``: the preview or the joint-space move to a jumped target (:mod:`qpik.joint_move`)."""
        delta = guide.q[min(k, guide.ticks - 1)] - self._q0
        lower, upper, scale = self._lower, self._upper, self._joint[tk.J_SCALE]
        b, a, dt = self.bounds, self.state.a, self.dt
        for i in np.flatnonzero(self._restricted):
            reach = min(b.jerk[i] * dt**3, (b.acceleration[i] - a[i]) * dt**2)
            back = max(-b.jerk[i] * dt**3, (-b.acceleration[i] - a[i]) * dt**2)
            wanted = min(max(delta[i], back), reach)
            lower[i] = min(lower[i], wanted)
            upper[i] = max(upper[i], wanted)
            self._lo[i], self._hi[i] = lower[i] / scale[i], upper[i] / scale[i]

    def _explain(self, flags: int, reasons: list[str]) -> None:
        if flags & tk.INCONSISTENT:
            reasons.append("joint limits contradict at this state (robot-reported state?); relaxed position first")
        if flags & tk.RESTRICTED:
            reasons.append(f"stopping envelope active on joint(s) {(np.flatnonzero(self._restricted) + 1).tolist()}")
        if flags & tk.CARTESIAN_CONTRADICT:
            reasons.append("Cartesian rows contradict each other; keeping their midpoint")

    def _solve_and_apply(self, reasons: list[str]) -> tuple[bool, float, int]:
        """Solve (backup solver if the first fails without proving infeasibility), apply the solution clipped to the exact
        joint intervals (solver tolerance never decides a limit), then let the certified stop
        (:mod:`qpik.limits.certified_stop`) verify the command and the stop after it; a command
        it refuses is blended towards the next command of the plan kept at the previous tick
        (``CertifiedStop.recover``: the largest verified share); with no verified blend — or
        no solution at all — that next command of the plan is emitted, verified by construction.

        Before that: if both solvers fail, the stopping envelope and the Cartesian rows
        contradict each other (the envelope assumes a gentle brake — half the acceleration, a
        fifth of the jerk limit — so that a braking joint leaves room for the Cartesian rows,
        and here that room is not enough); the QP is solved again with the envelope's brake at
        RESERVE (90 %) of the limits and every row hard, and if that is infeasible too, with the
        distance rows soft (a distance may dip into its margin; the FCI's limits win). Returns
        (the command is the QP's, solve time (s), iterations)."""
        t0 = time.perf_counter()
        sol = self.solver.solve(self._problem)
        if sol.z is None and not sol.infeasible:  # a proof of infeasibility needs no second opinion
            reasons.append(f"{self.solver.name} failed ({sol.status}); retried with {self.backup_solver.name}")
            sol = self.backup_solver.solve(self._problem)
        lower, upper = self._lower, self._upper
        if sol.z is None:
            lower, upper, _, _ = self.reserve_bounds.box(self.state)
            scale = self._joint[tk.J_SCALE]
            self._lo[:N], self._hi[:N] = lower / scale, upper / scale
            sol = self._reserve_solver.solve(self._problem)
            if sol.z is not None:
                reasons.append(f"stopping envelope and Cartesian rows contradict; the envelope brakes at "
                               f"{RESERVE:.0%} of the limits this tick")
        if sol.z is None and self._extra_rows:
            sol = self._solve_distance_relaxed(reasons)
        solve_time = time.perf_counter() - t0
        s, stop = self.state, self.certified
        q_prev, v_prev, a_prev = s.q.copy(), s.v.copy(), s.a.copy()
        solved = sol.z is not None
        relaxed = 0
        if solved:
            relaxed = tk.finish_tick(sol.z, s.q, s.v, s.a, lower, upper, self._joint, self._tuning,
                                     self.enforce_torque, self._relaxed)
            code, tick = stop.check(s.q, s.v, s.a, q_prev, a_prev, self.history)
            if code:
                where = "the command itself" if tick == 0 else f"{tick} ms into the stop after it"
                refused = f"QP command refused ({stop.describe(code)} at {where})"
                share = stop.recover(s.q, s.v, s.a, q_prev, v_prev, a_prev, self.history)
                if share:
                    reasons.append(f"{refused}; emitted the command {share:.0%} {BLENDED} to it (verified)")
                else:
                    solved = False
                    reasons.append(f"{refused}; following the certified stop")
        else:
            reasons.append(f"QP failed ({sol.status}); following the certified stop")
        if not solved:
            s.q[:], s.v[:], s.a[:] = q_prev, v_prev, a_prev
            stop.follow(s.q, s.v, s.a)
            if stop.rescued:
                reasons.append(RESCUE)
            self._relaxed[:] = False
            return False, solve_time, sol.iterations
        if self._distance is not None and self._distance.count:
            held = self._distance.active(self._A, self._lo, sol.z)
            if held:
                reasons.append(self._distance.describe(held))
        if relaxed:
            reasons.append("recommended torque / torque-rate limit relaxed on joint(s) "
                           f"{(np.flatnonzero(self._relaxed) + 1).tolist()}")
        return True, solve_time, sol.iterations

    def _solve_distance_relaxed(self, reasons: list[str]):
        """The same QP with the distance rows made soft (slack weight ``weights.distance_slack``):
        when they contradict the Cartesian rows and the joint intervals, the FCI's limits win
        and a distance may dip into its margin (the margin is there for this; contact is 0)."""
        n = 2 * N
        P, qv, A = self._distance_P, self._distance_q, self._distance_A
        P[:n, :n], qv[:n], A[:, :n] = self._P, self._qv, self._A
        sol = self._distance_solver.solve(TickProblem(P, qv, A, self._lo, self._hi))
        if sol.z is not None:
            reasons.append(f"distance rows softened (largest slack {np.abs(sol.z[n:]).max():.3g}; they contradicted "
                           "the Cartesian rows and the joint intervals)")
            sol.z = sol.z[:n]
        return sol

    def _track_tick(self, reasons: list[str]):
        if self._planning is not None and self._planning_moving:
            return self._brake_for_plan()
        flags = self._prepare(tk.TRACK, reasons)
        ref = self.reference
        ref.has_last, ref.locked = True, bool(flags & tk.LOCKED)
        self._ticks_since_reseed = 0 if flags & tk.RESEEDED else self._ticks_since_reseed + 1
        solved, solve_time, iterations = self._solve_and_apply(reasons)
        if not solved:
            status = Status.FALLBACK
        elif self._stalled_ticks > self.tol.unreachable_ticks and self._ticks_since_reseed < RESEED_MEMORY_TICKS:
            status = Status.UNREACHABLE
            reasons.append("target out of reach within the limits; holding as close as possible")
        else:
            status = Status.LIMITED
            if not ref.locked:
                reasons.append("target moves faster than the reference limits; approaching smoothly")
        return status, solve_time, iterations, flags

    def _brake_for_plan(self):
        """While a move from the moving arm is planned on top of the certified stop's brake
        (:mod:`qpik.joint_move`): follow the brake exactly — verified by construction, and its
        commands are the plan's first."""
        s = self.state
        self.certified.follow(s.q, s.v, s.a)
        self._relaxed[:] = False
        return Status.LIMITED, 0.0, 0, 0

    def _brake_tick(self, reasons: list[str]):
        """After stop(): follow the joints' brake as closely as every constraint allows; once
        velocity and acceleration are (numerically) zero, repeat the command exactly."""
        s = self.state
        if np.all(np.abs(s.v) < 1e-9) and np.all(np.abs(s.a) < 1e-6):
            s.v[:] = 0.0
            s.a[:] = 0.0
            return Status.AT_REST, 0.0, 0, 0
        flags = self._prepare(tk.BRAKE, reasons)
        solved, solve_time, iterations = self._solve_and_apply(reasons)
        return (Status.STOPPING if solved else Status.FALLBACK), solve_time, iterations, flags

    def _commit(self, measure: bool) -> tuple[float, float]:
        """Record the new command's pose and torque for the next tick's rows; with
        ``measure``, its distance (m, rad) to the target handed in at this tick (else NaN)."""
        s = self.state
        pose, self.torque_prev = self.kin.command_terms(s.q, s.v, s.a, self._frame_id)
        h = self.history
        return tk.record_tick(pose, h.position, h.rotation, h.velocity, h.acceleration, self.dt, self._target,
                              measure)

    def _allocate_tables(self, posture: np.ndarray) -> None:
        """The kernels' parameter tables (:mod:`qpik.tick_kernel` names their rows)."""
        b, s, w, dt = self.bounds, self.robot.safe_joint_limits, self.weights, self.dt
        joint = np.zeros((tk.N_JOINT_ROWS, N))
        joint[tk.J_REACH], joint[tk.J_ACCELERATION] = b.reach, b.acceleration
        joint[tk.J_POSITION_MIN], joint[tk.J_POSITION_MAX] = b.position_min, b.position_max
        joint[tk.J_VELOCITY_CAP] = b.velocity_cap
        joint[tk.J_ENVELOPE_DECELERATION], joint[tk.J_ENVELOPE_JERK] = b.envelope_deceleration, b.envelope_jerk
        joint[tk.J_JERK], joint[tk.J_SCALE] = b.jerk, self.scale
        joint[tk.J_POSTURE], joint[tk.J_POSTURE_WEIGHT] = posture, 1.0  # an elbow request raises joint 3's
        joint[tk.J_POSTURE_RETURN] = w.posture_return  # ... and pulls it back at the full bandwidth
        joint[tk.J_TORQUE_MAX], joint[tk.J_TORQUE_RATE_MAX] = s.torque_max, s.torque_rate_max
        joint[tk.J_RATE_SCALE] = s.torque_rate_max * dt  # Nm per tick: torque row scale
        self._joint = joint
        rows = CartesianRows(self.robot, dt)
        self._row_frames = rows.frames  # aligned every tick with the command's Cartesian velocity
        lim = self.reference.limits
        self._cartesian = np.ascontiguousarray(np.stack([rows.velocity, rows.acceleration, rows.jerk,
                                                         lim.velocity, lim.acceleration, lim.jerk,
                                                         lim.approach_velocity, lim.approach_acceleration,
                                                         lim.approach_jerk]))
        self._locked_bounds = (lim.acceleration.copy(), lim.jerk.copy())  # restored after a planned move
        tuning = np.zeros(tk.N_TUNING)
        tuning[tk.T_DT], tuning[tk.T_SCALE_REF] = dt, float(np.mean(self.scale))
        tuning[tk.T_REF_POSITION_GAIN], tuning[tk.T_REF_VELOCITY_GAIN] = lim.position_gain, lim.velocity_gain
        tuning[tk.T_RESEED_POSITION] = self.tol.reseed_position
        tuning[tk.T_RESEED_ORIENTATION] = self.tol.reseed_orientation
        tuning[tk.T_POSTURE], tuning[tk.T_SINGULAR_DAMPING] = w.posture, w.singular_damping
        tuning[tk.T_SINGULAR_THRESHOLD], tuning[tk.T_POSTURE_BANDWIDTH] = w.singular_threshold, w.posture_bandwidth
        tuning[tk.T_TORQUE_SLACK_REPORTED] = TORQUE_SLACK_REPORTED
        tuning[tk.T_LIMIT_ZONE], tuning[tk.T_RETURN_SPEED] = w.limit_zone, w.posture_return_speed
        tuning[tk.T_PREVIEW] = 1.0 if self.preview is not None or self.jump_approach == "joint" else 0.0
        self._tuning = tuning
        self._task_weights = np.repeat([1.0, w.orientation], 3)

    def _allocate_problem(self) -> None:
        """The QP arrays and tick buffers, reused every tick; the constant blocks are filled once."""
        m = N + C + N + self._extra_rows
        self._P = np.zeros((2 * N, 2 * N))
        self._P[N:, N:] = np.eye(N) * self.weights.torque_slack / 1e2
        self._qv = np.zeros(2 * N)
        self._A = np.zeros((m, 2 * N))
        self._A[:N, :N] = np.eye(N)
        self._A[N + C:N + C + N, N:] = -np.eye(N) if self.enforce_torque else np.eye(N)
        self._lo = np.full(m, -INFINITY)
        self._hi = np.full(m, INFINITY)
        self._problem = TickProblem(self._P, self._qv, self._A, self._lo, self._hi)
        self._reserve_solver = make_solver("daqp", 2 * N, m, N)
        R = self._extra_rows  # the fallback QP with soft distance rows: variables [x, t, s], s on the distance rows
        if R:
            self._distance_P = np.zeros((2 * N + R, 2 * N + R))
            self._distance_P[2 * N:, 2 * N:] = np.eye(R) * self.weights.distance_slack
            self._distance_q = np.zeros(2 * N + R)
            self._distance_A = np.zeros((m, 2 * N + R))
            self._distance_A[N + C + N:, 2 * N:] = np.eye(R)
            self._distance_solver = make_solver("daqp", 2 * N + R, m, N)
        self._q0, self._v0 = np.zeros(N), np.zeros(N)
        self._lower, self._upper = np.zeros(N), np.zeros(N)
        self._restricted = np.zeros(N, dtype=np.bool_)
        self._relaxed = np.zeros(N, dtype=np.bool_)
        self._no_solution = np.zeros(2 * N)
        b = self.bounds  # prepare_tick's trailing arguments: arrays filled in place, never replaced
        self._fixed_arguments = (self._joint, b.sides, b.has_curve, b.tables, ENVELOPE_GRID, self._cartesian,
                                 self._row_frames,
                                 self._task_weights, self._tuning, self.enforce_torque, self._preview_table,
                                 self._P, self._qv, self._A,
                                 self._lo, self._hi, self._lower, self._upper, self._restricted)

    # ------------------------------------------------------------------ helpers
    def _track_progress(self, error: float) -> None:
        if not math.isfinite(error):
            return
        if error < self._best_error - self.tol.progress or error <= self.tol.position:
            self._best_error, self._stalled_ticks = min(error, self._best_error), 0
        else:
            self._stalled_ticks += 1

    def _reseed_reference(self) -> None:
        """Restart the reference at the last command's pose, with its Cartesian motion."""
        h, ref = self.history, self.reference
        lim = ref.limits
        ref.position[:], ref.rotation[:, :] = h.position, h.rotation
        ref.velocity[:] = np.clip(h.velocity, -lim.velocity, lim.velocity)
        ref.acceleration[:] = np.clip(h.acceleration, -lim.acceleration, lim.acceleration)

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
        self._joint[tk.J_POSTURE, ELBOW_JOINT] = float(np.clip(q3, lim.position_min[ELBOW_JOINT],
                                                               lim.position_max[ELBOW_JOINT]))
        self._joint[tk.J_POSTURE_WEIGHT, ELBOW_JOINT] = ELBOW_REQUEST_WEIGHT
        self._joint[tk.J_POSTURE_RETURN, ELBOW_JOINT] = 1.0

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
        before, history_before = self.state, self.history
        for _ in range(min(missed, 100)):
            before, history_before = self.state, copy.deepcopy(self.history)
            self.state = self.state.advanced(np.zeros(N), self.dt)
            self.history.push(self.kin.fk(self.state.q, self.frame), self.dt)
        gap, speed_gap = np.max(np.abs(self.state.q - q_d)), np.max(np.abs(self.state.v - dq_d))
        if gap <= 1e-9 and speed_gap <= 1e-6:
            # the position the robot holds, bit for bit (its extrapolation's last digits differ from
            # ours): the next command's difference is then what the robot computes — a stop that
            # ends exactly at rest in a zero-velocity zone (FR3 joint 6 above q_min) stays at rest
            self.state.q[:] = q_d
        if missed:
            reasons.append(f"{missed} tick(s) lost; continuing from the robot's extrapolation")
            # the kept plan started from a state the robot has left: verify a stop from where it is
            s = self.state
            if self.certified.check(s.q, s.v, s.a, before.q, before.a, history_before)[0]:
                if self.certified.rescue(self._spec_stop, s.q, s.v, s.a, before.q, before.a, history_before):
                    reasons.append(f"no verified stop from the robot's extrapolation at the safe limits; {RESCUE}")
                else:
                    reasons.append("no verified stop from the robot's extrapolation; the kept plan continues from it")
        if gap > 1e-9 or speed_gap > 1e-6:
            if gap > REPORTED_GAP[0] or speed_gap > REPORTED_GAP[1]:
                reasons.append(f"robot-reported desired state is {gap:.3g} rad, {speed_gap:.3g} rad/s off the last command; "
                               "continuing from it (q_d must be the robot's desired position, not the measured q)")
            self.state = JointState(q_d.copy(), dq_d.copy(), ddq_d.copy())
            pose = self.kin.fk(q_d, self.frame)
            self.history.position, self.history.rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
            J = self.kin.jacobian(q_d, self.frame)
            self.history.velocity, self.history.acceleration = J @ dq_d, J @ ddq_d


def _make_preview(robot: Robot, q_start: np.ndarray, preview: "Preview | tuple[Any, Any] | None",
                  dt: float) -> Preview | None:
    """``preview`` as a :class:`qpik.preview.Preview`: one given is checked, a timed path
    ``(times, poses)`` is optimised (:meth:`Preview.optimise`)."""
    if preview is None:
        return None
    if isinstance(preview, Preview):
        if not np.array_equal(preview.q[0], q_start) or preview.dt != dt:
            raise ValueError("the preview must start at q_start, with the controller's dt")
        return preview
    try:
        times, poses = preview
    except (TypeError, ValueError):
        raise ValueError("preview must be a qpik.preview.Preview or a timed path (times, poses)") from None
    return Preview.optimise(robot, q_start, times, poses, dt)


def _scaled(limits, share: float):
    """A copy of the Cartesian ``limits`` (:class:`qpik.robot.CartesianLimits`) with every bound × ``share``."""
    return dataclasses.replace(limits, **{f.name: getattr(limits, f.name) * share for f in dataclasses.fields(limits)})


def _far(target: np.ndarray, previous: np.ndarray) -> bool:
    """Whether ``target`` is at least JUMP_DISTANCE (m, rad) from ``previous`` (4×4 poses): a
    jump in one tick, ≥ 10 m/s or 100 rad/s, not motion."""
    turn = np.linalg.norm(relative_rotation_log(np.ascontiguousarray(target[:3, :3]),
                                                np.ascontiguousarray(previous[:3, :3])))
    return bool(np.linalg.norm(target[:3, 3] - previous[:3, 3]) >= JUMP_DISTANCE[0] or turn >= JUMP_DISTANCE[1])


def _distance_rows(robot: Robot, scene, self_collision: bool, dt: float, row0: int):
    """The distance rows (:mod:`qpik.limits.distance`) appended after the QP's own rows, or
    None when there is nothing to keep apart."""
    from qpik.limits.distance import DistanceRows

    self_collision = self_collision and robot.has_collision_model
    if not self_collision and (scene is None or not len(scene)):
        return None
    rows = DistanceRows(robot, scene, self_collision, dt, row0)
    return rows if len(rows) else None


_KERNELS_WARM = False


def _warm_up_kernels(ik: "StreamingIK") -> None:
    """Compile (or load from numba's cache) every per-tick kernel once per process, with the
    argument layouts step() uses, on copies of everything they write — so no 1 ms tick ever
    pays for it and the controller's state is untouched."""
    global _KERNELS_WARM
    if _KERNELS_WARM:
        return
    s, ref, h, b = ik.state.copy(), ik.reference, ik.history, ik.bounds
    pose = ik.kin.fk(s.q, ik.frame)
    pose_problem(pose)
    hist = tuple(x.copy() for x in (h.position, h.rotation, h.velocity, h.acceleration))
    refs = tuple(x.copy() for x in (ref.position, ref.rotation, ref.velocity, ref.acceleration, ref.last_target,
                                    ref.target_velocity))
    q0, v0 = s.q.copy(), s.v.copy()
    tk.predict(s.q, s.v, s.a, ik.dt, q0, v0)
    pose0, J, M, tau = ik.kin.prediction_terms(q0, v0, s.a, ik._frame_id)
    lower, upper = ik._lower.copy(), ik._upper.copy()
    restricted, relaxed = ik._restricted.copy(), ik._relaxed.copy()
    arrays = [x.copy() for x in (ik._P, ik._qv, ik._A, ik._lo, ik._hi)]
    for mode in (tk.TRACK, tk.BRAKE):
        tk.prepare_tick(mode, s.q, s.v, s.a, pose0, J, M, tau, ik.torque_prev.copy(), ik._target.copy(), *refs,
                        ref.has_last, ref.locked, *hist, ik._joint.copy(), b.sides, b.has_curve, b.tables, ENVELOPE_GRID,
                        ik._cartesian, ik._row_frames.copy(), ik._task_weights, ik._tuning, ik.enforce_torque, ik._preview_table.copy(), *arrays, lower, upper,
                        restricted)
    tk.hold_target(ik._target.copy(), ik._target.copy(), ik._target.copy(), NEW_TARGET_DISTANCE)
    tk.finish_tick(ik._no_solution, s.q, s.v, s.a, lower, upper, ik._joint, ik._tuning, ik.enforce_torque, relaxed)
    ik.certified.warm_up(s.q, s.v, s.a, *hist)
    warm_up_jump_kernels(ik)
    pose, _ = ik.kin.command_terms(s.q, s.v, s.a, ik._frame_id)
    tk.record_tick(pose, *hist, ik.dt, ik._target.copy(), True)
    _KERNELS_WARM = True
