"""The SEA-bound Panda task (the main example's) with its defaults: fatrop converges, to the
T that IPOPT finds, with the motor-side rows active; refined, within the refinement's
objective gap of it and within its limits on the continuous motion (Pinocchio)."""

from __future__ import annotations

import numpy as np
import pytest

from ocp import backends, nlp, panda, pinocchio_check
from ocp.backends import WARM_MULTIPLIER_FLOOR
from ocp.problem import REFINE_GAP, REFINE_TRIGGER


@pytest.mark.filterwarnings("ignore::ocp.compiled.CompileWarning")
def test_fatrop_solves_the_sea_bound_panda_task_like_ipopt():
    plans = {}
    for solver in ("default", "ipopt"):
        kwargs = {} if solver == "default" else {"solver": solver}
        # the virtual machine: no compile in the test (the same plan, slower)
        problem = panda.min_time_problem(N=10, compile=False, **kwargs)
        plans[problem.solver] = problem.solve(refine=False)
        if problem.solver == "fatrop":
            refined = problem.solve()
    fatrop, ipopt = plans["fatrop"], plans["ipopt"]
    assert fatrop.success and ipopt.success
    assert fatrop.T == pytest.approx(ipopt.T, rel=1e-6)
    # the refinement only tightens: its T is bounded below by the plan at the points, and
    # its early-stopped re-solves stay within the objective gap above it
    points = pinocchio_check.relative_violations(fatrop)
    if max(points.values()) > REFINE_TRIGGER:
        assert refined.refinements >= 1, points
    assert fatrop.T * (1 - 1e-9) <= refined.T <= fatrop.T * (1 + REFINE_GAP)
    # and every limit holds on the continuous motion (20x finer grid, Pinocchio)
    report = pinocchio_check.relative_violations(refined)
    assert max(report.values()) <= 1e-3, report
    # the motor side decides: the motor velocity or torque reaches its limit on the motion (on
    # a 20x finer grid: the plan's nodes may sit a little inside the bound)
    t = np.linspace(0.0, fatrop.T, 20 * 10 + 1)
    usage = max(np.max(np.abs(fatrop.evaluate(t)[name]) / fatrop.limits[name][1])
                for name in ("dtheta", "u"))
    assert usage > 0.99


@pytest.mark.filterwarnings("ignore::ocp.compiled.CompileWarning")
def test_fatrop_re_solves_start_at_the_previous_multipliers():
    """fatrop re-solved from its optimum with every inequality row's bounds 1 % tighter (as
    the refinement tightens them): with the rows scaled by the optimum's multipliers
    (ocp.nlp.row_scaled: fatrop's start multiplier 1 stands for them) it reaches the same
    objective in fewer iterations than from its own start, where every multiplier is 1."""
    problem = panda.min_time_problem(N=20, compile=False)
    problem._build()
    bounds = {"lbx": problem._lbx, "ubx": problem._ubx}
    x0 = np.clip(problem._initial_point(problem.ruckig_guess()), problem._lbx, problem._ubx)
    first = problem._solver(x0=x0, lbg=problem._lbg, ubg=problem._ubg, **bounds)
    assert problem._solver.stats()["success"]
    # the re-solves' NLP (its rows scaled by p) at the first solve's tolerance, so that the
    # two starts reach the same objective
    solver = backends.nlp_solver("fatrop", *problem._nlp_args)
    inequality = ~problem._equality
    lbg, ubg = problem._lbg.copy(), problem._ubg.copy()
    lbg[inequality] *= 0.99
    ubg[inequality] *= 0.99
    p = nlp.warm_row_scale(first["lam_g"].full(), problem._equality, WARM_MULTIPLIER_FLOOR)
    assert np.all(p[problem._equality] == 0.0) and np.any(p != 0.0)
    runs = {}
    for label, scale in (("own start", np.zeros_like(p)), ("multipliers", p)):
        c = np.exp(scale)
        result = solver(x0=first["x"], p=scale, lbg=c * lbg, ubg=c * ubg, **bounds)
        assert solver.stats()["success"], label
        runs[label] = (solver.stats()["iter_count"], float(result["f"]))
    assert runs["multipliers"][1] == pytest.approx(runs["own start"][1], rel=1e-8)
    assert runs["multipliers"][1] > float(first["f"])  # tighter bounds: a longer motion
    assert runs["multipliers"][0] < runs["own start"][0], runs
