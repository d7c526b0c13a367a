"""placo's ``KinematicsSolver`` streaming one target at 1 kHz, on qpik's robot and scene.

The model: a URDF written from qpik's own data (:func:`write_urdf`) — the DH table as
revolute joints (``joint{i}`` with origin = the fixed part of ^{i-1}T_i, axis z), link8 =
the flange (TransZ(flange_d)), ``tcp`` = the tool frame; joint limits = qpik's safe ones
(``position ± margins.position``, ``velocity_max · (1 − relative) − absolute``). urdfdom
(placo 0.10's URDF parser) has no capsule element, so each of qpik's capsules (segment
[p0, p1], radius r) is written as a cylinder (radius r, length |p1 − p0|, axis along the
segment) plus a sphere of radius r at each end: their union is exactly the capsule, so the
distance between two such unions is the capsule–capsule distance whenever it is positive.
placo's kinematics solver has no plane or obstacle constraint; the scene's obstacles are
written as collision geometry on fixed links of the base (a plane n·x = o as a 4 × 4 × 1 m
box whose top face is the plane; a box as itself; spheres and capsules as above), so
that placo's self-collision constraint keeps them too. The checked pairs
(``collisions.json`` next to the URDF, geometry indices): every primitive pair of qpik's
checked capsule pairs, and every primitive of a capsule against every obstacle it is not
exempt from (``Scene.arrays``).

The solver (per tick, ``dt`` = 1 ms, decision variable Δq = q_{k+1} − q_k):

    min  ‖J_ee Δq − e_ee‖²_W + 10⁻² ‖Δq − (q_home − q_k)‖² + placo's regularisation
    s.t. q_min ≤ q_k + Δq ≤ q_max,  |Δq_i| ≤ v_max,i · dt,
         d_p + n_pᵀ (J_B − J_A) Δq ≥ margin   for every pair p with d_p < trigger,

W = I (position and orientation weight 1, as mink's FrameTask costs), margin =
``robot.margins.self_collision`` (10 mm, the same for scene pairs, whose margin is also
10 mm), trigger 0.1 m (mink's detection distance). placo has no acceleration or jerk
limit in its kinematics solver, so none is applied. The floating base placo adds is masked.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from qpik.robot import Robot
from qpik.scene import BOX, CAPSULE, PLANE, SPHERE, Scene

DT = 1e-3  # s, one tick
POSTURE_WEIGHT = 1e-2  # the joints task towards the start pose (mink's PostureTask cost)
TRIGGER = 0.1  # m: pairs closer than this get a row (mink's collision_detection_distance)
PLANE_BOX_HALF = (2.0, 2.0, 0.5)  # m: the box standing in for a plane, top face on the plane


def placo_unavailable() -> str | None:
    """None when placo imports, else why not (the exception, as the import raised it)."""
    try:
        import placo  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any import failure is the reason to report
        return f"{type(exc).__name__}: {exc}"
    return None


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of R = RotZ(y) RotY(p) RotX(r) (rad)."""
    pitch = float(np.arcsin(-np.clip(R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))
    return 0.0, pitch, float(np.arctan2(-R[0, 1], R[1, 1]))


def _origin(R: np.ndarray, p: np.ndarray) -> str:
    r, pi, y = _rpy(R)
    return f'<origin xyz="{p[0]:.17g} {p[1]:.17g} {p[2]:.17g}" rpy="{r:.17g} {pi:.17g} {y:.17g}"/>'


def _axis_rotation(direction: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``direction`` (unit); for degenerate input, identity."""
    n = float(np.linalg.norm(direction))
    if n < 1e-12:
        return np.eye(3)
    z = direction / n
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _capsule_elements(p0: np.ndarray, p1: np.ndarray, radius: float) -> list[str]:
    """Cylinder + two end spheres of the capsule [p0, p1] ⊕ radius, as <collision> elements."""
    length = float(np.linalg.norm(p1 - p0))
    items = []
    if length > 1e-12:
        items.append(f"<collision>{_origin(_axis_rotation(p1 - p0), 0.5 * (p0 + p1))}<geometry>"
                     f'<cylinder radius="{radius:.17g}" length="{length:.17g}"/></geometry></collision>')
    for end in (p0, p1) if length > 1e-12 else (p0,):
        items.append(f"<collision>{_origin(np.eye(3), end)}<geometry><sphere radius=\"{radius:.17g}\"/>"
                     "</geometry></collision>")
    return items


def _obstacle_elements(kind: int, p: np.ndarray) -> list[str]:
    """The obstacle's collision elements in the base frame (module doc)."""
    if kind == PLANE:
        n, o = p[:3], p[3]
        centre = n * (o - PLANE_BOX_HALF[2])
        size = " ".join(f"{2.0 * h:.17g}" for h in PLANE_BOX_HALF)
        return [f'<collision>{_origin(_axis_rotation(n), centre)}<geometry><box size="{size}"/></geometry></collision>']
    if kind == BOX:
        size = " ".join(f"{2.0 * h:.17g}" for h in p[3:6])
        return [f'<collision>{_origin(p[6:15].reshape(3, 3), p[:3])}<geometry><box size="{size}"/></geometry>'
                "</collision>"]
    if kind == SPHERE:
        return [f'<collision>{_origin(np.eye(3), p[:3])}<geometry><sphere radius="{p[3]:.17g}"/></geometry>'
                "</collision>"]
    assert kind == CAPSULE
    return _capsule_elements(p[:3], p[3:6], float(p[6]))


def _link_name(frame: int) -> str:
    return f"link{frame}"


def urdf_text(robot: Robot, scene: Scene) -> tuple[str, list[tuple[str, int]]]:
    """The URDF (module doc) and, for every collision element in document order, (URDF link,
    owner): owner = capsule index (≥ 0) or −1 − obstacle index."""
    model, safe = robot.collision, robot.safe_joint_limits
    per_link: dict[str, list[tuple[str, int]]] = {}
    for k in range(len(model.names)):
        link = "hand" if model.names[k] == "hand" else _link_name(int(model.frame[k]))
        if model.names[k] == "hand" and int(model.frame[k]) != 8:
            raise ValueError("hand capsules are expected in the flange frame (link8)")
        per_link.setdefault(link, []).extend(
            (e, k) for e in _capsule_elements(model.p0[k], model.p1[k], float(model.radius[k])))
    for j, o in enumerate(scene.obstacles):
        per_link.setdefault(f"scene_{o.name}", []).extend((e, -1 - j) for e in _obstacle_elements(o.kind, o.params))

    links = [_link_name(i) for i in range(9)] + ["tcp"] + (["hand"] if "hand" in per_link else [])
    links += [f"scene_{o.name}" for o in scene.obstacles]
    out, owners = [f'<?xml version="1.0"?>\n<robot name="{robot.name}_{robot.ee_frame}">'], []
    for link in links:
        elements = per_link.get(link, [])
        out.append(f'<link name="{link}">' + "".join(e for e, _ in elements) + "</link>")
        owners.extend((link, k) for _, k in elements)
    for i in range(7):
        T = robot.dh.joint_placement(i)
        out.append(f'<joint name="joint{i + 1}" type="revolute"><parent link="link{i}"/><child link="link{i + 1}"/>'
                   f'{_origin(T[:3, :3], T[:3, 3])}<axis xyz="0 0 1"/>'
                   f'<limit lower="{safe.position_min[i]:.17g}" upper="{safe.position_max[i]:.17g}" '
                   f'velocity="{safe.velocity_max[i]:.17g}" effort="{safe.torque_max[i]:.17g}"/></joint>')
    fixed = [("link7", "link8", np.eye(3), np.array([0.0, 0.0, robot.dh.flange_d])),
             ("link8", "tcp", robot.tool.transform[:3, :3], robot.tool.transform[:3, 3])]
    fixed += [("link8", "hand", np.eye(3), np.zeros(3))] if "hand" in per_link else []
    fixed += [("link0", f"scene_{o.name}", np.eye(3), np.zeros(3)) for o in scene.obstacles]
    for parent, child, R, p in fixed:
        out.append(f'<joint name="{parent}_{child}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
                   f"{_origin(R, p)}</joint>")
    out.append("</robot>\n")
    return "\n".join(out), owners


def write_model(robot: Robot, scene: Scene, directory: Path) -> Path:
    """Write ``robot.urdf`` and ``collisions.json`` (the checked geometry pairs, module doc)
    to ``directory``; returns the URDF's path. Geometry indices follow pinocchio's order,
    read back from the URDF it parses."""
    import pinocchio as pin

    directory.mkdir(parents=True, exist_ok=True)
    text, owners = urdf_text(robot, scene)
    path = directory / "robot.urdf"
    path.write_text(text)
    pin_model = pin.buildModelFromUrdf(str(path))
    geoms = pin.buildGeomFromUrdf(pin_model, str(path), pin.COLLISION)
    per_link: dict[str, list[int]] = {}
    for link, owner in owners:
        per_link.setdefault(link, []).append(owner)
    owner_of = []  # pinocchio names collision objects "<link>_<k>", k = the element's index in its link
    for g in geoms.geometryObjects:
        link, k = g.name.rsplit("_", 1)
        owner_of.append(per_link[link][int(k)])
    if len(owner_of) != len(owners):
        raise RuntimeError(f"pinocchio read {len(owner_of)} collision objects from {path}, {len(owners)} written")
    by_owner: dict[int, list[int]] = {}
    for g, owner in enumerate(owner_of):
        by_owner.setdefault(owner, []).append(g)
    model = robot.collision
    _, _, pc, po = scene.arrays(model)
    owner_pairs = [(int(a), int(b)) for a, b in zip(model.pair_a, model.pair_b)]
    owner_pairs += [(int(c), -1 - int(o)) for c, o in zip(pc, po)]
    pairs = [[ga, gb] for a, b in owner_pairs for ga in by_owner[a] for gb in by_owner[b]]
    (directory / "collisions.json").write_text(json.dumps(pairs))
    return path


class PlacoLoop:
    """placo's kinematics solver on one robot and scene, one target at a time (module doc).

    ``step(target)`` (4×4 pose of the tool frame in the base frame, m) returns the next
    command q (7,) (rad). ``failures`` counts ticks whose QP raised (the command is then
    held). With the hand, placo warns on stderr at load that the URDF's zero configuration is
    in self-collision (q = 0 folds the hand onto link5's side capsule); the loop starts from
    ``q_start``, never from zero."""

    def __init__(self, robot: Robot, scene: Scene, q_start: np.ndarray, directory: Path):
        import placo

        self.placo = placo
        urdf = write_model(robot, scene, directory)
        self.robot = placo.RobotWrapper(str(urdf))
        self.robot.load_collision_pairs(str(directory / "collisions.json"))
        self.offsets = [self.robot.get_joint_offset(f"joint{i + 1}") for i in range(7)]
        for i, name in enumerate(self.offsets):
            self.robot.state.q[name] = q_start[i]
        self.robot.update_kinematics()
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.dt = DT
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.frame = "tcp"
        self.frame_task = self.solver.add_frame_task(self.frame, robot.fk(q_start))
        self.frame_task.configure("target", "soft", 1.0, 1.0)
        posture = self.solver.add_joints_task()
        posture.set_joints({f"joint{i + 1}": float(q_start[i]) for i in range(7)})
        posture.configure("posture", "soft", POSTURE_WEIGHT)
        self.collisions = self.solver.add_avoid_self_collisions_constraint()
        self.collisions.configure("collisions", "hard")
        self.collisions.self_collisions_margin = robot.margins.self_collision
        self.collisions.self_collisions_trigger = TRIGGER
        self.failures = 0

    @property
    def q(self) -> np.ndarray:
        return np.array([self.robot.state.q[k] for k in self.offsets])

    def step(self, target: np.ndarray) -> np.ndarray:
        self.frame_task.T_world_frame = target
        self.robot.update_kinematics()
        try:
            self.solver.solve(True)
        except RuntimeError:  # placo raises RuntimeError("QPError: Problem: Infeasible QP ...")
            self.failures += 1
        return self.q
