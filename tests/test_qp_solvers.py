"""The C QP solver ``ocp/mpc/c/dualqp.c`` on QPs the Panda MPC really solved, against DAQP and
quadprog (independent solvers, from PyPI) and the KKT conditions evaluated here.

The QPs (``tests/data/panda_mpc_qps.npz``) are captured from the closed loop of
``benchmarks/qp_solvers.py`` (``python -m benchmarks.qp_solvers --capture`` rewrites them): the
nominal QPs with the fewest and the most active rows and the three noisy ones (measurement
noise 1e-5 rad, 1e-3 rad/s) with the most, where the active-set methods need hundreds of
iterations. 160 variables (140 scaled snaps, 20 slacks), 720 two-sided rows, cond(H) ~ 1e9.
"""

from __future__ import annotations

from pathlib import Path

import daqp  # the test extra installs daqp and quadprog
import numpy as np
import pytest
import quadprog
from test_dualqp import check_kkt

from ocp.mpc.dualqp import DualQP, preferred_sides
from ocp.mpc.formulation import row_shift
from ocp.testing.condensed_qp import CondensedQP, load_qps, one_sided, relative_difference
from ocp.testing.qp_problems import QP

TOL = 1e-9  # dualqp's and DAQP's primal tolerance (distance of z to a violated row)
AGREE = 1e-8

QPS, LABELS, FLAGS = load_qps(Path(__file__).parent / "data" / "panda_mpc_qps.npz")
#: the QPs on which DAQP converges to the solution (on the hardest one DAQP reports infeasible)
DAQP_QPS = [i for i in range(len(QPS)) if FLAGS["daqp_reference"][i]]


@pytest.fixture(scope="module")
def solutions():
    solver = DualQP(QPS[0].nz, QPS[0].colind, QPS[0].row, QPS[0].slack)
    out = []
    for qp, label in zip(QPS, LABELS):
        res = solver.solve(qp.J0, qp.g, qp.val, qp.lo, qp.hi, max_iter=100000, tol=TOL)
        assert res.status == 0, f"{label}: {res.message}"
        out.append(res)
    return out


def test_the_stored_qps_include_hard_ones(solutions):
    active = [int(np.sum(r.lam != 0)) for r in solutions]
    assert len(QPS) == 5 and max(active) > 100, active
    assert max(active[i] for i in DAQP_QPS) > 100, "no hard QP is checked against DAQP"
    assert max(r.iterations for r in solutions) > 200  # beyond the controller's iteration cap


def _dense(qp: CondensedQP) -> QP:
    return QP(qp.H, qp.J0, qp.g, qp.dense_rows(), qp.lo, qp.hi, qp.slack)


@pytest.mark.parametrize("i", range(len(QPS)), ids=LABELS)
def test_dualqp_satisfies_the_kkt_conditions(solutions, i):
    res = solutions[i]
    check_kkt(_dense(QPS[i]), res.z, res.lam, tol=1e-8)
    cost = 0.5 * res.z @ QPS[i].H @ res.z + QPS[i].g @ res.z
    assert abs(res.cost - cost) <= 1e-9 * (1.0 + abs(cost))


@pytest.mark.parametrize("i", DAQP_QPS, ids=[LABELS[i] for i in DAQP_QPS])
def test_dualqp_equals_daqp(solutions, i):
    qp = QPS[i]
    C, lower, upper = one_sided(qp)
    x, _, flag, info = daqp.solve(np.ascontiguousarray(qp.H), qp.g, np.ascontiguousarray(C), upper, lower,
                                  np.zeros(len(lower), dtype=np.int32), primal_tol=TOL, dual_tol=1e-12,
                                  iter_limit=100000)
    assert flag == 1, f"DAQP exit flag {flag}"
    diff = relative_difference(solutions[i].z, np.asarray(x))
    assert diff <= AGREE, f"{LABELS[i]}: dualqp and DAQP differ by {diff:.2e} (relative)"


@pytest.mark.parametrize("i", range(len(QPS)), ids=LABELS)
def test_dualqp_equals_quadprog(solutions, i):
    qp = QPS[i]
    C, lower, upper = one_sided(qp)
    lo_f, hi_f = np.isfinite(lower), np.isfinite(upper)
    Cq = np.ascontiguousarray(np.vstack([C[lo_f], -C[hi_f]]).T)
    b = np.concatenate([lower[lo_f], -upper[hi_f]])
    x = quadprog.solve_qp(np.ascontiguousarray(qp.H), -qp.g, Cq, b, 0)[0]  # H itself, not J0
    diff = relative_difference(solutions[i].z, x)
    assert diff <= AGREE, f"{LABELS[i]}: dualqp and quadprog differ by {diff:.2e} (relative)"


@pytest.mark.parametrize("i", range(len(QPS)), ids=LABELS)
def test_warm_start_gives_the_same_solution(solutions, i):
    """Warm started from its own active set (the true one): the same z, in at most the cold
    iterations; from the active set of another captured QP shifted by one stage as the
    controller does (TrackingMPC.row_shift): the same z."""
    qp, cold = QPS[i], solutions[i]
    solver = DualQP(qp.nz, qp.colind, qp.row, qp.slack)
    warm = solver.solve(qp.J0, qp.g, qp.val, qp.lo, qp.hi, max_iter=100000, tol=TOL,
                        prio=np.sign(cold.lam).astype(np.intc))
    assert warm.status == 0, warm.message
    # the paths differ (the hardest stored QP: 304 iterations warm, 1002 cold), and so does
    # their rounding on these ill-conditioned QPs (cost ~1e12): 1e-8 of the largest |z|
    assert relative_difference(warm.z, cold.z) <= 1e-8
    assert warm.iterations <= cold.iterations, (warm.iterations, cold.iterations)
    n, horizon = 7, 20
    shift = row_shift(n, horizon, (qp.m - n * horizon - horizon) // horizon)
    prio = preferred_sides(solutions[i - 1].lam, shift)
    other = solver.solve(qp.J0, qp.g, qp.val, qp.lo, qp.hi, max_iter=100000, tol=TOL, prio=prio)
    assert other.status == 0, other.message
    assert relative_difference(other.z, cold.z) <= 1e-8
