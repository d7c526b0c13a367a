"""Batch mode: check and optimise whole datasets of trajectories in parallel on Dask distributed.

``check_many(robot, trajectories, ...)`` runs :func:`qpik.check.check_trajectory` and
``optimize_many(robot, paths, ...)`` runs :func:`qpik.optimize_path` over a folder, a glob or
an iterable, on a LocalCluster (default) or an existing Dask cluster, and return a pandas
DataFrame with one row per input (see :mod:`qpik.batch.tasks` for the columns), stored under
``out/`` as it arrives (see :mod:`qpik.batch.store`). Needs the extra ``qpik[batch]``.
"""

from qpik.batch.items import BatchInputError
from qpik.batch.robots import RobotSpec
from qpik.batch.run import check_many, connect, optimize_many

__all__ = ["check_many", "optimize_many", "connect", "RobotSpec", "BatchInputError"]
