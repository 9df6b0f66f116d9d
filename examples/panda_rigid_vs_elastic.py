"""The elastic Panda's minimum-time plan against the rigid-joint plan, both run on the elastic robot.

    python examples/panda_rigid_vs_elastic.py [--N 100] [--solver fatrop] [--hold 0.6]
        [--rigid-controller-limits] [--out results/panda_rigid_vs_elastic]

The task and the robot of ``examples/panda_min_time.py`` (``ocp.panda.min_time_problem`` with
the compliant drives of ``ocp.panda.compliant_sea``). Three steps:

1. the elastic plan: minimum time under all limits;
2. the rigid plan: the same task for rigid joints (K = 1e7 Nm/rad, so that the motor torque is
   the rigid-body torque M q'' + c + g + B q'');
3. both executed on the elastic robot with the same motor PD loop (``ocp.simulate.track``,
   40 rad/s, damping 0.7): the rigid plan with theta_ref = q (it knows no springs), the
   elastic plan with its theta(t); then both hold the goal. Reported: the peak of every limit
   during the motion (applied torque, motor velocity, deflection), the tracking error and the
   residual vibration after T.

Writes execution.png, animation.html (the elastic plan, offline), the elastic plan's
solution.npz/json and check.json under --out.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

import ocp
from ocp import panda
from ocp.animation import write_animation
from ocp.simulate import PlanInterpolant, track
from ocp.solution import write_results

WC, ZETA = 40.0, 0.7  # the motor PD loop: bandwidth [rad/s] and damping


def execute(solution: ocp.Solution, plant, hold: float, knows_springs: bool):
    """The plan through the motor PD loop on ``plant`` from the elastic robot's rest at the
    start; after T the goal is held (the plan's final torque and motor angle)."""
    T, zero = solution.T, np.zeros(solution.n)
    end = solution.evaluate([T])
    theta_end = end["theta"][0] if knows_springs else end["q"][0]
    plan = PlanInterpolant(solution, ("u", "theta", "dtheta") if knows_springs else ("u", "q", "dq"))

    def reference(t):
        if t >= T:
            return solution.tau[-1], theta_end, zero
        return plan(t)

    # at rest the spring holds the link: tau = g(q_start), whichever joints planned it
    x0 = np.concatenate([solution.q[0], zero, solution.q[0] + solution.tau[0] / plant.sea.stiffness,
                         zero])
    return track(plant, reference, x0, [*solution.t, T + hold], WC, ZETA)


def measures(run, solution: ocp.Solution, sea, hold: float) -> dict:
    """Peaks against the elastic robot's limits, tracking error, residual vibration."""
    T = solution.T
    during, after = run.t <= T, run.t >= T + hold / 2
    plan_q = np.vstack([solution.evaluate(np.minimum(run.t[during], T))["q"],
                        np.tile(solution.q[-1], (int(np.sum(~during)), 1))])
    deflection = np.abs(run.theta - run.q)
    return {
        "peak_u_over_limit": float(np.max(np.abs(run.u[during]) / sea.torque_limit)),
        "peak_dtheta_over_limit": float(np.max(np.abs(run.dtheta[during])
                                               / sea.motor_velocity_limit)),
        "peak_deflection_rad": float(np.max(deflection)),
        "peak_deflection_over_limit": float(np.max(deflection / sea.deflection_limit)),
        "tracking_max_rad": float(np.max(np.abs(run.q - plan_q)[during])),
        "residual_amplitude_rad": float(np.max(np.ptp(run.q[after], axis=0) / 2)),
        "final_error_rad": float(np.max(np.abs(run.q[-1] - solution.q[-1]))),
    }


def plot_execution(runs: dict, plans: dict, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    sea = panda.compliant_sea()
    for label, run in runs.items():
        axes[0].semilogy(run.t, np.max(np.abs(run.q - plans[label].q[-1]), axis=1) + 1e-16,
                         label=f"{label} plan (T = {plans[label].T:.3f} s)")
        axes[1].plot(run.t, np.max(np.abs(run.theta - run.q) / sea.deflection_limit, axis=1),
                     label=label)
        axes[2].plot(run.t, np.max(np.abs(run.u) / sea.torque_limit, axis=1), label=label)
    axes[0].set_ylabel("max_j |q - q_goal| [rad]")
    axes[1].set_ylabel("max_j deflection / limit")
    axes[2].set_ylabel("max_j |u| / limit")
    for ax in axes[1:]:
        ax.axhline(1.0, color="r", lw=0.8, ls="--")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("both plans on the elastic Panda, same motor PD loop")
    fig.tight_layout()
    path = out / "execution.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=100, help="number of intervals (default 100)")
    # fatrop: on this task 0.41x IPOPT's solve time at N = 100 (benchmarks/results/sea_levers.md)
    parser.add_argument("--solver", default="fatrop", choices=ocp.problem.SOLVERS)
    parser.add_argument("--hold", type=float, default=0.6, help="simulated time after T [s]")
    parser.add_argument("--rigid-controller-limits", action="store_true",
                        help="add Franka's acceleration and jerk limits")
    parser.add_argument("--out", default="results/panda_rigid_vs_elastic", help="output directory")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    robot, sea = panda.panda_robot(), panda.compliant_sea()
    options = dict(robot=robot, solver=args.solver,
                   rigid_controller_limits=args.rigid_controller_limits)

    problem = panda.min_time_problem(args.N, sea=sea, **options)
    rigid_problem = panda.min_time_problem(args.N, sea=panda.rigid_sea(), **options)
    # on a cold cache the rigid plan's library compiles beside the elastic plan's
    with ThreadPoolExecutor(1) as pool:
        rigid_built = pool.submit(rigid_problem.build)
        elastic = problem.solve()
        rigid_built.result()
    print(f"elastic plan: T = {elastic.T:.4f} s ({args.solver}: {elastic.status}, "
          f"{elastic.iterations} iterations, {elastic.solve_seconds:.2f} s; build "
          f"{problem.build_seconds:.1f} s)")
    rigid = rigid_problem.solve()
    print(f"rigid plan:   T = {rigid.T:.4f} s (the same task with rigid joints)")

    plant = ocp.ElasticJointPlant(robot, sea)
    runs = {"rigid": execute(rigid, plant, args.hold, knows_springs=False),
            "elastic": execute(elastic, plant, args.hold, knows_springs=True)}
    plans = {"rigid": rigid, "elastic": elastic}
    executed = {label: measures(run, plans[label], sea, args.hold) for label, run in runs.items()}
    print("\non the elastic robot, same motor PD loop:")
    print(f"{'':<30} {'rigid plan':>12} {'elastic plan':>13}")
    for key in executed["rigid"]:
        print(f"{key:<30} {executed['rigid'][key]:12.3g} {executed['elastic'][key]:13.3g}")

    paths = [plot_execution(runs, plans, out),
             write_animation(robot, *_motion(elastic, args.hold), out / "animation.html")]
    check = {"T": elastic.T, "T_rigid": rigid.T, "iterations": elastic.iterations,
             "solver": args.solver, "solve_seconds": elastic.solve_seconds,
             "build_seconds": problem.build_seconds, "executed": executed,
             "wall_seconds": time.perf_counter() - t0}
    write_results(elastic, out, check, paths)
    return check


def _motion(solution: ocp.Solution, hold: float):
    """The plan's q(t) on a fine grid, then ``hold`` seconds at the goal."""
    t = np.linspace(0.0, solution.T, int(np.ceil(solution.T * 200)) + 1)
    return np.r_[t, solution.T + hold], np.vstack([solution.evaluate(t)["q"], solution.q[-1]])


if __name__ == "__main__":
    main()
