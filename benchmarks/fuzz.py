"""Fuzzer: random hostile target streams through StreamingIK, every command through the validator.

Each stream (its own seed, so it replays): a robot (FR3 or Panda), a tool (flange or hand),
self-collision and the default scene (the mounting plane) kept by the controller and judged
by the validator, a random start anywhere in the joint range clear of both (a third of them with one joint within 5 mrad of a
spec limit, inside the safety margin), then 2–8 segments of random kinds — holds, jumps,
targets anywhere in a 2 m cube with random orientation, fast smooth curves, spins about a
random axis, drifts, noisy teleop, the singular stretched pose, 180° flips, invalid targets
(NaN, garbage, reflections), elbow requests — random lost packets, and a stop at a random
tick, then braking to rest. Prints streams, ticks, violations per condition, exceptions and
statuses; every stream with a violation or an exception is written to ``--cases`` as an
``.npz`` that tests/test_recorded_cases.py replays (q_start, targets, elbow, robot, tool).

``--preview``: each stream is a planned path (a random smooth curve from the start) with
hostile segments in place of half of its segments, streamed with the plan optimised offline
as the controller's preview (:mod:`qpik.preview`; a plan the optimiser finds no compliant
trajectory for is streamed without); replay such a seed with ``--preview --replay SEED``.

``--obstacles``: each stream's scene is the mounting plane plus 1–3 random obstacles (spheres,
boxes, capsules; :func:`random_obstacles`), half of them placed next to the start pose, where
the hostile targets drive the arm into them; kept by the controller, judged by the validator.
Replay such a seed with ``--obstacles --replay SEED``; its cases store the scene.

    python benchmarks/fuzz.py [--ticks 1000000] [--robots fr3 panda] [--seed 0] [--cases DIR] [--preview]
                              [--obstacles]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, print_tables, write_markdown  # noqa: E402
from benchmarks.fast_paths import random_smooth  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.offline import PathUnreachable  # noqa: E402
from qpik.preview import Preview  # noqa: E402
from qpik.geometry import so3_exp  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.scene import Scene  # noqa: E402
from qpik.stream import BLENDED, StreamingIK  # noqa: E402

SCENE = Scene.default()  # the mounting plane: kept by the controller, judged by the validator
KINDS = ("hold", "jump", "anywhere", "curve", "spin", "drift", "teleop", "singular", "flip", "invalid", "elbow")


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def random_start(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    """A random configuration the arm can be in: inside the joint range, on the usual elbow
    side, clear of itself and of the mounting plane (by their margins); redrawn until so."""
    lim, safe = robot.joint_limits, robot.safe_joint_limits
    while True:
        q = rng.uniform(safe.position_min + 0.02, safe.position_max - 0.02)
        q[3] = min(q[3], robot.q_elbow_flip - 0.1)
        if rng.random() < 1 / 3:
            j = rng.integers(7)
            q[j] = lim.position_max[j] - 0.005 if rng.random() < 0.5 else lim.position_min[j] + 0.005
            if j == 3:
                q[3] = lim.position_min[3] + 0.005
        if robot.self_collision_distance(q)[0] > robot.margins.self_collision and \
                SCENE.smallest_distance(robot, q)[0] > robot.margins.scene:
            return q


def segment(kind: str, base: np.ndarray, n: int, rng: np.random.Generator, robot: Robot):
    """(targets, elbow requests) for ``n`` ticks of one segment kind (see module doc)."""
    pose = base.copy()
    elbow = [None] * n
    t = np.arange(n) * 1e-3
    if kind == "hold":
        return [pose] * n, elbow
    if kind == "jump":
        pose[:3, 3] += rng.uniform(-0.6, 0.6, 3)
        if rng.random() < 0.5:
            pose[:3, :3] = so3_exp(rng.uniform(-1.5, 1.5, 3)) @ pose[:3, :3]
        return [pose] * n, elbow
    if kind == "anywhere":
        pose[:3, :3] = random_rotation(rng)
        pose[:3, 3] = rng.uniform([-1.0, -1.0, -0.5], [1.0, 1.0, 1.5])
        return [pose] * n, elbow
    if kind in ("curve", "spin", "drift"):
        out = []
        if kind == "curve":  # a fast Lissajous curve (peak speed up to ~2 m/s)
            amp = rng.uniform(0.02, 0.3, 3)
            freq = rng.uniform(0.3, 2.0, 3)
            phase = rng.uniform(0, 2 * np.pi, 3)
            off = amp * (np.sin(2 * np.pi * freq * t[:, None] + phase) - np.sin(phase))
            for k in range(n):
                T = pose.copy()
                T[:3, 3] += off[k]
                out.append(T)
        elif kind == "spin":
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            rate = rng.uniform(-4.0, 4.0)
            for k in range(n):
                T = pose.copy()
                T[:3, :3] = so3_exp(axis * rate * t[k]) @ pose[:3, :3]
                out.append(T)
        else:
            velocity = rng.uniform(-1.0, 1.0, 3)
            for k in range(n):
                T = pose.copy()
                T[:3, 3] += velocity * t[k]
                out.append(T)
        return out, elbow
    if kind == "teleop":
        out, p = [], pose[:3, 3].copy()
        for _ in range(n):
            p = p + rng.normal(0.0, 0.003, 3)
            T = pose.copy()
            T[:3, 3] = p
            out.append(T)
        return out, elbow
    if kind == "singular":
        pose[:3, :3] = np.eye(3)
        pose[:3, 3] = [0.0, 0.0, 0.333 + 0.316 + 0.384 + 0.088 + 0.107]
        return [pose] * n, elbow
    if kind == "flip":
        pose[:3, :3] = pose[:3, :3] @ so3_exp(np.array([0.0, 0.0, np.pi]))
        return [pose] * n, elbow
    if kind == "elbow":
        q3 = rng.uniform(-3.0, 3.0)
        flip = float(rng.choice([-1.0, 1.0]))
        return [pose] * n, [(q3, flip)] * n
    bad = [np.full((4, 4), np.nan), np.eye(3), pose * 1.5, np.diag([1.0, 1.0, -1.0, 1.0]), None]
    return [bad[rng.integers(len(bad))] for _ in range(n)], elbow


def random_obstacles(robot: Robot, q0: np.ndarray, rng: np.random.Generator) -> Scene:
    """The mounting plane and 1–3 random obstacles clear of the arm at ``q0`` (by its scene
    margin + 1 cm; an obstacle that is not is redrawn): spheres (radius 3–15 cm), boxes (half
    extents 2–20 cm, random rotation) and capsules (5–50 cm long, radius 2–8 cm), each centred
    with probability ½ 10–35 cm from the start pose's end effector, else anywhere in the
    reachable shell (0.25–0.9 m from the base's axis, 0–1.1 m high)."""
    scene = Scene.default()
    flange = robot.fk(q0)[:3, 3]
    for k in range(int(rng.integers(1, 4))):
        while True:
            if rng.random() < 0.5:
                direction = rng.normal(size=3)
                centre = flange + rng.uniform(0.10, 0.35) * direction / np.linalg.norm(direction)
            else:
                angle, radius = rng.uniform(-np.pi, np.pi), rng.uniform(0.25, 0.9)
                centre = np.array([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0.0, 1.1)])
            alone = Scene.empty()  # the new obstacle on its own (the start may be near the plane)
            kind = rng.integers(3)
            if kind == 0:
                alone.add_sphere(centre, rng.uniform(0.03, 0.15), name=f"sphere{k}")
            elif kind == 1:
                alone.add_box(centre, rng.uniform(0.02, 0.2, 3), rotation=random_rotation(rng), name=f"box{k}")
            else:
                half = rng.normal(size=3)
                half *= rng.uniform(0.025, 0.25) / np.linalg.norm(half)
                alone.add_capsule(centre - half, centre + half, rng.uniform(0.02, 0.08), name=f"capsule{k}")
            if alone.smallest_distance(robot, q0)[0] > robot.margins.scene + 0.01:
                scene.obstacles.append(alone.obstacles[0])
                break
    return scene


def make_stream(seed: int, robots: list[str], preview: bool = False, obstacles: bool = False) -> dict:
    """The inputs of stream ``seed`` (replayable). With ``preview``: a planned path first — a
    random smooth curve from the start pose (:func:`benchmarks.fast_paths.random_smooth`,
    0.1 m, 0.3 rad) — whose segments are each, with probability ½, replaced by a hostile one
    of a random kind starting at the plan's pose there; the plan goes to ``stream["plan"]``.
    With ``obstacles``: the scene has random obstacles (:func:`random_obstacles`), else it is
    the mounting plane; it goes to ``stream["scene"]``."""
    rng = np.random.default_rng(seed)
    name = robots[rng.integers(len(robots))]
    tool = "hand" if rng.random() < 0.5 else "flange"
    robot = Robot.load(name, tool=tool)
    q0 = random_start(robot, rng)
    scene = random_obstacles(robot, q0, rng) if obstacles else SCENE
    ticks = int(rng.integers(1000, 4000))
    base = robot.fk(q0)
    plan = None
    if preview:
        plan = random_smooth(base, seed, duration=max(ticks, 2500) * 1e-3, amplitude=0.1, rotation=0.3)
        ticks = len(plan[1])
    kinds = rng.choice(KINDS, size=int(rng.integers(2, 9)))
    cuts = np.sort(rng.choice(np.arange(1, ticks), size=len(kinds) - 1, replace=False))
    bounds = [0, *cuts, ticks]
    targets, elbow = [], []
    for kind, a, b in zip(kinds, bounds[:-1], bounds[1:]):
        if plan is not None and rng.random() < 0.5:  # this segment follows the plan
            targets += list(plan[1][a:b])
            elbow += [None] * int(b - a)
            continue
        tg, el = segment(str(kind), base if plan is None else plan[1][a], int(b - a), rng, robot)
        targets += tg
        elbow += el
    lost = set(rng.choice(np.arange(2, ticks), size=int(rng.integers(0, 20)), replace=False).tolist())
    stop_at = int(rng.integers(0, ticks)) if rng.random() < 0.3 else None
    return {"seed": seed, "robot": name, "tool": tool, "q_start": q0, "targets": targets, "elbow": elbow,
            "lost": lost, "stop_at": stop_at, "kinds": [str(k) for k in kinds], "plan": plan, "scene": scene}


def stream_preview(stream: dict, robot: Robot) -> Preview | None:
    """The plan of a ``--preview`` stream optimised from its start (with the scene), or None
    when there is no plan or the optimiser finds no compliant trajectory for it."""
    if stream.get("plan") is None:
        return None
    try:
        return Preview.optimise(robot, stream["q_start"], *stream["plan"], scene=stream["scene"], suggest=False)
    except (PathUnreachable, ValueError):
        return None


def run_stream(stream: dict, robot: Robot, preview: Preview | None = None
               ) -> tuple[np.ndarray, collections.Counter, int]:
    """Play the stream tick by tick as the robot would (:func:`qpik.playback.playback`: lost
    packets extrapolated at constant acceleration and reported with a 2 ms period, the stop,
    braking to rest), with ``preview`` if given. Returns the 1 kHz commands the robot saw, the
    statuses and how many steps emitted a refused QP command's verified blend with the kept
    stop (status ``limited``; :data:`qpik.stream.BLENDED` in the reason)."""
    run = playback(StreamingIK(robot, stream["q_start"], scene=stream["scene"], preview=preview), stream["targets"],
                   stop_at=stream["stop_at"], lost=stream["lost"], elbows=stream["elbow"])
    return run.commands, run.statuses, sum(BLENDED in c.reason for c in run.outputs)


def save_case(path: Path, stream: dict) -> None:
    targets = np.full((len(stream["targets"]), 4, 4), np.nan)
    for k, T in enumerate(stream["targets"]):
        try:
            arr = np.asarray(T, dtype=float)
            if arr.shape == (4, 4):
                targets[k] = arr
        except (TypeError, ValueError):
            pass
    elbow = np.array([(np.nan, np.nan) if e is None else e for e in stream["elbow"]], dtype=float)
    extra = {o.name: np.concatenate([[o.kind], o.params]) for o in stream["scene"].obstacles[1:]}
    np.savez(path, q_start=stream["q_start"], targets=targets, elbow=elbow, robot=stream["robot"],
             tool=stream["tool"], scene="default", seed=stream["seed"], lost=np.array(sorted(stream["lost"]), dtype=int),
             stop_at=-1 if stream["stop_at"] is None else stream["stop_at"],
             obstacle_names=np.array(list(extra), dtype=str), obstacles=np.array(list(extra.values())).reshape(-1, 17))


def replay(seeds: list[int], robots: list[str], preview: bool = False, obstacles: bool = False) -> int:
    """Run the given stream seeds; print each one's necessary-condition violations."""
    failed = 0
    for seed in seeds:
        stream = make_stream(seed, robots, preview, obstacles)
        robot = Robot.load(stream["robot"], tool=stream["tool"])
        commands, _, _ = run_stream(stream, robot, stream_preview(stream, robot))
        report = check_trajectory(robot, commands, stream["q_start"], scene=stream["scene"])
        bad = [f"{c.name} ×{c.worst_ratio:.3f} at {c.first_tick}" for c in report.conditions
               if not c.passed and c.kind != "recommended"]
        failed += bool(bad)
        print(f"seed {seed} {stream['robot']}/{stream['tool']} {stream['kinds']}: {', '.join(bad) or 'accepted'}")
    return 1 if failed else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=1_000_000, help="ticks per robot (at least)")
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--seed", type=int, default=0, help="first stream seed")
    parser.add_argument("--cases", type=Path, default=Path("bench-output/fuzz-cases"))
    parser.add_argument("--replay", type=int, nargs="+", help="run only these stream seeds and print their verdicts")
    parser.add_argument("--preview", action="store_true",
                        help="each stream follows a planned path, previewed, with hostile segments in it")
    parser.add_argument("--obstacles", action="store_true",
                        help="each stream's scene has 1-3 random obstacles besides the mounting plane")
    args = parser.parse_args(argv)
    if args.replay:
        return replay(args.replay, args.robots, args.preview, args.obstacles)
    info = print_machine(machine_info())
    robots = {(n, t): Robot.load(n, tool=t) for n in args.robots for t in ("flange", "hand")}
    ticks = collections.Counter()
    streams = collections.Counter()
    violations = collections.Counter()
    statuses = collections.Counter()
    exceptions = 0
    blended = 0  # limited steps that emitted a refused command's verified blend with the kept stop
    previewed = collections.Counter()  # --preview: streams whose plan the optimiser gave a preview for
    failing = []
    seed = args.seed
    t0 = time.time()
    while min(ticks[n] for n in args.robots) < args.ticks:
        stream = make_stream(seed, args.robots, args.preview, args.obstacles)
        seed += 1
        name = stream["robot"]
        if ticks[name] >= args.ticks:
            continue
        robot = robots[(name, stream["tool"])]
        try:
            preview = stream_preview(stream, robot)
            previewed[name] += preview is not None
            commands, st, mixed = run_stream(stream, robot, preview)
        except Exception:  # noqa: BLE001 - the fuzzer counts what escapes the controller
            exceptions += 1
            failing.append((stream["seed"], "exception: " + traceback.format_exc(limit=1).strip().splitlines()[-1]))
            args.cases.mkdir(parents=True, exist_ok=True)
            save_case(args.cases / f"{name}_seed{stream['seed']}.npz", stream)
            continue
        statuses.update(st)
        blended += mixed
        streams[name] += 1
        ticks[name] += len(commands)
        report = check_trajectory(robot, commands, stream["q_start"], scene=stream["scene"])
        bad = [c.name for c in report.conditions if not c.passed and c.kind != "recommended"]
        for c in bad:
            violations[(name, c)] += 1
        if bad:
            failing.append((stream["seed"], f"{name}/{stream['tool']} {stream['kinds']}: {', '.join(bad)}"))
            args.cases.mkdir(parents=True, exist_ok=True)
            save_case(args.cases / f"{name}_seed{stream['seed']}.npz", stream)
        if sum(streams.values()) % 50 == 0:
            print(f"  {dict(streams)} streams, {dict(ticks)} ticks, {sum(violations.values())} violations, "
                  f"{exceptions} exceptions, {time.time() - t0:.0f} s", flush=True)
    rows = [[n, streams[n], ticks[n], sum(v for (r, _), v in violations.items() if r == n),
             ", ".join(f"{c} ×{v}" for (r, c), v in sorted(violations.items()) if r == n) or "none"]
            for n in args.robots]
    section = print_tables("Fuzzer: hostile streams through StreamingIK, validator on every command",
                           ["robot", "streams", "ticks", "streams violating", "violations per condition"], rows,
                           caption=f"exceptions: {exceptions}; statuses: {dict(statuses)} (of the limited, "
                                   f"{blended} a refused command blended with the kept stop); seeds "
                                   f"{args.seed}–{seed - 1}; {time.time() - t0:.0f} s"
                                   + (f"; --preview: streams with a preview {dict(previewed)}" if args.preview else "")
                                   + ("; --obstacles: random obstacles in every scene" if args.obstacles else ""))
    lines = [f"- seed {s}: {what}" for s, what in failing]
    for line in lines:
        print(" ", line[2:])
    name = "fuzz" + ("_preview" if args.preview else "") + ("_obstacles" if args.obstacles else "")
    write_markdown(name, [section + ("\n\n" + "\n".join(lines) if lines else "")], info)
    return 0 if not failing else 1


if __name__ == "__main__":
    raise SystemExit(main())
