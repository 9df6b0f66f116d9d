"""What a competent user writes instead of ``ocp.PointToPoint``: the same task directly in
``casadi.Opti``, and in rockit.

Both take the task from a built-but-unsolved :class:`ocp.PointToPoint` (its robot, actuators,
limits, boundary states, grid and inner points), so that the baselines solve the same task as
the planner, not the planner's code: the rows are written here from the formulas.

- :func:`opti_baseline`: normalised time ``s = t / T``, the variables ``p_r = T^r q^(r)`` at
  the nodes and ``w = T^4 q''''`` per interval (scaled), the exact chain, the kinematic limits on
  the Bernstein coefficients (node values and inner coefficients), the motor-side rows at the
  inner nodes and the inner points and ``u`` on both sides of every node, ``expand`` and IPOPT
  with the planner's tolerances; its guess is the straight line with ruckig's duration.
- :func:`rockit_baseline`: rockit's multiple shooting on the chain of four integrators
  (q, q', q'', q''') with control q'''' (RK4, exact on the chain), free end time, every limit
  imposed on rockit's integrator grid (the nodes and ``inner_points`` points per interval), the
  same objective and tolerances. With ``solver="fatrop"`` it runs on CasADi's own fatrop plugin
  (no fatropy needed): rockit creates the variables stage by stage, the end time is made a
  variable of every interval (``UniformGrid(localize_T=True)``) so that no row couples an
  interval to a global variable, and fatrop's structure detection finds the stages; the
  objective gets the scale the planner computes for fatrop's monotone barrier
  (:mod:`ocp.objective_scale`).
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.ocp_baselines")

import time

import casadi as ca
import numpy as np

import ocp
from ocp.integrator_chain import transition
from ocp.objective_scale import RELATIVE_TOLERANCE
from ocp.problem import DEFAULT_SOLVER_OPTIONS, PLANNER_OPTIONS, bernstein_inner
from ocp.sea import flat_map_expressions

MOTOR_ROWS = {"u": "u", "dtheta": "dtheta", "spring_torque": "tau"}


def _ruckig(problem: ocp.PointToPoint):
    n = problem.n
    v, a, j = problem.guess_limits
    return ocp.RuckigTrajectory((problem.q_start, np.zeros(n), np.zeros(n)),
                                (problem.q_goal, np.zeros(n), np.zeros(n)), v, a, j)


def _motor_rows(problem, flat: dict, with_u: bool, with_rest: bool) -> list:
    """(expression / limit) of the motor-side limits of ``problem`` from the flat maps."""
    lim, sea, out = problem.limits, problem.sea, []
    for name in ("u", "dtheta", "spring_torque", "deflection"):
        if name not in lim or (name == "u" and not with_u) or (name != "u" and not with_rest):
            continue
        value = flat["tau"] / sea.stiffness if name == "deflection" else flat[MOTOR_ROWS[name]]
        out.append(value / lim[name][1])
    return out


def opti_baseline(problem: ocp.PointToPoint, inverse_dynamics) -> tuple:
    """The task of ``problem`` (rest to rest, minimum time) with ``casadi.Opti``.

    Returns
    -------
    (opti, T, build_s)
        The Opti instance with IPOPT set up, the T variable, the seconds to write it.
    """
    start = time.perf_counter()
    n, N, lim, robot, sea = problem.n, problem.N, problem.limits, problem.robot, problem.sea
    if np.any(problem.start_derivatives) or np.any(np.nan_to_num(problem.goal_derivatives)):
        raise ValueError("the Opti baseline is written for rest-to-rest tasks")
    guess = _ruckig(problem)
    T0 = guess.duration
    samples = guess.sample(np.linspace(0, T0, 201))
    scale = [1.0] + [max(1.0, np.abs(samples[:, r]).max() * T0 ** r) for r in (1, 2, 3)]
    scale.append(max(1.0, np.abs(np.diff(samples[:, 3], axis=0)).max() / (T0 / 200) * T0 ** 4))
    opti = ca.Opti()
    P = [scale[r] * opti.variable(n, N + 1) for r in range(4)]  # p_r = T^r q^(r) at the nodes
    W = scale[4] * opti.variable(n, N)  # T^4 q'''' per interval
    T = T0 * opti.variable()
    opti.minimize(T)
    Phi, Gamma = transition(1.0 / N)
    for i in range(4):  # exact chain in normalised time
        nxt = sum(Phi[i, j] * P[j][:, :N] for j in range(i, 4)) + Gamma[i] * W
        opti.subject_to(P[i][:, 1:] == nxt)
    for k, q in ((0, problem.q_start), (N, problem.q_goal)):
        opti.subject_to(P[0][:, k] == q)
        for r in (1, 2, 3):
            opti.subject_to(P[r][:, k] == 0)
    q_lo, q_hi = lim["q"]
    opti.subject_to(opti.bounded(q_lo, P[0][:, 1:N], q_hi))
    for r, name in enumerate(("q", "dq", "ddq", "d3q")):  # Bernstein coefficients, per unit
        if name not in lim:
            continue
        for k in range(N):
            if r > 0 and k > 0:
                opti.subject_to(opti.bounded(-1, P[r][:, k] / (T ** r * lim[name][1]), 1))
            Y = [P[i][:, k] for i in range(4)] + [W[:, k]]
            for row in bernstein_inner(r, N):
                b = sum(row[i] * Y[i] for i in range(5))
                if r == 0:
                    opti.subject_to(opti.bounded(q_lo, b, q_hi))
                else:
                    opti.subject_to(opti.bounded(-1, b / (T ** r * lim[name][1]), 1))
    m = problem.inner_points
    for k in range(N):  # the motor side: sigma = 0 (inner nodes; u also at t_0^+), inner points
        for j in range(m + 1):  # and u at sigma = 1 (t_{k+1}^-)
            sigma = j / (m + 1)
            Ph, Gh = transition(sigma / N)
            Y = [P[i][:, k] for i in range(4)]
            state = [sum(Ph[i, l] * Y[l] for l in range(i, 4)) + Gh[i] * W[:, k] for i in range(4)]
            args = [state[0]] + [state[r] / T ** r for r in (1, 2, 3)] + [W[:, k] / T ** 4]
            flat = flat_map_expressions(robot, sea, *args, inverse_dynamics=inverse_dynamics)
            for row in _motor_rows(problem, flat, True, j > 0 or k > 0):
                opti.subject_to(opti.bounded(-1, row, 1))
        args = [P[0][:, k + 1]] + [P[r][:, k + 1] / T ** r for r in (1, 2, 3)] + [W[:, k] / T ** 4]
        flat = flat_map_expressions(robot, sea, *args, inverse_dynamics=inverse_dynamics)
        for row in _motor_rows(problem, flat, True, False):
            opti.subject_to(opti.bounded(-1, row, 1))
    s = np.linspace(0, 1, N + 1)
    opti.set_initial(P[0], problem.q_start[:, None] + np.outer(problem.q_goal - problem.q_start, s))
    opti.set_initial(P[1], np.repeat((problem.q_goal - problem.q_start)[:, None], N + 1, 1))
    opti.set_initial(T, T0)
    opti.subject_to(opti.bounded(0.5 * T0, T, 20 * T0))
    opti.solver("ipopt", {"expand": True, **DEFAULT_SOLVER_OPTIONS["ipopt"]})
    return opti, T, time.perf_counter() - start


def rockit_baseline(problem: ocp.PointToPoint, inverse_dynamics, solver: str = "ipopt",
                    options: dict | None = None, objective_scale: float | None = None) -> tuple:
    """The task of ``problem`` in rockit (module docstring).

    Parameters
    ----------
    problem : ocp.PointToPoint
        The task (built or not).
    inverse_dynamics : casadi.Function
        The robot's inverse dynamics for :func:`ocp.sea.flat_map_expressions`.
    solver : str
        ``"ipopt"`` or ``"fatrop"`` (CasADi's plugin, stage structure detected).
    options : dict, optional
        More ``casadi.nlpsol`` options (over the planner's defaults for ``solver``).
    objective_scale : float, optional
        The factor T is multiplied by in the objective. Default 1 for IPOPT; for fatrop the
        planner's own scale of ``problem`` (``"auto"``, built if need be), with ``fatrop.tol``
        scaled as the planner scales it.

    Returns
    -------
    (ocp_object, T expression, build_s)
        Solve with ``ocp_object.solve()``; ``ocp_object._method.opti.stats()`` has the
        solver's statistics.

    Raises
    ------
    ImportError
        Without rockit (``pip install -e ".[bench]"``).
    """
    from rockit import FreeTime, MultipleShooting, Ocp, UniformGrid

    if solver not in ("ipopt", "fatrop"):
        raise ValueError(f"solver must be 'ipopt' or 'fatrop', got {solver!r}")
    if objective_scale is None:
        objective_scale = 1.0
        if solver == "fatrop":
            if problem.solver != "fatrop":
                raise ValueError("objective_scale=None with solver='fatrop' takes the planner's "
                                 "scale: pass a problem with solver='fatrop', or the scale")
            if problem._solver is None:
                problem._build()
            objective_scale = float(problem._objective_scale)

    start = time.perf_counter()
    n, N, lim, robot, sea = problem.n, problem.N, problem.limits, problem.robot, problem.sea
    guess = _ruckig(problem)
    T0 = guess.duration
    task = Ocp(T=FreeTime(T0))
    samples = guess.sample(np.linspace(0, T0, 201))
    scales = [max(1e-3, float(np.abs(samples[:, r]).max())) for r in range(4)]
    x = [task.state(n, scale=scales[r]) for r in range(4)]  # q, q', q'', q'''
    d4q = task.control(n, scale=max(1.0, scales[3] / T0 * 10))
    for r in range(3):
        task.set_der(x[r], x[r + 1])
    task.set_der(x[3], d4q)
    for r, name in enumerate(("q", "dq", "ddq", "d3q")):
        if name in lim:
            lo, hi = lim[name]
            task.subject_to(lo <= (x[r] <= hi), grid="integrator")
    flat = flat_map_expressions(robot, sea, *x, d4q, inverse_dynamics=inverse_dynamics)
    # at the end node rockit evaluates a row of the control with the last interval's control,
    # a row fatrop's stages cannot hold: there fatrop drops the end node's motor rows (at rest,
    # only u depends on the control)
    for row in _motor_rows(problem, flat, True, True):
        task.subject_to(-1 <= (row <= 1), grid="integrator", include_last=solver != "fatrop")
    task.subject_to(task.at_t0(x[0]) == problem.q_start)
    task.subject_to(task.at_tf(x[0]) == problem.q_goal)
    for r in (1, 2, 3):
        task.subject_to(task.at_t0(x[r]) == 0)
        task.subject_to(task.at_tf(x[r]) == 0)
    task.subject_to(0.5 * T0 <= (task.T <= 20 * T0))
    task.add_objective(objective_scale * task.T)
    task.set_initial(x[0], problem.q_start + (problem.q_goal - problem.q_start) * task.t / T0)
    task.set_initial(x[1], (problem.q_goal - problem.q_start) / T0)
    base = {k: v for k, v in DEFAULT_SOLVER_OPTIONS[solver].items() if k not in PLANNER_OPTIONS}
    grid = UniformGrid()
    if solver == "fatrop":
        # fatrop's stages: the end time becomes one variable per interval (equal to the
        # next one's), so that every row belongs to one interval
        base.update({"structure_detection": "auto",
                     "fatrop.tol": RELATIVE_TOLERANCE * objective_scale})
        grid = UniformGrid(localize_T=True)
    task.solver(solver, {"expand": True, **base, **dict(options or {})})
    task.method(MultipleShooting(N=N, M=problem.inner_points + 1, intg="rk", grid=grid))
    return task, task.T, time.perf_counter() - start
