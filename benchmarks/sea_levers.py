"""The levers tried on the SEA-bound task, each against the defaults in the same run.

    python -m benchmarks.sea_levers [--N 100] [--repeat 1] [--only LABEL ...]
    python -m benchmarks.sea_levers --rows [--N 100] [--repeat 1] [--only LABEL ...]
    python -m benchmarks.sea_levers --calls [--N 100]
    python -m benchmarks.sea_levers --tasks

Task: ``ocp.panda.min_time_problem(N)`` (the main example's). Every lever is a
(solver, guess, solver options, problem options) setting; the previous defaults (IPOPT with
MUMPS's automatic ordering, linear guess) are solved alternating with each lever, so that the
ratio of solve times is measured under the same load. Iterations, status and T do not depend
on the load.

Writes benchmarks/results/sea_levers.md and .json.

``--rows``: the levers on the NLP's rows and the cost of one iteration (:data:`ROW_LEVERS`),
each alternating in one process with the setting it changes (the same solver, guess and
refinement); besides iterations, status and T, the per-call times of the Lagrangian Hessian
and the constraint Jacobian from ``solver.stats()`` and the worst relative violation of the
lever's plan on a 20x finer grid. Writes benchmarks/results/sea_levers_rows.json and its
section of sea_levers.md.

``--calls``: the CPU time of one call of each NLP function (one thread, so that the load of a
shared machine counts less) beside the mapped stage functions it is assembled from: what the
assembly costs. Writes benchmarks/results/sea_levers_calls.json and its section.

``--tasks``: the row layout (with and without the implied node rows) on the other tasks of
:mod:`ocp.panda`, solve(refine=False) with each task's default guess: iterations, status and T.
Writes benchmarks/results/sea_levers_tasks.json and its section.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.sea_levers")

import argparse
import json
import os
import statistics
from pathlib import Path

import numpy as np

import ocp
from ocp import panda, stages

RESULTS = Path(__file__).resolve().parent / "results"

#: fatrop's options before the objective scale (the planner's defaults of the previous version)
OLD_FATROP = {"objective_scale": 1.0, "fatrop.tol": 1e-9}
#: IPOPT's options before the AMD ordering
OLD_IPOPT = {"ipopt.mumps_pivot_order": 7}

#: label -> (solver, guess, solver options, problem options, what it tests)
LEVERS = {
    "ipopt, linear, automatic ordering": ("ipopt", "linear", OLD_IPOPT, {},
                                          "the previous defaults"),
    "ipopt, linear, AMD ordering (default)": (
        "ipopt", "linear", {}, {},
        "MUMPS's fill-reducing ordering AMD instead of its automatic choice"),
    "ipopt, ruckig, AMD ordering": ("ipopt", "ruckig", {}, {},
                                    "a guess that meets the boundary states"),
    "ipopt, mu oracle probing": ("ipopt", "linear", {**OLD_IPOPT, "ipopt.mu_oracle": "probing"},
                                 {}, "Mehrotra's probing for the adaptive barrier parameter"),
    "ipopt, mu oracle loqo": ("ipopt", "linear", {**OLD_IPOPT, "ipopt.mu_oracle": "loqo"}, {},
                              "LOQO's rule for the adaptive barrier parameter"),
    "ipopt, no NLP scaling": ("ipopt", "linear",
                              {**OLD_IPOPT, "ipopt.nlp_scaling_method": "none"}, {},
                              "IPOPT's gradient-based scaling off (the rows are normalised)"),
    "fatrop, previous options, linear": ("fatrop", "linear", OLD_FATROP, {},
                                         "mu_init 1e-4, bound push/frac 1e-6, tol 1e-9"),
    "fatrop, previous options, ruckig": ("fatrop", "ruckig", OLD_FATROP, {}, "the ruckig guess"),
    "fatrop, fatrop's own barrier defaults": (
        "fatrop", "linear", {**OLD_FATROP, "fatrop.mu_init": 0.1, "fatrop.bound_push": 0.01,
                             "fatrop.bound_frac": 0.01}, {},
        "mu_init 0.1, bound push/frac 0.01"),
    "fatrop, slow mu schedule, ruckig": (
        "fatrop", "ruckig", {**OLD_FATROP, "fatrop.mu_init": 0.1, "fatrop.bound_push": 0.01,
                             "fatrop.bound_frac": 0.01, "fatrop.mu_linear_decrease_factor": 0.5,
                             "fatrop.mu_superlinear_decrease_power": 1.2}, {},
        "mu_init 0.1, mu_k+1 = min(0.5 mu_k, mu_k^1.2)"),
    "fatrop, faster regularisation decrease": (
        "fatrop", "linear", {**OLD_FATROP, "fatrop.kappa_wmin": 0.01}, {},
        "the Hessian regularisation shrinks 100x per iteration instead of 3x"),
    "fatrop, mu_init 1e-6, linear": ("fatrop", "linear", {**OLD_FATROP, "fatrop.mu_init": 1e-6},
                                     {}, "a small barrier parameter from the start"),
    "fatrop, mu_init 1e-6, ruckig": ("fatrop", "ruckig", {**OLD_FATROP, "fatrop.mu_init": 1e-6},
                                     {}, "the same from the ruckig guess"),
    "fatrop, objective x 100, linear": ("fatrop", "linear", {**OLD_FATROP, "objective_scale": 100.0},
                                        {}, "the barrier weighs 100x less"),
    "fatrop, objective x 1000, tol 1e-9, linear": (
        "fatrop", "linear", {**OLD_FATROP, "objective_scale": 1000.0}, {},
        "the barrier weighs 1000x less; the dual tolerance 1e-12 of the objective"),
    "fatrop, objective x 1000, tol 1e-6, ruckig": (
        "fatrop", "ruckig", {"objective_scale": 1000.0, "fatrop.tol": 1e-6}, {},
        "a constant scale; the dual tolerance 1e-9 of the objective"),
    "fatrop, objective x 10, ruckig": (
        "fatrop", "ruckig", {"objective_scale": 10.0, "fatrop.tol": 1e-8}, {},
        "a smaller constant scale, the tolerance scaled with it"),
    "fatrop, objective x 100, ruckig": (
        "fatrop", "ruckig", {"objective_scale": 100.0, "fatrop.tol": 1e-7}, {},
        "a smaller constant scale, the tolerance scaled with it"),
    "fatrop, automatic objective scale, ruckig (default)": (
        "fatrop", "ruckig", {}, {},
        "the scale from the problem: m mu_init = 1e-3 of the objective at the ruckig guess"),
    "fatrop, automatic objective scale, linear": (
        "fatrop", "linear", {}, {}, "the straight line at rest at both ends as the guess"),
    "fatrop, automatic objective scale, coarse": ("fatrop", "coarse", {}, {},
                                                  "the coarse plan as the guess"),
}


#: the row levers: label -> (what it changes, the setting it is compared with: "before" is
#: the layout with the node rows that the inner Bernstein coefficients imply, "default" the
#: planner's defaults; the solver, solve(refine=...), min_time_problem's keyword arguments, the
#: changes of the lever: "layout" the implied node rows, "q_node_bounds" False leaves out the
#: joint range's simple bounds at the inner nodes (implied as well), "inner_u_rows" False the
#: motor torque rows at the inner points)
ROW_LEVERS = {
    "implied node rows left out, fatrop, refine=False": (
        "the node rows of q' that the inner Bernstein coefficients imply left out (693 rows)",
        "before", "fatrop", False, {}, {}),
    "implied node rows left out, fatrop, solve() (default)": (
        "the same with the default adaptive refinement", "before", "fatrop", True, {}, {}),
    "implied node rows left out, ipopt, refine=False": (
        "the same with IPOPT (linear guess)", "before", "ipopt", False, {}, {}),
    "q node bounds left out too, fatrop, refine=False": (
        "the joint range's simple bounds at the inner nodes left out as well (implied too)",
        "default", "fatrop", False, {}, {"q_node_bounds": False}),
    "no u rows inside the intervals, fatrop, solve()": (
        "the motor torque bounded at the interval ends only (the inner points keep the other "
        "motor-side rows), the refinement does the rest", "default", "fatrop", True, {},
        {"inner_u_rows": False}),
    "no inner point, fatrop, solve()": (
        "inner_points=0: the motor-side rows at the nodes only, the refinement does the rest",
        "default", "fatrop", True, {"inner_points": 0}, {}),
    "no joint range at all, fatrop, refine=False": (
        "no q rows nor q bounds (a different task): the most that folding the never-active q "
        "rows could give", "default", "fatrop", False,
        {"position_limits": (np.full(7, -np.inf), np.full(7, np.inf))}, {}),
    "one thread, fatrop, refine=False": (
        "the stage functions evaluated in one thread instead of two (map 'thread')",
        "default", "fatrop", False, {"threads": 1}, {}),
}


def _build(N: int, solver: str, kwargs: dict, changes: dict):
    """``min_time_problem(N)`` built with a row lever's ``changes``."""
    stages.REDUNDANT_NODE_ROWS = changes.get("layout") == "before"
    stages.INNER_U_ROWS = changes.get("inner_u_rows", True)
    try:
        problem = panda.min_time_problem(N, solver=solver, **kwargs)
        if changes.get("q_node_bounds") is False:
            bounds = problem._variable_bounds

            def without_node_q(nx, nu):
                lo, hi = bounds(nx, nu)
                n, ns = problem.n, nx + nu  # the task has no via-points
                for k in range(1, N):
                    lo[k * ns:k * ns + n], hi[k * ns:k * ns + n] = -np.inf, np.inf
                return lo, hi

            problem._variable_bounds = without_node_q
        problem.build()
    finally:
        stages.REDUNDANT_NODE_ROWS, stages.INNER_U_ROWS = False, True
    return problem


def _timed(problem, refine: bool) -> dict:
    """One solve with the per-call times of the derivatives (solver.stats())."""
    sol = problem.solve(refine=refine)
    stats = problem._solver.stats()  # the last NLP solve's (the last re-solve with refine)
    return {"status": sol.status, "iterations": sol.iterations, "T": sol.T,
            "solve_seconds": sol.solve_seconds, "solution": sol,
            "hess_ms": 1e3 * stats["t_wall_nlp_hess_l"] / max(1, stats["n_call_nlp_hess_l"]),
            "jac_ms": 1e3 * stats["t_wall_nlp_jac_g"] / max(1, stats["n_call_nlp_jac_g"])}


def _row_levers(args, labels: list) -> list:
    rows = []
    for label in labels:
        what, base, solver, refine, kwargs, changes = ROW_LEVERS[label]
        lever = _build(args.N, solver, kwargs, {"layout": "after", **changes})
        reference = _build(args.N, solver, {},
                           {"layout": "before" if base == "before" else "after"})
        runs, refs = [], []
        for _ in range(args.repeat):
            runs.append(_timed(lever, refine))
            refs.append(_timed(reference, refine))
        last, ref = runs[-1], refs[-1]
        report = last["solution"].verify(samples=20, relative=True)
        row = {"lever": label, "what": what, "compared_with": base, "solver": solver,
               "refine": refine, "problem_options": {k: str(v) for k, v in kwargs.items()},
               "changes": changes,
               "rows": int(lever._lbg.size), "reference_rows": int(reference._lbg.size),
               "status": last["status"], "iterations": last["iterations"], "T": last["T"],
               "reference_status": ref["status"], "reference_iterations": ref["iterations"],
               "reference_T": ref["T"],
               "solve_seconds": statistics.median(r["solve_seconds"] for r in runs),
               "reference_solve_seconds": statistics.median(r["solve_seconds"] for r in refs),
               "hess_ms": statistics.median(r["hess_ms"] for r in runs),
               "reference_hess_ms": statistics.median(r["hess_ms"] for r in refs),
               "jac_ms": statistics.median(r["jac_ms"] for r in runs),
               "reference_jac_ms": statistics.median(r["jac_ms"] for r in refs),
               "worst_relative_violation": max(v for k, v in report.items() if k != "dynamics"),
               "load_average": os.getloadavg()[0]}
        row["solve_vs_reference"] = row["solve_seconds"] / row["reference_solve_seconds"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


ROWS_SECTION = "## Rows and the cost of one iteration"


def _write_rows(args, rows: list) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = f"python -m benchmarks.sea_levers --rows --N {args.N} --repeat {args.repeat}"
    previous = out / "sea_levers_rows.json"
    if args.only is not None and previous.exists():  # the levers not run now: as they were
        new = {r["lever"]: r for r in rows}
        old = {r["lever"]: r for r in json.loads(previous.read_text())["rows"]}
        rows = [new.get(label, old.get(label)) for label in ROW_LEVERS
                if label in new or label in old]
    previous.write_text(json.dumps({"command": command, "N": args.N, "rows": rows},
                                   indent=2) + "\n")
    loads = [r["load_average"] for r in rows]
    lines = [ROWS_SECTION, "",
             f"Command: `{command}` (`min_time_problem(N={args.N})`, fatrop from the ruckig guess, "
             "IPOPT from the linear one); each lever alternates in one process with the setting "
             "it changes (\"before\": the layout with the node rows of q' that the inner "
             "Bernstein coefficients imply; \"default\": the planner's defaults). Hessian and "
             "Jacobian: ms per call (solver.stats(), the last NLP solve); worst: the lever's plan "
             "on a 20x finer grid, relative to the bounds. Load average "
             f"{min(loads, default=float('nan')):.1f}-{max(loads, default=float('nan')):.1f}.",
             "", "| lever | compared with | rows | status | iterations | T [s] | solve vs "
             "reference | Hessian ms | Jacobian ms | worst |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['lever']}: {r['what']} | {r['compared_with']} | {r['rows']} ({r['reference_rows']}) "
            f"| {r['status']} | {r['iterations']} ({r['reference_iterations']}) | {r['T']:.7f} "
            f"({r['reference_T']:.7f}) | {r['solve_vs_reference']:.2f}x | {r['hess_ms']:.1f} "
            f"({r['reference_hess_ms']:.1f}) | {r['jac_ms']:.1f} ({r['reference_jac_ms']:.1f}) | "
            f"{r['worst_relative_violation']:.1e} |")
    lines += ["", "In parentheses: the reference's."]
    _replace_section(out / "sea_levers.md", ROWS_SECTION, lines)
    print("\n".join(lines))


def _solve(problem, guess: str) -> dict:
    try:
        sol = problem.solve(guess)
        return {"status": sol.status, "iterations": sol.iterations, "T": sol.T,
                "solve_seconds": sol.solve_seconds}
    except ocp.OCPFailed as exc:
        return {"status": exc.status, "iterations": exc.iterations, "T": float("nan"),
                "solve_seconds": float("nan")}


CALLS_SECTION = "## The cost of one call: the stage functions and the NLP's assembly"


def _calls(args) -> dict:
    """CPU milliseconds per call (median of 15) of the mapped stage functions and of the NLP
    functions the solver calls, at the ruckig guess, one thread."""
    import time

    from ocp import backends

    problem = panda.min_time_problem(args.N, threads=1).build()
    fns, N = problem._fns, problem.N
    functions, _ = backends.point_functions(fns["point"], fns["physical"], fns["point_pattern"],
                                            fns["point_derivatives"], True, problem.cache_dir)
    stage = dict(zip(("eval", "jac", "hess"), fns["stage_functions"](*functions), strict=True))
    ns = fns["nx"] + fns["nu"]
    x0 = np.clip(problem._initial_point(problem.ruckig_guess()), problem._lbx, problem._ubx)
    XU = x0[:N * ns].reshape(N, ns).T
    rng = np.random.default_rng(0)
    lam = 1e-2 * rng.normal(size=(fns["n_rows"], N))
    lam_g = 1e-2 * rng.normal(size=problem._lbg.size)
    solver = problem._solver
    calls = {
        "stage rows (map)": (stage["eval"].map(N), [XU]),
        "nlp_g": (solver.get_function("nlp_g"), [x0, []]),
        "stage Jacobian (map)": (stage["jac"].map(N), [XU]),
        "nlp_jac_g": (solver.get_function("nlp_jac_g"), [x0, []]),
        "stage Hessian (map)": (stage["hess"].map(N), [XU, lam, np.zeros((1, N))]),
        "nlp_hess_l": (solver.get_function("nlp_hess_l"), [x0, [], 1.0, lam_g]),
    }
    times = {name: [] for name in calls}
    for _ in range(15):  # alternating: the same load for all
        for name, (f, inputs) in calls.items():
            t0 = time.process_time()
            f(*inputs)
            times[name].append(1e3 * (time.process_time() - t0))
    return {"command": f"python -m benchmarks.sea_levers --calls --N {args.N}", "N": args.N,
            "solver": problem.solver, "load_average": os.getloadavg()[0],
            "cpu_ms": {name: statistics.median(t) for name, t in times.items()}}


def _write_calls(args, result: dict) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sea_levers_calls.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [CALLS_SECTION, "",
             f"Command: `{result['command']}` (`min_time_problem(N={args.N})`, "
             f"{result['solver']}, one thread, the ruckig guess); CPU ms per call, median of "
             f"15 alternating calls; load average {result['load_average']:.1f}.", "",
             "| function | CPU ms per call |", "|---|---|"]
    lines += [f"| {name} | {ms:.2f} |" for name, ms in result["cpu_ms"].items()]
    _replace_section(out / "sea_levers.md", CALLS_SECTION, lines)
    print("\n".join(lines))


def _replace_section(md: Path, title: str, lines: list) -> None:
    """Write ``lines`` as the section ``title`` of ``md``, in place of the previous one."""
    text = md.read_text() if md.exists() else ""
    if title in text:
        head, tail = text[:text.index(title)], text[text.index(title) + len(title):]
        rest = tail[tail.index("\n## "):] if "\n## " in tail else ""
        text = head.rstrip() + "\n" + rest
    md.write_text((text.rstrip() + "\n\n" if text.strip() else "") + "\n".join(lines) + "\n")


TASKS_SECTION = "## The row layout on the other tasks"

#: label -> the task's problem: the tasks of ocp.panda beside the main one
TASKS = {
    "kinematics-bound N=100, fatrop": lambda: panda.kinematics_bound_problem(100, solver="fatrop"),
    "kinematics-bound N=100, ipopt": lambda: panda.kinematics_bound_problem(100, solver="ipopt"),
    "SEA-bound N=50, fatrop": lambda: panda.min_time_problem(50),
    "SEA-bound N=200, fatrop": lambda: panda.min_time_problem(200),
    "SEA-bound N=200, ipopt": lambda: panda.min_time_problem(200, solver="ipopt"),
    "throw (ipopt)": lambda: panda.throw_problem(),
    "pick and place": lambda: panda.pick_place_problem(),
}


def _tasks(args) -> list:
    rows = []
    for label, make in TASKS.items():
        if args.only is not None and label not in args.only:
            continue
        row = {"task": label}
        for layout in ("before", "after"):
            stages.REDUNDANT_NODE_ROWS = layout == "before"
            try:
                problem = make().build()
            finally:
                stages.REDUNDANT_NODE_ROWS = False
            result = _solve_unrefined(problem)
            row[layout] = {"rows": int(problem._lbg.size), **result}
        row["load_average"] = os.getloadavg()[0]
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def _solve_unrefined(problem) -> dict:
    try:
        sol = problem.solve(refine=False)
        return {"status": sol.status, "iterations": sol.iterations, "T": sol.T}
    except ocp.OCPFailed as exc:
        return {"status": exc.status, "iterations": exc.iterations, "T": float("nan")}


def _write_tasks(args, rows: list, command: str) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sea_levers_tasks.json").write_text(json.dumps({"command": command, "rows": rows},
                                                          indent=2) + "\n")
    loads = [r["load_average"] for r in rows]
    lines = [TASKS_SECTION, "",
             f"Command: `{command}`; solve(refine=False), each task's default guess; \"before\": "
             "with the node rows of q', q'' that the inner Bernstein coefficients imply. Load "
             f"average {min(loads, default=float('nan')):.1f}-{max(loads, default=float('nan')):.1f}.",
             "", "| task | rows | status | iterations | T [s] |", "|---|---|---|---|---|"]
    for r in rows:
        b, a = r["before"], r["after"]
        lines.append(f"| {r['task']} | {a['rows']} ({b['rows']}) | {a['status']} ({b['status']}) | "
                     f"{a['iterations']} ({b['iterations']}) | {a['T']:.9f} ({b['T']:.9f}) |")
    lines += ["", "In parentheses: before."]
    _replace_section(out / "sea_levers.md", TASKS_SECTION, lines)
    print("\n".join(lines))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--only", nargs="*", default=None, help="labels of the levers to run")
    parser.add_argument("--out", default=str(RESULTS))
    parser.add_argument("--rows", action="store_true", help="the row levers (ROW_LEVERS)")
    parser.add_argument("--calls", action="store_true",
                        help="CPU time per call of the stage functions and the NLP functions")
    parser.add_argument("--tasks", action="store_true", help="the row layout on the other tasks")
    args = parser.parse_args(argv)
    if args.calls:
        _write_calls(args, _calls(args))
        return
    if args.tasks:
        _write_tasks(args, _tasks(args), "python -m benchmarks.sea_levers --tasks")
        return
    if args.rows:
        labels = [label for label in ROW_LEVERS if args.only is None or label in args.only]
        _write_rows(args, _row_levers(args, labels))
        return
    labels = [label for label in LEVERS if args.only is None or label in args.only]
    reference = panda.min_time_problem(args.N, solver="ipopt", solver_options=OLD_IPOPT)
    rows = []
    for label in labels:
        solver, guess, options, kwargs, what = LEVERS[label]
        problem = panda.min_time_problem(args.N, solver=solver, solver_options=options,
                                                 **kwargs)
        runs, base = [], []
        for _ in range(args.repeat):  # alternate with the defaults: the same load for both
            runs.append(_solve(problem, guess))
            base.append(_solve(reference, "linear"))
        row = {"lever": label, "what": what, "solver": solver, "guess": guess,
               "solver_options": options, "problem_options": kwargs, **runs[-1],
               "solve_seconds": statistics.median(r["solve_seconds"] for r in runs),
               "default_solve_seconds": statistics.median(r["solve_seconds"] for r in base),
               "default_T": base[-1]["T"], "load_average": os.getloadavg()[0]}
        row["solve_vs_default"] = row["solve_seconds"] / row["default_solve_seconds"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = f"python -m benchmarks.sea_levers --N {args.N} --repeat {args.repeat}"
    (out / "sea_levers.json").write_text(json.dumps({"command": command, "N": args.N,
                                                     "rows": rows}, indent=2) + "\n")
    lines = [f"# Levers on the SEA-bound task (`min_time_problem(N={args.N})`)", "",
             f"Command: `{command}`; each lever alternates with the defaults in the same run "
             f"(load average {rows[-1]['load_average'] if rows else float('nan'):.1f} at the end).",
             "", "| lever | what | status | iterations | T [s] | solve vs default |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['lever']} | {r['what']} | {r['status']} | {r['iterations']} | "
                     f"{r['T']:.7f} | {r['solve_vs_default']:.2f}x |")
    (out / "sea_levers.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
