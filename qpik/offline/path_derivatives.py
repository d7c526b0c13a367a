"""Derivatives along the joint path of everything the limits bound: joints, end effector, torque.

For a timing law ``s(t)`` every signal ``y(q(s))`` follows the chain rule::

    ẏ = y′ ṡ,   ÿ = y′ s̈ + y″ ṡ²,   y⃛ = y′ s⃛ + 3 y″ ṡ s̈ + y‴ ṡ³

with ``′`` the derivative in s. This module evaluates ``y′, y″, y‴`` at given path
parameters for

* the joints: ``q′, q″, q‴`` from the spline (:class:`qpik.offline.joint_path.JointPath`);
* the end-effector position ``p(s) = fk(q(s))`` (m per unit sⁿ) and the angular velocity
  per unit s, ``w(s) = vee(R′ Rᵀ)`` (rad per unit s), with ``w′, w″``: the base-frame
  angular velocity is ``ω = w ṡ``, so ``ω̇ = w s̈ + w′ ṡ²`` and ``ω̈ = w s⃛ + 3 w′ ṡ s̈ + w″ ṡ³``.
  Both exactly, by automatic differentiation of the symbolic FK
  (:func:`qpik.offline.symbolic.fk_expression`) along the local Taylor expansion
  ``q(σ) = q + q′σ + q″σ²/2 + q‴σ³/6`` of the spline (exact on a spline piece);
* the joint torque (gravity excluded, as the validator and libfranka's ``tau_J_d``)
  ``τ = M(q)(q′ s̈ + q″ ṡ²) + C(q, q′ṡ) q′ṡ = m s̈ + c ṡ²`` with ``m = M(q) q′`` and
  ``c = RNEA₀(q, q′, q″)`` (Nm per unit s⁻², Pinocchio), and its rate
  ``τ̇ = m s⃛ + (m′ + 2c) ṡ s̈ + c′ ṡ³`` with ``m′, c′`` by central differences in s.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from qpik.offline.symbolic import fk_expression

if TYPE_CHECKING:
    from qpik.offline.joint_path import JointPath
    from qpik.robot import Robot

_CARTESIAN: dict[tuple, ca.Function] = {}
TORQUE_STEP = 1e-6  # path-parameter step of the central differences of m and c


@dataclass(frozen=True)
class PathDerivatives:
    """Derivatives in s at ``len(s)`` path parameters (arrays ``(n, 7)`` or ``(n, 3)``).

    ``q, dq, ddq, dddq``: joint path and its s-derivatives; ``p1, p2, p3``: p′, p″, p‴ of
    the end-effector position; ``w1, w2, w3``: w, w′, w″ of the angular velocity per unit s;
    ``m, c, m1, c1``: torque coefficients m, c and their s-derivatives."""

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    p3: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    w3: np.ndarray
    m: np.ndarray
    c: np.ndarray
    m1: np.ndarray
    c1: np.ndarray


def cartesian_function(robot: "Robot") -> ca.Function:
    """CasADi Function ``(q, q′, q″, q‴) → (p′, p″, p‴, w, w′, w″)`` of the robot's end
    effector (built once per robot and frame, then cached)."""
    key = (robot.source, robot.ee_frame, robot.urdf)
    if key in _CARTESIAN:
        return _CARTESIAN[key]
    q0, q1, q2, q3 = (ca.SX.sym(name, 7) for name in ("q", "dq", "ddq", "dddq"))
    sigma = ca.SX.sym("sigma")
    T = fk_expression(robot, q0 + q1 * sigma + q2 * sigma**2 / 2 + q3 * sigma**3 / 6)
    p, R = T[:3, 3], T[:3, :3]
    p_1 = ca.jacobian(p, sigma)
    p_2 = ca.jacobian(p_1, sigma)
    p_3 = ca.jacobian(p_2, sigma)
    S = ca.mtimes(ca.jacobian(ca.vec(R), sigma).reshape((3, 3)), R.T)  # R′Rᵀ = [w]×
    w = ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]) / 2
    w_1 = ca.jacobian(w, sigma)
    w_2 = ca.jacobian(w_1, sigma)
    outputs = [ca.substitute(e, sigma, 0) for e in (p_1, p_2, p_3, w, w_1, w_2)]
    fn = ca.Function("cartesian_derivatives", [q0, q1, q2, q3], outputs)
    _CARTESIAN[key] = fn
    return fn


def path_derivatives(robot: "Robot", joint_path: "JointPath", s: np.ndarray, side: str = "right") -> PathDerivatives:
    """Every derivative at the path parameters ``s``; ``side`` picks the spline piece at a
    knot ("right": the piece after it, "left": before), which decides ``q‴`` there."""
    s = np.asarray(s, dtype=float)
    q, dq, ddq, dddq = joint_path(s, side)
    n = len(s)
    cart = cartesian_function(robot).map(n)(q.T, dq.T, ddq.T, dddq.T)
    p1, p2, p3, w1, w2, w3 = (np.array(x).T.reshape(n, 3) for x in cart)
    m, c = _torque_coefficients(robot, q, dq, ddq)
    step = TORQUE_STEP
    lo, hi = np.clip(s - step, 0.0, 1.0), np.clip(s + step, 0.0, 1.0)
    m_lo, c_lo = _torque_coefficients(robot, *joint_path(lo)[:3])
    m_hi, c_hi = _torque_coefficients(robot, *joint_path(hi)[:3])
    span = (hi - lo)[:, None]
    return PathDerivatives(s=s, q=q, dq=dq, ddq=ddq, dddq=dddq, p1=p1, p2=p2, p3=p3, w1=w1, w2=w2, w3=w3,
                           m=m, c=c, m1=(m_hi - m_lo) / span, c1=(c_hi - c_lo) / span)


def third_derivatives(robot: "Robot", joint_path: "JointPath", d: PathDerivatives, side: str) -> PathDerivatives:
    """``d`` with ``q‴, p‴, w″`` taken from the spline piece on ``side`` of each point (they
    jump at the spline's knots; everything else is continuous there)."""
    dddq = joint_path(d.s, side)[3]
    n = len(d.s)
    cart = cartesian_function(robot).map(n)(d.q.T, d.dq.T, d.ddq.T, dddq.T)
    p3, w3 = (np.array(cart[i]).T.reshape(n, 3) for i in (2, 5))
    return replace(d, dddq=dddq, p3=p3, w3=w3)


def _torque_coefficients(robot: "Robot", q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """m = M(q) q′ and c = RNEA₀(q, q′, q″) = M q″ + C(q, q′) q′ (gravity excluded), row-wise."""
    kin = robot.kinematics
    m = np.array([kin.mass_matrix(a) @ b for a, b in zip(q, dq)])
    c = kin.inverse_dynamics_many(q, dq, ddq)
    return m, c
