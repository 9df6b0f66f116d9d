"""Largest disagreement of pga_casadi's inverse dynamics with each independent reference, and
the symbolic cost of order 2 against CasADi AD of a plain RNEA.

    python -m benchmarks.accuracy            # writes benchmarks/results/accuracy.json and .md

References: pin.rnea (tau), the chain rule of pin.computeRNEADerivatives (tau'), CasADi jtimes
of the independent RNEA in pga_casadi/baselines/rnea.py (tau'' ... tau^(4)).
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.accuracy")

import argparse
import json
import pathlib

import numpy as np
import pinocchio as pin

import pga_casadi as pc
from pga_casadi.baselines.rnea import ad_inverse_dynamics
from pga_casadi.testing.chains import random_chain

ROBOTS = ["panda", "ur5", "kinova", "z1", "xarm7", "bravo7_no_ee", "talos_arm"]
STATES = 200
OUT = pathlib.Path(__file__).parent / "results"


def robots():
    for name in ROBOTS:
        yield name, pc.RobotModel.from_example_robot_data(name)
    model = random_chain(8, seed=8, prismatic_every=3)
    yield "random_chain_8 (3 prismatic)", pc.RobotModel.from_pinocchio(model)


def states(n, count, orders, rng):
    scales = [np.pi, 2.0, 5.0, 20.0, 100.0, 300.0, 1000.0][:orders]
    return [rng.uniform(-s, s, size=(n, count)) for s in scales]


def relative_error(value, ref):
    return float(np.max(np.abs(value - ref) / np.maximum(1.0, np.abs(ref))))


def main(argv=None) -> None:
    # no options: the parser gives --help and refuses unknown arguments instead of running
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args(argv)
    rng = np.random.default_rng(2026)
    rows = []
    for name, robot in robots():
        model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
        x = states(robot.n, STATES, 7, rng)
        ours = [np.array(v) for v in pc.inverse_dynamics(robot, order=4).map(STATES).call(x)]
        tau_ref, dtau_ref = np.zeros_like(ours[0]), np.zeros_like(ours[0])
        for k in range(STATES):
            qp = robot.pinocchio_configuration(x[0][:, k])
            tau_ref[:, k] = pin.rnea(model, data, qp, x[1][:, k], x[2][:, k])
            dq_, dv_, M = pin.computeRNEADerivatives(model, data, qp, x[1][:, k], x[2][:, k])
            M = np.triu(M) + np.triu(M, 1).T
            dtau_ref[:, k] = dq_ @ x[1][:, k] + dv_ @ x[2][:, k] + M @ x[3][:, k]
        ad = [np.array(v) for v in ad_inverse_dynamics(model, order=4).map(STATES).call(x)]
        row = {
            "robot": name,
            "n": robot.n,
            "tau_vs_pin_rnea": relative_error(ours[0], tau_ref),
            "dtau_vs_pin_derivatives": relative_error(ours[1], dtau_ref),
        }
        for j in range(2, 5):
            row[f"d{j}tau_vs_ad_rnea"] = relative_error(ours[j], ad[j])
        rows.append(row)
        print(row)
    panda = pc.RobotModel.from_example_robot_data("panda")
    cost = {
        "pga_local": pc.inverse_dynamics(panda, order=2).n_instructions(),
        "pga_paper": pc.inverse_dynamics(panda, order=2, formulation="paper").n_instructions(),
        "ad_rnea": ad_inverse_dynamics(panda.pinocchio_model, order=2).n_instructions(),
    }
    cost["ratio_local_to_ad"] = cost["pga_local"] / cost["ad_rnea"]
    print(cost)
    OUT.mkdir(exist_ok=True)
    (OUT / "accuracy.json").write_text(json.dumps({"states_per_robot": STATES, "errors": rows,
                                                   "panda_order2_instructions": cost}, indent=2))
    keys = list(rows[0])[2:]
    lines = ["| robot | n | " + " | ".join(keys) + " |", "|---|---|" + "---|" * len(keys)]
    for r in rows:
        lines.append(f"| {r['robot']} | {r['n']} | " + " | ".join(f"{r[k]:.1e}" for k in keys) + " |")
    lines.append("")
    lines.append("Errors are max |ours - ref| / max(1, |ref|) over "
                 f"{STATES} random states per robot.")
    lines.append("")
    lines.append(f"Panda, order 2, n_instructions after cse: local {cost['pga_local']}, "
                 f"paper {cost['pga_paper']}, AD of RNEA {cost['ad_rnea']} "
                 f"(local / AD = {cost['ratio_local_to_ad']:.3f}).")
    (OUT / "accuracy.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
