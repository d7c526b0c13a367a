"""Paths that turn back: cut at their cusps, each piece timed from rest to rest.

A geometric path whose samples go back the way they came (a shuttle, a back-and-forth
wipe) has *cusps*: parameter values u* where the C² curve through the samples (chord-length
parameter u, :class:`qpik.offline.curve.CartesianCurve`) has zero speed — position and
orientation turning back together. In the length parameter s the path has a corner there
(q′(s) flips sign), so the arm must be at rest at u*. One timing NLP over the whole path
would have to place a stop at an unknown s inside one of its segments; measured on
``x = 0.1 m · sin(2π·3·k/N)`` from the FR3's home pose (6 cusps), it found no timing
(``SOLVER_RET_UNKNOWN``, ``ok=False``, N = 100 or 300), and with two cusps it took 2.09 s.

So the path is cut at each cusp: each piece is the sub-arc of the whole curve up to the cusp
pose ``curve(u*)`` (and the next piece starts there), resampled densely (:func:`pieces`),
timed by time-optimal mode from rest to rest; the next piece starts from the last command. Detection:
on the curve's dense grid, the chord vectors ``c_k = (Δp, ℓ_rot Δr)`` of consecutive points
(r: the unwrapped rotation vector; ℓ_rot: :data:`qpik.offline.curve.ROTATION_LENGTH`) point
more than 90° apart (``c_k · c_{k+1} < 0``): a smooth curve of nonzero speed turns that much
within one dense step only around a radius below ~the step, i.e. at a cusp to within the
tolerance. u* is where the speed ``|(p′, ℓ_rot r′)|`` is smallest on those two steps. A cusp
that would leave a piece within the tolerance of its own start (a sub-tolerance wiggle) is
not cut.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from qpik.offline.curve import MAX_DENSE, MIN_DENSE, ROTATION_LENGTH, GeometricCurve, chord_parameter, pose_spread
from qpik.offline.result import OfflineResult

if TYPE_CHECKING:
    from qpik.robot import Robot

REFINE = 201  # points on which u* is located within the two dense steps around a cusp
PIECE_SAMPLES_PER_INPUT = 4  # poses of the whole curve per input sample a piece spans (+ PIECE_SAMPLES_EXTRA)
PIECE_SAMPLES_EXTRA = 8
MAX_PIECE_SAMPLES = 4000


def cusp_parameters(curve: GeometricCurve, rotation_length: float = ROTATION_LENGTH) -> list[float]:
    """The chord parameters u* of the cusps of ``curve`` (module doc), increasing."""
    c = curve.curve
    weight = np.array([1.0, 1.0, 1.0, rotation_length, rotation_length, rotation_length])
    u = np.linspace(*c.span, min(MAX_DENSE, max(MIN_DENSE, 8 * len(c.u))) + 1)  # 8 steps per sample interval
    chord = np.diff(c.coordinates(u) * weight, axis=0)
    turning = np.flatnonzero(np.einsum("ij,ij->i", chord[:-1], chord[1:]) < 0.0)
    out: list[float] = []
    for k in turning:
        fine = np.linspace(u[k], u[k + 2], REFINE)
        speed = np.linalg.norm(c.coordinates(fine, derivative=1) * weight, axis=1)
        at = float(fine[np.argmin(speed)])
        if not out or at > out[-1]:
            out.append(at)
    return out


def pieces(poses: np.ndarray, tolerance: float, orientation_tolerance: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """The path cut at its cusps: [(poses of the piece (M×4×4), index of the input pose nearest
    to each row (M,))]; one piece (the input) when there is no cusp.

    A piece is the sub-arc of the whole curve between two cusps (or an end), sampled at
    ``PIECE_SAMPLES_PER_INPUT`` × (input samples it spans) + ``PIECE_SAMPLES_EXTRA`` values
    evenly spaced in the whole curve's chord parameter, its first and last poses exactly the
    input's ends and the cusp poses. (The input samples themselves were the piece's poses up to
    the twelfth session: near a cusp a random sampling clusters them — the path slows to rest
    there — and the piece's own spline through a near-duplicate pair and the cusp pose curled,
    two spurious cusps 0.0001 of the piece from its end, 0.13 mm off at 3201 joint-path
    samples, ok=False.)"""
    curve = GeometricCurve(poses)
    cuts = cusp_parameters(curve)
    if not cuts:
        return [(poses, np.arange(len(poses)))]
    u = chord_parameter(poses, ROTATION_LENGTH)
    ends = [float(u[0])] + cuts + [float(u[-1])]
    out: list[tuple[np.ndarray, np.ndarray]] = []
    start = ends[0]
    for n, end in enumerate(ends[1:]):
        last = n == len(ends) - 2
        spanned = int(np.count_nonzero((u > start) & (u < end)))
        m = min(MAX_PIECE_SAMPLES, PIECE_SAMPLES_PER_INPUT * spanned + PIECE_SAMPLES_EXTRA)
        grid = np.linspace(start, end, m + 1)
        rows = curve.curve(grid)
        if start == ends[0]:
            rows[0] = poses[0]
        if last:
            rows[-1] = poses[-1]
        elif not _moves(rows, tolerance, orientation_tolerance):
            continue  # a sub-tolerance piece: not cut here
        after = np.clip(np.searchsorted(u, grid), 1, len(poses) - 1)
        index = np.where(u[after] - grid < grid - u[after - 1], after, after - 1)
        out.append((rows, index))
        start = end
    if len(out) > 1 and not _moves(out[-1][0], tolerance, orientation_tolerance):
        last_piece = out.pop()  # a sub-tolerance tail joins the piece before it
        out[-1] = (np.concatenate([out[-1][0], last_piece[0][1:]]), np.concatenate([out[-1][1], last_piece[1][1:]]))
    return out


def _moves(poses: np.ndarray, tolerance: float, orientation_tolerance: float) -> bool:
    """Some pose is further than the tolerance (m, rad) from the first."""
    position, angle = pose_spread(poses)
    return position > tolerance or angle > orientation_tolerance


def time_in_pieces(robot: "Robot", poses: np.ndarray, q_start: np.ndarray, cut: list[tuple[np.ndarray, np.ndarray]],
                   optimise: Callable[..., OfflineResult], q_init: Any, scene: Any, **options: Any) -> OfflineResult:
    """Each piece of ``cut`` (:func:`pieces`) timed by ``optimise`` (time-optimal mode's
    single-path optimiser, ``options`` its keyword arguments) from the previous piece's last
    command, and the commands concatenated into one result; the validator (with ``scene``)
    judges the whole. A piece that fails ends the attempt: its result's message says which."""
    from qpik.check import check_trajectory
    from qpik.offline.integration import differences

    results: list[OfflineResult] = []
    q_from = q_start
    for n, (piece, index) in enumerate(cut):
        init = None if q_init is None else np.asarray(q_init, dtype=float)[index]
        result = optimise(robot, piece, q_from, q_init=init, scene=scene, **options)
        results.append(result)
        if not result.ok or len(result.q) == 0:
            break
        q_from = result.q[-1]
    q = np.concatenate([r.q for r in results]) if results else np.zeros((0, 7))
    whole = len(results) == len(cut) and all(r.ok for r in results)
    dt = results[0].t[0] if len(results[0].t) else 1e-3
    header = (f"the path turns back at {len(cut) - 1} cusp(s): cut there into {len(cut)} pieces, each timed "
              f"from rest to rest (qpik.offline.cusps)")
    lines = [header] + [f"piece {n + 1} ({len(p)} poses): " + ("ok" if r.ok else "NOT ok") + f", {r.duration:.3f} s\n"
                        + "\n".join("  " + m for m in r.message.splitlines())
                        for n, (r, (p, _)) in enumerate(zip(results, cut))]
    if not whole:
        lines.append(f"piece {len(results)} of {len(cut)} failed: no trajectory for the whole path")
        last = results[-1]
        empty = np.zeros((0, 7))
        return dataclasses.replace(last, t=np.zeros(0), q=empty, dq=empty, ddq=empty, q_start=q_start, duration=0.0,
                                   position_deviation=np.zeros(0), orientation_deviation=np.zeros(0), report=None,
                                   ok=False, excess=[], path_parameter=None, pose_parameter=None,
                                   message="\n".join(lines))
    dq, ddq, _ = differences(q_start, q, dt)
    report = check_trajectory(robot, q, q_start, scene=scene)
    offsets = np.cumsum([0] + [len(r.q) for r in results])
    share = np.array([r.duration for r in results])
    bounds = np.concatenate([[0.0], np.cumsum(share) / share.sum()])
    s_all = np.concatenate([b0 + (b1 - b0) * r.path_parameter for r, b0, b1 in zip(results, bounds[:-1], bounds[1:])])
    excess = [dataclasses.replace(e, tick=e.tick + int(o)) for r, o in zip(results, offsets) for e in r.excess]
    if not report.ok:
        lines.append(f"validator found violations: {report}")
    return OfflineResult(
        mode=results[0].mode, t=dt * np.arange(1, len(q) + 1), q=q, dq=dq, ddq=ddq, q_start=q_start,
        duration=len(q) * dt, position_deviation=np.concatenate([r.position_deviation for r in results]),
        orientation_deviation=np.concatenate([r.orientation_deviation for r in results]),
        tolerance=results[0].tolerance, solver=results[0].solver, status=results[-1].status, success=True,
        iterations=sum(r.iterations for r in results), build_time=sum(r.build_time for r in results),
        solve_time=sum(r.solve_time for r in results), report=report, ok=bool(report.ok), message="\n".join(lines),
        active_limits=sorted({a for r in results for a in r.active_limits}), excess=excess,
        solves=sum(r.solves for r in results), path_parameter=s_all,
        pose_parameter=None if results[0].pose_parameter is None else GeometricCurve(poses).s_poses)

