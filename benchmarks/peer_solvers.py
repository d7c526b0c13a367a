"""Streaming IK peers behind one interface: ``reset(q_start)``, then ``step(target) -> q``
once per 1 ms tick, the returned q being the joint command of that tick.

Every differential-IK peer integrates the velocity it solves for over one tick,
``q[k] = q[k-1] + dt·v[k]``, and is handed the limits qpik itself enforces
(``robot.safe_joint_limits``: constant velocity caps, acceleration for Drake, and joint
ranges kept ``robot.margins.position`` inside the spec). No peer knows jerk, Cartesian or
torque limits or the FR3's position-dependent velocity bounds; that is the point of the
comparison. A peer whose QP fails at a tick holds the previous command (counted as
``failures``; the stopped velocity is itself a limit violation, which the validator sees).

Models used, per peer (also in :attr:`Peer.model_note`):

* qpik: ``robot.kinematics`` (Pinocchio, from the config's DH table).
* mink: MuJoCo model from ``qpik.sim.build_model(robot)`` (same DH table and inertials).
* pink: a copy of ``robot.kinematics.model`` (qpik's Pinocchio model).
* Drake: ``DoDifferentialInverseKinematics(q, v, V, J, params)`` with J from qpik's Pinocchio
  model and V = pose_error(target, fk(q))/dt (what Drake's pose overload computes).
* frankik: its built-in analytic model of the arm (Panda geometry, which the FR3 shares);
  for the FR3 it restricts itself to the spec's suggested rectangular position limits.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from qpik.geometry import pose_error
from qpik.robot import Robot

DT = 1e-3  # s


class Peer:
    """Base class. ``name`` is the table label; ``model_note`` names the model used."""

    name = "peer"
    model_note = ""
    requires: tuple[str, ...] = ()

    def __init__(self, robot: Robot):
        self.robot = robot
        self.failures = 0

    @classmethod
    def missing(cls) -> list[str]:
        """Import names of required optional packages that are not installed."""
        return [m for m in cls.requires if importlib.util.find_spec(m) is None]

    def reset(self, q_start: np.ndarray) -> None:
        raise NotImplementedError

    def step(self, target: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def extra(self) -> dict[str, Any]:
        """Peer-specific counters reported with the results (e.g. statuses, failures)."""
        return {"failures": self.failures}


# ---------------------------------------------------------------------------- qpik
class QpikPeer(Peer):
    """qpik's StreamingIK with every constraint on (its defaults); ``solver`` None = its
    default backend, else any name StreamingIK accepts (e.g. "osqp")."""

    model_note = "qpik Pinocchio model (DH)"
    requires = ("qpik.stream",)

    def __init__(self, robot: Robot, solver: str | None = None, geometry: str = "self"):
        """``geometry``: "self" (the default: self-collision rows), "none" (no distance rows),
        "scene" (self-collision plus three obstacles: the mounting plane, a box and a sphere
        beside the workspace)."""
        super().__init__(robot)
        import inspect

        from qpik.scene import Scene
        from qpik.stream import StreamingIK

        default = inspect.signature(StreamingIK).parameters["solver"].default
        self.solver = solver or default
        self.geometry = geometry
        self.scene = None
        if geometry == "scene":
            self.scene = Scene.default()
            self.scene.add_box([0.5, 0.35, 0.075], [0.075, 0.075, 0.075])
            self.scene.add_sphere([0.3, -0.45, 0.4], 0.08)
        self.name = f"qpik ({self.solver})" + ("" if geometry == "self" else f" {geometry}")
        self.statuses: dict[str, int] = {}
        self.commands: list[Any] = []  # every Command of the current stream

    def reset(self, q_start: np.ndarray) -> None:
        from qpik.stream import StreamingIK

        self.ik = StreamingIK(self.robot, q_start, dt=DT, solver=self.solver, scene=self.scene,
                              self_collision=self.geometry != "none")
        self.statuses = {}
        self.commands = []

    def step(self, target: np.ndarray) -> np.ndarray:
        cmd = self.ik.step(target)
        self.commands.append(cmd)
        key = str(getattr(cmd.status, "value", cmd.status))
        self.statuses[key] = self.statuses.get(key, 0) + 1
        return cmd.q

    def extra(self) -> dict[str, Any]:
        return {"statuses": dict(self.statuses)}


# ---------------------------------------------------------------------------- mink
class MinkPeer(Peer):
    """mink's stock loop: FrameTask + PostureTask, ConfigurationLimit + VelocityLimit, the
    settings of mink's arm examples (position/orientation cost 1, lm_damping 1, posture cost
    1e-2, solve_ik damping 1e-3), integrate v over dt."""

    requires = ("mink", "mujoco")

    def __init__(self, robot: Robot, solver: str = "daqp"):
        super().__init__(robot)
        import mink

        from qpik.sim import build_model

        self.solver = solver
        self.name = f"mink ({solver})"
        self.model_note = "MuJoCo model from qpik.sim.build_model (same DH table and inertials)"
        model = build_model(robot)
        self.site = robot.ee_frame
        self.mink = mink
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(self.site, "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1.0)
        self.posture_task = mink.PostureTask(model, cost=1e-2)
        safe = robot.safe_joint_limits
        self.limits = [
            mink.ConfigurationLimit(model, min_distance_from_limits=robot.margins.position),
            mink.VelocityLimit(model, {f"joint{i + 1}": float(safe.velocity_max[i]) for i in range(7)}),
        ]

    def reset(self, q_start: np.ndarray) -> None:
        self.configuration.update(np.asarray(q_start, dtype=float).copy())
        self.posture_task.set_target(np.asarray(q_start, dtype=float))
        self.failures = 0

    def step(self, target: np.ndarray) -> np.ndarray:
        self.frame_task.set_target(self.mink.SE3.from_matrix(target))
        try:
            v = self.mink.solve_ik(self.configuration, [self.frame_task, self.posture_task], DT, self.solver,
                                   damping=1e-3, limits=self.limits)
        except self.mink.NoSolutionFound:
            self.failures += 1
            return self.configuration.q.copy()
        self.configuration.integrate_inplace(v, DT)
        return self.configuration.q.copy()


# ---------------------------------------------------------------------------- pink
class PinkPeer(Peer):
    """pink's stock loop: FrameTask + PostureTask with ConfigurationLimit + VelocityLimit
    (same costs as mink), ``solve_ik(..., damping=1e-3)``, integrate v over dt."""

    requires = ("pink",)

    def __init__(self, robot: Robot, solver: str = "daqp"):
        super().__init__(robot)
        import pink
        import pink.limits
        import pink.tasks
        import pinocchio as pin

        self.pin, self.pink = pin, pink
        self.solver = solver
        self.name = f"pink ({solver})"
        self.model_note = "copy of qpik's Pinocchio model (DH)"
        model = robot.kinematics.model.copy()
        safe = robot.safe_joint_limits
        model.lowerPositionLimit[:] = safe.position_min
        model.upperPositionLimit[:] = safe.position_max
        self.model = model
        self.data = model.createData()
        self.frame_task = pink.tasks.FrameTask(robot.ee_frame, position_cost=1.0, orientation_cost=1.0, lm_damping=1.0)
        self.posture_task = pink.tasks.PostureTask(cost=1e-2)
        self.limits = [pink.limits.ConfigurationLimit(model), pink.limits.VelocityLimit(model, np.array(safe.velocity_max))]

    def reset(self, q_start: np.ndarray) -> None:
        q = np.asarray(q_start, dtype=float).copy()
        self.configuration = self.pink.Configuration(self.model, self.data, q)
        self.posture_task.set_target(q)
        self.failures = 0

    def step(self, target: np.ndarray) -> np.ndarray:
        self.frame_task.set_target(self.pin.SE3(target[:3, :3].copy(), target[:3, 3].copy()))
        try:
            v = self.pink.solve_ik(self.configuration, [self.frame_task, self.posture_task], DT, solver=self.solver,
                                   damping=1e-3, limits=self.limits, safety_break=False)
        except self.pink.exceptions.NoSolutionFound:
            self.failures += 1
            return self.configuration.q.copy()
        self.configuration.integrate_inplace(v, DT)
        return self.configuration.q.copy()


# ---------------------------------------------------------------------------- Drake
class DrakePeer(Peer):
    """Drake's ``DoDifferentialInverseKinematics`` with joint position, velocity and
    acceleration limits (qpik's safe values), nominal posture = start, integrate v over dt."""

    name = "Drake DiffIK"
    model_note = "qpik Pinocchio model (J, fk) fed to Drake's (q, v, V, J) overload"
    requires = ("pydrake",)

    def __init__(self, robot: Robot):
        super().__init__(robot)
        from pydrake.multibody.inverse_kinematics import (
            DifferentialInverseKinematicsParameters,
            DifferentialInverseKinematicsStatus,
            DoDifferentialInverseKinematics,
        )

        self.solve = DoDifferentialInverseKinematics
        self.no_solution = DifferentialInverseKinematicsStatus.kNoSolutionFound
        safe = robot.safe_joint_limits
        p = DifferentialInverseKinematicsParameters(7, 7)
        p.set_time_step(DT)
        p.set_joint_position_limits((np.array(safe.position_min), np.array(safe.position_max)))
        p.set_joint_velocity_limits((-np.array(safe.velocity_max), np.array(safe.velocity_max)))
        p.set_joint_acceleration_limits((-np.array(safe.acceleration_max), np.array(safe.acceleration_max)))
        self.params = p
        self.statuses: dict[str, int] = {}

    def reset(self, q_start: np.ndarray) -> None:
        self.q = np.asarray(q_start, dtype=float).copy()
        self.v = np.zeros(7)
        self.params.set_nominal_joint_position(self.q.copy())
        self.failures = 0
        self.statuses = {}

    def step(self, target: np.ndarray) -> np.ndarray:
        """Like Drake's DifferentialInverseKinematicsIntegrator: integrate the result unless
        the status is kNoSolutionFound (kStuck, a tiny scaling alpha, is still integrated)."""
        robot = self.robot
        V = pose_error(target, robot.fk(self.q)) / DT
        J = robot.jacobian(self.q)
        result = self.solve(self.q, self.v, V, J, self.params)
        key = str(result.status).rsplit(".", 1)[-1]
        self.statuses[key] = self.statuses.get(key, 0) + 1
        if result.status == self.no_solution or result.joint_velocities is None:
            self.failures += 1
            self.v = np.zeros(7)
            return self.q.copy()
        self.v = np.asarray(result.joint_velocities, dtype=float).reshape(7)
        self.q = self.q + DT * self.v
        return self.q.copy()

    def extra(self) -> dict[str, Any]:
        return {"failures": self.failures, "statuses": dict(self.statuses)}


# ---------------------------------------------------------------------------- frankik
class FrankikPeer(Peer):
    """frankik's analytic IK each tick: all (≤ 4) solutions at q7 = the last command's q7,
    the one closest to the last command; if none exists, frankik's q7 sampling; if still
    none, hold the last command (counted as a failure)."""

    name = "frankik (analytic)"
    requires = ("frankik",)

    def __init__(self, robot: Robot):
        super().__init__(robot)
        import frankik

        kind = frankik.RobotType.FR3 if robot.name == "fr3" else frankik.RobotType.PANDA
        self.kinematics = frankik.FrankaKinematics(kind)
        self.model_note = ("frankik built-in analytic model" +
                           (" (FR3: rectangular position limits)" if kind == frankik.RobotType.FR3 else ""))
        # frankik's IK takes the flange pose; a tool frame is removed before the call.
        self.T_tool_inv = np.linalg.inv(robot.tool.transform)

    def reset(self, q_start: np.ndarray) -> None:
        self.q = np.asarray(q_start, dtype=float).copy()
        self.failures = 0

    def step(self, target: np.ndarray) -> np.ndarray:
        pose = target @ self.T_tool_inv
        q = self.kinematics.inverse(pose, q0=self.q, q7=float(self.q[6]), global_solution=True)
        if q is None:
            q = self.kinematics.inverse(pose, q0=self.q, global_solution=True)
        if q is None:
            self.failures += 1
        else:
            self.q = np.asarray(q, dtype=float).copy()
        return self.q.copy()


def all_peers() -> list[tuple[type[Peer], dict[str, Any]]]:
    """Every peer the comparison runs, with constructor keyword arguments."""
    return [
        (QpikPeer, {}),
        (QpikPeer, {"solver": "osqp"}),
        (MinkPeer, {"solver": "daqp"}),
        (MinkPeer, {"solver": "osqp"}),
        (PinkPeer, {"solver": "daqp"}),
        (DrakePeer, {}),
        (FrankikPeer, {}),
    ]
