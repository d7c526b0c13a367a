"""The certified stop's parts against independent references: the compiled chain against
Pinocchio, the check against the validator, the distance bound against a tick-by-tick scan."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.check import check_trajectory
from qpik.limits.certified_stop import brake_step
from qpik.limits.chain import Chain, advance_trig, chain_pose_trig
from qpik.limits.stop_distance import EVALUATION_BUDGET, FLOOR_SHARE, StopDistances, distance_failure
from qpik.paths import home_configuration
from qpik.robot import Robot
from qpik.scene import Scene
from qpik.stream import StreamingIK


@pytest.mark.parametrize("name, tool", [("fr3", None), ("fr3", "hand"), ("panda", None), ("panda", "hand")])
def test_the_compiled_chain_is_pinocchios(name, tool):
    robot = Robot.load(name, tool=tool) if tool else Robot.load(name)
    kin = robot.kinematics
    chain = Chain(kin, kin.frame_id(robot.ee_frame))
    rng = np.random.default_rng(1)
    lim = robot.joint_limits
    for _ in range(50):
        q = rng.uniform(lim.position_min, lim.position_max)
        np.testing.assert_allclose(chain.pose(q), kin.fk(q, robot.ee_frame), atol=1e-14)
    # the angle-addition update along 500 ticks of 2.5 rad/s stays on the direct evaluation
    q = rng.uniform(lim.position_min, lim.position_max)
    sin, cos, step, out = np.sin(q), np.cos(q), np.full(7, 2.5e-3), np.empty((4, 4))
    for _ in range(500):
        advance_trig(sin, cos, step)
        q = q + step
    chain_pose_trig(sin, cos, chain.placements, chain.axes, chain.frame, out)
    np.testing.assert_allclose(out, kin.fk(q, robot.ee_frame), atol=1e-13)


def _fast_controller(robot, ticks=400):
    """A controller 0.4 s into a fast circle (its kept plan is a stop from speed)."""
    from qpik.paths import circle, home_pose

    q0 = home_configuration(robot)
    _, poses = circle(home_pose(robot), radius=0.1, period=1.0, duration=1.0, ramp=0.2)
    ik = StreamingIK(robot, q0)
    commands = [ik.step(p).q for p in poses[:ticks]]
    return ik, q0, commands


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_following_the_kept_plan_is_accepted_to_rest(name):
    """The induction step, end to end: from a fast state, the kept plan alone (one brake_step
    per tick) is a stop the validator accepts at the SAFE limits, ending at rest."""
    robot = Robot.load(name)
    ik, q0, commands = _fast_controller(robot)
    s, caps = ik.state.copy(), ik.certified.caps.copy()
    assert np.linalg.norm(ik.history.velocity[:3]) > 0.2
    while np.max(np.abs(s.v)) > 1e-9 or np.max(np.abs(s.a)) > 1e-6:
        brake_step(s.q, s.v, s.a, caps[0], caps[1], ik.dt)
        commands.append(s.q.copy())
        assert len(commands) < 3000
    commands += [commands[-1]] * 3
    report = check_trajectory(robot, np.array(commands), q0, limits="safe")
    assert all(c.passed for c in report.conditions if c.kind == "necessary"), report.table()


def test_the_check_refuses_at_its_limit_and_not_below():
    """A real command of a fast circle, its flange acceleration differenced independently (Pinocchio
    FK, the validator's formula): with the check's translation-acceleration limit set 0.1 % below
    that value the command is refused for it, 0.1 % above it is not."""
    import copy

    from qpik.paths import circle, home_pose

    robot = Robot.load("fr3")
    q0 = home_configuration(robot)
    _, poses = circle(home_pose(robot), radius=0.1, period=1.0, duration=1.0, ramp=0.2)
    ik = StreamingIK(robot, q0, self_collision=False)
    for p in poses[:300]:
        ik.step(p)
    before, history = ik.state.copy(), copy.deepcopy(ik.history)
    ik.step(poses[300])
    s, stop = ik.state, ik.certified
    p_new = robot.kinematics.fk(s.q, robot.ee_frame)[:3, 3]
    acc = np.linalg.norm(((p_new - history.position) / ik.dt - history.velocity[:3]) / ik.dt)
    assert acc > 1.0  # a command that accelerates the flange
    outcomes = {}
    for share in (0.999, 1.001):
        stop.cartesian[1] = acc * share
        outcomes[share] = stop.check(s.q, s.v, s.a, before.q, before.a, copy.deepcopy(history))
    assert stop.describe(outcomes[0.999][0]) == "Cartesian translation acceleration" and outcomes[0.999][1] == 0
    assert outcomes[1.001][1] > 0 or outcomes[1.001][0] == 0  # passes the command itself


def test_a_stop_too_long_for_the_work_budget_is_a_refusal_not_a_pass():
    """certify skips a ladder entry whose nominal length exceeds the work left; if it skips
    every entry, nothing was verified and the answer is a refusal (BUDGET), never success —
    and a skipped entry does not change the verdict of the ones tried."""
    import copy

    from qpik.limits import certified_stop as cs
    from qpik.paths import circle, home_pose

    robot = Robot.load("fr3")
    _, poses = circle(home_pose(robot), radius=0.1, period=1.0, duration=1.0, ramp=0.2)
    ik = StreamingIK(robot, home_configuration(robot))
    for p in poses[:300]:
        ik.step(p)
    before, h = ik.state.copy(), copy.deepcopy(ik.history)
    ik.step(poses[300])
    s, c = ik.state, ik.certified

    def run(ladder, first=0):
        return cs.certify(s.q, s.v, s.a, before.q, before.a, h.position.copy(), h.rotation.copy(), h.velocity.copy(),
                          h.acceleration.copy(), c.dt, c.joint, c.sides, c.has_curve, c.escalation, c.cartesian,
                          c.chain.placements, c.chain.axes, c.chain.frame, np.array(ladder), first,
                          np.empty((2, 7)), c._scratch.copy(), c._trajectory.copy(),
                          np.array([cs.WORK_BUDGET, cs.EVALUATION_BUDGET]), *c._distance_arguments)

    assert run([1.0])[0] == 0  # the ordinary entry verifies
    assert run([50.0])[0] == cs.BUDGET  # 50 T* (≥ 0.6 s) does not fit in 700 ticks: refused, not passed
    assert run([1.0, 50.0], first=1)[:2] == run([1.0])[:2]


def test_the_distance_bound_finds_what_a_tick_by_tick_scan_finds():
    """Random stops of the FR3 with its hand near the mounting plane and its own links: the
    chunked bound and an exhaustive scan (every pair at every tick, qpik.scene / qpik.collision's
    own distances) agree on the first tick below the floor — and the cases include both."""
    robot = Robot.load("fr3", tool="hand")
    scene = Scene.default()
    ik = StreamingIK(robot, home_configuration(robot), scene=scene)
    d = StopDistances(ik._distance)
    rng = np.random.default_rng(3)
    found = {True: 0, False: 0, "budget": 0}
    margin = d.pair_margin
    for trial in range(60):
        q0 = home_configuration(robot) + rng.uniform(-1.0, 1.0, 7)
        q0[1] = rng.uniform(0.6, 1.7)  # leaning towards the table
        velocity = rng.uniform(-1.5, 1.5, 7)
        n = int(rng.integers(20, 200))
        t = np.arange(n)[:, None] * 1e-3
        traj = np.ascontiguousarray(q0 + velocity * t * (1 - t / (2 * n * 1e-3)))
        floor = np.minimum(FLOOR_SHARE * margin, _distances(robot, scene, traj[0]))
        below = _distances(robot, scene, traj) < floor
        expected = int(np.flatnonzero(below.any(axis=1))[0]) if below.any() else -1
        d.work[:] = np.nan  # no cached distances: each trial stands alone
        at, pair, _ = distance_failure(traj, n, traj[0], d.dh, d.cap_frame, d.cap_geometry, d.pairs, d.lever,
                                       d.pair_margin, d.kinds, d.params, d.frames, d.w0, d.w1, d.work,
                                       EVALUATION_BUDGET)
        if at == -2:  # past the evaluation budget: the caller refuses the command (conservative)
            found["budget"] += 1
            continue
        assert at == expected, (trial, at, expected)
        if at >= 0:
            assert below[at, pair]
        found[at >= 0] += 1
    assert found[True] >= 5 and found[False] >= 5 and found["budget"] <= 20, found


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_pairs_distance_moves_no_more_than_its_lever_row_allows(name):
    """The cheap bound of qpik.limits.stop_distance, against the exact distances: for random
    configurations and random joint moves s (straight in joint space), every pair's distance
    changes by at most lever[p] · max_k |q_k − q_0| — and the bound is not vacuous (within 10×
    of the largest change seen for the pairs that move)."""
    robot = Robot.load(name, tool="hand")
    scene = Scene.default().add_box((0.5, 0.0, 0.2), (0.05, 0.15, 0.03))
    ik = StreamingIK(robot, home_configuration(robot), scene=scene)
    d = StopDistances(ik._distance)
    rng = np.random.default_rng(11)
    lo, hi = robot.joint_limits.position_min, robot.joint_limits.position_max
    worst = np.zeros(len(d.pairs))
    for _ in range(300):
        q0 = rng.uniform(lo, hi)
        q1 = q0 + rng.normal(size=7) * rng.choice([0.01, 0.1, 0.5])
        path = q0 + np.linspace(0.0, 1.0, 30)[:, None] * (q1 - q0)
        change = np.abs(_distances(robot, scene, path) - _distances(robot, scene, q0)).max(axis=0)
        bound = d.lever[:len(d.pairs)] @ np.abs(q1 - q0)
        assert np.all(change <= bound + 1e-12), (change - bound).max()
        worst = np.maximum(worst, change / np.maximum(bound, 1e-12))
    assert np.median(worst[worst > 0]) > 0.1, np.median(worst[worst > 0])


def _distances(robot, scene, q):
    """Every pair of the controller's distance rows, in their order: self pairs, then scene pairs."""
    from qpik.collision import pair_distances

    return np.concatenate([np.atleast_2d(pair_distances(robot, q)), np.atleast_2d(scene.distances(robot, q))], axis=1)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_refused_command_is_blended_towards_the_plan_and_the_blend_is_verified(name):
    """recover(): from a fast state, a command whose stop the check refuses (the plan's next
    command with every joint's jerk pushed 60 % of its limit further along its motion) is
    replaced by p + λ (c − p), p the plan's next command (one brake_step with the kept caps,
    computed here), λ the largest share of BLEND whose stop verifies; that blend, then its
    stop to rest, is accepted by the validator at the SAFE limits after the commands so far."""
    import copy

    from qpik.limits import certified_stop as cs

    robot = Robot.load(name)
    ik, q0, commands = _fast_controller(robot)
    stop, dt = ik.certified, ik.dt
    before, history, caps = ik.state.copy(), copy.deepcopy(ik.history), stop.caps.copy()
    p = before.copy()
    brake_step(p.q, p.v, p.a, caps[0], caps[1], dt)
    push = 0.6 * stop.joint[4] * np.sign(before.v)  # rad/s³, along each joint's motion
    c = p.copy()
    c.a += push * dt
    c.v += push * dt**2
    c.q += push * dt**3
    code, _ = stop.check(c.q, c.v, c.a, before.q, before.a, copy.deepcopy(history))
    assert code != 0  # the pushed command is refused
    share = stop.recover(c.q, c.v, c.a, before.q, before.v, before.a, copy.deepcopy(history))
    assert share in cs.BLEND
    blended = p.q + share * (p.q + push * dt**3 - p.q)
    np.testing.assert_allclose(c.q, blended, rtol=0, atol=1e-15)
    trajectory = commands + [c.q.copy()]
    s = c.copy()
    while np.max(np.abs(s.v)) > 1e-9 or np.max(np.abs(s.a)) > 1e-6:
        brake_step(s.q, s.v, s.a, stop.caps[0], stop.caps[1], dt)
        trajectory.append(s.q.copy())
        assert len(trajectory) < 4000
    trajectory += [trajectory[-1]] * 3
    report = check_trajectory(robot, np.array(trajectory), q0, limits="safe")
    assert all(x.passed for x in report.conditions if x.kind == "necessary"), report.table()
    # every larger share was refused with the kept caps: λ is the largest that verifies
    h = history
    for larger in [b for b in cs.BLEND if b > share]:
        x = p.copy()
        x.q, x.v, x.a = p.q + larger * push * dt**3, p.v + larger * push * dt**2, p.a + larger * push * dt
        code, _, _ = cs.certify_with_caps(x.q, x.v, x.a, before.q, before.a, h.position, h.rotation, h.velocity,
                                          h.acceleration, dt, stop.joint, stop.sides, stop.has_curve, stop.cartesian,
                                          stop.chain.placements, stop.chain.axes, stop.chain.frame, caps.copy(),
                                          stop._scratch.copy(), stop._trajectory.copy(),
                                          np.array([cs.WORK_BUDGET, cs.EVALUATION_BUDGET]), *stop._distance_arguments)
        assert code != 0, larger
