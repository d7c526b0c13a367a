"""qpik: Cartesian targets to joint commands that a Franka Panda / FR3 always accepts."""

from qpik.errors import ConfigError, InvalidTarget, QpikError, TrajectoryFileError
from qpik.geometry import validate_pose
from qpik.robot import Robot

__all__ = ["Robot", "validate_pose", "InvalidTarget", "ConfigError", "QpikError", "TrajectoryFileError"]
__version__ = "0.1.0"
