"""The embedded MPC on the elastic Panda with its 1 kg flange payload unknown and known.

The project's simulator (ocp.mpc.closed_loop) on the OCP example's plan, with
ocp.mpc.panda.mismatched_plant: a 1 kg point mass at the flange (ocp.mpc.panda.FLANGE_OFFSET in
joint 7's frame), the stiffness 20 % below the model's, the motor and link friction of
benchmarks/mpc.py, 21-bit encoders with white noise of 1e-4 rad (link) and 1e-6 rad (motor),
the torque acting one 1 ms period late. Two compiled controllers,
each from a fresh init:

- unknown: the Panda's controller (no payload input, the robot's inertias folded);
  the estimator's link disturbance d_l has to take up the payload's torque;
- unknown_payload_input_zero: the controller exported with ``MPCOptions(payload_input=True)``,
  its payload left at 0 (the same model: a check that the input changes nothing else);
- known: that controller after ``set_payload`` with the plant's point mass as a 10-vector on the
  last link's body frame (joint 7's frame),
  ``pga_casadi.parameters.payload_parameters(1.0, FLANGE_OFFSET)``.

Before the runs the 10-vector is checked against the plant: tau of the model with the payload
input equals Pinocchio's rnea on the plant's model (to 1e-9 Nm at random states).

Writes benchmarks/results/mpc_payload.json and prints it.

    python -m benchmarks.mpc_payload [--duration-pad 0.4] [--reuse-build]
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.mpc_payload")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import pga_casadi as pc
from benchmarks.mpc import FRICTION
from ocp.mpc import CompiledMPC, MPCStatus, closed_loop, compile_mpc, export_mpc, limit_report
from ocp.mpc.panda import FLANGE_OFFSET, minimum_time_reference, mismatched_plant, panda_tracking_mpc
from pga_casadi.parameters import payload_parameters

ROOT = Path(__file__).resolve().parents[1]
NAMES = {False: "panda_mpc_folded", True: "panda_mpc_payload"}
MASS = 1.0  # [kg], the plant's flange payload
STIFFNESS_ERROR = -0.2
NOISE = (1e-4, 1e-6)  # [rad] white noise of the link and the motor encoders
ENCODER_COUNTS = 2**21
DELAY = 1  # inner periods (1 ms), known to the controller


def check_payload_vector(robot, plant_model, payload, seed: int = 0) -> float:
    """max |tau(model with payload input) - rnea(plant's Pinocchio model)| [Nm] at random
    states: the 10-vector is the plant's payload."""
    f = pc.inverse_dynamics(robot, order=0, parameters="payload")
    data = plant_model.createData()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(5):
        q, dq, ddq = (rng.uniform(-1, 1, robot.n) for _ in range(3))
        tau = np.array(f(q, dq, ddq, payload)).reshape(-1)
        ref = pin.rnea(plant_model, data, robot.pinocchio_configuration(q), dq, ddq)
        worst = max(worst, float(np.max(np.abs(tau - ref))))
    return worst


def instruction_counts(mpc) -> dict:
    """SX instructions of the MPC's Functions with the dynamics (the QP data and update are MX
    calls of the stage, terminal and torque Functions)."""
    e = mpc.estimator
    return {f.name(): f.n_instructions() for f in
            (mpc.flat_state, mpc.stage, mpc.terminal, mpc.torque, mpc.fallback, e.init, e.filter,
             e.propagate, e.predict)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-pad", type=float, default=0.4,
                    help="closed-loop time after the plan's end [s]")
    ap.add_argument("--build", type=str, default=str(ROOT / "build" / "mpc_payload_bench"))
    ap.add_argument("--reuse-build", action="store_true",
                    help="load the library of an earlier run instead of exporting again")
    args = ap.parse_args()
    build = Path(args.build)
    mpcs = {flag: panda_tracking_mpc(input_delay=DELAY, payload_input=flag)
            for flag in (False, True)}
    mpc = mpcs[True]
    robot, sea = mpc.robot, mpc.sea
    plant = mismatched_plant(robot, sea, payload=pc.Payload(MASS, FLANGE_OFFSET),
                             stiffness_error=STIFFNESS_ERROR, **FRICTION)
    payload = payload_parameters(MASS, FLANGE_OFFSET)
    mismatch = check_payload_vector(robot, plant.model, payload)
    if mismatch > 1e-9:
        raise RuntimeError(f"the payload vector is not the plant's: max |dtau| = {mismatch:.3e} Nm")
    ctrls, t_build = {}, {}
    for flag, name in NAMES.items():
        lib = build / f"{name}.so"
        if not (args.reuse_build and lib.exists()):
            t0 = time.perf_counter()
            lib = compile_mpc(export_mpc(mpcs[flag], build, name).source)
            t_build[name] = time.perf_counter() - t0
        ctrls[flag] = CompiledMPC(lib, name)
        if ctrls[flag].payload_input != flag \
                or (ctrls[flag].substeps, ctrls[flag].delay) != (mpc.substeps, mpc.delay):
            raise RuntimeError(f"{lib} was built with other options; rerun without --reuse-build")
    ref = minimum_time_reference(t_start=0.1)
    t_final = ref.t[-1] + args.duration_pad
    rows = {}
    for case in ("unknown", "unknown_payload_input_zero", "known"):
        ctrl = ctrls[case != "unknown"]
        ctrl.reset()  # the payload is 0 after init
        if case == "known":
            ctrl.set_payload(payload)
        res = closed_loop(ctrl, plant, ref, t_final, mpc.dt, noise=NOISE, seed=1,
                          encoder_counts=ENCODER_COUNTS, delay=DELAY)
        rep = limit_report(mpc, plant, res)
        rows[case] = {
            "tracking_rms_mrad": 1e3 * rep["tracking_rms_rad"],
            "tracking_max_mrad": 1e3 * rep["tracking_max_rad"],
            "worst_limit_use": max(rep["limits"].values()),
            "limit_use": rep["limits"],
            "statuses": {s.name: int(np.sum(res.status == s)) for s in MPCStatus
                         if np.any(res.status == s)},
            "qp_iterations_max": int(np.max(res.qp_iterations)),
        }
        print(case, json.dumps(rows[case]))
    result = {
        "robot": "panda", "controller": "compiled C (ctypes)",
        "plan": "ocp_plan", "plan_duration_s": round(ref.duration, 4),
        "condition": f"{MASS:g} kg at the flange, stiffness {100 * STIFFNESS_ERROR:+.0f} %, "
                     "friction, noise x1",
        "sensors": f"encoders q and theta, {ENCODER_COUNTS} counts/rev, white noise {NOISE} rad "
                   "(link, motor)",
        "input_delay_periods": DELAY, "friction": FRICTION,
        "payload_parameters": payload.tolist(), "payload_frame": "last link's body (joint 7)",
        "payload_vector_vs_plant_max_dtau_nm": mismatch,
        **rows,
        "known_over_unknown_tracking_rms": rows["known"]["tracking_rms_mrad"]
        / rows["unknown"]["tracking_rms_mrad"],
        "known_over_unknown_tracking_max": rows["known"]["tracking_max_mrad"]
        / rows["unknown"]["tracking_max_mrad"],
        "instructions_folded": instruction_counts(mpcs[False]),
        "instructions_payload_input": instruction_counts(mpcs[True]),
        "export_and_compile_s": t_build or None,
        "command": "python -m benchmarks.mpc_payload " + " ".join(sys.argv[1:]),
    }
    out = ROOT / "benchmarks" / "results" / "mpc_payload.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
