"""Benchmark: the elastic Panda minimum-time OCP, ``ocp.PointToPoint`` (IPOPT and fatrop)
against the same task written directly with ``casadi.Opti``.

    python -m benchmarks.ocp [--N 50 100 200] [--repeat 3] [--baseline-repeat 3]
                             [--elastic-N 100] [--elastic-repeat 1]

Task: ``ocp.franka.panda_point_to_point(N)`` (Franka's joint position, velocity, acceleration
and jerk limits, |u| <= 87/12 Nm, |theta'| <= the joint velocity limit, |theta - q| <= 0.05
rad, K = 3000/1000 Nm/rad, B of the FR3), rest to rest, minimum time.

Reported per N and solver: the cached build (constructor + solver set-up, the compiled
derivatives loaded from the cache), the solve time (median of ``--repeat`` solves from the
same guess), iterations, ms per iteration, T, the worst ``verify(10)`` violation, and the solve
time against the Opti baseline of the same N in the same run. The first build (derivatives
generated and compiled, an empty cache) does not depend on N and is measured once. The
guesses (linear, ruckig, coarse) and the solvers are compared in :data:`CASES`; with the
coarse guess the solve time includes the coarse grid's solve.

A second table: the SEA-bound task ``ocp.elastic_panda.min_time_problem(N)`` (motor-side
limits active), IPOPT and fatrop from the linear and the coarse guess: where the defaults are
decided (fatrop does not converge on it).

The baseline (:func:`opti_baseline`) is what a competent CasADi user writes in ~100 lines: the
same variables (normalised time, scaled), the same exact chain, the same Bernstein bounds
and the same motor-side rows, with ``casadi.Opti`` and ``expand``, and IPOPT with the same
tolerances; its guess is the straight line with ruckig's duration.

Writes benchmarks/results/ocp.md and ocp.json; benchmarks/results/ocp_previous.md holds the
formulation before the stage-ordered NLP (same task, same machine).
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.ocp")

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import ocp
import pga_casadi as pc
from ocp import elastic_panda, franka
from ocp.integrator_chain import transition
from ocp.problem import DEFAULT_SOLVER_OPTIONS, bernstein_inner
from ocp.sea import flat_map_expressions

RESULTS = Path(__file__).resolve().parent / "results"
#: (solver, guess) of the PointToPoint rows
CASES = (("ipopt", "linear"), ("ipopt", "ruckig"), ("ipopt", "coarse"), ("fatrop", "linear"),
         ("fatrop", "coarse"))


def opti_baseline(N: int, robot, sea, inverse_dynamics) -> tuple:
    """The Panda task with ``casadi.Opti``: returns (opti, T variable, build seconds)."""
    start = time.perf_counter()
    n = robot.n
    guess = ocp.RuckigTrajectory((franka.Q_START, np.zeros(n), np.zeros(n)),
                                 (franka.Q_GOAL, np.zeros(n), np.zeros(n)),
                                 franka.DQ_MAX, franka.DDQ_MAX, franka.D3Q_MAX)
    T0 = guess.duration
    samples = guess.sample(np.linspace(0, T0, 201))
    scale = [1.0] + [max(1.0, np.abs(samples[:, r]).max() * T0 ** r) for r in (1, 2, 3)]
    scale.append(max(1.0, np.abs(np.diff(samples[:, 3], axis=0)).max() / (T0 / 200) * T0 ** 4))
    opti = ca.Opti()
    P = [scale[r] * opti.variable(n, N + 1) for r in range(4)]  # p_r = T^r q^(r) at the nodes
    W = scale[4] * opti.variable(n, N)  # T^4 q'''' per interval
    T = T0 * opti.variable()
    opti.minimize(T)
    Phi, Gamma = transition(1.0 / N)
    for i in range(4):  # exact chain in normalised time
        nxt = sum(Phi[i, j] * P[j][:, :N] for j in range(i, 4)) + Gamma[i] * W
        opti.subject_to(P[i][:, 1:] == nxt)
    for k, q in ((0, franka.Q_START), (N, franka.Q_GOAL)):
        opti.subject_to(P[0][:, k] == q)
        for r in (1, 2, 3):
            opti.subject_to(P[r][:, k] == 0)
    limits = {1: franka.DQ_MAX, 2: franka.DDQ_MAX, 3: franka.D3Q_MAX}
    opti.subject_to(opti.bounded(franka.Q_MIN, P[0][:, 1:N], franka.Q_MAX))
    for r in range(4):  # node values and inner Bernstein coefficients, per unit of the limit
        lim = limits.get(r)
        for k in range(N):
            if r > 0 and k > 0:
                opti.subject_to(opti.bounded(-1, P[r][:, k] / (T ** r * lim), 1))
            Y = [P[i][:, k] for i in range(4)] + [W[:, k]]
            for row in bernstein_inner(r, N):
                b = sum(row[i] * Y[i] for i in range(5))
                if r == 0:
                    opti.subject_to(opti.bounded(franka.Q_MIN, b, franka.Q_MAX))
                else:
                    opti.subject_to(opti.bounded(-1, b / (T ** r * lim), 1))
    u_max, dth_max, defl_max = sea.torque_limit, sea.motor_velocity_limit, sea.deflection_limit
    for k in range(N + 1):  # motor-side rows at the nodes, u on both sides of each node
        for w, side in ((W[:, min(k, N - 1)], "right"), (W[:, k - 1] if k else None, "left")):
            if w is None or (side == "right" and k == N):
                continue
            args = [P[0][:, k]] + [P[r][:, k] / T ** r for r in (1, 2, 3)] + [w / T ** 4]
            out = flat_map_expressions(robot, sea, *args, inverse_dynamics=inverse_dynamics)
            opti.subject_to(opti.bounded(-1, out["u"] / u_max, 1))
            if side == "right" and 0 < k:
                opti.subject_to(opti.bounded(-1, out["dtheta"] / dth_max, 1))
                opti.subject_to(opti.bounded(-1, out["tau"] / (sea.stiffness * defl_max), 1))
    s = np.linspace(0, 1, N + 1)
    opti.set_initial(P[0], (franka.Q_START[:, None] + np.outer(franka.Q_GOAL - franka.Q_START, s)))
    opti.set_initial(P[1], np.repeat((franka.Q_GOAL - franka.Q_START)[:, None], N + 1, 1))
    opti.set_initial(T, T0)
    opti.subject_to(opti.bounded(0.5 * T0, T, 20 * T0))
    opti.solver("ipopt", {"expand": True, **DEFAULT_SOLVER_OPTIONS["ipopt"]})
    return opti, T, time.perf_counter() - start


def _median(values):
    values = [v for v in values if np.isfinite(v)]
    return statistics.median(values) if values else float("nan")


def run_planner(N: int, solver: str, guess: str, repeat: int, cache_dir, robot, sea, idf,
                make=franka.panda_point_to_point):
    """Build ``make(N, ...)`` and solve it ``repeat`` times from ``guess``. With
    ``guess="coarse"`` the solve time includes the coarse grid's solve (``ms / iteration``
    is that of the fine solve alone) and the build the coarse problem's."""
    t0 = time.perf_counter()
    problem = make(N=N, robot=robot, sea=sea, solver=solver, cache_dir=cache_dir,
                   inverse_dynamics=idf)
    problem._build()
    build = time.perf_counter() - t0
    times, fine, sol, status, coarse_iterations = [], [], None, None, 0
    for _ in range(repeat):
        start = problem.coarse_guess() if guess == "coarse" else guess
        if guess == "coarse":
            coarse = next(iter(problem._coarse.values()))
            coarse_iterations = int(coarse._solver.stats()["iter_count"])
        try:
            sol = problem.solve(start)
            status = sol.status
            times.append(sol.solve_time_s)
            fine.append(sol.solve_time_s - getattr(start, "solve_time_s", 0.0))
        except ocp.OCPFailed as exc:
            status, sol = exc.status, getattr(exc, "solution", None)
            times.append(float("nan"))
            fine.append(float("nan"))
    build += sum(c.build_time_s for c in problem._coarse.values())
    ok = sol is not None and sol.success
    solve = _median(times)
    return {"N": N, "method": f"PointToPoint {solver}", "guess": guess, "status": status,
            "build_s": build, "compiled_now": problem.compiled, "solve_s": solve,
            "iterations": sol.iterations if sol is not None else -1,
            "coarse_iterations": coarse_iterations,
            "ms_per_iteration": 1e3 * _median(fine) / sol.iterations if ok else float("nan"),
            "T": sol.T if ok else float("nan"),
            "worst_verify": max(sol.verify(10).values()) if ok else float("nan")}


def run_baseline(N: int, repeat: int, robot, sea, idf):
    opti, T, build = opti_baseline(N, robot, sea, idf)
    times, status, iters, value = [], None, -1, float("nan")
    for _ in range(repeat + 1):  # the first solve sets the solver up: it counts as build
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            value = float(sol.value(T))
            status = "Solve_Succeeded"
        except RuntimeError:
            status, value = opti.stats()["return_status"], float("nan")
        times.append(time.perf_counter() - t0)
        iters = opti.stats()["iter_count"]
    solve = statistics.median(times[1:])
    build += times[0] - solve
    return {"N": N, "method": "casadi.Opti baseline", "guess": "linear", "status": status,
            "build_s": build, "compiled_now": False, "solve_s": solve, "iterations": iters,
            "ms_per_iteration": 1e3 * solve / iters if iters > 0 else float("nan"), "T": value,
            "worst_verify": float("nan")}


def _iterations(row) -> str:
    coarse = row.get("coarse_iterations", 0)
    return f"{row['iterations']} + {coarse} coarse" if coarse else str(row["iterations"])


def first_build(robot, sea, idf, cache) -> float:
    """Constructor + solver set-up with the empty cache ``cache`` (derivatives generated and
    compiled, which fills it)."""
    t0 = time.perf_counter()
    problem = franka.panda_point_to_point(N=50, robot=robot, sea=sea, cache_dir=cache,
                                          inverse_dynamics=idf)
    problem._build()
    if not problem.compiled:
        raise RuntimeError("the first build did not compile (no C compiler?)")
    return time.perf_counter() - t0


def pick_place_row(N: int, cache) -> dict:
    """The pick-and-place task (``ocp.elastic_panda.pick_place_problem``: frame height and speed
    bounds, a via-point, a 1 kg payload), IPOPT from the linear guess, refined on the
    continuous motion: build, solve (with its warm re-solves), T, and the worst relative
    violation of every constraint on a 20x finer grid."""
    t0 = time.perf_counter()
    problem = elastic_panda.pick_place_problem(N, cache_dir=cache)
    problem._build()
    build = time.perf_counter() - t0
    sol = problem.solve()
    return {"N": N, "method": "Problem ipopt (pick and place)", "guess": "linear",
            "status": sol.status, "build_s": build, "compiled_now": problem.compiled,
            "solve_s": sol.solve_time_s, "iterations": sol.iterations,
            "refinements": sol.refinements, "T": sol.T,
            "worst_verify_relative": max(sol.verify(20, relative=True).values())}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, nargs="+", default=[50, 100, 200])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--baseline-repeat", type=int, default=3)
    parser.add_argument("--elastic-N", type=int, default=100,
                        help="N of the SEA-bound task (0: leave it out)")
    parser.add_argument("--elastic-repeat", type=int, default=1)
    parser.add_argument("--pick-place-N", type=int, default=60,
                        help="N of the pick-and-place task (0: leave it out)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot, sea = franka.panda_robot(), franka.panda_sea()
    idf = pc.inverse_dynamics(robot, order=2)
    cache = tempfile.mkdtemp(prefix="pga-casadi-bench-")
    first = first_build(robot, sea, idf, cache)
    print(f"first build (empty cache, compiles): {first:.1f} s", flush=True)
    rows = []
    for N in args.N:
        for solver, guess in CASES:
            row = run_planner(N, solver, guess, args.repeat, cache, robot, sea, idf)
            rows.append(row)
            print(json.dumps(row), flush=True)
        row = run_baseline(N, args.baseline_repeat, robot, sea, idf)
        rows.append(row)
        print(json.dumps(row), flush=True)
    elastic = []
    if args.elastic_N:
        elastic_sea = elastic_panda.panda_sea()
        for solver, guess in (("ipopt", "linear"), ("ipopt", "coarse"), ("fatrop", "linear"),
                              ("fatrop", "coarse")):
            row = run_planner(args.elastic_N, solver, guess, args.elastic_repeat, cache, robot,
                              elastic_sea, idf, make=elastic_panda.min_time_problem)
            elastic.append(row)
            print(json.dumps(row), flush=True)
    pick_place = pick_place_row(args.pick_place_N, cache) if args.pick_place_N else None
    if pick_place:
        print(json.dumps(pick_place), flush=True)
    base = {r["N"]: r for r in rows if r["method"].startswith("casadi.Opti")}
    for r in rows:
        b = base[r["N"]]
        r["solve_vs_opti"] = r["solve_s"] / b["solve_s"]
        r["T_rel_diff_vs_opti"] = abs(r["T"] - b["T"]) / b["T"]
    machine = {"python": platform.python_version(), "casadi": ca.__version__,
               "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "load_average": os.getloadavg(), "repeat": args.repeat,
               "baseline_repeat": args.baseline_repeat, "first_build_s": first}
    (out / "ocp.json").write_text(json.dumps({"machine": machine, "rows": rows,
                                              "elastic_rows": elastic,
                                              "pick_place_row": pick_place}, indent=2) + "\n")
    command = ("python -m benchmarks.ocp --N " + " ".join(map(str, args.N))
               + f" --repeat {args.repeat} --baseline-repeat {args.baseline_repeat}"
               + f" --elastic-N {args.elastic_N} --elastic-repeat {args.elastic_repeat}"
               + f" --pick-place-N {args.pick_place_N}")
    lines = [
        "# Panda minimum-time OCP (elastic joints): PointToPoint vs casadi.Opti",
        "",
        f"Command: `{command}`",
        "",
        f"CasADi {ca.__version__}; {os.cpu_count()} cores, shared (load average at the end "
        f"{os.getloadavg()[0]:.1f}): wall times are indicative, the ratios in the same run "
        "are the measure. Solve: median of the repeats.",
        f"First build (empty cache: point derivatives generated and compiled with gcc -O1): "
        f"{first:.1f} s. Build below: with the cache filled.",
        "",
        "| N | method | guess | status | build s | solve s | iterations | ms / iteration | "
        "T [s] | solve vs Opti | T vs Opti | worst verify(10) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['N']} | {r['method']} | {r['guess']} | {r['status']} | {r['build_s']:.2f} | "
            f"{r['solve_s']:.2f} | {_iterations(r)} | {r['ms_per_iteration']:.1f} | "
            f"{r['T']:.7f} | {r['solve_vs_opti']:.3f}x | {r['T_rel_diff_vs_opti']:.1e} | "
            f"{r['worst_verify']:.1e} |")
    if elastic:
        lines += [
            "",
            f"## The SEA-bound task: `ocp.elastic_panda.min_time_problem(N={args.elastic_N})`",
            "",
            "Motor torque, motor velocity and deflection limits active (docs/elastic-joint-"
            f"planning.md); one solve per row (`--elastic-repeat {args.elastic_repeat}`); a "
            "build marked * compiled this task's point derivatives (other actuators).",
            "",
            "| N | method | guess | status | build s | solve s | iterations | ms / iteration | "
            "T [s] | worst verify(10) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in elastic:
            lines.append(
                f"| {r['N']} | {r['method']} | {r['guess']} | {r['status']} | "
                f"{r['build_s']:.2f}{'*' if r['compiled_now'] else ''} | {r['solve_s']:.2f} | "
                f"{_iterations(r)} | "
                f"{r['ms_per_iteration']:.1f} | {r['T']:.7f} | {r['worst_verify']:.1e} |")
    if pick_place:
        r = pick_place
        lines += ["", f"## Pick and place: `ocp.elastic_panda.pick_place_problem(N={r['N']})`", "",
                  "| N | method | status | build s | solve s | iterations | refinements | T [s] | "
                  "worst verify(20), relative |", "|---|---|---|---|---|---|---|---|---|",
                  f"| {r['N']} | {r['method']} | {r['status']} | {r['build_s']:.2f}"
                  f"{'*' if r['compiled_now'] else ''} | {r['solve_s']:.2f} | {r['iterations']} | "
                  f"{r['refinements']} | {r['T']:.7f} | {r['worst_verify_relative']:.1e} |"]
    (out / "ocp.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'ocp.md'} and {out / 'ocp.json'}")


if __name__ == "__main__":
    main()
