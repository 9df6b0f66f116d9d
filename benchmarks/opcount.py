"""Operation counts read from the CasADi expression graph, next to the paper's Tables 3 and 4.

Run from the repository root:  python -m benchmarks.opcount  (a few seconds)

Counts by ``pga_casadi.opcount.count`` (multiplications, additions, sign changes, sin/cos and
other operations of the cse'd SX Function; the rules are in its docstring).

1. Primitives (Table 3) with every argument symbolic, so nothing folds.
2. Kinematics per joint of a general revolute robot with symbolic constants (joint lines /
   screws and home motors are SX symbols): the increment from n to n + 1 joints.
3. Whole algorithms at order 2, by phase, for (a) a general revolute robot - a random chain
   with generic numeric constants (no zero or one to exploit; constants are precomputed, as
   any implementation would) - per joint, and (b) the Panda (its constants fold), totals.
   Phases are cumulative Functions, each cse'd: forward pass (twists in the frame where the
   inertia acts), + Newton-Euler (momenta and their derivatives), + backward (wrench
   recursion, torques). For the PGA formulations the phase boundaries are the intermediate
   results of ``pga_casadi.dynamics.inverse_dynamics_phases``.

Writes ``benchmarks/results/opcount.{json,md}``.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.opcount")

import argparse
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi import algebra
from pga_casadi import dynamics as pga_dynamics
from pga_casadi.baselines import poe
from pga_casadi.kinematics import INPUT_NAMES, forward_recursion
from pga_casadi.opcount import PAPER_KINEMATICS_SAVING, PAPER_TABLE3, count, count_expr
from pga_casadi.testing.chains import random_chain

RESULTS = Path(__file__).resolve().parent / "results"

def _sym(name, n):
    return ca.SX.sym(name, n)


# --- 1. primitives ----------------------------------------------------------------------------


def primitives() -> dict:
    q = _sym("q", 1)
    L, X, V = _sym("L", 6), _sym("X", 6), _sym("V", 6)
    M1, M2 = _sym("M1", 8), _sym("M2", 8)
    R1, R2, p1, p2 = _sym("R1", 9), _sym("R2", 9), _sym("p1", 3), _sym("p2", 3)
    A, B, x6 = _sym("A", 36), _sym("B", 36), _sym("x", 6)
    R1m, R2m = ca.reshape(R1, 3, 3), ca.reshape(R2, 3, 3)
    Am, Bm = ca.reshape(A, 6, 6), ca.reshape(B, 6, 6)
    out = {
        "exponential": {
            "pga": count_expr([q, L], [algebra.joint_motor(q, L)]),
            "poe": count_expr([q, L], list(poe.screw_exponential(L, q, prismatic=False))),
        },
        "Lie bracket": {
            "pga": count_expr([X, V], [algebra.bracket(X, V)]),
            "poe": count_expr([X, V], [poe.ad(V, X)]),
        },
        "rigid-body motion of a line": {
            "pga": count_expr([M1, L], [algebra.sandwich(M1, L)]),
            "poe": count_expr([R1, p1, L], [poe.adjoint(R1m, p1, L)]),
        },
        "motor product (GP)": {"pga": count_expr([M1, M2], [algebra.motor_product(M1, M2)])},
        "6x6 matrix product (6MM)": {"poe": count_expr([A, B], [ca.mtimes(Am, Bm)])},
        "4x4 matrix product (4MM)": {
            # homogeneous transforms: (R1, p1)(R2, p2) = (R1 R2, R1 p2 + p1)
            "poe": count_expr([R1, p1, R2, p2], [ca.mtimes(R1m, R2m), ca.mtimes(R1m, p2) + p1]),
        },
        "6x6 matrix-vector (6MV)": {
            "pga": count_expr([A, x6], [ca.mtimes(Am, x6)]),
            "poe": count_expr([A, x6], [ca.mtimes(Am, x6)]),
        },
    }
    return out


# --- 2. kinematics with symbolic constants ------------------------------------------------------


def _symbolic_robot(n: int):
    """Duck-typed robot for ``kinematics.forward_recursion``: symbolic lines and home motors."""
    lines = [_sym(f"L0_{i}", 6) for i in range(n)]
    motors = [_sym(f"M0_{i}", 8) for i in range(n)]
    robot = SimpleNamespace(n=n, lines=lines, home_motors=motors, is_prismatic=lambda i: False)
    return robot, lines + motors


def _symbolic_chain(n: int):
    screws = [_sym(f"Y_{i}", 6) for i in range(n)]
    coms = [_sym(f"c_{i}", 3) for i in range(n)]
    inertias = [ca.reshape(_sym(f"I_{i}", 9), 3, 3) for i in range(n)]
    masses = [_sym(f"m_{i}", 1) for i in range(n)]
    g = _sym("g", 3)
    chain = poe.ScrewChain(screws, ["revolute"] * n, masses, coms, inertias, g)
    params = screws + coms + [ca.reshape(i, 9, 1) for i in inertias] + masses + [g]
    return chain, params


def kinematics_symbolic(n: int, order: int = 2) -> dict:
    """Kinematics of the n-joint symbolic robot to twist derivative ``order + 1`` (what
    order-2 inverse dynamics needs), both methods: counts for n joints."""
    K = order + 1
    qd = [_sym(INPUT_NAMES[j], n) for j in range(K + 2)]
    robot, params = _symbolic_robot(n)
    # base acceleration zero here: it only touches the first joint, and the per-joint
    # increments (n to n + 1) are what is reported
    _, body_motors, lines, twists = forward_recursion(robot, qd, K)
    pga_out = body_motors + [x for L in lines for x in L[: order + 1]] + [
        x for V in twists for x in V]
    chain, cparams = _symbolic_chain(n)
    S, V, M = poe.poe_forward(chain, qd, K)
    # the POE kinematics: screws, twists and the pose g_i (R, p) that carries the inertia;
    # the spatial inertia itself is counted with the dynamics
    poe_out = [x for s in S for x in s[: order + 1]] + [x for v in V for x in v]
    poe_out += [poe_pose(chain, qd)]
    return {
        "pga": count_expr(qd + params, pga_out),
        "poe": count_expr(qd + cparams, poe_out),
    }


def poe_pose(chain, qd):
    R, p = ca.DM.eye(3), ca.DM.zeros(3, 1)
    for i in range(chain.n):
        Re, pe = poe.screw_exponential(chain.screws[i], qd[0][i], False)
        R, p = ca.mtimes(R, Re), p + ca.mtimes(R, pe)
    return ca.vertcat(ca.vec(R), p)


# --- 3. whole algorithms by phase ---------------------------------------------------------------


def pga_phases(robot, formulation: str, order: int = 2) -> dict:
    qd = [_sym(INPUT_NAMES[j], robot.n) for j in range(order + 3)]
    phases = pga_dynamics.inverse_dynamics_phases(robot, qd, order, formulation)
    forward = [x for V in phases["twists"] for x in V]
    ne = forward + [x for f in phases["wrenches"] for x in f]
    return _phase_counts(qd, forward, ne, ne + list(phases["tau"]))


def poe_phases(model, order: int = 2) -> dict:
    chain = poe._as_chain(model)
    qd = [_sym(INPUT_NAMES[j], chain.n) for j in range(order + 3)]
    K = order + 1
    S, V, M = poe.poe_forward(chain, qd, K)
    forward = [x for s in S for x in s[: order + 1]] + [x for v in V for x in v]
    ne = forward + [x for i in range(chain.n) for x in poe.poe_momenta(V[i], M[i], K)[1:]]
    tau = poe.poe_inverse_dynamics_expressions(chain, qd, order)
    return _phase_counts(qd, forward, ne, ne + list(tau))


def _phase_counts(qd, forward, ne, full) -> dict:
    a, b, c = (count_expr(qd, x) for x in (forward, ne, full))
    return {"forward": a, "newton_euler": _minus(b, a), "backward": _minus(c, b), "sum": c}


def _minus(x: dict, y: dict) -> dict:
    return {k: x[k] - y[k] for k in x}


def algorithm_counts(order: int = 2, sizes=(6, 7)) -> dict:
    """Per-joint increments on generic random revolute chains, and Panda totals."""
    out = {"general_per_joint": {}, "panda": {}}
    per_n = {}
    for n in sizes:
        model = random_chain(n, seed=1, prismatic_every=0)
        robot = pc.RobotModel.from_pinocchio(model)
        per_n[n] = {
            "pga": pga_phases(robot, "local", order),
            "pga_paper": pga_phases(robot, "paper", order),
            "poe": poe_phases(model, order),
        }
    lo, hi = sizes
    for method in per_n[hi]:
        out["general_per_joint"][method] = {
            phase: {k: (per_n[hi][method][phase][k] - per_n[lo][method][phase][k]) / (hi - lo)
                    for k in per_n[hi][method][phase]}
            for phase in ("forward", "newton_euler", "backward", "sum")
        }
    robot = pc.RobotModel.from_example_robot_data("panda")
    out["panda"] = {
        "pga": pga_phases(robot, "local", order),
        "pga_paper": pga_phases(robot, "paper", order),
        "poe": poe_phases(robot.pinocchio_model, order),
    }
    for method, f in (
        ("pga", pc.inverse_dynamics(robot, order)),
        ("pga_paper", pc.inverse_dynamics(robot, order, formulation="paper")),
        ("poe", poe.poe_inverse_dynamics(robot.pinocchio_model, order)),
    ):
        out["panda"][method]["total"] = count(f)
    return out


# --- report -------------------------------------------------------------------------------------


def _ma(c) -> str:
    return "-" if c is None else f"{c['mul']:.0f} / {c['add']:.0f}"


def markdown(result: dict) -> str:
    lines = ["### Primitives (all arguments symbolic): multiplications / additions", "",
             "| operation | PGA (ours) | PGA (paper) | POE (ours) | POE (paper) |",
             "|---|---:|---:|---:|---:|"]
    for name, row in result["primitives"].items():
        paper = PAPER_TABLE3[name]
        cells = [_ma(row.get("pga")),
                 "-" if paper["pga"] is None else "{} / {}".format(*paper["pga"]),
                 _ma(row.get("poe")),
                 "-" if paper["poe"] is None else "{} / {}".format(*paper["poe"])]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    kin = result["kinematics_symbolic_per_joint"]
    sav_m = 1 - kin["pga"]["mul"] / kin["poe"]["mul"]
    sav_a = 1 - kin["pga"]["add"] / kin["poe"]["add"]
    lines += ["", "### Kinematics per joint, symbolic constants (order-2 inverse dynamics needs "
              "twists to the 3rd derivative)", "",
              "| | multiplications | additions | sin, cos | other |", "|---|---:|---:|---:|---:|",
              f"| PGA (Algorithm 1) | {kin['pga']['mul']:.0f} | {kin['pga']['add']:.0f} | "
              f"{kin['pga']['trig']:.0f} | {kin['pga']['other']:.0f} |",
              f"| POE (Müller) | {kin['poe']['mul']:.0f} | {kin['poe']['add']:.0f} | "
              f"{kin['poe']['trig']:.0f} | {kin['poe']['other']:.0f} |",
              f"| PGA saving | {100 * sav_m:.1f} % | {100 * sav_a:.1f} % | | |",
              f"| paper's saving (Table 4) | {100 * PAPER_KINEMATICS_SAVING['mul']:.2f} % | "
              f"{100 * PAPER_KINEMATICS_SAVING['add']:.2f} % | | |"]
    for title, key in (
        ("General revolute robot (generic constants), per joint, order 2", "general_per_joint"),
        ("Panda, order 2, totals", "panda"),
    ):
        panda = key == "panda"
        lines += ["", f"### {title}: multiplications / additions", "",
                  "| method | forward | Newton-Euler | backward | sum of phases |"
                  + (" Function: mul / add (instructions) |" if panda else ""),
                  "|---|---:|---:|---:|---:|" + ("---:|" if panda else "")]
        for method, ph in result["algorithms"][key].items():
            cells = [_ma(ph[p]) for p in ("forward", "newton_euler", "backward", "sum")]
            if panda:
                t = ph["total"]
                cells.append(f"{t['mul']} / {t['add']} ({t['instructions']})")
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    k6, k7 = kinematics_symbolic(6), kinematics_symbolic(7)
    result = {
        "primitives": primitives(),
        "kinematics_symbolic_per_joint": {m: _minus(k7[m], k6[m]) for m in ("pga", "poe")},
        "algorithms": algorithm_counts(),
        "paper_table3": {k: v for k, v in PAPER_TABLE3.items()},
        "paper_kinematics_saving": PAPER_KINEMATICS_SAVING,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "opcount.json").write_text(json.dumps(result, indent=1, default=_np) + "\n")
    table = markdown(result)
    (RESULTS / "opcount.md").write_text(table)
    print(table)
    return 0


def _np(x):
    if isinstance(x, (np.integer, np.floating)):
        return x.item()
    raise TypeError(type(x))


if __name__ == "__main__":
    sys.exit(main())
