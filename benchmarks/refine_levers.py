"""Benchmark: the re-solves of the adaptive refinement (``Problem.solve``) on the SEA-bound
Panda task, fatrop from the ruckig guess, alternating in one process.

    python -m benchmarks.refine_levers [--N 100] [--rounds 2] [--only LABEL ...]

Every variant runs the whole refined solve (the first solve, then the check on the 20x grid,
the tightening and the re-solves until no bound moves) with one setting changed:

- ``early-stopped``: the default, fatrop's re-solves at a dual tolerance of
  ``ocp.backends.REFINE_TOLERANCE`` of the objective (and the others of ``TOLERANCES``);
- ``accurate``: every re-solve at the first solve's tolerance (the refinement before);
- ``ipopt-warm``: the re-solves in IPOPT, started from fatrop's solution and multipliers
  (``ocp.backends.WARM_OPTIONS``), the same NLP functions;
- ``loose-first``: the first solve stopped at the early-stopped tolerance, the re-solves
  accurate (the overshoot measured on an early plan).

Reported: the iterations of each solve and in all, the re-solves, T and T over the first
accurate solve's (the lower bound of the refined optimum), the worst relative violation on the
20x grid (``Solution.verify(20, relative=True)``), and the solve time (median over the rounds)
against the default's in the same run.

Writes benchmarks/results/ocp_refine.md and .json.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.refine_levers")

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ocp import backends, panda
from ocp.problem import DEFAULT_SOLVER_OPTIONS, MAX_REFINEMENTS, REFINE_GRID

RESULTS = Path(__file__).resolve().parent / "results"
#: the re-solve tolerances (in units of the objective) of the early-stopped variants
TOLERANCES = (1e-2, backends.REFINE_TOLERANCE, 1e-4)


def ipopt_solver(problem) -> ca.Function:
    """IPOPT on the fatrop problem's NLP, with the derivatives fatrop is given (its function
    cache) rearranged for IPOPT, and the warm-start options of the re-solves."""
    nlp, options = problem._nlp_args
    cache = options["cache"]
    V, p = nlp["x"], ca.MX.sym("p", 0)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].shape[0])
    grad_f = ca.Function("nlp_grad_f", [V, p], [nlp["f"], cache["nlp_grad_f"](V, p)],
                         ["x", "p"], ["f", "grad_f_x"])
    H = cache["nlp_hess_l"](V, p, lam_f, lam_g)[1]
    hess = ca.Function("nlp_hess_l", [V, p, lam_f, lam_g], [ca.triu(H)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts = {**DEFAULT_SOLVER_OPTIONS["ipopt"], **backends.WARM_OPTIONS["ipopt"],
            "grad_f": grad_f, "jac_g": cache["nlp_jac_g"], "hess_lag": hess, "no_nlp_grad": True,
            "calc_lam_p": False}
    return ca.nlpsol("ipopt_warm", "ipopt", nlp, opts)


def variants(problem) -> dict:
    """label -> (first solver, re-solve solver) on the built ``problem``."""
    nlp, options = problem._nlp_args
    scale = problem._objective_scale

    def fatrop(tol):
        return backends.nlp_solver("fatrop", nlp, {**options, "fatrop.tol": tol * scale})

    out = {f"early-stopped {tol:g}": (problem._solver, fatrop(tol)) for tol in TOLERANCES}
    out["accurate"] = (problem._solver, problem._solver)
    out["ipopt-warm"] = (problem._solver, ipopt_solver(problem))
    out["loose-first"] = (fatrop(backends.REFINE_TOLERANCE), problem._solver)
    return out


def refined_solve(problem, first, again) -> dict:
    """The refinement loop of ``Problem.solve`` with the solvers ``first`` and ``again``."""
    t0 = time.perf_counter()
    x0 = np.clip(problem._initial_point(problem.ruckig_guess()), problem._lbx, problem._ubx)
    lbg, ubg = problem._lbg.copy(), problem._ubg.copy()
    bounds = {"lbx": problem._lbx, "ubx": problem._ubx, "lbg": lbg, "ubg": ubg}
    result = first(x0=x0, **bounds)
    stats = first.stats()
    iterations = [int(stats["iter_count"])]
    solution = problem._solution(np.asarray(result["x"]).ravel(), stats, 0.0, 0.0)
    while len(iterations) <= MAX_REFINEMENTS and stats["success"] and problem._tighten(solution, lbg, ubg):
        result = again(x0=result["x"], lam_g0=result["lam_g"], lam_x0=result["lam_x"], **bounds)
        stats = again.stats()
        iterations.append(int(stats["iter_count"]))
        solution = problem._solution(np.asarray(result["x"]).ravel(), stats, 0.0, 0.0)
    seconds = time.perf_counter() - t0
    return {"iterations": iterations, "total_iterations": sum(iterations),
            "re_solves": len(iterations) - 1, "success": bool(stats["success"]), "T": solution.T,
            "worst_verify_relative": max(solution.verify(REFINE_GRID, relative=True).values()),
            "seconds": seconds}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--only", nargs="*", default=None, help="labels to run (default: all)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    load_start = os.getloadavg()
    problem = panda.min_time_problem(N=args.N).build()
    cases = {k: v for k, v in variants(problem).items() if not args.only or k in args.only}
    # the plan at the points: the lower bound of every refined T
    T_points = problem.solve(refine=False).T
    runs = {k: [] for k in cases}
    for _ in range(args.rounds):
        for label, (first, again) in cases.items():
            runs[label].append(refined_solve(problem, first, again))
            print(label, json.dumps(runs[label][-1]), flush=True)
    default = f"early-stopped {backends.REFINE_TOLERANCE:g}"
    median = {k: statistics.median(r["seconds"] for r in v) for k, v in runs.items()}
    rows = [{"variant": k, **v[-1], "seconds": median[k], "seconds_rounds": [r["seconds"] for r in v],
             "T_over_points": v[-1]["T"] / T_points,
             "time_vs_default": median[k] / median[default] if default in median else float("nan")}
            for k, v in runs.items()]
    command = f"python -m benchmarks.refine_levers --N {args.N} --rounds {args.rounds}" + (
        f" --only {' '.join(args.only)}" if args.only else "")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"command": command, "casadi": ca.__version__, "load_average_start": load_start,
            "load_average_end": os.getloadavg(), "T_points": T_points}
    (out / "ocp_refine.json").write_text(json.dumps({**meta, "rows": rows}, indent=2) + "\n")
    lines = [f"# The refinement's re-solves: `panda.min_time_problem(N={args.N})`, fatrop, ruckig guess",
             "", f"Command: `{command}`", "",
             f"CasADi {ca.__version__}; load average {load_start[0]:.1f} at the start, "
             f"{os.getloadavg()[0]:.1f} at the end: the times are medians over the rounds, "
             "alternating in one process; compare them as ratios. T at the points (the plan of "
             f"`solve(refine=False)`, the lower bound of every refined T): {T_points:.9f} s.", "",
             "| variant | iterations per solve | in all | re-solves | T [s] | T / T at the points | "
             "worst verify(20), relative | solve s | vs default |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {', '.join(map(str, r['iterations']))} | {r['total_iterations']} | "
                     f"{r['re_solves']} | {r['T']:.9f} | {r['T_over_points']:.6f} | "
                     f"{r['worst_verify_relative']:.1e} | {r['seconds']:.2f} | {r['time_vs_default']:.2f}x |")
    (out / "ocp_refine.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
