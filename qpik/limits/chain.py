"""The arm's forward kinematics as a compiled loop, for checking many future commands per tick.

The certified stop (:mod:`qpik.limits.certified_stop`) evaluates the end-effector pose of a
whole braking trajectory — a few hundred configurations — inside one 1 ms tick; a call into
Pinocchio per configuration costs ~2 µs, this loop ~0.2 µs. It is read off the same Pinocchio
model (:mod:`qpik.kinematics`), so it is the same chain, not a second description of it:

    ⁰T_frame(q) = Π_{i=1..7} (P_i · Rot(u_i, q_i)) · F

with P_i the fixed placement of joint i in its parent (4×4), u_i its unit axis, and F the
frame's placement in joint 7 (flange, hand TCP, …). Rot is Rodrigues' formula
R = I + sin q [u]× + (1 − cos q) [u]×².
"""

from __future__ import annotations

import math

import numba
import numpy as np

N = 7


class Chain:
    """Joint placements (7, 12: the top three rows of each 4×4, row-major), axes (7, 3) and the
    frame placement (4, 4) of one frame of a :class:`qpik.kinematics.Kinematics` model;
    ``pose(q)`` is ⁰T_frame (4×4)."""

    def __init__(self, kinematics, frame_id: int):
        model = kinematics.model
        frame = model.frames[frame_id]
        if model.njoints != N + 1 or frame.parentJoint != N:
            raise ValueError("the compiled chain needs 7 serial revolute joints with the frame on joint 7")
        self.placements = np.empty((N, 12))
        self.axes = np.empty((N, 3))
        for i in range(N):
            joint = model.joints[i + 1]
            if model.parents[i + 1] != i:
                raise ValueError("the compiled chain needs a serial chain")
            self.placements[i] = model.jointPlacements[i + 1].homogeneous[:3].ravel()
            self.axes[i] = _joint_axis(joint.shortname(), kinematics, i)
        self.frame = np.ascontiguousarray(frame.placement.homogeneous)

    def pose(self, q: np.ndarray) -> np.ndarray:
        out = np.empty((4, 4))
        chain_pose(np.ascontiguousarray(q, dtype=float), self.placements, self.axes, self.frame, out)
        return out


def _joint_axis(shortname: str, kinematics, i: int) -> np.ndarray:
    fixed = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
    if shortname in fixed:
        return np.array(fixed[shortname])
    if shortname == "JointModelRevoluteUnaligned":
        return np.asarray(kinematics.model.joints[i + 1].extract().axis, dtype=float)
    raise ValueError(f"joint {i + 1} is {shortname}: the compiled chain handles revolute joints only")


@numba.njit(cache=True)
def chain_pose(q, placements, axes, frame, out):
    """⁰T_frame(q) into ``out`` (4×4), see the module docstring."""
    n = q.shape[0]
    sin, cos = np.empty(n), np.empty(n)
    for i in range(n):
        sin[i], cos[i] = math.sin(q[i]), math.cos(q[i])
    chain_pose_trig(sin, cos, placements, axes, frame, out)


@numba.njit(cache=True)
def advance_trig(sin, cos, step):
    """sin, cos of q + step from those of q, in place (angle addition; |step| ≤ ~3e-3 rad per
    tick, where the series below are exact to double precision)."""
    for i in range(sin.shape[0]):
        d = step[i]
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
        sin[i], cos[i] = sin[i] * cd + cos[i] * sd, cos[i] * cd - sin[i] * sd


@numba.njit(cache=True)
def chain_pose_trig(sin, cos, placements, axes, frame, out):
    """⁰T_frame from the joints' sines and cosines into ``out`` (4×4), no allocation."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0 = p1 = p2 = 0.0
    for i in range(sin.shape[0]):
        P = placements[i]  # flat loads: ~2.5× faster than indexing the (7, 4, 4) array
        a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23 = (P[0], P[1], P[2], P[3], P[4], P[5], P[6],
                                                                      P[7], P[8], P[9], P[10], P[11])
        # (R, p) ← (R, p) · P
        p0, p1, p2 = (p0 + r00 * a03 + r01 * a13 + r02 * a23,
                      p1 + r10 * a03 + r11 * a13 + r12 * a23,
                      p2 + r20 * a03 + r21 * a13 + r22 * a23)
        m00, m01, m02 = r00 * a00 + r01 * a10 + r02 * a20, r00 * a01 + r01 * a11 + r02 * a21, r00 * a02 + r01 * a12 + r02 * a22
        m10, m11, m12 = r10 * a00 + r11 * a10 + r12 * a20, r10 * a01 + r11 * a11 + r12 * a21, r10 * a02 + r11 * a12 + r12 * a22
        m20, m21, m22 = r20 * a00 + r21 * a10 + r22 * a20, r20 * a01 + r21 * a11 + r22 * a21, r20 * a02 + r21 * a12 + r22 * a22
        ux, uy, uz = axes[i, 0], axes[i, 1], axes[i, 2]
        if ux == 0.0 and uy == 0.0 and uz == 1.0:  # R ← M · Rz(q_i): only columns 0 and 1 mix
            s, c = sin[i], cos[i]
            r00, r01, r02 = m00 * c + m01 * s, m01 * c - m00 * s, m02
            r10, r11, r12 = m10 * c + m11 * s, m11 * c - m10 * s, m12
            r20, r21, r22 = m20 * c + m21 * s, m21 * c - m20 * s, m22
            continue
        # R ← M · Rot(u, q_i), Rodrigues
        s, c1 = sin[i], 1.0 - cos[i]
        k00, k01, k02 = 1.0 - c1 * (uy * uy + uz * uz), c1 * ux * uy - s * uz, c1 * ux * uz + s * uy
        k10, k11, k12 = c1 * ux * uy + s * uz, 1.0 - c1 * (ux * ux + uz * uz), c1 * uy * uz - s * ux
        k20, k21, k22 = c1 * ux * uz - s * uy, c1 * uy * uz + s * ux, 1.0 - c1 * (ux * ux + uy * uy)
        r00, r01, r02 = m00 * k00 + m01 * k10 + m02 * k20, m00 * k01 + m01 * k11 + m02 * k21, m00 * k02 + m01 * k12 + m02 * k22
        r10, r11, r12 = m10 * k00 + m11 * k10 + m12 * k20, m10 * k01 + m11 * k11 + m12 * k21, m10 * k02 + m11 * k12 + m12 * k22
        r20, r21, r22 = m20 * k00 + m21 * k10 + m22 * k20, m20 * k01 + m21 * k11 + m22 * k21, m20 * k02 + m21 * k12 + m22 * k22
    F = frame
    out[0, 3] = p0 + r00 * F[0, 3] + r01 * F[1, 3] + r02 * F[2, 3]
    out[1, 3] = p1 + r10 * F[0, 3] + r11 * F[1, 3] + r12 * F[2, 3]
    out[2, 3] = p2 + r20 * F[0, 3] + r21 * F[1, 3] + r22 * F[2, 3]
    for c in range(3):
        out[0, c] = r00 * F[0, c] + r01 * F[1, c] + r02 * F[2, c]
        out[1, c] = r10 * F[0, c] + r11 * F[1, c] + r12 * F[2, c]
        out[2, c] = r20 * F[0, c] + r21 * F[1, c] + r22 * F[2, c]
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0
