"""Errors raised by :func:`qpik.offline.optimize_path` at its API boundary (ValueError subclasses)."""

from qpik.errors import QpikError


class PathUnreachable(QpikError, ValueError):
    """The path leaves the arm's workspace (IK fails) or does not start at ``fk(q_start)``."""


class InvalidTiming(QpikError, ValueError):
    """Time stamps missing (fixed mode), not finite, or not strictly increasing."""
