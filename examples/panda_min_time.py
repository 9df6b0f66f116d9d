"""Minimum-time motion of a Franka Panda with series elastic actuators, where the springs decide.

    python examples/panda_min_time.py [--N 100] [--solver fatrop] [--hold 0.6]
        [--rigid-controller-limits] [--out results/panda_min_time]

The Panda of ``ocp.panda`` with its compliant drives: springs of K = 1000 Nm/rad (joints 1-4) and
300 Nm/rad (joints 5-7) with |theta - q| <= 0.05 rad, Franka's motor torque limits and joint
velocity limits for the motors, and on the link side only what a robot with SEA has: the
joint range and the link velocity limit (``--rigid-controller-limits`` adds the acceleration
and jerk limits of Franka's rigid-joint controller). Four steps:

1. the elastic plan: minimum time under all limits;
2. the rigid plan: the same task for rigid joints (K = 1e7 Nm/rad, so that the motor torque is
   the rigid-body torque M q'' + c + g + B q'');
3. both executed on the elastic robot with the same motor PD loop (``ocp.simulate.track``,
   40 rad/s, damping 0.7): the rigid plan with theta_ref = q (it knows no springs), the
   elastic plan with its theta(t); then both hold the goal. Reported: the peak of every limit
   during the motion (applied torque, motor velocity, deflection), the tracking error and the
   residual vibration after T;
4. the elastic plan checked on a 20x finer grid (``Solution.verify``) and open loop on the
   elastic robot with Pinocchio's ABA (``ocp.simulate``).

Prints where each limit of the elastic plan is active. Writes active_limits.png,
q_theta.png, motor_torque.png, deflection.png, motor_velocity.png, execution.png,
animation.html (the elastic plan, offline), solution.npz/json and check.json under --out.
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
from ocp.plots import plot_active_limits, plot_solution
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
    parser.add_argument("--out", default="results/panda_min_time", help="output directory")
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

    active = elastic.active_limits(threshold=0.99)
    table = active_table(active, elastic.T)
    print("\nactive limits of the elastic plan (usage >= 0.99 of the limit, 10x finer grid):")
    print(f"{'limit':<12} {'joint':<13} {'spans':>5} {'time active':>11} {'first [s]':>9} "
          f"{'last [s]':>9} {'peak':>6}")
    for r in table:
        print(f"{r['limit']:<12} {r['joint']:<13} {r['spans']:5d} {r['fraction']:10.1%} "
              f"{r['first']:9.3f} {r['last']:9.3f} {r['peak']:6.3f}")

    plant = ocp.ElasticJointPlant(robot, sea)
    runs = {"rigid": execute(rigid, plant, args.hold, knows_springs=False),
            "elastic": execute(elastic, plant, args.hold, knows_springs=True)}
    plans = {"rigid": rigid, "elastic": elastic}
    executed = {label: measures(run, plans[label], sea, args.hold) for label, run in runs.items()}
    print("\non the elastic robot, same motor PD loop:")
    print(f"{'':<30} {'rigid plan':>12} {'elastic plan':>13}")
    for key in executed["rigid"]:
        print(f"{key:<30} {executed['rigid'][key]:12.3g} {executed['elastic'][key]:13.3g}")

    worst = elastic.verify(samples=20, relative=True)  # in units of the bound crossed
    name = max(worst, key=worst.get)
    print(f"\nverify(samples=20): worst relative violation {worst[name]:.2e} ({name}; "
          f"{elastic.refinements} refinements)")
    sim = ocp.simulate(elastic, hold=0.3)
    print(f"open loop on Pinocchio's ABA: max |q - q_plan| = {sim.deviation:.2e} rad, "
          f"max |theta - theta_plan| = {sim.deviation_theta:.2e} rad, residual after T "
          f"{sim.residual:.2e} rad")

    title = f"elastic Panda, minimum time T = {elastic.T:.3f} s"
    paths = [plot_active_limits(elastic, out, title=title + ": limit usage"),
             *plot_solution(elastic, out, title=title), plot_execution(runs, plans, out),
             write_animation(robot, *_motion(elastic, args.hold), out / "animation.html")]
    check = {"T": elastic.T, "T_rigid": rigid.T, "iterations": elastic.iterations,
             "solver": args.solver, "solve_seconds": elastic.solve_seconds,
             "build_seconds": problem.build_seconds, "active_limits": table,
             "executed": executed, "verify": worst, "simulate_deviation": sim.deviation,
             "simulate_deviation_theta": sim.deviation_theta,
             "simulate_residual": sim.residual, "wall_seconds": time.perf_counter() - t0}
    write_results(elastic, out, check, paths)
    return check


def _motion(solution: ocp.Solution, hold: float):
    """The plan's q(t) on a fine grid, then ``hold`` seconds at the goal."""
    t = np.linspace(0.0, solution.T, int(np.ceil(solution.T * 200)) + 1)
    return np.r_[t, solution.T + hold], np.vstack([solution.evaluate(t)["q"], solution.q[-1]])


if __name__ == "__main__":
    main()
