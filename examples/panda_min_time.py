"""Minimum-time rest-to-rest motion of a Franka Panda with series elastic actuators.

    python examples/panda_min_time.py [--N 60] [--out results/panda_min_time]

The elastic Panda of ``ocp.franka``: K = 3000 Nm/rad (joints 1-4) and 1000 Nm/rad (joints
5-7), reflected motor inertias B of the FR3, Franka's joint position, velocity, acceleration and
jerk limits, |u| <= (87, 87, 87, 87, 12, 12, 12) Nm, |theta'| <= the joint velocity limit,
|theta - q| <= 0.05 rad. IPOPT starts from the ruckig trajectory. The plan is then checked on a
10x finer grid (``Solution.verify``) and by simulating its motor torque open loop on the
elastic robot with Pinocchio's ABA (``ocp.simulate``).

Writes q_theta.png, motor_torque.png, deflection.png, motor_velocity.png, solution.npz,
solution.json and check.json under --out.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import ocp
from ocp import franka
from ocp.plots import plot_solution
from ocp.solution import write_results


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--N", type=int, default=60, help="number of intervals (default 60)")
    parser.add_argument("--out", default="results/panda_min_time", help="output directory")
    args = parser.parse_args(argv)
    out = Path(args.out)

    t0 = time.perf_counter()
    problem = franka.panda_point_to_point(N=args.N)
    guess = problem.ruckig_guess()
    print(f"ruckig guess: T = {guess.T:.4f} s (rigid, kinematic limits only)")
    solution = problem.solve(guess)
    print(f"built the NLP in {problem.build_time_s:.1f} s; IPOPT: {solution.status}, "
          f"{solution.iterations} iterations, {solution.solve_time_s:.2f} s")
    print(f"minimum time T = {solution.T:.4f} s")
    worst = solution.verify(refine=10)
    name = max(worst, key=worst.get)
    print(f"verify(refine=10): worst violation {worst[name]:.2e} ({name})")
    sim = ocp.simulate(solution, hold=0.5)
    print(f"open-loop simulation (Pinocchio ABA): max |q - q_plan| = {sim.deviation:.2e} rad, "
          f"max |theta - theta_plan| = {sim.deviation_theta:.2e} rad, "
          f"residual after T = {sim.residual:.2e} rad")
    title = f"elastic Panda, minimum time T = {solution.T:.3f} s"
    paths = plot_solution(solution, out, title=title)
    check = {"T": solution.T, "iterations": solution.iterations,
             "solve_time_s": solution.solve_time_s, "build_time_s": problem.build_time_s,
             "ruckig_T": guess.T, "verify": worst, "worst_verify": worst[name],
             "simulate_deviation": sim.deviation, "simulate_deviation_theta": sim.deviation_theta,
             "simulate_residual": sim.residual, "wall_time_s": time.perf_counter() - t0}
    write_results(solution, out, check, paths)
    return check


if __name__ == "__main__":
    main()
