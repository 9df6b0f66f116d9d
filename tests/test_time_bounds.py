"""Explicit bounds of a free duration, ``T_bounds``, on the elastic double pendulum: a lower
bound above the minimum time is where the minimum-time plan ends, an objective that falls with
T (the jerk integral) runs to the upper bound, and an upper bound below the minimum time makes
the problem infeasible, which the solve says."""

from __future__ import annotations

import pytest

import ocp

from pendulum_setup import GOAL, LIMITS, START


@pytest.fixture(scope="module")
def problem(pendulum):
    robot, sea = pendulum

    def make(**kwargs):
        return ocp.PointToPoint(robot, sea, START, GOAL, N=10, compile=False, **kwargs, **LIMITS)

    return make


@pytest.fixture(scope="module")
def minimum_time(problem):
    return problem().solve().T


def test_a_lower_bound_above_the_minimum_time_is_the_duration(problem, minimum_time):
    sol = problem(T_bounds=(1.25 * minimum_time, 3.0 * minimum_time)).solve()
    assert sol.T == pytest.approx(1.25 * minimum_time, rel=1e-6)


def test_an_objective_that_falls_with_the_duration_takes_the_upper_bound(problem, minimum_time):
    sol = problem(objective="jerk", T_bounds=(minimum_time, 1.5 * minimum_time)).solve()
    assert sol.T == pytest.approx(1.5 * minimum_time, rel=1e-6)


def test_an_upper_bound_below_the_minimum_time_is_infeasible(problem, minimum_time):
    with pytest.raises(ocp.OCPFailed, match="did not find a solution") as err:
        problem(T_bounds=(0.3 * minimum_time, 0.8 * minimum_time)).solve()
    assert "infeasible" in err.value.status.lower()
