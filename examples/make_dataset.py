"""Generate a demonstration-like dataset for ``qpik batch check`` / ``qpik batch optimize``.

    .venv/bin/python examples/make_dataset.py --out dataset [--count 1000] [--seed 0]
        [--robot fr3] [--cartesian-share 0.3] [--malformed-share 0.03]

Writes ``out/joint/`` (1 kHz joint trajectories, CSV and NPZ, README "File formats"),
``out/cartesian/`` (Cartesian path CSVs ``t,x,y,z,qx,qy,qz,qw`` sampled at 10–1000 Hz) and
``out/manifest.csv`` (file, family, intended = compliant / infeasible / malformed,
duration, rate). ``intended`` is what the generator aimed for, not a verdict: only the
validator decides (a "smooth" motion can still break, e.g., a Cartesian limit).

Joint trajectory families (file i is drawn from its own generator seeded with (seed, i), so
a file does not depend on ``--count``):

* ``smooth``: rest-to-rest septic moves between random configurations near the home pose,
  with pauses, each move timed so its peak joint velocity / acceleration / jerk is a random
  30–80 % of the safe limit (closed form: peak = Δ·max|s⁽ⁿ⁾|/Tⁿ).
* ``streamed``: smooth Cartesian targets with teleop noise (a low-passed random walk plus
  1 kHz jitter) streamed through :class:`qpik.StreamingIK`, then stopped to rest.
* ``fast``: a smooth motion played 4–8× too fast.
* ``noisy``: a smooth motion with raw 1 kHz sensor noise on the joints (a recorded
  joint-state log replayed as commands): jerk far above the limit.
* ``glitch``: a smooth motion with a sudden step on one joint (a dropped sample).
* ``cut``: a smooth motion cut off mid-move (does not end at rest).

Cartesian path families (start at the flange pose of a random configuration near home):
``pick`` (approach above an object, descend, pause, lift, carry, place) and ``wander``
(waypoints at varied speeds with pauses), with teleop noise on half of them; ``rush``
(the same at 8–15× the speed: infeasible as timed) and ``reach`` (a waypoint 1.3 m out:
unreachable).

Malformed files: a non-numeric cell, a missing column, a NaN, non-uniform time steps, an
empty file, a truncated NPZ, an NPZ with wrong array names, a zero quaternion, time going
backwards.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

from qpik.geometry import so3_exp
from qpik.io import save_cartesian_path, save_joint_trajectory
from qpik.paths import home_configuration, smooth_step_derivatives
from qpik.robot import Robot

DT = 1e-3  # s, the FCI's control period
#: Cartesian sample rates (Hz) of recorded demonstrations
RATES = (10, 20, 30, 50, 100, 200, 500, 1000)

_x = np.linspace(0.0, 1.0, 20001)[1:-1]
#: peak |s'|, |s''|, |s'''| of the septic rest-to-rest law on x ∈ [0, 1]
SEPTIC_PEAKS = tuple(float(np.max(np.abs(d))) for d in smooth_step_derivatives(_x)[1:])

JOINT_FAMILIES = {"smooth": 0.42, "streamed": 0.10, "fast": 0.14, "noisy": 0.14, "glitch": 0.10, "cut": 0.10}
CARTESIAN_FAMILIES = {"pick": 0.45, "wander": 0.35, "rush": 0.12, "reach": 0.08}
INFEASIBLE = {"fast", "noisy", "glitch", "cut", "rush", "reach"}


# ------------------------------------------------------------------------ joint motions
def random_configuration(robot: Robot, rng: np.random.Generator, spread: float) -> np.ndarray:
    """home + uniform offsets of ±spread rad, kept 0.2 rad inside the joint limits and on
    home's side of q_elbow_flip."""
    jl = robot.joint_limits
    q = home_configuration(robot) + rng.uniform(-spread, spread, 7)
    q = np.clip(q, jl.position_min + 0.2, jl.position_max - 0.2)
    q[3] = min(q[3], robot.q_elbow_flip - 0.2)
    return q


#: m, an upper bound of the distance from any joint axis to the flange (FR3/Panda reach 0.855 m)
LEVER_ARM = 1.0


def move_duration(robot: Robot, delta: np.ndarray, fraction: float) -> float:
    """Shortest septic move duration T (s, whole ticks) whose peak joint velocity,
    acceleration and jerk stay within ``fraction`` of the safe limits,
    T ≥ (|Δⱼ|·max|s⁽ⁿ⁾| / (fraction·limitₙ))^(1/n) for n = 1, 2, 3 and every joint j,
    and whose Cartesian rotation and translation velocity stay within ``fraction`` of the
    Cartesian limits by the bound |ω| ≤ Σⱼ|dqⱼ|, |v| ≤ LEVER_ARM·Σⱼ|dqⱼ| (the same for
    acceleration, leaving out the quadratic velocity terms — which is why ``fraction`` < 1)."""
    sl, cl = robot.safe_joint_limits, robot.safe_cartesian_limits
    d = np.abs(delta)
    need = [np.max(d * SEPTIC_PEAKS[n - 1] / (fraction * lim)) ** (1.0 / n)
            for n, lim in ((1, sl.velocity_max), (2, sl.acceleration_max), (3, sl.jerk_max))]
    total = float(np.sum(d))
    for n, rot, trans in ((1, cl.rotation_velocity_max, cl.translation_velocity_max),
                          (2, cl.rotation_acceleration_max, cl.translation_acceleration_max)):
        need.append((total * SEPTIC_PEAKS[n - 1] / (fraction * min(rot, trans / LEVER_ARM))) ** (1.0 / n))
    return max(0.2, math.ceil(max(need) / DT) * DT)


def septic_move(q_a: np.ndarray, q_b: np.ndarray, duration: float) -> np.ndarray:
    """Commands at t = dt..T of q_a + (q_b − q_a)·s(t/T)."""
    t = np.arange(1, int(round(duration / DT)) + 1) * DT
    s = smooth_step_derivatives(t / duration)[0]
    return q_a + (q_b - q_a) * s[:, None]


def smooth_motion(robot: Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(q_start, commands): 1–3 moves between random configurations with pauses, at rest at the end."""
    q = random_configuration(robot, rng, 0.4)
    q_start, parts = q.copy(), []
    for _ in range(rng.integers(1, 4)):
        target = random_configuration(robot, rng, 0.5)
        parts.append(septic_move(q, target, move_duration(robot, target - q, rng.uniform(0.3, 0.8))))
        parts.append(np.tile(target, (int(rng.integers(0, 400)) + 3, 1)))  # pause (≥ 3 ticks: at rest)
        q = target
    return q_start, np.vstack(parts)


def streamed_motion(robot: Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Teleop-like Cartesian targets (smooth drift + noise) through StreamingIK, stopped to rest."""
    from qpik.stream import StreamingIK

    q_start = random_configuration(robot, rng, 0.3)
    T0 = robot.fk(q_start)
    n = int(rng.uniform(1.5, 3.0) / DT)
    drift = np.cumsum(rng.normal(0.0, 1.0, (n, 3)), axis=0)
    drift = _low_pass(drift, 0.002) * rng.uniform(0.0005, 0.002)  # m
    noise = rng.normal(0.0, rng.uniform(0.0, 0.5e-3), (n, 3))
    ik = StreamingIK(robot, q_start)
    target = T0.copy()
    commands = []
    for k in range(n):
        target[:3, 3] = T0[:3, 3] + drift[k] + noise[k]
        commands.append(ik.step(target).q.copy())
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step(None).q.copy())
    commands += [commands[-1]] * 2
    return q_start, np.array(commands)


def joint_file(robot: Robot, family: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    if family == "streamed":
        return streamed_motion(robot, rng)
    q_start, q = smooth_motion(robot, rng)
    if family == "fast":  # the same samples played faster: resample the motion at speed× time
        speed = rng.uniform(4.0, 8.0)
        src = np.arange(len(q))
        at = np.arange(0.0, len(q) - 1, speed)
        q = np.column_stack([np.interp(at, src, q[:, j]) for j in range(7)])
        q = np.vstack([q, q[-1], q[-1], q[-1]])
    elif family == "noisy":
        q = q + rng.normal(0.0, rng.uniform(1e-5, 2e-4), q.shape)
        q = np.vstack([q, q[-1], q[-1]])
    elif family == "glitch":
        k = int(rng.integers(len(q) // 4, 3 * len(q) // 4))
        q = q.copy()
        q[k:, int(rng.integers(0, 7))] += rng.choice([-1, 1]) * rng.uniform(0.002, 0.05)
    elif family == "cut":
        q = q[: int(rng.integers(len(q) // 5, len(q) // 2))]
    return q_start, q


# ------------------------------------------------------------------------ Cartesian paths
def _low_pass(x: np.ndarray, alpha: float) -> np.ndarray:
    """First-order low pass along axis 0, y[k] = y[k−1] + α (x[k] − y[k−1])."""
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        y[k] = y[k - 1] + alpha * (x[k] - y[k - 1])
    return y


def teleop_noise(rng: np.random.Generator, n: int, alpha: float) -> np.ndarray:
    """(n, 3) white noise through three cascaded first-order low passes (a smooth hand
    drift: its jerk stays bounded), starting at 0, scaled to unit standard deviation."""
    x = np.vstack([np.zeros((1, 3)), rng.normal(0.0, 1.0, (n - 1, 3))])
    for _ in range(3):
        x = _low_pass(x, alpha)
    return x / max(float(np.std(x)), 1e-12)


def _waypoints(family: str, p0: np.ndarray, rng: np.random.Generator) -> list[tuple[np.ndarray, float]]:
    """(position m, pause s) waypoints after the start p0."""
    if family in ("pick", "rush"):
        obj = p0 + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.12, -0.05)])
        place = p0 + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.0)])
        above = obj + [0, 0, rng.uniform(0.05, 0.1)]
        return [(above, rng.uniform(0.0, 0.3)), (obj, rng.uniform(0.2, 0.8)), (above, 0.0),
                (place + [0, 0, 0.06], 0.0), (place, rng.uniform(0.2, 0.5)), (place + [0, 0, 0.06], 0.0)]
    out = [(p0 + rng.uniform(-0.12, 0.12, 3), rng.choice([0.0, rng.uniform(0.1, 0.6)]))
           for _ in range(int(rng.integers(2, 4)))]
    if family == "reach":
        out.insert(1, (np.array([1.3, 0.0, 0.4]), 0.0))
    return out


def cartesian_file(robot: Robot, family: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(times (N,) s, poses (N, 4, 4)) of one recorded demonstration at a random rate."""
    q0 = random_configuration(robot, rng, 0.25)
    T0 = robot.fk(q0)
    p, pieces_t, pieces_p = T0[:3, 3].copy(), [np.zeros(1)], [T0[:3, 3][None]]
    t = 0.0
    speed_scale = rng.uniform(8.0, 15.0) if family == "rush" else 1.0
    for target, pause in _waypoints(family, p, rng):
        dist = float(np.linalg.norm(target - p))
        shortest = 0.08 if family == "rush" else 0.8  # s per leg
        duration = max(shortest, dist / (rng.uniform(0.05, 0.15) * speed_scale))  # mean speed 5–15 cm/s
        tt = np.arange(1, int(math.ceil(duration / DT)) + 1) * DT
        s = smooth_step_derivatives(tt / duration)[0]
        pieces_t.append(t + tt)
        pieces_p.append(p + (target - p) * s[:, None])
        t += tt[-1]
        if pause > 0:
            hold = np.arange(1, int(pause / DT) + 1) * DT
            pieces_t.append(t + hold)
            pieces_p.append(np.tile(target, (len(hold), 1)))
            t += hold[-1]
        p = target
    hold = np.arange(1, 301) * DT  # the demonstration ends with the arm still for 0.3 s
    pieces_t.append(t + hold)
    pieces_p.append(np.tile(p, (len(hold), 1)))
    times, pos = np.concatenate(pieces_t), np.vstack(pieces_p)
    n = len(times)
    yaw = rng.uniform(-0.35, 0.35) * smooth_step_derivatives(times / times[-1])[0]  # up to ±20° about z
    rotvec = np.zeros((n, 3))
    rotvec[:, 2] = yaw
    if rng.random() < 0.5:  # teleop: hand drift, faded in and out over the first and last 0.3 s
        fade = (smooth_step_derivatives(times / 0.3)[0] * smooth_step_derivatives((times[-1] - times) / 0.3)[0])[:, None]
        pos = pos + fade * teleop_noise(rng, n, 0.01) * rng.uniform(0.5e-3, 2e-3)
        rotvec = rotvec + fade * teleop_noise(rng, n, 0.01) * math.radians(rng.uniform(0.1, 0.5))
    rate = int(rng.choice(RATES))
    step = max(1, int(round(1.0 / (rate * DT))))
    idx = np.arange(0, n, step)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    poses = np.tile(np.eye(4), (len(idx), 1, 1))
    poses[:, :3, 3] = pos[idx]
    for k, i in enumerate(idx):
        poses[k, :3, :3] = so3_exp(rotvec[i]) @ T0[:3, :3]
    return times[idx], poses


# ------------------------------------------------------------------------ malformed files
def malformed_file(path_stem: Path, kind: int, rng: np.random.Generator, robot: Robot) -> Path:
    """One of nine kinds of broken file (joint or Cartesian), written next to the good ones."""
    q_start, q = smooth_motion(robot, rng)
    q = q[:200]
    if kind in (5, 6):  # NPZ
        path = path_stem.with_suffix(".npz")
        save_joint_trajectory(path, q_start, q)
        if kind == 5:
            data = path.read_bytes()
            path.write_bytes(data[: len(data) // 2])
        else:
            np.savez(path, time=np.arange(len(q)) * DT, joints=q)
        return path
    if kind in (7, 8):  # Cartesian
        path = path_stem.with_suffix(".csv")
        times, poses = cartesian_file(robot, "wander", rng)
        save_cartesian_path(path, times, poses)
        lines = path.read_text().splitlines()
        k = int(rng.integers(2, len(lines)))
        cells = lines[k].split(",")
        if kind == 7:
            cells[4:8] = ["0.0"] * 4
        else:
            cells[0] = repr(float(lines[k - 1].split(",")[0]) - 0.01) if k > 1 else "-1"
        lines[k] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
        return path
    path = path_stem.with_suffix(".csv")
    save_joint_trajectory(path, q_start, q)
    lines = path.read_text().splitlines()
    k = int(rng.integers(2, len(lines)))
    cells = lines[k].split(",")
    if kind == 0:
        cells[3] = "0.1.2"
    elif kind == 1:
        cells = cells[:-1]
    elif kind == 2:
        cells[5] = "nan"
    elif kind == 3:
        cells[0] = repr(float(cells[0]) + 0.4 * DT)
    if kind == 4:
        path.write_text("")
    else:
        lines[k] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------------ main
def _pick(families: dict[str, float], rng: np.random.Generator) -> str:
    names = list(families)
    w = np.array([families[n] for n in names])
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def generate(out: Path, count: int = 1000, seed: int = 0, robot_name: str = "fr3", cartesian_share: float = 0.3,
             malformed_share: float = 0.03, progress: bool = False) -> list[dict]:
    """Write ``count`` files under ``out`` (see the module docstring). Returns the manifest rows."""
    robot = Robot.load(robot_name)
    (out / "joint").mkdir(parents=True, exist_ok=True)
    (out / "cartesian").mkdir(parents=True, exist_ok=True)
    manifest = []
    for i in range(count):
        rng = np.random.default_rng([seed, i])
        u = rng.random()
        if u < malformed_share:
            kind = int(rng.integers(0, 9))
            folder = "cartesian" if kind in (7, 8) else "joint"
            path = malformed_file(out / folder / f"broken_{i:05d}", kind, rng, robot)
            manifest.append({"file": str(path.relative_to(out)), "family": f"malformed_{kind}",
                             "intended": "malformed", "duration": math.nan, "rate": math.nan})
        elif u < malformed_share + cartesian_share:
            family = _pick(CARTESIAN_FAMILIES, rng)
            times, poses = cartesian_file(robot, family, rng)
            path = save_cartesian_path(out / "cartesian" / f"{family}_{i:05d}.csv", times, poses)
            rate = (len(times) - 1) / times[-1] if times[-1] > 0 else math.nan
            manifest.append({"file": str(path.relative_to(out)), "family": family,
                             "intended": "infeasible" if family in INFEASIBLE else "compliant",
                             "duration": float(times[-1]), "rate": round(rate, 1)})
        else:
            family = _pick(JOINT_FAMILIES, rng)
            q_start, q = joint_file(robot, family, rng)
            suffix = ".npz" if rng.random() < 0.3 else ".csv"
            path = save_joint_trajectory(out / "joint" / f"{family}_{i:05d}{suffix}", q_start, q)
            manifest.append({"file": str(path.relative_to(out)), "family": family,
                             "intended": "infeasible" if family in INFEASIBLE else "compliant",
                             "duration": len(q) * DT, "rate": 1000.0})
        if progress and (i + 1) % 100 == 0:
            print(f"{i + 1}/{count} files", file=sys.stderr)
    with open(out / "manifest.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["file", "family", "intended", "duration", "rate"])
        writer.writeheader()
        writer.writerows(manifest)
    return manifest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="dataset", help="output folder (default: dataset)")
    p.add_argument("--count", type=int, default=1000, help="number of files (default 1000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--robot", default="fr3")
    p.add_argument("--cartesian-share", type=float, default=0.3, help="share of Cartesian paths (default 0.3)")
    p.add_argument("--malformed-share", type=float, default=0.03, help="share of malformed files (default 0.03)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    rows = generate(Path(args.out), args.count, args.seed, args.robot, args.cartesian_share, args.malformed_share,
                    progress=True)
    by = {}
    for r in rows:
        by[r["intended"]] = by.get(r["intended"], 0) + 1
    print(f"wrote {len(rows)} files to {args.out} in {time.perf_counter() - t0:.1f} s: "
          + ", ".join(f"{n} {k}" for k, n in sorted(by.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
