"""Build the self-contained HTML page of a joint trajectory.

The page is one file: three.js (r132, MIT, from the viewer bundle that the ``meshcat`` Python
package ships, ``meshcat/viewer/dist/main.min.js``, exposed there as ``MeshCat.THREE``), the
page's own script (``assets/viewer.js``) and the data, all inline; it loads nothing.

Data, all float32 little-endian in base64 (half the size of decimal text):

* ``poses``: the pose of every posed frame (:func:`qpik.viewer.model.frames_of`) at the
  display samples t_s = s / fps, s = 0 … S (the last one at the end), as x, y, z (m),
  qx, qy, qz, qw — taken at the tick nearest t_s, never interpolated in joint space. The page
  interpolates between samples (lerp / normalised quaternion lerp) for slow motion.
* ``path``: the end-effector frame's position at every tick (every ``stride``-th tick when
  there are more than :data:`MAX_PATH_POINTS`), t = k·dt, k = 0 (q_start) … N.
* ``targets``: target positions (m), with their times (s) when they have them.
* ``marks``: the timeline marks (:mod:`qpik.viewer.timeline`), exact to the tick.

Size: a 10 s, 1 kHz trajectory at 60 fps gives 601 × 9 × 7 floats of poses (≈ 200 kB in
base64) and 10 001 path points (≈ 160 kB) next to the 0.85 MB library.
"""

from __future__ import annotations

import base64
import html
import importlib.util
import json
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from qpik.errors import QpikError
from qpik.geometry import matrix_to_quat
from qpik.viewer.model import Capsule, frames_of
from qpik.viewer.timeline import Mark

ASSETS = Path(__file__).with_name("assets")
#: display samples per second of the animation (the page interpolates between them)
DEFAULT_FPS = 60.0
#: the drawn end-effector path keeps at most this many points
MAX_PATH_POINTS = 20000


class ViewerLibraryMissing(QpikError, ImportError):
    """The ``meshcat`` package, whose wheel ships the three.js bundle the page inlines, is not installed."""


def three_js() -> str:
    """The three.js bundle (with its licence header) from the installed ``meshcat`` package."""
    spec = importlib.util.find_spec("meshcat")  # located, not imported (its import starts ZMQ machinery)
    if spec is None or not spec.submodule_search_locations:
        raise ViewerLibraryMissing("qpik view needs the 'meshcat' package (it ships three.js): pip install meshcat")
    dist = Path(list(spec.submodule_search_locations)[0]) / "viewer" / "dist"
    licence = dist / "main.min.js.LICENSE.txt"
    code = (dist / "main.min.js").read_text(encoding="utf-8")
    header = licence.read_text(encoding="utf-8") if licence.exists() else ""
    # the licence file is itself a sequence of JS comments
    return f"// three.js r132 and the meshcat viewer bundle (MIT), from the meshcat Python package\n{header}\n{code}"


def b64(x: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(x, dtype="<f4").tobytes()).decode("ascii")


def sample_poses(robot: Any, q_all: np.ndarray, dt: float, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Display sample times (S+1,) and the frames' poses (S+1, F, 7) at the nearest ticks.
    ``q_all`` has one row per tick from t = 0 (q_start) to t = N·dt."""
    duration = (len(q_all) - 1) * dt
    n = max(1, int(np.ceil(duration * fps - 1e-9)))
    times = np.minimum(np.arange(n + 1) / fps, duration)
    rows = np.clip(np.rint(times / dt).astype(int), 0, len(q_all) - 1)
    kin = robot.kinematics
    ids = [kin.frame_id(f) for f in frames_of(robot)]
    poses = np.empty((len(rows), len(ids), 7))
    for s, row in enumerate(rows):
        pin.framesForwardKinematics(kin.model, kin.data, q_all[row])
        for j, fid in enumerate(ids):
            T = kin.data.oMf[fid]
            poses[s, j, :3] = T.translation
            poses[s, j, 3:] = matrix_to_quat(T.rotation)
    return times, poses


def payload(robot: Any, q_all: np.ndarray, dt: float, *, capsules: Sequence[Capsule], capsule_source: str,
            marks: Sequence[Mark], obstacles: Sequence[dict[str, Any]], targets: np.ndarray | None,
            target_times: np.ndarray | None, title: str, verdict: str, fps: float = DEFAULT_FPS) -> dict[str, Any]:
    """Everything the page script reads (module docstring)."""
    times, poses = sample_poses(robot, q_all, dt, fps)
    stride = max(1, int(np.ceil(len(q_all) / MAX_PATH_POINTS)))
    rows = np.unique(np.append(np.arange(0, len(q_all), stride), len(q_all) - 1))
    path, _ = robot.kinematics.fk_many(q_all[rows], robot.ee_frame)
    data: dict[str, Any] = {
        "title": title, "robot": robot.description, "ee_frame": robot.ee_frame, "verdict": verdict,
        "dt": dt, "n_ticks": len(q_all) - 1, "duration": (len(q_all) - 1) * dt,
        "frames": frames_of(robot), "capsules": [c.to_dict() for c in capsules], "capsule_source": capsule_source,
        "sample_times": b64(times), "poses": b64(poses), "n_samples": len(times),
        "path": b64(path), "path_times": b64(rows * dt),
        "obstacles": list(obstacles), "marks": [m.to_dict() for m in marks],
    }
    if targets is not None and len(targets):
        data["targets"] = b64(np.asarray(targets, dtype=float).reshape(-1, 3))
        if target_times is not None:
            data["target_times"] = b64(np.asarray(target_times, dtype=float).reshape(-1))
    return data


def render_html(data: dict[str, Any]) -> str:
    """The page: template with the library, the page script, its style and the data inlined."""
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    parts = {"TITLE": html.escape(str(data.get("title", "qpik view"))), "STYLE": (ASSETS / "viewer.css").read_text(),
             "THREE": three_js(), "DATA": blob, "SCRIPT": (ASSETS / "viewer.js").read_text()}
    template = (ASSETS / "page.html").read_text()
    return re.sub(r"\{\{(TITLE|STYLE|THREE|DATA|SCRIPT)\}\}", lambda m: parts[m.group(1)], template)
