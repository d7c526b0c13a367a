"""``optimize_path``: a whole Cartesian path in, a 1 kHz joint trajectory the robot accepts out.

Fixed mode: validate input → knots every ``M ≤ ticks_per_block`` ticks, ``M`` chosen so
the blocks fill one of the cached problem sizes (:func:`block_layout`) → IK chain seed at
the knots (or the streaming controller's commands, ``q_init="stream"``) → initial guess:
the block jerks whose exact reconstruction passes through the seed at every knot
(:func:`qpik.offline.integration.fit_jerks`) → NLP (:mod:`qpik.offline.transcription`,
built once per robot and size, cached), IPOPT warm-started at that guess → exact 1 kHz
reconstruction (:func:`qpik.offline.integration.reconstruct`) → per-tick check against
the safe limits and the tolerance; where the samples between knots touched a limit,
tighten the knots around them and re-solve (from the previous solution and its
multipliers); self-collision and scene distances are rows at the knots for the pairs that
come near along the seed, every command checked against the margins after the solve
(:mod:`qpik.offline.distance_rows`) → validator (with the scene) → :class:`OfflineResult`;
when it is not ok because the timing cannot be followed, a uniformly slowed timing derived
from the seed's own rate excess and verified by one solve (:func:`suggested_timing`).

Time-optimal (:mod:`qpik.offline.time_optimal`): the joint path is fixed first (IK chain at
dense path samples, cubic spline q(s)); then only its timing is optimised, a 1-D
jerk-limited NLP on a grid in s solved with FATROP, sampled exactly at 1 kHz and verified
tick by tick, by the validator (with the scene) and, at every command, against the distance
margins (the joint path's geometry does not depend on the timing); then the null-space stage
frees the joint path (with distance rows at its nodes for the pairs that come near).
"""

from __future__ import annotations

import dataclasses

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.check import check_trajectory
from qpik.geometry import pose_error, validate_pose
from qpik.offline.compliance import Excess, check_safe, joint_limit_table, rotation_logs
from qpik.offline.errors import InvalidTiming, PathUnreachable
from qpik.offline.integration import advance, differences, fit_jerks, reconstruct
from qpik.offline.result import OfflineResult
from qpik.offline.curve import CartesianCurve
from qpik.offline.cusps import pieces, time_in_pieces
from qpik.offline.distance_rows import DISTANCE_SLACK, NEAR, SLOTS, TIGHTEN_MIN, DistanceModel
from qpik.offline.seed import ik_chain, seed_bounds, stream_commands
from qpik.offline.time_optimal import optimize_time_optimal
from qpik.offline.transcription import (N_VEL, NU, NX, P_DELTA, P_POSTURE, P_REF_POS, P_REF_ROT,
                                        P_W_TRACK, NP, Transcription, Weights)

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.scene import Scene

DT = 1e-3
FIXED, TIME_OPTIMAL = "fixed", "time_optimal"
_CACHE: dict[tuple, Transcription] = {}
RELAXED_TRACKING = (1e-2, 1e-2)  # tracking weight factors of the re-solves after failed fixed-mode solves
# re-solves beyond max_refinements while the 1 kHz samples still exceed a safe limit (FR3 2 s
# figure-eight: compliant after 5 refinements, its Cartesian rotation acceleration 17-19 rad/s² before)
COMPLIANCE_RESOLVES = 5
# a seed that needs this slow-down (seed_slowdown) starts with the first RELAXED_TRACKING weight
# (measured, Panda 2 s figure-eight, seed 1.96x: 115 iterations in 4 solves instead of 191)
CLEARLY_INFEASIBLE = 1.5
CLOSE_MISS = 3.0  # a tracking miss below this many tolerances (with a limit active) is re-solved with raised weights
CARTESIAN_REACH_HOPELESS, CARTESIAN_FACTOR_HOPELESS = 3, 0.8  # see _Problem.tighten
# IPOPT from a guess that breaks the bounds (a timing the limits cannot follow): the adaptive
# barrier from 0.1 instead of the monotone one from 1e-6 (measured, FR3 figure-eight: 2 s 2.2 s
# instead of 11.5 s per call, 4 s 5.9 instead of 8.9; on a near-optimal guess it costs 19
# iterations instead of 5, hence only for these)
FAR_START_OPTIONS = {"ipopt.mu_strategy": "adaptive", "ipopt.mu_init": 0.1, "ipopt.warm_start_init_point": "no"}
# suggested_times: the first slow-down factor is this times the seed's own (see _FixedProblem.seed_slowdown:
# the factor at which the IK chain's joint path, fitted from rest to rest at the knots, meets every safe
# rate limit) …
SUGGESTED_MARGIN = 1.05
SUGGESTED_STEP = 1.2  # … multiplied by this while the verifying fixed-mode solve fails
SUGGESTED_TRIES = 3
#: fixed mode's longest path per call (s). Memory and time grow with the path's length (measured,
#: FR3 figure-eight: 30 s 0.83 GB and 8 s, 60 s 1.4 GB and 19 s per call; a path handed in with
#: its times in milliseconds, 10⁴ s long, was killed by the kernel at 24 GB)
MAX_FIXED_DURATION = 300.0
#: ... and its shortest (s): from rest to rest the 1 kHz commands need three ticks to move at all
#: (a 1 ms path made the initial guess's KKT system singular: a RuntimeError from SuperLU)
MIN_FIXED_DURATION = 3e-3
#: orders of the rate conditions: slowing a timing uniformly by c divides velocity by c, acceleration by c², jerk by c³
RATE_ORDER = {"velocity": 1, "acceleration": 2, "jerk": 3}


def transcription(robot: "Robot", n_blocks: int, solver: str = "ipopt", max_iterations: int = 300,
                  scale_jerk: bool = False, far_start: bool = False, n_slots: int = 0,
                  capsules: tuple[int, ...] = ()) -> Transcription:
    """The cached NLP for ``robot`` with ``n_blocks`` blocks (built on first use).
    ``far_start`` (IPOPT): the variant for an initial guess that is not near the optimum
    (:data:`FAR_START_OPTIONS`); ``n_slots``: distance pairs per knot with rows (0: none), built
    with the robot ``capsules`` (indices) those pairs involve."""
    key = (robot.source, robot.ee_frame, n_blocks, solver, max_iterations, scale_jerk, far_start, n_slots, capsules)
    if key not in _CACHE:
        it = {"ipopt.max_iter": max_iterations} if solver == "ipopt" else {"fatrop.max_iter": max_iterations}
        if far_start and solver == "ipopt":
            it.update(FAR_START_OPTIONS)
        _CACHE[key] = Transcription(robot, n_blocks, DT, solver=solver, solver_options=it, scale_jerk=scale_jerk,
                                    n_slots=n_slots, capsules=capsules)
        _CACHE[key].first_use = True
    else:
        _CACHE[key].first_use = False
    return _CACHE[key]


def bucket(n: int, smallest: int = 10) -> int:
    """Smallest ``round(smallest·2^(k/2)) ≥ n`` (10, 14, 20, 28, 40, 57, 80, 113, 160, …): the
    fixed-mode problem sizes, so solvers are reused across paths; steps of √2 keep the rest
    blocks that pad a path to its size few (see :class:`_FixedProblem`)."""
    k = 0
    while round(smallest * 2 ** (k / 2)) < n:
        k += 1
    return round(smallest * 2 ** (k / 2))


def block_layout(ticks: int, ticks_per_block: int) -> tuple[int, int, int]:
    """``(size, M, needed)`` for a fixed-mode path of ``ticks`` 1 kHz ticks: the problem size
    ``size = bucket(⌈ticks / ticks_per_block⌉)`` (blocks), the block length ``M = ⌈ticks / size⌉ ≤
    ticks_per_block`` that fills it, and the ``needed = ⌈ticks / M⌉ ≤ size`` blocks the path
    takes (the last one ends with the path; the rest, if any, are at rest)."""
    size = bucket(math.ceil(ticks / ticks_per_block))
    M = math.ceil(ticks / size)
    return size, M, math.ceil(ticks / M)


def optimize_path(robot: "Robot", poses: Any, q_start: Any, times: Any = None, mode: str = FIXED, *,
                  tolerance: float = 1e-4, orientation_tolerance: float = math.radians(0.05),
                  ticks_per_block: int = 50, knots: int = 100, q_init: Any = None, solver: str = "ipopt",
                  weights: Weights = Weights(), max_iterations: int = 300, timing_margin: float = 0.01,
                  max_refinements: int = 3, suggest: bool = True, scene: "Scene | None" = None,
                  verbose: bool = True) -> OfflineResult:
    """Optimise the whole joint trajectory that follows ``poses`` (N×4×4, base frame, frame
    ``robot.ee_frame``) from rest at ``q_start`` (rad) to rest.

    ``mode="fixed"``: ``times`` (N,, s, strictly increasing) say when each pose is due;
    tracking error is minimised under every limit. ``mode="time_optimal"``: the poses are a
    geometric path; the shortest duration that keeps every 1 kHz command within
    ``tolerance`` (m) and ``orientation_tolerance`` (rad) of it is sought on a timing grid of
    ``knots`` segments, with the safe limits scaled by ``1 − timing_margin`` (see
    :func:`qpik.offline.time_optimal.optimize_time_optimal`); ``solver`` applies to fixed
    mode. ``ticks_per_block`` bounds the knot
    spacing of the tracking solve (ticks of 1 ms; the blocks are made as long as that bound
    allows while filling one of the cached problem sizes, :func:`bucket`). ``max_refinements``: re-solves after
    tightening knots where the 1 kHz samples touched a safe limit or the tolerance (fixed
    mode: up to ``COMPLIANCE_RESOLVES`` more while a safe limit is still touched). ``q_init`` (N×7, rad) seeds the joint path at the poses instead of
    the built-in IK chain; ``q_init="stream"`` (fixed mode) seeds it from
    :class:`qpik.StreamingIK` run over the path at 1 kHz (its commands at the knots, each
    polished onto the path by IK). ``solver``: "ipopt" (default) or "fatrop". ``suggest``
    (fixed mode, on by default): when the result is not ok because the timing cannot be
    followed (not because of contact), a uniformly slowed timing that fixed mode follows
    within the tolerance is put in ``result.suggested_times`` (:func:`suggested_timing`: the
    slow-down the seed needs to meet every rate limit, verified by one fixed-mode solve; None
    if none found). ``scene`` (a :class:`qpik.Scene`, both modes): obstacles kept
    ``robot.margins.scene`` away and judged by the validator; self-collision (robot with a
    collision model) is kept ``robot.margins.self_collision`` apart in either case — fixed
    mode: rows of the NLP at the knots for the pairs that come near along the seed, every
    1 kHz command checked after the solve (:mod:`qpik.offline.distance_rows`); time-optimal:
    every 1 kHz command of the joint path checked (a pair closer than its margin: ``ok=False``
    naming the command, path sample and pair), rows at the nodes of the null-space stage.

    Raises :class:`qpik.InvalidTarget` (a pose is not a proper transform),
    :class:`InvalidTiming` (times missing, not finite or not increasing),
    :class:`PathUnreachable` (IK fails along the path, or the path does not start at
    ``fk(q_start)``), ``ValueError`` for other malformed arguments. Solver failure and
    infeasibility are not raised: the result has ``ok=False`` and a message naming the
    path sample and the limit."""
    poses, q_start, times = _validated(robot, poses, q_start, times, mode, tolerance, orientation_tolerance)
    elbow_below = bool(q_start[3] < robot.q_elbow_flip)
    if mode == FIXED:
        problem = _FixedProblem(robot, poses, times, q_start, ticks_per_block, solver, max_iterations)
        problem.seed(q_init, tolerance, orientation_tolerance)
        problem.setup_distances(scene)
        problem.setup_bounds(elbow_below, tolerance, orientation_tolerance, weights)
        slowdown = problem.seed_slowdown(elbow_below)
        note = ""
        if slowdown >= CLEARLY_INFEASIBLE:
            # the seed needs this much more time: the path will be missed by far, and the tracking
            # term, weighted for misses of a tolerance, makes the NLP ill-conditioned; start lighter
            problem.params[1:, P_W_TRACK] *= RELAXED_TRACKING[0]
            note = (f"the seed's joint path needs {slowdown:.2f}x the given time to meet the rate limits: "
                    f"tracking weight x{RELAXED_TRACKING[0]:g}")
        result = problem.held_if_not_compliant(
            problem.run(tolerance, orientation_tolerance, elbow_below, max_refinements, verbose, note))
        if suggest and not result.ok and _timing_limited(result):
            result.suggested_times, note = suggested_timing(
                robot, poses, q_start, times, slowdown, tolerance=tolerance,
                orientation_tolerance=orientation_tolerance, ticks_per_block=ticks_per_block, solver=solver,
                weights=weights, max_iterations=max_iterations, max_refinements=max_refinements, scene=scene,
                q_init=None if q_init is None or isinstance(q_init, str) else q_init)
            result.message = "\n".join(m for m in (result.message, note) if m)
        return result
    # time-optimal: the joint path is fixed first, then only its timing is optimised (a 1-D
    # NLP, solved with FATROP: ``solver`` applies to fixed mode), see qpik.offline.time_optimal
    options = dict(segments=knots, tolerance=tolerance, orientation_tolerance=orientation_tolerance,
                   margin=timing_margin, max_refinements=max_refinements, max_iterations=max_iterations, verbose=verbose)
    splittable = q_init is None or np.shape(q_init) == (len(poses), 7)
    cut = pieces(poses, tolerance, orientation_tolerance) if splittable else []
    split = None
    if len(cut) > 1:  # the path turns back: timed piece by piece, at rest at each cusp (qpik.offline.cusps)
        split = _without_violations(time_in_pieces(robot, poses, q_start, cut, optimize_time_optimal, q_init, scene,
                                                   **options))
        if split.ok:
            return split
    whole = _without_violations(optimize_time_optimal(robot, poses, q_start, q_init=q_init, scene=scene, **options))
    if split is not None:  # neither is ok: the whole path's attempt is returned, the pieces' failure named
        whole.message = f"{split.message}\nso the path was timed as one path instead:\n{whole.message}"
    return whole


def _without_violations(result: OfflineResult) -> OfflineResult:
    """A time-optimal ``result`` whose commands break a necessary condition (found by random
    paths from starts next to the limits: a re-timing that never cleared its 1 kHz check,
    10.7–111 s long) without them: ``ok=False`` with no commands, as when no timing can follow
    the joint path at all — never a trajectory the robot would refuse."""
    if result.report is None or result.report.ok:
        return result
    broken = ", ".join(c.name for c in result.report.failed() if c.kind != "recommended")
    empty = np.zeros((0, 7))
    return dataclasses.replace(
        result, t=np.zeros(0), q=empty, dq=empty, ddq=empty, duration=0.0, position_deviation=np.zeros(0),
        orientation_deviation=np.zeros(0), report=None, ok=False, excess=[], path_parameter=None, pose_parameter=None,
        message=result.message + f"\nno trajectory is returned: the best one found breaks {broken}")


def suggested_timing(robot: "Robot", poses: np.ndarray, q_start: np.ndarray, times: np.ndarray, slowdown: float,
                     **fixed: Any) -> tuple[np.ndarray | None, str]:
    """Time stamps for ``poses`` that fixed mode follows within the tolerance: the given
    ``times`` slowed uniformly, ``t₀ + c (t − t₀)``. The first ``c`` is ``SUGGESTED_MARGIN ×
    max(1, slowdown, curve)``, ``slowdown`` the factor at which the seed's joint path meets every
    safe rate limit (:meth:`_FixedProblem.seed_slowdown`: velocity ∝ 1/c, acceleration ∝ 1/c²,
    jerk ∝ 1/c³), ``curve`` the one at which the timed curve itself meets the safe Cartesian
    limits (:meth:`CartesianCurve.rate_slowdown`; a 180° turn between two samples 10 ms apart
    needs 150x where the seed's joint path said 16x, and three verifying solves of 17–25 s
    paths, 145 s in all, failed); at that timing fixed mode starts next to its optimum, so the
    verifying solve is cheap (a few iterations). A candidate longer than fixed mode's
    :data:`MAX_FIXED_DURATION` is not tried. Each candidate is verified by a fixed-mode solve
    (``fixed``: its keyword arguments) and ``c`` multiplied by ``SUGGESTED_STEP`` while it
    fails, at most ``SUGGESTED_TRIES`` candidates. Returns (times or None, a line for the
    result's message)."""
    span = times[-1] - times[0]
    curve = CartesianCurve.timed(times, poses).rate_slowdown(robot.safe_cartesian_limits)
    c = SUGGESTED_MARGIN * max(1.0, slowdown, curve)
    for _ in range(SUGGESTED_TRIES):
        if c * span > MAX_FIXED_DURATION:
            return None, (f"no suggested timing: it would take at least {c:.3f}x ({c * span:.1f} s), beyond fixed "
                          f"mode's {MAX_FIXED_DURATION:g} s per call (the seed's joint path needs {slowdown:.3f}x, "
                          f"the curve itself {curve:.3f}x)")
        candidate = times[0] + c * (times - times[0])
        again = optimize_path(robot, poses, q_start, candidate, FIXED, suggest=False, verbose=False, **fixed)
        if again.ok:
            return candidate, (f"the given timing ({span:.3f} s) cannot be followed within the tolerance; "
                               f"result.suggested_times, the same timing {c:.3f}x slower ({c * span:.3f} s), can "
                               f"(verified by a fixed-mode solve; the seed's joint path needs {slowdown:.3f}x to "
                               f"meet every joint rate limit, the curve itself {curve:.3f}x the Cartesian ones)")
        c *= SUGGESTED_STEP
    return None, (f"no suggested timing: the given timing slowed up to {c / SUGGESTED_STEP:.3f}x was not followed "
                  f"within the tolerance either")


def _timing_limited(result: OfflineResult) -> bool:
    """False when a slower timing cannot help: the validator found self- or scene collision, or
    the most binding constraint is a distance row (the path itself runs into the body or an
    obstacle)."""
    names = [c.name for c in result.report.conditions]
    if any(not result.report[n].passed for n in ("self_collision", "scene_collision") if n in names):
        return False
    return not (result.active_limits and result.active_limits[0].startswith("distance"))


# ---------------------------------------------------------------------------- input checks
def _validated(robot: "Robot", poses: Any, q_start: Any, times: Any, mode: str, tol: float,
               rot_tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    if mode not in (FIXED, TIME_OPTIMAL):
        raise ValueError(f"mode must be {FIXED!r} or {TIME_OPTIMAL!r}, got {mode!r}")
    if not (tol > 0 and rot_tol > 0):
        raise ValueError("tolerance and orientation_tolerance must be positive")
    arr = np.asarray(poses, dtype=float) if not isinstance(poses, np.ndarray) else poses.astype(float)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or len(arr) < 2:
        raise ValueError(f"poses must be an N×4×4 array with N ≥ 2, got shape {arr.shape}")
    for k, T in enumerate(arr):
        try:
            validate_pose(T)
        except ValueError as exc:
            raise type(exc)(f"path sample {k}: {exc}") from None
    q0 = np.asarray(q_start, dtype=float).reshape(-1)
    if q0.shape != (7,) or not np.all(np.isfinite(q0)):
        raise ValueError(f"q_start must be 7 finite joint angles, got {q_start!r}")
    jl = robot.joint_limits
    if np.any(q0 <= jl.position_min) or np.any(q0 >= jl.position_max):
        raise ValueError(f"q_start {np.round(q0, 4).tolist()} is outside the joint position limits")
    t = None
    if mode == FIXED:
        if times is None:
            raise InvalidTiming("fixed mode needs the time stamps of the poses (times=...)")
        t = np.asarray(times, dtype=float).reshape(-1)
        if t.shape != (len(arr),):
            raise InvalidTiming(f"times has {t.size} entries for {len(arr)} poses")
        if not np.all(np.isfinite(t)):
            raise InvalidTiming("times contain NaN or infinity")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if len(bad):
            raise InvalidTiming(f"times must increase strictly: sample {bad[0] + 1} at {t[bad[0] + 1]} s "
                                f"does not come after {t[bad[0]]} s")
        if t[-1] - t[0] < MIN_FIXED_DURATION - 1e-12:
            raise InvalidTiming(f"the path lasts {t[-1] - t[0]:.6g} s; fixed mode needs at least "
                                f"{MIN_FIXED_DURATION * 1e3:g} ms (three 1 kHz ticks from rest to rest): times are in seconds")
        if t[-1] - t[0] > MAX_FIXED_DURATION:
            raise InvalidTiming(f"the path lasts {t[-1] - t[0]:.6g} s; fixed mode takes at most {MAX_FIXED_DURATION:g} s "
                                "per call (memory grows ~20 MB per second of path): times are in seconds — "
                                "split a longer path into consecutive calls")
    e = pose_error(arr[0], robot.fk(q0))
    if np.linalg.norm(e[:3]) > tol or np.linalg.norm(e[3:]) > rot_tol:
        raise PathUnreachable(f"the path does not start at fk(q_start): {np.linalg.norm(e[:3]) * 1e3:.3f} mm, "
                              f"{np.degrees(np.linalg.norm(e[3:])):.3f} deg away")
    return arr, q0, t


# ---------------------------------------------------------------------------- problems
class _Problem:
    """Knots, bounds, the solve/refine loop and the verdicts of a block-of-constant-jerk problem."""

    mode = ""

    scale_jerk = False

    def __init__(self, robot: "Robot", poses: np.ndarray, q_start: np.ndarray, n_blocks: int, solver: str,
                 max_iterations: int):
        self.robot, self.poses, self.q_start = robot, poses, q_start
        self.tr = transcription(robot, n_blocks, solver, max_iterations, self.scale_jerk)
        self.max_iterations, self.far_start, self.n_slots = max_iterations, False, 0
        self.capsules: tuple[int, ...] = ()  # the robot capsules the distance rows are built with
        self.solver_name = solver
        self.K = n_blocks
        self.distance: DistanceModel | None = None  # pairs kept apart (setup_distances)
        self.scene: "Scene | None" = None
        self.slot_pair = np.full((n_blocks + 1, 0), -1)  # pair index of each knot's slot (-1: inactive)
        self.distance_short: list[tuple[int, int, float]] = []  # (command, pair, distance) below the margin
        self.seed_too_close = False
        self.build_time = self.tr.build_time if self.tr.first_use else 0.0
        self.refs = np.empty((n_blocks + 1, 4, 4))  # reference pose at each knot
        self.sample_of_knot = np.zeros(n_blocks + 1, dtype=int)  # nearest path sample of each knot
        self.active_blocks = n_blocks

    # -- seed
    def seed(self, q_init: Any, tol: float, rot_tol: float) -> None:
        lower, upper = seed_bounds(self.robot, self.q_start)
        if isinstance(q_init, str):
            if q_init != "stream":
                raise ValueError(f"q_init must be an N×7 array, None or 'stream', got {q_init!r}")
            # the streaming controller's commands at the knot ticks, each polished onto the path
            # by IK (its own start): the stream's redundancy resolution, on the path at the knots
            ticks = np.cumsum(self.block_ticks)
            commands = stream_commands(self.robot, self.curve, self.q_start, int(ticks[-1]), DT)
            knots = np.vstack([self.q_start[None], commands[ticks - 1]])
            self.q_seed = ik_chain(self.robot, self.refs, self.q_start, lower, upper, min(tol, rot_tol) * 1e-3,
                                   seeds=knots)
        elif q_init is not None:
            qi = np.asarray(q_init, dtype=float)
            if qi.shape != (len(self.poses), 7) or not np.all(np.isfinite(qi)):
                raise ValueError(f"q_init must be {len(self.poses)}×7 finite joint angles, got shape {qi.shape}")
            self.q_seed = np.array([qi[i] for i in self.sample_of_knot])
        else:
            self.q_seed = ik_chain(self.robot, self.refs, self.q_start, lower, upper, min(tol, rot_tol) * 1e-3)
        self.q_seed[0] = self.q_start

    # -- distances
    def retranscribe(self) -> None:
        """Switch to the cached NLP variant for the current ``far_start`` and ``n_slots``."""
        self.tr = transcription(self.robot, self.K, self.solver_name, self.max_iterations, self.scale_jerk,
                                self.far_start and self.solver_name == "ipopt", self.n_slots,
                                self.capsules if self.n_slots else ())
        self.build_time += self.tr.build_time if self.tr.first_use else 0.0

    def setup_distances(self, scene: "Scene | None") -> None:
        """The pairs to keep apart (:class:`DistanceModel`) and the slot table along the seed:
        at each knot ``k ≥ 1`` the ``SLOTS`` nearest pairs whose seed distance at knots
        ``k−1…k+1`` is below their margin + ``NEAR``. With any, the NLP variant with distance
        rows is used."""
        self.scene = scene
        self.distance = DistanceModel.build(self.robot, scene)
        if self.distance is None or not self.distance.pairs:
            return
        d = self.distance.distances(self.q_seed)  # (K+1, P)
        near = np.minimum(d, np.minimum(np.vstack([d[1:], d[-1:]]), np.vstack([d[:1], d[:-1]])))
        near = near - self.distance.margins()[None]
        self.slot_pair = np.full((self.K + 1, SLOTS), -1)
        for k in range(1, self.K + 1):
            order = [int(i) for i in np.argsort(near[k]) if near[k, i] < NEAR][:SLOTS]
            self.slot_pair[k, :len(order)] = order
        self.slot_extra = np.zeros((self.K + 1, SLOTS))
        # a seed closer than a margin starts outside the distance rows: the far-start solver variant
        self.seed_too_close = bool(np.any(d[1:] < self.distance.margins()[None]))
        if np.any(self.slot_pair >= 0):
            self.enable_slots()

    def enable_slots(self) -> bool:
        """Use the NLP variant with ``SLOTS`` distance pairs per knot, built with the capsules of
        the pairs in the slot table. Returns True when the variant changed."""
        if self.slot_pair.shape[1] == 0:
            self.slot_pair = np.full((self.K + 1, SLOTS), -1)
            self.slot_extra = np.zeros((self.K + 1, SLOTS))
        needed = self.distance.capsules(self.slot_pair)
        if self.n_slots and set(needed) <= set(self.capsules):
            return False
        self.n_slots, self.capsules = SLOTS, tuple(sorted(set(needed) | set(self.capsules)))
        self.retranscribe()
        return True

    def fill_slots(self, q_knots: np.ndarray) -> None:
        """Slot parameters at every knot from the configurations ``q_knots`` ((K+1)×7): the
        pair's normal at that configuration and its offset (margin + tightening)."""
        if not self.n_slots:
            return
        C = len(self.capsules)
        width = (self.tr.n_params - NP) // SLOTS
        for k in range(self.K + 1):
            for s_ in range(SLOTS):
                i = int(self.slot_pair[k, s_])
                block = slice(NP + s_ * width, NP + (s_ + 1) * width)
                self.params[k, block] = (DistanceModel.inactive(C) if i < 0 else self.distance.slot(
                    i, q_knots[k], float(self.slot_extra[k, s_]), self.capsules))

    def check_distances(self, q: np.ndarray) -> list[tuple[int, int, float]]:
        """Commands (N×7) closer than their margin by more than ``DISTANCE_SLACK``: (command,
        pair, distance (m)), the worst per pair and block."""
        if self.distance is None or not self.distance.pairs:
            return []
        d = self.distance.distances(q)
        short = d < self.distance.margins()[None] - DISTANCE_SLACK
        found: dict[tuple[int, int], tuple[int, int, float]] = {}
        for k, i in zip(*np.nonzero(short)):
            key = (int(self.block_of_tick([k])[0]), int(i))
            if key not in found or d[k, i] < found[key][2]:
                found[key] = (int(k), int(i), float(d[k, i]))
        return sorted(found.values())

    def tighten_distances(self) -> bool:
        """Give each pair found below its margin a slot at the knots around the command (the
        farthest slot there is replaced when all are taken) and raise its offset by twice the
        shortfall + ``TIGHTEN_MIN``. Returns True when the NLP variant changed (multipliers of
        the previous solve do not fit it)."""
        for tick, i, dist in self.distance_short:
            n = int(self.block_of_tick([tick])[0])
            for k in (n, n + 1):
                if not 0 < k <= self.K:
                    continue
                row = self.slot_pair[k]
                if i in row:
                    s_ = int(np.flatnonzero(row == i)[0])
                elif np.any(row < 0):
                    s_ = int(np.flatnonzero(row < 0)[0])
                    self.slot_extra[k, s_] = 0.0
                else:
                    s_ = SLOTS - 1  # the slots are filled nearest first: the last is the farthest
                    self.slot_extra[k, s_] = 0.0
                row[s_] = i
                self.slot_extra[k, s_] += 2.0 * (self.distance.pairs[i].margin - dist) + TIGHTEN_MIN
        return self.enable_slots()

    # -- bounds and parameters
    def setup_bounds(self, elbow_below: bool, tol: float, rot_tol: float, weights: Weights) -> None:
        robot, K = self.robot, self.K
        caps = joint_limit_table(robot)
        qlo, qhi = seed_bounds(robot, self.q_start)  # elbow side: q_start's, as elbow_below
        x_lo = np.concatenate([qlo, -caps["velocity"], -caps["acceleration"]])
        x_hi = np.concatenate([qhi, caps["velocity"], caps["acceleration"]])
        self.X_lo = np.tile(x_lo, (K + 1, 1))
        self.X_hi = np.tile(x_hi, (K + 1, 1))
        self.X_lo[0] = self.X_hi[0] = np.concatenate([self.q_start, np.zeros(14)])
        self.U_lo = np.tile(np.concatenate([-caps["jerk"], [1.0]]), (K, 1))
        self.U_hi = np.tile(np.concatenate([caps["jerk"], [1.0]]), (K, 1))
        self.params = np.zeros((K + 1, self.tr.n_params))
        self.params[:, P_REF_POS] = self.refs[:, :3, 3]
        self.params[:, P_REF_ROT] = self.refs[:, :3, :3].transpose(0, 2, 1).reshape(K + 1, 9)  # column-major
        self.params[:, P_POSTURE] = self.q_seed
        self.G_lo = np.zeros((K, NX + self.tr.n_path))
        self.G_hi = np.zeros((K, NX + self.tr.n_path))
        self.G_hi[:, NX:] = np.inf  # velocity and distance rows: ≥ 0
        self.fill_slots(self.q_seed)
        self.weights = np.array([weights.posture, weights.jerk])

    def initial_guess(self, block_ticks: np.ndarray) -> np.ndarray:
        """A dynamically consistent start: the block dynamics simulated with a feedback
        ``jerk = jerk_ff + ω³ (q_ref − q) + 3ω² (dq_ref − dq) + 3ω (ddq_ref − ddq)`` (triple
        pole at −ω, ω = 1/(3h)) tracking the seed and its finite differences over the knot
        times, jerk clipped to its bounds; so IPOPT starts with almost closed dynamics gaps."""
        ticks = np.asarray(block_ticks, dtype=float)
        h = ticks * DT
        t = np.concatenate([[0.0], np.cumsum(h)])
        ref_q = self.q_seed
        ref_dq = np.gradient(ref_q, t, axis=0)
        ref_ddq = np.gradient(ref_dq, t, axis=0)
        ref_dq[0] = ref_ddq[0] = 0.0
        ref_dq[self.active_blocks:] = ref_ddq[self.active_blocks:] = 0.0
        X = np.empty((self.K + 1, NX))
        U = np.empty((self.K, NU))
        x = np.concatenate([self.q_start, np.zeros(14)])
        X[0] = x
        for n in range(self.K):
            w = 1.0 / (3.0 * h[n])
            jff = (ref_ddq[n + 1] - ref_ddq[n]) / h[n]
            jerk = jff + w**3 * (ref_q[n] - x[:7]) + 3 * w**2 * (ref_dq[n] - x[7:14]) + 3 * w * (ref_ddq[n] - x[14:])
            jerk = np.clip(jerk, self.U_lo[n, :7], self.U_hi[n, :7])
            x = np.concatenate(advance(x[:7], x[7:14], x[14:], jerk, DT, ticks[n]))
            X[n + 1] = x
            U[n] = np.concatenate([jerk, [ticks[n]]])
        return self.tr.pack(X, U)

    def solve(self, w0: np.ndarray, verbose: bool, label: str, warm: dict[str, Any] | None = None) -> dict[str, Any]:
        """Solve from ``w0``, clipped to the variable bounds (IPOPT pushes it inside them anyway;
        the feedback-simulated guess can overshoot a joint's range, where the rows are evaluated
        for nothing); ``warm``: a previous solution of this problem whose multipliers start the solve."""
        lbx = self.tr.pack(self.X_lo, self.U_lo)
        ubx = self.tr.pack(self.X_hi, self.U_hi)
        w0 = np.clip(w0, lbx, ubx)
        lbg = self.tr.pack_g(self.G_lo)
        ubg = self.tr.pack_g(self.G_hi)
        lam = (warm["lam_x"], warm["lam_g"]) if warm is not None else (None, None)
        return self.tr.solve(w0, self.params, self.weights, lbx, ubx, lbg, ubg, verbose=verbose, label=label,
                             lam_x0=lam[0], lam_g0=lam[1])

    # -- verdicts
    def deviations(self, q: np.ndarray, fk: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def block_of_tick(self, ticks: np.ndarray) -> np.ndarray:
        """Block index (0-based) that produced command ``k`` for each k in ``ticks``."""
        ends = np.cumsum(self.block_ticks)
        return np.minimum(np.searchsorted(ends, np.asarray(ticks) + 1, side="left"), self.K - 1)

    def tighten(self, excess: list[Excess], dev_p: np.ndarray, dev_r: np.ndarray, tol: float, rot_tol: float,
                q: np.ndarray, dq: np.ndarray, hopeless: bool = False) -> bool:
        """Tighten the knots next to every tick that exceeded a safe limit or the tolerance.
        ``hopeless``: the path is missed by more than ``CLOSE_MISS`` tolerances anyway (a timing
        the limits cannot follow), so a Cartesian excess tightens ``CARTESIAN_REACH_HOPELESS``
        blocks either side, by ``CARTESIAN_FACTOR_HOPELESS`` instead of 0.9 (measured, Panda 2 s
        figure-eight: compliant after 4 instead of 5 solves, 84 instead of 52 mm off). Returns
        False when nothing could be tightened."""
        changed = False
        worst: dict[tuple, Excess] = {}  # one tightening per block, condition and joint: the worst tick
        for e in excess:
            key = (int(self.block_of_tick([e.tick])[0]), e.condition, e.joint)
            if key not in worst or e.ratio > worst[key].ratio:
                worst[key] = e
        for (n, _, _), e in worst.items():
            knots = [k for k in (n, n + 1) if 0 < k <= self.K]
            amount = 2.0 * (e.value - e.limit) + 1e-4
            if e.condition == "joint velocity":
                for k in [k for k in (n - 1, n, n + 1, n + 2) if 0 < k <= self.K]:
                    self.params[k, P_DELTA][e.joint - 1] += amount
                changed = True
            elif e.condition == "joint position":
                j = e.joint - 1
                for k in knots:
                    if q[e.tick, j] > 0.5 * (self.X_lo[k, j] + self.X_hi[k, j]):
                        self.X_hi[k, j] -= amount
                    else:
                        self.X_lo[k, j] += amount
                changed = True
            elif e.condition.startswith("Cartesian"):
                reach = CARTESIAN_REACH_HOPELESS if hopeless else 1
                factor = (CARTESIAN_FACTOR_HOPELESS if hopeless else 0.9) * e.limit / e.value
                blocks = [b for b in range(n - reach, n + reach + 1) if 0 <= b < self.K]
                for b in blocks:
                    if "jerk" in e.condition:
                        self.U_lo[b, :7] *= factor
                        self.U_hi[b, :7] *= factor
                    elif "acceleration" in e.condition:
                        self.X_lo[b + 1, 14:21] *= factor
                        self.X_hi[b + 1, 14:21] *= factor
                    else:
                        self.params[b + 1, P_DELTA] += (1 - factor) * np.abs(dq[e.tick])
                changed = True
        changed |= self.tighten_tracking(dev_p, dev_r, tol, rot_tol)
        return changed

    def tighten_tracking(self, dev_p: np.ndarray, dev_r: np.ndarray, tol: float, rot_tol: float) -> bool:
        raise NotImplementedError

    def finish(self, sol: dict[str, Any], tol: float, rot_tol: float, elbow_below: bool, solve_time: float,
               iterations: int, solves: int, extra_message: str = "") -> OfflineResult:
        _, U = self.tr.unpack(sol["x"])
        a = self.active_blocks  # the rest tail after it (fixed mode, padded problem) is left out
        q = reconstruct(self.q_start, U[:a, :7], self.block_ticks[:a], DT)
        dq, ddq, _ = differences(self.q_start, q, DT)
        fk = self.robot.kinematics.fk_many(np.vstack([self.q_start[None], q]), self.robot.ee_frame)
        dev_p, dev_r = self.deviations(q, (fk[0][1:], fk[1][1:]))
        excess = check_safe(self.robot, self.q_start, q, DT, elbow_below, fk)
        self.distance_short = self.check_distances(q)
        report = check_trajectory(self.robot, q, self.q_start, scene=self.scene)
        within = bool(dev_p.max() <= tol and dev_r.max() <= rot_tol)
        report_ok = bool(report.ok)
        ok = bool(sol["success"] and report_ok and within)
        active = self.active_limits(sol)
        msgs = [extra_message] if extra_message else []
        if not sol["success"]:
            msgs.append(f"solver did not succeed ({sol['status']}); most binding: " + "; ".join(active[:3]))
        if not within:
            k = int(np.argmax(dev_p / tol + dev_r / rot_tol))
            n = int(self.block_of_tick([k])[0])
            msgs.append(f"path deviation exceeds the tolerance (worst at command {k}, t = {(k + 1) * DT:.3f} s, "
                        f"near path sample {self.sample_of_knot[min(n + 1, self.K)]}); exact tracking is limited by: "
                        + "; ".join(active[:3]))
        if self.distance_short:
            tick, i, dist = min(self.distance_short, key=lambda x: x[2] - self.distance.pairs[x[1]].margin)
            sample = self.sample_of_knot[min(int(self.block_of_tick([tick])[0]) + 1, self.K)]
            msgs.append("distance margin not kept between knots: " + self.distance.shortfall_text(tick, i, dist, sample))
        if not report_ok:
            from qpik.collision import contact_message

            contact = contact_message(report, lambda k: self.sample_of_knot[min(int(self.block_of_tick([k])[0]) + 1,
                                                                               self.K)])
            msgs += [contact] if contact else []
            msgs.append(f"validator found violations: {report}")
        return OfflineResult(
            mode=self.mode, t=DT * np.arange(1, len(q) + 1), q=q, dq=dq, ddq=ddq, q_start=self.q_start,
            duration=len(q) * DT, position_deviation=dev_p, orientation_deviation=dev_r, tolerance=(tol, rot_tol),
            solver=self.tr.solver_name, status=sol["status"], success=sol["success"], iterations=iterations,
            build_time=self.build_time, solve_time=solve_time, report=report, ok=ok, message="\n".join(msgs),
            active_limits=active, excess=excess, solves=solves, blocks=a, ticks_per_block=int(self.block_ticks[0]))

    def held_if_not_compliant(self, result: OfflineResult) -> OfflineResult:
        """``result``, or — when its commands break a necessary condition (a failed solve's last
        iterate: IPOPT reported the NLP infeasible) — the same result holding ``q_start`` at rest
        for its duration instead: ``ok=False`` either way, but what comes back is always
        something the robot accepts (fixed mode's promise for timings it cannot follow)."""
        if result.report.ok:
            return result
        q = np.repeat(self.q_start[None], len(result.q), axis=0)
        fk = self.robot.kinematics.fk_many(q, self.robot.ee_frame)
        dev_p, dev_r = self.deviations(q, fk)
        report = check_trajectory(self.robot, q, self.q_start, scene=self.scene)
        broken = ", ".join(c.name for c in result.report.failed() if c.kind != "recommended")
        note = (f"no compliant trajectory was found (the last iterate breaks {broken}): the result holds q_start "
                f"at rest for the path's duration instead" + ("" if report.ok else f"; even that: {report}"))
        return dataclasses.replace(result, q=q, dq=np.zeros_like(q), ddq=np.zeros_like(q), position_deviation=dev_p,
                                   orientation_deviation=dev_r, report=report, ok=False, excess=[],
                                   message="\n".join(m for m in (result.message, note) if m))

    def active_limits(self, sol: dict[str, Any], count: int = 5) -> list[str]:
        """The constraints with the largest multipliers, named with their time and path sample."""
        K = self.K
        lam_x = np.abs(sol["lam_x"][: (NX + NU) * K].reshape(K, NX + NU))
        fixed = np.hstack([self.X_lo[:-1], self.U_lo]) == np.hstack([self.X_hi[:-1], self.U_hi])
        lam_x[fixed] = 0.0  # start state, rest tail and given block lengths are not limits
        stage_g = sol["lam_g"][: (NX + self.tr.n_path) * K].reshape(K, NX + self.tr.n_path)  # of the scaled rows
        lam_v = np.abs(stage_g[:, NX:NX + N_VEL]).reshape(K, N_VEL // 7, 7).max(axis=1)
        groups = [("joint position", lam_x[:, 0:7]), ("joint velocity (elbow/joint cap)", lam_x[:, 7:14]),
                  ("joint acceleration", lam_x[:, 14:21]), ("joint jerk", lam_x[:, 21:28]),
                  ("joint velocity", lam_v)]
        rows = []
        times = np.concatenate([[0.0], np.cumsum(self.block_ticks) * DT])
        for name, lam in groups:
            if lam.size == 0:
                continue
            for joint in range(lam.shape[1]):
                n = int(np.argmax(lam[:, joint]))
                if lam[n, joint] > 1e-6:
                    rows.append((float(lam[n, joint]), name, joint + 1, n))
        out = [(lam, f"{name} joint {j} (multiplier {lam:.3g}) at knot {n}, t = {times[n]:.3f} s, "
                     f"path sample {self.sample_of_knot[n]}") for lam, name, j, n in rows]
        if self.n_slots:  # distance rows: one entry per pair, at its knot of largest multiplier
            lam_d = np.abs(stage_g[:, NX + N_VEL:]).reshape(K, self.n_slots, -1).max(axis=2)
            best: dict[int, tuple[float, int]] = {}
            for n, s_ in zip(*np.nonzero(lam_d > 1e-6)):
                i = int(self.slot_pair[n, s_])
                if i >= 0 and (i not in best or lam_d[n, s_] > best[i][0]):
                    best[i] = (float(lam_d[n, s_]), int(n))
            for i, (lam, n) in best.items():
                pair = self.distance.pairs[i]
                out.append((lam, f"distance {pair.name[0]}-{pair.name[1]} (multiplier {lam:.3g}) at knot {n}, "
                                 f"t = {times[n]:.3f} s, path sample {self.sample_of_knot[n]}"))
        out.sort(key=lambda x: -x[0])
        return [text for _, text in out[:count]]


class _FixedProblem(_Problem):
    mode = FIXED
    scale_jerk = True  # jerk / jerk_max as the solver's variable: no inertia correction (measured)

    def __init__(self, robot, poses, times, q_start, ticks_per_block, solver, max_iterations):
        if ticks_per_block < 1:
            raise ValueError("ticks_per_block must be ≥ 1")
        self.times = times - times[0]
        total = max(1, math.ceil(self.times[-1] / DT - 1e-9))  # whole ticks covering the path
        size, self.M, needed = block_layout(total, int(ticks_per_block))
        super().__init__(robot, poses, q_start, size, solver, max_iterations)
        self.active_blocks = needed
        self.block_ticks = np.full(self.K, self.M)
        self.block_ticks[needed - 1] = total - (needed - 1) * self.M  # the last block ends with the path
        knot_t = np.concatenate([[0.0], np.cumsum(self.block_ticks)]) * DT
        self.curve = CartesianCurve.timed(self.times, poses)  # the pose due at each time (C², see curve.py)
        self.refs = self.curve(knot_t)
        self.sample_of_knot = np.clip(np.searchsorted(self.times, knot_t), 0, len(poses) - 1)

    def setup_bounds(self, elbow_below, tol, rot_tol, weights):
        super().setup_bounds(elbow_below, tol, rot_tol, weights)
        self.U_lo[:, 7] = self.U_hi[:, 7] = self.block_ticks
        a = self.active_blocks
        self.X_lo[a:, 7:21] = self.X_hi[a:, 7:21] = 0.0  # at rest from the end of the path
        self.U_lo[a:, :7] = self.U_hi[a:, :7] = 0.0
        self.params[1:, P_W_TRACK] = weights.tracking

    def initial_guess(self, block_ticks: np.ndarray) -> np.ndarray:
        """The block jerks whose reconstruction passes through the seed at every knot, from
        rest to rest (:func:`qpik.offline.integration.fit_jerks`): dynamically consistent and
        on the path at the knots, so IPOPT starts next to the optimum. When those jerks or
        the knot states exceed their bounds (a timing the limits cannot follow) the feedback
        simulation of :meth:`_Problem.initial_guess` is used instead (measured on the FR3 4 s
        figure-eight, joint 4 at 115 % of its acceleration bound in the fit: 119 iterations in
        the first solve instead of 241)."""
        a = self.active_blocks
        jerks, states = fit_jerks(self.q_start, self.q_seed[:a + 1], block_ticks[:a], DT)
        rounding = 1e-9  # the fit's end state is at rest to rounding, its bounds exactly
        outside = (self.seed_too_close or np.any(jerks < self.U_lo[:a, :7]) or np.any(jerks > self.U_hi[:a, :7])
                   or np.any(states < self.X_lo[:a + 1] - rounding) or np.any(states > self.X_hi[:a + 1] + rounding))
        if outside:
            if self.tr.solver_name == "ipopt" and not self.far_start:  # switch to the far-start variant
                self.far_start = True
                self.retranscribe()
            return super().initial_guess(block_ticks)
        X = np.repeat(states[-1:], self.K + 1, axis=0)
        X[:a + 1] = states
        U = np.zeros((self.K, NU))
        U[:a, :7] = jerks
        U[:, 7] = block_ticks
        return self.tr.pack(X, U)

    def seed_slowdown(self, elbow_below: bool) -> float:
        """The uniform slow-down ``c ≥ 1`` at which the seed's joint path meets every safe rate
        limit: the jerks that pass through the seed at the knots from rest to rest
        (:func:`fit_jerks`), reconstructed at 1 kHz and checked tick by tick
        (:func:`check_safe`); ``c = max(1, max over exceeded ticks of (value / limit)^(1/order))``
        with order 1 for velocity, 2 acceleration, 3 jerk (joint and Cartesian): the same joint
        path at ``q(t/c)`` has velocity / c, acceleration / c², jerk / c³, and the FR3's
        position-dependent velocity bounds are the same along it. Position and elbow-side
        excesses do not depend on the timing and are left out."""
        a = self.active_blocks
        jerks, _ = fit_jerks(self.q_start, self.q_seed[:a + 1], self.block_ticks[:a], DT)
        q = reconstruct(self.q_start, jerks, self.block_ticks[:a], DT)
        c = 1.0
        for e in check_safe(self.robot, self.q_start, q, DT, elbow_below):
            order = next((o for word, o in RATE_ORDER.items() if e.condition.endswith(word)), None)
            if order is not None and e.limit > 0:
                c = max(c, (e.value / e.limit) ** (1.0 / order))
        return c

    def deviations(self, q: np.ndarray, fk: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) and rotation angle (rad) of each command's pose ``fk = (positions,
        rotations)`` of ``q`` from the pose due at its time (on the C² curve through the timed poses)."""
        due = self.curve(DT * np.arange(1, len(q) + 1))
        pos, rot = fk
        dp = np.linalg.norm(due[:, :3, 3] - pos, axis=1)
        dr = np.linalg.norm(rotation_logs(rot, np.ascontiguousarray(due[:, :3, :3])), axis=1)
        return dp, dr

    def tighten_tracking(self, dev_p, dev_r, tol, rot_tol):
        bad = np.flatnonzero((dev_p > tol) | (dev_r > rot_tol))
        if not len(bad):
            return False
        blocks = np.unique(self.block_of_tick(bad))
        self.params[np.clip(np.concatenate([blocks, blocks + 1]), 1, self.K), P_W_TRACK] *= 10.0
        return True

    def run(self, tol: float, rot_tol: float, elbow_below: bool, max_refinements: int, verbose: bool,
            note: str = "") -> OfflineResult:
        """Solve, check every tick, tighten and re-solve (at most ``max_refinements`` times, and
        up to ``COMPLIANCE_RESOLVES`` more while a safe limit is still exceeded between knots)."""
        w0 = self.initial_guess(self.block_ticks)
        total_time, total_iter, solves, relaxed = 0.0, 0, 0, 0
        best: OfflineResult | None = None
        warm: dict[str, Any] | None = None  # the solution a refinement re-solve starts from
        while True:
            sol = self.solve(w0, verbose, "qpik optimize (fixed)", warm)
            total_time += sol["time"]
            total_iter += sol["iterations"]
            solves += 1
            result = self.finish(sol, tol, rot_tol, elbow_below, total_time, total_iter, solves, note)
            if not sol["success"] and best is None and relaxed < len(RELAXED_TRACKING):
                # a timing the limits cannot follow makes the tracking term ill-conditioned: re-solve
                # from the last iterate with a lighter tracking weight (a better-posed trade-off)
                factor = RELAXED_TRACKING[relaxed]
                relaxed += 1
                self.params[1:, P_W_TRACK] *= factor
                note = (note + "\n" if note else "") + (f"solve {solves}: {sol['status']} after {sol['iterations']} "
                                                         f"iterations; re-solved with the tracking weight x{factor:g}")
                w0 = sol["x"]
                continue
            if not sol["success"]:  # a refinement re-solve failed: keep the last solved result
                return best if best is not None else result
            best = result
            unsafe = bool(result.excess or self.distance_short)
            if solves > max_refinements + (COMPLIANCE_RESOLVES if unsafe else 0):
                return result
            # tracking misses are worth a re-solve (tracking weights raised where missed) when no
            # limit is active or the miss is within CLOSE_MISS of the tolerance (FR3 4 s figure-eight:
            # 0.114 mm after the first solve, 0.046 mm after the re-solves); a larger miss with an
            # active limit is the honest best trade-off and the result says which limit
            miss = max(result.max_position_deviation / tol, result.max_orientation_deviation / rot_tol)
            needs = unsafe or (miss > 1 and (not result.active_limits or miss < CLOSE_MISS))
            switched = bool(self.distance_short) and self.tighten_distances()
            changed = self.tighten(result.excess, result.position_deviation, result.orientation_deviation, tol,
                                   rot_tol, result.q, result.dq, hopeless=miss >= CLOSE_MISS)
            changed = changed or bool(self.distance_short)
            if not needs or not changed:
                return result
            if self.n_slots:  # normals at the last solution: the projection bound is tightest there
                X, _ = self.tr.unpack(sol["x"])
                if switched:
                    self.params = np.hstack([self.params[:, :NP], np.zeros((self.K + 1, self.tr.n_params - NP))])
                    self.G_lo = np.zeros((self.K, NX + self.tr.n_path))
                    self.G_hi = np.zeros((self.K, NX + self.tr.n_path))
                    self.G_hi[:, NX:] = np.inf
                self.fill_slots(X[:, :7])
            w0, warm = sol["x"], (None if switched else sol)
