"""The embedded robot: a MuJoCo model of the arm built from the same :class:`qpik.Robot`,
driven like the FCI's internal joint impedance controller.

Model (:func:`build_model`)
    Bodies ``link1``…``link7`` placed by the DH table (``robot.dh.joint_placement(i)``),
    hinge joints ``joint1``…``joint7`` about each body's z axis with the spec's position
    ranges, inertials from ``robot.links`` (+ the tool's payload when ``robot.tool.payload``),
    capsules as visual-only geometry (contacts disabled), a site ``"flange"`` and one site
    per tool (``robot.tools``). The self-collision capsules of :mod:`qpik.collision` (geoms
    ``sc_<link>_<k>``, translucent orange, group 1) and the obstacles of a :class:`qpik.Scene`
    (geoms ``scene_<name>``, translucent blue, group 2) are added as geoms too — visual only
    (contype = conaffinity = 0), so the viewer shows what the controller keeps apart. Timestep 1 ms, semi-implicit Euler integrator, no joint
    damping, armature, friction or springs: the only forces are gravity, the joint torque
    the :class:`Simulator` applies, and MuJoCo's joint-limit constraint.

Joint controller (:class:`Simulator`)
    Every tick, for the commanded ``q_c, dq_c``::

        τ = K (q_c − q⁺) + D (dq_c − dq⁺) + c(q, dq) + g(q)            (Nm)

    with ``c + g`` MuJoCo's bias force (Coriolis/centrifugal and gravity, compensated from
    the model exactly, as the FCI compensates both in joint impedance mode) and
    ``q⁺ = q + dt·dq⁺``, ``dq⁺`` the velocity after this step. Evaluating the spring and
    damper at the next state (a "stable PD", Tan, Liu & Turk 2011) makes the discrete
    loop stable for the stiff gains of the real robot at the 1 ms step, where an explicit
    PD on the light wrist (≈1e-3 kg m² about joint 7) would diverge. Since
    ``M (dq⁺ − dq)/dt = τ − c − g`` for the semi-implicit Euler step::

        (M + dt D + dt² K) dq⁺ = M dq + dt K (q_c − q) + dt D dq_c

    which gives ``dq⁺`` and hence ``τ`` in closed form; MuJoCo then integrates ``τ``.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from qpik.robot import DOF, Robot

if TYPE_CHECKING:
    import mink

TIMESTEP = 1e-3  # s, the FCI's control period

# Joint stiffness (Nm/rad) and damping (Nm s/rad) of the simulated joint controller.
# STIFF (default): libfranka's setDefaultBehavior joint impedance (examples_common.cpp),
# damping chosen near critical for the FR3's home-pose inertia (ζ = D / (2 sqrt(K M_ii))
# between 0.75 and 1.3 on joints 1-6). SOFT: the gains of libfranka's
# joint_impedance_control example. Measured on the FR3 at home, every joint following
# q0 + 0.3 (1 − cos(π t)) rad (peak 3 rad/s²): max |q_c − q| is 1.7 mrad with STIFF and
# 8.4 mrad with SOFT; a 10 mrad step overshoots ≤ 2 % with STIFF.
STIFF_STIFFNESS = np.array([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
STIFF_DAMPING = np.array([100.0, 100.0, 100.0, 80.0, 20.0, 15.0, 5.0])
SOFT_STIFFNESS = np.array([600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0])
SOFT_DAMPING = np.array([50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 15.0])

_CAPSULE_RADIUS = 0.045  # m, visual only
_VIEWER_FRAME = 1.0 / 60.0  # s of simulated time between viewer refreshes


class ViewerUnavailable(RuntimeError):
    """The MuJoCo viewer cannot be opened (no display, or no GL)."""


# ---------------------------------------------------------------------------- model
def build_model(robot: Robot, timestep: float = TIMESTEP, scene=None) -> mujoco.MjModel:
    """MuJoCo model of ``robot`` (see the module docstring); FK of its sites equals
    ``robot.fk(q, frame)``. ``scene``: a :class:`qpik.Scene` whose obstacles become geoms."""
    return _build_spec(robot, timestep, scene).compile()


def _build_spec(robot: Robot, timestep: float, scene=None) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = robot.name
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.balanceinertia = False
    spec.compiler.degree = False  # joint ranges in rad

    parent = spec.worldbody
    bodies = [parent]
    _capsule(parent, np.zeros(3), robot.dh.joint_placement(0)[:3, 3])
    for i in range(DOF):
        placement = robot.dh.joint_placement(i)
        body = parent.add_body(name=f"link{i + 1}", pos=placement[:3, 3], quat=_quat(placement[:3, :3]))
        _set_inertial(body, robot.links[i])
        body.add_joint(name=f"joint{i + 1}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                       range=[robot.joint_limits.position_min[i], robot.joint_limits.position_max[i]],
                       damping=0.0, armature=0.0, frictionloss=0.0, stiffness=0.0)
        child = robot.dh.joint_placement(i + 1)[:3, 3] if i + 1 < DOF else np.array([0.0, 0.0, robot.dh.flange_d])
        _capsule(body, np.zeros(3), child)
        bodies.append(body)
        parent = body
    _collision_geoms(robot, bodies)
    if scene is not None:
        _scene_geoms(spec.worldbody, scene)

    T_flange = np.eye(4)
    T_flange[2, 3] = robot.dh.flange_d
    parent.add_site(name="flange", pos=T_flange[:3, 3], quat=_quat(T_flange[:3, :3]), size=[0.01, 0.0, 0.0])
    for name, tool in robot.tools.items():
        if name == "flange":
            continue
        T = T_flange @ tool.transform
        parent.add_site(name=name, pos=T[:3, 3], quat=_quat(T[:3, :3]), size=[0.01, 0.0, 0.0])
    if robot.tool.payload:
        T_base = T_flange.copy()
        T_base[:3, :3] = robot.tool.transform[:3, :3]
        for part in robot.payloads[robot.tool.payload]:
            body = parent.add_body(name=f"payload_{part.name}", pos=T_base[:3, 3], quat=_quat(T_base[:3, :3]))
            _set_inertial(body, part)
    return spec


def _set_inertial(body: Any, link: Any) -> None:
    body.explicitinertial = True
    body.mass = link.mass
    body.ipos = link.com
    xx, xy, xz, yy, yz, zz = link.inertia
    body.fullinertia = [xx, yy, zz, xy, xz, yz]  # MuJoCo's order: Ixx Iyy Izz Ixy Ixz Iyz


def _capsule(body: Any, start: np.ndarray, end: np.ndarray) -> None:
    """Visual capsule from ``start`` to ``end`` (body frame); a sphere when they coincide."""
    if np.linalg.norm(end - start) < 1e-6:
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[_CAPSULE_RADIUS, 0.0, 0.0], pos=start,
                      contype=0, conaffinity=0, rgba=[0.9, 0.9, 0.9, 1.0])
        return
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[_CAPSULE_RADIUS, 0.0, 0.0],
                  fromto=np.concatenate([start, end]), contype=0, conaffinity=0, rgba=[0.9, 0.9, 0.9, 1.0])


SC_RGBA = [1.0, 0.55, 0.1, 0.35]
SCENE_RGBA = [0.3, 0.5, 0.9, 0.45]


def _collision_geoms(robot: Robot, bodies: list) -> None:
    """The self-collision capsules (visual only) on the bodies of their frames; the flange
    frame (8) is link7's body shifted by flange_d."""
    if not robot.has_collision_model or robot.urdf is not None:
        return
    model = robot.collision
    count: dict[str, int] = {}
    for k, name in enumerate(model.names):
        frame = int(model.frame[k])
        shift = np.array([0.0, 0.0, robot.dh.flange_d]) if frame == 8 else np.zeros(3)
        body = bodies[min(frame, 7)]
        count[name] = count.get(name, -1) + 1
        body.add_geom(name=f"sc_{name}_{count[name]}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      size=[float(model.radius[k]), 0.0, 0.0],
                      fromto=np.concatenate([model.p0[k] + shift, model.p1[k] + shift]),
                      contype=0, conaffinity=0, group=1, rgba=SC_RGBA)


def _scene_geoms(world: Any, scene) -> None:
    """The scene's obstacles as visual-only world geoms (a plane is drawn 2 m × 2 m)."""
    from qpik.scene import BOX, CAPSULE, PLANE, SPHERE

    for o in scene.obstacles:
        p = o.params
        common = dict(name=f"scene_{o.name}", contype=0, conaffinity=0, group=2, rgba=SCENE_RGBA)
        if o.kind == PLANE:
            z = p[:3]
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.1], pos=z * p[3], quat=_quat(R), **common)
        elif o.kind == SPHERE:
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[p[3], 0.0, 0.0], pos=p[:3], **common)
        elif o.kind == CAPSULE:
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[p[6], 0.0, 0.0], fromto=p[:6], **common)
        elif o.kind == BOX:
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=p[3:6], pos=p[:3], quat=_quat(p[6:15].reshape(3, 3)),
                           **common)


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def site_pose(model: mujoco.MjModel, data: mujoco.MjData, site: str) -> np.ndarray:
    """^0T_site (4×4) from ``data`` after kinematics were computed (``mj_kinematics``/``mj_forward``)."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"unknown site {site!r}")
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[sid].reshape(3, 3)
    T[:3, 3] = data.site_xpos[sid]
    return T


def mink_configuration(robot: Robot, q: np.ndarray | None = None) -> "mink.Configuration":
    """A :class:`mink.Configuration` on :func:`build_model`'s model (sites ``"flange"`` and
    one per tool, joint ranges from the spec), at ``q`` (default: the model's zero pose)."""
    import mink

    return mink.Configuration(build_model(robot), q=None if q is None else np.asarray(q, dtype=float))


# ---------------------------------------------------------------------------- simulator
@dataclass(frozen=True)
class SimState:
    """Measured joint position q (rad), velocity dq (rad/s) after a step, and the joint
    torque τ (Nm, gravity and Coriolis included) the controller applied during it."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray


@dataclass(frozen=True)
class SimHistory:
    """Everything :class:`Simulator` recorded, one row per step (arrays (N, 7), time (N,) in s)."""

    time: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    q_commanded: np.ndarray
    dq_commanded: np.ndarray


class Simulator:
    """The arm in MuJoCo under a joint impedance controller (module docstring), 1 step per
    command. ``stiffness``/``damping`` (7,) default to :data:`STIFF_STIFFNESS`/:data:`STIFF_DAMPING`;
    ``scene`` (a :class:`qpik.Scene`) is drawn (visual geoms only)."""

    def __init__(self, robot: Robot, q0: np.ndarray, dt: float = TIMESTEP,
                 stiffness: np.ndarray | None = None, damping: np.ndarray | None = None, scene=None):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.robot = robot
        self.dt = float(dt)
        self.stiffness = _gains(STIFF_STIFFNESS if stiffness is None else stiffness, "stiffness")
        self.damping = _gains(STIFF_DAMPING if damping is None else damping, "damping")
        q0 = _joint_vector(q0, "q0")
        lo, hi = robot.joint_limits.position_min, robot.joint_limits.position_max
        if np.any(q0 < lo) or np.any(q0 > hi):
            bad = [i + 1 for i in range(DOF) if not lo[i] <= q0[i] <= hi[i]]
            raise ValueError(f"q0 is outside the joint position limits on joints {bad}")
        self.model = build_model(robot, self.dt, scene)
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = q0
        mujoco.mj_forward(self.model, self.data)
        self._mass = np.zeros((self.model.nv, self.model.nv))
        self._rows: dict[str, list[np.ndarray]] = {f.name: [] for f in fields(SimHistory) if f.name != "time"}
        self._viewer: Any = None
        self._wall_start = 0.0

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def dq(self) -> np.ndarray:
        return self.data.qvel.copy()

    @property
    def time(self) -> float:
        return float(self.data.time)

    def site_pose(self, site: str) -> np.ndarray:
        """Pose of ``site`` (``"flange"`` or a tool) at the current state, 4×4."""
        return site_pose(self.model, self.data, site)

    def step(self, q_c: np.ndarray, dq_c: np.ndarray | None = None) -> SimState:
        """Apply the joint impedance torque for command ``q_c`` (rad), ``dq_c`` (rad/s,
        default zero) and advance one timestep; returns the new measured state."""
        q_c = _joint_vector(q_c, "q_c")
        dq_c = np.zeros(DOF) if dq_c is None else _joint_vector(dq_c, "dq_c")
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)  # M(q), bias c + g at the current state
        mujoco.mj_fullM(m, d, self._mass)
        q, dq, dt, K, D = d.qpos.copy(), d.qvel.copy(), self.dt, self.stiffness, self.damping
        lhs = self._mass + np.diag(dt * D + dt * dt * K)
        dq_next = np.linalg.solve(lhs, self._mass @ dq + dt * K * (q_c - q) + dt * D * dq_c)
        tau = K * (q_c - q - dt * dq_next) + D * (dq_c - dq_next) + d.qfrc_bias
        d.qfrc_applied[:] = tau
        mujoco.mj_step(m, d)
        state = SimState(d.qpos.copy(), d.qvel.copy(), tau)
        for key, value in (("q", state.q), ("dq", state.dq), ("tau", tau), ("q_commanded", q_c), ("dq_commanded", dq_c)):
            self._rows[key].append(value)
        if self._viewer is not None:
            self._sync_viewer()
        return state

    def history(self) -> SimHistory:
        """The recorded steps as arrays (row k: the state after step k+1)."""
        n = len(self._rows["q"])
        arrays = {k: np.array(v).reshape(n, DOF) for k, v in self._rows.items()}
        return SimHistory(time=self.dt * np.arange(1, n + 1), **arrays)

    # ------------------------------------------------------------------ viewer
    def open_viewer(self) -> None:
        """Show the simulation in MuJoCo's passive viewer, refreshed at ~60 Hz of simulated
        time and paced to wall-clock time. Raises :class:`ViewerUnavailable` without a display."""
        self._viewer = launch_viewer(self.model, self.data)
        self._wall_start = time.perf_counter() - self.data.time

    def close_viewer(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def _sync_viewer(self) -> None:
        steps_per_frame = max(1, round(_VIEWER_FRAME / self.dt))
        if round(self.data.time / self.dt) % steps_per_frame:
            return
        if not self._viewer.is_running():
            self._viewer = None
            return
        self._viewer.sync()
        ahead = self.data.time - (time.perf_counter() - self._wall_start)
        if ahead > 0:
            time.sleep(ahead)


def display_available() -> bool:
    """Whether a graphical display is reachable (X11/Wayland on Linux; assumed elsewhere)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def launch_viewer(model: mujoco.MjModel, data: mujoco.MjData) -> Any:
    """``mujoco.viewer.launch_passive(model, data)``, or :class:`ViewerUnavailable` saying why not."""
    if not display_available():
        raise ViewerUnavailable("no display (neither DISPLAY nor WAYLAND_DISPLAY is set); running without the viewer")
    try:
        import mujoco.viewer

        return mujoco.viewer.launch_passive(model, data)
    except Exception as exc:  # GL/GLFW failures surface as various exception types
        raise ViewerUnavailable(f"the MuJoCo viewer could not be opened: {exc}") from exc


def _joint_vector(x: Any, what: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 7 numbers, got {x!r}") from None
    if arr.shape != (DOF,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 7 finite numbers, got {x!r}")
    return arr


def _gains(x: Any, what: str) -> np.ndarray:
    arr = _joint_vector(x, what)
    if np.any(arr < 0):
        raise ValueError(f"{what} must be non-negative, got {arr.tolist()}")
    return arr
