"""Offline whole-path optimisation with CasADi: :func:`optimize_path` → :class:`OfflineResult`."""

from qpik.kernel_cache import OFFLINE_KERNEL_MODULES, refresh_stale_kernels

refresh_stale_kernels(OFFLINE_KERNEL_MODULES)  # before any offline kernel is loaded from numba's cache

from qpik.offline.api import optimize_path  # noqa: E402
from qpik.offline.errors import InvalidTiming, PathUnreachable  # noqa: E402
from qpik.offline.result import OfflineResult  # noqa: E402
from qpik.offline.transcription import Weights  # noqa: E402

__all__ = ["optimize_path", "OfflineResult", "Weights", "PathUnreachable", "InvalidTiming"]
