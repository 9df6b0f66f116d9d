"""Minimum motor energy motion of a UR5 with series elastic actuators, in a fixed time.

    python examples/ur5_min_energy.py [--N 40] [--T 2.0] [--out results/ur5_min_energy]

The UR5 of example-robot-data with assumed actuators (UR publishes neither joint stiffness nor
rotor inertia): K = 2000 Nm/rad on the three large joints, 800 Nm/rad on the wrist; reflected
motor inertia B = 0.3 kg m^2 (large) and 0.05 kg m^2 (wrist). Limits: the URDF's joint ranges
and velocities, |u| and |tau| <= the URDF efforts (150, 150, 150, 28, 28, 28) Nm, |theta'| <=
the joint velocity limit, and assumed |q''| <= 8 rad/s^2, |q'''| <= 200 rad/s^3.
The objective is int u^T u dt over the fixed duration T, rest to rest.

Writes q_theta.png, motor_torque.png, deflection.png, motor_velocity.png, animation.html,
solution.npz, solution.json and check.json under --out.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ocp
import pga_casadi as pc
from ocp.animation import write_animation
from ocp.plots import plot_solution
from ocp.solution import write_results

STIFFNESS = [2000.0, 2000.0, 2000.0, 800.0, 800.0, 800.0]
MOTOR_INERTIA = [0.3, 0.3, 0.3, 0.05, 0.05, 0.05]
Q_START = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
Q_GOAL = [1.2, -0.9, 0.8, -1.2, -0.9, 0.6]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--N", type=int, default=40)
    parser.add_argument("--T", type=float, default=2.0, help="fixed duration [s]")
    parser.add_argument("--out", default="results/ur5_min_energy")
    args = parser.parse_args(argv)
    out = Path(args.out)

    robot = pc.RobotModel.from_example_robot_data("ur5")
    sea = ocp.SEAParameters(robot.n, stiffness=STIFFNESS, motor_inertia=MOTOR_INERTIA,
                            torque_limit=robot.effort_limit,
                            motor_velocity_limit=robot.velocity_limit,
                            spring_torque_limit=robot.effort_limit)
    problem = ocp.PointToPoint(robot, sea, Q_START, Q_GOAL, N=args.N, objective="energy",
                               T=args.T, acceleration_limit=8.0, jerk_limit=200.0)
    solution = problem.solve("ruckig")
    print(f"IPOPT: {solution.status}, {solution.iterations} iterations, "
          f"{solution.solve_seconds:.2f} s (NLP built in {problem.build_seconds:.1f} s)")
    print(f"motor energy int u^T u dt = {solution.objective:.2f} N^2 m^2 s over T = {solution.T} s")
    # the ruckig guess, for comparison: same T, no knowledge of the elasticity
    guess = ocp.Solution(robot, sea, problem.limits, problem.ruckig_guess().trajectory)
    fine = guess.on_intervals(20)
    simpson = np.ones(21)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    w = np.tile(simpson / 3, guess.N) * guess.h / 20
    guess_energy = float(np.sum(w[:, None] * fine["u"] ** 2))
    print(f"the ruckig trajectory stretched to T needs int u^T u dt = {guess_energy:.2f}")
    worst = solution.verify(samples=10)
    name = max(worst, key=worst.get)
    print(f"verify(samples=10): worst violation {worst[name]:.2e} ({name})")
    sim = ocp.simulate(solution, hold=0.3)
    print(f"open-loop simulation: max |q - q_plan| = {sim.deviation:.2e} rad")
    paths = plot_solution(solution, out, title=f"elastic UR5, minimum energy, T = {solution.T} s")
    t = np.linspace(0.0, solution.T, int(np.ceil(solution.T * 100)) + 1)
    paths.append(write_animation(robot, t, solution.evaluate(t)["q"], out / "animation.html"))
    check = {"energy": solution.objective, "ruckig_energy": guess_energy, "T": solution.T,
             "iterations": solution.iterations, "solve_seconds": solution.solve_seconds,
             "verify": worst, "simulate_deviation": sim.deviation,
             "simulate_residual": sim.residual}
    write_results(solution, out, check, paths)
    return check


if __name__ == "__main__":
    main()
