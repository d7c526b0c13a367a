"""A stand-in for the part of pylibfranka that :mod:`qpik.franka` uses, simulating the robot side.

Pass an instance where the pylibfranka module is expected (``run_path(..., franka=fake)``).
Names and call shapes are pylibfranka 0.21's: ``Robot(ip, RealtimeConfig)``,
``Robot.start_joint_position_control(ControllerMode) -> control``, ``control.readOnce() ->
(RobotState, Duration)``, ``control.writeOnce(JointPositions)``, ``JointPositions.motion_finished``,
``Duration.to_sec()``, ``RobotState.q / dq / q_d / dq_d / ddq_d``, ``ControlException`` & co.

The robot side runs at 1 kHz (dt = 1 ms). The command written after reading the state of
cycle n−1 is the desired position of cycle n; the robot differences it against its previous
desired state (``dq_d = (q_c − q_d)/dt``, ``ddq_d = (dq_d⁺ − dq_d)/dt``). With probability
``drop_probability`` the state packet of a cycle is lost (and again, up to
``max_consecutive_drops`` in a row): the controller gets no chance to command the next cycle,
so the robot extrapolates it at constant acceleration (``dq_d += ddq_d·dt``,
``q_d += dq_d·dt``) and the next ``readOnce`` reports that extrapolated desired state with a
period of 2 ms or more. Every cycle's desired position, commanded or extrapolated, is recorded
in ``seen`` — the 1 kHz sequence the robot executed — for ``qpik.check.check_trajectory``.
The measured ``q``/``dq`` come from :class:`qpik.sim.Simulator` following the desired state.

The packet carrying ``motion_finished`` is never dropped; finishing while the desired state
still moves raises ``ControlException`` like the robot. ``fail_at_cycle`` makes ``readOnce``
raise a ``ControlException`` (a simulated reflex) once that many cycles have run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from qpik.sim import Simulator

DT = 1e-3


class FrankaException(Exception):
    pass


class ControlException(RuntimeError):
    pass


class CommandException(RuntimeError):
    pass


class NetworkException(RuntimeError):
    pass


class InvalidOperationException(RuntimeError):
    pass


class RealtimeConfig(Enum):
    kEnforce = 0
    kIgnore = 1


class ControllerMode(Enum):
    JointImpedance = 0
    CartesianImpedance = 1


class Duration:
    def __init__(self, seconds: float):
        self._seconds = seconds

    def to_sec(self) -> float:
        return self._seconds


class JointPositions:
    def __init__(self, q):
        q = list(q)
        if len(q) != 7:
            raise TypeError(f"JointPositions needs 7 values, got {len(q)}")
        self.q = [float(x) for x in q]
        self.motion_finished = False


@dataclass
class RobotState:
    q: list
    dq: list
    q_d: list
    dq_d: list
    ddq_d: list
    time: Duration


@dataclass
class _RobotSide:
    """Desired state of the last executed cycle, and the record of every cycle."""

    q_d: np.ndarray
    dq_d: np.ndarray = field(default_factory=lambda: np.zeros(7))
    ddq_d: np.ndarray = field(default_factory=lambda: np.zeros(7))
    seen: list = field(default_factory=list)
    extrapolated: list = field(default_factory=list)

    def command(self, q_c: np.ndarray) -> None:
        dq = (q_c - self.q_d) / DT
        self.ddq_d = (dq - self.dq_d) / DT
        self.dq_d, self.q_d = dq, q_c.copy()
        self.seen.append(self.q_d.copy())
        self.extrapolated.append(False)

    def extrapolate(self) -> None:
        self.dq_d = self.dq_d + self.ddq_d * DT
        self.q_d = self.q_d + self.dq_d * DT
        self.seen.append(self.q_d.copy())
        self.extrapolated.append(True)


class FakeFranka:
    """Module-like stand-in for pylibfranka simulating one robot at ``q0`` (see module docstring)."""

    FrankaException = FrankaException
    ControlException = ControlException
    CommandException = CommandException
    NetworkException = NetworkException
    InvalidOperationException = InvalidOperationException
    RealtimeConfig = RealtimeConfig
    ControllerMode = ControllerMode
    Duration = Duration
    JointPositions = JointPositions

    def __init__(self, robot, q0, drop_probability: float = 0.0, max_consecutive_drops: int = 3, seed: int = 0,
                 fail_at_cycle: int | None = None):
        self.robot_model = robot
        self.q0 = np.asarray(q0, dtype=float)
        self.drop_probability = drop_probability
        self.max_consecutive_drops = max_consecutive_drops
        self.fail_at_cycle = fail_at_cycle
        self.rng = np.random.default_rng(seed)
        self.side = _RobotSide(self.q0.copy())
        self.sim = Simulator(robot, self.q0)
        self.finished = False
        self.stopped = False
        self.connections: list[tuple[str, RealtimeConfig]] = []

    def Robot(self, ip: str, realtime_config: RealtimeConfig = RealtimeConfig.kEnforce) -> "FakeRobot":  # noqa: N802
        self.connections.append((ip, realtime_config))
        return FakeRobot(self)

    @property
    def seen(self) -> np.ndarray:
        """The desired positions of every executed cycle (N, 7), extrapolated ones included."""
        return np.array(self.side.seen).reshape(-1, 7)

    @property
    def extrapolated_cycles(self) -> int:
        return int(sum(self.side.extrapolated))

    def run_cycle(self, extrapolate: bool, q_c: np.ndarray | None = None) -> None:
        if extrapolate:
            self.side.extrapolate()
        else:
            self.side.command(q_c)
        self.sim.step(self.side.q_d, self.side.dq_d)

    def state(self) -> RobotState:
        s = self.side
        return RobotState(q=self.sim.q.tolist(), dq=self.sim.dq.tolist(), q_d=s.q_d.tolist(), dq_d=s.dq_d.tolist(),
                          ddq_d=s.ddq_d.tolist(), time=Duration(DT * len(s.seen)))


class FakeRobot:
    def __init__(self, fake: FakeFranka):
        self.fake = fake
        self.control: FakeActiveControl | None = None

    def start_joint_position_control(self, mode: ControllerMode) -> "FakeActiveControl":
        if not isinstance(mode, ControllerMode):
            raise TypeError(f"expected a ControllerMode, got {mode!r}")
        if self.control is not None:
            raise InvalidOperationException("a motion is already running")
        self.control = FakeActiveControl(self.fake)
        return self.control

    def read_once(self) -> RobotState:
        return self.fake.state()

    def stop(self) -> None:
        self.fake.stopped = True


class FakeActiveControl:
    def __init__(self, fake: FakeFranka):
        self.fake = fake
        self.pending: JointPositions | None = None
        self.reads = 0

    def readOnce(self) -> tuple[RobotState, Duration]:  # noqa: N802
        fake = self.fake
        if fake.finished:
            raise InvalidOperationException("the motion has finished")
        if self.reads == 0:
            self.reads = 1
            return fake.state(), Duration(0.0)
        if self.pending is None:
            raise InvalidOperationException("readOnce called twice without writeOnce")
        fake.run_cycle(extrapolate=False, q_c=np.asarray(self.pending.q))
        self.pending = None
        lost = 0
        while lost < fake.max_consecutive_drops and fake.rng.random() < fake.drop_probability:
            fake.run_cycle(extrapolate=True)
            lost += 1
        self.reads += 1
        if fake.fail_at_cycle is not None and len(fake.side.seen) >= fake.fail_at_cycle:
            raise ControlException("libfranka: Move command aborted: motion aborted by reflex! "
                                   "[\"joint_motion_generator_velocity_discontinuity\"] (simulated)")
        return fake.state(), Duration(DT * (1 + lost))

    def writeOnce(self, command: JointPositions) -> None:  # noqa: N802
        if not isinstance(command, JointPositions):
            raise TypeError(f"expected JointPositions, got {command!r}")
        if self.reads == 0 or self.pending is not None:
            raise InvalidOperationException("writeOnce must follow readOnce")
        if command.motion_finished:
            fake = self.fake
            fake.run_cycle(extrapolate=False, q_c=np.asarray(command.q))
            if np.any(fake.side.dq_d != 0) or np.any(fake.side.ddq_d != 0):
                raise ControlException("Motion finished commanded, but the robot is still moving!")
            fake.finished = True
            return
        self.pending = command
