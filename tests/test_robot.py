"""The Robot against independent references: example-robot-data's Panda URDF (FK, Jacobian,
inverse dynamics), the spec's q_elbow_flip, and the spec's velocity-bound formulas written out
here straight from the spec text."""

from __future__ import annotations

import casadi
import numpy as np
import pinocchio as pin
import pytest

from qpik.robot import Robot

RNG_SEED = 20261214


def random_configurations(robot: Robot, n: int, rng: np.random.Generator) -> np.ndarray:
    jl = robot.joint_limits
    return rng.uniform(jl.position_min, jl.position_max, size=(n, 7))


class UrdfPanda:
    """Pinocchio model read directly from panda.urdf (7 arm joints; fingers locked)."""

    def __init__(self, path):
        full = pin.buildModelFromUrdf(str(path))
        keep = {f"panda_joint{i}" for i in range(1, 8)}
        lock = [j for j in range(1, full.njoints) if full.names[j] not in keep]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.data = self.model.createData()
        self.flange = self.model.getFrameId("panda_link8")
        self.model.gravity = pin.Motion.Zero()

    def fk(self, q):
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.flange].homogeneous.copy()

    def rnea(self, q, dq, ddq):
        return pin.rnea(self.model, self.data, q, dq, ddq).copy()


@pytest.fixture(scope="module")
def urdf_panda(panda_urdf):
    return UrdfPanda(panda_urdf)


def test_urdf_model_has_the_seven_arm_joints(urdf_panda):
    assert urdf_panda.model.nq == 7
    assert [urdf_panda.model.names[j] for j in range(1, 8)] == [f"panda_joint{i}" for i in range(1, 8)]


@pytest.mark.parametrize("name", ["panda", "fr3"])
def test_fk_from_dh_equals_the_panda_urdf(name, urdf_panda):
    """The FR3 shares the Panda's kinematic chain (the spec's DH table), so both must match."""
    robot = Robot.load(name)
    rng = np.random.default_rng(RNG_SEED)
    worst_p = worst_r = 0.0
    for q in random_configurations(robot, 1000, rng):
        T_dh, T_urdf = robot.fk(q), urdf_panda.fk(q)
        worst_p = max(worst_p, float(np.max(np.abs(T_dh[:3, 3] - T_urdf[:3, 3]))))
        worst_r = max(worst_r, float(np.max(np.abs(T_dh[:3, :3] - T_urdf[:3, :3]))))
    assert worst_p < 1e-9 and worst_r < 1e-9, (worst_p, worst_r)


def test_robot_loaded_from_urdf_gives_the_same_fk(panda, panda_urdf):
    from_urdf = Robot.load("panda", urdf=panda_urdf)
    rng = np.random.default_rng(RNG_SEED + 1)
    for q in random_configurations(panda, 200, rng):
        np.testing.assert_allclose(from_urdf.fk(q), panda.fk(q), atol=1e-9)


def test_fk_differs_when_it_should(panda, urdf_panda):
    """Guard against a comparison that cannot fail: a 1 mrad joint offset is visible."""
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.5, 0.4])
    dq = np.zeros(7)
    dq[3] = 1e-3
    assert np.max(np.abs(panda.fk(q + dq)[:3, 3] - urdf_panda.fk(q)[:3, 3])) > 1e-4


@pytest.mark.parametrize("name,tool", [("fr3", "flange"), ("fr3", "hand"), ("panda", "flange")])
def test_jacobian_matches_finite_differences_of_fk(name, tool):
    """J[:3] = ∂p/∂q and J[3:] = ∂ω/∂q with ω from R(q+h e_i) R(q)ᵀ ≈ I + [ω h]× (central differences)."""
    robot = Robot.load(name, tool=tool)
    rng = np.random.default_rng(RNG_SEED + 2)
    h = 1e-6
    for q in random_configurations(robot, 20, rng):
        J = robot.jacobian(q)
        T = robot.fk(q)
        fd = np.empty((6, 7))
        for i in range(7):
            e = np.zeros(7)
            e[i] = h
            Tp, Tm = robot.fk(q + e), robot.fk(q - e)
            fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            S = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T  # = [ω_i]×
            fd[3:, i] = [S[2, 1], S[0, 2], S[1, 0]]
        np.testing.assert_allclose(J, fd, atol=1e-7)


def test_inverse_dynamics_equals_pinocchio_on_the_urdf(urdf_panda):
    """τ_jd = M ddq + C dq (gravity excluded) of the DH model with the config's inertials equals
    RNEA on the URDF itself. panda.urdf carries the Franka Hand (fingers at 0), so the reference
    is the robot loaded with tool="hand"."""
    panda = Robot.load("panda", tool="hand")
    rng = np.random.default_rng(RNG_SEED + 3)
    jl = panda.joint_limits
    worst = 0.0
    for q in random_configurations(panda, 200, rng):
        dq = rng.uniform(-jl.velocity_max, jl.velocity_max)
        ddq = rng.uniform(-jl.acceleration_max, jl.acceleration_max)
        tau, ref = panda.inverse_dynamics(q, dq, ddq), urdf_panda.rnea(q, dq, ddq)
        assert np.max(np.abs(ref)) > 0.1  # a non-trivial torque
        worst = max(worst, float(np.max(np.abs(tau - ref))))
    assert worst < 1e-6, worst
    # guard: the comparison sees a missing payload (the flange-only model differs)
    bare = Robot.load("panda")
    q, dq, ddq = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.5, 0.4]), np.ones(7), np.ones(7)
    assert np.max(np.abs(bare.inverse_dynamics(q, dq, ddq) - urdf_panda.rnea(q, dq, ddq))) > 0.05


def test_inverse_dynamics_excludes_gravity(fr3):
    q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    np.testing.assert_allclose(fr3.inverse_dynamics(q, np.zeros(7), np.zeros(7)), 0.0, atol=1e-12)
    assert np.max(np.abs(fr3.kinematics.gravity(q))) > 1.0


# ---------------------------------------------------------------------- elbow flip
SPEC_Q_ELBOW_FLIP = -0.467002423653011  # both robots' sections of the spec


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_elbow_flip_from_dh_matches_the_spec(name):
    robot = Robot.load(name)
    assert abs(robot.dh.elbow_flip - SPEC_Q_ELBOW_FLIP) < 1e-12
    assert abs(robot.q_elbow_flip - SPEC_Q_ELBOW_FLIP) < 1e-12


def test_elbow_flip_is_the_stretched_arm(fr3):
    """At q4 = q_elbow_flip the wrist centre is farthest from the shoulder (q4 stationary point)."""
    def reach(q4):
        q = np.array([0.0, 0.0, 0.0, q4, 0.0, 0.0, 0.0])
        return np.linalg.norm(fr3.kinematics.fk(q, "link5")[:3, 3] - fr3.kinematics.fk(q, "link2")[:3, 3])
    f = fr3.q_elbow_flip
    assert reach(f) > reach(f - 1e-3) and reach(f) > reach(f + 1e-3)


# ---------------------------------------------------------------------- velocity bounds
def spec_fr3_upper(q):
    """Maximum velocities, copied from the spec's "Important" section."""
    q1, q2, q3, q4, q5, q6, q7 = q
    s, mn, mx = np.sqrt, min, max
    return np.array([
        mn(2.62, mx(0, -0.30 + s(mx(0, 12.0 * (2.75010 - q1))))),
        mn(2.62, mx(0, -0.20 + s(mx(0, 5.17 * (1.79180 - q2))))),
        mn(2.62, mx(0, -0.20 + s(mx(0, 7.00 * (2.90650 - q3))))),
        mn(2.62, mx(0, -0.30 + s(mx(0, 8.00 * (-0.1458 - q4))))),
        mn(5.26, mx(0, -0.35 + s(mx(0, 34.0 * (2.81010 - q5))))),
        mn(4.18, mx(0, -0.35 + s(mx(0, 11.0 * (4.52050 - q6))))),
        mn(5.26, mx(0, -0.35 + s(mx(0, 34.0 * (3.01960 - q7))))),
    ])


def spec_fr3_lower(q):
    """Minimum velocities, copied from the spec's "Important" section."""
    q1, q2, q3, q4, q5, q6, q7 = q
    s, mn, mx = np.sqrt, min, max
    return np.array([
        mx(-2.62, mn(0, 0.30 - s(mx(0, 12.0 * (2.750100 + q1))))),
        mx(-2.62, mn(0, 0.20 - s(mx(0, 5.17 * (1.791800 + q2))))),
        mx(-2.62, mn(0, 0.20 - s(mx(0, 7.00 * (2.906500 + q3))))),
        mx(-2.62, mn(0, 0.30 - s(mx(0, 8.00 * (3.048100 + q4))))),
        mx(-5.26, mn(0, 0.35 - s(mx(0, 34.0 * (2.810100 + q5))))),
        mx(-4.18, mn(0, 0.35 - s(mx(0, 11.0 * (-0.54092 + q6))))),
        mx(-5.26, mn(0, 0.35 - s(mx(0, 34.0 * (3.019600 + q7))))),
    ])


def fr3_sample_points(fr3, rng) -> np.ndarray:
    """Random q inside and slightly beyond the limits, plus the exact points where each bound
    clamps to 0 (sqrt argument = offset²/gain) and to the cap, with neighbours on both sides."""
    jl = fr3.joint_limits
    pad = 0.05
    pts = list(rng.uniform(jl.position_min - pad, jl.position_max + pad, size=(300, 7)))
    vb = fr3.velocity_model
    for eps in (-1e-6, 0.0, 1e-6):
        zero_up = vb.upper_reference - vb.offset**2 / vb.gain + eps
        zero_lo = vb.lower_reference + vb.offset**2 / vb.gain + eps
        cap_up = vb.upper_reference - (vb.cap + vb.offset) ** 2 / vb.gain + eps
        cap_lo = vb.lower_reference + (vb.cap + vb.offset) ** 2 / vb.gain + eps
        pts += [zero_up, zero_lo, cap_up, cap_lo, vb.upper_reference + eps, vb.lower_reference + eps]
    return np.array(pts)


def test_fr3_velocity_bounds_match_the_spec_formulas(fr3):
    rng = np.random.default_rng(RNG_SEED + 4)
    pts = fr3_sample_points(fr3, rng)
    lower, upper = fr3.velocity_bounds(pts)  # vectorised (N, 7)
    ref_up = np.array([spec_fr3_upper(q) for q in pts])
    ref_lo = np.array([spec_fr3_lower(q) for q in pts])
    np.testing.assert_allclose(upper, ref_up, atol=1e-12, rtol=0)
    np.testing.assert_allclose(lower, ref_lo, atol=1e-12, rtol=0)
    # the sample really covers the clamps: zeros, caps and the sloped part on every joint
    for bound, cap in ((upper, fr3.velocity_model.cap), (-lower, fr3.velocity_model.cap)):
        assert np.all(np.any(bound == 0, axis=0))
        assert np.all(np.any(bound == cap, axis=0))
        assert np.all(np.any((bound > 0) & (bound < cap), axis=0))
    # one configuration at a time (shape (7,)) gives the same numbers
    for q in pts[:20]:
        lo, up = fr3.velocity_bounds(q)
        np.testing.assert_allclose(up, spec_fr3_upper(q), atol=1e-12)
        np.testing.assert_allclose(lo, spec_fr3_lower(q), atol=1e-12)


def test_fr3_velocity_bounds_in_casadi(fr3):
    x = casadi.SX.sym("q", 7)
    lower, upper = fr3.velocity_bounds(x)
    f = casadi.Function("bounds", [x], [lower, upper])
    rng = np.random.default_rng(RNG_SEED + 5)
    for q in fr3_sample_points(fr3, rng)[::3]:
        lo, up = (np.array(v).ravel() for v in f(q))
        np.testing.assert_allclose(up, spec_fr3_upper(q), atol=1e-12)
        np.testing.assert_allclose(lo, spec_fr3_lower(q), atol=1e-12)


def test_fr3_casadi_velocity_bounds_have_finite_derivatives_beyond_the_range(fr3):
    """The optimiser's Jacobian of the bounds is finite everywhere — also past the formula's
    reference points, where √ of a clamped argument had an infinite slope (0·∞ = NaN: CasADi's
    "NaN detected for output jac_g_x" from an initial guess that overshot joint 2's range) —
    and the values still equal the spec's formulas there."""
    x = casadi.SX.sym("q", 7)
    for safe in (False, True):
        lower, upper = fr3.velocity_bounds(x, safe=safe)
        f = casadi.Function("bounds", [x], [lower, upper, casadi.jacobian(casadi.vertcat(lower, upper), x)])
        vm = fr3.velocity_model
        for q in (vm.lower_reference - 0.05, vm.upper_reference + 0.05, vm.lower_reference, vm.upper_reference):
            lo, up, jac = (np.array(v) for v in f(q))
            assert np.all(np.isfinite(jac)), (safe, q)
            if not safe:
                np.testing.assert_allclose(up.ravel(), spec_fr3_upper(q), atol=1e-9)
                np.testing.assert_allclose(lo.ravel(), spec_fr3_lower(q), atol=1e-9)


def test_safe_velocity_bounds_are_inside_the_spec(fr3):
    rng = np.random.default_rng(RNG_SEED + 6)
    pts = fr3_sample_points(fr3, rng)
    lo, up = fr3.velocity_bounds(pts)
    slo, sup = fr3.velocity_bounds(pts, safe=True)
    assert np.all(sup <= up) and np.all(slo >= lo) and np.all(sup >= 0) and np.all(slo <= 0)
    assert np.all(up - sup <= fr3.joint_limits.velocity_max - fr3.safe_joint_limits.velocity_max + 1e-12)


def test_panda_velocity_bounds_are_constant(panda):
    rng = np.random.default_rng(RNG_SEED + 7)
    pts = random_configurations(panda, 50, rng)
    spec_cap = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])  # Panda joint table
    lo, up = panda.velocity_bounds(pts)
    np.testing.assert_array_equal(up, np.broadcast_to(spec_cap, pts.shape))
    np.testing.assert_array_equal(lo, -np.broadcast_to(spec_cap, pts.shape))
    x = casadi.SX.sym("q", 7)
    f = casadi.Function("bounds", [x], list(panda.velocity_bounds(x)))
    lo1, up1 = (np.array(v).ravel() for v in f(pts[0]))
    np.testing.assert_array_equal(up1, spec_cap)
    np.testing.assert_array_equal(lo1, -spec_cap)


@pytest.mark.parametrize("edit, message", [
    (("velocity_max     = [ 2.62,", "velocity_max     = [ -2.62,"), "joint_limits.velocity_max must be > 0; joint\\(s\\) \\[1\\]"),
    (("relative = ", "relative = 1.5 #"), "margins.relative must be < 1"),
    (("absolute = ", "absolute = -0.1 #"), "margins.absolute must be a finite number ≥ 0"),
    (("relative = ", "relative = 0.9 #"), None),  # loads: every safe limit still > 0
    (("absolute = ", "absolute = 5.0 #"), "safe joint limits .*velocity_max must be > 0"),
])
def test_a_config_with_limits_no_controller_can_keep_is_refused(tmp_path, edit, message):
    """Negative or zero limits, margins outside 0 ≤ relative < 1, and margins that leave no safe
    limit were loaded as they were (a negative velocity limit, a relative margin of 1.5)."""
    from qpik.errors import ConfigError
    from qpik.robot import CONFIG_DIR

    text = (CONFIG_DIR / "fr3.toml").read_text()
    assert edit[0] in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    if message is None:
        assert Robot.load(path).margins.relative == 0.9
        return
    with pytest.raises(ConfigError, match=message):
        Robot.load(path)
    reversed_range = text.replace("position_min", "position_tmp", 1).replace("position_max", "position_min", 1)
    path.write_text(reversed_range.replace("position_tmp", "position_max", 1))
    with pytest.raises(ConfigError, match="position_min must be below position_max"):
        Robot.load(path)
