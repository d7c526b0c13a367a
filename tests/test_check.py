"""The validator names exactly the condition a trajectory violates, with the right joint and tick.

Each planted violation sits in an otherwise compliant rest-to-rest motion. Where a violation
physically implies another (an elbow signal is joint 3, whose joint limits equal the elbow
column), the expected set contains both.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qpik.check import CONDITIONS, TrajectoryInputError, check_trajectory
from qpik.paths import HOME, smooth_step
from qpik.robot import Robot

DT = 1e-3
LEAD = 5  # rest ticks before a jerk pattern starts
STRETCHED = np.array([0.0, 1.2, 0.0, -0.5, 0.0, 1.9, 0.785])  # flange ~0.82 m from the base axis
# HOME with the elbow opened: at the joint-2 limit the home elbow puts link 6 into link 1 (self-collision)
OPENED = np.array([0.0, -np.pi / 4, 0.0, -1.5, 0.0, np.pi / 2, np.pi / 4])


# ---------------------------------------------------------------------- trajectory builders
def septic(q_a: np.ndarray, q_b: np.ndarray, duration: float) -> np.ndarray:
    """Commands q(t) = q_a + (q_b − q_a) s(t/T) at t = dt..T, then q_b twice more (ends at rest)."""
    t = np.arange(1, int(round(duration / DT)) + 1) * DT
    q = q_a + (q_b - q_a) * smooth_step(t / duration)[:, None]
    return np.vstack([q, q[-1], q[-1]])


def from_jerk(q0: np.ndarray, jerk: np.ndarray, hold: int = 3) -> np.ndarray:
    """Commands whose third backward difference is ``jerk`` (M×7, rad/s³), after LEAD rest ticks,
    followed by ``hold`` zero-jerk ticks."""
    jerk = np.vstack([np.zeros((LEAD, 7)), jerk, np.zeros((hold, 7))])
    ddq = np.cumsum(jerk, axis=0) * DT
    dq = np.cumsum(ddq, axis=0) * DT
    return q0 + np.cumsum(dq, axis=0) * DT


def acceleration_pulse(jerk: np.ndarray, ramp: int, hold: int) -> np.ndarray:
    """Piecewise-constant jerk, rest to rest: acceleration ramps to ramp·jerk·dt, holds, ramps to
    the opposite value, holds, returns to 0 (velocity back to 0)."""
    return np.array([jerk] * ramp + [0 * jerk] * hold + [-jerk] * (2 * ramp) + [0 * jerk] * hold + [jerk] * ramp)


def jerk_pulse(jerk: np.ndarray) -> np.ndarray:
    """Four ticks of jerk ±j: acceleration j·dt for one tick, then −j·dt, back to rest."""
    return np.array([jerk, -jerk, -jerk, jerk])


def with_joints(base: np.ndarray, **joints: float) -> np.ndarray:
    """Copy of ``base`` with joints set by 1-based name, e.g. with_joints(HOME, j1=0.5)."""
    out = np.array(base, dtype=float)
    for name, value in joints.items():
        out[int(name[1:]) - 1] = value
    return out


def jerk_vector(**joints: float) -> np.ndarray:
    return with_joints(np.zeros(7), **joints)


def failing(report) -> set[str]:
    return {c.name for c in report.failed() if c.kind != "recommended"}


def reference_differences(q: np.ndarray, q_start: np.ndarray):
    """Independent backward differences for the expectations (a plain loop)."""
    hist = [q_start] * 3 + list(q)
    dq = [(hist[i] - hist[i - 1]) / DT for i in range(1, len(hist))]
    ddq = [(dq[i] - dq[i - 1]) / DT for i in range(1, len(dq))]
    dddq = [(ddq[i] - ddq[i - 1]) / DT for i in range(1, len(ddq))]
    return np.array(dq[2:]), np.array(ddq[1:]), np.array(dddq)


def first_violation(values: np.ndarray, limit: np.ndarray) -> tuple[int, int]:
    ticks, joints = np.nonzero(np.abs(values) >= limit)
    return int(ticks[0]), int(joints[ticks == ticks[0]][0]) + 1


# ---------------------------------------------------------------------- compliant motion
def compliant_motion(robot: Robot, q0: np.ndarray) -> np.ndarray:
    """Jerk-limited rest-to-rest motion of all joints: piecewise-constant jerk of 0.2–0.4 % of
    each joint's jerk limit (FR3: 10–20 rad/s³) for 60 ticks, so accelerations of 0.6–1.2 rad/s²
    (Panda joints: up to 2.4), held 0.3 s; alternating directions."""
    signs = np.array([1, -1, 1, 1, -1, -1, 1], dtype=float)
    jerk = 0.04 * robot.joint_limits.jerk_max * signs * np.linspace(0.5, 1.0, 7) * 0.1
    return from_jerk(q0, acceleration_pulse(jerk, ramp=60, hold=300))


@pytest.mark.parametrize("name", ["fr3", "panda"])
@pytest.mark.parametrize("tool", ["flange", "hand"])
def test_compliant_motion_passes_everything(name: str, tool: str):
    robot = Robot.load(name, tool=tool)
    q = compliant_motion(robot, HOME)
    report = check_trajectory(robot, q, HOME)
    assert report.ok and report.recommended_ok, report.table()
    assert report.frame == tool
    # it is a real motion, not a trivial one: joints move by tenths of a radian
    assert np.max(np.abs(q[-1] - HOME)) > 0.1
    assert report["joint_acceleration"].worst_ratio > 0.05
    assert max(c.worst_ratio for c in report.conditions if c.kind == "necessary" and c.name != "joint_position") < 0.9


def test_signals_match_the_robot_differences(fr3):
    q = compliant_motion(fr3, HOME)
    report = check_trajectory(fr3, q, HOME)
    dq, ddq, dddq = reference_differences(q, HOME)
    np.testing.assert_allclose(report.dq, dq, atol=1e-9)
    np.testing.assert_allclose(report.ddq, ddq, atol=1e-6)
    np.testing.assert_allclose(report.dddq, dddq, atol=1e-3)
    k = 400
    np.testing.assert_allclose(report.tau[k], fr3.inverse_dynamics(q[k], dq[k], ddq[k]), atol=1e-9)
    assert report.n_ticks == len(q)


# ---------------------------------------------------------------------- planted violations
def _scenarios():
    fr3, panda = "fr3", "panda"
    s = {}
    # joint position: approach the limit slowly (Panda: constant velocity bounds)
    s["position_panda_j1"] = (panda, with_joints(HOME, j1=2.80), septic(with_joints(HOME, j1=2.80), with_joints(HOME, j1=2.90), 2.0),
                              {"joint_position"}, ("joint_position", 1))
    # FR3 joint 2 keeps a positive velocity bound up to 1.7841 > q_max = 1.7837: crossing q_max slowly is possible
    s["position_fr3_j2"] = (fr3, with_joints(OPENED, j2=1.7830), septic(with_joints(OPENED, j2=1.7830), with_joints(OPENED, j2=1.7839), 2.0),
                            {"joint_position"}, ("joint_position", 2))
    s["velocity_panda_j1"] = (panda, with_joints(HOME, j1=-1.0), septic(with_joints(HOME, j1=-1.0), with_joints(HOME, j1=1.0), 1.9),
                              {"joint_velocity"}, ("joint_velocity", 1))
    for robot, a in ((fr3, 12.0), (panda, 22.0)):
        s[f"acceleration_{robot}_j7"] = (robot, HOME, from_jerk(HOME, acceleration_pulse(jerk_vector(j7=a / (10 * DT)), 10, 20)),
                                         {"joint_acceleration"}, ("joint_acceleration", 7))
    for robot, j in ((fr3, 6000.0), (panda, 11000.0)):
        s[f"jerk_{robot}_j7"] = (robot, HOME, from_jerk(HOME, jerk_pulse(jerk_vector(j7=j))), {"joint_jerk"}, ("joint_jerk", 7))
    # Cartesian translation: stretched Panda arm, joints 1 and 2 inside their limits
    q_a, q_b = with_joints(STRETCHED, j1=-1.5), with_joints(STRETCHED, j1=1.5)
    s["translation_velocity_panda"] = (panda, q_a, septic(q_a, q_b, 3.1), {"cartesian_translation_velocity"}, None)
    s["translation_acceleration_panda"] = (panda, STRETCHED, from_jerk(STRETCHED, acceleration_pulse(jerk_vector(j1=1450, j2=725), 10, 30)),
                                           {"cartesian_translation_acceleration"}, None)
    s["translation_jerk_panda"] = (panda, STRETCHED, from_jerk(STRETCHED, jerk_pulse(jerk_vector(j1=7100, j2=3550))),
                                   {"cartesian_translation_jerk"}, None)
    s["translation_acceleration_fr3"] = (fr3, STRETCHED, from_jerk(STRETCHED, acceleration_pulse(jerk_vector(j1=950, j2=950), 10, 30)),
                                         {"cartesian_translation_acceleration"}, None)
    s["translation_jerk_fr3"] = (fr3, STRETCHED, from_jerk(STRETCHED, jerk_pulse(jerk_vector(j1=4750, j2=4750))),
                                 {"cartesian_translation_jerk"}, None)
    # Cartesian rotation: at HOME joint 1 (+z) and joint 7 (−z) axes are antiparallel, opposite motions add
    q_a, q_b = with_joints(HOME, j7=2.5), with_joints(HOME, j7=-1.0)
    s["rotation_velocity_fr3"] = (fr3, q_a, septic(q_a, q_b, 2.9), {"cartesian_rotation_velocity"}, None)
    q_a, q_b = with_joints(HOME, j1=-1.2, j7=2.0), with_joints(HOME, j1=1.2, j7=0.0)
    s["rotation_velocity_panda"] = (panda, q_a, septic(q_a, q_b, 2.9), {"cartesian_rotation_velocity"}, None)
    for robot, a, j in ((fr3, 950, 4600), (panda, 1400, 7000)):
        s[f"rotation_acceleration_{robot}"] = (robot, HOME, from_jerk(HOME, acceleration_pulse(jerk_vector(j1=a, j7=-a), 10, 20)),
                                               {"cartesian_rotation_acceleration"}, None)
        s[f"rotation_jerk_{robot}"] = (robot, HOME, from_jerk(HOME, jerk_pulse(jerk_vector(j1=j, j7=-j))),
                                       {"cartesian_rotation_jerk"}, None)
    # elbow (joint 3): its limits equal joint 3's own, so the joint condition fails too
    q_a, q_b = with_joints(HOME, j3=-1.5), with_joints(HOME, j3=1.5)
    s["elbow_velocity_panda"] = (panda, q_a, septic(q_a, q_b, 2.8), {"elbow_velocity", "joint_velocity"}, ("elbow_velocity", 3))
    for robot in (fr3, panda):
        s[f"elbow_acceleration_{robot}"] = (robot, HOME, from_jerk(HOME, acceleration_pulse(jerk_vector(j3=1050), 10, 20)),
                                            {"elbow_acceleration", "joint_acceleration"}, ("elbow_acceleration", 3))
        s[f"elbow_jerk_{robot}"] = (robot, HOME, from_jerk(HOME, jerk_pulse(jerk_vector(j3=5200))),
                                    {"elbow_jerk", "joint_jerk"}, ("elbow_jerk", 3))
    # elbow flip: joint 4 slowly across q_elbow_flip = −0.467
    for robot in (fr3, panda):
        q_a, q_b = with_joints(HOME, j4=-0.6), with_joints(HOME, j4=-0.35)
        s[f"elbow_flip_{robot}"] = (robot, q_a, septic(q_a, q_b, 2.0), {"elbow_flip"}, ("elbow_flip", 4))
    return s


SCENARIOS = _scenarios()


@pytest.mark.parametrize("key", sorted(SCENARIOS))
def test_planted_violation_is_named_exactly(key: str, fr3, panda):
    robot_name, q_start, q, expected, located = SCENARIOS[key]
    robot = {"fr3": fr3, "panda": panda}[robot_name]
    report = check_trajectory(robot, q, q_start)
    assert failing(report) == expected, report.table()
    assert not report.ok
    for name in expected:
        c = report[name]
        assert not c.passed and c.violations >= 1 and c.worst_ratio >= 1.0
        assert c.error == CONDITIONS[name][1]
        assert 0 <= c.first_tick <= c.worst_tick < len(q)
    if located is None:  # Cartesian: no joint, tick inside the moving part
        for name in expected:
            assert report[name].joint is None
            moving = np.flatnonzero(np.any(np.abs(np.diff(np.vstack([q_start, q]), axis=0)) > 0, axis=1))
            assert moving[0] <= report[name].first_tick <= moving[-1] + 3
        return
    name, joint = located
    c = report[name]
    assert c.joint == joint
    dq, ddq, dddq = reference_differences(q, q_start)
    jl, cl = robot.joint_limits, robot.cartesian_limits
    if name == "joint_position":
        ticks, joints = np.nonzero((q >= jl.position_max) | (q <= jl.position_min))
        tick, j = int(ticks[0]), int(joints[0]) + 1
    elif name == "joint_velocity":
        tick, j = first_violation(dq, jl.velocity_max)  # Panda: constant bounds
    elif name == "joint_acceleration":
        tick, j = first_violation(ddq, jl.acceleration_max)
    elif name == "joint_jerk":
        tick, j = first_violation(dddq, jl.jerk_max)
    elif name == "elbow_velocity":
        tick, j = first_violation(dq[:, [2]], np.array([cl.elbow_velocity_max]))[0], 3
    elif name == "elbow_acceleration":
        tick, j = first_violation(ddq[:, [2]], np.array([cl.elbow_acceleration_max]))[0], 3
    elif name == "elbow_jerk":
        tick, j = first_violation(dddq[:, [2]], np.array([cl.elbow_jerk_max]))[0], 3
    else:  # elbow_flip: first command on or beyond q_elbow_flip
        tick, j = int(np.flatnonzero(q[:, 3] >= robot.q_elbow_flip)[0]), 4
    assert (c.first_tick, c.joint) == (tick, j), report.table()


def test_torque_rate_is_recommended_only(fr3):
    """Joint 2 of the stretched arm at jerk 1500 rad/s³ (30 % of the limit): M·dddq ≫ 1000 Nm/s."""
    q = from_jerk(STRETCHED, acceleration_pulse(jerk_vector(j2=1500), 5, 20))
    report = check_trajectory(fr3, q, STRETCHED)
    assert report.ok, report.table()
    assert not report.recommended_ok
    assert [c.name for c in report.failed()] == ["torque_rate"]
    c = report["torque_rate"]
    assert c.error == "controller_torque_discontinuity"
    assert c.first_tick == LEAD  # the first tick with jerk
    assert c.joint == 2 or abs(report.tau_rate[LEAD, c.joint - 1]) >= 1000


def test_torque_limit_from_the_config(tmp_path, fr3):
    """With a config whose torque limit is 2 Nm, the compliant motion fails exactly ``torque``."""
    from pathlib import Path

    text = Path(fr3.source).read_text()
    lines = [ln if not ln.startswith("torque_max") else "torque_max = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]"
             for ln in text.splitlines()]
    path = tmp_path / "weak.toml"
    path.write_text("\n".join(lines))
    weak = Robot.load(path)
    q = from_jerk(STRETCHED, acceleration_pulse(jerk_vector(j2=40), 25, 200))
    assert check_trajectory(fr3, q, STRETCHED).recommended_ok
    report = check_trajectory(weak, q, STRETCHED)
    assert report.ok and [c.name for c in report.failed()] == ["torque"], report.table()
    tau = np.abs(report.tau)
    tick = int(np.flatnonzero(np.any(tau >= 2.0, axis=1))[0])
    assert report["torque"].first_tick == tick


# ---------------------------------------------------------------------- FR3 velocity curve
def test_fr3_curve_is_enforced_inside_the_rectangular_cap(fr3):
    """Joint 1 towards q_max at ≤ 1.9 rad/s (inside the suggested cap 2.0 and the spec cap 2.62),
    stopping at 2.72: near the limit the velocity exceeds the position-dependent curve."""
    q_a, q_b = with_joints(HOME, j1=2.0), with_joints(HOME, j1=2.72)
    q = septic(q_a, q_b, 0.8)
    dq, _, _ = reference_differences(q, q_a)
    assert np.max(np.abs(dq[:, 0])) < fr3.rectangular_limits["velocity_max"][0]
    report = check_trajectory(fr3, q, q_a)
    assert failing(report) == {"joint_velocity"}, report.table()
    c = report["joint_velocity"]
    assert c.joint == 1
    # independent spec formula, evaluated at the new command (the stricter one when approaching q_max)
    upper = np.minimum(2.62, np.maximum(0, -0.30 + np.sqrt(np.maximum(0, 12.0 * (2.75010 - q[:, 0])))))
    assert c.first_tick == int(np.flatnonzero(dq[:, 0] >= upper)[0])
    # the same motion on the Panda (constant bounds) is fine
    panda_like = check_trajectory(Robot.load("panda"), q, q_a)
    assert panda_like["joint_velocity"].passed


def test_fr3_bound_at_the_new_position_is_checked(fr3):
    """A step towards q_max at 99.5 % of the bound at the previous command exceeds the (lower)
    bound at the new command: caught, although libfranka's previous-position check alone passes it."""
    start = with_joints(HOME, j1=2.70)
    up_prev = fr3.velocity_bounds(start)[1][0]
    new = with_joints(HOME, j1=2.70 + 0.995 * up_prev * DT)
    up_new = fr3.velocity_bounds(new)[1][0]
    assert up_new < 0.995 * up_prev < up_prev
    report = check_trajectory(fr3, np.array([new, new, new]), start)
    c = report["joint_velocity"]
    assert not c.passed and (c.first_tick, c.joint, c.violations) == (0, 1, 1)
    assert c.worst_ratio == pytest.approx(0.995 * up_prev / up_new, rel=1e-6)


@pytest.mark.parametrize("where", ["previous", "new"])
def test_velocity_bounds_are_evaluated_at_previous_and_new_command(fr3, monkeypatch, where):
    """A fake bound that is tight only in a window around q1 = 0.5: the command into (or out of)
    the window is caught whichever end of the step lies in it."""
    real = fr3.velocity_bounds

    def fake(q, safe=False):
        lower, upper = real(q, safe)
        inside = np.abs(np.asarray(q)[..., 0] - 0.5) < 1e-4
        return lower, np.where(inside[..., None] & (np.arange(7) == 0), 0.05, upper)

    monkeypatch.setattr(fr3, "velocity_bounds", fake)
    q_a = with_joints(HOME, j1=0.5 if where == "previous" else 0.5 - 2e-4)
    q_b = with_joints(HOME, j1=q_a[0] + 2e-4)  # 0.2 rad/s: fine outside the window, too fast inside
    report = check_trajectory(fr3, np.array([q_b, q_b, q_b]), q_a)
    c = report["joint_velocity"]
    assert not c.passed and (c.first_tick, c.joint, c.violations) == (0, 1, 1)
    # the same step far from the window passes
    shifted = check_trajectory(fr3, np.array([q_b, q_b, q_b]) - [0.3, 0, 0, 0, 0, 0, 0], q_a - [0.3, 0, 0, 0, 0, 0, 0])
    assert shifted["joint_velocity"].passed


def test_zero_bound_with_motion_is_infinite(fr3):
    """Beyond 2.7426 rad the FR3 joint-1 upper bound is 0: any positive velocity is ratio ∞."""
    start = with_joints(HOME, j1=2.7430)
    q = np.array([with_joints(HOME, j1=2.7430 + 1e-9)] * 3)
    c = check_trajectory(fr3, q, start)["joint_velocity"]
    assert not c.passed and math.isinf(c.worst_ratio)


# ---------------------------------------------------------------------- start and end
def test_far_first_command_is_start_pose_invalid(fr3):
    q = np.repeat(with_joints(HOME, j5=0.01)[None], 5, axis=0)
    report = check_trajectory(fr3, q, HOME)
    c = report["start"]
    assert not c.passed and c.joint == 5 and c.first_tick == 0
    assert c.error == "joint_position_motion_generator_start_pose_invalid"
    assert not report.ok


@pytest.mark.parametrize("factor, passes", [(0.999, True), (1.0, True), (1.001, False)])
def test_first_step_of_one_jerk_step_is_the_start_boundary(fr3, factor, passes):
    """|q[0] − q_start| ≤ dddq_max·dt³: just inside and on the bound pass, just outside fails
    (a start check twice as loose would accept the last case)."""
    step = factor * fr3.joint_limits.jerk_max[0] * DT**3
    q = np.repeat(with_joints(HOME, j1=HOME[0] + step)[None], 5, axis=0)
    c = check_trajectory(fr3, q, HOME)["start"]
    assert c.passed is passes and c.worst_ratio == pytest.approx(factor, rel=1e-9)
    if not passes:
        assert (c.first_tick, c.joint) == (0, 1)


def test_start_outside_position_limits(panda):
    start = with_joints(OPENED, j2=panda.joint_limits.position_max[1])  # on the limit: strict inequality fails
    report = check_trajectory(panda, np.repeat(start[None], 3, axis=0), start)
    assert not report["start"].passed and report["start"].joint == 2
    assert failing(report) == {"start", "joint_position"}


def test_motion_cut_short_fails_end_only(panda):
    q_a, q_b = HOME, with_joints(HOME, j1=0.5)
    q = septic(q_a, q_b, 2.0)[:1000]
    report = check_trajectory(panda, q, q_a)
    assert failing(report) == {"end"}, report.table()
    assert report["end"].first_tick == len(q) - 1


@pytest.mark.parametrize("which", ["velocity", "acceleration"])
@pytest.mark.parametrize("factor, passes", [(0.99, True), (1.01, False)])
def test_end_rest_tolerance_is_the_boundary(panda, which, factor, passes):
    """The last command at rest within rest_tolerance: a residual velocity or acceleration just
    inside passes, just outside fails (a tolerance ten times looser would accept it)."""
    tol = getattr(panda.rest_tolerance, which)
    q = np.repeat(HOME[None], 10, axis=0)
    if which == "velocity":  # a constant creep of factor·tol over the last ticks: ddq[-1] = 0
        q[-3:, 0] += factor * tol * DT * np.arange(1, 4)
    else:  # a step of factor·tol·dt² two ticks before the end: dq[-1] = 0, |ddq[-1]| = factor·tol
        q[-2:, 0] += factor * tol * DT**2
    report = check_trajectory(panda, q, HOME)
    c = report["end"]
    assert c.passed is passes and c.worst_ratio == pytest.approx(factor, rel=1e-6), report.table()
    assert failing(report) == (set() if passes else {"end"})


def test_end_needs_zero_acceleration(panda):
    """Velocity zero at the last tick but acceleration not: still moving."""
    q = septic(HOME, with_joints(HOME, j1=0.5), 2.0)[:1000]
    q = np.vstack([q, q[-1]])  # last velocity 0, last acceleration −dq[-2]/dt ≠ 0
    report = check_trajectory(panda, q, HOME)
    assert report.dq[-1, 0] == 0.0 and abs(report.ddq[-1, 0]) > 1e-3
    assert not report["end"].passed and report["end"].first_tick == len(q) - 1


# ---------------------------------------------------------------------- report and input
def test_report_interface(fr3):
    q = compliant_motion(fr3, HOME)
    report = check_trajectory(fr3, q, HOME)
    assert [c.name for c in report.conditions] == [n for n in CONDITIONS if n != "scene_collision"]  # no scene given
    assert report.failed() == []
    table = report.table()
    assert "joint_velocity" in table and "ACCEPTED" in table
    data = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert data["ok"] is True and len(data["conditions"]) == len(CONDITIONS) - 1
    with pytest.raises(KeyError):
        report["no_such_condition"]
    bad = check_trajectory(fr3, np.repeat(with_joints(HOME, j1=2.7435)[None], 3, axis=0), with_joints(HOME, j1=2.7430))
    text = json.dumps(bad.to_dict(), allow_nan=False)  # infinite ratio serialised as "inf"
    assert '"inf"' in text and "REJECTED" in bad.table()


@pytest.mark.parametrize("q, q_start, dt, message", [
    (np.zeros((0, 7)), HOME, DT, "empty"),
    (np.zeros((5, 6)), HOME, DT, "shape"),
    (np.zeros(7), HOME, DT, "shape"),
    (np.repeat(HOME[None], 3, axis=0), HOME[:6], DT, "q_start"),
    (np.repeat(HOME[None], 3, axis=0), HOME, 0.0, "dt"),
    (np.repeat(HOME[None], 3, axis=0), HOME, -1e-3, "dt"),
    (np.repeat(HOME[None], 3, axis=0), HOME, float("nan"), "dt"),
    (np.repeat(HOME[None], 3, axis=0), with_joints(HOME, j3=float("inf")), DT, "joint 3"),
    ([["a"] * 7], HOME, DT, "numeric"),
])
def test_bad_input_raises(fr3, q, q_start, dt, message):
    with pytest.raises(TrajectoryInputError, match=message):
        check_trajectory(fr3, q, q_start, dt)


def test_nan_names_tick_and_joint(fr3):
    q = np.repeat(HOME[None], 10, axis=0)
    q[7, 4] = np.nan
    with pytest.raises(ValueError, match="tick 7, joint 5"):
        check_trajectory(fr3, q, HOME)


def test_unknown_frame(fr3):
    with pytest.raises(ValueError, match="unknown frame"):
        check_trajectory(fr3, np.repeat(HOME[None], 3, axis=0), HOME, frame="nowhere")


def test_hand_frame_sees_more_translation_than_flange(fr3):
    """Joint 6 moves the hand TCP (0.1034 m below the flange) but barely the flange's rotation centre."""
    hand = Robot.load("fr3", tool="hand")
    q_a, q_b = HOME, with_joints(HOME, j6=HOME[5] + 0.5)
    q = septic(q_a, q_b, 1.0)
    v_flange = check_trajectory(fr3, q, q_a)["cartesian_translation_velocity"].worst_ratio
    v_hand = check_trajectory(hand, q, q_a)["cartesian_translation_velocity"].worst_ratio
    v_explicit = check_trajectory(fr3, q, q_a, frame="hand")["cartesian_translation_velocity"].worst_ratio
    assert v_hand > v_flange > 0
    assert v_explicit == pytest.approx(v_hand, rel=1e-12)


# ---------------------------------------------------------------------- CLI and plots
@pytest.fixture(scope="module")
def trajectory_files(tmp_path_factory):
    from qpik.io import save_joint_trajectory

    d = tmp_path_factory.mktemp("cli")
    fr3 = Robot.load("fr3")
    good = save_joint_trajectory(d / "good.csv", HOME, compliant_motion(fr3, HOME))
    q_a, q_b = with_joints(HOME, j1=2.0), with_joints(HOME, j1=2.72)
    bad = save_joint_trajectory(d / "bad.npz", q_a, septic(q_a, q_b, 0.8))
    broken = d / "broken.csv"
    broken.write_text("t,q1,q2,q3,q4,q5,q6,q7\n0.0,0,0,0,0,0,0\n")
    return good, bad, broken


def test_cli_check_exit_codes(trajectory_files, capsys):
    from qpik.cli import main

    good, bad, broken = trajectory_files
    assert main(["check", str(good), "--robot", "fr3"]) == 0
    assert "ACCEPTED" in capsys.readouterr().out
    assert main(["check", str(bad), "--robot", "fr3"]) == 1
    out = capsys.readouterr().out
    assert "joint_velocity" in out and "FAIL" in out and "REJECTED" in out
    assert main(["check", str(broken), "--robot", "fr3"]) == 2
    err = capsys.readouterr().err
    assert "broken.csv, line 2" in err and "7 columns" in err


def test_cli_check_json_tool_and_q_start(trajectory_files, capsys):
    from qpik.cli import main

    good, _, _ = trajectory_files
    assert main(["check", str(good), "--robot", "fr3", "--tool", "hand", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] and data["frame"] == "hand"
    far = ",".join(repr(float(x)) for x in with_joints(HOME, j1=0.1))
    assert main(["check", str(good), "--q-start", far]) == 1  # first command far from this start
    assert "start" in capsys.readouterr().out
    assert main(["check", str(good), "--q-start", "1,2,3"]) == 2
    assert main(["check", str(good), "--robot", "nosuchrobot"]) == 2


def test_cli_plot_writes_both_figures(trajectory_files, tmp_path, capsys):
    from qpik.cli import main

    _, bad, _ = trajectory_files
    out = tmp_path / "figure.png"
    assert main(["plot", str(bad), "--robot", "fr3", "--out", str(out)]) == 0
    for path in (out, tmp_path / "figure_pv.png"):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000


def test_plot_panda_constant_bounds(tmp_path, panda):
    from qpik.plot import plot_position_velocity

    q = compliant_motion(panda, HOME)
    path = plot_position_velocity(panda, HOME, q, tmp_path / "pv.png")
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_ten_thousand_ticks_validate(fr3):
    """Size check of the vectorised path (no timing asserted): a 10 000-tick motion."""
    q = from_jerk(HOME, acceleration_pulse(jerk_vector(j1=0.2, j4=0.2, j6=-0.2), 100, 4900))
    assert len(q) > 10_000
    report = check_trajectory(fr3, q, HOME)
    assert report.n_ticks == len(q) and report.ok


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_command_exactly_on_a_position_limit_violates(name):
    """The spec's inequality is strict; a ratio computed with rounding must not hide q == q_max."""
    robot = Robot.load(name)
    jl = robot.joint_limits
    for i in range(7):
        for value in (jl.position_min[i], jl.position_max[i]):
            start = HOME.copy()
            start[i] = value
            report = check_trajectory(robot, np.repeat(start[None], 3, axis=0), start)
            assert not report["joint_position"].passed and report["joint_position"].joint == i + 1
            assert not report["start"].passed


def test_a_value_exactly_on_a_rate_limit_violates(panda):
    """dt = 2⁻¹⁰ s and dyadic positions make the differences exact: ddq[0] is exactly the
    Panda's joint-7 limit of 20 rad/s², which the strict inequality rejects."""
    dt = 2.0**-10
    start = with_joints(HOME, j7=0.5)
    first = with_joints(HOME, j7=0.5 + 20.0 * dt**2)
    report = check_trajectory(panda, np.array([first, first, first]), start, dt=dt)
    assert report.ddq[0, 6] == panda.joint_limits.acceleration_max[6]
    c = report["joint_acceleration"]
    assert not c.passed and c.worst_ratio == 1.0 and (c.first_tick, c.joint) == (0, 7)


def test_torque_rate_counts_from_zero_before_the_first_tick(fr3):
    """τ[-1] = 0: a first command that already accelerates has a torque rate τ[0]/dt."""
    q = from_jerk(STRETCHED, acceleration_pulse(jerk_vector(j2=1500), 5, 20))[LEAD:]
    report = check_trajectory(fr3, q, STRETCHED)
    assert report["start"].passed  # 1500 rad/s³ at tick 0 is within one jerk step
    c = report["torque_rate"]
    assert c.first_tick == 0
    np.testing.assert_allclose(report.tau_rate[0], report.tau[0] / DT)


# ---------------------------------------------------------------------- against a plain reference
def reference_joint_verdicts(robot: Robot, q: np.ndarray, q_start: np.ndarray) -> dict[str, set[int]]:
    """Violating ticks of the joint conditions, tick by tick, straight from the spec's
    inequalities (velocity bounds at the previous and at the new command)."""
    jl = robot.joint_limits
    hist = [q_start, q_start, q_start]
    out = {"joint_position": set(), "joint_velocity": set(), "joint_acceleration": set(), "joint_jerk": set()}
    dq_prev = ddq_prev = np.zeros(7)
    for k, qk in enumerate(q):
        dq = (qk - hist[-1]) / DT
        ddq = (dq - dq_prev) / DT
        dddq = (ddq - ddq_prev) / DT
        if not np.all((jl.position_min < qk) & (qk < jl.position_max)):
            out["joint_position"].add(k)
        for at in (hist[-1], qk):
            lower, upper = robot.velocity_bounds(at)
            inside = ((lower < dq) | (dq == 0)) & ((dq < upper) | (dq == 0))
            if not np.all(inside):
                out["joint_velocity"].add(k)
        if not np.all(np.abs(ddq) < jl.acceleration_max):
            out["joint_acceleration"].add(k)
        if not np.all(np.abs(dddq) < jl.jerk_max):
            out["joint_jerk"].add(k)
        hist.append(qk)
        dq_prev, ddq_prev = dq, ddq
    return out


@pytest.mark.parametrize("seed", range(12))
def test_joint_conditions_agree_with_a_plain_reference(seed, fr3, panda):
    """Random jerk sequences of varying scale near the limits: the validator flags exactly the
    ticks a plain per-tick implementation of the spec flags."""
    rng = np.random.default_rng(seed)
    robot = (fr3, panda)[seed % 2]
    jl = robot.joint_limits
    scale = rng.choice([0.05, 0.3, 0.9, 1.05, 3.0])
    jerk = rng.uniform(-1, 1, size=(150, 7)) * jl.jerk_max * scale
    jerk[rng.random(150) < 0.5] = 0.0
    start = rng.uniform(jl.position_min + 0.02, jl.position_max - 0.02) if seed % 3 else \
        np.where(rng.random(7) < 0.5, jl.position_max - 0.01, jl.position_min + 0.01)
    q = from_jerk(start, jerk)
    report = check_trajectory(robot, q, start)
    for name, ticks in reference_joint_verdicts(robot, q, start).items():
        got = set(np.flatnonzero(report.mask(name).any(axis=1)).tolist())
        assert got == ticks, (name, sorted(got ^ ticks)[:5])
        assert report[name].violations == len(ticks)


# ---------------------------------------------------------------------- limits="safe"
@pytest.mark.parametrize("factor, passes", [(1.0, True), (1.0 + 1e-7, False)])
def test_safe_limits_judge_against_the_margined_jerk_to_round_off(fr3, factor, passes):
    """limits="safe": a jerk pulse exactly at the safe jerk limit passes, 1e-7 above it fails
    (SAFE_TOLERANCE is 1e-9), while the spec check accepts both."""
    jerk = factor * fr3.safe_joint_limits.jerk_max[1]
    q = from_jerk(HOME, jerk_pulse(jerk_vector(j2=jerk)))
    safe = check_trajectory(fr3, q, HOME, limits="safe")
    assert safe["joint_jerk"].passed is passes and safe.ok is passes, safe.table()
    assert failing(safe) == (set() if passes else {"joint_jerk"})
    assert check_trajectory(fr3, q, HOME).ok


def test_safe_limits_include_the_position_margin(fr3):
    """Joint 1 held 5 mrad inside its spec limit is outside the safe range (0.01 rad margin)."""
    edge = with_joints(HOME, j1=fr3.joint_limits.position_max[0] - 0.005)
    q = np.repeat(edge[None], 3, axis=0)
    assert check_trajectory(fr3, q, edge).ok
    safe = check_trajectory(fr3, q, edge, limits="safe")
    assert {"joint_position", "start"} <= failing(safe)
    assert safe.limits == "safe"


def test_unknown_limits_are_a_clear_error(fr3):
    with pytest.raises(TrajectoryInputError, match="'spec' or 'safe'"):
        check_trajectory(fr3, np.repeat(HOME[None], 3, axis=0), HOME, limits="margined")


# ---------------------------------------------------------------------- ratios against the config's limits
def reference_worst_ratios(robot: Robot, q: np.ndarray, q_start: np.ndarray) -> dict[str, float]:
    """Every rate condition's worst value/limit from a plain per-tick loop: FK per command,
    rotation log per tick, the spec's limits straight from the config."""
    from qpik.geometry import so3_log

    jl, cl = robot.joint_limits, robot.cartesian_limits
    dq, ddq, dddq = reference_differences(q, q_start)
    poses = [robot.fk(q_start)] + [robot.fk(x) for x in q]
    v = [np.zeros(3)] * 2 + [(b[:3, 3] - a[:3, 3]) / DT for a, b in zip(poses[:-1], poses[1:])]
    w = [np.zeros(3)] * 2 + [so3_log(b[:3, :3] @ a[:3, :3].T) / DT for a, b in zip(poses[:-1], poses[1:])]
    out = {}
    for kind, x, c in (("translation", np.array(v), "translation"), ("rotation", np.array(w), "rotation")):
        a = np.diff(x, axis=0) / DT
        j = np.diff(a, axis=0) / DT
        for rate, series in (("velocity", x[2:]), ("acceleration", a[1:]), ("jerk", j)):
            out[f"cartesian_{kind}_{rate}"] = np.linalg.norm(series, axis=1).max() / getattr(cl, f"{c}_{rate}_max")
    out["joint_acceleration"] = np.max(np.abs(ddq) / jl.acceleration_max)
    out["joint_jerk"] = np.max(np.abs(dddq) / jl.jerk_max)
    for rate, series in (("velocity", dq), ("acceleration", ddq), ("jerk", dddq)):
        out[f"elbow_{rate}"] = np.max(np.abs(series[:, 2])) / getattr(cl, f"elbow_{rate}_max")
    tau = np.array([robot.inverse_dynamics(a, b, c) for a, b, c in zip(q, dq, ddq)])
    out["torque"] = np.max(np.abs(tau) / jl.torque_max)
    out["torque_rate"] = np.max(np.abs(np.diff(np.vstack([np.zeros(7), tau]), axis=0)) / DT / jl.torque_rate_max)
    return out


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_every_rate_ratio_is_value_over_the_config_limit(name):
    """A near-limit motion (planted rotation-jerk pattern plus a stretched-arm translation): each
    condition's worst ratio equals a plain computation against the config's limit, so a limit
    scaled by even 1e-6 in the validator shows."""
    robot = Robot.load(name)
    jerk = 0.9 * robot.joint_limits.jerk_max
    q = from_jerk(STRETCHED, np.vstack([acceleration_pulse(jerk_vector(j1=0.08 * jerk[0], j2=0.04 * jerk[1]), 10, 30),
                                        jerk_pulse(jerk_vector(j1=jerk[0], j3=0.5 * jerk[2], j7=-jerk[6]))]))
    report = check_trajectory(robot, q, STRETCHED)
    for condition, ratio in reference_worst_ratios(robot, q, STRETCHED).items():
        assert report[condition].worst_ratio == pytest.approx(ratio, rel=1e-7, abs=1e-12), condition
        assert ratio > 1e-4, f"{condition}: the motion does not exercise it"


@pytest.mark.parametrize("gap, passes", [(1e-9, True), (0.0, False)])
def test_joint_4_exactly_on_q_elbow_flip_violates(fr3, gap, passes):
    """The flip condition is strict: joint 4 ending 1 nrad short of q_elbow_flip passes, ending
    exactly on it does not."""
    q_a = with_joints(HOME, j4=-0.6)
    q_b = with_joints(HOME, j4=fr3.q_elbow_flip - gap)
    q = septic(q_a, q_b, 1.0)
    q[-3:] = q_b  # bit-exact end
    c = check_trajectory(fr3, q, q_a)["elbow_flip"]
    assert c.passed is passes
    if not passes:
        assert c.joint == 4 and c.first_tick == int(np.flatnonzero(q[:, 3] >= fr3.q_elbow_flip)[0])
