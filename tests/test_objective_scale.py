"""fatrop's objective scale (ocp.objective_scale): the same plan as IPOPT's, the plan's
objective unscaled, bad values rejected; the solver's default guess."""

from __future__ import annotations

import numpy as np
import pytest

import ocp
from ocp.objective_scale import AUTO, barrier_scale, objective_scale
from ocp.problem import DEFAULT_GUESS, DEFAULT_SOLVER_OPTIONS

from pendulum_setup import LIMITS


@pytest.mark.parametrize("value", [0.0, -2.0, float("inf"), float("nan"), "big", None])
def test_bad_objective_scale_is_rejected(value):
    with pytest.raises(ValueError, match="objective_scale"):
        objective_scale(value)


def test_the_automatic_scale_follows_the_rows_and_the_objective(pendulum, tmp_path):
    """"auto": the barrier's weight at the start (rows x mu_init) is a fixed share of the
    objective, so twice the rows double the scale; the tolerance follows the scale."""
    robot, sea = pendulum
    assert DEFAULT_SOLVER_OPTIONS["fatrop"]["objective_scale"] == AUTO
    scales = {}
    for N in (10, 20):
        problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=N, solver="fatrop",
                                   inner_points=1, cache_dir=tmp_path, **LIMITS)
        problem._build()
        rows = int((problem._lbg < problem._ubg).sum()
                   + ((problem._lbx < problem._ubx) & np.isfinite(problem._ubx)).sum())
        scales[N] = problem._objective_scale, rows, problem.ruckig_guess().T
    (c10, m10, T10), (c20, m20, T20) = scales[10], scales[20]
    assert c10 > 1
    assert c20 / c10 == pytest.approx((m20 / m10) * (T10 / T20), rel=1e-9)
    assert barrier_scale(10, 1e-4, 0.0) == 1.0 and barrier_scale(1, 1e-9, 1.0) == 1.0


def test_fatrop_with_and_without_the_scale_reaches_ipopts_plan(pendulum, tmp_path):
    robot, sea = pendulum
    plans = {}
    for solver, options in (("ipopt", {}), ("fatrop", {}), ("fatrop", {"objective_scale": 1.0,
                                                                        "fatrop.tol": 1e-9})):
        problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=20, solver=solver,
                                   solver_options=options, inner_points=1, cache_dir=tmp_path,
                                   **LIMITS)
        sol = problem.solve()
        assert sol.success, (solver, options, sol.status)
        # the plan's objective is T whatever the NLP's scale
        assert sol.objective == pytest.approx(sol.T, rel=1e-12)
        plans[solver, problem._objective_scale] = sol
    reference = plans["ipopt", 1.0]
    for key, sol in plans.items():
        assert sol.T == pytest.approx(reference.T, rel=1e-6), key


def test_the_default_guess_is_the_solvers(pendulum, tmp_path):
    robot, sea = pendulum
    assert DEFAULT_GUESS == {"ipopt": "linear", "fatrop": "ruckig"}
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=12, solver="fatrop",
                               cache_dir=tmp_path, **LIMITS)
    default, ruckig = problem.solve(), problem.solve("ruckig")
    assert default.iterations == ruckig.iterations and default.T == ruckig.T
    linear = problem.solve("linear")
    assert linear.T == pytest.approx(default.T, rel=1e-6)


def test_objective_scale_of_the_problem_is_checked(pendulum, tmp_path):
    robot, sea = pendulum
    for bad in (0.0, -1.0, float("nan"), "big"):  # refused when the problem is made
        with pytest.raises(ValueError, match="objective_scale must be a positive number or 'auto'"):
            ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=6, cache_dir=tmp_path,
                             solver_options={"objective_scale": bad}, **LIMITS)
