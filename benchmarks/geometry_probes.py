"""Geometry probes: targets into the arm's own body, below the mounting plane and behind a box,
streamed through qpik (distance rows on / off), mink with ``CollisionAvoidanceLimit`` and placo.

Each probe: from the home pose, a target held for ``--hold`` s, then stop (qpik brakes to rest;
mink's and placo's loops are held at their last command). Reported per method and probe: the smallest
self-collision and scene distance over the commands (qpik's exact capsule distances, the
same capsules for every method), the FCI verdict (``qpik.check.check_trajectory`` with the
scene: every rate condition and both collision conditions) with the failing conditions, and
the per-tick wall time (µs, median and p99, ``time.perf_counter`` around one call).

mink: ``qpik.sim.build_model(robot, scene)`` with the capsule and scene geoms made
collidable for ``mj_geomDistance`` (contype = conaffinity = 1; contacts stay disabled in the
model), FrameTask (position/orientation cost 1, lm_damping 1) + PostureTask (1e-2),
ConfigurationLimit, VelocityLimit at qpik's safe velocities, and CollisionAvoidanceLimit on
the checked self-collision pairs and every non-exempt capsule against every obstacle,
minimum distance = qpik's margin (10 mm), detection distance 0.1 m; daqp; v integrated over
1 ms.

placo (``benchmarks/placo_loop.py``): its KinematicsSolver on a URDF written from qpik's DH
table with each capsule as a cylinder + two end spheres (their union is the capsule) and the
scene's obstacles as collision geometry on the base (placo has no plane constraint); frame
task (position/orientation weight 1), joints task to home (1e-2), joint limits and velocity
limits at qpik's safe values (no acceleration or jerk limit exists in placo's kinematics
solver), the self-collision constraint on qpik's checked pairs and the scene pairs, margin
10 mm, trigger 0.1 m; dt 1 ms. When placo does not import, its rows are skipped and the
reason is printed.

Also reported: the lowest point of the capsules that the mounting plane does not exempt,
relative to z = 0 (mm; negative: below the table), and the failing condition with the
earliest first tick.

Usage: ``python benchmarks/geometry_probes.py [--robots fr3 panda] [--tools hand flange]
[--hold 2.5] [--no-mink] [--no-placo]``. Timing on a shared machine is noisy: the machine line
shows the load.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, print_tables, write_markdown  # noqa: E402
from benchmarks.placo_loop import PlacoLoop, placo_unavailable  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.paths import HOME  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.scene import Scene  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402

DT = 1e-3
PROBES = {"base": (0.0, 0.0, 0.05), "beside": (0.05, 0.0, 0.15), "behind": (-0.2, 0.0, 0.3),
          "below table": (0.15, 0.0, -0.1), "through box": (0.55, 0.0, 0.2)}


def probe_scene(robot: Robot, probe: str) -> Scene:
    """The mounting plane; for "through box" a box across the straight path from home."""
    scene = Scene.default()
    if probe == "through box":
        middle = 0.5 * (robot.fk(HOME)[:3, 3] + np.array(PROBES[probe]))
        scene.add_box(middle, (0.05, 0.15, 0.03), name="box")
    return scene


def run_qpik(robot, scene, target, ticks, rows: bool):
    ik = StreamingIK(robot, HOME, scene=scene if rows else None, self_collision=rows)
    q, times = [], []
    for _ in range(ticks):
        t0 = time.perf_counter()
        c = ik.step(target)
        times.append(time.perf_counter() - t0)
        q.append(c.q)
    ik.stop()
    while not ik.at_rest:
        q.append(ik.step(None).q)
    return np.array(q + [q[-1]] * 2), np.array(times)


class MinkLoop:
    """mink's loop with CollisionAvoidanceLimit (module doc)."""

    def __init__(self, robot: Robot, scene: Scene):
        import mink
        import mujoco

        from qpik.sim import build_model

        model = build_model(robot, scene=scene)
        ids = [i for i in range(model.ngeom) if model.geom(i).name.startswith(("sc_", "scene_"))]
        model.geom_contype[ids] = 1
        model.geom_conaffinity[ids] = 1
        self.mink, self.mujoco = mink, mujoco
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(robot.ee_frame, "site", position_cost=1.0, orientation_cost=1.0,
                                         lm_damping=1.0)
        self.posture_task = mink.PostureTask(model, cost=1e-2)
        names = robot.collision.names
        geom = {k: f"sc_{n}_{names[:k].count(n)}" for k, n in enumerate(names)}
        pairs = [([geom[int(a)]], [geom[int(b)]]) for a, b in zip(robot.collision.pair_a, robot.collision.pair_b)]
        _, _, pc, po = scene.arrays(robot.collision)
        pairs += [([geom[int(c)]], [f"scene_{scene.obstacles[int(o)].name}"]) for c, o in zip(pc, po)]
        safe = robot.safe_joint_limits
        self.limits = [
            mink.ConfigurationLimit(model, min_distance_from_limits=robot.margins.position),
            mink.VelocityLimit(model, {f"joint{i + 1}": float(safe.velocity_max[i]) for i in range(7)}),
            mink.CollisionAvoidanceLimit(model, pairs, minimum_distance_from_collisions=robot.margins.self_collision,
                                         collision_detection_distance=0.1),
        ]
        self.configuration.update(HOME.copy())
        self.posture_task.set_target(HOME.copy())
        self.failures = 0

    def step(self, target):
        self.frame_task.set_target(self.mink.SE3.from_matrix(target))
        try:
            v = self.mink.solve_ik(self.configuration, [self.frame_task, self.posture_task], DT, "daqp", damping=1e-3,
                                   limits=self.limits)
        except self.mink.NoSolutionFound:
            self.failures += 1
            return self.configuration.q.copy()
        self.configuration.integrate_inplace(v, DT)
        return self.configuration.q.copy()


def _timed(loop, target, ticks):
    """``ticks`` steps of a peer's loop towards ``target``: the commands (held twice at the end,
    as at rest) and each step's wall time (s)."""
    q, times = [], []
    for _ in range(ticks):
        t0 = time.perf_counter()
        q.append(loop.step(target))
        times.append(time.perf_counter() - t0)
    return np.array(q + [q[-1]] * 2), np.array(times)


def run_mink(robot, scene, target, ticks):
    return _timed(MinkLoop(robot, scene), target, ticks)


def run_placo(robot, scene, target, ticks):
    with tempfile.TemporaryDirectory(prefix="qpik-placo-") as directory:
        loop = PlacoLoop(robot, scene, HOME, Path(directory))
    return _timed(loop, target, ticks)


def row(method, robot, probe, scene, q, times):
    d, pairs = robot.self_collision_distance(q)
    ds, spairs = scene.smallest_distance(robot, q)
    lowest, _ = Scene.default().smallest_distance(robot, q)
    report = check_trajectory(robot, q, HOME, scene=scene)
    failing = [c for c in report.failed() if c.kind != "recommended"]
    failed = ", ".join(c.name for c in failing) or "-"
    first = min(failing, key=lambda c: c.first_tick) if failing else None
    k, ks = int(np.argmin(d)), int(np.argmin(ds))
    us = times * 1e6
    return [f"{robot.name}/{robot.ee_frame}", probe, method, f"{d[k] * 1e3:.1f} ({pairs[k][0]}-{pairs[k][1]})",
            f"{ds[ks] * 1e3:.1f} ({spairs[ks][1]})", f"{np.min(lowest) * 1e3:.1f}",
            "accepted" if report.ok else "REJECTED", failed,
            f"{first.name} @ {first.first_tick}" if first else "-", f"{np.median(us):.0f}",
            f"{np.percentile(us, 99):.0f}"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--tools", nargs="+", default=["hand", "flange"])
    parser.add_argument("--hold", type=float, default=2.5, help="s each target is held")
    parser.add_argument("--no-mink", action="store_true")
    parser.add_argument("--no-placo", action="store_true")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    placo_skipped = "--no-placo" if args.no_placo else placo_unavailable()
    if placo_skipped:
        print(f"placo skipped: {placo_skipped}")
    ticks = int(round(args.hold / DT))
    rows = []
    for name in args.robots:
        for tool in args.tools:
            robot = Robot.load(name, tool=tool)
            for probe, position in PROBES.items():
                scene = probe_scene(robot, probe)
                target = robot.fk(HOME).copy()
                target[:3, 3] = position
                for method, rows_on in (("qpik (rows on)", True), ("qpik (rows off)", False)):
                    rows.append(row(method, robot, probe, scene, *run_qpik(robot, scene, target, ticks, rows_on)))
                if not args.no_mink:
                    rows.append(row("mink + CollisionAvoidanceLimit", robot, probe, scene,
                                    *run_mink(robot, scene, target, ticks)))
                if not placo_skipped:
                    rows.append(row("placo + self-collision constraint", robot, probe, scene,
                                    *run_placo(robot, scene, target, ticks)))
                print(".", end="", flush=True)
    print()
    md = print_tables("Geometry probes: smallest distances (mm), FCI verdict with the scene, per-tick time (µs)",
                 ["robot/tool", "probe", "method", "self min (pair)", "scene min", "lowest z", "verdict", "failing",
                  "first failing @ tick", "p50 µs", "p99 µs"], rows,
                 caption="distances: qpik's exact capsule distances; margins 10 mm; contact at 0; lowest z: the "
                         "lowest point of the capsules the mounting plane does not exempt. Timing unpinned, on the "
                         "machine above." + (f" placo skipped: {placo_skipped}." if placo_skipped else ""))
    write_markdown("geometry_probes", [md], info)
    return 0


if __name__ == "__main__":
    sys.exit(main())
