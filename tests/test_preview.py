"""StreamingIK(preview=…): a streamed path whose future is known follows the offline optimum,
and a preview that the targets do not follow costs lag, never a limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import assert_stream_ok
from qpik.paths import circle, home_configuration, home_pose
from qpik.playback import playback
from qpik.preview import FADE_END, P_JERK, P_Q, P_SHARE, P_V, PREVIEW_ROWS, Preview
from qpik.stream import StreamingIK


@pytest.fixture(scope="module")
def panda_circle(panda):
    """The 1.2 s circle (0.1 m, horizontal, 6 s with 1.5 s ramps) on the Panda and its preview:
    without one the stream lags it by 2–100 mm depending on the start's last bits
    (tests/test_stream.py, README "Lag figures are distributions")."""
    q0 = home_configuration(panda)
    times, poses = circle(home_pose(panda), radius=0.1, period=1.2, duration=6.0, ramp=1.5, plane="xy")
    return q0, times, poses, Preview.optimise(panda, q0, times, poses)


def test_a_previewed_path_is_streamed_as_the_offline_optimiser_planned_it(panda, panda_circle):
    """On the previewed path the stream reproduces the optimiser's commands (to rounding: the
    posture law lands on them and the aimed pose is theirs), so it is as far from the path as
    they are — within the offline tolerance (0.1 mm) — and the validator accepts it."""
    q0, _, poses, preview = panda_circle
    assert preview.result.ok
    run = playback(StreamingIK(panda, q0, preview=preview), poses)
    n = len(poses)
    commands = np.array(run.commands[:n])
    assert np.abs(commands - preview.q[:n]).max() < 1e-6
    errors = np.array([c.position_error for c in run.outputs[:n]])
    assert errors.max() <= 1e-4, errors.max()
    assert_stream_ok(panda, run)


def test_without_the_preview_the_same_stream_lags(panda, panda_circle):
    """What the preview buys: the same circle from the same start without one is more than a
    millimetre off at its worst (2.3 mm from this start, up to 101 mm from its neighbours)."""
    q0, _, poses, _ = panda_circle
    run = playback(StreamingIK(panda, q0), poses)
    assert max(c.position_error for c in run.outputs[:len(poses)]) > 1e-3
    assert_stream_ok(panda, run)


def test_an_offset_from_the_previewed_path_is_followed_on_top_of_it(panda, panda_circle):
    """A live correction of 3 cm ramped in over 1 s (a visual-servo offset, say): the target
    leaves the previewed path, the previewed posture fades out between 2 and 10 mm off it, and
    the stream follows the shifted circle within every limit, no worse than without the
    preview (4.9 mm here; 18.8 mm without)."""
    q0, _, poses, preview = panda_circle
    shifted = poses.copy()
    shifted[:, 0, 3] += 0.03 * np.clip(np.arange(len(poses)) / 1000.0, 0.0, 1.0)
    worst = {}
    for label, p in (("preview", preview), ("none", None)):
        run = playback(StreamingIK(panda, q0, preview=p), shifted)
        worst[label] = max(c.position_error for c in run.outputs[:len(poses)])
        assert_stream_ok(panda, run)
    assert worst["preview"] <= worst["none"], worst


def test_a_target_that_never_follows_the_preview_is_held_exactly(panda, panda_circle):
    """Far from the previewed path the preview is off entirely: a target held at the start is
    held within a micrometre — while the path is still within FADE_START of it the trajectory's
    own deviation from the path is aimed at (0.47 µm here) — and exactly once it is FADE_END
    away: no deviation added, no posture pulled along the path."""
    q0, _, poses, preview = panda_circle
    run = playback(StreamingIK(panda, q0, preview=preview), [poses[0]] * 3000)
    errors = np.array([c.position_error for c in run.outputs[:3000]])
    assert errors.max() < 1e-6
    gone = int(np.argmax(np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1) > FADE_END))
    assert errors[gone:].max() < 1e-12, (gone, errors[gone:].max())
    assert_stream_ok(panda, run)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(jump_at=st.integers(200, 5000), jump=st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3),
       noise=st.floats(0.0, 0.01), drop_after=st.integers(500, 6000))
def test_hostile_targets_against_a_preview_keep_every_limit(panda, panda_circle, jump_at, jump, noise, drop_after):
    """The previewed circle, then a jump of up to 0.4 m per axis, white noise of up to 1 cm per
    tick, and the path abandoned (held) at a random tick: the preview is a hint for the null
    space only, so every command still passes the validator and the controller's own limits."""
    q0, _, poses, preview = panda_circle
    rng = np.random.default_rng(jump_at)
    targets = poses.copy()
    targets[jump_at:, :3, 3] += jump
    targets[:, :3, 3] += noise * rng.normal(size=(len(poses), 3))
    targets[drop_after:] = targets[drop_after]
    assert_stream_ok(panda, playback(StreamingIK(panda, q0, preview=preview), targets))


def test_the_preview_table_and_the_aimed_pose(panda, panda_circle):
    """Step k: the trajectory's state before it (command k − 1) and the jerk of command k, the
    full share on the path, none FADE_END off it; past the end, the final configuration at rest."""
    _, _, poses, preview = panda_circle
    out, aim = np.empty((PREVIEW_ROWS, 7)), np.empty((4, 4))
    k = 2000
    preview.write(k, poses[k], out, aim)
    assert np.array_equal(out[P_Q], preview.q[k - 1]) and np.array_equal(out[P_V], preview.v[k - 1])
    assert np.array_equal(out[P_JERK], preview.jerk[k]) and np.all(out[P_SHARE] == 1.0)
    position, _ = panda.kinematics.fk_many(preview.q[k:k + 1], panda.ee_frame)
    assert np.linalg.norm(aim[:3, 3] - position[0]) < 1e-6  # the trajectory's own pose (path: C² curve, ~µm)
    away = poses[k].copy()
    away[2, 3] += FADE_END
    preview.write(k, away, out, aim)
    assert np.all(out[P_SHARE] == 0.0) and np.array_equal(aim, away)
    preview.write(10**6, poses[-1], out, aim)
    assert np.array_equal(out[P_Q], preview.q[-1]) and not np.any(out[P_JERK])


def test_a_preview_must_fit_the_controller(panda, panda_circle):
    q0, times, poses, preview = panda_circle
    with pytest.raises(ValueError, match="start at q_start"):
        StreamingIK(panda, q0 + 1e-3, preview=preview)
    with pytest.raises(ValueError, match="Preview or a timed path"):
        StreamingIK(panda, q0, preview=poses)
    with pytest.raises(ValueError, match="commands"):
        Preview(q0, np.zeros((5, 6)))
    with pytest.raises(ValueError, match="finite"):
        Preview(q0, np.full((5, 7), np.nan))


def test_stream_cli_previews_the_whole_path(tmp_path, capsys):
    """``qpik stream --preview``: the path file is optimised first and streamed with it as the
    preview; the commands are accepted and as close to the path as the optimiser's."""
    from pathlib import Path

    from qpik.cli import main

    examples = Path(__file__).resolve().parent.parent / "examples"
    out = tmp_path / "traj.csv"
    assert main(["stream", "--targets", str(examples / "fr3_circle.csv"), "--preview", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "preview: offline fixed mode" in printed and "ACCEPTED" in printed
    assert main(["check", str(out), "--robot", "fr3"]) == 0


@pytest.mark.parametrize("seed", [4011, 3002])
def test_the_stopping_envelope_admits_the_previewed_command(fr3, seed):
    """Random curves (benchmarks/fast_paths.random_smooth at 0.35 m) whose optimum runs a joint
    towards its range end faster than the stream's stopping envelope (a brake at half the
    acceleration limit) admits: on the previewed path the envelope's cut is widened to the
    previewed command (the certified stop still verifies it), so the stream reproduces the
    optimum. Without the widening seed 4011 leaves it by 0.0198 rad; with the widening capped
    at an envelope braking at 90 % of the limits (before the twelfth session) seed 3002 left it
    by 0.45 rad, 0.97 mm off the path. Until the twelfth session the first case was Panda seed
    1009; since the IK chain became a null-space flow, fixed mode's seed for that curve leads
    to ok=False at 6 s and there is no optimum to preview."""
    from benchmarks.fast_paths import random_smooth

    q0 = home_configuration(fr3)
    times, poses = random_smooth(home_pose(fr3), seed, amplitude=0.35)
    preview = Preview.optimise(fr3, q0, times, poses)
    assert preview.result.ok
    run = playback(StreamingIK(fr3, q0, preview=preview), poses)
    n = len(poses)
    assert np.abs(np.array(run.commands[:n]) - preview.q[:n]).max() < 1e-6
    assert max(c.position_error for c in run.outputs[:n]) <= 1e-4
    assert any("stopping envelope active" in c.reason for c in run.outputs[:n])  # the cut was there
    assert_stream_ok(fr3, run)


def test_the_plan_of_a_start_next_to_a_limit_is_optimised_without_nan(capfd):
    """Fuzzer stream 5000 of ``benchmarks/fuzz.py --preview`` (FR3 with the hand, joint 2
    0.09 rad from its safe limit): the fixed-mode initial guess overshot joint 2's range, and
    CasADi printed "NaN detected for output jac_g_x" (√ of the FR3 velocity bound at a clamped
    argument); on stream 5006 the preview was lost to it. Now the guess is clipped to the
    bounds and the symbolic bound has a finite slope everywhere: no NaN, and the plan is
    previewed with a trajectory the validator accepts."""
    from benchmarks.fuzz import SCENE, make_stream
    from qpik.robot import Robot

    stream = make_stream(5000, ["fr3", "panda"], preview=True)
    robot = Robot.load(stream["robot"], tool=stream["tool"])
    preview = Preview.optimise(robot, stream["q_start"], *stream["plan"], scene=SCENE, suggest=False)
    assert "NaN" not in capfd.readouterr().err
    assert preview.result.report.ok
