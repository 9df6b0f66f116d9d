"""The levers on the solve time of the SEA-bound task, each with its effect.

    python -m benchmarks.solve_levers [--N 100] [--repeat 3] [--only SECTION ...]

Task: ``ocp.panda.min_time_problem(N)`` (the main example's), fatrop, the library's defaults:
the first solve and the re-solves of the adaptive refinement (``Problem.solve``), whose cost
per iteration is the Lagrangian Hessian, the constraint Jacobian (both assembled from the
compiled point derivatives, :mod:`ocp.compiled`) and fatrop's own search direction. Sections
(``--only``):

``flags``
    The compiled point derivatives (``ocp_point_jac``, ``ocp_point_hess``, generated as the
    library generates them) compiled by gcc at each of :data:`FLAGS`: compiler seconds (wall
    and CPU) per piece, and the median time per call of each, mapped over the sample points
    of the grid (N times the points per interval), the same random inputs for all flags,
    the flags alternating call by call.
``regularisation``
    The objective ``{"time": 1, "jerk": eps}`` for eps in :data:`JERK_WEIGHTS`:
    solve(refine=False), iterations, status, T / T(eps = 0), solve time / eps = 0's.
``inner_points``
    ``inner_points`` 1 (the default) and 2: solve(), iterations, refinements, T, and the
    worst relative ``verify(samples=20)`` of solve(refine=False); solve time ratios.
``warm``
    fatrop re-solved by the same solver from its own optimum (same bounds), with and without
    the multipliers; the refinement's re-solve iterations for each
    ``ocp.backends.REFINE_TOLERANCE`` of :data:`REFINE_TOLERANCES`; whether fatrop takes the
    option ``warm_start_init_point``.
``options``
    ``fatrop.mu_allow_fast_monotone_decrease`` true and false against the default: solve().
``active_set``
    At fatrop's optimum (refine=False): log10(slack / multiplier) of every inequality row and
    bounded variable in decades, the rows with slack < multiplier against the degrees of
    freedom (variables minus equality rows), and Newton steps on the KKT system of the rows so
    taken as active (equalities), with the residual per step.
``construction``
    ``casadi.nlpsol("fatrop")`` construction with ``structure_detection`` "auto" (the
    planner's) and "manual" (N, nx, nu, ng from the first solver's stats).
``slowed``
    The refinement's re-solves started from the previous plan slowed down, T times
    (1 + delta) for delta in :data:`SLOWDOWNS` (the same path, every motor-side row of the
    dynamics relaxed, the rows at a limit off it): solve(), iterations, refinements, T; and
    the throw (``ocp.panda.throw_problem``, its example's ruckig guess) at the delta of the
    fewest iterations.
``resolve_options``
    The re-solves' own fatrop options (``ocp.backends.WARM_OPTIONS``, read when the problem
    builds its re-solves' solver): the initial barrier parameter and the slacks' push off
    their bounds (:data:`RESOLVE_OPTIONS`), solve().
``guess_limits``
    The ruckig guess under the default ``guess_limits`` (the link velocity limit, 4x it as
    acceleration, 25x that as jerk) scaled per derivative (:data:`GUESS_SCALES`): the guess's
    T, the first solve's iterations and T, solve().
``velocity_rows``
    The link velocity limit at the B-spline control points of q' instead of the inner
    Bernstein coefficients of every interval. q' is a C2 cubic spline on the uniform grid; its
    control point ``d_k = q'(t_k) - h^2 q'''(t_k) / 6`` depends on node k alone, so one row per
    node and joint bounds the whole motion (the convex hull of the control points), and on an
    arc at the limit the active rows stay independent (the Bernstein rows of consecutive
    intervals are not). solve() and solve(refine=False) alternating; solve(refine=False) at 2N.
``hessian_rows``
    The Lagrangian Hessian without the curvature of the motor-torque rows u (the rows that
    depend on q''''; the gradient exact), at most :data:`HESSIAN_MAX_ITER` iterations: the u
    rows are nearly all of the point Hessian's instructions. Uncompiled (``compile=False``: the
    compiled library's key does not see the change), so only iterations and status count.
``fallback``
    At 2N, where fatrop stalls: fatrop stopped after :data:`FALLBACK_MAX_ITER` iterations,
    then IPOPT from its last iterate, against IPOPT from the linear and the ruckig guess.
``stretched``
    The first solve from the ruckig guess with its T times c (:data:`STRETCHES`; the same
    path in normalised time, every derivative smaller): the motor-side rows' worst violation
    at the start, iterations, status, T.
``grids``
    Where fatrop stops converging on the task: solve(refine=False) from the ruckig guess at
    the N of :data:`GRIDS` (times N / 100), status, iterations, T.
``row_scale``
    The refinement's re-solves started at the previous multipliers through the rows' scale
    (``ocp.nlp.row_scaled``, the library's default) with the inactive rows' start multiplier
    at each of :data:`WARM_FLOORS`, against fatrop's own start (every multiplier 1), at the N
    of :data:`ROW_SCALE_GRIDS` (times N / 100): solve(), iterations, re-solve iterations,
    refinements, T, the worst relative ``verify(samples=20)``.
``lanes``
    The point derivatives compiled one point per call (CasADi's C code) against their code
    in vector lanes (``ocp.vector_code``, the library's default), at N = 50 and 100 (times
    N / 100): solve(), iterations, T, ms per call of the Lagrangian Hessian and the
    constraint Jacobian.
``first_rows``
    fatrop's first solve on the NLP's rows as they are (the library's default: only the
    re-solves' NLP has its rows scaled) against the first solve on the scaled NLP with p = 0,
    refine=False and solve(), twice ``--repeat`` rounds: iterations, T, ms per call of the
    Hessian and the Jacobian.

Every variant alternates with its reference in one process, ``--repeat`` rounds: the time
ratios are per round, given as the median and the range. Iterations, status and T do not
depend on the load. Set ``PGA_CASADI_QUICK_BUILD=0`` (the library at its full flags, not the
quick -O0 build) and run niced on a shared machine.

Writes benchmarks/results/solve_levers.json (sections merged by name) and .md.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.solve_levers")

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import casadi as ca
import numpy as np

import ocp
from ocp import backends, compiled, nlp, panda, stages, transcription, vector_code
from pga_casadi.codegen import LIBRARY_FLAGS, compile_c

RESULTS = Path(__file__).resolve().parent / "results"
SECTIONS = ("flags", "regularisation", "inner_points", "warm", "options", "active_set",
            "construction", "slowed", "resolve_options", "guess_limits", "velocity_rows",
            "hessian_rows", "fallback", "stretched", "grids", "row_scale", "lanes",
            "first_rows")
#: gcc flags of the compiled point derivatives (the library's: ocp.compiled.DEFAULT_FLAGS)
FLAGS = ("-O0", "-Og", "-O1", "-O2", "-O3", "-O1 -march=native", "-O2 -march=native")
#: the point derivatives timed in ``flags``, and whether their intermediate values go into
#: CasADi's work array; as the library generates them (ocp.backends.point_functions: locals)
PIECES = {"ocp_point_jac": False, "ocp_point_hess": False}
JERK_WEIGHTS = (0.0, 1e-10, 1e-8, 1e-7)
INNER_POINTS = (1, 2)
#: the first is the default (ocp.backends.REFINE_TOLERANCE); 1 stands for "no dual tolerance"
REFINE_TOLERANCES = (1e-3, 1e-2, 3e-2, 1.0)
FAST_MONOTONE = "fatrop.mu_allow_fast_monotone_decrease"
#: the re-solves' start in ``slowed``: the previous plan with T times (1 + delta)
SLOWDOWNS = (0.0, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
#: the re-solves' fatrop options in ``resolve_options`` (the first: the library's, none)
RESOLVE_OPTIONS = ({}, {"fatrop.mu_init": 1e-3}, {"fatrop.mu_init": 1e-5},
                   {"fatrop.bound_push": 1e-4, "fatrop.bound_frac": 1e-4},
                   {"fatrop.bound_push": 1e-2, "fatrop.bound_frac": 1e-2},
                   {"fatrop.mu_init": 1e-3, "fatrop.bound_push": 1e-4, "fatrop.bound_frac": 1e-4})
#: the factors of the default guess limits (velocity, acceleration, jerk) in ``guess_limits``
GUESS_SCALES = ((1.0, 1.0, 1.0), (0.95, 1.0, 1.0), (0.9, 1.0, 1.0), (0.8, 1.0, 1.0),
                (1.0, 0.5, 1.0), (1.0, 2.0, 1.0), (1.0, 1.0, 0.3), (1.0, 0.5, 0.3))
#: fatrop's iteration limit in ``hessian_rows`` (the exact Hessian takes 37 + 19) and in
#: ``fallback`` (where fatrop converges on these tasks, it takes fewer than 100)
HESSIAN_MAX_ITER = 300
FALLBACK_MAX_ITER = 150
#: the factors of the ruckig guess's T in ``stretched`` (the first: the guess itself)
STRETCHES = (1.0, 1.05, 1.1, 1.2, 1.3, 1.5)
#: the grids of ``grids``, for N = 100 (scaled by N / 100)
GRIDS = (100, 120, 140, 160, 180, 200)
#: the start multiplier of the inactive rows in ``row_scale`` (ocp.backends.
#: WARM_MULTIPLIER_FLOOR); None: the re-solves without the rows' scale, fatrop's own start
WARM_FLOORS = (None, 1e-4, 1e-3, 1e-2)
#: the grids of ``row_scale``, for N = 100 (scaled by N / 100)
ROW_SCALE_GRIDS = (50, 100, 140)
#: calls per flag in ``flags`` (alternating)
CALLS = 15
#: the decades of the histograms in ``active_set``: below 10^-12 and from 10^12 on in one each
DECADES = (-12, 12)
#: Newton steps of the active-set polish in ``active_set``
NEWTON_STEPS = 6


# --- pure helpers ----------------------------------------------------------------------------

def slack_and_multiplier(value: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                         multiplier: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inequality rows of ``lower <= value <= upper`` (not equalities, at least one finite
    bound): their slack ``s`` (the distance to the nearer finite bound, 0 for a row on or,
    within the solver's tolerance, beyond it), the multiplier's magnitude
    ``z = |multiplier|`` and the mask of these rows in the input.

    At an interior-point optimum ``s z ~ mu`` row by row; an active row has ``s << z``, an
    inactive one ``s >> z``.

    Raises
    ------
    ValueError
        If the arrays differ in length or a lower bound exceeds its upper bound.
    """
    value, lower, upper, multiplier = (np.asarray(a, float).ravel()
                                       for a in (value, lower, upper, multiplier))
    if not value.size == lower.size == upper.size == multiplier.size:
        raise ValueError(f"value, lower, upper, multiplier have lengths {value.size}, "
                         f"{lower.size}, {upper.size}, {multiplier.size}: they must be equal")
    if np.any(lower > upper):
        raise ValueError(f"lower > upper at rows {np.flatnonzero(lower > upper)[:5].tolist()}")
    rows = (lower < upper) & (np.isfinite(lower) | np.isfinite(upper))
    with np.errstate(invalid="ignore"):
        s = np.minimum(np.where(np.isfinite(upper), upper - value, np.inf),
                       np.where(np.isfinite(lower), value - lower, np.inf))
    return np.maximum(s[rows], 0.0), np.abs(multiplier[rows]), rows


def decades(ratio: np.ndarray, low: int = DECADES[0], high: int = DECADES[1]) -> dict[int, int]:
    """Histogram of ``log10(ratio)`` in decades: ``d -> #{10^d <= ratio < 10^(d+1)}``, the
    ends open (below ``10^low`` counts in ``low - 1``, from ``10^high`` on in ``high``);
    ratio 0 counts as below, inf as above. Only the decades that hold rows."""
    ratio = np.asarray(ratio, float).ravel()
    if np.any(np.isnan(ratio)) or np.any(ratio < 0):
        raise ValueError("ratio must be >= 0 and not NaN")
    with np.errstate(divide="ignore"):
        d = np.floor(np.log10(ratio))
    d = np.clip(d, low - 1, high).astype(int)
    keys, counts = np.unique(d, return_counts=True)
    return {int(k): int(c) for k, c in zip(keys, counts, strict=True)}


def ratio_summary(values: list[float], references: list[float]) -> dict:
    """Per-round ratios ``values[i] / references[i]``: median, min, max."""
    r = [v / b for v, b in zip(values, references, strict=True)]
    return {"median": statistics.median(r), "min": min(r), "max": max(r), "rounds": r}


# --- helpers ---------------------------------------------------------------------------------

def _load() -> float:
    return os.getloadavg()[0]


def _start(problem) -> np.ndarray:
    """The ruckig guess as the solver's variables, in the simple bounds (as Problem.solve)."""
    return np.clip(problem._initial_point(problem.ruckig_guess()), problem._lbx, problem._ubx)


def _solve(problem, refine: bool = True, guess=None) -> dict:
    """One solve from ``guess`` (None: the problem's default): status, iterations,
    refinements, T, solve seconds, the wall seconds of the call, the solution (None where it
    failed, and the failed solve's last iterate as ``last``)."""
    t0 = time.perf_counter()
    try:
        sol = problem.solve(guess, refine=refine)
    except ocp.OCPFailed as exc:
        return {"status": exc.status, "iterations": exc.iterations, "refinements": None,
                "T": float("nan"), "seconds": float("nan"), "wall": time.perf_counter() - t0,
                "solution": None, "last": exc.solution}
    return {"status": sol.status, "iterations": sol.iterations,
            "refinements": sol.refinements if refine else 0, "T": sol.T,
            "seconds": sol.solve_seconds, "wall": time.perf_counter() - t0, "solution": sol}


def _worst(solution) -> float:
    if solution is None:
        return float("nan")
    return max(solution.verify(samples=20, relative=True).values())


def _alternate(problems: dict, refine: bool, repeat: int) -> dict:
    """Each problem solved once (the build and the warm solver), then ``repeat`` rounds of
    one solve each, alternating: label -> the runs."""
    for problem in problems.values():
        _solve(problem, refine)
    runs = {label: [] for label in problems}
    for _ in range(repeat):
        for label, problem in problems.items():
            runs[label].append(_solve(problem, refine))
    return runs


def _row(runs: list, reference: list) -> dict:
    """The last run's status, iterations, refinements, T; the time ratio to ``reference``."""
    last = runs[-1]
    row = {k: last[k] for k in ("status", "iterations", "refinements", "T")}
    row["seconds"] = statistics.median(r["seconds"] for r in runs)
    row["time_ratio"] = ratio_summary([r["seconds"] for r in runs],
                                      [r["seconds"] for r in reference])
    return row


def _section(name: str, args, body) -> dict:
    load = _load()
    result = body(args)
    result.update(load_before=load, load_after=_load(), casadi=ca.__version__,
                  command=f"PGA_CASADI_QUICK_BUILD=0 nice python -m benchmarks.solve_levers "
                          f"--N {args.N} --repeat {args.repeat} --only {name}")
    return result


# --- 1. compiler flags -----------------------------------------------------------------------

def flags(args) -> dict:
    problem = panda.min_time_problem(args.N)
    problem._D = problem._scale()  # what _build sets before the stage functions
    fns = problem._stage_functions()
    functions = {f.name(): f for f in fns["point_derivatives"]() if f.name() in PIECES}
    points = args.N * fns["n_points"]
    rng = np.random.default_rng(0)

    def random_inputs(f):
        """x, S, c (and lam, sigma): S and x positive, so that the point's T is"""
        x = rng.uniform(0.5, 1.0, (f.size1_in(0), points))
        S = rng.uniform(0.0, 1.0, (f.size1_in(1), points))
        rest = [rng.normal(size=(f.size1_in(3), points)), np.ones((1, points))] if f.n_in() > 3 else []
        return [x, S, np.zeros((f.size1_in(2), points)), *rest]

    inputs = {name: random_inputs(f) for name, f in functions.items()}
    rows, mapped, outputs = [], {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, f in functions.items():
            c_file = Path(tmp) / f"{name}.c"
            c_file.write_text(compiled._c_code(f, PIECES[name]))
            for flag in FLAGS:
                library = Path(tmp) / f"{name}_{flag.replace(' ', '_')}.so"
                cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
                _, wall = compile_c([c_file], library, flags=(*flag.split(), *LIBRARY_FLAGS),
                                    compiler="gcc")
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = after.ru_utime + after.ru_stime - cpu.ru_utime - cpu.ru_stime
                g = ca.external(name, str(library)).map(points)
                mapped[name, flag] = g
                outputs[name, flag] = [np.asarray(o) for o in g(*inputs[name])]
                rows.append({"piece": name, "flags": flag, "instructions": f.n_instructions(),
                             "compile_wall_s": wall, "compile_cpu_s": cpu})
                print(json.dumps(rows[-1]), flush=True)
        times = {key: [] for key in mapped}
        for _ in range(CALLS):
            for (name, flag), g in mapped.items():
                t0 = time.perf_counter()
                g(*inputs[name])
                times[name, flag].append(1e3 * (time.perf_counter() - t0))
    for row in rows:
        key = (row["piece"], row["flags"])
        ms = times[key]
        base = outputs[row["piece"], " ".join(compiled.DEFAULT_FLAGS)]
        row.update(ms_median=statistics.median(ms), ms_q1=float(np.percentile(ms, 25)),
                   ms_q3=float(np.percentile(ms, 75)),
                   max_difference_to_default=max(
                       float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))
                       for a, b in zip(outputs[key], base, strict=True)))
    reference = {r["piece"]: r["ms_median"] for r in rows
                 if r["flags"] == " ".join(compiled.DEFAULT_FLAGS)}
    for row in rows:
        row["vs_default"] = row["ms_median"] / reference[row["piece"]]
    return {"points": points, "calls": CALLS, "cpu": _cpu_model(), "gcc": _gcc_version(),
            "default": " ".join(compiled.DEFAULT_FLAGS), "work_array": PIECES, "rows": rows}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _gcc_version() -> str:
    import subprocess

    out = subprocess.run(["gcc", "--version"], capture_output=True, text=True, check=True)
    return out.stdout.splitlines()[0]


# --- 2. a small jerk term --------------------------------------------------------------------

def regularisation(args) -> dict:
    problems = {eps: panda.min_time_problem(
        args.N, objective="time" if eps == 0 else {"time": 1.0, "jerk": eps})
        for eps in JERK_WEIGHTS}
    runs = _alternate(problems, False, args.repeat)
    T0 = runs[0.0][-1]["T"]
    rows = []
    for eps in JERK_WEIGHTS:
        row = {"jerk": eps, **_row(runs[eps], runs[0.0])}
        row["T_ratio"] = row["T"] / T0
        rows.append(row)
    return {"rows": rows}


# --- 3. inner points -------------------------------------------------------------------------

def inner_points(args) -> dict:
    problems = {m: panda.min_time_problem(args.N, inner_points=m) for m in INNER_POINTS}
    refined = _alternate(problems, True, args.repeat)
    unrefined = _alternate(problems, False, args.repeat)
    ref = INNER_POINTS[0]
    rows = []
    for m in INNER_POINTS:
        row = {"inner_points": m, **_row(refined[m], refined[ref]),
               "rows": int(problems[m]._lbg.size)}
        plain = _row(unrefined[m], unrefined[ref])
        row.update(unrefined_iterations=plain["iterations"], unrefined_T=plain["T"],
                   unrefined_seconds=plain["seconds"], unrefined_time_ratio=plain["time_ratio"],
                   unrefined_worst=_worst(unrefined[m][-1]["solution"]))
        rows.append(row)
    return {"rows": rows}


# --- 4. warm starts --------------------------------------------------------------------------

def warm(args) -> dict:
    problem = panda.min_time_problem(args.N).build()
    solver, bounds = problem._solver, {"lbx": problem._lbx, "ubx": problem._ubx,
                                       "lbg": problem._lbg, "ubg": problem._ubg}
    first = solver(x0=_start(problem), **bounds)
    f0, it0 = float(first["f"]), solver.stats()["iter_count"]
    again = []
    for label, extra in (("from its optimum", {}),
                         ("from its optimum and multipliers",
                          {"lam_g0": first["lam_g"], "lam_x0": first["lam_x"]})):
        r = solver(x0=first["x"], **bounds, **extra)
        again.append({"start": label, "iterations": solver.stats()["iter_count"],
                      "success": bool(solver.stats()["success"]),
                      "objective_change": abs(float(r["f"]) - f0) / abs(f0)})
    early = problem._warm_solver()
    early(x0=first["x"], **bounds)
    again.append({"start": "from its optimum, the re-solves' tolerance (REFINE_TOLERANCE "
                           f"{backends.REFINE_TOLERANCE:g})",
                  "iterations": early.stats()["iter_count"],
                  "success": bool(early.stats()["success"]), "objective_change": None})

    nlp, opts = problem._nlp_args
    try:  # fatrop's CasADi interface checks its options at the first call
        probe = ca.nlpsol("warm_start_probe", "fatrop", nlp,
                          {**opts, "fatrop.warm_start_init_point": True})
        probe(x0=first["x"], **bounds)
        option = {"accepted": True, "message": "", "iterations": probe.stats()["iter_count"]}
    except RuntimeError as exc:
        option = {"accepted": False, "message": str(exc).strip().splitlines()[-1]}

    default = backends.REFINE_TOLERANCE
    problems = {}
    for tol in REFINE_TOLERANCES:  # read when the re-solves' solver is built
        with mock.patch.object(backends, "REFINE_TOLERANCE", tol):
            problems[tol] = panda.min_time_problem(args.N)
            _solve(problems[tol], True)
    firsts = {tol: _solve(p, False)["iterations"] for tol, p in problems.items()}
    runs = _alternate(problems, True, args.repeat)
    rows = []
    T_default = runs[default][-1]["T"]
    for tol in REFINE_TOLERANCES:
        row = {"refine_tolerance": tol, **_row(runs[tol], runs[default]),
               "first_iterations": firsts[tol]}
        row["resolve_iterations"] = row["iterations"] - firsts[tol]
        # the re-solves' fatrop.tol, as ocp.backends.nlp_solver sets it
        row["resolve_fatrop_tol"] = max(float(problems[tol]._nlp_args[1]["fatrop.tol"]),
                                        tol * problems[tol]._objective_scale)
        row["T_ratio"] = row["T"] / T_default
        row["worst"] = _worst(runs[tol][-1]["solution"])
        rows.append(row)
    return {"first_iterations": it0, "again": again, "warm_start_init_point": option,
            "rows": rows}


# --- 5. fatrop's options ---------------------------------------------------------------------

def options(args) -> dict:
    variants = {"default": {}, "true": {FAST_MONOTONE: True}, "false": {FAST_MONOTONE: False}}
    problems = {label: panda.min_time_problem(args.N, solver_options=extra)
                for label, extra in variants.items()}
    runs = _alternate(problems, True, args.repeat)
    rows = [{"setting": label, **_row(runs[label], runs["default"])} for label in variants]
    return {"option": FAST_MONOTONE, "rows": rows}


# --- 6. the active set at the optimum --------------------------------------------------------

def active_set(args) -> dict:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    problem = panda.min_time_problem(args.N).build()
    lbx, ubx, lbg, ubg = problem._lbx, problem._ubx, problem._lbg, problem._ubg
    solver = problem._solver
    r = solver(x0=_start(problem), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    status = backends.solver_status("fatrop", solver.stats())
    x, g = np.asarray(r["x"]).ravel(), np.asarray(r["g"]).ravel()
    lam_g, lam_x = np.asarray(r["lam_g"]).ravel(), np.asarray(r["lam_x"]).ravel()
    s_g, z_g, rows_g = slack_and_multiplier(g, lbg, ubg, lam_g)
    s_x, z_x, rows_x = slack_and_multiplier(x, lbx, ubx, lam_x)
    # a zero multiplier counts as inactive (ratio inf), whatever the slack
    ratio_g, ratio_x = (np.divide(s, z, out=np.full(s.size, np.inf), where=z > 0)
                        for s, z in ((s_g, z_g), (s_x, z_x)))
    active_g, active_x = np.zeros(g.size, bool), np.zeros(x.size, bool)
    active_g[np.flatnonzero(rows_g)[ratio_g < 1]] = True
    active_x[np.flatnonzero(rows_x)[ratio_x < 1]] = True
    eq_g, fixed_x = lbg == ubg, lbx == ubx
    freedom = int(x.size - eq_g.sum() - fixed_x.sum())
    both = np.concatenate([ratio_g, ratio_x])
    summary = {
        "status": status, "iterations": solver.stats()["iter_count"], "variables": int(x.size),
        "equality_rows": int(eq_g.sum()), "fixed_variables": int(fixed_x.sum()),
        "degrees_of_freedom": freedom, "inequality_rows": int(rows_g.sum()),
        "bounded_variables": int(rows_x.sum()),
        "active_rows": int(active_g.sum()), "active_bounds": int(active_x.sum()),
        "zero_slack": int(np.sum(s_g == 0) + np.sum(s_x == 0)),
        "zero_multiplier": int(np.sum(z_g == 0) + np.sum(z_x == 0)),
        "within_two_decades_of_1": int(np.sum(np.abs(np.log10(np.maximum(both, 1e-300))) < 2)),
        "decades_rows": decades(ratio_g), "decades_bounds": decades(ratio_x)}
    print(json.dumps(summary), flush=True)

    # Newton's method on the KKT system of the rows taken as active (as equalities at the
    # side they are at), from fatrop's optimum and its multipliers
    fun = problem._nlp_args[1]["cache"]
    jac_g, hess = fun["nlp_jac_g"], fun["nlp_hess_l"]
    upper_g = active_g & (ubg - g < g - lbg)
    A_g = np.flatnonzero(eq_g | active_g)
    A_x = np.flatnonzero(active_x | fixed_x)
    b_g = np.where(upper_g, ubg, lbg)[A_g]
    b_x = np.where(ubx - x < x - lbx, ubx, lbx)[A_x]
    nu_g, nu_x = lam_g[A_g].copy(), lam_x[A_x].copy()
    E = sp.csr_matrix((np.ones(A_x.size), (np.arange(A_x.size), A_x)), shape=(A_x.size, x.size))
    steps, T0 = [], float(problem._solution(x, solver.stats(), 0.0, 0.0).T)
    for k in range(NEWTON_STEPS + 1):
        multipliers = np.zeros(g.size)
        multipliers[A_g] = nu_g
        gk, J = jac_g(x, [])
        gk = np.asarray(gk).ravel()
        gradient, H = hess(x, [], 1.0, multipliers)
        r_d = np.asarray(gradient).ravel() + E.T @ nu_x
        r_p = np.concatenate([gk[A_g] - b_g, x[A_x] - b_x])
        inactive = ~(eq_g | active_g)
        outside = np.maximum(np.maximum(gk - ubg, lbg - gk), 0.0)[inactive]
        step = {"step": k, "dual_residual": float(np.max(np.abs(r_d))),
                "primal_residual": float(np.max(np.abs(r_p), initial=0.0)),
                "inactive_rows_outside": int(np.sum(outside > 1e-9)),
                "T": float(problem._solution(x, solver.stats(), 0.0, 0.0).T)}
        steps.append(step)
        print(json.dumps(step), flush=True)
        if k == NEWTON_STEPS:
            break
        A = sp.vstack([J.sparse().tocsr()[A_g], E]).tocsc()
        K = sp.bmat([[H.sparse(), A.T], [A, -1e-12 * sp.eye(A.shape[0])]], format="csc")
        try:
            d = spla.splu(K).solve(-np.concatenate([r_d, r_p]))
        except RuntimeError as exc:  # an exactly singular factorisation
            step["solve_error"] = str(exc)
            break
        x = x + d[:x.size]
        nu_g += d[x.size:x.size + A_g.size]
        nu_x += d[x.size + A_g.size:]
    summary.update(newton=steps, active_equations=int(A_g.size + A_x.size), T=T0)
    return summary


# --- 7. the solver's construction ------------------------------------------------------------

def construction(args) -> dict:
    problem = panda.min_time_problem(args.N).build()
    nlp, opts = problem._nlp_args
    x0 = _start(problem)
    bounds = {"lbx": problem._lbx, "ubx": problem._ubx, "lbg": problem._lbg, "ubg": problem._ubg}
    auto = problem._solver
    auto(x0=x0, **bounds)
    stats = auto.stats()
    manual_opts = {**opts, "structure_detection": "manual",
                   **{k: stats[k] for k in ("N", "nx", "nu", "ng")}}
    variants = {"auto": opts, "manual": manual_opts}
    seconds = {label: [] for label in variants}
    solvers = {}
    for _ in range(args.repeat):
        for label, o in variants.items():
            t0 = time.perf_counter()
            solvers[label] = ca.nlpsol(f"construction_{label}", "fatrop", nlp, o)
            seconds[label].append(time.perf_counter() - t0)
    rows = []
    for label, solver in solvers.items():
        result = solver(x0=x0, **bounds)
        rows.append({"structure_detection": label, "seconds": statistics.median(seconds[label]),
                     "time_ratio": ratio_summary(seconds[label], seconds["auto"]),
                     "iterations": solver.stats()["iter_count"],
                     "status": backends.solver_status("fatrop", solver.stats()),
                     "objective": float(result["f"]) / problem._objective_scale})
    return {"N": stats["N"], "nx": sorted(set(stats["nx"])), "nu": sorted(set(stats["nu"])),
            "ng": sorted(set(stats["ng"])), "rows": rows}


# --- 8. the re-solves from a slowed-down plan -------------------------------------------------

class _Slowed:
    """The re-solves' solver, started from the previous plan with T times (1 + delta) at
    every node (``T_index``: T's place in the variables)."""

    def __init__(self, solver, T_index: list, delta: float):
        self.solver, self.T_index, self.delta = solver, T_index, delta

    def __call__(self, x0, **kwargs):
        x0 = np.array(x0, float).reshape(-1)
        x0[self.T_index] *= 1.0 + self.delta
        return self.solver(x0=x0, **kwargs)

    def stats(self) -> dict:
        return self.solver.stats()


def _slowed_problem(make, delta: float):
    problem = make().build()
    nx, nu, n = problem._fns["nx"], problem._fns["nu"], problem.n
    T_index = [k * (nx + nu) + 4 * n for k in range(problem.N + 1)]  # x_k = (q, p1..p3, T)
    problem._warm = _Slowed(problem._warm_solver(), T_index, delta)
    return problem


def slowed(args) -> dict:
    problems = {delta: _slowed_problem(lambda: panda.min_time_problem(args.N), delta)
                for delta in SLOWDOWNS}
    firsts = {delta: _solve(p, False)["iterations"] for delta, p in problems.items()}
    runs = _alternate(problems, True, args.repeat)
    rows = []
    for delta in SLOWDOWNS:
        row = {"delta": delta, **_row(runs[delta], runs[SLOWDOWNS[0]])}
        row["resolve_iterations"] = row["iterations"] - firsts[delta]
        row["worst"] = _worst(runs[delta][-1]["solution"])
        rows.append(row)
    best = min(rows, key=lambda row: row["iterations"])["delta"]
    throw = []
    for delta in sorted({SLOWDOWNS[0], best}):
        problem = _slowed_problem(panda.throw_problem, delta)
        try:
            sol = problem.solve("ruckig")
            throw.append({"delta": delta, "status": sol.status, "iterations": sol.iterations,
                          "refinements": sol.refinements, "T": sol.T})
        except ocp.OCPFailed as exc:
            throw.append({"delta": delta, "status": exc.status, "iterations": exc.iterations,
                          "refinements": None, "T": float("nan")})
    return {"first_iterations": firsts[SLOWDOWNS[0]], "rows": rows, "throw": throw}


# --- 9. the re-solves' options --------------------------------------------------------------

def resolve_options(args) -> dict:
    default = backends.WARM_OPTIONS["fatrop"]
    problems = {}
    for i, extra in enumerate(RESOLVE_OPTIONS):
        with mock.patch.dict(backends.WARM_OPTIONS, {"fatrop": {**default, **extra}}):
            problems[i] = panda.min_time_problem(args.N).build()
            problems[i]._warm_solver()  # built now, with these options
    runs = _alternate(problems, True, args.repeat)
    rows = [{"options": RESOLVE_OPTIONS[i], **_row(runs[i], runs[0])} for i in problems]
    return {"rows": rows}


# --- 10. the guess's limits -------------------------------------------------------------------

def guess_limits(args) -> dict:
    default = panda.min_time_problem(args.N).guess_limits
    problems, guesses = {}, {}
    for scale in GUESS_SCALES:
        limits = tuple(f * np.asarray(v) for f, v in zip(scale, default, strict=True))
        problems[scale] = panda.min_time_problem(args.N, guess_limits=limits)
        guesses[scale] = problems[scale].ruckig_guess().T
    firsts = {scale: _solve(p, False) for scale, p in problems.items()}
    runs = _alternate(problems, True, args.repeat)
    rows = []
    for scale in GUESS_SCALES:
        row = {"scale": list(scale), "guess_T": guesses[scale],
               "first_iterations": firsts[scale]["iterations"], "first_T": firsts[scale]["T"],
               **_row(runs[scale], runs[GUESS_SCALES[0]])}
        rows.append(row)
    return {"default": [float(np.max(v)) for v in default], "rows": rows}


# --- 11. the velocity rows at the B-spline control points -----------------------------------

def bspline_coefficients(r: int, N: int) -> np.ndarray:
    """:func:`ocp.nlp.bernstein_coefficients` with, for r = 1, the inner rows replaced: the
    first by the B-spline control point of q' at the interval's start node,
    ``d_k = p1 - p3 / (6 N^2)`` in normalised time (knot spacing 1/N), the second by a
    constant zero row (never active). At rest at both ends the control points d_-1, d_N and
    d_N+1 are zero, so the rows d_0 .. d_N-1 bound the whole motion."""
    B = nlp.bernstein_coefficients(r, N)
    if r == 1:
        B = B.copy()
        B[1] = [0.0, 1.0, 0.0, -1.0 / (6.0 * N * N), 0.0]
        B[2] = 0.0
    return B


def _with_bspline_rows(make):
    """The problem of ``make()``, built with :func:`bspline_coefficients`."""
    with mock.patch.object(stages, "bernstein_coefficients", bspline_coefficients):
        return make().build()


def velocity_rows(args) -> dict:
    problems = {"bernstein": panda.min_time_problem(args.N).build(),
                "bspline": _with_bspline_rows(lambda: panda.min_time_problem(args.N))}
    refined = _alternate(problems, True, args.repeat)
    unrefined = _alternate(problems, False, args.repeat)
    rows = []
    for label, problem in problems.items():
        row = {"rows": label, "g_rows": int(problem._lbg.size),
               **_row(refined[label], refined["bernstein"])}
        plain = _row(unrefined[label], unrefined["bernstein"])
        row.update(worst=_worst(refined[label][-1]["solution"]),
                   unrefined_iterations=plain["iterations"], unrefined_T=plain["T"],
                   unrefined_time_ratio=plain["time_ratio"])
        rows.append(row)
    fine, throw = [], []
    for label, problem in (
            ("bernstein", panda.min_time_problem(2 * args.N).build()),
            ("bspline", _with_bspline_rows(lambda: panda.min_time_problem(2 * args.N)))):
        run = _solve(problem, False)
        fine.append({"rows": label, "N": 2 * args.N, "status": run["status"],
                     "iterations": run["iterations"], "T": run["T"]})
    for label, problem in (
            ("bernstein", panda.throw_problem(solver="fatrop").build()),
            ("bspline", _with_bspline_rows(lambda: panda.throw_problem(solver="fatrop")))):
        run = _solve(problem, guess="ruckig")
        throw.append({"rows": label, "status": run["status"], "iterations": run["iterations"]})
    return {"rows": rows, "fine": fine, "throw": throw}


# --- 12. the Hessian without the motor-torque rows' curvature --------------------------------

def _hessian_without_u(exact):
    """``point_derivatives`` like ``exact`` (:func:`ocp.transcription.point_derivatives`) but
    with the multipliers of the rows that depend on q'''' (the motor torques u) set to zero
    in the Hessian; the Lagrangian's gradient stays exact."""
    def derivatives(point, physical, n, nd, has_e, pattern):
        out = exact(point, physical, n, nd, has_e, pattern)
        v = ca.SX.sym("v", 5 * n + nd)
        J = ca.jacobian(physical(v)[0], v)
        keep = ca.DM([0.0 if J[i, 4 * n:5 * n].nnz() else 1.0 for i in range(J.shape[0])])
        hess = out[2]
        args = [ca.SX.sym(hess.name_in(i), hess.sparsity_in(i)) for i in range(hess.n_in())]
        lam = args[3]  # (x, S, c, lam, sigma)
        # two calls: the masked Lagrangian's Hessian and the full one's gradient are
        # different quantities (uncompiled here: only the iterations are measured)
        H, g = hess(*args[:3], lam * keep, args[4])[0], hess(*args)[1]
        out[2] = ca.Function("ocp_point_hess", args, [H, g], {"cse": True})
        return out

    return derivatives


def hessian_rows(args) -> dict:
    options = {"fatrop.max_iter": HESSIAN_MAX_ITER}
    exact = transcription.point_derivatives
    problems = {"exact": panda.min_time_problem(args.N, compile=False,
                                                solver_options=options).build()}
    with mock.patch.object(transcription, "point_derivatives", _hessian_without_u(exact)):
        problems["without u"] = panda.min_time_problem(args.N, compile=False,
                                                       solver_options=options).build()
    rows = []
    for label, problem in problems.items():
        for refine in (False, True):
            run = _solve(problem, refine)
            rows.append({"hessian": label, "refine": refine, "status": run["status"],
                         "iterations": run["iterations"], "refinements": run["refinements"],
                         "T": run["T"]})
    return {"max_iter": HESSIAN_MAX_ITER, "rows": rows}


# --- 13. IPOPT after fatrop's stall ----------------------------------------------------------

def _fallback_row(label: str, run: dict) -> dict:
    """A row of ``fallback``: T of the last iterate where the solve failed, wall seconds."""
    plan = run["solution"] or run["last"]
    return {"run": label, "status": run["status"], "iterations": run["iterations"],
            "refinements": run["refinements"], "T": plan.T, "seconds": run["wall"]}


def fallback(args) -> dict:
    N = 2 * args.N
    capped = panda.min_time_problem(N, solver_options={"fatrop.max_iter": FALLBACK_MAX_ITER})
    ipopt = panda.min_time_problem(N, solver="ipopt").build()
    capped.build()
    first = _solve(capped, guess="ruckig")
    rows = [_fallback_row("fatrop from ruckig", first)]
    if first["solution"] is None:  # from fatrop's last iterate (the same grid)
        rows.append(_fallback_row("IPOPT from fatrop's last iterate",
                                  _solve(ipopt, guess=ocp.Guess(first["last"].trajectory,
                                                                "fatrop"))))
    rows += [_fallback_row(f"IPOPT from {guess}", _solve(ipopt, guess=guess))
             for guess in ("linear", "ruckig")]
    return {"N": N, "max_iter": FALLBACK_MAX_ITER, "rows": rows}


# --- 14. the ruckig guess stretched in time --------------------------------------------------

def stretched(args) -> dict:
    problem = panda.min_time_problem(args.N).build()
    nx, nu, n = problem._fns["nx"], problem._fns["nu"], problem.n
    T_index = [k * (nx + nu) + 4 * n for k in range(problem.N + 1)]  # x_k = (q, p1..p3, T)
    bounds = {"lbx": problem._lbx, "ubx": problem._ubx, "lbg": problem._lbg,
              "ubg": problem._ubg}
    inequality = problem._lbg < problem._ubg
    g = ca.Function("g", [problem._nlp_args[0]["x"]], [problem._nlp_args[0]["g"]])
    rows = []
    for c in STRETCHES:
        x0 = _start(problem)
        x0[T_index] *= c
        x0 = np.clip(x0, problem._lbx, problem._ubx)
        value = np.asarray(g(x0)).ravel()[inequality]
        over = np.maximum(value - problem._ubg[inequality], problem._lbg[inequality] - value)
        result = problem._solver(x0=x0, **bounds)
        stats = problem._solver.stats()
        rows.append({"factor": c, "start_violation": float(np.max(over)),
                     "iterations": int(stats["iter_count"]),
                     "status": backends.solver_status("fatrop", stats),
                     "T": float(result["f"]) / problem._objective_scale})
    return {"rows": rows}


# --- 15. the grids where fatrop converges ----------------------------------------------------

def grids(args) -> dict:
    rows = []
    for size in GRIDS:
        N = round(size * args.N / 100)
        run = _solve(panda.min_time_problem(N), False)
        rows.append({"N": N, "status": run["status"], "iterations": run["iterations"],
                     "T": run["T"]})
        print(json.dumps(rows[-1]), flush=True)
    return {"rows": rows}


# --- 16. the re-solves started at the previous multipliers through the rows' scale ------------

class _Floor:
    """``problem`` solving with ``floor`` as ``ocp.backends.WARM_MULTIPLIER_FLOOR`` (the
    library reads it at every re-solve), so that variants alternate in one process."""

    def __init__(self, problem, floor: float):
        self.problem, self.floor = problem, floor

    def solve(self, guess=None, refine: bool = True):
        with mock.patch.object(backends, "WARM_MULTIPLIER_FLOOR", self.floor):
            return self.problem.solve(guess, refine=refine)


def _without_row_scale(make):
    """The problem of ``make()``, built with fatrop's re-solves started by fatrop itself."""
    with mock.patch.object(backends, "ROW_SCALED", ()):
        return make().build()


def row_scale(args) -> dict:
    rows = []
    for grid in ROW_SCALE_GRIDS:
        N = max(2, round(grid * args.N / 100))

        def make(N=N):
            return panda.min_time_problem(N)

        problems = {floor: (_without_row_scale(make) if floor is None
                            else _Floor(make().build(), floor)) for floor in WARM_FLOORS}
        firsts = {floor: _solve(p, False)["iterations"] for floor, p in problems.items()}
        runs = _alternate(problems, True, args.repeat)
        for floor in WARM_FLOORS:
            row = {"N": N, "floor": floor, **_row(runs[floor], runs[WARM_FLOORS[0]])}
            row["resolve_iterations"] = row["iterations"] - firsts[floor]
            row["worst"] = _worst(runs[floor][-1]["solution"])
            rows.append(row)
    return {"rows": rows}


def _one_point_per_call(make):
    """``make()`` built with the point derivatives compiled one point per call (CasADi's own
    C code), as before they ran in vector lanes."""
    with mock.patch.object(vector_code, "vector_target", lambda: (1, ())):
        return make().build()


def _derivative_ms(problem) -> dict:
    """ms per call of the Lagrangian Hessian and the constraint Jacobian in the last solve."""
    stats = problem._solver.stats()
    return {name: 1e3 * stats[f"t_wall_{fn}"] / max(1, stats[f"n_call_{fn}"])
            for name, fn in (("hessian_ms", "nlp_hess_l"), ("jacobian_ms", "nlp_jac_g"))}


def lanes(args) -> dict:
    rows = []
    for grid in (50, 100):
        N = max(2, round(grid * args.N / 100))

        def make(N=N):
            return panda.min_time_problem(N)

        problems = {"one point per call": _one_point_per_call(make),
                    f"{vector_code.vector_target()[0]} lanes": make().build()}
        runs = _alternate(problems, True, args.repeat)
        reference = runs["one point per call"]
        for label, problem in problems.items():
            problem.solve(refine=False)
            rows.append({"N": N, "code": label, **_row(runs[label], reference),
                         **_derivative_ms(problem)})
    return {"rows": rows, "target": list(vector_code.vector_target())}


def _first_on_scaled_rows(problem):
    """``problem`` (built) with its first solve on the re-solves' NLP, whose rows are scaled
    (``ocp.nlp.row_scaled``; p = 0, the first solve's tolerance), as fatrop's first solve ran
    before the first solver kept the rows as they are."""
    problem._solver = backends.nlp_solver(problem.solver, *problem._nlp_args)
    return problem


def first_rows(args) -> dict:
    rows = []
    for refine in (False, True):
        problems = {"rows as they are": panda.min_time_problem(args.N).build(),
                    "scaled rows": _first_on_scaled_rows(panda.min_time_problem(args.N).build())}
        runs = _alternate(problems, refine, 2 * args.repeat)
        for label, problem in problems.items():
            problem.solve(refine=False)
            rows.append({"N": args.N, "refine": refine, "first_solve": label,
                         **_row(runs[label], runs["scaled rows"]), **_derivative_ms(problem)})
    return {"rows": rows}


SECTION_FUNCTIONS = {"flags": flags, "regularisation": regularisation,
                     "inner_points": inner_points, "warm": warm, "options": options,
                     "active_set": active_set, "construction": construction, "slowed": slowed,
                     "resolve_options": resolve_options, "guess_limits": guess_limits,
                     "velocity_rows": velocity_rows, "hessian_rows": hessian_rows,
                     "fallback": fallback, "stretched": stretched, "grids": grids,
                     "row_scale": row_scale, "lanes": lanes, "first_rows": first_rows}


# --- the results file ------------------------------------------------------------------------

def _ratio(summary: dict) -> str:
    return f"{summary['median']:.2f}x ({summary['min']:.2f}-{summary['max']:.2f})"


def _T(value) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.7f}"


def _flags_md(r: dict) -> list:
    # the library's flags and layout when the section ran (-O1 and the Jacobian in the work
    # array before they were -Og and locals)
    ref = r.get("default", "-O1")
    layout = r.get("work_array", {"ocp_point_jac": True, "ocp_point_hess": False})
    where = "; ".join(f"{p}: {'work array' if w else 'locals'}" for p, w in layout.items())
    lines = [f"Pieces generated as the library generated them ({where}), {r['gcc']}, on "
             f"{r['cpu']}; each mapped over {r['points']} sample points (serial map), the same "
             f"random inputs; ms per call: median (quartiles) of {r['calls']} calls alternating "
             f"over the flags. Difference: the largest of |output - output at {ref}| / "
             f"max(1, |output at {ref}|).", "",
             f"| piece | flags | compile wall s | compile CPU s | ms per call | vs {ref} | "
             "difference |", "|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['piece']} | `{row['flags']}` | {row['compile_wall_s']:.1f} | "
                     f"{row['compile_cpu_s']:.1f} | {row['ms_median']:.2f} ({row['ms_q1']:.2f}-"
                     f"{row['ms_q3']:.2f}) | {row['vs_default']:.2f}x | "
                     f"{row['max_difference_to_default']:.0e} |")
    best = {}
    for row in r["rows"]:
        if row["piece"] not in best or row["vs_default"] < best[row["piece"]]["vs_default"]:
            best[row["piece"]] = row
    default = {row["piece"]: row for row in r["rows"] if row["flags"] == ref}
    cheap = {}
    for row in r["rows"]:
        if row["compile_cpu_s"] <= 1.2 * default[row["piece"]]["compile_cpu_s"] and (
                row["piece"] not in cheap or row["vs_default"] < cheap[row["piece"]]["vs_default"]):
            cheap[row["piece"]] = row
    lines += ["", f"Within 1.2x {ref}'s compiler CPU time the fastest: " + "; ".join(
        f"{p} `{b['flags']}` at {b['vs_default']:.2f}x" for p, b in cheap.items()) + "."]
    lines[-1] += " Overall the fastest: " + "; ".join(
        f"{p} `{b['flags']}` at {b['vs_default']:.2f}x {ref}'s time per call for "
        f"{b['compile_cpu_s'] / default[p]['compile_cpu_s']:.1f}x its compiler CPU time"
        for p, b in best.items()) + ". -march=native code runs on this CPU model only."
    return lines


def _regularisation_md(r: dict) -> list:
    lines = ["solve(refine=False) from the ruckig guess; the objective T + eps * (the jerk "
             "term of `objective={\"time\": 1, \"jerk\": eps}`).", "",
             "| jerk eps | status | iterations | T [s] | T / T(0) | solve s | vs eps = 0 |",
             "|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['jerk']:g} | {row['status']} | {row['iterations']} | "
                     f"{_T(row['T'])} | {row['T_ratio']:.8f} | {row['seconds']:.2f} | "
                     f"{_ratio(row['time_ratio'])} |")
    base = r["rows"][0]
    fewer = [row for row in r["rows"][1:] if row["iterations"] < base["iterations"]]
    lines += ["", (f"A jerk term saves iterations from eps = {fewer[0]['jerk']:g} on "
                   f"({fewer[0]['iterations']} against {base['iterations']}) at T "
                   f"{fewer[0]['T_ratio']:.7f}x" if fewer else
                   f"No jerk weight tried takes fewer iterations than the pure minimum time "
                   f"({base['iterations']})") + "; the largest T change is "
              f"{max(abs(row['T_ratio'] - 1) for row in r['rows']):.1e} of T."]
    return lines


def _inner_points_md(r: dict) -> list:
    lines = ["solve() (with the adaptive refinement) and solve(refine=False), alternating; "
             "worst: the unrefined plan's largest violation on a 20x finer grid, relative to "
             "its bound.", "",
             "| inner points | rows | status | iterations | refinements | T [s] | solve s | "
             "vs 1 | refine=False: iterations | T [s] | worst | vs 1 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['inner_points']} | {row['rows']} | {row['status']} | "
                     f"{row['iterations']} | {row['refinements']} | {_T(row['T'])} | "
                     f"{row['seconds']:.2f} | {_ratio(row['time_ratio'])} | "
                     f"{row['unrefined_iterations']} | {_T(row['unrefined_T'])} | "
                     f"{row['unrefined_worst']:.1e} | {_ratio(row['unrefined_time_ratio'])} |")
    a, b = r["rows"][0], r["rows"][-1]
    lines += ["", f"inner_points={b['inner_points']} leaves {b['unrefined_worst']:.1e} between "
              f"the points against {a['unrefined_worst']:.1e}, and solve() takes "
              f"{b['time_ratio']['median']:.2f}x the time ({b['iterations']} against "
              f"{a['iterations']} iterations, {b['refinements']} against {a['refinements']} "
              "refinements)."]
    return lines


def _warm_md(r: dict) -> list:
    lines = [f"The planner's fatrop solver re-solved from its own optimum (the first solve: "
             f"{r['first_iterations']} iterations), the same bounds:", "",
             "| start | iterations | success | objective change |", "|---|---|---|---|"]
    for row in r["again"]:
        change = "-" if row["objective_change"] is None else f"{row['objective_change']:.1e}"
        lines.append(f"| {row['start']} | {row['iterations']} | {row['success']} | {change} |")
    option = r["warm_start_init_point"]
    lines += ["", "`fatrop.warm_start_init_point`: " + (
        "accepted" if option["accepted"] else f"refused: \"{option['message']}\"") + ".", "",
        "The refinement's re-solves with `ocp.backends.REFINE_TOLERANCE` set before the "
        "problem is built, solve() alternating; re-solve iterations: all but the first "
        "solve's; worst: as above, the refined plan's.", "",
        "| REFINE_TOLERANCE | re-solves' fatrop.tol | status | iterations | re-solve iterations | "
        "refinements | T [s] | T / T(1e-3) | worst | solve s | vs 1e-3 |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['refine_tolerance']:g} | {row['resolve_fatrop_tol']:.3g} | "
                     f"{row['status']} | {row['iterations']} | "
                     f"{row['resolve_iterations']} | {row['refinements']} | {_T(row['T'])} | "
                     f"{row['T_ratio']:.7f} | {row['worst']:.1e} | {row['seconds']:.2f} | "
                     f"{_ratio(row['time_ratio'])} |")
    same = r["again"][0]["iterations"] == r["again"][1]["iterations"]
    resolves = {row["resolve_iterations"] for row in r["rows"]}
    lines += ["", f"From its own optimum fatrop takes {r['again'][0]['iterations']} iterations "
              f"({r['again'][1]['iterations']} with the multipliers passed"
              + (": they are not used, the duals restart" if same else "")
              + f"), {r['again'][2]['iterations']} at the re-solves' tolerance. " + (
                  f"The refinement's re-solves take {resolves.pop()} iterations at every "
                  f"REFINE_TOLERANCE tried, up to {r['rows'][-1]['refine_tolerance']:g}, to the "
                  "same T: their length is not set by the dual tolerance."
                  if len(resolves) == 1 else
                  "The refinement's re-solves take " + ", ".join(
                      f"{row['resolve_iterations']} iterations at {row['refine_tolerance']:g}"
                      for row in r["rows"]) + ".")]
    return lines


def _options_md(r: dict) -> list:
    lines = [f"`{r['option']}` set in `solver_options` (the first solve and the re-solves), "
             "solve() alternating with the default.", "",
             "| setting | status | iterations | refinements | T [s] | solve s | vs default |",
             "|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['setting']} | {row['status']} | {row['iterations']} | "
                     f"{row['refinements']} | {_T(row['T'])} | {row['seconds']:.2f} | "
                     f"{_ratio(row['time_ratio'])} |")
    default = r["rows"][0]
    same = [row["setting"] for row in r["rows"][1:] if row["iterations"] == default["iterations"]
            and row["T"] == default["T"]]
    if len(same) == len(r["rows"]) - 1:
        lines += ["", f"All settings run {default['iterations']} iterations to the same T: the "
                  "option does not change fatrop's iterates on this task (the time ratios are "
                  "the spread of equal work)."]
        return lines
    lines += ["", f"Iterations: default {default['iterations']}, " + ", ".join(
        f"{row['setting']} {row['iterations']} ({_ratio(row['time_ratio'])} of the default's "
        "time)" for row in r["rows"][1:]) + "; " + (
        f"the default runs the same iterates as {' and '.join(same)} (same iterations and T)."
        if same else "neither setting runs the default's iterates.")]
    return lines


def _active_set_md(r: dict) -> list:
    keys = sorted(set(r["decades_rows"]) | set(r["decades_bounds"]), key=int)
    lines = [f"fatrop's optimum of solve(refine=False) ({r['status']}, {r['iterations']} "
             f"iterations, T {r['T']:.7f} s): {r['variables']} variables, "
             f"{r['equality_rows']} equality rows, {r['fixed_variables']} fixed variables: "
             f"{r['degrees_of_freedom']} degrees of freedom; {r['inequality_rows']} inequality "
             f"rows and {r['bounded_variables']} bounded variables. Slack: the distance to the "
             f"nearer finite bound, 0 on or beyond it ({r['zero_slack']} rows and bounds); "
             f"multiplier: |lam| ({r['zero_multiplier']} exactly 0: ratio inf).", "",
             "| log10(slack / multiplier) | rows | bounds |", "|---|---|---|"]
    for k in keys:
        label = {DECADES[0] - 1: f"< {DECADES[0]}", DECADES[1]: f">= {DECADES[1]}"}.get(
            int(k), f"[{k}, {int(k) + 1})")
        lines.append(f"| {label} | {r['decades_rows'].get(k, 0)} | {r['decades_bounds'].get(k, 0)} |")
    lines += ["", f"Slack < multiplier: {r['active_rows']} rows and {r['active_bounds']} bounds, "
              f"{r['active_rows'] + r['active_bounds']} against {r['degrees_of_freedom']} degrees "
              f"of freedom; {r['within_two_decades_of_1']} rows and bounds within two decades of "
              "slack = multiplier.", "",
              f"Newton steps on the KKT system of the equalities and the rows and bounds taken as "
              f"active ({r['active_equations']} equations in {r['variables']} variables, "
              "regularised by -1e-12 in the multipliers' block), from fatrop's optimum and "
              "multipliers:", "",
              "| step | dual residual | primal residual | inactive rows outside | T [s] |",
              "|---|---|---|---|---|"]
    for s in r["newton"]:
        lines.append(f"| {s['step']} | {s['dual_residual']:.1e} | {s['primal_residual']:.1e} | "
                     f"{s['inactive_rows_outside']} | {s['T']:.7f} |")
    first, last = r["newton"][0], r["newton"][-1]
    active = r["active_rows"] + r["active_bounds"]
    near = r["within_two_decades_of_1"]
    split = (f"{near} rows and bounds lie within two decades of slack = multiplier: there is no "
             "gap between active and inactive rows" if near else
             "no row lies within two decades of slack = multiplier: a gap separates the active "
             "rows from the inactive")
    more = (f"the {active} rows with slack < multiplier exceed the {r['degrees_of_freedom']} "
            "degrees of freedom (the optimum is degenerate)" if active > r["degrees_of_freedom"]
            else f"the {active} rows with slack < multiplier are fewer than the "
                 f"{r['degrees_of_freedom']} degrees of freedom")
    if "solve_error" in first:
        newton = f"the KKT matrix of that active set cannot be factorised ({first['solve_error']})"
    else:
        trend = "grows" if last["dual_residual"] > first["dual_residual"] else "falls"
        newton = (f"Newton's method on that active set: the dual residual {trend} from "
                  f"{first['dual_residual']:.1e} to {last['dual_residual']:.1e} and the primal "
                  f"goes from {first['primal_residual']:.1e} to {last['primal_residual']:.1e} "
                  f"in {last['step']} steps, with {last['inactive_rows_outside']} of the rows "
                  "taken as inactive outside their bounds at the end")
    lines += ["", f"{split[0].upper()}{split[1:]}, and {more}; {newton}."]
    if "solve_error" in last and len(r["newton"]) > 1:
        lines[-1] += f" The factorisation after step {last['step']} failed: {last['solve_error']}."
    return lines


def _construction_md(r: dict) -> list:
    lines = [f"`casadi.nlpsol(\"fatrop\")` of the planner's NLP and options, timed alternating; "
             f"\"manual\": N = {r['N']}, nx {r['nx']}, nu {r['nu']}, ng {r['ng']} (per stage, "
             "the distinct values) from the first solver's stats. Each solver then solves once "
             "from the ruckig guess.", "",
             "| structure_detection | construction s | vs auto | iterations | status | "
             "objective |", "|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['structure_detection']} | {row['seconds']:.3f} | "
                     f"{_ratio(row['time_ratio'])} | {row['iterations']} | {row['status']} | "
                     f"{row['objective']:.9f} |")
    auto, manual = r["rows"]
    lines += ["", f"The manual structure saves {auto['seconds'] - manual['seconds']:.3f} s of "
              f"construction ({_ratio(manual['time_ratio'])} of auto's), the same solve "
              f"({manual['iterations']} against {auto['iterations']} iterations)."]
    return lines


def _slowed_md(r: dict) -> list:
    lines = ["The refinement's re-solves (fatrop at the re-solves' tolerance) started from the "
             "previous plan with T times (1 + delta), solve() alternating; re-solve iterations: "
             f"all but the first solve's ({r['first_iterations']}); worst: the refined plan's "
             "largest relative `verify(samples=20)`.", "",
             "| delta | status | iterations | re-solve iterations | refinements | T [s] | worst "
             "| solve s | vs 0 |", "|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['delta']:g} | {row['status']} | {row['iterations']} | "
                     f"{row['resolve_iterations']} | {row['refinements']} | {_T(row['T'])} | "
                     f"{row['worst']:.1e} | {row['seconds']:.2f} | {_ratio(row['time_ratio'])} |")
    if r.get("throw"):
        lines += ["", "The throw (`ocp.panda.throw_problem()`, solve(\"ruckig\")): " + "; ".join(
            f"delta {t['delta']:g}: {t['status']}, {t['iterations']} iterations, "
            f"{t['refinements']} refinements, T {_T(t['T'])} s" for t in r["throw"]) + "."]
    return lines


def _resolve_options_md(r: dict) -> list:
    lines = ["The refinement's re-solves with fatrop options of their own (the first solve keeps "
             "the library's), solve() alternating.", "",
             "| re-solves' options | status | iterations | refinements | T [s] | solve s | "
             "vs none |", "|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        options = ", ".join(f"`{k}` {v:g}" for k, v in row["options"].items()) or "none (the library's)"
        lines.append(f"| {options} | {row['status']} | {row['iterations']} | "
                     f"{row['refinements']} | {_T(row['T'])} | {row['seconds']:.2f} | "
                     f"{_ratio(row['time_ratio'])} |")
    return lines


def _guess_limits_md(r: dict) -> list:
    v, a, j = r["default"]
    lines = [f"The default guess limits (largest over the joints: velocity {v:.2f} rad/s, "
             f"acceleration {a:.1f} rad/s², jerk {j:.0f} rad/s³) times the factors; the first "
             "solve is solve(refine=False), then solve() alternating.", "",
             "| velocity x | acceleration x | jerk x | guess T [s] | first solve iterations | "
             "first T [s] | iterations | refinements | T [s] | solve s | vs defaults |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        fv, fa, fj = row["scale"]
        lines.append(f"| {fv:g} | {fa:g} | {fj:g} | {row['guess_T']:.3f} | "
                     f"{row['first_iterations']} | {_T(row['first_T'])} | {row['iterations']} | "
                     f"{row['refinements']} | {_T(row['T'])} | {row['seconds']:.2f} | "
                     f"{_ratio(row['time_ratio'])} |")
    return lines


def _velocity_rows_md(r: dict) -> list:
    lines = ["The link velocity limit at the inner Bernstein coefficients of q' on every interval "
             "(the library's) and at the B-spline control points of q' (one row per node and "
             "joint, a constant zero row in place of the second Bernstein row); solve() and "
             "solve(refine=False) alternating; worst: the refined plan's "
             "largest relative `verify(samples=20)`.", "",
             "| q' rows | g rows | status | iterations | refinements | T [s] | worst | solve s | "
             "vs Bernstein | refine=False: iterations | T [s] | vs Bernstein |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['rows']} | {row['g_rows']} | {row['status']} | "
                     f"{row['iterations']} | {row['refinements']} | {_T(row['T'])} | "
                     f"{row['worst']:.1e} | {row['seconds']:.2f} | {_ratio(row['time_ratio'])} | "
                     f"{row['unrefined_iterations']} | {_T(row['unrefined_T'])} | "
                     f"{_ratio(row['unrefined_time_ratio'])} |")
    lines += ["", "At twice the grid, solve(refine=False): " + "; ".join(
        f"{f['rows']} {f['status']} after {f['iterations']} iterations" for f in r["fine"]) + "."]
    if r.get("throw"):
        lines += ["", "The throw (`ocp.panda.throw_problem(solver=\"fatrop\")`, solve(\"ruckig\")): "
                  + "; ".join(f"{t['rows']} {t['status']} after {t['iterations']} iterations"
                              for t in r["throw"]) + "."]
    base, spline = r["rows"]
    lines += ["", f"The control points take {spline['iterations']} iterations against "
              f"{base['iterations']} ({spline['refinements']} against {base['refinements']} "
              f"refinements, {_ratio(spline['time_ratio'])} the time) for a T "
              f"{spline['T'] / base['T']:.6f}x. With them fatrop "
              + "; ".join(f"{'converges' if t['status'] == 'Solve_Succeeded' else 'fails'} "
                          f"{where}" for where, t in
                          [("at twice the grid", r["fine"][1])]
                          + ([("on the throw", r["throw"][1])] if r.get("throw") else []))
              + ". Not taken."]
    return lines


def _hessian_rows_md(r: dict) -> list:
    lines = ["fatrop with the exact Lagrangian Hessian and with the Hessian that leaves out the "
             "motor-torque rows' curvature (uncompiled, at most "
             f"{r['max_iter']} iterations).", "",
             "| Hessian | solve | status | iterations | refinements | T [s] |",
             "|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['hessian']} | {'solve()' if row['refine'] else 'refine=False'} | "
                     f"{row['status']} | {row['iterations']} | {row['refinements']} | "
                     f"{_T(row['T'])} |")
    failed = [row for row in r["rows"] if row["hessian"] != "exact"
              and row["status"] != "Solve_Succeeded"]
    lines += ["", "Without the motor torques' curvature fatrop "
              + ("fails: the exact Hessian stays." if failed else "converges.")]
    return lines


def _fallback_md(r: dict) -> list:
    lines = [f"`min_time_problem(N={r['N']})`: fatrop stopped after {r['max_iter']} iterations, "
             "then IPOPT from its last iterate, against IPOPT from the linear and the ruckig "
             "guess (solve(), one run each).", "",
             "| run | status | iterations | refinements | T [s] | seconds |",
             "|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['run']} | {row['status']} | {row['iterations']} | "
                     f"{row['refinements']} | {_T(row['T'])} | {row['seconds']:.1f} |")
    runs = {row["run"]: row for row in r["rows"]}
    after = runs.get("IPOPT from fatrop's last iterate")
    if after is not None:
        direct = min(runs["IPOPT from linear"]["seconds"], runs["IPOPT from ruckig"]["seconds"])
        lines += ["", "IPOPT after fatrop's stall takes "
                  f"{runs['fatrop from ruckig']['seconds'] + after['seconds']:.1f} s in all, "
                  f"IPOPT from a guess {direct:.1f} s: a fallback from fatrop to IPOPT costs "
                  "more than IPOPT alone, so a fatrop failure names IPOPT "
                  "(`ocp.problem.FATROP_HINT`) instead."]
    return lines


def _stretched_md(r: dict) -> list:
    lines = ["The first solve (fatrop, refine=False) from the ruckig guess with its T times the "
             "factor; start violation: the largest violation of an inequality row at the start, "
             "in units of its bound (negative: every row inside its bounds by that much).", "",
             "| T factor | start violation | status | iterations | T [s] |", "|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['factor']:g} | {row['start_violation']:.2f} | {row['status']} | "
                     f"{row['iterations']} | {_T(row['T'])} |")
    best = min(r["rows"], key=lambda row: row["iterations"])
    lines += ["", f"The fewest iterations: {best['iterations']} at T x {best['factor']:g} "
              f"(the guess itself: {r['rows'][0]['iterations']})."]
    return lines


def _grids_md(r: dict) -> list:
    lines = ["fatrop's first solve (refine=False) from the ruckig guess, the library's defaults, "
             "on finer grids.", "", "| N | status | iterations | T [s] |", "|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['N']} | {row['status']} | {row['iterations']} | {_T(row['T'])} |")
    good = [row["N"] for row in r["rows"] if row["status"] == "Solve_Succeeded"]
    bad = [row["N"] for row in r["rows"] if row["status"] != "Solve_Succeeded"]
    lines += ["", f"fatrop converges at N = {', '.join(map(str, good)) or 'none'} and fails at "
              f"N = {', '.join(map(str, bad)) or 'none'}."]
    return lines


def _row_scale_md(r: dict) -> list:
    lines = ["fatrop's re-solves of the refinement started at the previous solution's "
             "multipliers through the rows' scale (`ocp.nlp.row_scaled`: row i times "
             "c_i = max(|lam_i|, floor), so that fatrop's start multiplier 1 is c_i in the "
             "row), against fatrop's own start (every multiplier 1), solve() alternating; "
             "re-solve iterations: all but the first solve's; worst: the refined plan's "
             "largest relative `verify(samples=20)`.", "",
             "| N | floor | status | iterations | re-solve iterations | refinements | T [s] | "
             "worst | solve s | vs fatrop's start |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        floor = "fatrop's start" if row["floor"] is None else f"{row['floor']:g}"
        lines.append(f"| {row['N']} | {floor} | {row['status']} | {row['iterations']} | "
                     f"{row['resolve_iterations']} | {row['refinements']} | {_T(row['T'])} | "
                     f"{row['worst']:.1e} | {row['seconds']:.2f} | {_ratio(row['time_ratio'])} |")
    return lines


def _lanes_md(r: dict) -> list:
    lanes, flags = r["target"]
    lines = ["The point derivatives (`ocp_point_jac`, `ocp_point_hess`) compiled one point per "
             "call (CasADi's own C code) against their code in vector lanes "
             f"(`ocp.vector_code`: {lanes} points per call, flags `{' '.join(flags) or 'none'}` "
             "on this CPU), solve() alternating; Hessian and Jacobian: ms per call of "
             "`nlp_hess_l` and `nlp_jac_g` (wall, the stages in two threads) in a solve(refine=False) "
             "after the rounds.", "",
             "| N | code | status | iterations | T [s] | Hessian ms | Jacobian ms | solve s | "
             "vs one point per call |", "|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        lines.append(f"| {row['N']} | {row['code']} | {row['status']} | {row['iterations']} | "
                     f"{_T(row['T'])} | {row['hessian_ms']:.1f} | {row['jacobian_ms']:.1f} | "
                     f"{row['seconds']:.2f} | {_ratio(row['time_ratio'])} |")
    return lines


def _first_rows_md(r: dict) -> list:
    lines = ["fatrop's first solve on its NLP's rows as they are (the library's default) against "
             "the re-solves' NLP with its rows scaled (`ocp.nlp.row_scaled`, p = 0: the same "
             "values, one more layer of functions and the product with the scale at every "
             "call), alternating, twice `--repeat` rounds; Hessian and Jacobian: ms per call "
             "of the first solver's `nlp_hess_l` and `nlp_jac_g` in a solve(refine=False) "
             "after the rounds.", "",
             "| N | solve | first solve on | status | iterations | T [s] | Hessian ms | "
             "Jacobian ms | solve s | vs scaled rows |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        kind = "solve()" if row["refine"] else "refine=False"
        lines.append(f"| {row['N']} | {kind} | {row['first_solve']} | {row['status']} | "
                     f"{row['iterations']} | {_T(row['T'])} | {row['hessian_ms']:.1f} | "
                     f"{row['jacobian_ms']:.1f} | {row['seconds']:.2f} | "
                     f"{_ratio(row['time_ratio'])} |")
    return lines


TITLES = {"flags": "1. Compiler flags of the point derivatives",
          "regularisation": "2. A small jerk term in the objective",
          "inner_points": "3. Inner points per interval",
          "warm": "4. Warm starts and the re-solves' tolerance",
          "options": "5. fatrop's fast monotone barrier decrease",
          "active_set": "6. The active set at fatrop's optimum",
          "construction": "7. Constructing the fatrop solver",
          "slowed": "8. The re-solves from the previous plan slowed down",
          "resolve_options": "9. The re-solves' own fatrop options",
          "guess_limits": "10. The limits of the ruckig guess",
          "velocity_rows": "11. The velocity limit at the B-spline control points",
          "hessian_rows": "12. The Hessian without the motor torques' curvature",
          "fallback": "13. IPOPT after fatrop's stall at twice the grid",
          "stretched": "14. The ruckig guess stretched in time",
          "grids": "15. The grids where fatrop converges",
          "row_scale": "16. The re-solves started at the previous multipliers",
          "lanes": "17. The point derivatives in vector lanes",
          "first_rows": "18. fatrop's first solve without the rows' scale"}
WRITERS = {"flags": _flags_md, "regularisation": _regularisation_md,
           "inner_points": _inner_points_md, "warm": _warm_md, "options": _options_md,
           "active_set": _active_set_md, "construction": _construction_md,
           "slowed": _slowed_md, "resolve_options": _resolve_options_md,
           "guess_limits": _guess_limits_md, "velocity_rows": _velocity_rows_md,
           "hessian_rows": _hessian_rows_md, "fallback": _fallback_md,
           "stretched": _stretched_md, "grids": _grids_md, "row_scale": _row_scale_md,
           "lanes": _lanes_md, "first_rows": _first_rows_md}


def write(results: dict, out: Path, N: int) -> None:
    """Merge ``results`` (section -> result) into solve_levers.json and write solve_levers.md
    from all sections held."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "solve_levers.json"
    held = json.loads(path.read_text()).get("sections", {}) if path.exists() else {}
    held.update(results)
    # through JSON: the sections run now as those read back (string keys, plain numbers)
    sections = json.loads(json.dumps({name: held[name] for name in SECTIONS if name in held},
                                     default=_plain))
    path.write_text(json.dumps({"N": N, "sections": sections}, indent=2) + "\n")
    lines = [f"# Levers on the solve time of the SEA-bound task (`min_time_problem(N={N})`, "
             "fatrop)", "",
             "All sections: `PGA_CASADI_QUICK_BUILD=0 nice python -m benchmarks.solve_levers "
             f"--N {N} --repeat 3`; each section's own command below. Time ratios: median "
             "(range) of the per-round ratios of variants alternating in one process. "
             "Iterations, status and T do not depend on the load."]
    for name, r in sections.items():
        lines += ["", f"## {TITLES[name]}", "",
                  f"Command: `{r['command']}`; CasADi {r['casadi']}; load average "
                  f"{r['load_before']:.2f} before, {r['load_after']:.2f} after.", ""]
        lines += WRITERS[name](r)
    (out / "solve_levers.md").write_text("\n".join(lines) + "\n")


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", nargs="*", choices=SECTIONS, default=None,
                        help="the sections to run (default: all)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    if os.environ.get(compiled.ENV_QUICK, "1").strip().lower() not in ("0", "no", "false", "off"):
        print(f"note: {compiled.ENV_QUICK} is not 0: a first build loads the quick -O0 library",
              file=sys.stderr)
    results = {}
    for name in args.only or SECTIONS:
        print(f"--- {name}", flush=True)
        results[name] = _section(name, args, SECTION_FUNCTIONS[name])
        write(results, Path(args.out), args.N)  # each section as soon as it is done
    print((Path(args.out) / "solve_levers.md").read_text())


if __name__ == "__main__":
    main()
