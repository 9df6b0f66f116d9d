"""The rockit baseline on CasADi's own fatrop plugin (benchmarks/ocp_baselines.py).

rockit imposes the limits at its integrator grid only (the nodes and the inner points), with
the same chain of integrators (RK4 is exact on it): its task is a relaxation of the planner's,
which bounds the kinematic limits between the points and u on both sides of every node. So
rockit's minimum time is at most the planner's, and close to it.
"""

from __future__ import annotations

import pytest

import ocp
import pga_casadi as pc
from benchmarks.ocp_baselines import rockit_baseline
from ocp.backends import solver_status

from pendulum_setup import GOAL, LIMITS, START

pytestmark = pytest.mark.usefixtures("compiled_cache")


@pytest.fixture(scope="module")
def task(pendulum):
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, START, GOAL, N=8, inner_points=1, solver="fatrop",
                               **LIMITS)
    return problem, pc.inverse_dynamics(robot, order=2)


def test_rockit_fatrop_solves_a_relaxation_of_the_planners_task(task):
    problem, idf = task
    plan = problem.solve(refine=False)
    # fatrop refuses an NLP whose rows it cannot assign to stages: a solve is the check
    rockit_task, T, _ = rockit_baseline(problem, idf, "fatrop", {"record_time": True})
    solution = rockit_task.solve()
    assert solver_status("fatrop", rockit_task._method.opti.stats()) == "Solve_Succeeded"
    T_rockit = float(solution.value(T))
    assert T_rockit <= plan.T * (1 + 1e-6)
    assert T_rockit >= 0.9 * plan.T
    # the same rockit task with IPOPT, an independent solver, finds the same minimum time
    ipopt_task, T_ipopt, _ = rockit_baseline(problem, idf, "ipopt")
    assert float(ipopt_task.solve().value(T_ipopt)) == pytest.approx(T_rockit, rel=1e-6)


def test_rockit_baseline_refuses_what_it_cannot_run(task):
    problem, idf = task
    ipopt_problem = ocp.PointToPoint(problem.robot, problem.sea, START, GOAL, N=8, **LIMITS)
    with pytest.raises(ValueError, match="objective_scale"):
        rockit_baseline(ipopt_problem, idf, "fatrop")
    with pytest.raises(ValueError, match="solver"):
        rockit_baseline(problem, idf, "snopt")
