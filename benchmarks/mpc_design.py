"""How the Panda's state estimator was chosen: filter tunings side by side in the independent loop.

Each tuning of the Kalman filter (ocp.mpc.EstimatorOptions; everything else as
ocp.mpc.panda.PANDA_MPC_OPTIONS) runs the Python twin of the C controller (the same CasADi
Functions, no compile) in the independent closed loop of benchmarks/mpc_loop.py on the
minimum-time plan, under the conditions that decided the design: link noise at the envelope
(1e-4 rad), beyond it (3e-4 rad), an unknown 3 ms delay and an unknown 1 kg payload. Writes
benchmarks/results/mpc_filter_tunings.json and .md.

    nice python -m benchmarks.mpc_design [--seeds 1]
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.mpc_design")

import argparse
import dataclasses
import json
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ocp.mpc import MPCController
from ocp.mpc.panda import PANDA_MPC_OPTIONS, minimum_time_reference, panda_tracking_mpc

from .mpc_loop import Condition, panda_limits, run

ROOT = Path(__file__).resolve().parents[1]
FINAL = PANDA_MPC_OPTIONS["estimator"]
ONE_NOISE = dict(link_noise=1e-5, motor_noise=1e-5, motor_acceleration_noise=None,
                 initial_disturbance=5.0, initial_stiffness=0.2)
TUNINGS = {
    "one position noise 1e-5 rad on both encoders": ONE_NOISE,
    "weighted: link 1e-4, motor 1e-6 rad": dict(ONE_NOISE, link_noise=1e-4, motor_noise=1e-6),
    "weighted: link 3e-4, motor 1e-6 rad": dict(ONE_NOISE, link_noise=3e-4, motor_noise=1e-6),
    "+ calm start (d 1 Nm, kappa 0.05)": dict(link_noise=3e-4, motor_acceleration_noise=None),
    "+ motor acceleration noise 0.3 (the Panda's)": {},
    "the Panda's, motor acceleration noise 3": dict(motor_acceleration_noise=3.0),
    "the Panda's, motor acceleration noise 10": dict(motor_acceleration_noise=10.0),
    "the Panda's, link acceleration noise 1": dict(acceleration_noise=1.0),
}
CONDITIONS = [Condition("link 1e-4 rad, 19-bit", link_noise=1e-4, link_bits=19),
              Condition("link 3e-4 rad, 19-bit", link_noise=3e-4, link_bits=19),
              Condition("unknown delay 3 ms", unknown_delay=3),
              Condition("1 kg unknown", payload=1.0)]


_WORKER = {}


def _one(name: str, cond: Condition, seed: int) -> dict:
    """One closed loop of one tuning in a worker process (its MPC built once per worker)."""
    if name not in _WORKER:
        est = dataclasses.replace(FINAL, **TUNINGS[name])
        _WORKER[name] = panda_tracking_mpc(input_delay=1, estimator=est)
    if "ref" not in _WORKER:
        _WORKER["ref"] = minimum_time_reference(t_start=0.1)
    mpc, ref = _WORKER[name], _WORKER["ref"]
    r = run(MPCController(mpc), mpc.robot.pinocchio_model, mpc.sea,
            panda_limits(mpc.sea, mpc.robot), ref, ref.t[-1] + 0.3, mpc.dt, cond, seed)
    return {"tuning": name, **{k: r[k] for k in (
        "condition", "seed", "worst_limit_use", "worst_limit", "tracking_rms_mrad",
        "tracking_max_mrad", "fallback_steps", "statuses")}}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    minimum_time_reference()  # solved here once if missing
    jobs = [(name, cond, seed) for name in TUNINGS for cond in CONDITIONS
            for seed in range(1, args.seeds + 1)]
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        rows = list(pool.map(_one, *zip(*jobs)))
    for row in rows:
        print(json.dumps(row))
    out = ROOT / "benchmarks" / "results"
    (out / "mpc_filter_tunings.json").write_text(json.dumps(
        {"rows": rows, "command": "python -m benchmarks.mpc_design " + " ".join(sys.argv[1:])},
        indent=2) + "\n")
    lines = ["| filter tuning | " + " | ".join(c.name for c in CONDITIONS) + " |",
             "|---|" + "---|" * len(CONDITIONS)]
    for name in TUNINGS:
        cells = []
        for cond in CONDITIONS:
            rs = [r for r in rows if r["tuning"] == name and r["condition"] == cond.name]
            fb = sum(r["fallback_steps"] for r in rs)
            use = max(r["worst_limit_use"] for r in rs)
            ok = fb == 0 and use <= 1.0 + 1e-9
            cells.append(f"{'holds' if ok else '**breaks**'}: use {use:.2f}, "
                         f"{max(r['tracking_max_mrad'] for r in rs):.0f} mrad, {fb} fallbacks")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    (out / "mpc_filter_tunings.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
