"""The stopping envelope: what the predicate calls brakeable really can be stopped, and the
compiled joint box keeps the formulas of the spec."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.limits.braking import brake_jerk, brakeable_upper
from qpik.limits.joint import JointMotionBounds, JointState
from qpik.paths import home_configuration
from qpik.stream import RESERVE


@pytest.mark.parametrize("fractions", [None, (RESERVE, RESERVE)], ids=["envelope", "reserve"])
@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_brakeable_states_stop_within_the_spec_limits(name, fractions, request):
    """From every state the predicate accepts, the discrete 1 kHz brake reaches rest without
    touching a spec position, velocity (FR3 curve), acceleration or jerk limit — for the
    stopping envelope and for the fallback's envelope at RESERVE of the limits."""
    robot = request.getfixturevalue(name)
    extra = {} if fractions is None else {"envelope_deceleration_fraction": fractions[0],
                                          "envelope_jerk_fraction": fractions[1]}
    b = JointMotionBounds(robot, home_configuration(robot), **extra)
    lim, dt = robot.joint_limits, 1e-3
    A, J = b.envelope_deceleration, b.envelope_jerk
    rng = np.random.default_rng(1)
    tested = 0
    for _ in range(400):
        p = b.position_max - rng.uniform(0.0, 1.5, 7)
        v = rng.uniform(-1.0, 1.0, 7) * b.velocity_cap
        a = rng.uniform(-1.0, 1.0, 7) * A
        ok = brakeable_upper(p, v, a, A, J, b.upper_side)
        if not ok.any():
            continue
        tested += ok.sum()
        for _ in range(3000):
            j = brake_jerk(v, a, A, J, dt)
            a = a + j * dt
            v = v + a * dt
            p = p + v * dt
            _, upper = robot.velocity_bounds(p)
            broken = (p >= lim.position_max) | (v >= upper) | (np.abs(a) >= lim.acceleration_max) | (np.abs(j) >= lim.jerk_max)
            assert not np.any(broken & ok)
            if np.all(np.abs(v[ok]) < 1e-9) and np.all(np.abs(a[ok]) < 1e-6):
                break
        assert np.all(np.abs(v[ok]) < 1e-9), "the brake did not reach rest"
    assert tested > 500


def test_predicate_rejects_states_that_cannot_stop(fr3):
    b = JointMotionBounds(fr3, home_configuration(fr3))
    A, J = b.envelope_deceleration, b.envelope_jerk
    P = b.position_max
    # full speed 1 cm before the limit: no brake stops in time
    assert not brakeable_upper(P - 0.01, 0.9 * b.velocity_cap, 0.0 * A, A, J, b.upper_side).any()
    # at rest well inside: trivially brakeable
    assert brakeable_upper(P - 0.3, 0.0 * A, 0.0 * A, A, J, b.upper_side).all()
    # FR3 joints 5 and 7: the spec curve allows 5.26 rad/s 0.93 rad from the limit, the brake needs more
    p = P - 0.95
    v = np.minimum(fr3.velocity_bounds(p, safe=True)[1], b.velocity_cap) * 0.999
    ok = brakeable_upper(p, v, 0.0 * A, A, J, b.upper_side)
    assert not ok[4] and not ok[6]


def test_predicate_is_monotone_in_the_command(fr3):
    """The envelope search relies on: raising Δ never makes the upper side easier."""
    b = JointMotionBounds(fr3, home_configuration(fr3))
    rng = np.random.default_rng(2)
    dt = 1e-3
    for _ in range(300):
        s = JointState(b.position_max - rng.uniform(0, 0.8, 7), rng.uniform(0, 1, 7) * b.velocity_cap,
                       rng.uniform(-1, 1, 7) * b.envelope_deceleration)
        deltas = np.linspace(-1, 1, 41)[:, None] * b.jerk * dt**3
        nxt = [s.advanced(d, dt) for d in deltas]
        ok = np.array([brakeable_upper(n.q, n.v, n.a, b.envelope_deceleration, b.envelope_jerk, b.upper_side) for n in nxt])
        # once False, stays False as Δ grows
        assert np.all(np.diff(ok.astype(int), axis=0) <= 0)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_compiled_velocity_bounds_equal_the_robot_formula(name, request):
    robot = request.getfixturevalue(name)
    b = JointMotionBounds(robot, home_configuration(robot))
    rng = np.random.default_rng(3)
    for _ in range(500):
        q = rng.uniform(robot.joint_limits.position_min - 0.1, robot.joint_limits.position_max + 0.1)
        lo, hi = b.velocity_bounds(q)
        ref_lo, ref_hi = robot.velocity_bounds(q, safe=True)
        assert np.allclose(lo, np.maximum(ref_lo, -b.velocity_cap), atol=1e-12)
        assert np.allclose(hi, np.minimum(ref_hi, b.velocity_cap), atol=1e-12)


def test_box_next_state_is_brakeable_and_inside_every_interval(fr3):
    b = JointMotionBounds(fr3, home_configuration(fr3))
    rng = np.random.default_rng(4)
    dt = 1e-3
    lim = fr3.safe_joint_limits
    for _ in range(500):
        s = JointState(rng.uniform(lim.position_min + 0.02, lim.position_max - 0.02), rng.uniform(-0.3, 0.3, 7),
                       rng.uniform(-2, 2, 7))
        if not b.brakeable(s).all():
            continue
        lower, upper, _, consistent = b.box(s)
        assert consistent and np.all(lower <= upper)
        for delta in (lower, upper, 0.5 * (lower + upper)):
            n = s.advanced(delta, dt)
            assert b.brakeable(n).all()
            assert np.all(np.abs(delta) <= b.jerk * dt**3 * (1 + 1e-12))
            assert np.all(np.abs(n.a) <= b.acceleration * (1 + 1e-12))
