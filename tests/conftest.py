"""Fixtures of the planner's tests (the shared data is in ``pendulum_setup``)."""

from __future__ import annotations

import os

import pytest

import ocp.compiled
import pga_casadi as pc

from pendulum_setup import pendulum_sea

# the suite builds its libraries at the full flags at once: a quick first build would leave a
# background compiler beside the tests (tests/test_compiled.py turns it on where it is tested)
os.environ.setdefault(ocp.compiled.ENV_QUICK, "0")


@pytest.fixture(scope="module")
def compiled_cache(tmp_path_factory):
    """The compiled functions of a test module go to a fresh directory, not the user's cache
    (use it with ``pytestmark = pytest.mark.usefixtures("compiled_cache")``)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(ocp.compiled.ENV_CACHE, str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def double_pendulum() -> pc.RobotModel:
    """example-robot-data's double pendulum."""
    return pc.RobotModel.from_example_robot_data("double_pendulum")


@pytest.fixture(scope="module")
def pendulum(double_pendulum):
    """``(robot, sea)``: the double pendulum with the drives of :func:`pendulum_sea`."""
    return double_pendulum, pendulum_sea()
