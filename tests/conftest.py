"""Shared fixtures (the two robots, example-robot-data's Panda URDF), the per-run hypothesis seed,
and the check every streaming test makes (:func:`assert_stream_ok`)."""

from __future__ import annotations

import os
import time
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np
import pytest

from qpik.robot import Robot
from qpik.stream import BLENDED, RESCUE


SEED_VARIABLE = "QPIK_HYPOTHESIS_SEED"


def hypothesis_seed() -> int:
    """This run's seed for the fresh hostile streams: $QPIK_HYPOTHESIS_SEED, else chosen from the
    time in pytest_configure (and exported, so pytest-xdist's workers share it)."""
    return int(os.environ[SEED_VARIABLE])


def pytest_configure(config) -> None:
    worker = getattr(config, "workerinput", None)  # a pytest-xdist worker: the controller's seed
    if worker is not None and SEED_VARIABLE in worker:
        os.environ[SEED_VARIABLE] = worker[SEED_VARIABLE]
    os.environ.setdefault(SEED_VARIABLE, str(int(time.time() * 1000) % 2**31))


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """pytest-xdist: hand this run's seed to every worker."""
    node.workerinput[SEED_VARIABLE] = os.environ[SEED_VARIABLE]


def pytest_report_header(config) -> str:
    return f"qpik fresh hostile streams: {SEED_VARIABLE}={hypothesis_seed()} (set it to replay this run)"


@pytest.fixture(scope="session")
def fr3() -> Robot:
    return Robot.load("fr3")


@pytest.fixture(scope="session")
def panda() -> Robot:
    return Robot.load("panda")


@pytest.fixture(scope="session", params=["fr3", "panda"])
def robot(request) -> Robot:
    """Each of the two robots in turn (tests that must hold for both)."""
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="session")
def panda_urdf() -> Path:
    """panda_description/urdf/panda.urdf of the example-robot-data wheel (installed under the
    cmeel prefix, located through the distribution's file list; its Python module is not importable)."""
    try:
        dist = distribution("example-robot-data")
    except PackageNotFoundError:
        pytest.fail("example-robot-data (a test dependency) is not installed")
    for f in dist.files or []:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            return Path(dist.locate_file(f))
    pytest.fail("panda.urdf not found in example-robot-data")


# ---------------------------------------------------------------------- streaming claims
#: relative tolerances of the Cartesian per-axis rows. The rows are linear in Δ at the zero-jerk
#: prediction (qpik/limits/cartesian.py); the validator's differences of the actual poses leave
#: out the second-order terms: for translation ~|Δ|²·|∂²p/∂q²| ≲ 2e-10 m against row bounds of
#: ≥ 2.6e-6 m (one tick of the per-axis jerk limit), i.e. ≲ 1e-4; for rotation the first
#: Baker–Campbell–Hausdorff term ½|log(R₀Rₖᵀ)|·|J_ω Δ|, relative ≲ ½·ω_max·dt ≈ 1.3e-3, bounded
#: here by ω_max·dt = 2.5e-3. Measured on the hostile corpus: 4.3e-7 (translation acceleration)
#: and 7.1e-4 (rotation jerk). Both are far below the config's 2 % margin, which is what this
#: check must resolve.
CARTESIAN_TRANSLATION_TOLERANCE = 1e-4
CARTESIAN_ROTATION_TOLERANCE = 2.5e-3

# validator conditions judged against the safe limits; the joint limits are clipped exactly
# (relaxed in the order position, velocity, acceleration when StreamingIK declares them
# contradictory — jerk never), the Cartesian norms follow from the per-axis cube below
RELAXABLE_JOINT_CONDITIONS = ("joint_position", "joint_velocity", "joint_acceleration", "elbow_velocity",
                              "elbow_acceleration", "start")
STRICT_JOINT_CONDITIONS = ("joint_jerk", "elbow_jerk")
# reasons with which StreamingIK declares that it did not keep a class of its own limits this tick
# (a stop verified at the spec limits after a lost packet keeps the spec, not the safe limits)
JOINT_EXCEPTIONS = ("joint limits contradict", RESCUE)
# (a blend of a refused QP command with the certified stop's next one is the QP's no more: its
# axes may leave the cube, its norms are verified like the stop's)
CARTESIAN_EXCEPTIONS = ("Cartesian rows contradict", "following the certified stop", BLENDED, RESCUE)
# the Cartesian norm conditions at the SAFE limits hold on every tick, exceptions or not: the
# certified stop (qpik/limits/certified_stop.py) verifies each emitted command against them
CARTESIAN_NORM_CONDITIONS = tuple(f"cartesian_{kind}_{signal}" for kind in ("translation", "rotation")
                                  for signal in ("velocity", "acceleration", "jerk"))


def extrapolation_ticks(run, n: int) -> np.ndarray:
    """Ticks the robot extrapolated after a lost packet and the three after each (their
    differences span the robot's extrapolation). The robot extrapolates from its own finite
    differences while StreamingIK replays its exact state and keeps it while the two agree
    within 1e-9 rad and 1e-6 rad/s (qpik/stream.py, _sync_to_robot); the difference (measured
    up to 2.2e-12 rad at 30 % packet loss) shows in these ticks' jerk and acceleration as up to
    2.3e-7 of the safe limits: beyond round-off, so the joint claims are not judged there (the
    spec check still is)."""
    mask = np.zeros(n, bool)
    for k in getattr(run, "lost_ticks", ()):
        mask[k:k + 4] = True
    return mask


def exempt_ticks(run, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per tick of ``run.commands`` (a qpik.playback.Playback or anything with ``outputs`` and
    ``lost_ticks``): (joint, Cartesian) masks of the ticks whose limits the controller did not
    claim — ticks the robot extrapolated after a lost packet, and ticks whose reason declares
    an exception (JOINT_EXCEPTIONS, CARTESIAN_EXCEPTIONS)."""
    joint, cartesian = np.zeros(n, bool), np.zeros(n, bool)
    lost = set(getattr(run, "lost_ticks", ()))
    joint[list(lost)] = cartesian[list(lost)] = True
    joint |= extrapolation_ticks(run, n)
    ticks = [k for k in range(n) if k not in lost]
    if not hasattr(run, "outputs"):  # no step() outputs recorded: no exception declared, none granted
        return joint, cartesian
    outputs = list(run.outputs)
    assert len(outputs) == len(ticks), "every command the robot saw is either lost or one step() output"
    for k, cmd in zip(ticks, outputs):
        joint[k] |= any(r in cmd.reason for r in JOINT_EXCEPTIONS)  # |=: keep the extrapolation ticks
        cartesian[k] |= any(r in cmd.reason for r in CARTESIAN_EXCEPTIONS)
    return joint, cartesian


def reason_ticks(run, n: int, reasons) -> np.ndarray:
    """Per tick of ``run.commands``: whether its step() output's reason names one of ``reasons``
    (lost ticks: False)."""
    mask = np.zeros(n, bool)
    if run is None or not hasattr(run, "outputs"):
        return mask
    lost = set(getattr(run, "lost_ticks", ()))
    ticks = [k for k in range(n) if k not in lost]
    for k, cmd in zip(ticks, run.outputs):
        mask[k] = any(r in cmd.reason for r in reasons)
    return mask


def cartesian_axis_ratios(robot, commands: np.ndarray, q_start: np.ndarray, dt: float = 1e-3,
                          frame: str | None = None) -> dict[str, np.ndarray]:
    """Per tick, the largest |component| of the end effector's translation and rotation velocity,
    acceleration and jerk (the validator's differences) over the per-axis bound StreamingIK's
    Cartesian rows keep (qpik/limits/cartesian.py): acceleration and jerk in the base frame
    against the safe norm limit / √3 (the inscribed cube); velocity in the row frame aligned
    with the previous tick's velocity against the box (0.95, 0.22, 0.22) × the safe limit."""
    from qpik.check import _backward_differences, _rotation_velocity
    from qpik.limits.cartesian import VELOCITY_ACROSS, VELOCITY_ALONG, row_frames

    frame = frame or robot.ee_frame
    kin, c = robot.kinematics, robot.safe_cartesian_limits
    pos, rot = kin.fk_many(commands, frame)
    T0 = kin.fk(q_start, frame)
    v, a, j = _backward_differences(pos, T0[:3, 3], dt)
    w = _rotation_velocity(rot, T0[:3, :3], dt)
    al = np.diff(np.vstack([np.zeros((1, 3)), w]), axis=0) / dt  # ω[-1] = 0, as the validator
    wj = np.diff(np.vstack([np.zeros((1, 3)), al]), axis=0) / dt
    out = {}
    for name, value, limit in (("translation_acceleration", a, c.translation_acceleration_max),
                               ("translation_jerk", j, c.translation_jerk_max),
                               ("rotation_acceleration", al, c.rotation_acceleration_max),
                               ("rotation_jerk", wj, c.rotation_jerk_max)):
        out[name] = np.abs(value).max(axis=1) / (limit / np.sqrt(3.0))
    widths = np.array([VELOCITY_ALONG, VELOCITY_ACROSS, VELOCITY_ACROSS])
    frames = np.stack([np.eye(3), np.eye(3)])
    previous = np.zeros(6)
    ratios = np.empty((len(v), 2))
    for k in range(len(v)):
        row_frames(previous, frames)  # the frame the controller used at tick k: aligned with tick k−1
        ratios[k, 0] = np.max(np.abs(frames[0].T @ v[k]) / (widths * c.translation_velocity_max))
        ratios[k, 1] = np.max(np.abs(frames[1].T @ w[k]) / (widths * c.rotation_velocity_max))
        previous = np.concatenate([v[k], w[k]])
    out["translation_velocity"], out["rotation_velocity"] = ratios[:, 0], ratios[:, 1]
    return out


def claim_violations(robot, commands, q_start, run=None, elbow_flip_margin: float = 0.05) -> list[str]:
    """What StreamingIK claims it keeps (qpik/limits/joint.py, cartesian.py), judged tick by tick,
    outside the ticks it declares exempt (:func:`exempt_ticks`):

    * every joint limit against the SAFE limits (validator with ``limits="safe"``, relative
      tolerance 1e-9): positions, velocities with the FR3 curve at the previous and the new
      position, accelerations, jerks, joint 3 under the elbow caps, the start step (a joint
      started outside the safe range may stay as far out as it started);
    * joint 4 keeps ``elbow_flip_margin`` (rad) from q_elbow_flip on q_start's side (or stays
      no closer than q_start, if that started closer);
    * each Cartesian axis within the safe norm limit / √3 (the rows' linearisation tolerances
      CARTESIAN_*_TOLERANCE; the norm limits follow);
    * the Cartesian norms within the safe limits on EVERY tick but the robot's extrapolations
      and the stops verified at the spec limits after them (the certified stop's claim,
      exceptions included).

    Returns one line per broken claim (empty: every claim kept)."""
    from qpik.check import check_trajectory

    commands = np.asarray(commands, dtype=float)
    q_start = np.asarray(q_start, dtype=float)
    n = len(commands)
    joint_exempt, cart_exempt = exempt_ticks(run, n) if run is not None else (np.zeros(n, bool),) * 2
    lost = extrapolation_ticks(run, n)
    report = check_trajectory(robot, commands, q_start, limits="safe")
    problems = []
    # a joint the caller starts outside the safe range (inside the spec's) is the caller's: it
    # may stay as far out as it started, never further (the start step is the jerk at tick 0)
    safe = robot.safe_joint_limits
    centre, half = 0.5 * (safe.position_max + safe.position_min), 0.5 * (safe.position_max - safe.position_min)
    allowed = np.maximum(half, np.abs(q_start - centre)) * (1.0 + 1e-9)
    beyond = np.abs(commands - centre) > allowed
    for name in RELAXABLE_JOINT_CONDITIONS + STRICT_JOINT_CONDITIONS:
        exempt = joint_exempt if name in RELAXABLE_JOINT_CONDITIONS else lost
        mask = report.mask(name)
        if name == "joint_position":
            mask = mask & beyond
        elif name == "start" and np.any(np.abs(q_start - centre) >= half):
            mask = np.zeros_like(mask)
        bad = np.flatnonzero(mask.any(axis=1) & ~exempt)
        if bad.size:
            problems.append(f"safe {name}: {bad.size} ticks, first {bad[0]}, worst ratio {report[name].worst_ratio:.12g}")
    flip = robot.q_elbow_flip
    side = 1.0 if q_start[3] > flip else -1.0
    keep = min(elbow_flip_margin, side * (q_start[3] - flip))
    distance = side * (commands[:, 3] - flip)
    extrapolated = np.zeros(n, bool)  # the robot's own commands after a lost packet: not qpik's claim
    extrapolated[list(getattr(run, "lost_ticks", ()))] = True
    bad = np.flatnonzero((distance < keep - 1e-12) & ~extrapolated)
    if bad.size:
        problems.append(f"joint 4 within {elbow_flip_margin} rad of q_elbow_flip: {bad.size} ticks, first {bad[0]}, "
                        f"closest {distance.min():.6g} rad")
    for name, ratio in cartesian_axis_ratios(robot, commands, q_start).items():
        tolerance = CARTESIAN_ROTATION_TOLERANCE if name.startswith("rotation") else CARTESIAN_TRANSLATION_TOLERANCE
        bad = np.flatnonzero((ratio > 1.0 + tolerance) & ~cart_exempt)
        if bad.size:
            problems.append(f"cube {name}: {bad.size} ticks, first {bad[0]}, worst ratio {ratio[bad].max():.12g}")
    rescued = reason_ticks(run, n, (RESCUE,))  # those keep the spec, not the safe limits
    for name in CARTESIAN_NORM_CONDITIONS:
        bad = np.flatnonzero(report.mask(name).any(axis=1) & ~(lost | rescued))
        if bad.size:
            problems.append(f"safe {name}: {bad.size} ticks, first {bad[0]}, worst ratio {report[name].worst_ratio:.12g}")
    return problems


def assert_stream_ok(robot, run, q_start=None, commands=None, at_rest: bool = True,
                     elbow_flip_margin: float = 0.05, scene=None) -> None:
    """The check every streaming test makes: the robot accepts the commands the robot saw
    (validator, SPEC limits) AND StreamingIK kept the limits it claims (:func:`claim_violations`);
    with ``at_rest`` the motion ends at rest with three identical commands. ``run``: a
    qpik.playback.Playback (or ``commands`` and ``q_start`` given explicitly, ``run`` may then
    hold the step() outputs for the exemptions, or be None). ``scene``: also judge the
    distances to it (qpik.Scene; self-collision is always judged)."""
    from qpik.check import check_trajectory

    commands = np.asarray(run.commands if commands is None else commands, dtype=float)
    q_start = np.asarray(run.q_start if q_start is None else q_start, dtype=float)
    report = check_trajectory(robot, commands, q_start, scene=scene)
    ok = report.ok if at_rest else all(c.passed for c in report.conditions
                                       if c.kind in ("necessary", "start", "scene"))
    assert ok, report.table()
    problems = claim_violations(robot, commands, q_start, run, elbow_flip_margin)
    assert not problems, "StreamingIK broke its own (safe) limits:\n" + "\n".join(problems)
    if at_rest:
        if run is not None and hasattr(run, "reached_rest"):
            assert run.reached_rest
        assert np.array_equal(commands[-1], commands[-2]) and np.array_equal(commands[-2], commands[-3])
