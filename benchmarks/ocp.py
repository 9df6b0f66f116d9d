"""Benchmark: the elastic Panda minimum-time OCP with IPOPT, ruckig guess vs linear guess.

    python benchmarks/ocp.py [--N 50 100 200] [--repeat 1]

For each grid size N the NLP is built once (``build s``: CasADi functions and IPOPT setup), then
solved from the ruckig guess (time-synchronised jerk-limited trajectory under Franka's
kinematic limits, its duration initialising T) and from a naive guess (straight line in joint
space at constant velocity, T = the time the slowest joint needs at its velocity limit). Reported:
IPOPT wall time (median of ``--repeat`` solves), iterations, time per iteration, the optimal T,
and the ratio of the two solve times. Writes benchmarks/results/ocp.md and ocp.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import casadi as ca

# This file is named like the package it measures: drop its own directory from the import path
# (Python puts it first when the file runs as a script) so that `import ocp` finds the package.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import ocp  # noqa: E402
from ocp import franka  # noqa: E402


def run(N: int, guess: str, problem, repeat: int) -> dict:
    times, sol, status = [], None, None
    for _ in range(repeat):
        try:
            sol = problem.solve(guess)
            times.append(sol.solve_time_s)
            status = sol.status
        except ocp.OCPFailed as exc:
            status = exc.status
            times.append(float("nan"))
            sol = getattr(exc, "solution", None)
    wall = statistics.median(times)
    iters = sol.iterations if sol is not None else -1
    row = {"N": N, "guess": guess, "status": status, "solve_s": wall, "iterations": iters,
           "ms_per_iteration": 1e3 * wall / iters if iters > 0 else float("nan"),
           "T": sol.T if sol is not None and status == "Solve_Succeeded" else float("nan"),
           "worst_verify": (max(sol.verify(10).values())
                            if sol is not None and status == "Solve_Succeeded" else float("nan"))}
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, nargs="+", default=[50, 100, 200])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for N in args.N:
        problem = franka.panda_point_to_point(N=N)
        t0 = time.perf_counter()
        problem._build()
        build = time.perf_counter() - t0
        for guess in ("ruckig", "linear"):
            row = run(N, guess, problem, args.repeat)
            row["build_s"] = build
            rows.append(row)
            print(json.dumps(row), flush=True)
    machine = {"python": platform.python_version(), "casadi": ca.__version__,
               "cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "linear_solver": "MUMPS (IPOPT default)", "repeat": args.repeat}
    (out / "ocp.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2) + "\n")
    lines = [
        "# Panda minimum-time OCP (elastic joints, IPOPT)",
        "",
        "Command: `python benchmarks/ocp.py " + " ".join(
            ["--N", *map(str, args.N), "--repeat", str(args.repeat)]) + "`",
        "",
        f"CasADi {ca.__version__}, IPOPT with MUMPS, exact Hessian; {os.cpu_count()} cores "
        "(shared machine: wall times are indicative, ratios in the same run are the measure).",
        "Task: `ocp.franka.panda_point_to_point(N)` (Franka limits, |u| <= 87/12 Nm, "
        "K = 3000/1000 Nm/rad, B of the FR3).",
        "Both guesses run with the same variable scaling (derived from the ruckig trajectory, "
        "see docs/elastic-joint-planning.md); the comparison isolates the starting point. "
        "Most of an iteration is the exact Hessian of the flat map at the 2N + 1 sample points.",
        "",
        "| N | guess | status | build s | solve s | iterations | ms / iteration | T [s] | "
        "solve time vs ruckig | worst verify(10) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    ref = {r["N"]: r["solve_s"] for r in rows if r["guess"] == "ruckig"}
    for r in rows:
        ratio = r["solve_s"] / ref[r["N"]] if ref.get(r["N"]) else float("nan")
        lines.append(f"| {r['N']} | {r['guess']} | {r['status']} | {r['build_s']:.1f} | "
                     f"{r['solve_s']:.2f} | {r['iterations']} | {r['ms_per_iteration']:.1f} | "
                     f"{r['T']:.4f} | {ratio:.2f}x | {r['worst_verify']:.1e} |")
    (out / "ocp.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'ocp.md'} and {out / 'ocp.json'}")


if __name__ == "__main__":
    main()
