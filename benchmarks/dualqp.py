"""Benchmark: the C dual active-set QP solver (``ocp/mpc/c/dualqp.c``) against CasADi ``qrqp``.

Random QPs of the embedded MPC's size (nv = 160 variables, m = 700 sparse two-sided rows, a few
of them active at the solution). Both solvers get the same QP; each QP's solutions are compared
before any time is recorded. The C solver is timed through ctypes (a few us of call overhead are
included), qrqp through its CasADi Function call.

    python -m benchmarks.dualqp

writes ``benchmarks/results/dualqp.json``. The problems and the oracle are those of
``tests/test_dualqp.py``, from :mod:`ocp.testing.qp_problems`.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.dualqp")

import argparse
import json
import time
from functools import partial
from pathlib import Path

import casadi as ca
import numpy as np

from ocp.mpc.dualqp import DualQP
from ocp.testing.qp_problems import QP, qrqp_rows, qrqp_solver, random_qp

RESULTS = Path(__file__).resolve().parent / "results" / "dualqp.json"


def _median_us(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def bench_one(qp: QP, repeats: int) -> dict:
    """Solve ``qp`` with both solvers, check they agree, then time each (median us per solve)."""
    solver, val = DualQP.from_dense(qp.A, qp.slack)
    res = solver.solve(qp.J0, qp.g, val, qp.lo, qp.hi)
    if res.status != 0:
        raise RuntimeError(f"dualqp: {res.message}")
    C, lba, uba = qrqp_rows(qp)
    S = qrqp_solver(qp, C)
    args = {"h": ca.sparsify(ca.DM(qp.H)), "g": ca.DM(qp.g), "a": ca.sparsify(ca.DM(C)),
            "lba": ca.DM(lba), "uba": ca.DM(uba)}
    z_qr = np.array(S(**args)["x"]).ravel()
    st = S.stats()
    err = float(np.max(np.abs(res.z - z_qr)) / max(1.0, np.max(np.abs(z_qr))))
    if not st["success"] or err > 1e-6:
        raise RuntimeError(f"solutions differ (qrqp {st['return_status']}, rel. error {err:.2e})")
    t_c = _median_us(partial(solver.solve, qp.J0, qp.g, val, qp.lo, qp.hi), repeats)
    t_q = _median_us(partial(S, **args), max(3, repeats // 10))
    return {"nv": qp.A.shape[1], "m": qp.A.shape[0], "n_active": int(np.sum(res.lam != 0)),
            "dualqp_us": t_c, "qrqp_us": t_q, "ratio_qrqp_over_dualqp": t_q / t_c,
            "dualqp_iterations": res.iterations, "qrqp_iterations": int(st["iter_count"]),
            "max_rel_diff_z": err}


def main(n_problems: int = 5, nv: int = 160, m: int = 700, n_active: int = 8, repeats: int = 50) -> dict:
    """MPC-size QPs: 20 of the 160 variables are slacks of 30 % of the rows, z = 0 feasible."""
    rows = []
    for seed in range(n_problems):
        qp = random_qp(nv, m, seed, n_active=n_active, n_slack=20, soft_fraction=0.3, z_scale=0.1,
                       gap=(0.5, 2.0))
        rows.append({"seed": seed, **bench_one(qp, repeats)})
    header = ("seed", "active", "dualqp us", "qrqp us", "ratio", "it C", "it qrqp")
    print("{:>4} {:>6} {:>10} {:>10} {:>7} {:>5} {:>7}".format(*header))
    for r in rows:
        print(f"{r['seed']:4d} {r['n_active']:6d} {r['dualqp_us']:10.1f} {r['qrqp_us']:10.1f} "
              f"{r['ratio_qrqp_over_dualqp']:7.1f} {r['dualqp_iterations']:5d} {r['qrqp_iterations']:7d}")
    summary = {"problems": rows,
               "median_dualqp_us": float(np.median([r["dualqp_us"] for r in rows])),
               "median_qrqp_us": float(np.median([r["qrqp_us"] for r in rows])),
               "note": "C solver timed through ctypes (call overhead included); qrqp through its CasADi "
                       "Function call; medians over repeated solves of the same QP, cold start"}
    summary["median_ratio"] = summary["median_qrqp_us"] / summary["median_dualqp_us"]
    print(f"median: dualqp {summary['median_dualqp_us']:.1f} us, qrqp {summary['median_qrqp_us']:.1f} us, "
          f"ratio {summary['median_ratio']:.1f}")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


if __name__ == "__main__":
    # no options: the parser gives --help and refuses unknown arguments instead of running
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    main()
