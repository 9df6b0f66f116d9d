"""fatrop on the SEA-bound tasks: each setting tried, with what fatrop's iteration log shows.

    python -m benchmarks.fatrop_levers [--only NAME ...] [--max-iter 300] [--out DIR]
    python -m benchmarks.fatrop_levers --spectrum throw 60     # the reduced Hessian at IPOPT's optimum
    python -m benchmarks.fatrop_levers --rockit 50             # rockit + fatrop against the planner

Tasks (``ocp.panda``): ``main`` is :func:`~ocp.panda.min_time_problem` (the main example's),
``throw`` :func:`~ocp.panda.throw_problem`, ``stiffness`` ``min_time_problem(N,
design=("stiffness",))``. Each trial is one unrefined solve (``solve(guess, refine=False)``)
with the planner's fatrop defaults and the trial's overrides; the guess ``"ipopt"`` is IPOPT's
optimum of the same task (solved first, its T is the reference), which tells a failure of the
path from a failure at the optimum. fatrop's iteration log (``fatrop.print_level`` 10) is
captured and summarised: restoration iterations, iterations with a regularised Hessian
(``lg(rg)``), the barrier parameter, primal and dual infeasibility at the end.

Iterations, status and T do not depend on the load; the solve times (seconds, niced runs on
a shared machine) are there to tell minutes from seconds only.

Writes benchmarks/results/fatrop_levers.json (trials merged by name) and .md.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.fatrop_levers")

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import ocp
from ocp import panda
from ocp.guess import Guess

RESULTS = Path(__file__).resolve().parent / "results"
#: the stiffness design of examples/panda_stiffness_design.py: K per group of joints within
#: 0.75 to 3 times the compliant drives' stiffness
STIFFNESS_GROUPS = [[0, 1, 2, 3], [4, 5, 6]]
STIFFNESS_BOUNDS = (0.75 * panda.K_COMPLIANT[[0, 4]], 3.0 * panda.K_COMPLIANT[[0, 4]])
MAKE = {"main": panda.min_time_problem, "throw": panda.throw_problem,
        "stiffness": lambda N, **kw: panda.min_time_problem(
            N, design=("stiffness",), stiffness_bounds=STIFFNESS_BOUNDS,
            stiffness_groups=STIFFNESS_GROUPS, **kw)}
#: fatrop's options of a slow monotone barrier (mu_init 0.1, mu halved, power 1.2)
SLOW_MU = {"fatrop.mu_init": 0.1, "fatrop.bound_push": 0.01, "fatrop.bound_frac": 0.01,
           "fatrop.mu_linear_decrease_factor": 0.5, "fatrop.mu_superlinear_decrease_power": 1.2}
BOUND_PUSH = {"fatrop.bound_push": 0.01, "fatrop.bound_frac": 0.01}

#: name -> (task, N, guess, solver option overrides, what it tests[, problem options])
#: the note of the trials that make each stage block of the Lagrangian Hessian positive
#: definite before fatrop sees it (``ocp.nlp.CONVEXIFY``: CasADi's convexify, eigenvalues
#: clipped), so that its Riccati recursion needs no regularisation of its own
CLIPPED = "each stage block of the Lagrangian Hessian eigen-clipped at 1e-7 (ocp.nlp.CONVEXIFY)"
TRIALS = {
    "main 100 ruckig": ("main", 100, "ruckig", {}, "the defaults, where fatrop converges"),
    "main 100 ruckig, bound push 1e-2": ("main", 100, "ruckig", BOUND_PUSH,
                                         "slacks pushed 1e-2 off their bounds (fatrop's default)"),
    "main 50 ruckig": ("main", 50, "ruckig", {}, "the defaults at N = 50"),
    "main 50 linear": ("main", 50, "linear", {}, "the line at rest at N = 50"),
    "main 50 linear, bound push 1e-2": ("main", 50, "linear", BOUND_PUSH,
                                        "slacks pushed 1e-2 off their bounds (fatrop's default)"),
    "main 200 ruckig": ("main", 200, "ruckig", {}, "the defaults at N = 200"),
    "main 200 ruckig, bound push 1e-2": ("main", 200, "ruckig", BOUND_PUSH, "slacks pushed 1e-2"),
    "main 200 ruckig, slow mu": ("main", 200, "ruckig", SLOW_MU,
                                 "a slow barrier schedule from mu 0.1"),
    "main 200 ruckig, barrier tolerance factor 100": (
        "main", 200, "ruckig", {"fatrop.barrier_tol_factor": 100.0},
        "a barrier problem ends at an error of 100 mu instead of 10 mu"),
    "main 200 from IPOPT": ("main", 200, "ipopt", {}, "fatrop started at IPOPT's optimum"),
    "throw 60 ruckig": ("throw", 60, "ruckig", {}, "the defaults"),
    "throw 60 ruckig, bound push 1e-2": ("throw", 60, "ruckig", BOUND_PUSH,
                                         "slacks pushed 1e-2 off their bounds"),
    "throw 60 ruckig, slow mu": ("throw", 60, "ruckig", SLOW_MU, "a slow barrier schedule"),
    "throw 60 ruckig, bound push 1e-2, acceptable": (
        "throw", 60, "ruckig", {**BOUND_PUSH, "fatrop.tol_acceptable": 1.0, "fatrop.acceptable_iter": 15},
        "fatrop's acceptable termination: 15 iterations with its error below 1 (scaled objective)"),
    "throw 60 from IPOPT": ("throw", 60, "ipopt", {}, "fatrop started at IPOPT's optimum"),
    "throw 60 from IPOPT, mu_init 1e-6": (
        "throw", 60, "ipopt", {"fatrop.mu_init": 1e-6, "objective_scale": 1129.7297},
        "at the optimum with the final barrier parameter (the automatic scale of mu_init 1e-4)"),
    "throw 60 from IPOPT, linsol_increased_accuracy": (
        "throw", 60, "ipopt", {"fatrop.linsol_increased_accuracy": True},
        "fatrop's more accurate Riccati recursion"),
    "throw 60 from IPOPT, linsol_perturbed_mode": (
        "throw", 60, "ipopt", {"fatrop.linsol_perturbed_mode": True},
        "fatrop's perturbed (delta_c) factorisation"),
    "throw 60 from IPOPT, AD derivatives": (
        "throw", 60, "ipopt", {"structured_derivatives": False},
        "CasADi's own derivatives of the expanded NLP instead of the stage-assembled ones"),
    "stiffness 40 ruckig": ("stiffness", 40, "ruckig", {}, "the stiffness design"),
    "throw 60 ruckig, bound push 1e-2, jerk 1e-8": (
        "throw", 60, "ruckig", BOUND_PUSH, "a small jerk term makes the optimum unique",
        {"objective": {"time": 1.0, "jerk": 1e-8}}),
    "throw 60 ruckig, bound push 1e-2, jerk 1e-6": (
        "throw", 60, "ruckig", BOUND_PUSH, "a small jerk term makes the optimum unique",
        {"objective": {"time": 1.0, "jerk": 1e-6}}),
    "main 200 ruckig, jerk 1e-6": ("main", 200, "ruckig", {}, "a small jerk term",
                                   {"objective": {"time": 1.0, "jerk": 1e-6}}),
    "throw 60 ruckig, CasADi's convexify_strategy": (
        "throw", 60, "ruckig", {"convexify_strategy": "eigen-clip", "convexify_margin": 1e-3},
        "the fatrop plugin's own convexification option (eigen-clip at 1e-3)"),
    "main 100 ruckig, stage Hessians eigen-clipped": (
        "main", 100, "ruckig", {}, CLIPPED, {"convexify": {"strategy": "eigen-clip",
                                                           "margin": 1e-7}}),
    "main 200 ruckig, stage Hessians eigen-clipped": (
        "main", 200, "ruckig", {}, CLIPPED, {"convexify": {"strategy": "eigen-clip",
                                                           "margin": 1e-7}}),
    "throw 60 ruckig, stage Hessians eigen-clipped": (
        "throw", 60, "ruckig", {}, CLIPPED, {"convexify": {"strategy": "eigen-clip",
                                                           "margin": 1e-7}}),
    "throw 60 ruckig, stage Hessians eigen-clipped at 1e-3": (
        "throw", 60, "ruckig", {}, CLIPPED.replace("1e-7", "1e-3"),
        {"convexify": {"strategy": "eigen-clip", "margin": 1e-3}}),
}
#: the heading of the hand-written reading of the trials in fatrop_levers.md
FINDINGS = "## What the trials show"
_ROW = re.compile(r"^\s*(\d+)(r?)\s+([-+\d.eE]+)\s+([-+\d.eE]+)\s+(\S+)\s+([-+\d.]+)\s+(\S+)\s+(\S+)")


def summarise_log(text: str) -> dict:
    """What fatrop's iteration log says: restoration and regularised iterations, the last mu,
    primal and dual infeasibility, the largest regularisation."""
    rows = [m.groups() for m in map(_ROW.match, text.splitlines()) if m]
    if not rows:
        return {}
    restoration = sum(1 for r in rows if r[1] == "r")
    main = [r for r in rows if r[1] != "r"]
    rg = [float(r[7]) for r in main if r[7] != "-"]  # lg(rg), "-" when not regularised
    last = main[-1] if main else rows[-1]
    return {"logged_iterations": len(rows), "restoration_iterations": restoration,
            "regularised_iterations": len(rg), "max_lg_rg": max(rg) if rg else None,
            "regularised_of_last_20": sum(1 for r in main[-20:] if r[7] != "-"),
            "last_lg_mu": float(last[5]), "last_inf_pr": float(last[3]),
            "lg_rg_last_20": [None if r[7] == "-" else float(r[7]) for r in main[-20:]],
            "last_inf_du": float(last[4]), "last_objective": float(last[2])}


class _Captured:
    """fatrop's log (printed from C to file descriptor 1) into a temporary file."""

    def __enter__(self):
        sys.stdout.flush()
        self._file = tempfile.TemporaryFile(mode="w+")
        self._saved = os.dup(1)
        os.dup2(self._file.fileno(), 1)
        return self

    def __exit__(self, *exc):
        sys.stdout.flush()
        os.dup2(self._saved, 1)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read()
        self._file.close()
        return False


def run_trial(name: str, max_iter: int, ipopt_cache: dict, logs: Path | None = None) -> dict:
    task, N, guess, overrides, note, *extra = TRIALS[name]
    problem_options = dict(extra[0]) if extra else {}
    convexify = problem_options.pop("convexify", None)
    row = {"name": name, "task": task, "N": N, "guess": guess, "options": overrides,
           "problem_options": problem_options, "note": note, "load_average": os.getloadavg()[0]}
    start = guess
    if guess == "ipopt":
        if (task, N) not in ipopt_cache:
            reference = MAKE[task](N, solver="ipopt").solve("ruckig", refine=False)
            ipopt_cache[task, N] = reference
        reference = ipopt_cache[task, N]
        row.update(ipopt_T=reference.T, ipopt_iterations=reference.iterations)
        start = Guess(reference.trajectory, "ipopt")
    options = {"fatrop.print_level": 10, "fatrop.max_iter": max_iter, **overrides}
    problem = MAKE[task](N, solver="fatrop", solver_options=options, **problem_options)
    ocp.nlp.CONVEXIFY = convexify
    try:
        problem._build()
    finally:
        ocp.nlp.CONVEXIFY = None
    row["objective_scale"] = problem._objective_scale
    t0 = time.perf_counter()
    with _Captured() as log:
        try:
            solution = problem.solve(start, refine=False)
            row.update(status=solution.status, iterations=solution.iterations, T=solution.T)
        except ocp.OCPFailed as exc:
            row.update(status=exc.status, T=float("nan"),
                       iterations=int(problem._solver.stats().get("iter_count", -1)))
    row["solve_seconds"] = time.perf_counter() - t0
    row.update(summarise_log(log.text))
    if logs is not None:
        (logs / (re.sub(r"[^\w]+", "_", name) + ".txt")).write_text(log.text)
    return row


def _central_sigma(value, lower, upper, multiplier, mu):
    """The barrier's weight z / s = z^2 / mu of each row on the central path (s z = mu): z the
    larger of the row's multiplier and mu over its distance to the bound, a distance of at
    least sqrt(mu) (a row on its bound with a zero multiplier: s = z = sqrt(mu))."""
    out = np.zeros_like(value)
    for distance, z in ((value - lower, np.maximum(-multiplier, 0)),
                        (upper - value, np.maximum(multiplier, 0))):
        finite = np.isfinite(distance)
        d = np.where(finite, np.maximum(distance, np.sqrt(mu)), 1.0)
        z = np.maximum(z, mu / d)
        out += np.where(finite, z * z / mu, 0.0)
    return out


def barrier_spectrum(task: str, N: int, mus=(1e-4, 1e-6)) -> dict:
    """The Hessian fatrop's Riccati recursion must find positive definite, at IPOPT's optimum:
    the Lagrangian's Hessian plus the barrier's J_I^T Sigma J_I (the inequality rows condensed
    into the stage blocks, as fatrop does), on the null space of the equality rows, for the
    barrier parameters ``mus`` (in the units of fatrop's scaled objective). Its eigenvalues:
    the smallest, the largest, how many lie below 1e-9 of the largest, how many are negative."""
    import casadi as ca
    import scipy.linalg

    reference = MAKE[task](N, solver="ipopt")
    reference._build()
    x0 = np.clip(reference._initial_point(reference.ruckig_guess()), reference._lbx, reference._ubx)
    result = reference._solver(x0=x0, lbx=reference._lbx, ubx=reference._ubx, lbg=reference._lbg,
                               ubg=reference._ubg)
    scaled = MAKE[task](N, solver="fatrop")
    scaled._build()
    c = scaled._objective_scale
    options = reference._nlp_args[1]
    lbg, ubg, lbx, ubx = reference._lbg, reference._ubg, reference._lbx, reference._ubx
    x = np.asarray(result["x"]).ravel()
    lam, lam_x = np.asarray(result["lam_g"]).ravel(), np.asarray(result["lam_x"]).ravel()
    H = np.triu(ca.DM(options["hess_lag"](x, [], 1.0, lam)).full())
    H = H + H.T - np.diag(np.diag(H))
    g, J = options["jac_g"](x, [])
    g, J = ca.DM(g).full().ravel(), ca.DM(J).full()
    eq = lbg == ubg
    Z = scipy.linalg.null_space(J[eq])
    bounded = lbx < ubx
    active = np.abs(lam[~eq]) > 1e-6
    out = {"task": task, "N": N, "objective_scale": c, "ipopt_objective": float(result["f"]),
           "null_space_of_equalities": Z.shape[1], "active_rows": int(active.sum()),
           "rank_equalities_and_active": int(np.linalg.matrix_rank(np.vstack([J[eq], J[~eq][active]]))),
           "equalities_and_active": int(eq.sum() + active.sum()), "barrier": []}
    for mu_scaled in mus:
        mu = mu_scaled / c  # in the units of the unscaled objective
        S = _central_sigma(g[~eq], lbg[~eq], ubg[~eq], lam[~eq], mu)
        Sx = np.where(bounded, _central_sigma(x, lbx, ubx, lam_x, mu), 0.0)
        K = H + J[~eq].T @ (S[:, None] * J[~eq]) + np.diag(Sx)
        w = np.linalg.eigvalsh(0.5 * (Z.T @ K @ Z + (Z.T @ K @ Z).T))
        out["barrier"].append({"mu": mu_scaled, "min_eigenvalue_scaled": float(w[0] * c),
                               "max_eigenvalue_scaled": float(w[-1] * c),
                               "below_1e-9_of_max": int(np.sum(w < 1e-9 * w[-1])),
                               "negative": int(np.sum(w < 0)), "max_sigma_scaled": float(S.max() * c)})
    return out


def rockit_against_planner(N: int, rounds: int = 2) -> list:
    """rockit with fatrop (:func:`benchmarks.ocp_baselines.rockit_baseline`) against the planner
    on ``min_time_problem(N)``, alternating in one process: the planner unrefined and with its
    default refinement, rockit's solve (its first solve, which builds the expanded NLP, apart)."""
    import pga_casadi as pc
    from ocp.backends import solver_status

    from .ocp_baselines import rockit_baseline

    robot = panda.panda_robot()
    idf = pc.inverse_dynamics(robot, order=2)
    task = panda.min_time_problem(N, robot=robot, inverse_dynamics=idf)
    task._build()
    t0 = time.perf_counter()
    rockit, T, _ = rockit_baseline(task, idf, "fatrop", {"record_time": True})
    rockit.solve()
    rows = [{"label": "rockit fatrop, first solve (builds the expanded NLP)", "N": N,
             "wall_seconds": time.perf_counter() - t0, "load_average": os.getloadavg()[0]}]

    def per_call(stats, name):
        return 1e3 * stats[f"t_wall_{name}"] / max(stats[f"n_call_{name}"], 1)

    for rnd in range(rounds):
        for label in ("planner, refine=False", "planner, solve() (default)", "rockit fatrop"):
            t0 = time.perf_counter()
            if label == "rockit fatrop":
                value = float(rockit.solve().value(T))
                stats = rockit._method.opti.stats()
                row = {"status": solver_status("fatrop", stats), "iterations": stats["iter_count"],
                       "T": value, "solve_seconds": stats["t_wall_total"]}
            else:
                solution = task.solve(refine=label != "planner, refine=False")
                stats = task._solver.stats()
                row = {"status": solution.status, "iterations": solution.iterations,
                       "T": solution.T, "solve_seconds": solution.solve_seconds}
            row.update(label=label, N=N, round=rnd, wall_seconds=time.perf_counter() - t0,
                       hess_ms_per_call=per_call(stats, "nlp_hess_l"),
                       jac_ms_per_call=per_call(stats, "nlp_jac_g"),
                       load_average=os.getloadavg()[0])
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def write(rows: list, out: Path, command: str) -> None:
    path = out / "fatrop_levers.json"
    old = json.loads(path.read_text()) if path.exists() else {"rows": []}
    merged = {r["name"]: r for r in old["rows"]}
    merged.update({r["name"]: r for r in rows})
    ordered = [merged[n] for n in TRIALS if n in merged] + [r for n, r in merged.items()
                                                              if n not in TRIALS]
    path.write_text(json.dumps({"command": command, "rows": ordered}, indent=1, default=float))
    lines = ["# fatrop on the SEA-bound tasks: the trials", "",
             f"Command: `{command}`. One unrefined solve each (`solve(guess, refine=False)`), "
             "fatrop's defaults with the trial's overrides; the guess `ipopt` is IPOPT's optimum of "
             "the same task. From fatrop's iteration log: restoration iterations, iterations with a "
             "regularised Hessian (of all / of the last 20), the largest log10 regularisation, the "
             "barrier parameter and the dual infeasibility at the end (objective scaled).", "",
             "| trial | status | iterations | T [s] | restoration | regularised (last 20) | "
             "max lg(rg) | lg(mu) at end | inf_du at end | note |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in ordered:
        T = f"{r['T']:.9f}" if r.get("T") == r.get("T") else "-"
        if "ipopt_T" in r:
            T += f" (IPOPT {r['ipopt_T']:.9f})"
        rg = r.get("max_lg_rg")
        lines.append(
            f"| {r['name']} | {r['status']} | {r['iterations']} | {T} | "
            f"{r.get('restoration_iterations', '-')} | {r.get('regularised_iterations', '-')} "
            f"({r.get('regularised_of_last_20', '-')}) | {'-' if rg is None else rg} | "
            f"{r.get('last_lg_mu', '-')} | {r.get('last_inf_du', '-')} | {r['note']} |")
    md = out / "fatrop_levers.md"
    # the reading of the trials below the table is kept across runs
    kept = md.read_text().split(FINDINGS, 1) if md.exists() else []
    tail = FINDINGS + kept[1] if len(kept) == 2 else ""
    md.write_text("\n".join(lines) + "\n" + ("\n" + tail if tail else ""))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", nargs="*", default=None, help="trial names (default: all)")
    parser.add_argument("--max-iter", type=int, default=300)
    parser.add_argument("--out", default=str(RESULTS))
    parser.add_argument("--logs", default=None, help="directory for fatrop's iteration logs")
    parser.add_argument("--spectrum", nargs=2, metavar=("TASK", "N"), default=None,
                        help="only the reduced barrier Hessian's spectrum at IPOPT's optimum")
    parser.add_argument("--rockit", type=int, metavar="N", default=None,
                        help="only rockit with fatrop against the planner at N, alternating")
    args = parser.parse_args(argv)
    if args.spectrum:
        task, N = args.spectrum[0], int(args.spectrum[1])
        spectrum = barrier_spectrum(task, N)
        print(json.dumps(spectrum), flush=True)
        Path(args.out).mkdir(parents=True, exist_ok=True)
        path = Path(args.out) / "fatrop_levers_spectrum.json"
        old = json.loads(path.read_text()) if path.exists() else {}
        old[f"{task} {N}"] = spectrum
        path.write_text(json.dumps(old, indent=1))
        return
    if args.rockit:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        rows = rockit_against_planner(args.rockit)
        (Path(args.out) / "fatrop_levers_rockit.json").write_text(json.dumps(rows, indent=1))
        return
    names = args.only or list(TRIALS)
    unknown = [n for n in names if n not in TRIALS]
    if unknown:
        raise SystemExit(f"unknown trial(s) {unknown}; known: {list(TRIALS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = f"python -m benchmarks.fatrop_levers --max-iter {args.max_iter}"
    logs = Path(args.logs) if args.logs else None
    if logs is not None:
        logs.mkdir(parents=True, exist_ok=True)
    rows, cache = [], {}
    for name in names:
        row = run_trial(name, args.max_iter, cache, logs)
        rows.append(row)
        print(json.dumps(row, default=float), flush=True)
        write(rows, out, command)


if __name__ == "__main__":
    main()
