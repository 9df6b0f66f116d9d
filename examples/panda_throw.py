"""An explosive motion only an elastic-joint planner can make: the Panda's elbow faster than
its motor.

    python examples/panda_throw.py [--N 60] [--factor 1.4] [--out results/panda_throw]

The Panda of ``ocp.panda`` with its compliant drives (K = 1000 Nm/rad on joint 4, |theta - q| <= 0.05
rad, motor velocity limit 2.175 rad/s): in minimum time, joint 4 swings from the ready pose to
q4 = -1.2 rad and arrives at ``--factor`` times its motor velocity limit (the other joints at
rest; acceleration and jerk at the end free). Since theta' = q' + tau' / K, the link can only
outrun its motor while the spring unloads (tau' < 0 with q' > 0): the plan winds the spring
up against the link and releases it at the end. A rigid robot has theta' = q' and cannot do
this at all.

The link speed reached is checked by the independent simulation (Pinocchio's ABA under the
plan's motor torque, ``ocp.simulate``). Writes throw.png, animation.html, solution.npz/json
and check.json under --out.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import ocp
from ocp import panda
from ocp.animation import write_animation
from ocp.solution import write_results


def plot_throw(solution: ocp.Solution, sim, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    j, sea = panda.THROW_JOINT, solution.sea
    v = solution.on_intervals(10)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    axes[0].plot(v["t"], v["dq"][:, j], label="link q' (plan)")
    axes[0].plot(sim.t, sim.dq[:, j], "k:", label="link q' (Pinocchio simulation)")
    axes[0].plot(v["t"], v["dtheta"][:, j], label="motor theta' (plan)")
    axes[0].axhline(sea.motor_velocity_limit[j], color="r", ls="--", lw=0.8,
                    label="motor velocity limit")
    axes[0].axhline(-sea.motor_velocity_limit[j], color="r", ls="--", lw=0.8)
    axes[0].set_ylabel("[rad/s]")
    axes[1].plot(v["t"], 1e3 * (v["theta"][:, j] - v["q"][:, j]), label="theta - q")
    for s in (1, -1):
        axes[1].axhline(s * 1e3 * sea.deflection_limit[j], color="r", ls="--", lw=0.8)
    axes[1].set_ylabel("deflection [mrad]")
    axes[2].plot(v["t"], v["u"][:, j], label="motor torque u")
    axes[2].plot(v["t"], v["tau"][:, j], label="spring torque tau")
    for s in (1, -1):
        axes[2].axhline(s * sea.torque_limit[j], color="r", ls="--", lw=0.8)
    axes[2].set_ylabel("[Nm]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"elastic Panda, joint 4 arrives at {solution.dq[-1, j]:.3f} rad/s "
                 f"(motor limit {sea.motor_velocity_limit[j]:.3f} rad/s), T = {solution.T:.3f} s")
    fig.tight_layout()
    path = out / "throw.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=60)
    parser.add_argument("--factor", type=float, default=panda.THROW_SPEED_FACTOR,
                        help="link speed at the end / motor velocity limit")
    parser.add_argument("--out", default="results/panda_throw")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    problem = panda.throw_problem(args.N, speed_factor=args.factor)
    solution = problem.solve("ruckig")  # the linear guess takes IPOPT several times longer
    j, sea = panda.THROW_JOINT, problem.sea
    limit = sea.motor_velocity_limit[j]
    print(f"throw plan: T = {solution.T:.4f} s ({solution.status}, {solution.iterations} "
          f"iterations, {solution.solve_seconds:.2f} s)")
    print(f"planned link speed of joint 4 at T: {solution.dq[-1, j]:.4f} rad/s = "
          f"{solution.dq[-1, j] / limit:.3f} x the motor velocity limit {limit:.4f} rad/s "
          f"(motor at T: {solution.dtheta[-1, j]:.4f} rad/s)")
    sim = ocp.simulate(solution)
    speed = float(sim.dq[-1, j])
    print(f"simulated (Pinocchio ABA, the plan's motor torque open loop): {speed:.6f} rad/s "
          f"= {speed / limit:.3f} x the motor limit; max |q - q_plan| = {sim.deviation:.2e} rad")
    worst = solution.verify(samples=10)
    print("verify(samples=10): " + ", ".join(f"{k} {v:.2e}" for k, v in worst.items()))
    usage = solution.limit_usage(10)[1]
    peaks = {k: float(np.nanmax(u[:, j])) for k, u in usage.items()}
    print("joint 4 peak usage of its limits: "
          + ", ".join(f"{k} {v:.3f}" for k, v in peaks.items()))
    stored = 0.5 * sea.stiffness[j] * np.max(np.abs(solution.theta[:, j] - solution.q[:, j])) ** 2
    t = np.linspace(0.0, solution.T, int(np.ceil(solution.T * 200)) + 1)
    paths = [plot_throw(solution, sim, out),
             write_animation(solution.robot, t, solution.evaluate(t)["q"],
                             out / "animation.html")]
    check = {"T": solution.T, "iterations": solution.iterations,
             "planned_link_speed": float(solution.dq[-1, j]),
             "simulated_link_speed": speed, "motor_velocity_limit": float(limit),
             "speed_over_motor_limit": speed / float(limit),
             "motor_speed_at_T": float(solution.dtheta[-1, j]),
             "peak_spring_energy_J": float(stored), "joint4_peak_usage": peaks,
             "verify": worst, "simulate_deviation": sim.deviation}
    write_results(solution, out, check, paths)
    return check


if __name__ == "__main__":
    main()
