"""The robot on the workers: a picklable description, built once per worker process and warmed.

A :class:`qpik.Robot` holds a Pinocchio model and compiled kernels, which are neither cheap to
ship nor cheap to build per task. A batch therefore sends a :class:`RobotSpec` (the parsed
config, its source name, the tool, the optional URDF path) and every worker process builds
the robot from it once, in :func:`robot_for`, keyed by :attr:`RobotSpec.key` (a hash of the
spec). :class:`WarmupPlugin`, registered on the Dask cluster, does that and runs one small
validator call (and, for ``optimize``, one small ``optimize_path``) when a worker starts, so
numba's compiled kernels and CasADi's first problem are loaded before the first task, not
inside it. A worker that restarts (e.g. after being killed) runs the plugin again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from qpik.robot import Robot

#: what a worker warms: "check" (validator kernels), "optimize" (offline kernels + one NLP)
WARM_KINDS = ("check", "optimize")

_ROBOTS: dict[str, "Robot"] = {}
_BUILDS: dict[str, int] = {}
_WARMED: set[tuple[str, str]] = set()


@dataclass(frozen=True)
class RobotSpec:
    """Everything needed to rebuild a :class:`qpik.Robot` in another process (or machine):
    the parsed TOML ``config``, its ``source`` (for messages), ``tool`` and ``urdf`` path."""

    config: dict[str, Any]
    source: str
    tool: str
    urdf: str | None = None

    @classmethod
    def of(cls, robot: "Robot | RobotSpec | str", tool: str = "flange") -> "RobotSpec":
        """The spec of a loaded robot, or of ``Robot.load(robot, tool)`` for a name / path
        (a spec is returned as it is)."""
        if isinstance(robot, RobotSpec):
            return robot
        import tomllib
        from pathlib import Path

        from qpik.errors import ConfigError
        from qpik.robot import Robot

        if not isinstance(robot, Robot):
            robot = Robot.load(robot, tool=tool)
        try:  # the config as Robot.load read it: a Robot keeps its source path, not the parsed table
            config = tomllib.loads(Path(robot.source).read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{robot.source}: cannot re-read the robot's config for the workers: {exc}") from None
        return cls(config, robot.source, robot.ee_frame, robot.urdf)

    @property
    def key(self) -> str:
        """A short hash of the spec: equal specs build equal robots."""
        text = json.dumps([self.config, self.tool, self.urdf], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def name(self) -> str:
        return str(self.config.get("name", self.source))

    def build(self) -> "Robot":
        from qpik.robot import Robot

        return Robot(self.config, self.source, tool=self.tool, urdf=self.urdf)


def robot_for(spec: RobotSpec) -> "Robot":
    """This process's robot for ``spec``, built on first use and cached."""
    key = spec.key
    robot = _ROBOTS.get(key)
    if robot is None:
        robot = _ROBOTS[key] = spec.build()
        _BUILDS[key] = _BUILDS.get(key, 0) + 1
    return robot


def builds() -> dict[str, int]:
    """How often this process built each robot (by spec key): 1 each after a warm start."""
    return dict(_BUILDS)


def warm(spec: RobotSpec, kinds: tuple[str, ...]) -> None:
    """Build the robot and run each kind of work once on a tiny input (idempotent per process)."""
    unknown = set(kinds) - set(WARM_KINDS)
    if unknown:
        raise ValueError(f"unknown warm-up kind(s) {sorted(unknown)}; known: {WARM_KINDS}")
    robot = robot_for(spec)
    for kind in kinds:
        if (spec.key, kind) in _WARMED:
            continue
        if kind == "check":
            _warm_check(robot)
        else:
            _warm_optimize(robot)
        _WARMED.add((spec.key, kind))


def _rest_start(robot: "Robot") -> np.ndarray:
    """Middle of the joint range, away from q_elbow_flip: a valid rest state for any config."""
    jl = robot.joint_limits
    return 0.5 * (jl.position_min + jl.position_max)


def _warm_check(robot: "Robot") -> None:
    from qpik.check import check_trajectory

    q0 = _rest_start(robot)
    check_trajectory(robot, np.tile(q0, (4, 1)), q0)


def _warm_optimize(robot: "Robot") -> None:
    from qpik.offline import optimize_path
    from qpik.paths import home_configuration

    q0 = home_configuration(robot)
    pose = robot.fk(q0)
    times = np.linspace(0.0, 0.5, 6)
    optimize_path(robot, np.repeat(pose[None], len(times), axis=0), q0, times=times, verbose=False)


try:
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:  # pragma: no cover - the batch extra is not installed
    WorkerPlugin = object  # type: ignore[misc,assignment]


class WarmupPlugin(WorkerPlugin):  # type: ignore[misc]
    """Dask worker plugin: build ``spec``'s robot and :func:`warm` ``kinds`` when a worker starts."""

    def __init__(self, spec: RobotSpec, kinds: tuple[str, ...]):
        self.spec = spec
        self.kinds = tuple(kinds)
        self.name = f"qpik-warmup-{spec.key}-{'-'.join(self.kinds)}"

    def setup(self, worker: Any = None) -> None:
        warm(self.spec, self.kinds)
