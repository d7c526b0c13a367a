"""The continuous IK chain that seeds both offline modes (and is the time-optimal joint path).

* :func:`ik` — plain damped least-squares IK of one pose (the CLI's start configuration);
* :func:`redundant_ik` — the same plus a null-space descent on a joint-limit potential
  (and optionally towards a joint-space target): uses the arm's redundancy;
* :func:`ik_chain` — pose after pose from the previous solution (one branch), with other
  branches tried (random-restart IK at the failing sample as null-space attractors) before
  a path is declared unreachable (:class:`PathUnreachable`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from qpik.geometry import pose_error
from qpik.offline.compliance import position_range
from qpik.offline.errors import PathUnreachable

if TYPE_CHECKING:
    from qpik.robot import Robot


def ik(robot: "Robot", target: np.ndarray, seed: np.ndarray, lower: np.ndarray, upper: np.ndarray,
       tolerance: float = 1e-10, iterations: int = 100, damping: float = 1e-6) -> tuple[np.ndarray, float]:
    """Damped least-squares IK of one pose from ``seed``, clamped to [lower, upper].

    Newton step ``Δq = Jᵀ (J Jᵀ + λ I)⁻¹ e`` on ``e = pose_error(target, fk(q))`` (m, rad).
    Returns the solution and the norm of its remaining error."""
    q = np.clip(np.asarray(seed, dtype=float).copy(), lower, upper)
    err = np.inf
    for _ in range(iterations):
        e = pose_error(target, robot.fk(q))
        err = float(np.linalg.norm(e))
        if err < tolerance:
            break
        J = robot.jacobian(q)
        step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        q = np.clip(q + step, lower, upper)
    return q, err


POTENTIAL_START = 0.6  # |x| (normalised distance from mid-range) where the joint-limit potential starts
NULL_STEP_MAX = 0.2  # rad: largest step of one IK iteration
CHAIN_ITERATIONS = 40  # per pose
NULL_CONVERGED = 1e-9  # rad: a step this small ends the iteration (smooth chains: no solver noise)
MAX_JUMP = 0.25  # rad: a larger change of any joint between consecutive poses is checked by sub-steps
SUBSTEPS = 16  # poses in between for that check; a sub-step larger than MAX_JUMP is a branch switch
NULL_RATE = 10.0  # rad² per unit path fraction: κ of the chain's null-space flow dq/dσ = −κ ∇H (on the manifold)
BRANCH_RESTARTS = 48  # random IK starts when the chain breaks
BRANCHES = 6  # distinct solutions at the failing sample tried as attractors


def seed_bounds(robot: "Robot", q_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint range of the IK chain and of both modes' NLPs: the safe position limits
    (widened to include ``q_start``: :func:`qpik.offline.compliance.position_range`), joint 4
    also kept ``margins.position`` away from ``q_elbow_flip`` on ``q_start``'s side, or no
    closer than it starts (rad)."""
    lower, upper = position_range(robot, q_start)
    flip, margin = robot.q_elbow_flip, robot.margins.position
    if q_start[3] < flip:
        upper[3] = max(min(upper[3], flip - margin), q_start[3])
    else:
        lower[3] = min(max(lower[3], flip + margin), q_start[3])
    return lower, upper


def limit_potential(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    start: float = POTENTIAL_START) -> tuple[np.ndarray, np.ndarray]:
    """Gradient (1/rad) and diagonal Hessian (1/rad²) of the joint-limit potential
    ``H(q) = Σ_j φ(x_j)``, ``x_j = (q_j − mid_j)/half_j``, ``φ(x) = d³ / (1 − |x|)`` with
    ``d = |x| − a`` (``a = start``) for ``|x| > a`` and 0 inside: zero in the middle of the
    range, C² where it starts, growing without bound at the limits.
    ``φ′ = sign(x) (3d²/u + d³/u²)``, ``φ″ = 6d/u + 6d²/u² + 2d³/u³`` with ``u = 1 − |x|``."""
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    x = (q - mid) / half
    ax = np.minimum(np.abs(x), 1 - 1e-6)
    d = np.maximum(ax - start, 0.0)
    u = 1 - ax
    grad = np.sign(x) * (3 * d**2 / u + d**3 / u**2) / half
    hess = (6 * d / u + 6 * d**2 / u**2 + 2 * d**3 / u**3) / half**2
    return grad, hess


def redundant_ik(robot: "Robot", target: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 tolerance: float, target_q: np.ndarray | None = None, weight: float = 0.0,
                 iterations: int = CHAIN_ITERATIONS, damping: float = 1e-10) -> tuple[np.ndarray, float]:
    """IK of one pose from ``q`` that also uses the redundancy: the configuration reaching
    the pose that locally minimises ``f(q) = H(q) + w/2 |q − target_q|²`` (``H``:
    :func:`limit_potential`, ``w = weight``), by SQP steps with the diagonal Hessian
    ``B = diag(∇²H) + w + 1``: ``Δq = B⁻¹(Jᵀλ − ∇f)``, ``(J B⁻¹ Jᵀ + λ_d I) λ = e + J B⁻¹ ∇f``
    on the pose error ``e`` (m, rad). Where ``f`` is flat (every joint in the middle of its
    range, no target) this is the minimum-norm Newton step ``J⁺e``. The fixed point (KKT:
    ``∇f = Jᵀλ``, ``e = 0``) does not depend on ``B``, so consecutive poses of a chain give a
    smooth joint path. Steps are capped at ``NULL_STEP_MAX``; stops when the pose error is
    below ``tolerance`` and the step below ``NULL_CONVERGED``; after ``iterations`` plain
    :func:`ik` steps finish the pose. Returns (q, pose error norm)."""
    q = np.clip(np.asarray(q, dtype=float).copy(), lower, upper)
    eye = damping * np.eye(6)
    for _ in range(iterations):
        e = pose_error(target, robot.fk(q))
        err = float(np.linalg.norm(e))
        J = robot.jacobian(q)
        grad, hess = limit_potential(q, lower, upper)
        if weight > 0:
            grad = grad + weight * (q - target_q)
        b_inv = 1.0 / (hess + weight + 1.0)
        lam = np.linalg.solve((J * b_inv) @ J.T + eye, e + J @ (b_inv * grad))
        step = b_inv * (J.T @ lam - grad)
        norm = float(np.linalg.norm(step))
        if err < tolerance and norm < NULL_CONVERGED:
            return q, err
        if norm > NULL_STEP_MAX:
            step *= NULL_STEP_MAX / norm
        q = np.clip(q + step, lower, upper)
    return ik(robot, target, q, lower, upper, tolerance, iterations=20)  # the pose exactly


def _between(Ta: np.ndarray, Tb: np.ndarray, w: float) -> np.ndarray:
    """The pose at fraction ``w`` from ``Ta`` to ``Tb``: position linear, rotation ``R_a exp(w log(R_aᵀR_b))``."""
    out = Tb.copy()
    out[:3, 3] = (1 - w) * Ta[:3, 3] + w * Tb[:3, 3]
    out[:3, :3] = Ta[:3, :3] @ Rotation.from_rotvec(w * Rotation.from_matrix(Ta[:3, :3].T @ Tb[:3, :3]).as_rotvec()).as_matrix()
    return out


class _Broken(Exception):
    """The chain lost the path at ``sample`` (IK error ``err`` from the previous solution ``q``)."""

    def __init__(self, sample: int, err: float, q: np.ndarray):
        super().__init__(sample)
        self.sample, self.err, self.q = sample, err, q


def _objective(k: int, n: int, q_prev: np.ndarray, q_first: np.ndarray, attractor: tuple[int, np.ndarray] | None,
               share: float = 1.0) -> tuple[np.ndarray, float]:
    """(target_q, weight) of :func:`redundant_ik` at chain sample ``k`` of ``n`` (a sub-step
    ``share`` of the way from sample k−1): the attractor's pull ``w_a/2 |q − t_a|²`` (none, or
    along the line to the branch solution, see :func:`ik_chain`) plus the proximal term
    ``(1 − w_a) w_p/2 |q − q_prev|²`` with ``w_p = 1 / (κ Δσ)``, ``Δσ = share/(n − 1)`` the
    step in path fraction σ and κ = :data:`NULL_RATE`. The proximal term makes each sample one
    implicit step of the null-space flow ``dq/dσ = −κ P ∇H`` (P: onto the self-motion
    manifold): the chain is the discretisation of one curve q(σ), the same at every number of
    samples, and it leaves ``q_seed`` continuously even when that is not where ``H`` is
    smallest. (Without it, every sample took 40 iterations of that flow whatever the step:
    measured 0.19 rad between the chains at 200 and 800 samples of one path, and a 0.12 rad
    jump at the first sample of a path starting in the potential's zone.)"""
    w_prox = (n - 1) / (NULL_RATE * share)
    if attractor is None:
        return q_prev, w_prox
    at, q_att = attractor
    if k <= at:  # pulled along the straight joint-space line from the start to q_att
        t_a, w_a = q_first + (k / at) * (q_att - q_first), 1.0
    else:  # then let go smoothly over as many samples again
        x = min((k - at) / at, 1.0)
        t_a, w_a = q_att, 1.0 - x * x * (3 - 2 * x)
    w_p = (1.0 - w_a) * w_prox
    weight = w_a + w_p
    return (w_a * t_a + w_p * q_prev) / weight, weight


def _chain(robot: "Robot", poses: np.ndarray, q_seed: np.ndarray, lower: np.ndarray, upper: np.ndarray,
           tolerance: float, seeds: np.ndarray | None, attractor: tuple[int, np.ndarray] | None) -> np.ndarray:
    """One continuous IK chain (see :func:`ik_chain`); raises :class:`_Broken`."""
    n = max(len(poses), 2)
    out = np.empty((len(poses), 7))
    q = np.asarray(q_seed, dtype=float)
    q_first = q.copy()
    for k, target in enumerate(poses):
        q_prev = q_first if k == 0 else out[k - 1]
        if seeds is None:
            target_q, weight = _objective(k, n, q_prev, q_first, attractor)
            q, err = redundant_ik(robot, target, q, lower, upper, tolerance, target_q, weight)
        else:
            q, err = redundant_ik(robot, target, seeds[k], lower, upper, tolerance)
        if err <= tolerance and k and seeds is None and np.abs(q - out[k - 1]).max() > MAX_JUMP:
            # a large step: walk there through SUBSTEPS poses in between (fast joint motion near a
            # singularity stays continuous; a switch to another branch does not)
            q = out[k - 1]
            for w in np.arange(1, SUBSTEPS + 1) / SUBSTEPS:
                previous = q
                target_q, weight = _objective(k, n, previous, q_first, attractor, 1.0 / SUBSTEPS)
                q, err = redundant_ik(robot, _between(poses[k - 1], target, w), q, lower, upper, tolerance,
                                      target_q, weight)
                if err > tolerance or np.abs(q - previous).max() > MAX_JUMP:
                    raise _Broken(k, err, q)  # jumped to another branch
        if err > tolerance:
            raise _Broken(k, err, q)
        out[k] = q
    return out


def ik_solutions(robot: "Robot", target: np.ndarray, lower: np.ndarray, upper: np.ndarray, tolerance: float,
                 restarts: int = BRANCH_RESTARTS, seed: int = 0, distinct: float = 0.3) -> list[np.ndarray]:
    """IK solutions of one pose from ``restarts`` random starts in [lower, upper] (a fixed
    random sequence: reproducible), each relaxed away from the limits in the null space;
    the solutions at least ``distinct`` rad apart, most central (smallest largest ``|x_j|``) first."""
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    for _ in range(restarts):
        q, err = redundant_ik(robot, target, rng.uniform(lower, upper), lower, upper, tolerance, iterations=100)
        if err <= tolerance and all(np.linalg.norm(q - other) > distinct for other in found):
            found.append(q)
    mid, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
    return sorted(found, key=lambda q: float(np.max(np.abs((q - mid) / half))))


def ik_chain(robot: "Robot", poses: np.ndarray, q_seed: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             tolerance: float, seeds: np.ndarray | None = None) -> np.ndarray:
    """Continuous IK of every pose (N×4×4, equidistant along the path or in time) from
    ``q_seed``, inside [lower, upper] (rad; :func:`seed_bounds` for the elbow side).

    Each pose is solved by :func:`redundant_ik` from the previous solution (or from
    ``seeds[k]``, N×7, when given), so the chain follows one branch and uses the redundancy
    to stay away from the limits (a potential that is zero in the middle 60 % of each
    range) — as one implicit step of the null-space flow ``dq/dσ = −κ P ∇H`` in the path
    fraction σ = k/(N − 1) (:func:`_objective`), so the chain does not depend on N beyond the
    step error of that flow. When it breaks at sample ``k`` (the pose is not reached within ``tolerance``,
    m / rad, or it is reached only by a switch of branch: a joint moving more than
    ``MAX_JUMP`` within one of ``SUBSTEPS`` sub-steps from the previous sample), other
    branches are tried: IK solutions of pose ``k`` from ``BRANCH_RESTARTS`` random starts, and for each of the ``BRANCHES`` most central ones
    the chain is run again with its null space pulled towards the straight joint-space line
    from ``q_seed`` to that solution up to sample ``k`` (weight 1), released smoothly over the
    next ``k`` samples. Raises :class:`PathUnreachable` naming the sample when no IK
    solution of it exists, or when no branch reaches it continuously."""
    try:
        return _chain(robot, poses, q_seed, lower, upper, tolerance, seeds, None)
    except _Broken as broken:
        first = broken
    k = first.sample
    where = f"path sample {k} (position {np.round(poses[k][:3, 3], 4).tolist()} m)"
    at_limit = [i + 1 for i in range(7) if min(first.q[i] - lower[i], upper[i] - first.q[i]) < 1e-6]
    why = f"; joint(s) {at_limit} at their limit" if at_limit else ""
    if seeds is not None or k == 0:
        raise PathUnreachable(f"{where} cannot be reached from its seed: IK error {first.err:.3g}{why}")
    if first.err <= tolerance:
        why += f"; the solution jumps by more than {MAX_JUMP} rad (another branch)"
    candidates = ik_solutions(robot, poses[k], lower, upper, tolerance)
    if not candidates:
        raise PathUnreachable(f"{where} cannot be reached: no IK solution within the joint limits from "
                              f"{BRANCH_RESTARTS} random starts (the continuous chain stopped with IK error "
                              f"{first.err:.3g}{why})")
    furthest = k
    for q_att in candidates[:BRANCHES]:
        try:
            return _chain(robot, poses, q_seed, lower, upper, tolerance, None, (k, q_att))
        except _Broken as broken:
            furthest = max(furthest, broken.sample)
    raise PathUnreachable(f"{where} cannot be reached continuously from q_start: the chain stopped with IK error "
                          f"{first.err:.3g}{why}; {len(candidates)} IK solution(s) of it exist, but none of the "
                          f"{min(len(candidates), BRANCHES)} branches tried through them reaches the path beyond "
                          f"sample {furthest}")


def stream_commands(robot: "Robot", curve: Callable[[np.ndarray], np.ndarray], q_start: np.ndarray, ticks: int,
                    dt: float) -> np.ndarray:
    """The streaming controller's commands (``ticks``×7, rad) for the timed path ``curve``
    (times in s → poses): a :class:`qpik.StreamingIK` from rest at ``q_start`` is stepped at
    ``dt`` with the pose due at each tick (``curve((k+1)·dt)``); row ``k`` is its command for
    time ``(k+1)·dt``. Every row meets the controller's limits; it lags the path where its
    reference shaping or a limit holds it back."""
    from qpik.stream import StreamingIK

    controller = StreamingIK(robot, q_start, dt=dt)
    targets = curve(dt * np.arange(1, ticks + 1))
    return np.array([controller.step(target).q for target in targets]).reshape(ticks, 7)
