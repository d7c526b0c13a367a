"""Exception types raised at qpik's API boundary (never inside the control loop)."""


class QpikError(Exception):
    """Base class of qpik's errors."""


class ConfigError(QpikError, ValueError):
    """A robot config file is missing a key or holds a malformed value."""


class InvalidTarget(QpikError, ValueError):
    """A Cartesian target is not a proper homogeneous transform (shape, finiteness, orthonormality)."""


class TrajectoryFileError(QpikError, ValueError):
    """A trajectory or path file is malformed; the message names the file, line and problem."""
