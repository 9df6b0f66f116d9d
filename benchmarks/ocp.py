"""Benchmark: the elastic Panda minimum-time OCPs, ``ocp.PointToPoint`` (IPOPT and fatrop)
against the same task written directly with ``casadi.Opti`` and in rockit, and the main
example's first run.

    python -m benchmarks.ocp [--sea-N 50 100 200] [--sea-repeat 3] [--baseline-repeat 1]
                             [--rockit-N 50] [--cold-start | --no-cold-start]
                             [--N 50 100 200] [--repeat 3]

The SEA-bound task (default): ``ocp.panda.min_time_problem(N)``, the task of
``examples/panda_min_time.py`` (motor velocity, motor torque and deflection limits active).
Per N: ``PointToPoint`` with IPOPT and fatrop from each guess (linear, ruckig, coarse), the
direct ``casadi.Opti`` formulation (:func:`benchmarks.ocp_baselines.opti_baseline`) and, at
the ``--rockit-N``, rockit (:func:`benchmarks.ocp_baselines.rockit_baseline`), all in the same
run. The cold start: the main example as a process with an empty cache (its derivatives
generated and compiled) and again with the cache filled (process wall, import to plots).

The kinematics-bound task (``--N``): ``ocp.panda.kinematics_bound_problem(N)`` (Franka's joint
position, velocity, acceleration and jerk limits, K = 3000/1000 Nm/rad), the planner's five
(solver, guess) cases of :data:`CASES` and the Opti baseline.

The rows of one N are solved in rounds (``--sea-repeat``, ``--repeat``): each round solves
every planner row and the Opti baseline once, in turn, so that a change of the machine's load
moves all of them. Reported per row: the cached build (constructor + solver set-up, the
compiled derivatives loaded from the cache), the solve time (median over the rounds; a failed
solve is not repeated), iterations (with the refinement's re-solves), ms per iteration, T,
the worst ``verify(10)`` violation (absolute: in the limit's unit, Nm, rad/s or rad), and
solve time and T against the Opti baseline of the same N in the same run. With the
coarse guess the solve time includes the coarse grid's solve.

Writes benchmarks/results/ocp.md and ocp.json (the kinematics-bound task alone:
ocp_kinematic.md and .json); benchmarks/results/ocp_previous.md holds the formulation before
the stage-ordered NLP (same task, same machine).
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.ocp")

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import ocp
import pga_casadi as pc
from ocp import panda
from ocp.backends import solver_status

from .ocp_baselines import opti_baseline, rockit_baseline

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parent.parent
#: (solver, guess) of the PointToPoint rows of the kinematics-bound task
CASES = (("ipopt", "linear"), ("ipopt", "ruckig"), ("ipopt", "coarse"), ("fatrop", "linear"),
         ("fatrop", "coarse"))
#: (solver, guess) of the PointToPoint rows of the SEA-bound task
SEA_CASES = tuple((solver, guess) for solver in ("ipopt", "fatrop")
                  for guess in ("linear", "ruckig", "coarse"))
#: rockit's solve stops after this wall time [s] (its first solve builds the expanded NLP)
ROCKIT_WALL_LIMIT = 600.0


def _median(values):
    values = [v for v in values if np.isfinite(v)]
    return statistics.median(values) if values else float("nan")


class PlannerCase:
    """One (solver, guess) row of ``make(N, ...)``: built once, solved once per round
    (:func:`alternate`); with ``guess="coarse"`` the solve time includes the coarse grid's
    solve (``ms / iteration`` is that of the fine solve alone) and the build the coarse
    problem's. A failed solve is not repeated."""

    def __init__(self, N: int, solver: str, guess: str, cache_dir, robot, sea, idf,
                 make=panda.kinematics_bound_problem):
        t0 = time.perf_counter()
        self.problem = make(N=N, robot=robot, sea=sea, solver=solver, cache_dir=cache_dir,
                            inverse_dynamics=idf)
        self.problem._build()
        self.build = time.perf_counter() - t0
        self.N, self.solver, self.guess = N, solver, guess
        self.times, self.fine, self.sol, self.status, self.coarse_iterations = [], [], None, None, 0
        self.failed = False

    def solve(self) -> None:
        if self.failed:
            return
        problem, guess = self.problem, self.guess
        start = problem.coarse_guess() if guess == "coarse" else guess
        if guess == "coarse":
            coarse = next(iter(problem._coarse.values()))
            self.coarse_iterations = int(coarse._solver.stats()["iter_count"])
        try:
            self.sol = problem.solve(start)
            self.status = self.sol.status
            self.times.append(self.sol.solve_seconds)
            self.fine.append(self.sol.solve_seconds - getattr(start, "solve_seconds", 0.0))
        except ocp.OCPFailed as exc:
            self.status, self.sol, self.failed = exc.status, getattr(exc, "solution", None), True
            self.times.append(float("nan"))
            self.fine.append(float("nan"))

    def row(self) -> dict:
        sol, problem = self.sol, self.problem
        build = self.build + sum(c.build_seconds for c in problem._coarse.values())
        ok = sol is not None and sol.success and not self.failed
        return {"N": self.N, "method": f"PointToPoint {self.solver}", "guess": self.guess,
                "status": self.status, "build_seconds": build, "compiled_now": problem.compiled,
                "solve_seconds": _median(self.times), "solve_times_seconds": self.times,
                "iterations": sol.iterations if sol is not None else -1,
                "refinements": sol.refinements if sol is not None else -1,
                "coarse_iterations": self.coarse_iterations,
                "ms_per_iteration": 1e3 * _median(self.fine) / sol.iterations if ok else float("nan"),
                "T": sol.T if ok else float("nan"),
                "worst_verify": max(sol.verify(10).values()) if ok else float("nan")}


class OptiCase:
    """The Opti baseline of ``problem``'s task: one set-up solve (counted as build), then one
    timed solve per round (:func:`alternate`), ``per_round`` of them."""

    def __init__(self, problem, idf, per_round: int = 1):
        self.opti, self.T, self.build = opti_baseline(problem, idf)
        self.N, self.per_round = problem.N, per_round
        self.times, self.status, self.iterations, self.value = [], None, -1, float("nan")
        self._solve()
        self.build += self.times.pop()  # the first solve sets the solver up

    def _solve(self) -> None:
        t0 = time.perf_counter()
        try:
            sol = self.opti.solve()
            self.value, self.status = float(sol.value(self.T)), "Solve_Succeeded"
        except RuntimeError:
            self.status, self.value = self.opti.stats()["return_status"], float("nan")
        self.times.append(time.perf_counter() - t0)
        self.iterations = self.opti.stats()["iter_count"]

    def solve(self) -> None:
        for _ in range(self.per_round):
            self._solve()

    def row(self) -> dict:
        solve = _median(self.times)
        build = self.build - solve  # the set-up solve less a solve
        return {"N": self.N, "method": "casadi.Opti baseline", "guess": "linear",
                "status": self.status, "build_seconds": build, "compiled_now": False,
                "solve_seconds": solve, "solve_times_seconds": self.times,
                "iterations": self.iterations,
                "ms_per_iteration": 1e3 * solve / self.iterations if self.iterations > 0 else float("nan"),
                "T": self.value, "worst_verify": float("nan")}


def alternate(cases: list, rounds: int) -> list:
    """Solve every case once per round, in turn, ``rounds`` times (the planner rows and the
    Opti baseline interleaved, so that a change of the machine's load moves all of them), and
    return their rows."""
    for _ in range(rounds):
        for case in cases:
            case.solve()
    return [case.row() for case in cases]


def run_rockit(problem, idf, solver: str = "ipopt") -> dict:
    """rockit on ``problem``'s task: one solve (the first builds the expanded NLP; its
    build is the set-up time CasADi reports, the solve the rest), at most
    :data:`ROCKIT_WALL_LIMIT` seconds (IPOPT; fatrop has no wall-time option). fatrop runs
    on CasADi's own plugin with rockit's stage structure detected; ``problem`` is then a fatrop
    problem, whose objective scale rockit's objective takes. A row that cannot run says why in
    its status."""
    row = {"N": problem.N, "method": f"rockit {solver}", "guess": "linear", "compiled_now": False,
           "build_seconds": float("nan"), "solve_seconds": float("nan"), "solve_times_seconds": [],
           "iterations": -1, "ms_per_iteration": float("nan"), "T": float("nan"),
           "worst_verify": float("nan")}
    limit = {"ipopt": {"ipopt.max_wall_time": ROCKIT_WALL_LIMIT},
             "fatrop": {"structure_detection": "auto"}}[solver]
    limit["record_time"] = True  # t_wall_total in the statistics
    try:
        task, T, build = rockit_baseline(problem, idf, solver, limit)
        t0 = time.perf_counter()
        sol = task.solve()
        wall = time.perf_counter() - t0
        stats = task._method.opti.stats()
        row.update(status=solver_status(solver, stats), T=float(sol.value(T)))
    except ImportError as exc:
        row["status"] = f"not installed ({exc})"
        return row
    except RuntimeError as exc:
        wall = time.perf_counter() - t0 if "t0" in locals() else float("nan")
        message = str(exc).strip().splitlines()
        stats = task._method.opti.stats() if "task" in locals() else {}
        row["status"] = (solver_status(solver, stats) if stats
                         else message[-1][:120] if message else "error")
        if not stats:
            return row
    iters = int(stats.get("iter_count", -1))
    solve = float(stats.get("t_wall_total", np.nan))
    row.update(build_seconds=build + wall - solve if np.isfinite(solve) else build, solve_seconds=solve,
               solve_times_seconds=[solve], iterations=iters,
               ms_per_iteration=1e3 * solve / iters if iters > 0 else float("nan"))
    return row


def cold_start(out: Path) -> dict:
    """The main example as a process, with an empty cache and then with the cache it filled:
    process wall time (import to plots) and the build report it prints."""
    cache = tempfile.mkdtemp(prefix="pga-casadi-cold-")
    env = {**os.environ, "PGA_CASADI_CACHE": cache,
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    row = {}
    for label in ("cold", "warm"):
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, str(ROOT / "examples" / "panda_min_time.py"),
                              "--out", str(out / f"example_{label}")], env=env, cwd=ROOT,
                             capture_output=True, text=True)
        row[f"{label}_wall_seconds"] = time.perf_counter() - t0
        row[f"{label}_status"] = run.returncode
        row[f"{label}_build_report"] = [line for line in run.stdout.splitlines()
                                        + run.stderr.splitlines() if line.startswith("compiled ")]
    return row


def _iterations(row) -> str:
    coarse = row.get("coarse_iterations", 0)
    it = f"{row['iterations']} + {coarse} coarse" if coarse else str(row["iterations"])
    refinements = row.get("refinements", 0)
    return f"{it} ({refinements} re-solve{'s' if refinements > 1 else ''})" if refinements > 0 else it


def first_build(robot, sea, idf, cache) -> float:
    """Constructor + solver set-up with the empty cache ``cache`` (derivatives generated and
    compiled, which fills it)."""
    t0 = time.perf_counter()
    problem = panda.kinematics_bound_problem(N=50, robot=robot, sea=sea, cache_dir=cache,
                                          inverse_dynamics=idf)
    problem._build()
    if not problem.compiled:
        raise RuntimeError("the first build did not compile (no C compiler?)")
    return time.perf_counter() - t0


def _relative(rows):
    base = {r["N"]: r for r in rows if r["method"].startswith("casadi.Opti")}
    for r in rows:
        b = base.get(r["N"])
        r["solve_vs_opti"] = r["solve_seconds"] / b["solve_seconds"] if b else float("nan")
        # per round (the rows alternate with the baseline): the spread of the ratio
        pairs = zip(r.get("solve_times_seconds", []), b.get("solve_times_seconds", []) if b else [])
        r["solve_vs_opti_rounds"] = [t / t_opti for t, t_opti in pairs]
        r["T_vs_opti"] = r["T"] / b["T"] if b else float("nan")


def _spread(values) -> str:
    values = [v for v in values if np.isfinite(v)]
    return f"{min(values):.3f}-{max(values):.3f}x" if values else "-"


def _table(rows) -> list:
    lines = ["| N | method | guess | status | build s | solve s | iterations | ms / iteration | "
             "T [s] | solve vs Opti | per round | T / T Opti | worst verify(10), absolute |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['N']} | {r['method']} | {r['guess']} | {r['status']} | "
            f"{r['build_seconds']:.2f}{'*' if r['compiled_now'] else ''} | {r['solve_seconds']:.2f} | "
            f"{_iterations(r)} | {r['ms_per_iteration']:.1f} | {r['T']:.7f} | "
            f"{r['solve_vs_opti']:.3f}x | {_spread(r.get('solve_vs_opti_rounds', []))} | "
            f"{r['T_vs_opti']:.7f} | {r['worst_verify']:.1e} |")
    return lines


def pick_place_row(N: int, cache) -> dict:
    """The pick-and-place task (``ocp.panda.pick_place_problem``: frame height and speed
    bounds, a via-point, a 1 kg payload), IPOPT from the linear guess, refined on the
    continuous motion: build, solve (with its warm re-solves), T, and the worst relative
    violation of every constraint on a 20x finer grid."""
    t0 = time.perf_counter()
    problem = panda.pick_place_problem(N, cache_dir=cache)
    problem._build()
    build = time.perf_counter() - t0
    sol = problem.solve()
    return {"N": N, "method": "Problem ipopt (pick and place)", "guess": "linear",
            "status": sol.status, "build_seconds": build, "compiled_now": problem.compiled,
            "solve_seconds": sol.solve_seconds, "iterations": sol.iterations,
            "refinements": sol.refinements, "T": sol.T,
            "worst_verify_relative": max(sol.verify(20, relative=True).values())}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sea-N", type=int, nargs="*", default=[50, 100, 200],
                        help="N of the SEA-bound task (none: leave it out)")
    parser.add_argument("--sea-repeat", type=int, default=3,
                        help="rounds of the SEA-bound task: each solves every row once, in turn")
    parser.add_argument("--baseline-repeat", type=int, default=1,
                        help="solves of the Opti baseline per round")
    parser.add_argument("--rockit-N", type=int, nargs="*", default=[50],
                        help="N at which rockit solves the SEA-bound task")
    parser.add_argument("--cold-start", action=argparse.BooleanOptionalAction, default=True,
                        help="time the main example as a process, cold and warm")
    parser.add_argument("--N", type=int, nargs="*", default=[],
                        help="N of the kinematics-bound task (default: leave it out)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="rounds of the kinematics-bound task, as --sea-repeat")
    parser.add_argument("--pick-place-N", type=int, default=60,
                        help="N of the pick-and-place task (0: leave it out)")
    parser.add_argument("--cache", default=None,
                        help="cache of the SEA-bound rows (default the user's; the cold start "
                             "and the kinematic first build use empty ones)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()
    robot = panda.panda_robot()
    idf = pc.inverse_dynamics(robot, order=2)
    machine = {"python": platform.python_version(), "casadi": ca.__version__,
               "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "load_average_start": load_start}
    rows, sea_rows, cold = [], [], {}
    if args.cold_start:
        cold = cold_start(Path(tempfile.mkdtemp(prefix="pga-casadi-example-")))
        print(json.dumps(cold), flush=True)
    sea = panda.compliant_sea()
    for N in args.sea_N:
        cases = [PlannerCase(N, solver, guess, args.cache, robot, sea, idf, make=panda.min_time_problem)
                 for solver, guess in SEA_CASES]
        task = panda.min_time_problem(N, robot=robot, sea=sea, inverse_dynamics=idf)
        cases.append(OptiCase(task, idf, args.baseline_repeat))
        for row in alternate(cases, args.sea_repeat):
            sea_rows.append(row)
            print(json.dumps(row), flush=True)
        if N in args.rockit_N:
            fatrop_task = task if task.solver == "fatrop" else panda.min_time_problem(
                N, robot=robot, sea=sea, inverse_dynamics=idf, solver="fatrop")
            for solver, problem in (("ipopt", task), ("fatrop", fatrop_task)):
                sea_rows.append(run_rockit(problem, idf, solver))
                print(json.dumps(sea_rows[-1]), flush=True)
    if args.N:
        kin_sea = panda.stiff_sea()
        cache = tempfile.mkdtemp(prefix="pga-casadi-bench-")
        machine["first_build_seconds"] = first_build(robot, kin_sea, idf, cache)
        for N in args.N:
            cases = [PlannerCase(N, solver, guess, cache, robot, kin_sea, idf) for solver, guess in CASES]
            task = panda.kinematics_bound_problem(N, robot=robot, sea=kin_sea, inverse_dynamics=idf)
            cases.append(OptiCase(task, idf, args.baseline_repeat))
            for row in alternate(cases, args.repeat):
                rows.append(row)
                print(json.dumps(row), flush=True)
    pick_place = pick_place_row(args.pick_place_N, args.cache) if args.pick_place_N else None
    if pick_place:
        print(json.dumps(pick_place), flush=True)
    _relative(rows)
    _relative(sea_rows)
    machine["load_average_end"] = os.getloadavg()
    command = "python -m benchmarks.ocp" + "".join(  # an empty list is said (it leaves the rows out)
        f" --{name} {' '.join(map(str, value))}" if value else f" --{name}"
        for name, value in (("sea-N", args.sea_N), ("rockit-N", args.rockit_N), ("N", args.N)))
    command += (f" --sea-repeat {args.sea_repeat} --baseline-repeat {args.baseline_repeat}"
                f" --repeat {args.repeat} --pick-place-N {args.pick_place_N}"
                + ("" if args.cold_start else " --no-cold-start"))
    stem = "ocp" if sea_rows or cold else "ocp_kinematic"  # --sea-N with --no-cold-start
    (out / f"{stem}.json").write_text(json.dumps({"command": command, "machine": machine,
                                                  "sea_rows": sea_rows, "rows": rows,
                                                  "cold_start": cold, "pick_place_row": pick_place},
                                                 indent=2) + "\n")
    lines = [
        "# Panda minimum-time OCPs (elastic joints): PointToPoint vs casadi.Opti and rockit",
        "",
        f"Command: `{command}`",
        "",
        f"CasADi {ca.__version__}; {os.cpu_count()} cores, shared (load average "
        f"{load_start[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end): wall times "
        "are indicative, the ratios in the same run are the measure. Solve: median over the "
        "rounds, each of which solves every row once, in turn (per round: the ratio's spread); "
        "a build marked * compiled the point derivatives.",
    ]
    if cold:
        lines += ["", "## First run of `examples/panda_min_time.py` (process wall, import to plots)",
                  "", "| cache | wall s | exit | compiled |", "|---|---|---|---|"]
        for label in ("cold", "warm"):
            report = "; ".join(cold[f"{label}_build_report"]) or "nothing"
            lines.append(f"| {'empty' if label == 'cold' else 'filled'} | "
                         f"{cold[f'{label}_wall_seconds']:.1f} | {cold[f'{label}_status']} | {report} |")
    if sea_rows:
        lines += ["", "## The SEA-bound task: `ocp.panda.min_time_problem(N)`", "",
                  *_table(sea_rows)]
    if rows:
        lines += ["", "## The kinematics-bound task: `ocp.panda.kinematics_bound_problem(N)`", "",
                  f"First build (empty cache: point derivatives generated and compiled): "
                  f"{machine['first_build_seconds']:.1f} s.", "", *_table(rows)]
    if pick_place:
        r = pick_place
        lines += ["", f"## Pick and place: `ocp.panda.pick_place_problem(N={r['N']})`", "",
                  "| N | method | status | build s | solve s | iterations | refinements | T [s] | "
                  "worst verify(20), relative |", "|---|---|---|---|---|---|---|---|---|",
                  f"| {r['N']} | {r['method']} | {r['status']} | {r['build_seconds']:.2f}"
                  f"{'*' if r['compiled_now'] else ''} | {r['solve_seconds']:.2f} | {r['iterations']} | "
                  f"{r['refinements']} | {r['T']:.7f} | {r['worst_verify_relative']:.1e} |"]
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / stem}.md and .json")


if __name__ == "__main__":
    main()
