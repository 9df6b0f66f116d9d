"""Residual vibration of the elastic Panda: rigid-body plan vs elasticity-aware optimal plan.

    python examples/panda_vibration.py [--N 60] [--hold 0.6]
        [--plan results/panda_min_time/solution.npz] [--out results/panda_vibration]

The rest-to-rest motion of ``examples/panda_min_time.py`` is executed twice in simulation on the
elastic robot (``ocp.ElasticJointPlant``: Pinocchio's ABA on the link side, motor dynamics), both
with the same motor-position PD loop that SEA drives have (the motors alone cannot hold a pose
open loop: a constant torque has no position stiffness),

    u = u_ff(t) + Kp (theta_ref(t) - theta) + Kd (theta_ref'(t) - theta'),
    Kp = B wc^2, Kd = 2 zeta wc B, wc = 40 rad/s, zeta = 0.7:

1. *rigid*: the ruckig trajectory under Franka's kinematic limits, stretched to the optimal
   duration T, with the rigid-robot torque u_ff = M(q) q'' + c + g + B q'' and theta_ref = q
   (springs ignored: no elasticity compensation);
2. *optimal*: the minimum-time plan's u_ff(t) and theta_ref(t) from the flat maps.

After T both hold their goal (u_ff = g(q_goal)). Plots: the link error q - q_goal after T
(residual oscillation) and the tracking error over the whole run. Writes vibration.png,
tracking.png, animation.html (the optimal plan as executed), vibration.json and the plan
(solution.npz/json) under --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pinocchio as pin

import ocp
from ocp import panda
from ocp.animation import write_animation
from ocp.simulate import track

WC, ZETA = 40.0, 0.7  # motor PD loop: bandwidth [rad/s] and damping


def execute(plant, reference, x0, breaks):
    """The motor PD loop on the plant (``ocp.simulate.track``): times and states."""
    run = track(plant, reference, x0, breaks, WC, ZETA)
    return run.t, np.hstack([run.q, run.dq, run.theta, run.dtheta])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--N", type=int, default=60)
    parser.add_argument("--hold", type=float, default=0.6, help="simulated time after T [s]")
    parser.add_argument("--plan", default=None, help="reuse a saved optimal plan (.npz)")
    parser.add_argument("--out", default="results/panda_vibration")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    robot, sea = panda.panda_robot(), panda.stiff_sea()
    if args.plan:
        solution = ocp.Solution.load(args.plan, robot)
        print(f"loaded the optimal plan {args.plan}: T = {solution.T:.4f} s")
    else:
        solution = panda.kinematics_bound_problem(N=args.N, robot=robot, sea=sea).solve()
        print(f"optimal plan: T = {solution.T:.4f} s, {solution.iterations} iterations")
    solution.save(out / "solution")
    T, K = solution.T, sea.stiffness
    plant = ocp.ElasticJointPlant(robot, sea)
    model, data = plant.model, plant.data
    zero = np.zeros(7)

    def rigid_torque(q, dq, ddq):
        return pin.rnea(model, data, q, dq, ddq) + sea.motor_inertia * ddq

    # 1. rigid plan: ruckig + rigid inverse dynamics, theta_ref = q
    traj = ocp.RuckigTrajectory((panda.Q_START, zero, zero), (panda.Q_GOAL, zero, zero),
                                panda.DQ_MAX, panda.DDQ_MAX, panda.D3Q_MAX, minimum_duration=T)
    g_goal = rigid_torque(panda.Q_GOAL, zero, zero)

    def rigid_reference(t):
        if t >= traj.duration:
            return g_goal, panda.Q_GOAL, zero
        q, dq, ddq = (np.asarray(v) for v in traj.trajectory.at_time(float(t))[:3])
        return rigid_torque(q, dq, ddq), q, dq

    g_start = rigid_torque(panda.Q_START, zero, zero)
    x0 = np.concatenate([panda.Q_START, zero, panda.Q_START + g_start / K, zero])
    switches = sorted({float(t) for s in traj._switch for t in s if 0 < t < traj.duration})
    breaks_r = [0.0, *switches, traj.duration, traj.duration + args.hold]
    t_r, X_r = execute(plant, rigid_reference, x0, breaks_r)
    plan_r = traj.sample(np.minimum(t_r, traj.duration))[:, 0]

    # 2. optimal plan: flat-map torque and motor angle
    hold_o = (solution.tau[-1], solution.theta[-1], zero)

    def optimal_reference(t):
        if t >= T:
            return hold_o
        v = solution.evaluate([min(t, T)])
        return v["u"][0], v["theta"][0], v["dtheta"][0]

    start = solution.evaluate([0.0])
    x0 = np.concatenate([start["q"][0], start["dq"][0], start["theta"][0], start["dtheta"][0]])
    breaks_o = [*solution.t, T + args.hold]
    t_o, X_o = execute(plant, optimal_reference, x0, breaks_o)
    plan_o = np.vstack([solution.evaluate(np.minimum(t_o[t_o < T], T))["q"],
                        np.tile(solution.q[-1], (int(np.sum(t_o >= T)), 1))])

    q_r, q_o = X_r[:, :7], X_o[:, :7]
    after_r, after_o = t_r >= traj.duration, t_o >= T
    res_r = np.abs(q_r[after_r] - panda.Q_GOAL)
    res_o = np.abs(q_o[after_o] - panda.Q_GOAL)
    # oscillation about the final value (the rigid plan also leaves a static offset g/K)
    osc_r = np.ptp(q_r[t_r >= traj.duration + args.hold / 2], axis=0) / 2
    osc_o = np.ptp(q_o[t_o >= T + args.hold / 2], axis=0) / 2
    result = {
        "T": T, "ruckig_T": traj.duration, "pd_bandwidth_rad_s": WC, "pd_damping": ZETA,
        "rigid_residual_max_rad": float(res_r.max()),
        "optimal_residual_max_rad": float(res_o.max()),
        "rigid_oscillation_amplitude_rad": float(osc_r.max()),
        "optimal_oscillation_amplitude_rad": float(osc_o.max()),
        "rigid_tracking_max_rad": float(np.abs(q_r - plan_r).max()),
        "optimal_tracking_max_rad": float(np.abs(q_o - plan_o).max()),
        "rigid_residual_per_joint_rad": res_r.max(0).tolist(),
        "optimal_residual_per_joint_rad": res_o.max(0).tolist(),
    }
    print(f"after T, max |q - q_goal|: rigid plan {result['rigid_residual_max_rad']:.2e} rad, "
          f"optimal plan {result['optimal_residual_max_rad']:.2e} rad")
    print(f"oscillation amplitude in the second half of the hold: rigid "
          f"{result['rigid_oscillation_amplitude_rad']:.2e} rad, optimal "
          f"{result['optimal_oscillation_amplitude_rad']:.2e} rad")
    print(f"tracking error during the motion: rigid {result['rigid_tracking_max_rad']:.2e} rad, "
          f"optimal {result['optimal_tracking_max_rad']:.2e} rad")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, figsize=(10, 9), sharex=True)
    axes = axes.ravel()
    for j in range(7):
        ax = axes[j]
        ax.plot(t_r[after_r] - traj.duration, 1e3 * (q_r[after_r, j] - panda.Q_GOAL[j]),
                label="rigid plan (ruckig + rigid torque)")
        ax.plot(t_o[after_o] - T, 1e3 * (q_o[after_o, j] - panda.Q_GOAL[j]),
                label="optimal elastic plan")
        ax.set_title(robot.joint_names[j], fontsize=9)
        ax.set_ylabel("q - q_goal [mrad]")
        ax.grid(alpha=0.3)
    axes[7].set_visible(False)
    axes[0].legend(fontsize=8)
    for ax in axes[5:7]:
        ax.set_xlabel("t - T [s]")
    fig.suptitle(f"elastic Panda at the goal after T = {T:.3f} s (same motor PD loop)")
    fig.tight_layout()
    fig.savefig(out / "vibration.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(t_r, np.abs(q_r - plan_r).max(1) + 1e-16, label="rigid plan: max_j |q - q_plan|")
    ax.semilogy(t_o, np.abs(q_o - plan_o).max(1) + 1e-16,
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
    write_animation(robot, t_o, q_o, out / "animation.html")  # the optimal plan as executed
    names = ("vibration.png", "tracking.png", "animation.html", "vibration.json", "solution.npz",
             "solution.json")
    for name in names:
        print(f"wrote {out / name}")
    return result


if __name__ == "__main__":
    main()
