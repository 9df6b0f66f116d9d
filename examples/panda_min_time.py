"""Minimum-time motion of a Franka Panda with series elastic actuators, where the springs decide.

    python examples/panda_min_time.py [--N 100] [--solver fatrop] [--all-figures] [--animation]
        [--rigid-controller-limits] [--out results/panda_min_time]

The Panda of ``ocp.panda`` with its compliant drives: springs of K = 1000 Nm/rad (joints 1-4) and
300 Nm/rad (joints 5-7) with |theta - q| <= 0.05 rad, Franka's motor torque limits and joint
velocity limits for the motors, and on the link side only what a robot with SEA has: the
joint range and the link velocity limit (``--rigid-controller-limits`` adds the acceleration
and jerk limits of Franka's rigid-joint controller). Three steps:

1. the plan: minimum time under all limits (``ocp.panda.min_time_problem``);
2. where each limit is active, and the plan checked on the continuous motion: every limit on
   a 20x finer grid (``Solution.verify``) and open loop on the elastic robot with Pinocchio's
   ABA (``ocp.simulate``);
3. the figures: active_limits.png (every limit's usage over time) and q_theta.png (link and
   motor angles); ``--all-figures`` adds motor_torque.png, deflection.png and
   motor_velocity.png, ``--animation`` the offline animation.html.

Writes them, solution.npz/json and check.json under --out. The same task planned for rigid
joints and both plans run on the elastic robot: ``examples/panda_rigid_vs_elastic.py``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import ocp
from ocp import panda
from ocp.animation import write_animation
from ocp.plots import plot_active_limits, plot_solution
from ocp.solution import write_results


def active_table(active: list, T: float) -> list:
    """The spans of :meth:`ocp.Solution.active_limits` per limit and joint: how many, the
    fraction of T they cover, the first and last active time, the peak usage."""
    groups = {}
    for row in active:
        groups.setdefault((row["limit"], row["joint"]), []).append(row)
    return [{"limit": limit, "joint": joint, "spans": len(rows),
             "fraction": sum(r["end"] - r["start"] for r in rows) / T,
             "first": rows[0]["start"], "last": rows[-1]["end"],
             "peak": max(r["peak"] for r in rows)}
            for (limit, joint), rows in sorted(groups.items())]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=100, help="number of intervals (default 100)")
    # fatrop: on this task 0.41x IPOPT's solve time at N = 100 (benchmarks/results/sea_levers.md)
    parser.add_argument("--solver", default="fatrop", choices=ocp.problem.SOLVERS)
    parser.add_argument("--rigid-controller-limits", action="store_true",
                        help="add Franka's acceleration and jerk limits")
    parser.add_argument("--all-figures", action="store_true",
                        help="also motor_torque.png, deflection.png and motor_velocity.png")
    parser.add_argument("--animation", action="store_true", help="also animation.html")
    parser.add_argument("--out", default="results/panda_min_time", help="output directory")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    robot = panda.panda_robot()
    problem = panda.min_time_problem(args.N, robot=robot, solver=args.solver,
                                     rigid_controller_limits=args.rigid_controller_limits)
    plan = problem.solve()
    print(f"plan: T = {plan.T:.4f} s ({args.solver}: {plan.status}, {plan.iterations} "
          f"iterations, {plan.solve_seconds:.2f} s; build {problem.build_seconds:.1f} s)")

    table = active_table(plan.active_limits(threshold=0.99), plan.T)
    print("\nactive limits (usage >= 0.99 of the limit, 10x finer grid):")
    print(f"{'limit':<12} {'joint':<13} {'spans':>5} {'time active':>11} {'first [s]':>9} "
          f"{'last [s]':>9} {'peak':>6}")
    for r in table:
        print(f"{r['limit']:<12} {r['joint']:<13} {r['spans']:5d} {r['fraction']:10.1%} "
              f"{r['first']:9.3f} {r['last']:9.3f} {r['peak']:6.3f}")

    worst = plan.verify(samples=20, relative=True)  # in units of the bound crossed
    name = max(worst, key=worst.get)
    print(f"\nverify(samples=20): worst relative violation {worst[name]:.2e} ({name}; "
          f"{plan.refinements} refinements)")
    sim = ocp.simulate(plan, hold=0.3)
    print(f"open loop on Pinocchio's ABA: max |q - q_plan| = {sim.deviation:.2e} rad, "
          f"max |theta - theta_plan| = {sim.deviation_theta:.2e} rad, residual after T "
          f"{sim.residual:.2e} rad")

    title = f"elastic Panda, minimum time T = {plan.T:.3f} s"
    paths = [plot_active_limits(plan, out, title=title + ": limit usage"),
             *plot_solution(plan, out, title=title,
                            figures=None if args.all_figures else ("q_theta",))]
    if args.animation:
        t = np.linspace(0.0, plan.T, int(np.ceil(plan.T * 200)) + 1)
        paths.append(write_animation(robot, np.r_[t, plan.T + 0.5],
                                     np.vstack([plan.evaluate(t)["q"], plan.q[-1]]),
                                     out / "animation.html"))
    check = {"T": plan.T, "iterations": plan.iterations, "solver": args.solver,
             "solve_seconds": plan.solve_seconds, "build_seconds": problem.build_seconds,
             "active_limits": table, "verify": worst, "simulate_deviation": sim.deviation,
             "simulate_deviation_theta": sim.deviation_theta, "simulate_residual": sim.residual,
             "wall_seconds": time.perf_counter() - t0}
    write_results(plan, out, check, paths)
    return check


if __name__ == "__main__":
    main()
