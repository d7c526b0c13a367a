"""qpik: Cartesian targets to joint commands that a Franka Panda / FR3 always accepts."""

from qpik.kernel_cache import refresh_stale_kernels

refresh_stale_kernels()  # before any compiled kernel is loaded from numba's disk cache

from qpik.check import Report, check_trajectory  # noqa: E402
from qpik.errors import ConfigError, InvalidTarget, QpikError, TrajectoryFileError  # noqa: E402
from qpik.geometry import validate_pose  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.scene import Scene  # noqa: E402
from qpik.stream import Command, Status, StreamingIK  # noqa: E402

__all__ = ["Robot", "Scene", "StreamingIK", "Command", "Status", "check_trajectory", "Report", "optimize_path",
           "OfflineResult", "validate_pose", "InvalidTarget", "ConfigError", "QpikError", "TrajectoryFileError", "view"]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in ("optimize_path", "OfflineResult"):  # CasADi is imported only when the offline optimiser is used
        import qpik.offline

        return getattr(qpik.offline, name)
    if name == "view":  # the browser view (qpik.viewer), imported when used
        from qpik.viewer import view

        return view
    raise AttributeError(f"module 'qpik' has no attribute {name!r}")
