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
#: accepted spellings of a capsule's fields in a config table (the collision model is being
#: added to configs/*.toml by another change; this reader accepts the plausible layouts)
_FRAME_KEYS = ("frame", "link", "parent")
_END_KEYS = (("p0", "p1"), ("a", "b"), ("start", "end"), ("from", "to"))
_FRAME_ALIASES = {"link0": "base", "link8": "flange", "0": "base", "8": "flange"}


def config_capsules(robot: "Robot") -> list[Capsule]:
    """Capsules from the robot's TOML (``robot.source``): every array of tables whose key
    contains ``capsule`` (at the top level or one table down, e.g. ``[[collision.capsules]]``).
    Each entry names its frame (``frame``/``link``/``parent``: ``"link3"``, ``3``, ``"hand"``)
    and its radius, and gives either two end points (``p0``/``p1``, ``a``/``b``, …) or
    franka_description's form ``xyz`` + ``direction`` ("x", "y", "z") + ``length``. Entries
    of frames this robot does not have (e.g. the hand's when the tool is the flange) are
    skipped; an empty list means no table."""
    try:
        with open(robot.source, "rb") as f:
            config = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return []
    posed = {"base", *frames_of(robot)}
    capsules = (_parse_capsule(entry) for entry in _capsule_entries(config))
    return [c for c in capsules if c is not None and c.frame in posed]


def _capsule_entries(config: dict[str, Any]) -> list[dict[str, Any]]:
    found: list[dict[str, Any]] = []

    def visit(table: dict[str, Any], depth: int) -> None:
        for key, value in table.items():
            if isinstance(value, list) and "capsule" in key.lower():
                found.extend(v for v in value if isinstance(v, dict))
            elif isinstance(value, dict) and depth < 1:
                visit(value, depth + 1)

    visit(config, 0)
    return found


def _parse_capsule(entry: dict[str, Any]) -> Capsule | None:
    frame = next((entry[k] for k in _FRAME_KEYS if k in entry), None)
    if frame is None or "radius" not in entry:
        return None
    frame = str(frame)
    frame = _FRAME_ALIASES.get(frame.removeprefix("fr3_").removeprefix("panda_"), frame)
    frame = f"link{frame}" if frame.isdigit() else frame.removeprefix("fr3_").removeprefix("panda_")
    try:
        radius = float(entry["radius"])
        for k0, k1 in _END_KEYS:
            if k0 in entry and k1 in entry:
                return Capsule(frame, _tuple(entry[k0]), _tuple(entry[k1]), radius)
        if "length" in entry:
            centre = np.asarray(entry.get("xyz", entry.get("center", [0.0, 0.0, 0.0])), dtype=float)
            axis = np.zeros(3)
            axis["xyz".index(str(entry.get("direction", "z")).lower()[0])] = 0.5 * float(entry["length"])
            return Capsule(frame, _tuple(centre - axis), _tuple(centre + axis), radius)
    except (TypeError, ValueError, IndexError):
        return None
    return None


def _tuple(x: Any) -> tuple[float, float, float]:
    v = np.asarray(x, dtype=float).reshape(3)
    return (float(v[0]), float(v[1]), float(v[2]))
