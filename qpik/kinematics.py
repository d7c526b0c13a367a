"""Pinocchio model of the arm built from the DH table and inertials (or read from a URDF).

Frames: ``"flange"`` (DH flange, libfranka's ``O_T_F``), every tool of the config
(e.g. ``"hand"``, the Franka Hand TCP) and ``"link1"``…``"link7"`` (DH frames).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from qpik.robot import Robot

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class Kinematics:
    """FK, Jacobians and inverse dynamics of one robot; owns its Pinocchio data buffers."""

    def __init__(self, robot: "Robot"):
        self.robot = robot
        if robot.urdf is not None:
            self.model = _model_from_urdf(robot)
        else:
            self.model = _model_from_dh(robot)
        self.data = self.model.createData()
        self.model_no_gravity = self.model.copy()
        self.model_no_gravity.gravity = pin.Motion.Zero()
        self.data_no_gravity = self.model_no_gravity.createData()
        self.frame_ids = {f.name: i for i, f in enumerate(self.model.frames)}
        self._lower = np.tril_indices(self.model.nv, -1)

    def frame_id(self, frame: str) -> int:
        try:
            return self.frame_ids[frame]
        except KeyError:
            raise ValueError(f"unknown frame {frame!r}; known: flange, {', '.join(self.robot.tools)}, link1..link7") from None

    def fk(self, q: np.ndarray, frame: str = "flange") -> np.ndarray:
        """^0T_frame (4×4) at joint position q (rad)."""
        fid = self.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def fk_many(self, q: np.ndarray, frame: str = "flange") -> np.ndarray:
        """FK of each row of q (N×7): positions (N×3) and rotations (N×3×3). Pinocchio's
        joint placements and the one frame's (not every frame's: 1.7× faster, the same bits)."""
        fid = self.frame_id(frame)
        q = np.asarray(q, dtype=float)
        pos = np.empty((len(q), 3))
        rot = np.empty((len(q), 3, 3))
        m, d = self.model, self.data
        for k, qk in enumerate(q):
            pin.forwardKinematics(m, d, qk)
            placement = pin.updateFramePlacement(m, d, fid)
            pos[k] = placement.translation
            rot[k] = placement.rotation
        return pos, rot

    def jacobian(self, q: np.ndarray, frame: str = "flange") -> np.ndarray:
        """6×7 Jacobian: rows 0–2 the frame origin's linear velocity (m/s per rad/s), rows 3–5
        the angular velocity (rad/s per rad/s), both in the base frame."""
        fid = self.frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, dtype=float), fid, _WORLD_ALIGNED)

    def prediction_terms(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                         frame_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Everything the per-tick QP needs at q, in one kinematics pass for pose and Jacobian:
        the frame's pose (4×4), its Jacobian (6×7, as :meth:`jacobian`), M(q) (kg m², only the
        upper triangle filled) and M ddq + C(q, dq) dq (Nm, gravity excluded). M and the
        torque are views of Pinocchio's buffers: use them before the next call."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pose = pin.updateFramePlacement(m, d, frame_id).homogeneous
        J = pin.getFrameJacobian(m, d, frame_id, _WORLD_ALIGNED)
        M = pin.crba(m, d, q)
        torque = pin.rnea(self.model_no_gravity, self.data_no_gravity, q, dq, ddq)
        return pose, J, M, torque

    def command_terms(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The frame's pose (4×4) at q and M ddq + C(q, dq) dq (Nm, gravity excluded, a copy)."""
        pin.forwardKinematics(self.model, self.data, q)
        pose = pin.updateFramePlacement(self.model, self.data, frame_id).homogeneous
        return pose, pin.rnea(self.model_no_gravity, self.data_no_gravity, q, dq, ddq).copy()

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """τ_jd = M(q) ddq + C(q, dq) dq (Nm), gravity excluded (as libfranka's ``tau_J_d``)."""
        return pin.rnea(self.model_no_gravity, self.data_no_gravity, np.asarray(q, float), np.asarray(dq, float),
                        np.asarray(ddq, float)).copy()

    def inverse_dynamics_many(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        return np.array([self.inverse_dynamics(a, b, c) for a, b, c in zip(q, dq, ddq)])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque g(q) (Nm)."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float)).copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q) (kg m²), symmetric 7×7."""
        m = pin.crba(self.model, self.data, np.asarray(q, dtype=float)).copy()
        m[self._lower] = m.T[self._lower]  # crba fills the upper triangle
        return m



def _se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())


def _inertia(link) -> pin.Inertia:
    return pin.Inertia(link.mass, link.com.copy(), link.inertia_matrix)


def _add_tool_frames(model: pin.Model, robot: "Robot", flange_parent: int, T_parent_flange: np.ndarray,
                     with_payload: bool = True) -> None:
    model.addFrame(pin.Frame("flange", flange_parent, _se3(T_parent_flange), pin.FrameType.OP_FRAME))
    for name, tool in robot.tools.items():
        if name == "flange":
            continue
        model.addFrame(pin.Frame(name, flange_parent, _se3(T_parent_flange @ tool.transform), pin.FrameType.OP_FRAME))
    if with_payload and robot.tool.payload:
        T_parent_tool_base = T_parent_flange @ _rot_only(robot.tool.transform)
        for part in robot.payloads[robot.tool.payload]:
            model.appendBodyToJoint(flange_parent, _inertia(part), _se3(T_parent_tool_base))


def _rot_only(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3]
    return out


def _model_from_dh(robot: "Robot") -> pin.Model:
    model = pin.Model()
    model.name = robot.name
    parent = 0
    for i in range(7):
        placement = _se3(robot.dh.joint_placement(i))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        jl = robot.joint_limits
        model.lowerPositionLimit[i], model.upperPositionLimit[i] = jl.position_min[i], jl.position_max[i]
        model.velocityLimit[i], model.effortLimit[i] = jl.velocity_max[i], jl.torque_max[i]
        model.appendBodyToJoint(jid, _inertia(robot.links[i]), pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}", jid, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        parent = jid
    T_flange = np.eye(4)
    T_flange[2, 3] = robot.dh.flange_d
    _add_tool_frames(model, robot, parent, T_flange)
    return model


def _model_from_urdf(robot: "Robot") -> pin.Model:
    """Read a URDF (e.g. example-robot-data's panda.urdf); keeps its 7 arm joints, locks the rest
    at zero, and takes the frame named ``*link8`` as the flange. Whatever the URDF attaches
    beyond the flange (e.g. a hand) is its own payload: the config's is not added again."""
    full = pin.buildModelFromUrdf(robot.urdf)
    arm = [f"{p}joint{i}" for i in range(1, 8) for p in ("panda_", "fr3_", "")]
    lock = [j for j in range(1, full.njoints) if full.names[j] not in arm]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    flange = next(f for f in model.frames if f.name.endswith("link8"))
    T_parent_flange = flange.placement.homogeneous
    beyond_flange = any(f.parentJoint == flange.parentJoint and f.type == pin.FrameType.BODY
                        and not f.name.endswith(("link7", "link8")) for f in model.frames)
    _add_tool_frames(model, robot, flange.parentJoint, T_parent_flange, with_payload=not beyond_flange)
    for i in range(7):
        model.addFrame(pin.Frame(f"link{i + 1}", i + 1, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return model
