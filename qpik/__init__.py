"""qpik: Cartesian targets to joint commands that a Franka Panda / FR3 always accepts."""

from qpik.check import Report, check_trajectory
from qpik.errors import ConfigError, InvalidTarget, QpikError, TrajectoryFileError
from qpik.geometry import validate_pose
from qpik.robot import Robot
from qpik.stream import Command, Status, StreamingIK

__all__ = ["Robot", "StreamingIK", "Command", "Status", "check_trajectory", "Report", "optimize_path", "OfflineResult",
           "validate_pose", "InvalidTarget", "ConfigError", "QpikError", "TrajectoryFileError"]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in ("optimize_path", "OfflineResult"):  # CasADi is imported only when the offline optimiser is used
        import qpik.offline

        return getattr(qpik.offline, name)
    raise AttributeError(f"module 'qpik' has no attribute {name!r}")
