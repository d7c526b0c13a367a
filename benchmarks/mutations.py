"""Planted faults in the validator and the streaming controller: does the test suite notice?

Each mutant is a textual patch (search string → replacement, which must match exactly once)
applied to a fresh copy of the repository's tracked files; the tests relevant to it run in
that copy with its own numba cache (NUMBA_CACHE_DIR, seeded from an unmutated baseline run
so only the patched modules recompile — :mod:`qpik.kernel_cache` flushes the kernels that
call them) and its own ``__pycache__`` (PYTHONPYCACHEPREFIX). Outcomes:

* ``caught``: some test failed (pytest exit status 1);
* ``SURVIVED``: every test passed with the fault in place;
* ``patch did not apply``: the search string is not in the file exactly once (the code
  changed: update the mutant);
* ``error (rc N)``: pytest could not run (collection error, usage error...).

The fresh hostile streams run with a fixed seed (``--seed``) so that a rerun gives the same
verdicts. Not part of CI (minutes per mutant); run with ``make mutate`` or
``python benchmarks/mutations.py [--only NAME ...] [--list] [--keep]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

VALIDATOR_TESTS = ("tests/test_check.py",)
STREAM_TESTS = ("tests/test_stream.py", "tests/test_stream_hostile.py", "tests/test_recorded_cases.py",
                "tests/test_franka.py::test_bridge_with_lost_packets_is_accepted_and_finishes_at_rest")
JOINT_TESTS = STREAM_TESTS + ("tests/test_braking.py",)


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str  # file in the repository
    search: str  # must occur exactly once
    replace: str
    tests: tuple[str, ...]
    what: str


MUTANTS = [
    # ------------------------------------------------------------------ the validator (qpik/check.py)
    Mutant("check: position range 1 % wider", "qpik/check.py",
           '_result("joint_position", position_ratio, position_violated | (position_ratio >= 1.0))',
           '_result("joint_position", position_ratio, position_ratio >= 1.01)', VALIDATOR_TESTS,
           "joint position limit widened by 1 % of the half range"),
    Mutant("check: velocity bound 1 % wider", "qpik/check.py",
           "bound = np.where(dq > 0, upper, lower)", "bound = np.where(dq > 0, upper, lower) * 1.01",
           VALIDATOR_TESTS, "joint velocity bounds ×1.01"),
    Mutant("check: FR3 bound only at the previous command", "qpik/check.py",
           "velocity_ratio = np.maximum(_velocity_ratio(dq, lo_prev, up_prev), _velocity_ratio(dq, lo_new, up_new))",
           "velocity_ratio = _velocity_ratio(dq, lo_prev, up_prev)", VALIDATOR_TESTS,
           "the velocity bound at the new command dropped"),
    Mutant("check: acceleration 1 % wider", "qpik/check.py",
           '_result("joint_acceleration", np.abs(ddq) / jl.acceleration_max)',
           '_result("joint_acceleration", np.abs(ddq) / (1.01 * jl.acceleration_max))', VALIDATOR_TESTS,
           "joint acceleration limit ×1.01"),
    Mutant("check: jerk 1 % wider", "qpik/check.py",
           '_result("joint_jerk", np.abs(dddq) / jl.jerk_max)',
           '_result("joint_jerk", np.abs(dddq) / (1.01 * jl.jerk_max))', VALIDATOR_TESTS, "joint jerk limit ×1.01"),
    Mutant("check: translation velocity 1 % wider", "qpik/check.py",
           "v_n / cl.translation_velocity_max", "v_n / (1.01 * cl.translation_velocity_max)", VALIDATOR_TESTS,
           "Cartesian translation velocity limit ×1.01"),
    Mutant("check: rotation jerk 1 % wider", "qpik/check.py",
           "wj_n / cl.rotation_jerk_max", "wj_n / (1.01 * cl.rotation_jerk_max)", VALIDATOR_TESTS,
           "Cartesian rotation jerk limit ×1.01"),
    Mutant("check: elbow flip on q_elbow_flip allowed", "qpik/check.py",
           "flip_violated = distance <= 0", "flip_violated = distance < 0", VALIDATOR_TESTS,
           "joint 4 exactly on q_elbow_flip accepted"),
    Mutant("check: start step x2", "qpik/check.py",
           "start_step = np.abs(q[0] - q_start) / (jl.jerk_max * dt**3)",
           "start_step = np.abs(q[0] - q_start) / (2 * jl.jerk_max * dt**3)", VALIDATOR_TESTS,
           "first command allowed two jerk-limited steps from q_start"),
    Mutant("check: rest velocity tolerance x10", "qpik/check.py",
           "np.abs(dq[-1]) / rest.velocity", "np.abs(dq[-1]) / (10 * rest.velocity)", VALIDATOR_TESTS,
           "end: rest velocity tolerance ×10"),
    Mutant("check: rest acceleration tolerance x10", "qpik/check.py",
           "np.abs(ddq[-1]) / rest.acceleration", "np.abs(ddq[-1]) / (10 * rest.acceleration)", VALIDATOR_TESTS,
           "end: rest acceleration tolerance ×10"),
    Mutant("check: torque rate 1 % wider", "qpik/check.py",
           "np.abs(tau_rate) / jl.torque_rate_max", "np.abs(tau_rate) / (1.01 * jl.torque_rate_max)",
           VALIDATOR_TESTS, "recommended torque-rate limit ×1.01"),
    # ------------------------------------------------------------------ the controller's joint intervals
    Mutant("stream: jerk interval 1 % wider", "qpik/limits/kernels.py",
           "lower, upper = -reach[i], reach[i]", "lower, upper = -1.01 * reach[i], 1.01 * reach[i]", JOINT_TESTS,
           "the jerk interval on Δ ×1.01"),
    Mutant("stream: acceleration interval 1 % wider", "qpik/limits/kernels.py",
           "hi_c = ((acceleration[i] - a[i]) * dt * dt,", "hi_c = ((1.01 * acceleration[i] - a[i]) * dt * dt,",
           JOINT_TESTS, "upper end of the acceleration interval ×1.01"),
    Mutant("stream: velocity interval 1 % wider", "qpik/limits/kernels.py",
           "(vel_hi - free) * dt, position_max[i] - q0)", "(1.01 * vel_hi - free) * dt, position_max[i] - q0)",
           JOINT_TESTS, "upper end of the velocity interval ×1.01"),
    Mutant("stream: position interval 5 mrad wider", "qpik/limits/kernels.py",
           "position_max[i] - q0)", "position_max[i] + 0.005 - q0)", JOINT_TESTS,
           "upper position limit 5 mrad further out (half the margin)"),
    Mutant("stream: FR3 bound not at the reachable position", "qpik/limits/kernels.py",
           "velocity_bound(0, i, q0 + reach[i],", "velocity_bound(0, i, q[i],", JOINT_TESTS,
           "the upper velocity bound only at the previous position"),
    Mutant("stream: velocity-overshoot cut removed", "qpik/limits/kernels.py",
           "lower, upper = max(lower, min(lo_cut, upper)), min(upper, max(hi_cut, lower))", "pass",
           JOINT_TESTS, "v' + a'²/(2J) ≤ cap no longer enforced"),
    Mutant("stream: envelope never cuts", "qpik/limits/kernels.py",
           "if _side_ok(sign, q[i], v[i], a[i], end, *args):", "if True:", JOINT_TESTS,
           "the stopping envelope accepts every interval end"),
    Mutant("stream: envelope assumes the full limits", "qpik/limits/joint.py",
           "envelope_deceleration_fraction: float = 0.5, envelope_jerk_fraction: float = 0.2",
           "envelope_deceleration_fraction: float = 1.0, envelope_jerk_fraction: float = 1.0", JOINT_TESTS,
           "no reserve between the envelope's brake and the limits"),
    Mutant("stream: elbow flip margin 0.01 rad", "qpik/stream.py",
           "elbow_flip_margin: float = 0.05, weights", "elbow_flip_margin: float = 0.01, weights", STREAM_TESTS,
           "joint 4 allowed to 0.01 rad of q_elbow_flip (README: 0.05)"),
    Mutant("stream: no clip after the QP", "qpik/tick_kernel.py",
           "delta = min(max(delta, lower[i]), upper[i])", "delta = delta", JOINT_TESTS,
           "the solution is not clipped into the exact joint intervals"),
    # ------------------------------------------------------------------ Cartesian rows and the fallback
    Mutant("stream: Cartesian rows on the norm, not the cube", "qpik/limits/cartesian.py",
           "self.acceleration = np.repeat([c.translation_acceleration_max, c.rotation_acceleration_max], 3) / SQRT3 * CUBE_SHARE",
           "self.acceleration = np.repeat([c.translation_acceleration_max, c.rotation_acceleration_max], 3)",
           STREAM_TESTS, "per-axis acceleration bound = norm limit (not /√3)"),
    Mutant("stream: Cartesian jerk row dropped", "qpik/limits/cartesian.py",
           "upper[6 + i] = min(a_max[i] * dt * dt + base_a, j_max[i] * dt**3 + base_j) - base_free[i]",
           "upper[6 + i] = a_max[i] * dt * dt + base_a - base_free[i]", STREAM_TESTS,
           "upper Cartesian jerk bound not in the rows"),
    Mutant("stream: Cartesian velocity overshoot cut removed", "qpik/limits/cartesian.py",
           "upper[i] = min(v_max[i] * dt, a_up * dt * dt + velocity * dt) - free",
           "upper[i] = v_max[i] * dt - free", STREAM_TESTS,
           "an axis may accelerate into its velocity bound faster than the jerk can stop it"),
    Mutant("stream: no reserve-envelope tier", "qpik/stream.py",
           "            sol = self._reserve_solver.solve(self._problem)\n",
           "            sol = self._reserve_solver.solve(self._problem) if False else sol\n", STREAM_TESTS,
           "where the envelope and the Cartesian rows contradict, straight to the soft rows"),
    Mutant("stream: certified stop disabled", "qpik/stream.py",
           "            code, tick = stop.check(s.q, s.v, s.a, q_prev, a_prev, self.history)\n",
           "            code, tick = 0, 0\n", STREAM_TESTS,
           "every QP command is emitted unverified (the fallback still follows the last plan)"),
    Mutant("stream: certified stop follows full-limit caps", "qpik/limits/certified_stop.py",
           "        brake_step(q, v, a, self.caps[0], self.caps[1], self.dt)",
           "        brake_step(q, v, a, self.caps[0] * 0 + 1e3, self.caps[1] * 0 + 1e6, self.dt)", STREAM_TESTS,
           "the fallback brakes with other caps than the ones it verified"),
    Mutant("certified stop: no Cartesian check", "qpik/limits/certified_stop.py",
           "        code = _cartesian_failure(pose, P, R, V, Acc, dt, cartesian, tmp)\n",
           "        code = 0 * _cartesian_failure(pose, P, R, V, Acc, dt, cartesian, tmp)\n", STREAM_TESTS,
           "the stop and the command are checked on the joints only"),
    Mutant("certified stop: nothing tried counts as verified", "qpik/limits/certified_stop.py",
           "    code, tick, pair = BUDGET, 0, -1",
           "    code, tick, pair = 0, 0, -1", ("tests/test_certified_stop.py",),
           "a ladder whose every entry is too long for the work budget would pass unverified"),
    Mutant("certified stop: a blend emitted unverified", "qpik/limits/certified_stop.py",
           "            if code == 0:\n                q[:], v[:], a[:] = c[0], c[1], c[2]\n",
           "            if True:\n                q[:], v[:], a[:] = c[0], c[1], c[2]\n",
           ("tests/test_certified_stop.py",) + STREAM_TESTS,
           "a refused command's largest blend with the plan is emitted whether its stop verifies or not"),
    Mutant("null space: the full posture pull while the flange moves", "qpik/tick_kernel.py",
           "            pull = 1.0 - moving * (1.0 - joint[J_POSTURE_RETURN, i])\n",
           "            pull = 1.0\n", ("tests/test_stream.py",),
           "the null space is sprung back to the posture on a fast path and swings (the 1.2 s circle lags)"),
    # ------------------------------------------------------------------ the preview (qpik/preview.py)
    Mutant("preview: aim at the exact target", "qpik/preview.py",
           "        aim[:3, 3] += share * deviation[i, :3, 3]\n"
           "        aim[:3, :3] = so3_exp_kernel(share * deviation_log[i]) @ np.ascontiguousarray(target[:3, :3])\n",
           "        pass\n", ("tests/test_preview.py",),
           "the previewed posture with the caller's exact target: the optimum's own 0.1 mm tube is lost and the null space drifts"),
    Mutant("preview: never faded", "qpik/preview.py",
           "    out[P_SHARE] = share\n", "    out[P_SHARE] = 1.0\n", ("tests/test_preview.py",),
           "the previewed posture pulls even when the target left the path"),
    Mutant("preview: one tick late", "qpik/preview.py",
           "    before = min(max(k - 1, 0), last)\n", "    before = min(max(k - 2, 0), last)\n",
           ("tests/test_preview.py",), "the posture law tracks the trajectory's state of a tick earlier"),
    Mutant("preview: the envelope never admits it", "qpik/stream.py",
           "            self._admit_previewed(guide, k)\n", "            pass\n", ("tests/test_preview.py",),
           "the stopping envelope cuts a previewed command the optimum needs (FR3 random curve 4011 leaves the trajectory)"),
    Mutant("preview: the widening capped at the reserve envelope", "qpik/stream.py",
           "            lower[i] = min(lower[i], wanted)\n            upper[i] = max(upper[i], wanted)\n",
           "            lo_r, hi_r, _, _ = self.reserve_bounds.box(self.state)\n"
           "            lower[i] = min(lower[i], max(wanted, lo_r[i]))\n"
           "            upper[i] = max(upper[i], min(wanted, hi_r[i]))\n", ("tests/test_preview.py",),
           "the widening stops at an envelope braking at 90 % of the limits (before the twelfth session: FR3 random "
           "curve 3002 leaves the optimum by 0.45 rad)"),
    # ------------------------------------------------------------------ jumped targets (qpik/joint_move.py)
    Mutant("jump: the move kept when the target leaves it", "qpik/stream.py",
           "                    self._drop_jump()  # the target left the jumped-to pose: the reference takes over\n",
           "                    pass\n", ("tests/test_joint_move.py",),
           "a target that moves on after a jump is ignored until the move ends (the arm keeps aiming at the old goal)"),
    Mutant("jump: no torque-rate bound on the move's jerk", "qpik/joint_move.py",
           "    jerk = min(SHARE * np.min(b.jerk / span),\n"
           "               TORQUE_RATE_SHARE * np.min(ik.robot.safe_joint_limits.torque_rate_max / np.maximum(mass, 1e-12)))\n",
           "    jerk = SHARE * np.min(b.jerk / span)\n", ("tests/test_joint_move.py",),
           "the move's jerk at the joint jerk limits breaks the recommended torque rate (M_ii × jerk ≫ 1000 Nm/s)"),
    Mutant("jump: the reference keeps its norm bounds during a move", "qpik/stream.py",
           "                self._widen_reference(True)\n", "                pass\n", ("tests/test_joint_move.py",),
           "the move is checked per axis against the rows' cube, but the reference's L/√3 norm bound refuses to lock "
           "onto it (FR3 +y): the arm falls behind its plan"),
    Mutant("jump: the move's timing not verified", "qpik/joint_move.py",
           "    return max(ratio[0], math.sqrt(ratio[1]), ratio[2] ** (1.0 / 3.0))\n", "    return 1.0\n",
           ("tests/test_joint_move.py",),
           "the phase-plane timing alone: its Cartesian velocity, acceleration and jerk are not checked"),
    # ------------------------------------------------------------------ jumps while the arm moves (fifteenth session)
    Mutant("moving jump: the QP runs while the move is planned", "qpik/stream.py",
           "        if self._planning is not None and self._planning_moving:\n            return self._brake_for_plan()\n",
           "", ("tests/test_joint_move.py",),
           "the planning ticks are not the certified stop's brake: the plan's first commands are not what was emitted"),
    Mutant("moving jump: the reference not held on the plan", "qpik/stream.py",
           "                guide.hold_reference(k, ref)\n", "                pass\n", ("tests/test_joint_move.py",),
           "an arm a little off a moving plan (its brake meets the recommended torque rate) unlocks the reference, "
           "which then approaches the plan's poses at its gentle bounds: off the plan by up to 0.07 rad"),
    Mutant("moving jump: a target the arm lags taken for a jump", "qpik/stream.py",
           "        if not resting and not _far(self._target, self._previous_target):\n", "        if False:\n",
           ("tests/test_joint_move.py",),
           "a fast target the arm falls 10 mm behind is planned for on every new target tick"),
    Mutant("moving jump: the brake's own share not exempt", "qpik/joint_move.py",
           "    return np.maximum(SHARE, brake)\n", "    return np.full(brake.shape, SHARE)\n",
           ("tests/test_joint_move.py",),
           "the brake under the move may use the full bounds the certified stop verified: counted against 0.9 of "
           "them, the move is slowed or not planned"),
    # ------------------------------------------------------------------ the moving plan's brake (sixteenth session)
    Mutant("moving jump: the eased caps taken in one tick", "qpik/joint_move.py",
           "                caps[i] = max(eased[i], min(A[i], abs(a[i]) - eased_jerk[i] * dt))\n",
           "                caps[i] = eased[i]\n", ("tests/test_joint_move.py",),
           "the brake clips its acceleration to the lower cap at once: a joint jerk beyond the safe bound in the "
           "plan (masked by the brake's own share), which the QP refuses, and the arm leaves the plan"),
    Mutant("moving jump: no brake balancing", "qpik/joint_move.py",
           "    balanced = not start.moving\n", "    balanced = True\n", ("tests/test_joint_move.py",),
           "the brake under the move keeps 0.2 of the acceleration limits however fast a joint is: the plan ends "
           "with the brake, well after the move"),
    # ------------------------------------------------------------------ the moving plan's timing (seventeenth session)
    Mutant("moving jump: the eased brake's jerk not scaled to the torque rate", "qpik/joint_move.py",
           "            self.eased_jerk = J * min(1.0, float(np.min(rate / np.maximum(mass, 1e-12))))\n",
           "            self.eased_jerk = J.copy()\n", ("tests/test_joint_move.py",),
           "the brake under the move eases and stops at the certified stop's jerk caps: M(q) times that jerk "
           "exceeds the recommended torque rate, the QP keeps its torque rows and the arm leaves the plan"),
    Mutant("moving jump: the move's timing blind to its brake", "qpik/joint_move.py",
           "            forward, backward = _brake_aware_acceleration(ik, s_grid, speed / slow, delta, base, start, slow)\n",
           "            forward = backward = accel / slow**2\n", ("tests/test_joint_move.py",),
           "the move is timed at SHARE of the bounds as if there were no brake: the first check fails (0.9 + 0.2 "
           "of a bound) and each slow-down costs a planning tick"),
    Mutant("moving jump: the move not delayed behind its brake's switch", "qpik/joint_move.py",
           "            s = np.concatenate([np.zeros(_switch_delay(ik, start, base, s, delta, room)), s])\n", "",
           ("tests/test_joint_move.py",),
           "the move's s̈ ramps up while the brake still comes down from the certified stop's caps: the sum "
           "exceeds 0.9 of joint 4's bound and the end effector the brake's own ratio (recorded FR3 case)"),
    Mutant("moving jump: the brake's window timed by the slow first pass only", "qpik/joint_move.py",
           "    braking |= t_fast[:-1, None] < rests[None, :]\n", "", ("tests/test_joint_move.py",),
           "a cell the move reaches before the brake rests gets the full bound (recorded Panda case: "
           "second half 1.073x over, plan lost)"),
    Mutant("moving jump: a joint moving away from its goal braked gently", "qpik/joint_move.py",
           "        if moving:\n            start.aim(goal)\n", "", ("tests/test_joint_move.py",),
           "a joint moving away from its goal brakes at 0.2: its rest is further away and the move longer"),
    Mutant("jump: the goal's iterations in one tick", "qpik/joint_move.py",
           "GOAL_CHUNK = 10  ", "GOAL_CHUNK = 30  ", ("tests/test_joint_move.py",),
           "a goal that does not converge spends its 30 iterations (~0.5 ms) in the jump's tick"),
    Mutant("moving jump: the brake's ratios of the first shift kept", "qpik/joint_move.py",
           "            if brake is None or brake_shift != start.shift:\n", "            if brake is None:\n",
           ("tests/test_joint_move.py",),
           "after a slow-down the brake's own ratios are those of the earlier shift: its switch is two ticks "
           "off, so the room is where the brake is not, and every slow-down fails at the new switch"),
    Mutant("moving jump: no rounding tolerance on the move's check", "qpik/joint_move.py",
           "        if factor <= 1.0 + RATIO_TOLERANCE:\n            if clearance and not _clear(ik, q[0:middle",
           "        if factor <= 1.0:\n            if clearance and not _clear(ik, q[0:middle", ("tests/test_joint_move.py",),
           "a move whose s̈ sits exactly on its bound fails by 1e-10 and is slowed down (a planning tick) or dropped"),
    Mutant("lost packet: no stop verified at the spec limits", "qpik/stream.py",
           "                if self.certified.rescue(self._spec_stop, s.q, s.v, s.a, before.q, before.a, history_before):\n",
           "                if False:\n", ("tests/test_stream.py",),
           "after a lost packet that leaves no stop within the safe jerk, the kept plan reverses a joint in the FR3's "
           "zero-velocity zone"),
    Mutant("lost packet: the spec-limit stop at the spec itself", "qpik/limits/joint.py",
           "SPEC_ROOM = 1.0 - 1e-6\n", "SPEC_ROOM = 1.0\n", ("tests/test_recorded_cases.py",),
           "the certified stop's check allows 1e-9 of rounding on each bound: at the spec that is a violation "
           "(fuzz seed 43040: 1 + 6.5e-12 of the joint acceleration limit)"),
    Mutant("lost packet: the controller's own extrapolated position kept", "qpik/stream.py",
           "            self.state.q[:] = q_d\n", "            pass\n", ("tests/test_stream.py",),
           "the robot's extrapolated position differs in its last digit: a stop that ends exactly at rest inside the "
           "zero-velocity zone shows a -1e-13 rad/s velocity to the robot"),
    # ------------------------------------------------------------------ jumps in files and stamped streams
    Mutant("files: no jump cut in the resampling", "qpik/paths.py",
           "    starts = [0] + [int(k) + 1 for k in jump_intervals(times, poses, jump_speed)] if jump_speed is not None else [0]\n",
           "    starts = [0]\n", ("tests/test_stream.py",),
           "a coarse file's step goes through one spline: the target rings 32 mm either side of the step"),
    Mutant("stream: no jumps in stamped streams", "qpik/target_stream.py",
           "        if len(self._stamps) > 1 and self._segment is not None and self._is_jump():\n",
           "        if False:\n", ("tests/test_stamped.py",),
           "a jump sample is interpolated with the largest slope the caps allow: the output runs past it"),
    Mutant("stream: the knots reach back across a jump", "qpik/target_stream.py",
           "            if len(knots) == KNOT_SAMPLES or self._stamps[i] < self._piece:\n",
           "            if len(knots) == KNOT_SAMPLES:\n", ("tests/test_stamped.py",),
           "the samples after a jump are fitted through the ones before it: the output runs at metres per second"),
    Mutant("reference: any nonzero difference is motion", "qpik/reference.py",
           "STILL_SPEED = (1e-6, 1e-6)\n", "STILL_SPEED = (0.0, 0.0)\n", ("tests/test_stamped.py",),
           "a held pose recomputed every tick (1e-16 apart) is caught up with the locked bounds as a moving target"),
    # ------------------------------------------------------------------ the offline IK chain (qpik/offline/seed.py)
    Mutant("offline chain: no proximal step", "qpik/offline/seed.py",
           "    w_prox = (n - 1) / (NULL_RATE * share)\n", "    w_prox = 0.0\n", ("tests/test_offline_sampling.py",),
           "each chain sample runs the null-space descent for its iteration budget whatever the step (before the twelfth "
           "session): the chain depends on its number of samples and jumps from a start in the potential's zone"),
]


def tracked_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    return [f for f in out.decode().split("\0") if f and (ROOT / f).is_file()]


def fresh_copy(source: Path, tree: Path, files: list[str]) -> None:
    """The tracked ``files`` of ``source`` copied to an empty ``tree``, mtimes kept."""
    if tree.exists():
        shutil.rmtree(tree)
    for f in files:
        target = tree / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source / f, target)


def apply(tree: Path, mutant: Mutant) -> bool:
    path = tree / mutant.path
    text = path.read_text()
    if text.count(mutant.search) != 1:
        return False
    path.write_text(text.replace(mutant.search, mutant.replace))
    return True


def run_tests(tree: Path, cache: Path, tests: tuple[str, ...], seed: int, log: Path) -> tuple[int, float]:
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache),
               PYTHONPYCACHEPREFIX=str(tree / ".pycache"), QPIK_HYPOTHESIS_SEED=str(seed))
    env.pop("PYTEST_ADDOPTS", None)
    t0 = time.perf_counter()
    with log.open("w") as out:
        rc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-p", "no:xdist",
                             "-p", "no:randomly", *tests], cwd=tree, env=env, stdout=out, stderr=subprocess.STDOUT).returncode
    return rc, time.perf_counter() - t0


def first_failure(log: Path) -> str:
    for line in log.read_text().splitlines():
        if line.startswith("FAILED ") or line.startswith("ERROR "):
            return line.split(" - ")[0][7:][:90]
    return ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", nargs="*", help="run the mutants whose name contains one of these")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--seed", type=int, default=20261215, help="QPIK_HYPOTHESIS_SEED for the fresh streams")
    parser.add_argument("--keep", action="store_true", help="keep the work directory (logs)")
    args = parser.parse_args(argv)
    mutants = [m for m in MUTANTS if not args.only or any(s in m.name for s in args.only)]
    if args.list:
        for m in mutants:
            print(f"{m.name:50s} {m.path:28s} {m.what}")
        return 0
    from common import machine_line  # benchmarks/common.py

    print(machine_line())
    work = Path(tempfile.mkdtemp(prefix="qpik-mutants-"))
    tree, files = work / "tree", tracked_files()
    pristine = work / "pristine"  # the working tree (uncommitted edits included) as it was at the start
    fresh_copy(ROOT, pristine, files)
    baseline_cache = work / "numba-baseline"
    fresh_copy(pristine, tree, files)
    all_tests = tuple(sorted({t for m in mutants for t in m.tests}))
    print(f"baseline: {' '.join(all_tests)} (work directory {work})", flush=True)
    rc, seconds = run_tests(tree, baseline_cache, all_tests, args.seed, work / "baseline.log")
    if rc != 0:
        print(f"the unmutated suite does not pass (rc {rc}, see {work / 'baseline.log'}): no verdicts")
        return 2
    print(f"baseline passes ({seconds:.0f} s)\n", flush=True)
    rows = []
    print("| mutant | file | outcome | first failing test | s |\n|---|---|---|---|---|", flush=True)
    for i, m in enumerate(mutants):
        fresh_copy(pristine, tree, files)
        cache = work / f"numba-{i}"
        shutil.copytree(baseline_cache, cache)
        if not apply(tree, m):
            outcome, failing, seconds = "patch did not apply", "", 0.0
        else:
            log = work / f"mutant-{i}.log"
            rc, seconds = run_tests(tree, cache, m.tests, args.seed, log)
            outcome = {0: "SURVIVED", 1: "caught"}.get(rc, f"error (rc {rc})")
            failing = first_failure(log) if rc else ""
        shutil.rmtree(cache, ignore_errors=True)
        rows.append((m, outcome))
        print(f"| {m.name} | {m.path} | {outcome} | {failing} | {seconds:.0f} |", flush=True)
    counts = {o: sum(1 for _, x in rows if x == o) for o in sorted({x for _, x in rows})}
    print("\n" + ", ".join(f"{n} {o}" for o, n in counts.items()) + f" of {len(rows)} mutants")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if any(o != "caught" for _, o in rows) else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    raise SystemExit(main())
