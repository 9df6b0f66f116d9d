"""The C dual active-set QP solver ``ocp/mpc/c/dualqp.c`` against independent oracles.

Oracles: (1) a planted optimum z* (the QP is built around z* and multipliers > 0, so z* is known
exactly and unique by strict convexity); (2) the KKT conditions evaluated here from H (never
given to the solver, which sees only J0 with H^{-1} = J0 J0') and the returned z, lam; (3) CasADi
``qrqp`` on the same QP written in conic form.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from ocp.mpc.dualqp import CFLAGS, SOURCE, DualQP, build_library
from ocp.testing.qp_problems import PLANTED, QP, free_qp, inverse_factor, random_qp, random_spd, solve_qrqp

TOL = 1e-9


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return build_library(tmp_path_factory.mktemp("dualqp"))


def run(qp: QP, lib, **kw):
    solver, val = DualQP.from_dense(qp.A, qp.slack, library=lib)
    return solver.solve(qp.J0, qp.g, val, qp.lo, qp.hi, **kw)


def check_kkt(qp: QP, z: np.ndarray, lam: np.ndarray, tol: float = 1e-9) -> None:
    """Stationarity H z + g - sum_i (lam_i a_i + |lam_i| e_sigma(i)) = 0, primal feasibility,
    dual sign (lam_i > 0 only on a finite lower side, < 0 on a finite upper side) and
    complementarity, all relative to the problem's scale."""
    H, A, slack = qp.H, qp.A, qp.slack
    grad = H @ z + qp.g
    res = grad - A.T @ lam
    for i in np.flatnonzero((slack >= 0) & (lam != 0)):
        res[slack[i]] -= abs(lam[i])
    scale = 1.0 + np.abs(H @ z).max() + np.abs(qp.g).max()
    assert np.abs(res).max() <= tol * scale, f"stationarity residual {np.abs(res).max():.3e}"
    s = np.where(slack >= 0, z[np.maximum(slack, 0)], 0.0)
    az = A @ z
    zs = 1.0 + np.abs(z).max()
    lower_gap = az + s - qp.lo  # >= 0
    upper_gap = qp.hi + s - az  # >= 0
    assert np.all(lower_gap >= -tol * zs * (1 + np.abs(A).sum(axis=1)))
    assert np.all(upper_gap >= -tol * zs * (1 + np.abs(A).sum(axis=1)))
    assert np.all(np.isfinite(qp.lo[lam > 0])) and np.all(np.isfinite(qp.hi[lam < 0]))
    lscale = 1.0 + np.abs(lam).max()
    comp = np.zeros_like(lam)
    comp[lam > 0] = lam[lam > 0] * lower_gap[lam > 0]
    comp[lam < 0] = -lam[lam < 0] * upper_gap[lam < 0]
    assert np.abs(comp).max() <= tol * zs * lscale * 10, f"complementarity {np.abs(comp).max():.3e}"


def assert_planted(qp: QP, res) -> None:
    assert res.status == 0, res.message
    err = np.abs(res.z - qp.z_star).max() / (1.0 + np.abs(qp.z_star).max())
    assert err < 1e-9, f"z differs from the planted optimum by {err:.3e}"
    check_kkt(qp, res.z, res.lam)
    cost = 0.5 * res.z @ qp.H @ res.z + qp.g @ res.z
    assert abs(res.cost - cost) <= 1e-9 * (1.0 + abs(cost))




@pytest.mark.parametrize("name", list(PLANTED))
@pytest.mark.parametrize("seed", [0, 1])
def test_planted_optimum_and_kkt(lib, name, seed):
    qp = random_qp(seed=seed, **PLANTED[name])
    assert_planted(qp, run(qp, lib))


QRQP = {
    "small": dict(nv=15, m=40, n_active=5),
    "slack": dict(nv=50, m=180, n_active=10, n_slack=8),
    "medium": dict(nv=100, m=400, n_active=15, n_slack=10),
}


@pytest.mark.parametrize("name", list(QRQP))
def test_same_solution_as_qrqp(lib, name):
    qp = random_qp(seed=3, z_scale=0.1, gap=(0.5, 2.0), **QRQP[name])
    res = run(qp, lib)
    assert res.status == 0, res.message
    z_ref, _ = solve_qrqp(qp)
    assert np.abs(res.z - z_ref).max() <= 1e-8 * (1.0 + np.abs(z_ref).max())
    check_kkt(qp, res.z, res.lam)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_unplanted_qp_satisfies_kkt_and_matches_qrqp(lib, seed):
    qp = free_qp(40, 120, seed, g_scale=1.0)
    res = run(qp, lib)
    assert res.status == 0, res.message
    assert np.count_nonzero(res.lam) > 0  # the test exercises active rows
    check_kkt(qp, res.z, res.lam)
    z_ref, _ = solve_qrqp(qp)
    assert np.abs(res.z - z_ref).max() <= 1e-8 * (1.0 + np.abs(z_ref).max())


def test_values_change_with_fixed_sparsity(lib):
    """One solver object (fixed CCS pattern) reused with new row values, bounds and g; the new
    bounds are drawn around a new point z1 (so the QP stays feasible) and g is random."""
    qp0 = random_qp(30, 90, seed=5, n_active=8, n_slack=4)
    solver, _ = DualQP.from_dense(qp0.A, qp0.slack, library=lib)
    rng = np.random.default_rng(7)
    mask = qp0.A != 0
    for _ in range(3):
        A = np.where(mask, rng.standard_normal(qp0.A.shape), 0.0)
        z1 = rng.standard_normal(30)
        z1[26:] = 0.0  # the slacks
        lo = np.where(np.isfinite(qp0.lo), A @ z1 - rng.uniform(0.1, 1.0, len(qp0.lo)), -np.inf)
        hi = np.where(np.isfinite(qp0.hi), A @ z1 + rng.uniform(0.1, 1.0, len(qp0.lo)), np.inf)
        qp = QP(qp0.H, qp0.J0, 3.0 * rng.standard_normal(30), A, lo, hi, qp0.slack)
        res = solver.solve(qp.J0, qp.g, A[mask], qp.lo, qp.hi)
        assert res.status == 0, res.message
        assert np.count_nonzero(res.lam) > 0
        check_kkt(qp, res.z, res.lam)


def _box_qp(nv, A, lo, hi, slack=None, seed=0):
    rng = np.random.default_rng(seed)
    H = random_spd(nv, rng, cond=10.0)
    m = len(lo)
    return QP(H, inverse_factor(H), rng.standard_normal(nv), np.asarray(A, float), np.asarray(lo, float),
              np.asarray(hi, float), -np.ones(m, dtype=int) if slack is None else np.asarray(slack))


@pytest.mark.parametrize("case", ["crossed_bounds", "contradicting_rows", "sum_too_large", "zero_row"])
def test_infeasible_is_status_1(lib, case):
    inf = np.inf
    A, lo, hi = {
        "crossed_bounds": ([[1.0, 1.0, 0.0]], [1.0], [0.0]),
        "contradicting_rows": ([[1.0, -1.0, 0.0], [-2.0, 2.0, 0.0]], [1.0, 0.0], [inf, inf]),
        "sum_too_large": ([[1.0, 1.0, 1.0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [4, -inf, -inf, -inf],
                          [inf, 1, 1, 1]),
        "zero_row": ([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [0.5, -1.0], [inf, 1.0]),
    }[case]
    res = run(_box_qp(3, A, lo, hi), lib)
    assert res.status == 1, res.message


def test_soft_rows_make_the_infeasible_problem_feasible(lib):
    """The 'sum_too_large' rows softened by one shared slack z[3] >= 0 penalised by g_3 = 10."""
    inf = np.inf
    A = [[1.0, 1.0, 1.0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    qp = _box_qp(4, A, [4, -inf, -inf, -inf, 0], [inf, 1, 1, 1, inf], slack=[3, -1, -1, -1, -1])
    qp.g[3] = 10.0
    res = run(qp, lib)
    assert res.status == 0, res.message
    assert res.z[3] > 0.5  # the slack is needed: the sum can reach at most 3 < 4
    check_kkt(qp, res.z, res.lam)
    z_ref, _ = solve_qrqp(qp)
    assert np.abs(res.z - z_ref).max() <= 1e-8 * (1.0 + np.abs(z_ref).max())


def test_max_iter_is_status_2(lib):
    qp = random_qp(40, 100, seed=2, n_active=30)
    res = run(qp, lib, max_iter=3)
    assert res.status == 2 and res.iterations == 3


def test_bad_input_is_status_3(lib):
    qp = random_qp(10, 20, seed=0, n_active=3)
    solver, val = DualQP.from_dense(qp.A, qp.slack, library=lib)
    g = qp.g.copy()
    g[4] = np.nan
    assert solver.solve(qp.J0, g, val, qp.lo, qp.hi).status == 3
    bad = val.copy()
    bad[0] = np.nan
    assert solver.solve(qp.J0, qp.g, bad, qp.lo, qp.hi).status == 3
    J0 = qp.J0.copy()
    J0[1, 2] = np.inf
    assert solver.solve(J0, qp.g, val, qp.lo, qp.hi).status == 3
    lo = qp.lo.copy()
    lo[3] = np.nan
    assert solver.solve(qp.J0, qp.g, val, lo, qp.hi).status == 3
    assert solver.solve(qp.J0, qp.g, val, qp.lo, qp.hi, tol=0.0).status == 3
    bad_slack = DualQP(10, solver.colind, solver.row, np.full(solver.m, 10), library=lib)
    assert bad_slack.solve(qp.J0, qp.g, val, qp.lo, qp.hi).status == 3


def _c_array(name, ctype, a):
    body = ", ".join(f"{float(x):.17g}" if ctype == "double" else str(int(x)) for x in np.ravel(a))
    return f"static const {ctype} {name}[] = {{{body}}};\n"


def test_static_include_build_is_warning_free_and_valgrind_clean(tmp_path, request):
    """A C driver includes dualqp.c with DUALQP_API static (as the controller does), solves a
    planted QP with slack rows on stack memory cold, then warm (prio from the cold lam), then
    with a stop callback counting its calls in C that stops at the third, and prints z, z and
    the stopped solve's iterations; valgrind memcheck must be clean."""
    qp = random_qp(8, 14, seed=4, n_active=4, n_slack=2, soft_fraction=0.5, duplicates=1, dependent=1)
    solver, val = DualQP.from_dense(qp.A, qp.slack)
    nv, m = qp.A.shape[1], qp.A.shape[0]
    big = 1e300
    src = (f'#define DUALQP_API static\n#include "{SOURCE}"\n#include <stdio.h>\n'
           + _c_array("J0", "double", qp.J0.T) + _c_array("g", "double", qp.g)
           + _c_array("colind", "int", solver.colind) + _c_array("row", "int", solver.row)
           + _c_array("val", "double", val)
           + _c_array("lo0", "double", np.where(np.isfinite(qp.lo), qp.lo, -big))
           + _c_array("hi0", "double", np.where(np.isfinite(qp.hi), qp.hi, big))
           + _c_array("slack", "int", qp.slack)
           + f"""
static int stop_after_two(void* ctx) {{
    int* calls = (int*)ctx;
    return ++*calls > 2;
}}
int main(void) {{
    double lo[{m}], hi[{m}], z[{nv}], lam[{m}], cost, w[2 * {nv} * {nv} + 5 * {nv} + 2 + 3 * {m}];
    int iw[{nv} + 1 + {m}], prio[{m}], it, i, st, calls = 0;
    if (dualqp_work_size({nv}, {m}) > (long)(sizeof w / sizeof w[0])) return 10;
    if (dualqp_iwork_size({nv}, {m}) > (long)(sizeof iw / sizeof iw[0])) return 11;
    for (i = 0; i < {m}; ++i) {{
        lo[i] = lo0[i] <= -{big} ? -INFINITY : lo0[i];
        hi[i] = hi0[i] >= {big} ? INFINITY : hi0[i];
    }}
    st = dualqp_solve({nv}, {m}, J0, g, colind, row, val, lo, hi, slack, 100, 1e-9,
                      0, 0, 0, z, lam, &it, &cost, w, iw);
    printf("%d\\n", st);
    for (i = 0; i < {nv}; ++i) printf("%.17g\\n", z[i]);
    for (i = 0; i < {m}; ++i) prio[i] = lam[i] > 0 ? 1 : (lam[i] < 0 ? -1 : 0);
    st = dualqp_solve({nv}, {m}, J0, g, colind, row, val, lo, hi, slack, 100, 1e-9,
                      prio, 0, 0, z, lam, &it, &cost, w, iw);
    printf("%d\\n", st);
    for (i = 0; i < {nv}; ++i) printf("%.17g\\n", z[i]);
    st = dualqp_solve({nv}, {m}, J0, g, colind, row, val, lo, hi, slack, 100, 1e-9,
                      0, stop_after_two, &calls, z, lam, &it, &cost, w, iw);
    printf("%d %d %d\\n", st, it, calls);
    return 0;
}}
""")
    (tmp_path / "driver.c").write_text(src)
    exe = tmp_path / "driver"
    flags = list(CFLAGS)
    out = subprocess.run(["cc", *flags, "-g", "-o", str(exe), str(tmp_path / "driver.c"), "-lm"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    run_ = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run_.returncode == 0
    vals = [float(x) for x in run_.stdout.split()]
    cold, warm, stopped = vals[:nv + 1], vals[nv + 1:2 * nv + 2], vals[2 * nv + 2:]
    for st, *z in (cold, warm):
        assert st == 0
        assert np.abs(np.array(z) - qp.z_star).max() < 1e-9 * (1 + np.abs(qp.z_star).max())
    assert stopped == [4, 2, 3]  # two iterations ran, the third check stopped the solve
    valgrind = request.getfixturevalue("valgrind")  # skipped (or failed in CI) without it
    vg = subprocess.run([valgrind, "--error-exitcode=9", "--leak-check=full", "--track-origins=yes",
                         str(exe)], capture_output=True, text=True)
    assert vg.returncode == 0, vg.stderr[-3000:]
    assert "ERROR SUMMARY: 0 errors" in vg.stderr


def test_soft_equality_with_both_sides_active(lib):
    """A soft equality z0 + z1 = 1 (slack z2 >= 0, heavy penalty): at the optimum s = 0 and both
    sides and s >= 0 are active (three dependent normals). z matches qrqp; stationarity holds in
    every component but the slack's, whose term lam alone cannot express (documented)."""
    inf = np.inf
    A = [[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    qp = _box_qp(3, A, [1.0, 0.0], [1.0, inf], slack=[2, -1])
    qp.g[:] = [-5.0, -3.0, 100.0]
    res = run(qp, lib)
    assert res.status == 0, res.message
    z_ref, _ = solve_qrqp(qp)
    assert np.abs(res.z - z_ref).max() <= 1e-8 * (1.0 + np.abs(z_ref).max())
    assert abs(res.z[2]) < 1e-12 and abs(res.z[0] + res.z[1] - 1.0) < 1e-12
    r = qp.H @ res.z + qp.g - qp.A.T @ res.lam
    assert np.abs(r[:2]).max() < 1e-9 * (1.0 + np.abs(qp.g).max())


# -- warm start (prio) and the stop callback ----------------------------------------------------
def _sides(lam: np.ndarray) -> np.ndarray:
    return np.sign(lam).astype(np.intc)


@pytest.mark.parametrize("name", list(PLANTED))
@pytest.mark.parametrize("seed", [0, 1])
def test_warm_start_gives_the_cold_solution(lib, name, seed):
    """prio = the true active set (the sides of the cold solution's lam), and a random prio
    (mostly wrong sides): the planted optimum and the cold solution either way."""
    qp = random_qp(seed=seed, **PLANTED[name])
    cold = run(qp, lib)
    warm = run(qp, lib, prio=_sides(cold.lam))
    assert_planted(qp, warm)
    assert np.abs(warm.z - cold.z).max() <= 1e-9 * (1.0 + np.abs(cold.z).max())
    wrong = np.random.default_rng(seed).integers(-1, 2, len(qp.lo)).astype(np.intc)
    assert_planted(qp, run(qp, lib, prio=wrong))


def test_warm_start_from_the_true_active_set_saves_iterations(lib):
    """From the true active set the solver adds its sides first; it drops fewer sides on the way,
    but may still drop some (the order of the adds is by violation, and an intermediate
    equality-constrained minimum can need a side's multiplier to be negative). Over the planted
    QPs (13 kinds x 2 seeds): at least 5 % fewer iterations in total, and not more on the
    MPC-size QPs with few active rows (docs/dualqp.md: in 5 of 260 planted QPs, all with many
    active or equality rows, the warm start took more, by at most 6)."""
    cold_total = warm_total = 0
    for name, kw in PLANTED.items():
        for seed in (0, 1):
            qp = random_qp(seed=seed, **kw)
            cold = run(qp, lib)
            warm = run(qp, lib, prio=_sides(cold.lam))
            cold_total += cold.iterations
            warm_total += warm.iterations
            if name == "mpc_size":
                assert warm.iterations <= cold.iterations, (seed, warm.iterations, cold.iterations)
    assert warm_total < 0.95 * cold_total, (warm_total, cold_total)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warm_start_on_unplanted_qps_matches_qrqp(lib, seed):
    """A QP without a planted solution (qrqp the oracle), warm started from the active set of a
    neighbouring QP (the gradient perturbed by 20 %): qrqp's z, and the KKT conditions."""
    qp = free_qp(40, 120, seed, g_scale=1.0)
    rng = np.random.default_rng(seed + 10)
    near = QP(qp.H, qp.J0, qp.g * (1 + 0.2 * rng.standard_normal(len(qp.g))), qp.A, qp.lo, qp.hi,
              qp.slack)
    prio = _sides(run(near, lib).lam)
    res = run(qp, lib, prio=prio)
    assert res.status == 0, res.message
    assert np.count_nonzero(prio) > 0
    check_kkt(qp, res.z, res.lam)
    z_ref, _ = solve_qrqp(qp)
    assert np.abs(res.z - z_ref).max() <= 1e-8 * (1.0 + np.abs(z_ref).max())


def test_stop_callback_ends_the_solve_with_status_4(lib):
    qp = random_qp(40, 100, seed=2, n_active=30)
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 5

    res = run(qp, lib, stop=stop)
    assert res.status == 4 and res.message == "stopped by the caller"
    assert res.iterations == 5 and len(calls) == 6
    done = run(qp, lib, stop=lambda: False)  # a callback that never stops changes nothing
    assert_planted(qp, done)
    assert done.iterations == run(qp, lib).iterations


def test_bad_prio_is_rejected(lib):
    qp = random_qp(10, 20, seed=0, n_active=3)
    prio = np.zeros(len(qp.lo), dtype=np.intc)
    prio[3] = 2
    assert run(qp, lib, prio=prio).status == 3
    with pytest.raises(ValueError, match="prio must have shape"):
        run(qp, lib, prio=prio[:-1])
