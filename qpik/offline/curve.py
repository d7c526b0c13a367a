"""The smooth Cartesian curve that N sampled poses stand for.

A path handed in as poses ``T_0 … T_{N−1}`` (4×4, base frame) at increasing parameters
``u_i`` (fixed mode: their time stamps; time-optimal mode: the cumulative chord length
``|Δp| + ℓ_rot·|Δθ|`` with ``ℓ_rot = 0.1`` m/rad) means the C² curve

    p(u) = interpolating cubic B-spline through (u_i, p_i),
    R(u) = R_ref · exp([r(u)]×),  r(u) = interpolating cubic B-spline through (u_i, r_i),

with ``r_i = log(R_refᵀ R_i)`` the rotation vectors relative to ``R_ref = R_0``, unwrapped
(``r_i`` is replaced by the equivalent ``r̂_i (|r_i| − 2πk)`` nearest ``r_{i−1}``, so r(u)
is continuous through rotations of π and more). ``scipy.interpolate.make_interp_spline``
with ``k = 3`` and not-a-knot ends (``k = N − 1`` for N < 4 poses). Interpolating, not
smoothing: the curve passes exactly through every given pose, and for samples of a smooth
curve it converges to that curve as O(h⁴) whatever the spacing, so two samplings of the same
path give the same curve to far below the 0.1 mm / 0.05° tolerance once they resolve it;
a smoothing spline would need a noise scale the user does not give and would not pass
through the waypoints. Every tolerance of :func:`qpik.offline.optimize_path` is measured
against this curve.

:meth:`CartesianCurve.geometric` reparametrises a curve by its normalised length
``s ∈ [0, 1]`` (the same ``|dp| + ℓ_rot |dθ|`` measure, integrated on a dense grid and
inverted by a cubic spline ``u(s)``), so that the time-optimal joint path is sampled at
the same points of the curve however the input was sampled.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial.transform import Rotation

from qpik.offline.errors import PathUnreachable

DEGREE = 3  # cubic: C² (measured: a quintic through 40 samples of a random path was 3.5x further from the dense curve)
ROTATION_LENGTH = 0.1  # m per rad: weight of rotation in the path length (time-optimal parameter s)
DENSE_PER_SAMPLE = 2  # length integration: points per input interval (MIN_DENSE … MAX_DENSE in all)
MIN_DENSE, MAX_DENSE = 4000, 20000


def chord_parameter(poses: np.ndarray, rotation_length: float = ROTATION_LENGTH) -> np.ndarray:
    """Cumulative chord length ``Σ |p_{i+1} − p_i| + ℓ_rot · ∠(R_i, R_{i+1})`` (m) of each pose."""
    translation = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    rel = Rotation.from_matrix(np.einsum("nji,njk->nik", poses[:-1, :3, :3], poses[1:, :3, :3]))
    return np.concatenate([[0.0], np.cumsum(translation + rotation_length * rel.magnitude())])


def unwrapped_rotvecs(rotations: np.ndarray) -> np.ndarray:
    """``log(R_0ᵀ R_i)`` (N×3, rad), each replaced by the equivalent vector ``r̂ (|r| − 2πk)``
    nearest its predecessor, so the sequence is continuous through angles of π and beyond."""
    r = Rotation.from_matrix(np.einsum("ji,njk->nik", rotations[0], rotations)).as_rotvec()
    angle = np.linalg.norm(r, axis=1)
    if angle.max() < 0.5 * np.pi:  # no sample near the cut at π: nothing to unwrap
        return r
    out = r.copy()
    for i in range(1, len(r)):
        if angle[i] < 1e-12:  # the start orientation again: no axis of its own, the predecessor's
            previous = float(np.linalg.norm(out[i - 1]))  # (a full turn is 2π about it, not 0)
            if previous < 1e-12:
                continue
            axis, angle_i = out[i - 1] / previous, 0.0
        else:
            axis, angle_i = r[i] / angle[i], angle[i]
        candidates = axis[None] * (angle_i + 2 * np.pi * np.arange(-2, 3))[:, None]
        out[i] = candidates[np.argmin(np.linalg.norm(candidates - out[i - 1], axis=1))]
    return out


def pose_spread(poses: np.ndarray) -> tuple[float, float]:
    """How far the poses (N×4×4) get from the first: (largest distance (m), largest rotation
    angle (rad))."""
    position = np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1).max()
    relative = np.einsum("ji,njk->nik", poses[0, :3, :3], poses[:, :3, :3])
    angle = np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)).max()
    return float(position), float(angle)


class CartesianCurve:
    """The C² curve through ``poses`` (N×4×4) at the increasing ``parameter`` values (N,).

    Call it with parameter values (clamped to the range) for the poses (n×4×4)."""

    def __init__(self, poses: np.ndarray, parameter: np.ndarray):
        poses = np.asarray(poses, dtype=float)
        u = np.asarray(parameter, dtype=float)
        if len(u) != len(poses) or len(u) < 2 or np.any(np.diff(u) <= 0):
            raise ValueError("a curve needs ≥ 2 poses at strictly increasing parameter values")
        # DEGREE with not-a-knot ends; through 2 or 3 poses the polynomial through them (a line, a
        # parabola: a cubic's not-a-knot ends need 4, and 3 poses raised scipy's ValueError)
        k = DEGREE if len(u) > DEGREE else len(u) - 1
        self.u = u
        self.poses = poses
        self.R_ref = poses[0, :3, :3].copy()
        self._p = make_interp_spline(u, poses[:, :3, 3], k=k)
        self._r = make_interp_spline(u, unwrapped_rotvecs(poses[:, :3, :3]), k=k)

    @property
    def span(self) -> tuple[float, float]:
        return float(self.u[0]), float(self.u[-1])

    def positions(self, u: np.ndarray) -> np.ndarray:
        return self._p(np.clip(np.asarray(u, dtype=float), self.u[0], self.u[-1]))

    def coordinates(self, u: np.ndarray, derivative: int = 0) -> np.ndarray:
        """The curve's coordinates (n×6: position (m), unwrapped rotation vector relative to the
        first pose (rad)) at u, or their ``derivative``-th derivative in u."""
        u = np.clip(np.asarray(u, dtype=float), self.u[0], self.u[-1])
        return np.hstack([self._p(u, nu=derivative), self._r(u, nu=derivative)])

    def rate_slowdown(self, limits, points: int = 20001) -> float:
        """The uniform slow-down c ≥ 0 of the parameter (u → c·u) at which the curve's own
        translation and rotation velocity, acceleration and jerk meet ``limits``
        (:class:`qpik.robot.CartesianLimits`): max over k = 1, 2, 3 of (max |dᵏx/duᵏ| /
        limit_k)^(1/k), on ``points`` evenly spaced parameters. Rotation is the unwrapped
        rotation vector's derivatives (exact about a fixed axis, else an estimate): for a timed
        curve (u = t, s) a necessary condition on any timing that follows it, up to the
        tolerance, and a starting point for a search."""
        u = np.linspace(self.u[0], self.u[-1], points)
        pairs = ((limits.translation_velocity_max, limits.rotation_velocity_max),
                 (limits.translation_acceleration_max, limits.rotation_acceleration_max),
                 (limits.translation_jerk_max, limits.rotation_jerk_max))
        c = 0.0
        for k, (translation, rotation) in enumerate(pairs, start=1):
            d = self.coordinates(u, derivative=k)
            for part, limit in ((d[:, :3], translation), (d[:, 3:], rotation)):
                c = max(c, float(np.linalg.norm(part, axis=1).max() / limit) ** (1.0 / k))
        return c

    def rotations(self, u: np.ndarray) -> np.ndarray:
        r = self._r(np.clip(np.asarray(u, dtype=float), self.u[0], self.u[-1]))
        return np.einsum("ij,njk->nik", self.R_ref, Rotation.from_rotvec(r).as_matrix())

    def __call__(self, u: np.ndarray) -> np.ndarray:
        u = np.atleast_1d(np.asarray(u, dtype=float))
        out = np.zeros((len(u), 4, 4))
        out[:, 3, 3] = 1.0
        out[:, :3, 3] = self.positions(u)
        out[:, :3, :3] = self.rotations(u)
        return out

    @classmethod
    def timed(cls, times: np.ndarray, poses: np.ndarray) -> "CartesianCurve":
        """The pose due at each time (fixed mode): the curve in the time stamps (s)."""
        return cls(poses, times)

    @classmethod
    def geometric(cls, poses: np.ndarray, rotation_length: float = ROTATION_LENGTH) -> "GeometricCurve":
        """The geometric path of ``poses`` (time-optimal mode), parametrised by normalised length."""
        return GeometricCurve(poses, rotation_length)


class GeometricCurve:
    """A :class:`CartesianCurve` in its normalised length ``s ∈ [0, 1]``.

    The input poses are first parametrised by chord length (consecutive duplicates dropped);
    the length of the resulting curve, ``L(u) = ∫ |p′| + ℓ_rot |ω| du``, is integrated as
    the chord sum on a dense grid (``DENSE_PER_SAMPLE`` points per input interval, at least
    ``MIN_DENSE`` and at most ``MAX_DENSE``), and ``u(s)`` is the cubic spline through ``(L(u_j)/L(1), u_j)``.
    ``s_poses`` is the length parameter of each input pose (for naming input samples)."""

    def __init__(self, poses: np.ndarray, rotation_length: float = ROTATION_LENGTH):
        poses = np.asarray(poses, dtype=float)
        chord = chord_parameter(poses, rotation_length)
        keep = np.concatenate([[True], np.diff(chord) > 1e-12])
        if keep.sum() < 2:
            raise PathUnreachable("the path has zero length: all poses are equal")
        self.curve = CartesianCurve(poses[keep], chord[keep])
        self.poses = poses
        dense_u = np.linspace(0.0, chord[-1], min(MAX_DENSE, max(MIN_DENSE, DENSE_PER_SAMPLE * len(poses))) + 1)
        length = chord_parameter(self.curve(dense_u), rotation_length)
        self.length = float(length[-1])  # m (rotation counted as ℓ_rot per rad)
        s = length / length[-1]
        strictly = np.concatenate([[True], np.diff(s) > 1e-14])
        self._u_of_s = make_interp_spline(s[strictly], dense_u[strictly], k=3)
        self.s_poses = np.interp(chord, dense_u, s)

    def u_of(self, s: np.ndarray) -> np.ndarray:
        return np.clip(self._u_of_s(np.clip(np.asarray(s, dtype=float), 0.0, 1.0)), *self.curve.span)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """Poses (n×4×4) at the length parameters ``s``."""
        return self.curve(self.u_of(s))

    def sample_of(self, s: np.ndarray) -> np.ndarray:
        """Index of the input pose nearest (in s, from above) to each length parameter."""
        return np.clip(np.searchsorted(self.s_poses, s), 0, len(self.poses) - 1)
