"""The SEA-bound Panda task (the main example's) with its defaults: fatrop converges, to the
T that IPOPT finds, with the motor-side rows active."""

from __future__ import annotations

import numpy as np
import pytest

from ocp import panda


@pytest.mark.filterwarnings("ignore::ocp.compiled.CompileWarning")
def test_fatrop_solves_the_sea_bound_panda_task_like_ipopt():
    plans = {}
    for solver in ("default", "ipopt"):
        kwargs = {} if solver == "default" else {"solver": solver}
        # the virtual machine: no compile in the test (the same plan, slower)
        problem = panda.min_time_problem(N=10, compile=False, **kwargs)
        plans[problem.solver] = problem.solve()
    fatrop, ipopt = plans["fatrop"], plans["ipopt"]
    assert fatrop.success and ipopt.success
    assert fatrop.T == pytest.approx(ipopt.T, rel=1e-6)
    # the motor side decides: the motor velocity or torque reaches its limit on the motion (on
    # a 20x finer grid: the refinement may hold the nodes a little inside the bound)
    t = np.linspace(0.0, fatrop.T, 20 * 10 + 1)
    usage = max(np.max(np.abs(fatrop.evaluate(t)[name]) / fatrop.limits[name][1])
                for name in ("dtheta", "u"))
    assert usage > 0.99
