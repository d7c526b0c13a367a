"""Forward kinematics of the arm as CasADi expressions, built from the DH table.

The PyPI Pinocchio wheel has no CasADi bindings, so the offline NLP builds its own FK
from the same data Pinocchio's model is built from (``robot.dh``, ``robot.tool``)::

    ^0T_tool(q) = Π_{i=1..7} [ ^{i-1}P_i · RotZ(q_i) ] · TransZ(flange_d) · ^{flange}T_tool

with ``^{i-1}P_i = RotX(α_i) TransX(a_i) TransZ(d_i)`` (Craig's modified convention,
:meth:`qpik.robot.DH.joint_placement`). Positions in m, angles in rad.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from qpik.robot import Robot


def _rot_z(angle: ca.SX) -> ca.SX:
    c, s = ca.cos(angle), ca.sin(angle)
    T = ca.SX.eye(4)
    T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, -s, s, c
    return T


def fk_expression(robot: "Robot", q: ca.SX) -> ca.SX:
    """^0T_ee(q) (4×4 SX) of the robot's end-effector frame (``robot.ee_frame``)."""
    if robot.urdf is not None:
        raise NotImplementedError("qpik.offline builds FK from the DH table; a URDF-loaded robot is not supported")
    T = ca.SX.eye(4)
    for i in range(7):
        T = ca.mtimes([T, ca.DM(robot.dh.joint_placement(i)), _rot_z(q[i])])
    flange = np.eye(4)
    flange[2, 3] = robot.dh.flange_d
    return ca.mtimes([T, ca.DM(flange @ robot.tool.transform)])


def fk_function(robot: "Robot") -> ca.Function:
    """CasADi Function ``fk(q[7]) -> (p[3], R[3x3])``: end-effector position (m) and rotation."""
    q = ca.SX.sym("q", 7)
    T = fk_expression(robot, q)
    return ca.Function("fk", [q], [T[:3, 3], T[:3, :3]], ["q"], ["p", "R"])


def rotation_error(R_ref: ca.SX, R: ca.SX) -> ca.SX:
    """Smooth orientation error (rad) ``e = vee(R_ref Rᵀ − R R_refᵀ)/2`` in the base frame.

    For ``R_ref Rᵀ = exp([θ u]×)`` this is ``sin(θ) u``: equal to the rotation vector
    ``log(R_ref Rᵀ)`` to first order (relative error θ²/6), with no branch at θ = 0, so
    IPOPT sees smooth derivatives. Exact deviations are measured with ``so3_log``."""
    E = ca.mtimes(R_ref, R.T) - ca.mtimes(R, R_ref.T)
    return 0.5 * ca.vertcat(E[2, 1], E[0, 2], E[1, 0])
