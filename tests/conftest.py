"""Shared fixtures: the two robots (loaded once per session) and example-robot-data's Panda URDF."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import pytest

from qpik.robot import Robot


@pytest.fixture(scope="session")
def fr3() -> Robot:
    return Robot.load("fr3")


@pytest.fixture(scope="session")
def panda() -> Robot:
    return Robot.load("panda")


@pytest.fixture(scope="session", params=["fr3", "panda"])
def robot(request) -> Robot:
    """Each of the two robots in turn (tests that must hold for both)."""
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="session")
def panda_urdf() -> Path:
    """panda_description/urdf/panda.urdf of the example-robot-data wheel (installed under the
    cmeel prefix, located through the distribution's file list; its Python module is not importable)."""
    try:
        dist = distribution("example-robot-data")
    except PackageNotFoundError:
        pytest.fail("example-robot-data (a test dependency) is not installed")
    for f in dist.files or []:
        if str(f).endswith("panda_description/urdf/panda.urdf"):
            return Path(dist.locate_file(f))
    pytest.fail("panda.urdf not found in example-robot-data")
