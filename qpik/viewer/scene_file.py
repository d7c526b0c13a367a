"""Obstacles to draw, read from a scene TOML (base frame, metres).

The scene format belongs to the collision model (``qpik.Scene.load``, ``configs/scenes/``);
this reader only draws, so it accepts the layouts such a file plausibly has and ignores the
rest: arrays of tables named after the shape, at the top level or one table down::

    [[planes]]   normal = [0, 0, 1]   offset = 0.0          # n·x = offset (or point = [...])
    [[boxes]]    center = [0.5, 0, 0.1]   half_extents = [0.2, 0.3, 0.1]   # or size (full)
                 rotation = [[...], [...], [...]]  # or rpy = [r, p, y] (RotZYX, as the configs)
    [[spheres]]  center = [...]   radius = 0.05
    [[capsules]] p0 = [...]   p1 = [...]   radius = 0.05

(singular names too), or ``[[obstacles]]`` entries with ``type``/``kind``/``shape`` one of
plane, box, sphere, capsule and the same fields; ``position``/``xyz`` for ``center`` and
``a``/``b`` for ``p0``/``p1`` are accepted. Every obstacle comes back as a dict of plain
floats for the page: ``{"kind": "box", "center": [..], "half_extents": [..], "rotation": 3×3}``,
``{"kind": "plane", "normal": unit [..], "offset": d}``, sphere ``center``/``radius``,
capsule ``p0``/``p1``/``radius``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from qpik.errors import QpikError

KINDS = {"plane": "plane", "planes": "plane", "box": "box", "boxes": "box", "sphere": "sphere", "spheres": "sphere",
         "capsule": "capsule", "capsules": "capsule"}


class SceneFileError(QpikError, ValueError):
    """A scene file cannot be read or one of its obstacles is malformed."""


def load_scene_obstacles(path: str | Path) -> list[dict[str, Any]]:
    """The obstacles of the scene TOML at ``path`` (module docstring)."""
    path = Path(path)
    try:
        config = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SceneFileError(f"{path}: cannot read scene: {exc}") from None
    out = []
    for where, kind, entry in _entries(config):
        try:
            out.append(obstacle_dict(kind, entry))
        except (KeyError, TypeError, ValueError) as exc:
            raise SceneFileError(f"{path}: {where}: malformed {kind} ({exc!r})") from None
    return out


def scene_object_obstacles(scene: Any) -> list[dict[str, Any]]:
    """The obstacles of a :class:`qpik.scene.Scene` (the collision model's), in the same dicts.
    Its ``obstacles`` carry ``kind`` (qpik.scene.KIND_NAMES) and a parameter row: plane n (3),
    o; sphere c (3), R; capsule p0 (3), p1 (3), ρ; box c (3), h (3), R (9, row-major)."""
    from qpik.scene import KIND_NAMES

    out = []
    for o in scene.obstacles:
        kind, p = KIND_NAMES[o.kind], np.asarray(o.params, dtype=float)
        if kind == "plane":
            out.append(obstacle_dict(kind, {"normal": p[:3], "offset": p[3]}))
        elif kind == "sphere":
            out.append(obstacle_dict(kind, {"center": p[:3], "radius": p[3]}))
        elif kind == "capsule":
            out.append(obstacle_dict(kind, {"p0": p[:3], "p1": p[3:6], "radius": p[6]}))
        else:
            out.append(obstacle_dict(kind, {"center": p[:3], "half_extents": p[3:6], "rotation": p[6:15].reshape(3, 3)}))
    return out


def _entries(config: dict[str, Any], prefix: str = "", depth: int = 0) -> list[tuple[str, str, dict[str, Any]]]:
    found = []
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, list) and all(isinstance(v, dict) for v in value):
            for i, entry in enumerate(value):
                kind = KINDS.get(key.lower()) or KINDS.get(str(entry.get("type", entry.get("kind", entry.get("shape", "")))).lower())
                if kind is not None:
                    found.append((f"{name}[{i}]", kind, entry))
        elif isinstance(value, dict) and depth < 1:
            found += _entries(value, f"{name}.", depth + 1)
    return found


def obstacle_dict(kind: str, e: dict[str, Any]) -> dict[str, Any]:
    """One obstacle of ``kind`` from its keys (module docstring), checked and normalised:
    KeyError, TypeError or ValueError when malformed."""
    if kind == "plane":
        normal = _vec(e["normal"])
        norm = float(np.linalg.norm(normal))
        if norm == 0.0:
            raise ValueError("zero normal")
        offset = float(normal @ _vec(e["point"])) if "point" in e else float(e.get("offset", 0.0))
        return {"kind": kind, "normal": (normal / norm).tolist(), "offset": offset / norm}
    if kind == "capsule":
        p0, p1 = (_vec(e["p0"]), _vec(e["p1"])) if "p0" in e else (_vec(e["a"]), _vec(e["b"]))
        return {"kind": kind, "p0": p0.tolist(), "p1": p1.tolist(), "radius": _positive(e["radius"])}
    centre = _vec(_first(e, "center", "centre", "position", "xyz"))
    if kind == "sphere":
        return {"kind": kind, "center": centre.tolist(), "radius": _positive(e["radius"])}
    half = _vec(e["half_extents"]) if "half_extents" in e else 0.5 * _vec(_first(e, "size", "extents"))
    if np.any(half <= 0):
        raise ValueError("box extents must be positive")
    return {"kind": kind, "center": centre.tolist(), "half_extents": half.tolist(), "rotation": _rotation(e).tolist()}


def _rotation(e: dict[str, Any]) -> np.ndarray:
    if "rotation" in e:
        R = np.asarray(e["rotation"], dtype=float).reshape(3, 3)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError("rotation is not orthonormal")
        return R
    if "rpy" in e:
        from qpik.robot import rpy_matrix

        return rpy_matrix(_vec(e["rpy"]))
    return np.eye(3)


def _first(e: dict[str, Any], *keys: str) -> Any:
    for k in keys:
        if k in e:
            return e[k]
    raise KeyError(keys[0])


def _vec(x: Any) -> np.ndarray:
    v = np.asarray(x, dtype=float).reshape(3)
    if not np.all(np.isfinite(v)):
        raise ValueError("not finite")
    return v


def _positive(x: Any) -> float:
    r = float(x)
    if not r > 0:
        raise ValueError("radius must be positive")
    return r
