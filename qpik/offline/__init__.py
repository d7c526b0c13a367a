"""Offline whole-path optimisation with CasADi: :func:`optimize_path` → :class:`OfflineResult`."""

from qpik.offline.api import optimize_path
from qpik.offline.errors import InvalidTiming, PathUnreachable
from qpik.offline.result import OfflineResult
from qpik.offline.transcription import Weights

__all__ = ["optimize_path", "OfflineResult", "Weights", "PathUnreachable", "InvalidTiming"]
