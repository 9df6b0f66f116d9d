"""Parameterised inverse dynamics and the regressor: instruction counts and -O3 C time.

Run from the repository root:  python -m benchmarks.regressor [--calls 20000] [--runs 5]

For the Panda at orders 0 and 2, instructions (``Function.n_instructions()`` after cse) of:

* ``folded``: ``pc.inverse_dynamics(robot, order)`` (every constant folded);
* ``pi``: ``parameters="inertia"`` (70 inertial parameters as an input);
* ``all``: ``parameters="inertia,payload,gravity,armature"``;
* ``regressor``: ``pc.regressor(robot, order)`` (Y, dY, ..., 7 x 70 each), the body-frame
  passes run on the wrench's coefficients;
* ``jacobian``: the baseline a CasADi user would write for the regressor,
  ``ca.jacobian(tau^(j)(pi), pi)`` of the ``pi`` Function, cse'd (same numbers).

At order 2 each is also exported as C, compiled with ``cc -O3`` and timed in a C loop
(``benchmarks.ctiming``; outputs checked against CasADi first), runs interleaved; reported as
the median ns per call and as ratios to ``folded``.

Writes ``benchmarks/results/regressor.{json,md}``.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.regressor")

import argparse
import json
import statistics
from pathlib import Path

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi import parameters as P

from . import ctiming

RESULTS = Path(__file__).resolve().parent / "results"


def jacobian_regressor(robot: pc.RobotModel, order: int) -> ca.Function:
    """Y^(j) = d tau^(j) / d pi of the parameterised Function, by CasADi's AD, cse'd."""
    f = pc.inverse_dynamics(robot, order, parameters="inertia")
    x = f.sx_in()
    taus = f.call(x)
    pi = x[-1]
    out = ca.cse([ca.densify(ca.jacobian(t, pi)) for t in taus])
    return ca.Function("jacobian_regressor", x[:-1], out, f.name_in()[:-1],
                       ["Y", "dY", "ddY", "d3Y"][: order + 1])


def dense(f: ca.Function) -> ca.Function:
    """The same Function with dense outputs as columns (the timing harness compares them as
    vectors)."""
    x = f.sx_in()
    return ca.Function(f.name(), x, [ca.vec(ca.densify(y)) for y in f.call(x)], f.name_in(), f.name_out())


def functions(robot: pc.RobotModel, order: int) -> dict:
    return {
        "folded": pc.inverse_dynamics(robot, order),
        "pi": pc.inverse_dynamics(robot, order, parameters="inertia"),
        "all": pc.inverse_dynamics(robot, order, parameters="inertia,payload,gravity,armature"),
        "regressor": pc.regressor(robot, order),
        "jacobian": jacobian_regressor(robot, order),
    }


def inputs_for(robot: pc.RobotModel, f: ca.Function, order: int) -> list:
    rng = np.random.default_rng(0)
    x = [rng.uniform(-1, 1, robot.n) for _ in range(order + 3)]
    extra = {"pi": P.model_parameters(robot), "payload": pc.Payload(1.0, (0, 0, 0.1)).parameters(),
             "gravity": robot.gravity, "armature": np.zeros(robot.n)}
    return x + [extra[name] for name in f.name_in()[order + 3:]]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args(argv)
    robot = pc.RobotModel.from_example_robot_data("panda")
    result = {"robot": "panda", "counts": {}, "ns_per_call": {}}
    for order in (0, 2):
        funs = functions(robot, order)
        result["counts"][order] = {k: f.n_instructions() for k, f in funs.items()}
    funs = functions(robot, 2)
    inputs = {k: inputs_for(robot, f, 2) for k, f in funs.items()}
    times = ctiming.time_functions({k: dense(f) for k, f in funs.items()}, inputs, calls=args.calls,
                                   repeats=args.runs, tag="regressor")
    result["ns_per_call"] = {k: statistics.median(v) for k, v in times.items()}
    result["compiler"] = ctiming.compiler_version()
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "regressor.json").write_text(json.dumps(result, indent=1))
    rows = ["Panda (7 joints); instructions after cse (`n_instructions`), and generated C at -O3,"
            f" median of {args.runs} runs of {args.calls} calls ({result['compiler']}).", "",
            "| Function | instructions, order 0 | instructions, order 2 | ratio to folded (order 2) |"
            " ns per call, order 2 | ratio |", "|---|---|---|---|---|---|"]
    c0, c2, ns = result["counts"][0], result["counts"][2], result["ns_per_call"]
    for k in funs:
        rows.append(f"| `{k}` | {c0[k]} | {c2[k]} | {c2[k] / c2['folded']:.2f} | {ns[k]:.0f} | "
                    f"{ns[k] / ns['folded']:.2f} |")
    text = "\n".join(rows) + "\n"
    (RESULTS / "regressor.md").write_text(text)
    print(text)
    return result


if __name__ == "__main__":
    main()
