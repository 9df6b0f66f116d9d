"""Benchmark of the exported embedded MPC (ocp.mpc) on the elastic Panda, and its robustness.

1. Export the controller as C and compile it (-O2, the flags of the C export), with the input
   delay of the conditions (one 1 ms inner period).
2. Closed loop of the compiled controller (ctypes) with the independently simulated plant
   (ocp.franka.mismatched_plant: Pinocchio ABA, unmodelled 1 kg flange payload, stiffness error,
   motor and link friction), 21-bit encoders with white noise, the torque acting one period
   late: for every plan and condition of the table, every limit checked on the plant at every
   period, the tracking error and the statuses recorded.
3. Replay of the recorded inputs of the first run in a C loop (benchmarks/mpc_replay.c,
   clock_gettime around each call, from a fresh init: the controller sees exactly the
   closed-loop sequence); several runs, per-call minimum over runs; median and worst step (MPC
   sample: estimate + QP) and inner call (estimate + torque).
4. The Python controller on the same inputs: its torques against the C torques, and its time.

Writes benchmarks/results/mpc.json and prints it.

    python -m benchmarks.mpc [--duration-pad 0.4] [--runs 3] [--reuse-build] [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ocp import franka
from ocp.mpc import (
    CompiledMPC,
    MPCController,
    MPCStatus,
    closed_loop,
    compile_mpc,
    export_mpc,
    limit_report,
    rest_to_rest,
)
from ocp.mpc.dualqp import CFLAGS

ROOT = Path(__file__).resolve().parents[1]
NAME = "panda_mpc"
T_REST = 0.1
#: unmodelled friction of the plant: motor Coulomb [Nm], motor viscous and link viscous
#: [Nm s/rad], per joint (larger on the big drives 1-4)
FRICTION = dict(motor_coulomb=[0.5] * 4 + [0.2] * 3, motor_viscous=[0.5] * 4 + [0.1] * 3,
                link_damping=[0.2] * 4 + [0.05] * 3)
NOISE = 1e-5  # [rad] on every encoder reading
ENCODER_COUNTS = 2**21
DELAY = 1  # inner periods (1 ms)


def plans() -> dict:
    """The three references: the OCP example's plan, a slow rest-to-rest motion well below the
    limits and a fast one whose peak joint velocity is 98 % of the limit on its fastest
    joint."""
    q0, q1 = franka.Q_START, franka.Q_GOAL
    # the 9th-order rest-to-rest polynomial peaks at 2.4609 |q1 - q0| / T in velocity
    t_at = float(np.max(2.4609375 * np.abs(q1 - q0) / (0.98 * franka.DQ_MAX)))
    return {"ocp_plan": franka.minimum_time_reference(franka.MIN_TIME_PLAN, t_start=T_REST),
            "below_limits": rest_to_rest(q0, q1, 2.5 * t_at, t_start=T_REST),
            "at_limits": rest_to_rest(q0, q1, t_at, t_start=T_REST)}


def conditions(quick: bool) -> list:
    """(name, plant keyword arguments, noise) of the table."""
    rows = []
    for k in (-0.2, 0.2):
        for scale in (1, 3):
            rows.append((f"1 kg, stiffness {100 * k:+.0f} %, friction, noise x{scale}",
                         dict(payload=1.0, stiffness_error=k, **FRICTION), scale * NOISE))
    return rows[:1] if quick else rows


def replay_in_c(build: Path, res: dict, substeps: int, dt: float, runs: int):
    """Per-call times [us], QP iterations and torques of the C controller on recorded inputs."""
    exe = build / "mpc_replay"
    src = ROOT / "benchmarks" / "mpc_replay.c"
    cmd = ["cc", *CFLAGS, f"-DMPC_HEADER=\"{NAME}.h\"", f"-DPREFIX={NAME}",
           f"-DUPREFIX={NAME.upper()}", f"-I{build}", str(src), str(build / f"{NAME}.so"),
           f"-Wl,-rpath,{build}", "-o", str(exe), "-lm"]  # the same -O2 build as in the loop
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the replay loop failed: {' '.join(cmd)}\n{proc.stderr}")
    Y, W = res["y_fine"], res["windows"]
    calls = Y.shape[0]
    j = np.arange(calls) % substeps
    flag = (j == 0).astype(float)
    t = j * (dt / substeps)  # as closed_loop computes it (j h), to the last bit
    windows = W[np.arange(calls) // substeps].reshape(calls, -1)
    data = np.column_stack([flag, t, Y, windows])
    inp, outp = build / "replay_in.bin", build / "replay_out.bin"
    data.astype(np.float64).tofile(inp)
    proc = subprocess.run([str(exe), str(inp), str(outp), str(calls), str(runs)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"replay failed: {proc.stderr}")
    n = Y.shape[1] // 2
    raw = np.fromfile(outp, dtype=np.float64).reshape(runs, calls, 2 + n)
    return raw[:, :, 0].min(axis=0) * 1e6, raw[0, :, 1], raw[0, :, 2:], flag.astype(bool)


def python_on_the_same_inputs(mpc, res: dict, substeps: int, dt: float):
    """The Python controller replayed on the recorded calls: its torques and step times."""
    ctrl = MPCController(mpc)
    Y, W = res["y_fine"], res["windows"]
    u, t_step = [], []
    for k in range(Y.shape[0]):
        j = k % substeps
        if j == 0:
            t0 = time.perf_counter()
            uk, _ = ctrl.step(Y[k], W[k // substeps])
            t_step.append(time.perf_counter() - t0)
        else:
            uk = ctrl.torque(Y[k], j * (dt / substeps))
        u.append(uk)
    return np.array(u), np.array(t_step)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-pad", type=float, default=0.4,
                    help="closed-loop time after the plan's end [s]")
    ap.add_argument("--runs", type=int, default=3, help="replay runs for the timing")
    ap.add_argument("--build", type=str, default=str(ROOT / "build" / "mpc_bench"))
    ap.add_argument("--reuse-build", action="store_true",
                    help="load build/panda_mpc.so of an earlier run instead of exporting again")
    ap.add_argument("--quick", action="store_true", help="one condition, the OCP plan only")
    args = ap.parse_args()
    build = Path(args.build)
    mpc = franka.panda_tracking_mpc(input_delay=DELAY)
    robot, sea = mpc.robot, mpc.sea
    t0 = time.perf_counter()
    lib = build / f"{NAME}.so"
    t_build = None
    if not (args.reuse_build and lib.exists()):
        paths = export_mpc(mpc, build, NAME)
        lib = compile_mpc(paths["c"])
        t_build = time.perf_counter() - t0
    ctrl = CompiledMPC(lib, NAME)
    if (ctrl.substeps, ctrl.delay) != (mpc.substeps, mpc.delay):
        raise RuntimeError(f"{lib} was built with other options; rerun without --reuse-build")
    table, first = [], None
    refs = plans()
    if args.quick:
        refs = {"ocp_plan": refs["ocp_plan"]}
    for plan_name, ref in refs.items():
        for cond, plant_kw, noise in conditions(args.quick):
            plant = franka.mismatched_plant(robot, sea, **plant_kw)
            ctrl.reset()
            t_final = ref.t[-1] + args.duration_pad
            res = closed_loop(ctrl, plant, ref, t_final, mpc.dt, noise=(noise, noise),
                              seed=1, encoder_counts=ENCODER_COUNTS, delay=DELAY)
            rep = limit_report(mpc, plant, res)
            row = {"plan": plan_name, "plan_duration_s": round(ref.duration, 4),
                   "condition": cond,
                   "statuses": {s.name: int(np.sum(res["status"] == s)) for s in MPCStatus
                                if np.any(res["status"] == s)},
                   "tracking_rms_mrad": 1e3 * rep["tracking_rms_rad"],
                   "tracking_max_mrad": 1e3 * rep["tracking_max_rad"],
                   "worst_limit_use": max(rep["limits"].values()),
                   "limit_use": rep["limits"],
                   "qp_iterations_max": int(np.max(res["qp_iterations"]))}
            table.append(row)
            print(json.dumps(row))
            if first is None:
                first = res
    # timing and the Python twin on the first run's recorded inputs
    per_call, iters, u_c, is_step = replay_in_c(build, first, mpc.substeps, mpc.dt, args.runs)
    du = np.abs(u_c[is_step] - first["u"])
    if not np.all(du <= 1e-12):
        bad = np.nonzero(np.any(du > 1e-12, axis=1))[0]
        raise RuntimeError("the C replay did not reproduce the closed-loop torques: "
                           f"max |du| = {du.max():.3e} Nm, first at step {bad[0]} of {len(du)}")
    u_py, t_py = python_on_the_same_inputs(mpc, first, mpc.substeps, mpc.dt)
    step_us, inner_us = per_call[is_step], per_call[~is_step]
    result = {
        "robot": "panda", "horizon": mpc.horizon, "sample_time_s": mpc.dt,
        "inner_period_s": mpc.inner_period, "input_delay_periods": mpc.delay,
        "n_qp_variables": mpc.n_var, "n_qp_constraints": mpc.n_con,
        "sensors": f"encoders q and theta, {ENCODER_COUNTS} counts/rev, white noise "
                   f"{NOISE} rad (x3 where the table says so)",
        "friction": FRICTION, "payload_offset_m": list(franka.FLANGE_OFFSET),
        "table": table,
        "timing_run": table[0]["plan"] + ", " + table[0]["condition"],
        "median_step_us": float(np.median(step_us)), "worst_step_us": float(np.max(step_us)),
        "median_inner_call_us": float(np.median(inner_us)),
        "worst_inner_call_us": float(np.max(inner_us)),
        "qp_iterations_median": float(np.median(iters[is_step])),
        "qp_iterations_max": int(np.max(iters[is_step])),
        "controller_memory_bytes": ctrl.memory_bytes,
        "c_vs_python_max_du_nm": float(np.max(np.abs(u_py - u_c))),
        "python_median_step_us": float(1e6 * np.median(t_py)),
        "export_and_compile_s": t_build,
        "machine": platform.processor() or platform.machine(),
        "command": "python -m benchmarks.mpc " + " ".join(sys.argv[1:]),
    }
    out = ROOT / "benchmarks" / "results" / "mpc.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "table"}, indent=2))


if __name__ == "__main__":
    main()
