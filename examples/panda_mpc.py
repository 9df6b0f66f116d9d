"""Embedded MPC of the Panda with series elastic actuators, in closed loop with model mismatch.

The controller (ocp.mpc, defaults: 20 samples of 10 ms) is exported as C, compiled with
``cc -std=c99 -Wall -Wextra -Werror -O2`` and called through ctypes; the Python controller runs
on the very same inputs as a shadow and the largest difference of their torques is printed. The
plant is simulated independently (Pinocchio ABA + motor dynamics, ocp.ElasticJointPlant) with
an unmodelled payload at the flange and a stiffness off by a given fraction.

Reference: a smooth rest-to-rest motion (9th-order polynomial), or the minimum-time OCP solution
when ``--reference results/panda_min_time/solution.npz`` is given (keys t, q, dq, ddq, d3q).

    PYTHONPATH=. python examples/panda_mpc.py [--payload 1.0] [--stiffness-error -0.1]
        [--motion-time 2.0] [--duration 2.3] [--no-shadow] [--out docs/figures] [--reuse-build]

Stiffness: 3000 Nm/rad on every joint (a soft SEA, see the Panda reference notes); motor
inertias are the FR3 reflected rotor inertias; limits are the Panda's (torque 87/12 Nm, joint
velocity 2.175/2.61 rad/s as motor-velocity limit, spring torque = torque limit).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import ocp
import pga_casadi as pc
from ocp.mpc import (
    CompiledMPC,
    MPCController,
    MPCOptions,
    TrackingMPC,
    closed_loop,
    limit_report,
    load_reference,
    rest_to_rest,
)

# FR3 reflected rotor inertias as published with Drake's Franka description [kg m^2]
MOTOR_INERTIA = [0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055]
STIFFNESS = 3000.0  # Nm/rad, our choice (no published value for an elastic Panda)
Q_START = np.array([0.0, -0.6, 0.0, -2.2, 0.0, 1.6, 0.8])
Q_GOAL = Q_START + np.array([0.6, 0.4, -0.5, 0.5, 0.6, -0.4, 0.8])


def panda_setup(horizon: int = 20, dt: float = 0.01):
    robot = pc.RobotModel.from_example_robot_data("panda")
    sea = ocp.SEAParameters(robot.n, STIFFNESS, MOTOR_INERTIA, torque_limit=robot.effort_limit,
                            motor_velocity_limit=robot.velocity_limit,
                            spring_torque_limit=robot.effort_limit)
    return robot, sea, TrackingMPC(robot, sea, MPCOptions(horizon=horizon, dt=dt))


def mismatched_plant(robot, sea, payload: float, stiffness_error: float):
    """The 'true' robot: a point mass ``payload`` at the flange (0.107 m along joint 7's axis)
    and stiffness ``(1 + stiffness_error) K``."""
    true_sea = ocp.SEAParameters(robot.n, (1.0 + stiffness_error) * sea.stiffness,
                                 sea.motor_inertia,
                                 sea.motor_damping)
    model = ocp.with_payload(robot.pinocchio_model, payload, (0.0, 0.0, 0.107))
    return ocp.ElasticJointPlant(robot, true_sea, model)


def plot(result, mpc, out: Path, tag: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = mpc.n
    t = result["t_fine"]
    err = result["x_fine"][:, :n] - result["q_ref_fine"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j in range(n):
        ax.plot(t, 1e3 * err[:, j], label=f"joint {j + 1}")
    ax.set(xlabel="t [s]", ylabel="q - q_ref [mrad]", title=f"Tracking error ({tag})")
    ax.legend(ncol=4, fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "panda_mpc_tracking.png", dpi=120)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j in range(n):
        ax.step(result["t"], result["u"][:, j] / mpc.u_max[j], where="post", label=f"joint {j + 1}")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(-1.0, color="k", lw=0.8, ls="--")
    ax.set(xlabel="t [s]", ylabel="u / u_max", title=f"Motor torque at the MPC samples ({tag})")
    ax.legend(ncol=4, fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "panda_mpc_torque.png", dpi=120)
    plt.close("all")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--payload", type=float, default=1.0, help="unmodelled flange mass [kg]")
    ap.add_argument("--stiffness-error", type=float, default=-0.1, help="relative, plant vs model")
    ap.add_argument("--motion-time", type=float, default=2.0, help="rest-to-rest time [s]")
    ap.add_argument("--duration", type=float, default=2.3, help="closed-loop time [s]")
    ap.add_argument("--reference", type=str, default=None, help=".npz with t, q (dq, ddq, d3q)")
    ap.add_argument("--no-shadow", action="store_true", help="skip the Python controller")
    ap.add_argument("--build", type=str, default="build/panda_mpc", help="C output directory")
    ap.add_argument("--out", type=str, default="docs/figures", help="figure directory")
    ap.add_argument("--reuse-build", action="store_true", help="load <build>/panda_mpc.so")
    args = ap.parse_args()

    robot, sea, mpc = panda_setup()
    t0 = time.perf_counter()
    lib = Path(args.build) / "panda_mpc.so"
    if args.reuse_build and lib.exists():
        ctrl = CompiledMPC(lib, "panda_mpc", mpc.n, mpc.horizon)
    else:
        ctrl = CompiledMPC.build(mpc, args.build, name="panda_mpc")
        print(f"exported and compiled in {time.perf_counter() - t0:.0f} s")
    print(f"{ctrl.memory_bytes} bytes of controller memory")
    if args.reference:
        ref = load_reference(args.reference)
    else:
        ref = rest_to_rest(Q_START, Q_GOAL, args.motion_time, t_start=0.1)
    plant = mismatched_plant(robot, sea, args.payload, args.stiffness_error)
    shadow = None if args.no_shadow else MPCController(mpc)
    result = closed_loop(ctrl, plant, ref, args.duration, mpc.dt, shadow=shadow)
    report = limit_report(mpc, plant, result)
    statuses = np.bincount(result["status"], minlength=5).tolist()
    summary = {"payload_kg": args.payload, "stiffness_error": args.stiffness_error,
               "statuses_ok_clipped_badmeas_badref_qpfail": statuses,
               "qp_iterations_median": float(np.median(result["qp_iterations"])),
               "c_vs_python_max_du": None if shadow is None else result["shadow_max_du"],
               **report}
    print(json.dumps(summary, indent=2))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f"payload {args.payload} kg, stiffness {100 * args.stiffness_error:+.0f} %"
    plot(result, mpc, out, tag)


if __name__ == "__main__":
    main()
