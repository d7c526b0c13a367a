"""Stamped target streams (qpik.target_stream) and their hook into StreamingIK: set_target,
step(stamp=), the policy thread (qpik.live) and the bridge driven by it. Every command
sequence goes through the validator."""

import math
import threading
import time

import numpy as np
import pytest

from qpik.check import check_trajectory
from qpik.franka import run_path
from qpik.geometry import so3_exp, so3_log
from qpik.live import PolicyThread, run_simulated
from qpik.paths import home_configuration, home_pose, ramped_figure_eight_at
from qpik.playback import playback_stamped
from qpik.reference import ReferenceLimits
from qpik.robot import Robot
from qpik.sim import Simulator
from qpik.stream import Status, StreamingIK
from qpik.target_stream import SampleResult, StreamStatus, TargetStream, knot_derivatives

from fake_franka import FakeFranka

DT = 1e-3
ACC, JERK = np.r_[[4.0] * 3, [8.0] * 3], np.r_[[100.0] * 3, [300.0] * 3]  # of stop segments


def moving_pose(t):
    """A pose moving in all six axes (m, rad), smooth, t in s."""
    T = np.eye(4)
    T[:3, 3] = [0.4 + 0.1 * math.sin(2 * t), 0.08 * math.sin(3 * t), 0.5 + 0.05 * math.cos(t)]
    T[:3, :3] = so3_exp(np.array([0.3 * math.sin(t), 0.2 * math.cos(1.5 * t), 0.8 * t]))
    return T


def run_stream(stream, stamps, arrivals, pose_of, ticks, schedule=None):
    """Push sample i at the first tick at or after arrivals[i]; the output pose every tick.
    ``schedule`` (a list) receives the stamp time at which each tick's output is aimed."""
    out, i = [], 0
    for k in range(ticks):
        now = k * DT
        while i < len(stamps) and arrivals[i] <= now + 1e-12:
            if stream.push(pose_of(stamps[i]), stamps[i], now) == SampleResult.NEW and i > 0:
                end = stream._segment.end  # the segment just planned ends on the sample
                np.testing.assert_allclose(stream.target(end), pose_of(stamps[i]), atol=1e-9)
            i += 1
        out.append(stream.target(now))
        if schedule is not None:
            schedule.append(now - stream.offset - stream.delay if stream.delay is not None else math.nan)
    return out


def differences(poses):
    """Position and rotation (world angular) velocity, acceleration, jerk of a 1 kHz pose sequence."""
    p = np.array([T[:3, 3] for T in poses])
    w = np.array([so3_log(b[:3, :3] @ a[:3, :3].T) for a, b in zip(poses[:-1], poses[1:])]) / DT
    v = np.diff(p, axis=0) / DT
    return [(v, w), (np.diff(v, axis=0) / DT, np.diff(w, axis=0) / DT),
            (np.diff(v, 2, axis=0) / DT**2, np.diff(w, 2, axis=0) / DT**2)]


# ---------------------------------------------------------------------------- the interpolation
def test_knot_derivatives_are_exact_for_cubics_on_uneven_stamps():
    s = np.array([0.0, 0.031, 0.07, 0.1])
    x = np.stack([2 - s + 3 * s**2 - 5 * s**3, 0.5 * s], axis=1)
    v, a = knot_derivatives(s, x)
    np.testing.assert_allclose(v, [-1 + 6 * 0.1 - 15 * 0.01, 0.5], atol=1e-12)
    np.testing.assert_allclose(a, [6 - 30 * 0.1, 0.0], atol=1e-10)
    v, a = knot_derivatives(s, np.vstack([x[:-1], x[-2]]))  # the same pose again: at rest
    assert not v.any() and not a.any()


@pytest.mark.parametrize("rate", [10.0, 30.0, 100.0])
def test_interpolation_is_c2_passes_through_every_sample_one_period_late(rate):
    rng = np.random.default_rng(int(rate))
    period = 1 / rate
    stamps = 100.0 + np.arange(int(2.0 * rate)) * period + rng.uniform(-0.1, 0.1, int(2.0 * rate)) * period
    latency = 0.004 + rng.uniform(0, 0.002, len(stamps))  # the offset is the smallest arrival − stamp
    arrivals = stamps - 100.0 + latency
    stream = TargetStream(ACC, JERK)
    schedule = []
    out = run_stream(stream, stamps, arrivals, moving_pose, int(2.3 * 1000), schedule)
    assert stream.offset == pytest.approx(-100.0 + latency.min(), abs=1e-3)  # to the tick seeing the fastest arrival
    assert stream.period == pytest.approx(period, rel=0.05)
    assert period <= stream.delay < 1.3 * period + 3e-3  # one period plus the jitter margin
    # the output against the path at its own schedule (stamp − offset − delay), in steady state
    errors = [np.linalg.norm(out[k][:3, 3] - moving_pose(schedule[k])[:3, 3]) for k in range(1000, 2000)]
    assert np.median(errors) < (3e-4 if rate == 10 else 1e-4)
    # C²: acceleration changes by at most (bounded jerk)·dt between ticks, in every axis
    (v, w), (a, al), (j, jl) = differences(out[int(0.2 * 1000):int(1.9 * 1000)])
    assert np.abs(j).max() < 400 and np.abs(jl).max() < 2000
    assert np.abs(a).max() < 4 and np.abs(v).max() < 1.0
    assert stream.counts.new == len(stamps) and stream.counts.out_of_order == 0


def test_a_stream_that_slows_to_rest_stops_on_its_last_sample_without_overshoot():
    """The figure-eight's ramp-out sampled at 30 Hz: the output settles on the last sample
    and never passes it (the interpolation does not ring)."""
    center = np.eye(4)
    stamps = np.arange(0.0, 5.5 + 1e-9, 1 / 30)
    pose = lambda t: ramped_figure_eight_at(center, t, duration=5.5)  # noqa: E731
    stream = TargetStream(ACC, JERK)
    out = run_stream(stream, stamps, stamps, pose, 6500)
    last = pose(stamps[-1])[:3, 3]
    direction = pose(stamps[-1])[:3, 3] - pose(stamps[-1] - 0.3)[:3, 3]
    direction /= np.linalg.norm(direction)
    beyond = max((T[:3, 3] - last) @ direction for T in out[5000:])
    assert beyond < 1e-6
    np.testing.assert_allclose(out[-1][:3, 3], last, atol=1e-12)
    assert stream.status(6.5) == StreamStatus.STALE


def test_a_stream_that_dies_while_moving_ends_on_its_last_sample_at_rest_within_the_stop_bounds():
    stamps = np.arange(0.0, 0.5, 1 / 30)
    stream = TargetStream(ACC, JERK, stale_timeout=0.1)
    out = run_stream(stream, stamps, stamps, moving_pose, 3000)
    last = moving_pose(stamps[-1])
    np.testing.assert_allclose(out[-1], last, atol=1e-12)
    (v, w), (a, al), (j, jl) = differences(out[600:])  # after the last segment: the stop segment
    np.testing.assert_array_less(np.abs(a).max(axis=0), ACC[:3] * 1.001)
    np.testing.assert_array_less(np.abs(j).max(axis=0), JERK[:3] * 1.001)
    assert np.abs(v[-100:]).max() < 1e-9 and np.abs(w[-100:]).max() < 1e-9
    assert stream.counts.stops >= 1
    assert stream.status(stamps[-1] + 0.05) == StreamStatus.LATE
    assert stream.status(3.0) == StreamStatus.STALE and "stale" in stream.reason(3.0)


def _beyond_last_sample(out, last, k_stop):
    """How far (m) the output went past the last sample's position, per axis in the direction
    it was approaching it, from tick k_stop (the stop segment's start) on."""
    p = np.array([T[:3, 3] for T in out])
    d, v = last - p[k_stop - 1], p[k_stop - 1] - p[k_stop - 2]
    side = np.where(np.abs(d) > 1e-12, np.sign(d), np.sign(v))
    return float(((p[k_stop:] - last) * side).max())


@pytest.mark.parametrize("lookahead", [0.0, 0.2])
def test_a_lookahead_lets_a_dying_stream_stop_on_its_last_sample_without_overshoot(lookahead):
    stamps = np.arange(0.0, 0.5, 1 / 30)
    stream = TargetStream(ACC, JERK, lookahead=lookahead)
    out, k_stop = [], None
    for k in range(2500):
        now = k * DT
        i = int(np.searchsorted(stamps, now + 1e-12, side="right"))
        if i:
            stream.push(moving_pose(stamps[i - 1]), stamps[i - 1], now)
        stops = stream.counts.stops
        out.append(stream.target(now))
        if k_stop is None and i == len(stamps) and stream.counts.stops > stops:
            k_stop = k
    last = moving_pose(stamps[-1])
    beyond = _beyond_last_sample(out, last[:3, 3], k_stop)
    if lookahead:
        assert beyond < 1e-9  # the brake fits in the lookahead: never past the last sample
        assert stream.delay == pytest.approx(1 / 30 + lookahead, abs=2e-3)
    else:
        assert beyond > 1e-3  # one period of delay: it must brake past it (and come back)
    np.testing.assert_allclose(out[-1], last, atol=1e-12)
    (v, w), (a, al), (j, jl) = differences(out[k_stop:])
    np.testing.assert_array_less(np.abs(a).max(axis=0), ACC[:3] * 1.001)
    np.testing.assert_array_less(np.abs(j).max(axis=0), JERK[:3] * 1.001)


def test_repeated_conflicting_out_of_order_and_invalid_samples_are_dropped_and_counted():
    stream = TargetStream(ACC, JERK)
    clean = TargetStream(ACC, JERK)
    stamps = np.arange(0.0, 1.0, 0.05)
    out, ref = [], []
    for k in range(1000):
        now = k * DT
        i = int(now / 0.05 + 1e-9)
        s = stamps[i]
        clean.push(moving_pose(s), s, now)
        results = [stream.push(moving_pose(s), s, now)]
        if i > 2:
            results.append(stream.push(moving_pose(stamps[i - 2]), stamps[i - 2], now))  # out of order
            results.append(stream.push(moving_pose(s + 1.0), s, now))  # same stamp, another pose
            bad = moving_pose(s)
            bad[0, 0] = np.nan
            results.append(stream.push(bad, s + 0.01, now))  # invalid pose
            results.append(stream.push(moving_pose(s), math.inf, now))  # invalid stamp
            assert results[1:] == [SampleResult.OUT_OF_ORDER, SampleResult.CONFLICT, SampleResult.REJECTED,
                                   SampleResult.REJECTED]
        out.append(stream.target(now))
        ref.append(clean.target(now))
    np.testing.assert_array_equal(np.array(out), np.array(ref))  # none of them changed the motion
    c = stream.counts
    assert c.new == 20 and c.held == 1000 - 20 and c.out_of_order == c.conflicts == 1000 - 150
    assert c.rejected == 2 * (1000 - 150)


def test_a_stream_restarts_after_going_stale():
    stream = TargetStream(ACC, JERK, stale_timeout=0.1)
    a, b = moving_pose(0.0), moving_pose(0.2)
    stream.push(a, 5.0, 0.0)
    stream.push(a, 5.05, 0.05)
    assert stream.period == pytest.approx(0.05)
    assert stream.push(b, 9.0, 1.0) == SampleResult.NEW  # stale before: a new stream
    assert stream.period is None and stream.counts.streams == 2
    out = [stream.target(1.0 + k * DT) for k in range(3000)]  # reached by a stop segment from a
    np.testing.assert_allclose(out[0], a, atol=1e-12)
    np.testing.assert_allclose(out[-1], b, atol=1e-12)
    (v, w), (acc, al), (j, jl) = differences(out)
    np.testing.assert_array_less(np.abs(acc).max(axis=0), ACC[:3] * 1.001)
    np.testing.assert_array_less(np.abs(al).max(axis=0), ACC[3:] * 1.001)
    np.testing.assert_array_less(np.abs(j).max(axis=0), JERK[:3] * 1.001)


def test_a_sample_stamped_far_ahead_is_dropped_and_the_motion_goes_on():
    """A clock glitch: one sample stamped 1000 s ahead. Taken as a sample it is reached 1000 s
    later, and the segment from the moving output to it bulges metres away; it is dropped."""
    stream, clean = TargetStream(ACC, JERK), TargetStream(ACC, JERK)
    out, ref = [], []
    for k in range(1000):
        now = k * DT
        if k % 50 == 0:
            s = now
            assert clean.push(moving_pose(s), s, now) == SampleResult.NEW
            glitch = 1000.0 if k == 500 else 0.0
            assert stream.push(moving_pose(s), s + glitch, now) == (SampleResult.AHEAD if glitch else SampleResult.NEW)
            if glitch:
                stream.push(moving_pose(s), s, now)
        out.append(stream.target(now))
        ref.append(clean.target(now))
    np.testing.assert_array_equal(np.array(out), np.array(ref))
    assert stream.counts.ahead == 1


def test_a_caller_whose_clock_restarted_is_followed_after_the_stale_timeout():
    """Stamps that start again from 0 (a restarted policy process) are out of order while the
    stream is live; once it is stale they start a new stream, which is followed."""
    stream = TargetStream(ACC, JERK, stale_timeout=0.1)
    results = []
    for k in range(3000):
        now = k * DT
        if k % 20 == 0:
            s = 100.0 + now if k < 1000 else (k - 1000) * DT
            results.append(stream.push(moving_pose(now), s, now))
    new_stream = results[50:]  # from the restart at k = 1000 on
    assert new_stream[:4] == [SampleResult.OUT_OF_ORDER] * 4  # the last new sample at 0.98 s: not yet stale
    assert set(new_stream[4:]) == {SampleResult.NEW} and stream.counts.streams == 2
    assert stream.status(2.999) == StreamStatus.FOLLOWING
    np.testing.assert_allclose(stream.target(5.0), moving_pose(2.98), atol=1e-9)  # it ends on the newest sample


def test_near_duplicate_noisy_samples_keep_the_output_next_to_the_samples():
    """Every fifth sample of a 100 Hz stream is followed 1 µs later by a copy 5 mm off (two
    sources, or a device's noise): the polynomial through them had a slope of km/s, and the
    output, re-planned from its own growing velocity, ran 10⁵–10⁹ mm off the samples (measured).
    With the caps StreamingIK gives its stream it stays within 2 cm of them."""
    limits = ReferenceLimits.for_robot(Robot.load("fr3"))
    stream = TargetStream(0.5 * limits.acceleration, 0.5 * limits.jerk, velocity_cap=limits.velocity,
                          acceleration_cap=limits.acceleration)
    rng = np.random.default_rng(3)
    seen, worst = [], 0.0
    for k in range(2000):
        now = k * DT
        if k % 10 == 0:
            s = now
            for stamp, offset in ((s, 0.0), (s + 1e-6, 0.005)) if k % 50 == 0 else ((s, 0.0),):
                pose = moving_pose(stamp)
                pose[:3, 3] += offset * rng.normal(size=3) / math.sqrt(3)
                assert stream.push(pose, stamp, now) == SampleResult.NEW
                seen.append(pose[:3, 3])
        out = stream.target(now)[:3, 3]
        worst = max(worst, min(np.linalg.norm(out - p) for p in seen[-20:]))
    assert worst < 0.02, worst


def _step_stream(rate, step, rest=0.3, after=1.5):
    """Stamps and poses of a ``rate`` Hz stream resting at moving_pose(0), then at that pose
    moved by ``step`` (m), from the first sample after ``rest`` s."""
    stamps = np.arange(0.0, rest + after, 1.0 / rate)
    start = moving_pose(0.0)
    goal = start.copy()
    goal[:3, 3] += step
    return stamps, [start if t < rest else goal for t in stamps]


def test_a_sample_faster_than_the_jump_speed_is_a_jump_the_output_rests_on_from_its_arrival():
    """0.3 m between two 30 Hz samples (9 m/s) is a new goal: the output is the sample from the
    tick it arrives and never passes it. Interpolated (no jump_speed) the sample got the
    largest slope the caps allow and the output ran past it."""
    stamps, poses = _step_stream(30.0, (0.3, 0.0, 0.0))
    limits = ReferenceLimits.for_robot(Robot.load("fr3"))
    caps = dict(velocity_cap=limits.velocity, acceleration_cap=limits.acceleration)
    jumping = TargetStream(ACC, JERK, jump_speed=(3.0, 2.5), **caps)
    out = run_stream(jumping, stamps, stamps, lambda t: poses[int(round(t * 30.0))], 2000)
    first = next(i for i, T in enumerate(poses) if T is not poses[0])
    k = int(np.ceil(stamps[first] / DT - 1e-9))  # the first goal sample arrives at this tick
    x = np.array([T[0, 3] for T in out]) - poses[0][0, 3]
    assert np.all(np.abs(x[:k]) < 1e-12) and np.all(np.abs(x[k:] - 0.3) < 1e-12)
    assert jumping.counts.jumps == 1
    smooth = TargetStream(ACC, JERK, **caps)
    x = np.array([T[0, 3] for T in run_stream(smooth, stamps, stamps, lambda t: poses[int(round(t * 30.0))], 2000)])
    assert x.max() - poses[0][0, 3] > 0.31 and smooth.counts.jumps == 0  # what the rule is for


def test_after_a_jump_the_stream_is_interpolated_from_the_jump_sample_on():
    """A 100 Hz stream that jumps 0.2 m and goes on moving: the samples after the jump are
    fitted through the jump sample and later ones only (the knots restart), so the output
    passes through every later sample (run_stream checks each segment's end) at the path's
    speed (≤ 0.3 m/s here). With the knots reaching back across the jump it ran at 24 m/s.
    (Its acceleration right after the jump is the rest-to-path-speed start of one period,
    ~40 m/s²: the reference shapes that, as any jump.)"""
    stamps = np.arange(0.0, 1.0, 0.01)
    shifted = lambda t: moving_pose(t) if t < 0.5 else _moved(moving_pose(t), (0.0, 0.2, 0.0))  # noqa: E731
    stream = TargetStream(ACC, JERK, jump_speed=(3.0, 2.5))
    out = run_stream(stream, stamps, stamps, shifted, 1200)
    assert stream.counts.jumps == 1
    (v, _), _, _ = differences(out[502:990])  # from the tick after the jump on
    assert np.abs(v).max() < 1.0


def _moved(T, offset):
    T = T.copy()
    T[:3, 3] += offset
    return T


def test_a_still_target_recomputed_every_tick_is_still_for_the_reference(fr3):
    """A held pose that a stream recomputes each tick differs by ~1e-16 between ticks. The
    reference approached such a jumped-to target as a moving one (catching up with its locked
    bounds) and the arm ran 21 mm past it; now it is approached as the exact one, to rounding."""
    from qpik.reference import CartesianReference

    start = home_pose(fr3)
    goal = _moved(start, (0.0, 0.0, -0.25))
    rng = np.random.default_rng(5)
    exact, noisy = (CartesianReference(start, ReferenceLimits.for_robot(fr3)) for _ in range(2))
    worst = 0.0
    for _ in range(1500):
        exact.update(goal)
        jittered = goal.copy()
        jittered[:3, 3] += rng.uniform(-1e-16, 1e-16, 3)
        noisy.update(jittered)
        worst = max(worst, np.abs(exact.position - noisy.position).max())
    assert worst < 1e-12, worst
    assert np.abs(exact.position - goal[:3, 3]).max() < 1e-9


def test_a_stamped_step_from_rest_is_a_planned_joint_move_without_overshoot(fr3):
    """A 0.25 m step in a 100 Hz stamped stream: the arm is at rest when the jump arrives, so
    StreamingIK plans a joint-space move to it; the flange never passes the goal by 1 mm
    (through the interpolated jump sample it ran 5–66 mm past such goals) and every command
    passes the validator."""
    q0 = home_configuration(fr3)
    start = fr3.fk(q0)
    goal = _moved(start, (0.05, 0.2, -0.14))
    stamps = np.arange(0.0, 2.0, 0.01)
    run = playback_stamped(StreamingIK(fr3, q0), [start if t < 0.3 else goal for t in stamps], stamps, ticks=2100)
    commands = run.commands
    assert any("approaching it on a" in c.reason for c in run.outputs) and run.reached_rest
    d = goal[:3, 3] - start[:3, 3]
    along = np.array([(fr3.fk(q)[:3, 3] - start[:3, 3]) @ d / np.linalg.norm(d) for q in commands])
    assert along.max() < np.linalg.norm(d) + 1e-3
    assert np.linalg.norm(fr3.fk(commands[-1])[:3, 3] - goal[:3, 3]) < 1e-3
    report = check_trajectory(fr3, commands, q0)
    assert report.ok, report.table()


def test_bad_stream_parameters_raise():
    with pytest.raises(ValueError, match="positive"):
        TargetStream(np.zeros(6), JERK)
    with pytest.raises(ValueError, match="window"):
        TargetStream(ACC, JERK, window=2)
    with pytest.raises(ValueError, match="lookahead"):
        TargetStream(ACC, JERK, lookahead=-0.1)


# ---------------------------------------------------------------------------- through StreamingIK
def _figure_eight_through_ik(robot, rate, lim=None, stop_after=None, stale_timeout=0.2):
    q0 = home_configuration(robot)
    ik = StreamingIK(robot, q0, reference_limits=lim)
    ik.stream.stale_timeout = stale_timeout
    center = home_pose(robot)
    commands, cmds, errors = [], [], []
    for k in range(1, 6000):
        now = k * DT
        s = math.floor(now * rate + 1e-9) / rate
        if stop_after is not None:
            s = min(s, stop_after)
        cmd = ik.step(ramped_figure_eight_at(center, s, duration=5.5), stamp=s)
        commands.append(cmd.q)
        cmds.append(cmd)
        p = robot.kinematics.fk(cmd.q, robot.ee_frame)[:3, 3]
        errors.append(np.linalg.norm(p - ramped_figure_eight_at(center, now - 1 / rate, duration=5.5)[:3, 3]))
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step().q)
    commands += [commands[-1]] * 2
    return ik, np.array(commands), cmds, np.array(errors), q0


@pytest.mark.parametrize("rate", [10, 100])
def test_stamped_figure_eight_is_followed_one_period_late_within_a_millimetre(fr3, rate):
    ik, commands, cmds, errors, q0 = _figure_eight_through_ik(fr3, rate, ReferenceLimits.for_robot(fr3, 0.9, 0.9, 0.9))
    report = check_trajectory(fr3, commands, q0)
    assert report.ok, report.table()
    assert errors.max() < (2e-3 if rate == 10 else 1e-3) and np.median(errors) < 2e-4
    assert {c.stream for c in cmds[200:5400]} == {"following"}


def test_a_stream_that_dies_brings_the_arm_to_rest_on_the_last_sample_within_every_limit(panda):
    stop = 2.0
    ik, commands, cmds, errors, q0 = _figure_eight_through_ik(panda, 30, stop_after=stop, stale_timeout=0.2)
    report = check_trajectory(panda, commands, q0)
    assert report.ok, report.table()
    last = ramped_figure_eight_at(home_pose(panda), stop, duration=5.5)
    at = int(round(stop / DT))
    assert cmds[at + 100].stream == "late" and "overdue" in cmds[at + 100].reason
    assert cmds[at + 300].stream == "stale" and "stale" in cmds[at + 300].reason
    final = panda.kinematics.fk(commands[-1], panda.ee_frame)
    assert np.linalg.norm(final[:3, 3] - last[:3, 3]) < 1e-4
    assert cmds[5990].status in (Status.TRACKING, Status.LIMITED)
    assert np.abs(commands[5900] - commands[5990]).max() < 1e-9  # at rest long before the end


def test_with_a_lookahead_the_arm_stops_on_the_last_sample_of_a_dying_stream(fr3):
    """FR3, default reference limits, the figure-eight at 30 Hz dies at 2 s (0.3 m/s):
    with ik.stream.lookahead = 0.5 s the commanded flange never passes the last sample."""
    q0 = home_configuration(fr3)
    ik = StreamingIK(fr3, q0)
    ik.stream.lookahead = 0.5
    center = home_pose(fr3)
    out, commands, k_stop = [], [], None
    for k in range(1, 4000):
        s = min(math.floor(k * DT * 30 + 1e-9) / 30, 2.0)
        stops = ik.stream.counts.stops
        commands.append(ik.step(ramped_figure_eight_at(center, s, duration=5.5), stamp=s).q)
        out.append(fr3.kinematics.fk(commands[-1], fr3.ee_frame))
        if k_stop is None and s == 2.0 and ik.stream.counts.stops > stops:
            k_stop = k - 1
    last = ramped_figure_eight_at(center, 2.0, duration=5.5)[:3, 3]
    assert _beyond_last_sample(out, last, k_stop) < 1e-5
    assert np.linalg.norm(out[-1][:3, 3] - last) < 1e-6
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step().q)
    report = check_trajectory(fr3, np.array(commands + [commands[-1]] * 2), q0)
    assert report.ok, report.table()


def test_step_without_stamps_is_unchanged_and_set_target_equals_passing_the_target(fr3):
    q0 = home_configuration(fr3)
    a, b = StreamingIK(fr3, q0), StreamingIK(fr3, q0)
    target = home_pose(fr3)
    target[1, 3] += 0.05
    qa, qb = [], []
    for _ in range(300):
        qa.append(a.step(target).q)
        b.set_target(target)
        target[2, 3] += 1e-5  # the caller reuses its array: set_target copied it
        target[2, 3] -= 1e-5
        qb.append(b.step().q)
    np.testing.assert_array_equal(np.array(qa), np.array(qb))
    assert a.stream.counts.new == 0
    with pytest.raises(ValueError, match="orthonormal"):
        b.set_target(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_step_without_a_target_goes_on_following_the_stamped_stream(fr3):
    """Samples passed with step(pose, stamp=…) at 50 Hz and step() on the ticks between: the
    same commands as set_target(pose, stamp=…) and step() on every tick, never invalid_target."""
    q0 = home_configuration(fr3)
    a, b = StreamingIK(fr3, q0), StreamingIK(fr3, q0)
    center = home_pose(fr3)
    ca, cb = [], []
    for k in range(1500):
        if k % 20 == 0:
            s = k * DT
            ca.append(a.step(ramped_figure_eight_at(center, s), stamp=s))
            b.set_target(ramped_figure_eight_at(center, s), stamp=s)
        else:
            ca.append(a.step())
        cb.append(b.step())
    np.testing.assert_array_equal(np.array([c.q for c in ca]), np.array([c.q for c in cb]))
    assert all(c.status != Status.INVALID_TARGET and c.stream == "following" for c in ca)
    a.stop()
    while not a.at_rest:
        ca.append(a.step())
    report = check_trajectory(fr3, np.array([c.q for c in ca] + [ca[-1].q] * 2), q0)
    assert report.ok, report.table()


def test_a_rejected_stamped_sample_is_reported_and_the_motion_goes_on(fr3):
    q0 = home_configuration(fr3)
    ik = StreamingIK(fr3, q0)
    center = home_pose(fr3)
    cmds = []
    bad = ik.step(np.full((4, 4), np.nan), stamp=0.0)  # before any good sample: rejected like an unstamped one
    assert bad.status == Status.INVALID_TARGET
    for k in range(1, 400):
        s = math.floor(k * DT * 30) / 30
        pose = ramped_figure_eight_at(center, s)
        if 200 <= k < 210:
            pose = pose.copy()
            pose[0, 3] = np.nan
        cmds.append(ik.step(pose, stamp=s + (0.001 if 200 <= k < 210 else 0.0)))
    assert all("rejected" in c.reason and c.status != Status.INVALID_TARGET for c in cmds[199:209])
    assert "rejected" not in cmds[220].reason and ik.stream.counts.rejected == 11
    assert all(c.status == Status.TRACKING for c in cmds[150:399])  # the motion went on, on target


def test_set_target_from_another_thread_is_never_torn(fr3):
    """A thread hammers set_target with poses whose x encodes their stamp; every sample the
    stream receives must be a consistent (pose, stamp) pair."""
    q0 = home_configuration(fr3)
    ik = StreamingIK(fr3, q0)
    center = home_pose(fr3)
    seen = []
    push = ik.stream.push

    def spy(pose, stamp, now):
        seen.append((float(pose[0, 3]), stamp))
        return push(pose, stamp, now)

    ik.stream.push = spy
    halt = threading.Event()

    def writer():
        k = 0
        while not halt.is_set():
            stamp = ik.time + k * 1e-9
            T = center.copy()
            T[0, 3] += 1e-3 * stamp
            ik.set_target(T, stamp=stamp)
            k += 1

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        for k in range(1500):
            ik.step()
            if k % 50 == 0:
                time.sleep(1e-4)  # hand the GIL to the writer now and then, however loaded the machine
    finally:
        halt.set()
        thread.join()
    assert len(seen) == 1500 and len({s for _, s in seen}) > 20
    for x, stamp in seen:
        assert x == center[0, 3] + 1e-3 * stamp


@pytest.fixture
def prompt_threads():
    """The policy threads below run on the controller's simulated clock, which the loop advances
    faster than real time while it holds the GIL (CPython switches threads every 5 ms by
    default: 25–50 simulated ticks). Switching every 50 µs lets a thread see the clock at (about)
    every tick, so its samples come at its rate and not in bursts; without it, the stamp
    intervals of an idle machine came out 3–50 ms for a 33 ms rate and these tests flaked."""
    import sys

    before = sys.getswitchinterval()
    sys.setswitchinterval(5e-5)
    yield
    sys.setswitchinterval(before)


def test_a_30hz_policy_thread_drives_the_simulated_arm(fr3, prompt_threads):
    q0 = home_configuration(fr3)
    ik = StreamingIK(fr3, q0)  # default reference limits: see the README on irregular arrivals at 0.9
    sim = Simulator(fr3, q0)
    center = home_pose(fr3)
    policy = PolicyThread(ik, lambda t: ramped_figure_eight_at(center, t, duration=3.0),
                          rate=30, clock=lambda: ik.time)
    with policy:
        result = run_simulated(ik, sim, 4.5)
    assert policy.error is None and policy.samples >= 30
    assert result.at_rest
    report = check_trajectory(fr3, result.commands, q0)
    assert report.ok, report.table()
    # the thread paces itself on the simulated clock, which the loop runs ~10× faster than
    # real time: how evenly it samples is the scheduler's (a median of 26 ms came out under
    # load, 33 ms idle), so only its order of magnitude is asserted — not 1 kHz, not stalled
    assert ik.stream.counts.new >= 30 and 0.5 / 30 <= ik.stream.period <= 2 / 30
    # at rest on the last sample (the thread's timing is the scheduler's: how late it came is not tested)
    final = fr3.kinematics.fk(result.commands[-1], fr3.ee_frame)
    np.testing.assert_allclose(final[:3, 3], ik.stream._poses[-1][:3, 3], atol=1e-4)


def test_the_bridge_is_driven_by_a_policy_thread(fr3, prompt_threads):
    q0 = home_configuration(fr3)
    # no lost packets here (test_franka has them): after one the controller lags its reference
    # for a while, stamped or not, and this test is about the thread driving the loop
    fake = FakeFranka(fr3, q0)
    center = home_pose(fr3)
    threads, stamps = [], []

    def policy(t):
        stamps.append(t)
        return ramped_figure_eight_at(center, t, duration=2.0, ramp=1.0, width=0.1, height=0.08)

    def start(ik):
        threads.append(PolicyThread(ik, policy, rate=30, clock=lambda: ik.time).start())

    def stop_requested():
        # 0.5 s after the thread has sent the resting end of the path (t ≥ 2 s), whenever the
        # scheduler let it: a starved thread once sent its last sample before 2 s on a loaded CI
        # machine, and a stop at a fixed 2.6 s then rested 0.25 mm short. 10 s caps a dead thread.
        if not threads or not stamps:
            return False
        now, last = threads[0].ik.time, stamps[-1]
        return now > 10.0 or (last >= 2.0 and now > last + 0.5)

    try:
        result = run_path("172.16.0.2", None, None, fr3, franka=fake, on_start=start,
                          stop_requested=stop_requested)
    finally:
        for t in threads:
            t.stop()
    assert result.ok, result.error
    assert threads[0].samples >= 20 and threads[0].error is None
    report = check_trajectory(fr3, fake.seen, q0)
    assert report.ok, report.table()
    final = fr3.kinematics.fk(fake.seen[-1], fr3.ee_frame)  # at the path's end, where the policy rests
    np.testing.assert_allclose(final[:3, 3], threads[0].policy(10.0)[:3, 3], atol=1e-4)
    with pytest.raises(ValueError, match="stop_requested"):
        run_path("172.16.0.2", None, None, fr3, franka=fake)


@pytest.mark.parametrize("seed", range(4))
def test_random_irregular_stamped_streams_are_accepted_and_end_at_rest(robot, seed):
    """Random rate (10–100 Hz), stamp jitter, latency bursts, drops, a few invalid samples and
    a stream that dies at a random moment, on a random smooth path with rotation: every
    command sequence is accepted and ends at rest."""
    rng = np.random.default_rng(100 + seed)
    q0 = home_configuration(robot)
    center = home_pose(robot)
    ik = StreamingIK(robot, q0)
    rate = rng.uniform(10, 100)
    n = int(2.0 * rate)
    stamps = np.arange(n) / rate + rng.uniform(-0.2, 0.2, n) / rate * rng.random()
    stamps = np.sort(stamps)
    arrivals = np.maximum.accumulate(stamps + rng.exponential(0.003, n) + (rng.random(n) < 0.1) * rng.uniform(0, 0.05, n))
    keep = rng.random(n) > rng.uniform(0, 0.2)
    amp, freq = rng.uniform(-0.08, 0.08, 6), rng.uniform(0.2, 1.0, 6)
    amp[3:] *= 3  # rad

    def pose(t):
        T = center.copy()
        x = amp * np.sin(2 * np.pi * freq * t) * min(1.0, t)
        T[:3, 3] += x[:3]
        T[:3, :3] = so3_exp(x[3:]) @ center[:3, :3]
        return T

    dies = rng.uniform(0.8, 2.0)
    commands, i = [], -1
    for k in range(1, 2600):
        now = k * DT
        while i + 1 < n and arrivals[i + 1] <= now and stamps[i + 1] < dies:
            i += 1
        if i < 0 or not keep[i]:
            cmd = ik.step(pose(0.0) if i < 0 else pose(stamps[i - 1] if i else 0.0), stamp=stamps[max(i - 1, 0)])
        else:
            sample = pose(stamps[i])
            if rng.random() < 0.002:
                sample[1, 1] = 2.0  # not a rotation: rejected, dropped
            cmd = ik.step(sample, stamp=stamps[i])
        commands.append(cmd.q)
    assert cmd.stream == "stale"
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step().q)
    commands += [commands[-1]] * 2
    report = check_trajectory(robot, np.array(commands), q0)
    assert report.ok, report.table()
