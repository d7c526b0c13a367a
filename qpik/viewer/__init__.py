"""A self-contained 3D view of a joint trajectory in the browser: one HTML file, no server.

``qpik.view(robot, q, ...)`` returns the page as a :class:`ViewHTML` (a ``str``); in a Jupyter
notebook it displays inline. ``qpik view TRAJ --out view.html`` writes it from a file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from qpik.viewer.model import robot_capsules
from qpik.viewer.page import DEFAULT_FPS, ViewerLibraryMissing, payload, render_html
from qpik.viewer.scene_file import KINDS, SceneFileError, load_scene_obstacles, obstacle_dict, scene_object_obstacles
from qpik.viewer.timeline import NEAR_LIMIT, limit_marks, segment_marks, status_marks

__all__ = ["view", "ViewHTML", "ViewerLibraryMissing", "SceneFileError", "NEAR_LIMIT"]


class ViewHTML(str):
    """The HTML of one view. It is the page's text; Jupyter shows it inline (in an iframe,
    so the page's script and style stay its own) as a cell's value or with ``show()``;
    ``save(path)`` writes it."""

    def _repr_html_(self) -> str:
        import html

        return (f'<iframe srcdoc="{html.escape(self, quote=True)}" style="width:100%;height:560px;border:0" '
                f'sandbox="allow-scripts"></iframe>')

    def show(self) -> None:
        """Display the page inline in a Jupyter notebook (IPython.display), from anywhere in a cell."""
        try:
            from IPython.display import HTML, display
        except ImportError:
            raise ImportError("ViewHTML.show() needs IPython (a Jupyter notebook); save(path) writes the page") from None
        import warnings

        with warnings.catch_warnings():  # IPython suggests IFrame for any <iframe>; srcdoc needs HTML
            warnings.simplefilter("ignore", UserWarning)
            display(HTML(self._repr_html_()))

    def __repr__(self) -> str:
        return f"<qpik view: {len(self.encode()) / 1e6:.2f} MB of HTML>"

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self, encoding="utf-8")
        return path


def view(robot: Any, q: Any, q_start: Any = None, *, dt: float = 1e-3, targets: Any = None,
         target_times: Any = None, statuses: Sequence[Any] | None = None, scene: Any = None,
         report: Any = None, segments: Iterable[tuple[str, float, float]] = (), title: str | None = None,
         fps: float = DEFAULT_FPS, out: str | Path | None = None) -> ViewHTML:
    """The browser view of a joint trajectory of ``robot`` (:class:`qpik.Robot`).

    ``q`` (rad): with ``q_start`` None, the rows at t = 0, dt, 2 dt, … with the start state
    first (as trajectory files hold them); with ``q_start`` (7,), the N commands sent after
    it (as :func:`qpik.check_trajectory` takes them). ``targets``: target positions (M×3, m)
    or poses (M×4×4) to draw as the target path, with ``target_times`` (M,) in s to show the
    current target. ``statuses``: the controller's status per command (N), marked on the
    timeline where ``limited``/``unreachable``/``fallback``/``invalid_target``. ``scene``: a
    scene TOML path, a :class:`qpik.scene.Scene` or a list of obstacle dicts (:mod:`qpik.viewer.scene_file`). ``report``:
    the validator's report of these commands (computed if None, with the scene when the
    validator and ``qpik.scene`` take one); conditions at ≥ 90 % of their limit are marked. ``segments``: named time spans (name, t0, t1) to mark. ``out``: also write
    the page there."""
    from qpik.check import check_trajectory

    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 7 or not np.all(np.isfinite(q)):
        raise ValueError(f"q must be a finite N×7 array of joint positions, got shape {q.shape}")
    if q_start is None:
        if len(q) < 2:
            raise ValueError("q needs the start row and at least one command")
        q_all = q
    else:
        start = np.asarray(q_start, dtype=float)
        if start.shape not in ((7,), (1, 7)):
            raise ValueError(f"q_start must be 7 joint positions, got shape {start.shape}")
        q_all = np.vstack([start.reshape(1, 7), q])
    if not (np.isfinite(dt) and dt > 0) or not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"dt and fps must be positive, got dt={dt!r}, fps={fps!r}")
    fps = min(fps, 1.0 / dt)  # more frames than ticks would only repeat them
    segments = _segments(segments)
    commands = q_all[1:]
    if report is None:
        report = check_trajectory(robot, commands, q_all[0], dt=dt, **_validator_scene(scene, check_trajectory))
    marks = limit_marks(report) + segment_marks(segments)
    if statuses is not None:
        if len(statuses) != len(commands):
            raise ValueError(f"statuses has {len(statuses)} entries for {len(commands)} commands")
        marks += status_marks(statuses, dt)
    if scene is None:
        obstacles: list[dict[str, Any]] = []
    elif isinstance(scene, (str, Path)):
        obstacles = load_scene_obstacles(scene)
    elif hasattr(scene, "obstacles"):  # a qpik.scene.Scene
        obstacles = scene_object_obstacles(scene)
    else:
        obstacles = _obstacle_list(scene)
    target_points, target_times = _targets(targets, target_times)
    capsules, source = robot_capsules(robot)
    verdict = "ACCEPTED" if report.ok else "REJECTED (" + ", ".join(
        c.name for c in report.failed() if c.kind != "recommended") + ")"
    data = payload(robot, q_all, dt, capsules=capsules, capsule_source=source, marks=marks, obstacles=obstacles,
                   targets=target_points, target_times=target_times,
                   title=title or f"qpik view: {robot.name}, {len(commands) * dt:.3f} s", verdict=verdict, fps=fps)
    page = ViewHTML(render_html(data))
    if out is not None:
        page.save(out)
    return page


def _targets(targets: Any, target_times: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(M×3 target positions, M times or None) from targets given as M×3 positions, one
    position (3,) or M×4×4 poses; ValueError unless finite, of one of those shapes, and with
    ``target_times`` (s) finite, non-decreasing and one per target."""
    if targets is None:
        if target_times is not None:
            raise ValueError("target_times given without targets")
        return None, None
    t = np.asarray(targets, dtype=float)
    if t.ndim == 3 and t.shape[1:] == (4, 4):
        points = t[:, :3, 3]
    elif t.shape == (3,) or (t.ndim == 2 and t.shape[1] == 3):
        points = t.reshape(-1, 3)
    else:
        raise ValueError(f"targets must be M×3 positions or M×4×4 poses, got shape {t.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"targets are not finite at row {int(np.argmin(np.isfinite(points).all(axis=1)))}")
    if target_times is None:
        return points, None
    times = np.asarray(target_times, dtype=float).reshape(-1)
    if len(times) != len(points):
        raise ValueError(f"target_times must have one time per target: {len(times)} for {len(points)}")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
        raise ValueError("target_times must be finite and non-decreasing (s)")
    return points, times


def _segments(segments: Iterable[tuple[str, float, float]]) -> list[tuple[str, float, float]]:
    """The named spans (name, t0, t1) in s; ValueError unless 0 ≤ t0 ≤ t1, both finite."""
    out = []
    for entry in segments:
        try:
            name, t0, t1 = entry
            t0, t1 = float(t0), float(t1)
        except (TypeError, ValueError):
            raise ValueError(f"a segment is (name, t0, t1) in s, got {entry!r}") from None
        if not (np.isfinite(t0) and np.isfinite(t1) and 0.0 <= t0 <= t1):
            raise ValueError(f"segment {name!r}: need finite 0 <= t0 <= t1 (s), got {t0}, {t1}")
        out.append((str(name), t0, t1))
    return out


def _obstacle_list(scene: Any) -> list[dict[str, Any]]:
    """Obstacle dicts given as a list (the scene-file keys: kind plus its parameters),
    each checked and normalised as a scene file's (SceneFileError naming the entry)."""
    out = []
    for i, entry in enumerate(scene):
        kind = str(entry.get("kind", "")) if isinstance(entry, dict) else ""
        if kind not in KINDS.values():
            raise SceneFileError(f"obstacle {i}: need a dict with 'kind' one of {sorted(set(KINDS.values()))}, "
                                 f"got {entry!r}")
        try:
            out.append(obstacle_dict(kind, entry))
        except (KeyError, TypeError, ValueError) as exc:
            raise SceneFileError(f"obstacle {i}: malformed {kind} ({exc!r})") from None
    return out


def _validator_scene(scene: Any, check: Any) -> dict[str, Any]:
    """``{"scene": Scene}`` for the validator when it takes one and the collision model's
    :class:`qpik.scene.Scene` exists (its distances are then marked like any condition);
    ``{}`` otherwise (the obstacles are still drawn)."""
    import inspect

    if scene is None or "scene" not in inspect.signature(check).parameters:
        return {}
    try:
        from qpik.scene import Scene
    except ImportError:
        return {}
    if isinstance(scene, Scene):
        return {"scene": scene}
    return {"scene": Scene.load(scene)} if isinstance(scene, (str, Path)) else {}
