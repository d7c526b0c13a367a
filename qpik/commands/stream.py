"""``qpik stream``: run a Cartesian path file through StreamingIK tick by tick, as the robot would."""

from __future__ import annotations

import argparse

import numpy as np

from qpik.commands import add_scene_argument, load_scene

NAME = "stream"
HELP = "run a Cartesian path (CSV t,x,y,z,qx,qy,qz,qw) through the streaming controller and validate the commands"
#: arguments that name a file to write: their folder must exist before any work starts
OUTPUT_FILES = ('out', 'plot')


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--targets", required=True,
                   help="Cartesian path CSV (t,x,y,z,qx,qy,qz,qw); resampled to 1 kHz with cubic splines, cut "
                        "where two samples are further apart than the Cartesian velocity limits allow (a jump)")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")
    p.add_argument("--out", default=None, help="write the 1 kHz joint commands here (.csv or .npz)")
    p.add_argument("--q-start", default=None, metavar="Q1,...,Q7",
                   help="start configuration (rad); default: IK of the first target from the home configuration")
    p.add_argument("--solver", default="daqp", help="QP solver: daqp (default), osqp, or any qpsolvers backend")
    p.add_argument("--plot", default=None, help="also write joint-signal and position-velocity plots (PNG)")
    p.add_argument("--preview", action="store_true",
                   help="the whole path is known: optimise it offline first and stream with it as the "
                        "controller's preview (the null space anticipates; see qpik.preview)")
    p.add_argument("--jump-approach", choices=("joint", "line"), default="joint",
                   help="a target that jumps from a resting arm: a planned joint-space move (joint, default) or "
                        "the reference's straight Cartesian line (line)")
    p.add_argument("--json", action="store_true", help="print the validator report as JSON")
    add_scene_argument(p)


def run(args: argparse.Namespace) -> int:
    from qpik.check import check_trajectory
    from qpik.commands.check import parse_q_start
    from qpik.io import load_cartesian_path, save_joint_trajectory
    from qpik.offline.seed import ik
    from qpik.paths import home_configuration, jump_intervals, resample
    from qpik.playback import playback
    from qpik.robot import Robot
    from qpik.stream import StreamingIK

    robot = Robot.load(args.robot, tool=args.tool)
    times, poses = load_cartesian_path(args.targets)
    limits = robot.cartesian_limits  # a sample interval crossed faster than these is a jump, not motion
    jump_speed = (limits.translation_velocity_max, limits.rotation_velocity_max)
    targets = resample(times, poses, dt=1e-3, jump_speed=jump_speed)
    jumps = jump_intervals(times, poses, jump_speed)
    if len(jumps) and not args.json:
        at = ", ".join(f"{times[k + 1]:.3f}" for k in jumps[:5]) + (", …" if len(jumps) > 5 else "")
        print(f"{len(jumps)} jump(s) in the path (samples further apart than the Cartesian velocity limits allow), "
              f"at t = {at} s: the pose before each is held, then the target jumps")
    if args.q_start is not None:
        q_start = np.array(parse_q_start(args.q_start))
    else:
        lim = robot.safe_joint_limits
        q_start, err = ik(robot, targets[0], home_configuration(robot), lim.position_min, lim.position_max)
        if err > 1e-6:
            print(f"warning: the first target is {err:.2e} from the closest start configuration found")
    scene = load_scene(args.scene)
    preview = None
    if args.preview:
        import time

        from qpik.preview import Preview

        t0 = time.perf_counter()
        preview = Preview.optimise(robot, q_start, np.arange(len(targets)) * 1e-3, targets, scene=scene)
        if not args.json:
            print(f"preview: offline fixed mode in {time.perf_counter() - t0:.1f} s, ok={preview.result.ok}, "
                  f"{preview.result.max_position_deviation * 1e3:.3f} mm off the path")
    ik_controller = StreamingIK(robot, q_start, solver=args.solver, scene=scene, preview=preview,
                                jump_approach=args.jump_approach)
    run_ = playback(ik_controller, targets)
    report = check_trajectory(robot, run_.commands, q_start, scene=scene)
    outs = run_.outputs[: len(targets)]
    pos = np.array([c.position_error for c in outs])
    rot = np.array([c.orientation_error for c in outs])
    step_us = run_.step_times() * 1e6
    if args.json:
        import json

        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.table())
        print()
        print(f"targets: {len(targets)} ticks; stop to rest: {run_.stop_ticks} ticks; statuses: {dict(run_.statuses)}")
        print(f"tracking error fk(q_cmd) vs target: position median {np.nanmedian(pos) * 1e3:.4f} mm, "
              f"max {np.nanmax(pos) * 1e3:.4f} mm; orientation max {np.degrees(np.nanmax(rot)):.4f} deg")
        p50, p99, p999 = np.percentile(step_us, [50, 99, 99.9])
        print(f"step time: p50 {p50:.0f} us, p99 {p99:.0f} us, p99.9 {p999:.0f} us, max {step_us.max():.0f} us")
    if args.out:
        save_joint_trajectory(args.out, q_start, run_.commands)
        print(f"wrote {args.out}")
    if args.plot:
        from pathlib import Path

        from qpik.plot import plot_joint_signals, plot_position_velocity

        out = Path(args.plot)
        plot_joint_signals(robot, q_start, run_.commands, out)
        plot_position_velocity(robot, q_start, run_.commands, out.with_name(out.stem + "_pv.png"))
        print(f"wrote {out} and {out.with_name(out.stem + '_pv.png')}")
    return 0 if report.ok else 1
