"""Residual vibration of the elastic Panda: rigid-body plan vs elasticity-aware optimal plan.

    python examples/panda_vibration.py [--N 60] [--hold 1.0]
        [--plan results/panda_min_time/solution.npz] [--out results/panda_vibration]

The same rest-to-rest motion of ``examples/panda_min_time.py`` is executed twice in simulation
on the elastic robot (Pinocchio ABA link side + motor dynamics, ``ocp.ElasticJointPlant``):

1. *rigid*: the ruckig trajectory under Franka's kinematic limits, stretched to the optimal
   duration T, with the motor torque of the rigid robot, u = M(q) q'' + c + g + B q''
   (rotor inertia included, springs ignored: no elasticity compensation);
2. *optimal*: the minimum-time plan's motor torque u(t) from the flat maps.

Both start in the elastic robot's equilibrium at q_start and hold the static goal torque
g(q_goal) after T. Plots: the link error q - q_goal after T (residual oscillation) and the
whole tracking error. Writes vibration.png, tracking.png, vibration.json, and the plan
(solution.npz/json) under --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pinocchio as pin

import ocp
from ocp import franka


def rigid_execution(robot, sea, T: float, hold: float, samples: int = 2000):
    """Simulate the ruckig trajectory of duration T with rigid-body motor torques."""
    plant = ocp.ElasticJointPlant(robot, sea)
    model, data = plant.model, plant.data
    traj = ocp.RuckigTrajectory((franka.Q_START, np.zeros(7), np.zeros(7)),
                                (franka.Q_GOAL, np.zeros(7), np.zeros(7)),
                                franka.DQ_MAX, franka.DDQ_MAX, franka.D3Q_MAX, minimum_duration=T)

    def rigid_torque(q, dq, ddq):
        return pin.rnea(model, data, q, dq, ddq) + sea.motor_inertia * ddq

    g_start = rigid_torque(franka.Q_START, np.zeros(7), np.zeros(7))
    g_goal = rigid_torque(franka.Q_GOAL, np.zeros(7), np.zeros(7))

    def u_of_t(t):
        if t >= traj.duration:
            return g_goal
        q, dq, ddq = (np.asarray(v) for v in traj.trajectory.at_time(float(t))[:3])
        return rigid_torque(q, dq, ddq)

    x0 = np.concatenate([franka.Q_START, np.zeros(7),
                         franka.Q_START + g_start / sea.stiffness, np.zeros(7)])
    t_eval = np.linspace(0.0, traj.duration + hold, samples + 1)
    # max_step resolves the jerk switches of ruckig inside the input
    t, X = plant.simulate(u_of_t, x0, traj.duration + hold, t_eval=t_eval,
                          max_step=traj.duration / 400, rtol=1e-9, atol=1e-9)
    plan = traj.sample(np.minimum(t, traj.duration))[:, 0]
    return t, X[:, :7], plan, traj.duration


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--N", type=int, default=60)
    parser.add_argument("--hold", type=float, default=1.0, help="simulated time after T [s]")
    parser.add_argument("--plan", default=None, help="reuse a saved optimal plan (.npz)")
    parser.add_argument("--out", default="results/panda_vibration")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    robot, sea = franka.panda_robot(), franka.panda_sea()
    if args.plan:
        solution = ocp.Solution.load(args.plan, robot)
        print(f"loaded the optimal plan {args.plan}: T = {solution.T:.4f} s")
    else:
        solution = franka.panda_point_to_point(N=args.N, robot=robot, sea=sea).solve()
        print(f"optimal plan: T = {solution.T:.4f} s, {solution.iterations} iterations")
    solution.save(out / "solution")
    T = solution.T

    sim = ocp.simulate(solution, hold=args.hold)
    t_r, q_r, plan_r, T_r = rigid_execution(robot, sea, T, args.hold)
    after_r = t_r >= T_r
    after_o = sim.t >= T
    res_r = np.abs(q_r[after_r] - franka.Q_GOAL)
    res_o = np.abs(sim.q[after_o] - franka.Q_GOAL)
    result = {
        "T": T, "ruckig_T": T_r,
        "rigid_residual_max_rad": float(res_r.max()),
        "optimal_residual_max_rad": float(res_o.max()),
        "rigid_tracking_max_rad": float(np.abs(q_r - plan_r).max()),
        "optimal_tracking_max_rad": sim.deviation,
        "rigid_residual_per_joint_rad": res_r.max(0).tolist(),
        "optimal_residual_per_joint_rad": res_o.max(0).tolist(),
    }
    print(f"residual oscillation after T (max |q - q_goal|): rigid plan "
          f"{result['rigid_residual_max_rad']:.2e} rad, optimal plan "
          f"{result['optimal_residual_max_rad']:.2e} rad")
    print(f"tracking error during the motion: rigid {result['rigid_tracking_max_rad']:.2e} rad, "
          f"optimal {result['optimal_tracking_max_rad']:.2e} rad")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, figsize=(10, 9), sharex=True)
    axes = axes.ravel()
    for j in range(7):
        ax = axes[j]
        ax.plot(t_r[after_r] - T_r, 1e3 * (q_r[after_r, j] - franka.Q_GOAL[j]),
                label="rigid plan (ruckig)")
        ax.plot(sim.t[after_o] - T, 1e3 * (sim.q[after_o, j] - franka.Q_GOAL[j]),
                label="optimal plan")
        ax.set_title(robot.joint_names[j], fontsize=9)
        ax.set_ylabel("q - q_goal [mrad]")
        ax.grid(alpha=0.3)
    axes[7].set_visible(False)
    axes[0].legend(fontsize=8)
    for ax in axes[5:7]:
        ax.set_xlabel("t - T [s]")
    fig.suptitle(f"elastic Panda at the goal: residual oscillation after T = {T:.3f} s")
    fig.tight_layout()
    fig.savefig(out / "vibration.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(t_r, np.abs(q_r - plan_r).max(1) + 1e-16, label="rigid plan: max_j |q - q_plan|")
    ax.semilogy(sim.t, np.abs(sim.q - sim.q_plan).max(1) + 1e-16,
                label="optimal plan: max_j |q - q_plan|")
    ax.axvline(T, color="k", lw=0.8, ls=":")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("link error [rad]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=110)
    plt.close(fig)
    (out / "vibration.json").write_text(json.dumps(result, indent=2) + "\n")
    names = ("vibration.png", "tracking.png", "vibration.json", "solution.npz", "solution.json")
    for name in names:
        print(f"wrote {out / name}")
    return result


if __name__ == "__main__":
    main()
