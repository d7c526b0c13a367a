"""Jumped targets approached in joint space (qpik.joint_move): the plan keeps every limit, the
stream follows it, and the cases where there must be no plan have none."""

from __future__ import annotations

import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_stream_ok
from qpik.check import check_trajectory
from qpik.joint_move import JumpPlan, goal_configuration
from qpik.paths import home_configuration
from qpik.playback import playback
from qpik.scene import Scene
from qpik.stream import StreamingIK
from qpik.timing import time_optimal_joint_move

PLANNED = "joint-space move"  # planning one, or following it
ADOPTED = "s joint-space move"  # "approaching it on a 0.642 s joint-space move": a plan is followed


def _plan_of(run) -> tuple[int, float]:
    """(tick, duration in s) of the joint-space move the run followed, from its reason."""
    for k, c in enumerate(run.outputs):
        match = re.search(r"approaching it on a ([0-9.]+) s joint-space move", c.reason)
        if match:
            return k, float(match.group(1))
    raise AssertionError("no joint-space move was planned")


def _step(robot, offset, q0=None):
    """(q0, start, goal): the arm at rest at ``q0`` (default the home configuration), its pose,
    and that pose moved by ``offset`` (m, base frame)."""
    q0 = home_configuration(robot) if q0 is None else np.asarray(q0, dtype=float)
    start = robot.fk(q0)
    goal = start.copy()
    goal[:3, 3] += offset
    return q0, start, goal


def _random_step(robot, rng):
    """(q0, goal): a random resting start within ±0.4 rad of home, a 0.3 m step in a random direction."""
    lim = robot.safe_joint_limits
    q0 = np.clip(home_configuration(robot) + rng.uniform(-0.4, 0.4, 7), lim.position_min + 0.1,
                 lim.position_max - 0.1)
    d = rng.normal(size=3)
    q0, _, goal = _step(robot, 0.3 * d / np.linalg.norm(d), q0)
    return q0, goal


@pytest.mark.parametrize("seed", [11, 12, 13, None])
def test_a_plan_keeps_every_condition_including_the_recommended_torque(robot, seed):
    """The move itself (no QP): the validator accepts it, the recommended torque and torque
    rate included, and it ends on the target. ``None``: the home +y step, whose first timing
    is 1.19x over its acceleration bounds (its verification slows it down)."""
    if seed is None:
        q0, _, goal = _step(robot, (0.0, 0.3, 0.0))
    else:
        q0, goal = _random_step(robot, np.random.default_rng(seed))
    ik = StreamingIK(robot, q0)
    plan = JumpPlan.build(ik, goal)
    if plan is None:  # a random goal may be out of reach: then there is no goal either
        assert goal_configuration(ik, goal) is None
        return
    report = check_trajectory(robot, np.vstack([plan.q[1:], plan.q[-1:].repeat(3, axis=0)]), q0)
    assert report.ok and report.recommended_ok, report.table()
    assert np.linalg.norm(robot.fk(plan.q[-1])[:3, 3] - goal[:3, 3]) < 1e-6


@pytest.mark.parametrize("name, offset", [("panda", (0.0, 0.3, 0.0)), ("panda", (0.3, 0.0, 0.0)),
                                          ("panda", (0.0, 0.0, -0.3)), ("fr3", (0.0, 0.3, 0.0))])
def test_a_jumped_target_is_reached_on_the_plan_within_a_quarter_above_the_joint_optimum(name, offset, request):
    """The stream follows its plan (reached within 1 mm no later than the plan ends plus 20 ms),
    and on these home steps that is within 1.25× the time-optimal joint move to the same
    configuration (the line approach takes 1.2–2.1×). The FR3's +y move is slowed by its
    Cartesian acceleration: unverified, the reference could not lock onto it."""
    panda = request.getfixturevalue(name)
    q0, start, goal = _step(panda, offset)
    ik = StreamingIK(panda, q0)
    off_plan = 0.0  # the end effector's distance from the plan's pose of the same command (m)
    for k in range(1000):
        command = ik.step(start if k < 10 else goal)
        plan = ik._jump
        if plan is not None and plan.index(ik.time) < plan.ticks:
            off_plan = max(off_plan, np.linalg.norm(panda.fk(command.q)[:3, 3] - plan.poses[plan.index(ik.time)][:3, 3]))
    assert off_plan < 1e-9  # the move is followed to rounding: every row admits it (it was checked against them)
    ik = StreamingIK(panda, q0)
    run = playback(ik, [start] * 10 + [goal] * 1500)
    assert PLANNED in run.outputs[10].reason
    start_tick, duration = _plan_of(run)
    assert start_tick <= 16  # planned within six ticks of holding (one per stage, one slow-down)
    err = np.array([c.position_error for c in run.outputs[10:]])
    reached = (np.flatnonzero(err > 1e-3)[-1] + 2) * 1e-3
    assert reached <= duration + (start_tick - 10) * 1e-3 + 0.02
    assert reached <= 1.25 * time_optimal_joint_move(panda, q0, run.outputs[-1].q)
    assert_stream_ok(panda, run)


def test_the_reference_locks_onto_a_move_whose_acceleration_is_off_the_axes(fr3):
    """A random step (benchmarks/step_response.py, seed 10, step 15): its move, checked per axis
    against the Cartesian rows' cube, has an end-effector acceleration whose norm exceeds the
    reference's own L/√3 bound; with the reference's locked bounds widened to the cube's
    corners while the move is followed it is reached at 1.12x the time-optimal joint move,
    with the reference's own bounds it unlocks and takes 1.49x."""
    q0 = np.array([-0.18195955747420609, -1.1737592830930164, -0.2446430530684423, -2.1332647966426994,
                   -0.2527909483449742, 1.335764638647606, 1.1109090158878319])
    q0, start, goal = _step(fr3, (-0.17702350098460667, -0.14949153740991272, -0.19056484550402686), q0)
    run = playback(StreamingIK(fr3, q0), [start] * 10 + [goal] * 2000)
    err = np.array([c.position_error for c in run.outputs[10:2010]])
    reached = (np.flatnonzero(err > 1e-3)[-1] + 2) * 1e-3
    assert reached <= 1.25 * time_optimal_joint_move(fr3, q0, run.outputs[2009].q)
    assert_stream_ok(fr3, run)


def test_a_target_that_moves_on_drops_the_plan_and_the_stream_stays_compliant(fr3):
    q0, start, goal = _step(fr3, (0.0, 0.3, 0.0))
    ik = StreamingIK(fr3, q0)
    targets = [start] * 5 + [goal] * 200
    for k in range(300):  # then the target drifts back along y, 0.15 m in 0.3 s
        moved = goal.copy()
        moved[1, 3] -= 0.0005 * (k + 1)
        targets.append(moved)
    run = playback(ik, targets + [targets[-1]] * 1500)
    _plan_of(run)
    # the plan aimed at the old goal, 0.15 m from where the target drifted: dropped, the arm follows
    assert run.outputs[len(targets) - 1].position_error < 0.075
    assert run.outputs[len(targets) + 1400].position_error < 1e-3
    assert_stream_ok(fr3, run)


def test_no_plan_through_an_obstacle_or_for_a_target_the_moving_arm_lags_or_when_asked_for_a_line(fr3):
    q0, start, goal = _step(fr3, (0.0, 0.3, 0.0))
    below = start.copy()
    below[2, 3] = -0.05  # under the mounting plane: the goal itself is in the table
    ik = StreamingIK(fr3, q0, scene=Scene.default())
    run = playback(ik, [start] * 5 + [below] * 800, hold_ticks=3)
    assert not any(ADOPTED in c.reason for c in run.outputs)
    assert sum(PLANNED in c.reason for c in run.outputs) == 2  # its goal's 30 iterations take three ticks
    assert_stream_ok(fr3, run, scene=Scene.default())
    line = playback(StreamingIK(fr3, q0, jump_approach="line"), [start] * 5 + [goal] * 1500)
    assert not any(PLANNED in c.reason for c in line.outputs)
    ik = StreamingIK(fr3, q0)
    moving = [start.copy() for _ in range(400)]
    for k, pose in enumerate(moving):  # 3 m/s from the first tick: the arm falls ≫ 10 mm behind,
        pose[1, 3] += 0.003 * k  # but the target never jumps more than 3 mm in a tick
    run = playback(ik, moving)
    assert max(c.position_error for c in run.outputs[:400]) > 0.05
    assert not any(PLANNED in c.reason for c in run.outputs)
    assert_stream_ok(fr3, run)
    with pytest.raises(ValueError, match="jump_approach"):
        StreamingIK(fr3, q0, jump_approach="straight")


def _moving_then_jump(robot, velocity, jump, ticks=400):
    """(q0, targets): from rest at home the target accelerates smoothly (0.2 s) to ``velocity``
    (m/s) and moves on for ``ticks`` in all, then jumps by ``jump`` (m) from where it is and stays."""
    q0 = home_configuration(robot)
    start = robot.fk(q0)
    t = np.arange(ticks) * 1e-3
    ramp = 0.2
    travel = np.where(t < ramp, t**3 / ramp**2 * (1 - t / (2 * ramp)), t - ramp / 2)
    targets = [start.copy() for _ in t]
    for pose, x in zip(targets, travel):
        pose[:3, 3] += x * np.asarray(velocity)
    goal = targets[-1].copy()
    goal[:3, 3] += jump
    return q0, targets + [goal] * 2000


@pytest.mark.parametrize("name, velocity, jump, slack", [("fr3", (0.3, 0.0, 0.0), (0.0, 0.25, 0.0), 1.0),
                                                         ("panda", (0.0, 0.4, 0.0), (0.0, -0.3, 0.0), 1.0),
                                                         ("fr3", (0.0, 0.2, -0.2), (-0.15, 0.1, 0.1), 1.1)])
def test_a_jump_while_the_arm_moves_is_approached_on_a_move_over_the_certified_brake(name, velocity, jump, slack,
                                                                                     request):
    """A target that jumps while the arm tracks it at speed: the controller follows its
    certified stop exactly while it plans (the commands are the stop's, bit for bit), then a
    move superposed on that brake (qpik.joint_move, "From a moving arm"), followed to rounding;
    the arm is within 1 mm when the plan ends (+20 ms), sooner than on the line approach (the
    only approach from a moving arm before) — except on the third, where the line was measured
    3 % faster, so at most 1.1× it (``slack``) —
    and every command passes the validator. The distribution over random jumps is
    ``benchmarks/moving_jumps.py``'s."""
    robot = request.getfixturevalue(name)
    q0, targets = _moving_then_jump(robot, velocity, jump)
    jump_tick = 400
    ik = StreamingIK(robot, q0)
    outputs, plan, off_plan = [], None, 0.0
    for k, target in enumerate(targets):
        if k >= jump_tick and plan is None:
            expected = ik.state.q.copy(), ik.state.v.copy(), ik.state.a.copy()
            ik.certified.follow(*expected)  # what following the certified stop emits next
        outputs.append(ik.step(target))
        if k >= jump_tick and plan is None:
            if ik._jump is None:  # still planning: the brake itself
                assert "following the certified stop meanwhile" in outputs[-1].reason
                assert np.array_equal(outputs[-1].q, expected[0])
            plan = ik._jump
        if plan is not None and plan.index(ik.time) < plan.ticks:
            pose = plan.poses[plan.index(ik.time)]
            off_plan = max(off_plan, np.linalg.norm(robot.fk(outputs[-1].q)[:3, 3] - pose[:3, 3]))
    assert plan is not None and plan.start_time == pytest.approx((jump_tick + 1) * 1e-3)
    assert off_plan < 1e-6  # m: the end effector follows the plan (to the QP's tolerance)
    err = np.array([c.position_error for c in outputs[jump_tick:]])
    reached = (np.flatnonzero(err > 1e-3)[-1] + 2) * 1e-3
    assert reached <= plan.duration + 0.02
    line = playback(StreamingIK(robot, q0, jump_approach="line"), targets)
    line_err = np.array([c.position_error for c in line.outputs[jump_tick:len(targets)]])
    assert reached < slack * (np.flatnonzero(line_err > 1e-3)[-1] + 2) * 1e-3
    assert_stream_ok(robot, None, q_start=q0, commands=np.array([c.q for c in outputs]), at_rest=False)
    assert_stream_ok(robot, line)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_move_from_a_moving_arm_is_timed_around_its_brake_and_followed_to_microns(name, request):
    """Two recorded ``benchmarks/moving_jumps.py`` cases (seed 5, FR3 case 6, Panda case 9).
    The move's timing knows the brake under it (``_brake_aware_acceleration``), so its first
    timing passes the check: four planning ticks (the jump's, the bounds', the timing's and its
    check's), where a timing against the full bounds needed two slow-downs on both (four more
    ticks, and a 1.6× jerk spike
    at the brake's switch to its eased caps before the sixteenth session). The eased brake's
    jerk keeps the recommended torque rate, so the arm follows the plan within 2 µm: unscaled,
    the FR3's brake exceeded it on 29 ticks, the QP kept its torque rows and the arm left the
    plan by 1.6 mm. (Not to rounding on the FR3: in the first ticks after the switch to its
    eased caps the brake's end-effector acceleration is still up to 1.12× the QP's per-axis
    cube — the certified stop verifies its norm — and the QP follows it 1.4 µm off.) On the FR3
    the move starts behind the brake's switch (``_switch_delay``): with the four planning ticks
    of the kept brake its check was 1.106× over and no plan. The plan's own commands keep the
    safe jerk bound, and it ends on the target."""
    robot = request.getfixturevalue(name)
    case = np.load(Path(__file__).parent / "jump_cases" / f"{name}_moving_jump_shifted_brake.npz")
    targets = list(case["targets"]) + [case["goal"]] * 2500
    jump_tick = len(case["targets"])
    ik = StreamingIK(robot, case["q0"])
    outputs, plan, off_plan = [], None, 0.0
    for target in targets:
        outputs.append(ik.step(target))
        plan = plan or ik._jump
        if plan is not None and plan.index(ik.time) < plan.ticks:
            pose = plan.poses[plan.index(ik.time)]
            off_plan = max(off_plan, np.linalg.norm(robot.fk(outputs[-1].q)[:3, 3] - pose[:3, 3]))
    after = outputs[jump_tick:]
    planning = sum("planning a joint-space move" in c.reason for c in after[:20])
    assert plan is not None, "the move was dropped"
    assert planning == 4  # the jump's tick, the bounds, the first timing and its check: no slow-down
    own = np.abs(plan.jerk[planning + 1:]) / robot.safe_joint_limits.jerk_max
    assert own.max() <= 1.0 + 1e-9
    assert not any("torque-rate limit relaxed" in c.reason for c in after)
    assert off_plan < 2e-6  # m
    assert outputs[-1].position_error < 1e-4
    # the brake followed while planning may leave the Cartesian rows' cube (its norms are verified)
    assert_stream_ok(robot, types.SimpleNamespace(outputs=outputs), q_start=case["q0"],
                     commands=np.array([c.q for c in outputs]), at_rest=False)


def _replay_recorded(robot, name: str) -> tuple[list, float]:
    """Replay the recorded moving jump ``tests/jump_cases/<name>.npz`` (the targets up to the
    jump, then its goal held 2.5 s) through a fresh StreamingIK; assert every command passes the
    validator (not from rest: the recording starts with the arm already moving). Returns the
    outputs from the jump's tick on and the time (s) to within 1 mm of the goal for good."""
    case = np.load(Path(__file__).parent / "jump_cases" / f"{name}.npz")
    ik = StreamingIK(robot, case["q0"])
    outputs = [ik.step(target) for target in list(case["targets"]) + [case["goal"]] * 2500]
    assert_stream_ok(robot, types.SimpleNamespace(outputs=outputs), q_start=case["q0"],
                     commands=np.array([c.q for c in outputs]), at_rest=False)
    after = outputs[len(case["targets"]):]
    err = np.array([c.position_error for c in after])
    return after, float((np.flatnonzero(err > 1e-3)[-1] + 2) * 1e-3)


def test_a_fast_joint_brakes_harder_under_the_move_so_the_plan_does_not_end_with_the_brake(fr3):
    """A recorded ``benchmarks/moving_jumps.py`` case (seed 5, FR3 case 0): joint 6 at 1.2 rad/s
    and joint 4 at 0.9 rad/s when the target jumps 0.12 m. At 0.2 of the acceleration limits
    their brake outlasts the move and the plan ends with it (within 1 mm after 0.534 s; ruckig's
    move from that state: 0.39 s); braking those joints harder (``MoveStart.balanced_share``)
    ends it with the move: within 1 mm after 0.44 s."""
    after, reached = _replay_recorded(fr3, "fr3_moving_jump_fast_brake")
    assert any(ADOPTED in c.reason for c in after[:20])
    assert reached < 0.49  # s


def test_a_move_decelerating_beside_a_late_brake_passes_its_first_check(panda):
    """A recorded ``benchmarks/moving_jumps.py`` case (seed 13, Panda case 5): joint 2's brake,
    raised to 0.37 of its acceleration limit, acts for 0.37 s; the move decelerates joint 2
    the same way near its end. The brake-aware timing's first pass (every braking joint
    reduced throughout) reaches that cell later than the move does, after the brake has
    rested, so the move was allowed 0.9 of joint 2's bound there: its check's second half
    1.073× over, two slow-downs, and the plan was lost (0.62 s to within 1 mm). With the cells
    the faster pass reaches before the brake rests counted as braking, the first timing passes
    (five planning ticks, one of them raising the brake's share) and the target is reached
    within 0.47 s (ruckig: 0.42 s)."""
    after, reached = _replay_recorded(panda, "panda_moving_jump_brake_window")
    assert sum(PLANNED in c.reason for c in after[:20]) == 6  # five planning ticks, then the plan
    assert ADOPTED in after[5].reason
    assert reached < 0.47  # s


def test_a_joint_moving_away_from_its_goal_brakes_harder_under_the_move(fr3):
    """A recorded ``benchmarks/moving_jumps.py`` case (seed 5, FR3 case 8): joints 1 and 7 at
    ~2 rad/s when the target jumps 0.35 m, the goal ~0.9 rad the other way for joint 1. Braked
    at 0.2 of its acceleration limit, joint 1 comes to rest 1.9 rad from its goal, and the
    planned move is 1.34 s long (within 1 mm after 1.28 s; the line: 0.93 s). Braked at 0.3
    (``MoveStart.aim``), the move is 0.98 s long and the target within 1 mm after 0.95 s."""
    after, reached = _replay_recorded(fr3, "fr3_moving_jump_reversal")
    move = [re.search(r"approaching it on a ([0-9.]+) s joint-space move", c.reason) for c in after[:30]]
    durations = [float(m.group(1)) for m in move if m]
    assert durations and durations[0] < 1.05  # s
    assert reached < 1.0  # s


def test_a_slowed_down_move_is_checked_against_the_brake_of_its_own_shift(fr3):
    """A ``benchmarks/moving_jumps.py`` case (seed 30, FR3 case 12): the first timing fails its
    check by 0.1 %, and the slow-down's move sits on a brake kept two ticks longer, whose switch
    to its eased caps comes from deeper in the certified stop's braking (0.93–0.97 of a bound).
    Checked against the brake ratios of the first shift moved by two ticks, the room at the new
    switch was 0.9 and the slow-down failed there (1.0315×): plan dropped, the line's 0.93 s to
    within 1 mm. Against its own brake's ratios it passes: six planning ticks, 0.755 s."""
    after, reached = _replay_recorded(fr3, "fr3_moving_jump_slowed_switch")
    assert ADOPTED in after[6].reason
    assert reached < 0.8  # s


def test_a_stop_mid_move_brakes_and_resume_plans_again(panda):
    q0, start, goal = _step(panda, (0.0, 0.3, 0.0))
    ik = StreamingIK(panda, q0)
    outputs = [ik.step(start) for _ in range(5)]
    outputs += [ik.step(goal) for _ in range(200)]  # mid-move
    ik.stop()
    while not ik.at_rest:
        outputs.append(ik.step(goal))
    ik.resume()
    outputs += [ik.step(goal) for _ in range(1200)]
    reasons = [c.reason for c in outputs]
    assert sum("approaching it on a" in r for r in reasons) == 2  # planned again from the new rest
    assert outputs[-1].position_error < 1e-3
    assert_stream_ok(panda, None, q_start=q0, commands=np.array([c.q for c in outputs]), at_rest=False)


def test_lost_ticks_and_an_elbow_request_during_a_move_stay_compliant(fr3):
    """Lost packets (the robot extrapolates; the plan is indexed by the controller's clock)
    and libfranka-style elbow requests during a joint-space move."""
    q0, start, goal = _step(fr3, (0.2, -0.2, 0.1))
    ik = StreamingIK(fr3, q0)
    elbow = (0.3, float(ik.bounds.flip_side))  # joint 3 to 0.3 rad, on the side the motion started
    run = playback(ik, [start] * 5 + [goal] * 1500, lost=[8, 60, 61, 300], elbows=[None] * 100 + [elbow] * 1405)
    assert not any("refused" in c.reason for c in run.outputs)
    _plan_of(run)
    assert run.outputs[1400].position_error < 1e-3
    assert_stream_ok(fr3, run)


def test_the_stream_cli_takes_the_jump_approach(tmp_path, capsys, fr3):
    """A 1 kHz targets file with a 0.3 m jump (a coarser file's jump is smoothed by the 1 kHz
    resampling spline and approached on the line)."""
    from qpik.cli import main
    from qpik.io import load_joint_trajectory, save_cartesian_path

    _, start, goal = _step(fr3, (0.0, 0.3, 0.0))
    times = np.arange(1500) * 1e-3
    targets = tmp_path / "jump.csv"
    save_cartesian_path(targets, times, [start] * 100 + [goal] * 1400)
    outs = {}
    for approach in ("joint", "line"):
        outs[approach] = tmp_path / f"{approach}.csv"
        assert main(["stream", "--targets", str(targets), "--jump-approach", approach, "--out",
                     str(outs[approach])]) == 0
        assert "ACCEPTED" in capsys.readouterr().out
    joint, line = (load_joint_trajectory(outs[a]).q for a in ("joint", "line"))
    goal_error = {a: np.linalg.norm(fr3.fk(q[700])[:3, 3] - goal[:3, 3]) for a, q in (("joint", joint), ("line", line))}
    assert goal_error["joint"] < 1e-3 < goal_error["line"]  # 0.6 s after the jump: the joint move is there
    with pytest.raises(SystemExit):
        main(["stream", "--targets", str(targets), "--jump-approach", "straight"])


_FIRST_JUMP = """
import importlib, sys
from qpik.kernel_cache import KERNEL_MODULES, cached_kernels
from qpik.paths import home_configuration
from qpik.robot import Robot
from qpik.stream import StreamingIK

robot = Robot.load(sys.argv[1])
q0 = home_configuration(robot)
ik = StreamingIK(robot, q0)
kernels = cached_kernels([importlib.import_module(name) for name in KERNEL_MODULES])
before = [len(k.signatures) for k in kernels]
goal = robot.fk(q0)
goal[:3, 3] += (0.0, 0.3, 0.0)
reasons = [ik.step(goal).reason for _ in range(40)]
assert any("approaching it on a" in r for r in reasons), reasons[-1]
print([k.__name__ for k, n in zip(kernels, before) if len(k.signatures) > n])
"""


def test_the_first_jump_of_a_process_compiles_or_loads_no_kernel():
    """Every kernel signature a jump's planning ticks use is loaded at construction: loading
    one more cached overload (a kernel called from Python with a non-contiguous 3×3 slice)
    cost the first jump's tick 6–10 ms. In a fresh process, so no earlier test loaded it, with
    the cache the suite's earlier tests wrote (compiling from scratch registers a callee's
    overloads as its callers compile, so there the first jump pays nothing either)."""
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", _FIRST_JUMP, "fr3"], capture_output=True, text=True, cwd=root,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"kernels given a new signature by the first jump: {out.stdout.strip()}"


def test_a_joint_at_the_end_of_the_fr3_curve_under_a_moving_plan_divides_by_no_zero():
    """A fresh hostile stream (fifteenth session): the FR3's joint 4 started at its lower end,
    where its position-dependent velocity bound is 0, and a teleop target jumped while the arm
    moved; the moving-arm plan's check divided a velocity by that 0 bound and step() raised
    ZeroDivisionError."""
    from test_stream_hostile import _check_fresh_stream
    _check_fresh_stream("fr3", (0.0,) * 7, (3, -1), [("teleop", 4, (0.00390625, 3))], None, [])


def test_a_planner_that_fails_costs_the_move_not_the_tick(fr3, monkeypatch):
    """step() never raises: an exception inside the planning stages drops the move (the
    reference's line takes over) and says why."""
    import qpik.joint_move as joint_move

    def broken(*args, **kwargs):
        raise RuntimeError("broken planner")
        yield  # pragma: no cover (a generator)

    monkeypatch.setattr(joint_move.JumpPlan, "stages", classmethod(lambda cls, *a, **k: broken()))
    q0, start, goal = _step(fr3, (0.0, 0.3, 0.0))
    run = playback(StreamingIK(fr3, q0), [start] * 5 + [goal] * 1500)
    assert "planning a joint-space move failed (RuntimeError: broken planner)" in run.outputs[5].reason
    assert not any("approaching it on a" in c.reason for c in run.outputs)
    assert run.outputs[1400].position_error < 1e-3
    assert_stream_ok(fr3, run)
