"""An independent check of a plan's limits on the continuous motion, with Pinocchio.

Independent of the planner: the link motion q(t) is the plan's polynomial evaluated with numpy
(its nodes and q''''), the link torque is Spong's model by Pinocchio (``crba``, ``rnea``), its
time derivatives tau', tau'' are 5-point central differences in time of that torque along q(t)
(O(h^4)), and frames come from Pinocchio's forward kinematics. Nothing of the PGA recursions,
the flat maps or the NLP is used. ``python -m ocp.pinocchio_check results/<example>`` checks a
saved plan.
"""

from __future__ import annotations

import argparse
import json
from math import factorial
from pathlib import Path

import numpy as np
import pinocchio as pin

from . import limits as limit_tools

__all__ = ["continuous_values", "relative_violations", "frame_values", "loaded_model"]


def _polynomial(solution, k: int, s: np.ndarray) -> list:
    """q, q', q'', q''' at times s [s] from the start of interval k (numpy Taylor sums)."""
    x, d4 = solution.trajectory.nodes[k], solution.d4q[k]
    coeffs = [x[j] for j in range(4)] + [d4]
    out = []
    for r in range(4):
        out.append(sum(coeffs[j] * s[:, None] ** (j - r) / factorial(j - r)
                       for j in range(r, 5)))
    return out


def continuous_values(solution, refine: int = 20, model=None) -> dict:
    """``q, dq, ddq, d3q, tau, dtheta, u, spring_torque, deflection`` and ``t`` on
    ``refine + 1`` points of every interval (just inside its ends: the fourth derivative jumps
    at the nodes), shape (N (refine + 1), n), by Pinocchio (``model``: default the robot's)."""
    model = model if model is not None else loaded_model(solution)
    return _values(solution, refine, model, model.createData())


def _values(solution, refine, model, data) -> dict:
    K, B, D = solution.sea.stiffness, solution.sea.motor_inertia, solution.sea.motor_damping
    h = solution.h
    d = 1e-3 * h
    out = {k: [] for k in ("q", "dq", "ddq", "d3q", "tau", "dtheta", "u", "t")}

    def tau(q, dq, ddq):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        return M @ ddq + pin.rnea(model, data, q, dq, np.zeros_like(q))

    for k in range(solution.N):
        # interior samples stay 2d inside the interval: q'''' jumps at the nodes
        s = np.linspace(2 * d, h - 2 * d, refine + 1)
        stencil = np.concatenate([s + m * d for m in (-2, -1, 0, 1, 2)])
        q, dq, ddq, d3q = _polynomial(solution, k, stencil)
        f = np.array([tau(*v) for v in zip(q, dq, ddq, strict=True)]).reshape(5, s.size, -1)
        t0 = f[2]
        dtau = (-f[4] + 8 * f[3] - 8 * f[1] + f[0]) / (12 * d)
        ddtau = (-f[4] + 16 * f[3] - 30 * f[2] + 16 * f[1] - f[0]) / (12 * d ** 2)
        i = slice(2 * s.size, 3 * s.size)
        dtheta = dq[i] + dtau / K
        ddtheta = ddq[i] + ddtau / K
        out["q"].append(q[i]), out["dq"].append(dq[i]), out["ddq"].append(ddq[i])
        out["d3q"].append(d3q[i]), out["tau"].append(t0), out["dtheta"].append(dtheta)
        out["u"].append(B * ddtheta + D * dtheta + t0)
        out["t"].append(k * h + s)
    values = {k: np.concatenate(v) for k, v in out.items()}
    values["spring_torque"] = values["tau"]
    values["deflection"] = values["tau"] / K
    return values


def loaded_model(solution) -> pin.Model:
    """The robot's Pinocchio model with the plan's payload added to the link that carries its
    frame (Pinocchio's own inertia algebra: ``placement.act(Inertia.FromDynamicParameters)``).

    Parameters
    ----------
    solution : ocp.Solution
        The plan (``solution.payload``: a :class:`pga_casadi.Payload`, or None).

    Returns
    -------
    pinocchio.Model
        A copy with the payload, or the robot's model without one.
    """
    model = solution.robot.pinocchio_model
    if solution.payload is None:
        return model
    model = model.copy()
    frame, pi = solution.payload.frame, solution.payload.parameters()
    inertia = pin.Inertia.FromDynamicParameters(pi)
    if frame is None or frame in solution.robot.joint_names:
        joint = model.njoints - 1 if frame is None else model.getJointId(frame)
    else:
        placed = model.frames[model.getFrameId(frame)]
        joint, inertia = placed.parentJoint, placed.placement.act(inertia)
    model.inertias[joint] = model.inertias[joint] + inertia
    return model


def relative_violations(solution, refine: int = 20, model=None) -> dict:
    """Every limit of ``solution.limits``: the worst violation on the continuous motion in
    units of the bound crossed (:func:`ocp.limits.relative_violation`), by Pinocchio."""
    model = model if model is not None else loaded_model(solution)
    values = _values(solution, refine, model, model.createData())
    return {name: limit_tools.relative_violation(values[name], lo, hi)
            for name, (lo, hi) in solution.limits.items()}


def frame_values(solution, frame: str, refine: int = 20) -> dict:
    """Position (m, 3) and linear velocity (m, 3) of ``frame`` along the plan on ``refine + 1``
    points of every interval, by Pinocchio's forward kinematics, and ``t``."""
    model = solution.robot.pinocchio_model
    data = model.createData()
    fid = model.getFrameId(frame)
    fine = solution.on_intervals(refine)
    position, velocity = [], []
    for q, dq in zip(fine["q"], fine["dq"], strict=True):
        pin.forwardKinematics(model, data, q, dq)
        pin.updateFramePlacements(model, data)
        position.append(data.oMf[fid].translation.copy())
        velocity.append(pin.getFrameVelocity(model, data, fid,
                                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear.copy())
    return {"t": fine["t"], "position": np.array(position), "velocity": np.array(velocity)}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description="Check a saved plan's limits with Pinocchio.")
    parser.add_argument("plans", nargs="+", type=Path, help="directories holding solution.npz")
    parser.add_argument("--refine", type=int, default=20)
    args = parser.parse_args(argv)
    from pga_casadi import RobotModel

    from .panda import panda_robot
    from .solution import Solution

    out = {}
    for directory in args.plans:
        info = json.loads((directory / "solution.json").read_text())
        name = info["robot"]
        robot = panda_robot() if name == "panda" else RobotModel.from_example_robot_data(name)
        sol = Solution.load(directory / "solution", robot)
        report = relative_violations(sol, args.refine, loaded_model(sol))
        worst = max(report, key=report.get)
        print(f"{directory}: worst relative violation {report[worst]:.2e} ({worst}) on a "
              f"{args.refine}x finer grid, by Pinocchio")
        out[str(directory)] = report
    return out


if __name__ == "__main__":
    main()
