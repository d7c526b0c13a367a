"""What the browser view draws of the arm: capsules fixed in the robot's frames.

A capsule is the set of points within ``radius`` (m) of the segment p0–p1, with p0, p1 (m)
given in one frame of :class:`qpik.kinematics.Kinematics` (``"base"`` for the fixed base,
``"link1"``…``"link7"``, ``"flange"``, a tool frame such as ``"hand"``). The page moves each
frame by its pose and so moves the capsules with it.

Two sources, in this order:

1. the robot config's own capsule table, when it has one (:func:`config_capsules`);
2. otherwise a simple link model (:func:`link_model`): one capsule from each frame's origin to
   the next frame's origin (none where the two coincide). The segment from frame i to frame i+1 is rigid in frame i —
   ^iT_{i+1} = placement(i+1) · Rz(q_{i+1}) and the rotation does not move the origin — so
   its far end is the translation of ^iT_{i+1}, read once from the FK at any q.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from qpik.robot import Robot

#: the moving frames the page poses every displayed frame, base to tip (the tool is appended)
ARM_FRAMES = tuple(f"link{i}" for i in range(1, 8)) + ("flange",)
#: radii (m) of the simple link model, base → link1 … link7 → flange, roughly the arm's
#: housing (the Franka self-collision capsules are 0.04–0.06 m, franka_description)
LINK_RADII = (0.065, 0.06, 0.06, 0.055, 0.055, 0.05, 0.045, 0.04)
#: the tool is drawn as a stem (flange → tool frame) and, when the tool frame is off the
#: flange, a cross bar of this half-length (m), radius and distance behind the tool frame
TOOL_STEM_RADIUS = 0.02
TOOL_BAR = (0.1, 0.03, 0.06)


@dataclass(frozen=True)
class Capsule:
    """Points within ``radius`` (m) of the segment ``p0``–``p1`` (m, in ``frame``)."""

    frame: str
    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float

    def to_dict(self) -> dict[str, Any]:
        return {"frame": self.frame, "p0": list(self.p0), "p1": list(self.p1), "radius": self.radius}


def frames_of(robot: "Robot") -> list[str]:
    """The posed frames: :data:`ARM_FRAMES` plus the end-effector frame if it is a tool."""
    return list(ARM_FRAMES) + ([robot.ee_frame] if robot.ee_frame not in ARM_FRAMES else [])


def robot_capsules(robot: "Robot") -> tuple[list[Capsule], str]:
    """The capsules to draw and where they came from (``"config"`` or ``"link model"``)."""
    table = config_capsules(robot)
    if table:
        return table, "config"
    return link_model(robot), "link model"


def link_model(robot: "Robot") -> list[Capsule]:
    """One capsule per link between consecutive frame origins (module docstring), plus the tool."""
    kin = robot.kinematics
    q = np.zeros(7)
    poses = [np.eye(4)] + [kin.fk(q, f).copy() for f in ARM_FRAMES]
    names = ["base"] + list(ARM_FRAMES)
    out = []
    for i in range(len(poses) - 1):
        far = np.linalg.solve(poses[i], poses[i + 1])[:3, 3]
        if np.linalg.norm(far) > 1e-9:  # coincident origins (link1/link2, link5/link6): the neighbours' ends cover them
            out.append(Capsule(names[i], (0.0, 0.0, 0.0), _tuple(far), LINK_RADII[i]))
    if robot.ee_frame not in ARM_FRAMES:
        tool = np.linalg.solve(poses[-1], kin.fk(q, robot.ee_frame))
        out.append(Capsule("flange", (0.0, 0.0, 0.0), _tuple(tool[:3, 3]), TOOL_STEM_RADIUS))
        half, radius, back = TOOL_BAR
        if np.linalg.norm(tool[:3, 3]) > back:
            out.append(Capsule(robot.ee_frame, (0.0, -half, -back), (0.0, half, -back), radius))
    return out


# ------------------------------------------------------------------ config capsule table
#: config link names → the posed frames (franka_description's link0 is the base, link8 the flange)
_FRAME_ALIASES = {"link0": "base", "link8": "flange"}


def config_capsules(robot: "Robot") -> list[Capsule]:
    """Capsules from the robot's TOML (``robot.source``), section ``[collision]`` as the
    self-collision model writes it: ``[[collision.capsules]]`` for the arm, and
    ``[[collision.tools.<tool>]]`` for the mounted tool (only when it is ``robot.ee_frame``).
    Each entry names its ``link`` (``"link0"``…``"link8"`` or a name of ``[collision.frames]``)
    and its ``radius`` and gives franka_description's ``xyz`` + ``direction`` (x, y, z, optionally
    signed) + ``length``, or two end points ``p0``/``p1``. A ``[collision.frames.<name>]`` entry
    (``parent``, ``rpy``, optional ``xyz``) places that frame in its parent: p_parent = xyz + R(rpy) p
    (e.g. ``hand`` = link8 · RotZ(−π/4), the Franka Hand's link frame, not qpik's TCP frame).
    Entries whose frame this robot does not pose are skipped; an empty list means no table."""
    from qpik.robot import rpy_matrix

    try:
        with open(robot.source, "rb") as f:
            section = tomllib.load(f).get("collision")
    except (OSError, tomllib.TOMLDecodeError):
        return []
    if not isinstance(section, dict):
        return []
    entries = list(section.get("capsules", []))
    entries += list(section.get("tools", {}).get(robot.ee_frame, [])) if robot.ee_frame in robot.tools else []
    frames = section.get("frames", {})
    posed = {"base", *frames_of(robot)}
    out = []
    for entry in entries:
        capsule = _parse_capsule(entry)
        if capsule is None:
            continue
        spec = frames.get(capsule.frame)
        if isinstance(spec, dict) and "parent" in spec:
            R, t = rpy_matrix(np.asarray(spec.get("rpy", [0.0, 0.0, 0.0]), float)), np.asarray(spec.get("xyz", [0.0] * 3), float)
            capsule = Capsule(str(spec["parent"]), _tuple(t + R @ capsule.p0), _tuple(t + R @ capsule.p1), capsule.radius)
        frame = _FRAME_ALIASES.get(capsule.frame, capsule.frame)
        if frame in posed:
            out.append(Capsule(frame, capsule.p0, capsule.p1, capsule.radius))
    return out


def _parse_capsule(entry: Any) -> Capsule | None:
    """One table entry in its own frame (see :func:`config_capsules`), or None if malformed."""
    if not isinstance(entry, dict) or "link" not in entry or "radius" not in entry:
        return None
    try:
        radius = float(entry["radius"])
        if "p0" in entry and "p1" in entry:
            return Capsule(str(entry["link"]), _tuple(entry["p0"]), _tuple(entry["p1"]), radius)
        centre = np.asarray(entry["xyz"], dtype=float)
        axis = np.zeros(3)
        axis["xyz".index(str(entry.get("direction", "z")).lstrip("-").lower())] = 0.5 * float(entry["length"])
        return Capsule(str(entry["link"]), _tuple(centre - axis), _tuple(centre + axis), radius)
    except (KeyError, TypeError, ValueError):
        return None


def _tuple(x: Any) -> tuple[float, float, float]:
    v = np.asarray(x, dtype=float).reshape(3)
    return (float(v[0]), float(v[1]), float(v[2]))
