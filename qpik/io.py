"""Trajectory and path files.

Joint trajectories (``.csv`` or ``.npz``)
    CSV header ``t,q1,q2,q3,q4,q5,q6,q7``; times in s, joint positions in rad. The FIRST row
    is the start state ``q_start`` at t = 0 (robot at rest), the following rows are the
    commands sent at t = dt, 2 dt, … . Times must start at 0 and be uniformly spaced
    (the step is the control period dt). ``.npz``: arrays ``t`` (N+1,) and ``q`` (N+1, 7)
    with the same convention.

Cartesian paths (``.csv``)
    Header ``t,x,y,z,qx,qy,qz,qw``: time (s, strictly increasing), position (m) and
    orientation as a quaternion (x, y, z, w) in the base frame. Quaternions are normalised on
    load; a quaternion whose norm is zero or differs from 1 by more than 1 % is rejected.

Floats are written with ``repr`` precision, so saving then loading is exact. Malformed files
raise :class:`qpik.errors.TrajectoryFileError` naming the file, the line (CSV, 1-based, the
header is line 1) or row (npz) and the problem.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpik.errors import TrajectoryFileError
from qpik.geometry import matrix_to_quat, pose_problem, quat_to_matrix

JOINT_COLUMNS = ("t",) + tuple(f"q{i}" for i in range(1, 8))
CARTESIAN_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
#: accepted |‖quaternion‖ − 1| before a row is rejected (it is then normalised)
QUATERNION_NORM_TOLERANCE = 1e-2
#: accepted deviation of a time step from the first one, relative to dt
TIME_STEP_TOLERANCE = 1e-6


@dataclass(frozen=True)
class JointTrajectory:
    """A loaded joint trajectory: ``t`` (N+1,) s, ``q`` (N+1, 7) rad including the start row,
    ``q_start`` = q[0], ``commands`` = q[1:] (N, 7), ``dt`` the control period (s)."""

    t: np.ndarray
    q: np.ndarray
    q_start: np.ndarray
    commands: np.ndarray
    dt: float


# ---------------------------------------------------------------------- CSV parsing
def _read_csv(path: Path, columns: tuple[str, ...]) -> tuple[np.ndarray, list[int]]:
    """Rows of a numeric CSV with exactly ``columns`` as header: (values (M, C), line numbers)."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFileError(f"{path}: cannot read file: {exc}") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise TrajectoryFileError(f"{path}, line 1: empty file, expected the header {','.join(columns)}")
    header = tuple(cell.strip() for cell in lines[0].lstrip("\ufeff").split(","))
    if header != columns:
        raise TrajectoryFileError(f"{path}, line 1: header is {','.join(header)!r}, expected {','.join(columns)!r}")
    rows: list[list[float]] = []
    numbers: list[int] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(columns):
            raise TrajectoryFileError(f"{path}, line {lineno}: {len(cells)} columns, expected {len(columns)} "
                                      f"({','.join(columns)})")
        row = []
        for name, cell in zip(columns, cells):
            try:
                value = float(cell)
            except ValueError:
                raise TrajectoryFileError(f"{path}, line {lineno}: column {name}: {cell.strip()!r} is not a number") from None
            if not math.isfinite(value):
                raise TrajectoryFileError(f"{path}, line {lineno}: column {name}: {cell.strip()} is not finite")
            row.append(value)
        rows.append(row)
        numbers.append(lineno)
    if not rows:
        raise TrajectoryFileError(f"{path}, line 2: no data rows after the header")
    return np.array(rows, dtype=float), numbers


def _check_times(path: Path, t: np.ndarray, where: list[str], uniform: bool) -> float | None:
    """Times strictly increasing (and, if ``uniform``, starting at 0 with a constant step).
    Returns the step for uniform times (None for a single sample)."""
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if len(bad):
        k = bad[0] + 1
        raise TrajectoryFileError(f"{path}, {where[k]}: time {float(t[k]):.9g} is not greater than the previous {float(t[k - 1]):.9g}")
    if not uniform:
        return None
    if t[0] != 0.0:
        raise TrajectoryFileError(f"{path}, {where[0]}: the first row (start state) must be at t = 0, got t = {float(t[0]):g}")
    if len(t) < 2:
        return None
    dt = float(steps[0])
    off = np.flatnonzero(np.abs(steps - dt) > TIME_STEP_TOLERANCE * dt)
    if len(off):
        k = off[0] + 1
        raise TrajectoryFileError(f"{path}, {where[k]}: time step {float(steps[k - 1]):.9g} s differs from the first step "
                                  f"{float(dt):.9g} s; joint trajectories must be uniformly sampled")
    return dt


def _fmt(x: float) -> str:
    return repr(float(x))


def _write_csv(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    body = "\n".join(",".join(map(_fmt, row)) for row in data.tolist())
    path.write_text(",".join(columns) + "\n" + body + "\n")


# ---------------------------------------------------------------------- joint trajectories
def load_joint_trajectory(path: str | Path, dt: float | None = None) -> JointTrajectory:
    """Load a ``.csv`` or ``.npz`` joint trajectory (see the module docstring). ``dt`` (s) is
    only needed for a file with a start row alone; otherwise it is read from the times."""
    path = Path(path)
    if path.suffix == ".npz":
        t, q, where = _read_npz(path)
    elif path.suffix == ".csv":
        data, lines = _read_csv(path, JOINT_COLUMNS)
        t, q, where = data[:, 0], data[:, 1:], [f"line {n}" for n in lines]
    else:
        raise TrajectoryFileError(f"{path}: unknown extension {path.suffix!r}; expected .csv or .npz")
    step = _check_times(path, t, where, uniform=True)
    if step is None:
        if dt is None:
            raise TrajectoryFileError(f"{path}: only the start row, no commands")
        step = float(dt)
    elif dt is not None and abs(step - dt) > TIME_STEP_TOLERANCE * dt:
        raise TrajectoryFileError(f"{path}: time step {step!r} s in the file, but dt = {dt!r} s was requested")
    q.setflags(write=False)
    t.setflags(write=False)
    return JointTrajectory(t=t, q=q, q_start=q[0], commands=q[1:], dt=step)


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = {"t", "q"} - set(f.files)
            if missing:
                raise TrajectoryFileError(f"{path}: missing array(s) {sorted(missing)}; expected 't' and 'q'")
            extra = set(f.files) - {"t", "q"}
            if extra:
                raise TrajectoryFileError(f"{path}: unexpected array(s) {sorted(extra)}; expected only 't' and 'q'")
            t_raw, q_raw = f["t"], f["q"]
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise TrajectoryFileError(f"{path}: cannot read npz file: {exc}") from None
    if t_raw.dtype.kind not in "iuf" or q_raw.dtype.kind not in "iuf":
        raise TrajectoryFileError(f"{path}: arrays must be numeric, got t {t_raw.dtype}, q {q_raw.dtype}")
    t, q = t_raw.astype(float), q_raw.astype(float)
    if t.ndim != 1 or q.ndim != 2 or q.shape[1] != 7 or len(t) != len(q) or len(t) == 0:
        raise TrajectoryFileError(f"{path}: shapes t {t.shape}, q {q.shape}; expected t (M,) and q (M, 7), M >= 1")
    where = [f"row {k} (0-based)" for k in range(len(t))]
    bad = np.argwhere(~np.isfinite(np.column_stack([t, q])))
    if len(bad):
        k, c = bad[0]
        raise TrajectoryFileError(f"{path}, {where[k]}: column {JOINT_COLUMNS[c]} is not finite")
    return t, q, where


def save_joint_trajectory(path: str | Path, q_start, commands, dt: float = 1e-3) -> Path:
    """Write the start state and the commands (N×7, rad) at period ``dt`` (s) to ``.csv`` or
    ``.npz``. Returns the path."""
    path = Path(path)
    q_start = np.asarray(q_start, dtype=float).reshape(-1)
    commands = np.asarray(commands, dtype=float)
    if q_start.shape != (7,):
        raise TrajectoryFileError(f"{path}: q_start has shape {q_start.shape}, expected (7,)")
    if commands.ndim != 2 or commands.shape[1] != 7:
        raise TrajectoryFileError(f"{path}: commands have shape {commands.shape}, expected (N, 7)")
    if not (math.isfinite(dt) and dt > 0):
        raise TrajectoryFileError(f"{path}: dt must be finite and > 0, got {dt}")
    q = np.vstack([q_start[None], commands])
    if not np.all(np.isfinite(q)):
        k, j = np.argwhere(~np.isfinite(q))[0]
        raise TrajectoryFileError(f"{path}: row {k} (0 = start), joint {j + 1} is not finite")
    t = np.arange(len(q)) * float(dt)
    if path.suffix == ".npz":
        np.savez(path, t=t, q=q)
    elif path.suffix == ".csv":
        _write_csv(path, JOINT_COLUMNS, np.column_stack([t, q]))
    else:
        raise TrajectoryFileError(f"{path}: unknown extension {path.suffix!r}; expected .csv or .npz")
    return path


# ---------------------------------------------------------------------- Cartesian paths
def load_cartesian_path(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Load a Cartesian path CSV: (times (N,) s, poses (N, 4, 4) homogeneous, base frame)."""
    path = Path(path)
    data, lines = _read_csv(path, CARTESIAN_COLUMNS)
    where = [f"line {n}" for n in lines]
    t = data[:, 0]
    _check_times(path, t, where, uniform=False)
    quats = data[:, 4:8]
    norms = np.linalg.norm(quats, axis=1)
    for k in np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE):
        problem = "zero-norm quaternion" if norms[k] == 0 else f"quaternion norm {norms[k]:.6g} is not 1"
        raise TrajectoryFileError(f"{path}, {where[k]}: {problem} (qx,qy,qz,qw = {quats[k].tolist()})")
    poses = np.tile(np.eye(4), (len(t), 1, 1))
    poses[:, :3, 3] = data[:, 1:4]
    for k in range(len(t)):
        poses[k, :3, :3] = quat_to_matrix(quats[k])
    return t, poses


def save_cartesian_path(path: str | Path, times, poses) -> Path:
    """Write times (N,) s and poses (N, 4, 4) as a Cartesian path CSV. Returns the path."""
    path = Path(path)
    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    if times.ndim != 1 or poses.shape != (len(times), 4, 4) or len(times) == 0:
        raise TrajectoryFileError(f"{path}: times {times.shape} and poses {poses.shape}; expected (N,) and (N, 4, 4)")
    if not np.all(np.isfinite(times)):
        raise TrajectoryFileError(f"{path}: times are not finite")
    _check_times(path, times, [f"sample {k}" for k in range(len(times))], uniform=False)
    rows = np.empty((len(times), 8))
    for k, T in enumerate(poses):
        problem = pose_problem(T)
        if problem is not None:
            raise TrajectoryFileError(f"{path}: sample {k}: {problem}")
        rows[k] = [times[k], *T[:3, 3], *matrix_to_quat(T[:3, :3])]
    _write_csv(path, CARTESIAN_COLUMNS, rows)
    return path
