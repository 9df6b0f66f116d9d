"""Embedded MPC of the Panda with series elastic actuators, in closed loop with model mismatch.

The controller (ocp.mpc, defaults: 20 samples of 10 ms) is exported as C, compiled with
``cc -std=c99 -Wall -Wextra -Werror -O2`` and called through ctypes; the Python controller runs
on the very same inputs as a shadow and the largest difference of their torques is printed. The
plant is simulated independently (Pinocchio ABA + motor dynamics, ocp.ElasticJointPlant) with
an unmodelled payload at the flange and a stiffness off by a given fraction.

Reference: the minimum-time motion of ``ocp.panda.kinematics_bound_problem`` under Franka's limits
(:func:`ocp.mpc.panda.minimum_time_reference`: solved once and cached in the user cache directory),
started after 0.1 s of rest and held at its goal; ``--rest-to-rest`` tracks a smooth 9th-order
polynomial motion instead.

    python examples/panda_mpc.py [--payload 1.0] [--stiffness-error -0.1]
        [--duration 1.2] [--noise Q THETA] [--encoder-bits 21] [--delay 1]
        [--friction COULOMB VISCOUS LINK] [--no-shadow] [--out results/panda_mpc]
        [--reuse-build] [--export-only]

The elastic Panda of ``ocp.panda`` (``stiff_sea``) (the OCP example's): K = 3000/1000 Nm/rad, FR3 reflected
rotor inertias, |u| <= 87/12 Nm, |theta'| <= the joint velocity limit, |theta - q| <= 0.05 rad,
the URDF joint range and joint velocity limits.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import pga_casadi as pc
from ocp import panda
from ocp.mpc import (
    CompiledMPC,
    MPCController,
    MPCStatus,
    closed_loop,
    limit_report,
    rest_to_rest,
)
from ocp.mpc.panda import FLANGE_OFFSET, minimum_time_reference, mismatched_plant, panda_tracking_mpc

T_REST = 0.1  # s of rest before the motion starts


def plot(result, mpc, out: Path, tag: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = mpc.n
    t = result.t
    err = result.x[:, :n] - result.q_ref
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j in range(n):
        ax.plot(t, 1e3 * err[:, j], label=f"joint {j + 1}")
    ax.set(xlabel="t [s]", ylabel="q - q_ref [mrad]", title=f"Tracking error ({tag})")
    ax.legend(ncol=4, fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "panda_mpc_tracking.png", dpi=120)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j in range(n):
        ax.step(result.step_t, result.step_u[:, j] / mpc.u_max[j], where="post", label=f"joint {j + 1}")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.axhline(-1.0, color="k", lw=0.8, ls="--")
    ax.set(xlabel="t [s]", ylabel="u / u_max", title=f"Motor torque at the MPC samples ({tag})")
    ax.legend(ncol=4, fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "panda_mpc_torque.png", dpi=120)
    # every limit over time (worst joint), from the simulated plant at the fine samples
    X, sea = result.x, mpc.sea
    q, dq, th, dth = X[:, :n], X[:, n:2 * n], X[:, 2 * n:3 * n], X[:, 3 * n:]
    lo, hi = np.asarray(mpc.robot.lower), np.asarray(mpc.robot.upper)
    uses = {"motor velocity |theta'|": np.abs(dth) / sea.motor_velocity_limit,
            "deflection |theta - q|": np.abs(th - q) / sea.deflection_limit,
            "joint velocity |q'|": np.abs(dq) / np.asarray(mpc.robot.velocity_limit),
            "joint range": np.abs(q - 0.5 * (lo + hi)) / (0.5 * (hi - lo))}
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for label, use in uses.items():
        ax.plot(t, use.max(axis=1), label=label)
    u_all = np.abs(result.step_u) / mpc.u_max
    ax.step(result.step_t, u_all.max(axis=1), where="post", label="motor torque |u|")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set(xlabel="t [s]", ylabel="fraction of the limit (worst joint)",
           title=f"Limits on the simulated plant ({tag})")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out / "panda_mpc_limits.png", dpi=120)
    plt.close("all")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--payload", type=float, default=1.0, help="unmodelled flange mass [kg]")
    ap.add_argument("--stiffness-error", type=float, default=-0.1, help="relative, plant vs model")
    ap.add_argument("--duration", type=float, default=1.2, help="closed-loop time [s]")
    ap.add_argument("--reference", type=str, default=None,
                    help=".npz with t, q (dq, ddq, d3q, d4q); default: the minimum-time plan "
                         "(cached in the user cache directory, ocp.mpc.panda.reference_cache)")
    ap.add_argument("--rest-to-rest", type=float, default=None, metavar="T",
                    help="track a smooth rest-to-rest motion of T seconds instead")
    ap.add_argument("--noise", type=float, nargs=2, default=None, metavar=("Q", "THETA"),
                    help="standard deviations of white noise on the encoders [rad]")
    ap.add_argument("--encoder-bits", type=int, default=None,
                    help="quantise the encoders to 2**bits counts per revolution")
    ap.add_argument("--delay", type=int, default=0,
                    help="input delay [inner periods of 1 ms], known to the controller")
    ap.add_argument("--friction", type=float, nargs=3, default=None,
                    metavar=("COULOMB", "VISCOUS", "LINK"),
                    help="unmodelled motor Coulomb [Nm], motor viscous and link viscous "
                         "friction [Nm s/rad] of the plant")
    ap.add_argument("--no-shadow", action="store_true", help="skip the Python controller")
    ap.add_argument("--build", type=str, default="build/panda_mpc", help="C output directory")
    ap.add_argument("--out", type=str, default="results/panda_mpc",
                    help="figure directory (the docs' figures: --out docs/figures)")
    ap.add_argument("--reuse-build", action="store_true", help="load <build>/panda_mpc.so")
    ap.add_argument("--export-only", action="store_true",
                    help="write and compile <build>/panda_mpc.{c,h,so}, then stop")
    args = ap.parse_args()

    mpc = panda_tracking_mpc(input_delay=args.delay)
    robot, sea = mpc.robot, mpc.sea
    t0 = time.perf_counter()
    lib = Path(args.build) / "panda_mpc.so"
    if args.reuse_build and lib.exists():
        ctrl = CompiledMPC(lib, "panda_mpc")
    else:
        ctrl = CompiledMPC.build(mpc, args.build, name="panda_mpc")
        print(f"exported and compiled in {time.perf_counter() - t0:.0f} s: "
              f"{Path(args.build) / 'panda_mpc.c'} and panda_mpc.h")
    print(f"{ctrl.memory_bytes} bytes of controller memory")
    if args.export_only:
        return
    if args.rest_to_rest is not None:
        ref = rest_to_rest(panda.Q_START, panda.Q_GOAL, args.rest_to_rest, t_start=T_REST)
    else:
        ref = minimum_time_reference(args.reference, t_start=T_REST)
    friction = dict(zip(("motor_coulomb", "motor_viscous", "link_damping"), args.friction or ()))
    plant = mismatched_plant(robot, sea, pc.Payload(args.payload, FLANGE_OFFSET), args.stiffness_error,
                             **friction)
    shadow = None if args.no_shadow else MPCController(mpc)
    counts = None if args.encoder_bits is None else 2**args.encoder_bits
    result = closed_loop(ctrl, plant, ref, args.duration, mpc.dt, shadow=shadow,
                         noise=args.noise, encoder_counts=counts, delay=args.delay)
    report = limit_report(mpc, plant, result)
    statuses = {s.name: int(np.sum(result.status == s)) for s in MPCStatus}
    summary = {"payload_kg": args.payload, "stiffness_error": args.stiffness_error,
               "noise": args.noise, "encoder_bits": args.encoder_bits, "delay": args.delay,
               "friction": args.friction, "statuses": statuses,
               "qp_iterations_median": float(np.median(result.qp_iterations)),
               "c_vs_python_max_du": None if shadow is None else result.shadow_max_du,
               **report}
    print(json.dumps(summary, indent=2))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f"payload {args.payload} kg, stiffness {100 * args.stiffness_error:+.0f} %"
    plot(result, mpc, out, tag)


if __name__ == "__main__":
    main()
