"""One task solved in this process: the planner call, the checks of its plan, its row.

A worker's solver process (:mod:`.solver_process`) runs :func:`solve_in_process` for each
task it is handed. Compiled-code sharing: the process keeps the robot model (with its payload)
and its ``pga_casadi.inverse_dynamics(order=2)`` per (robot, payload), built on the first task
that needs them and shared by every later task of that structure (:func:`_structure`). With
the present :class:`ocp.PointToPoint` the start and goal are constants of the NLP, so the NLP
itself is built per task (:func:`plan`).
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import pga_casadi as pc

from .. import limits as limit_tools
from ..errors import OCPFailed
from ..problem import PointToPoint, constraint_values
from .robots import load_robot, make_sea, position_bounds, study_payload

if TYPE_CHECKING:
    import casadi as ca

    from ..sea import SEAParameters
    from ..solution import Solution

# Limits within this fraction of their bound count as active in a row.
ACTIVE_TOLERANCE = 1e-3

# Solver options for the task's log (docs: "Per-task logs"); the study's [solver] table
# overrides them. They change what is printed, not the result, so they are not in the task id.
LOG_OPTIONS = {"ipopt": {"print_time": True, "ipopt.print_level": 5},
               "fatrop": {"print_time": True, "fatrop.print_level": 10}}


def plan(robot: pc.RobotModel, sea: SEAParameters, task: dict,
         inverse_dynamics: ca.Function) -> tuple[Solution, float, bool]:
    """Solve one task with :class:`ocp.PointToPoint` (the one place that calls the planner).

    Returns ``(solution, build_seconds, compiled)``; raises what ``PointToPoint`` raises
    (:class:`ocp.OCPFailed`, :class:`ocp.InfeasibleLimits`, ``ValueError``).
    """
    limits, p = task["limits"], task["problem"]
    problem = PointToPoint(
        robot, sea, task["q_start"], task["q_goal"], N=p["N"], objective=p["objective"],
        T=p["T"], T_bounds=p["T_bounds"], inner_points=p["inner_points"],
        position_limits=position_bounds(limits),
        velocity_limit=limits["velocity"], acceleration_limit=limits["acceleration"],
        jerk_limit=limits["jerk"], solver_options={**LOG_OPTIONS["ipopt"], **task["solver"]},
        inverse_dynamics=inverse_dynamics, threads=1)  # the worker processes are the parallelism
    solution = problem.solve(guess=p["guess"])
    return (solution, float(getattr(problem, "build_seconds", np.nan)),
            bool(getattr(problem, "compiled", False)))


_STRUCTURES: dict = {}


def _structure(task: dict):
    """(robot with payload, its inverse dynamics, seconds spent building them now), cached in
    this process per (robot, payload)."""
    key = json.dumps([task["robot"], task["payload"]], sort_keys=True)
    if key in _STRUCTURES:
        return (*_STRUCTURES[key], 0.0)
    t0 = time.perf_counter()
    bare = load_robot(task["robot"])
    robot = study_payload(bare, task["payload"]).attach(bare)
    built = (robot, pc.inverse_dynamics(robot, order=2))
    _STRUCTURES[key] = built
    return (*built, time.perf_counter() - t0)


def usage(solution: Solution, samples: int = 10) -> dict:
    """How much of each limit the plan uses: ``max (x - mid) / half`` over the joints and a
    grid ``samples`` times finer than the plan's, with ``mid, half`` the middle and half width
    of the limit interval (1 = on the bound; symmetric limits: ``max |x| / limit``)."""
    values = constraint_values(solution.on_intervals(samples), solution.sea)
    out = {}
    for name, (lo, hi) in solution.limits.items():
        value = limit_tools.worst_usage(values[name], lo, hi)
        if np.isfinite(value):  # a limit on at least one joint
            out[name] = value
    return out


def worst_violation(report: dict, limits: dict) -> tuple[float, str]:
    """The largest entry of ``Solution.verify`` in units of its limit (the largest bound of
    that family; radians for ``q`` and ``dynamics``), and its name."""
    scaled = {}
    for name, value in report.items():
        scaled[name] = value / limit_tools.family_scale(name, limits)
    name = max(scaled, key=scaled.get)
    return float(scaled[name]), name


def base_row(task: dict) -> dict:
    """The columns of a row that come from the task itself."""
    return {"id": task["id"], "point": task["point"], "task": task["task"],
            **{k: v for k, v in task["grid"].items()},
            "q_start": task["q_start"], "q_goal": task["q_goal"],
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def solve_in_process(task: dict, stage=None) -> dict:
    """Run one task in this process: ``{"row": dict, "files": {name: bytes}}``, never raises.

    ``stage`` is called with "solving" and "verifying" (the solver process adds "compiling"
    and "compiled" from the ``ocp.compiled`` log, :mod:`.solver_process`)."""
    def report(name):
        if stage is not None:
            stage(name)

    t0 = time.perf_counter()
    row = base_row(task)
    files, details = {}, {}
    try:
        report("solving")
        robot, inverse_dynamics, model_time = _structure(task)
        row["model_seconds"] = model_time
        sea = make_sea(task["sea"], robot.n)
        solution, build_time, compiled = plan(robot, sea, task, inverse_dynamics)
        report("verifying")
        verified = solution.verify(samples=10)
        worst, worst_name = worst_violation(verified, solution.limits)
        use = usage(solution)
        row.update(status=solution.status, success=True, reason="", T=solution.T,
                   objective=solution.objective, iterations=solution.iterations,
                   solve_seconds=solution.solve_seconds, build_seconds=build_time,
                   compiled=compiled, worst_violation=worst, worst_violation_name=worst_name,
                   active_limits=";".join(k for k, v in sorted(use.items())
                                          if v >= 1 - ACTIVE_TOLERANCE),
                   **{f"usage_{k}": v for k, v in sorted(use.items())})
        details["verify"] = verified
        with tempfile.TemporaryDirectory() as tmp:
            for path in solution.save(Path(tmp) / "solution"):
                files[path.name] = path.read_bytes()
    except OCPFailed as exc:
        row.update(status=exc.status, success=False, reason=str(exc),
                   iterations=-1 if exc.iterations is None else exc.iterations)
        details["violations"] = exc.violations
    except Exception as exc:  # any failure is a row with its reason, never dropped
        row.update(status="exception", success=False, reason=f"{type(exc).__name__}: {exc}")
        details["traceback"] = traceback.format_exc()
    row["task_seconds"] = time.perf_counter() - t0
    row["details"] = details
    return {"row": row, "files": files}

