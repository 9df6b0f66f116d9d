"""Independent check of a plan: run its motor torque open loop on the elastic-joint robot.

The plant (:class:`ocp.ElasticJointPlant`) integrates Spong's model with Pinocchio's ABA on the
link side, so none of our inverse dynamics is in the loop. The input is the plan's u(t): on
interval k it is the flat map of the exact polynomial state, ``u = B theta'' + D theta' + tau``
evaluated at ``t_k + s`` with that interval's q'''' (u jumps at the nodes, so each interval is
integrated separately, restarting the stiff integrator at the jump). After T the input is the
planned static torque at the goal, ``tau(T) = g(q_goal)`` for a rest-to-rest plan, which holds
the elastic robot still if the plan ended at rest.

If the plan is right, the simulated link positions stay on the plan up to the integrator's
tolerance; with a model mismatch (e.g. a payload, :func:`ocp.with_payload`) they do not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plant import ElasticJointPlant
from .solution import Solution


@dataclass
class SimulationResult:
    """Simulated and planned trajectories on the same times ``t`` (each (len(t), n)).

    ``deviation``: max |q_sim - q_plan| over [0, T] [rad or m]; ``deviation_theta``: the same
    for the motor angle; ``residual``: max |q_sim - q_goal| over the hold phase after T (0 if
    no hold was simulated).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    q_plan: np.ndarray
    theta_plan: np.ndarray
    u: np.ndarray
    T: float
    deviation: float
    deviation_theta: float
    residual: float


def simulate(solution: Solution, plant: ElasticJointPlant | None = None, hold: float = 0.0,
             samples_per_interval: int = 10, rtol: float = 1e-10, atol: float = 1e-10,
             method: str = "Radau") -> SimulationResult:
    """Integrate the elastic robot from the plan's initial state under the plan's u(t).

    ``plant`` defaults to ``ElasticJointPlant(solution.robot, solution.sea)``; pass one with
    another Pinocchio model to study a mismatch. ``hold`` [s] continues after T with the
    static goal torque. The comparison uses ``samples_per_interval + 1`` points per interval.
    """
    if plant is None:
        plant = ElasticJointPlant(solution.robot, solution.sea)
    if plant.n != solution.n:
        raise ValueError(f"the plant has {plant.n} joints, the plan {solution.n}")
    if hold < 0:
        raise ValueError(f"hold must be >= 0, got {hold}")
    n, h = solution.n, solution.h
    start = solution.evaluate([0.0])
    x = np.concatenate([start["q"][0], start["dq"][0], start["theta"][0], start["dtheta"][0]])
    s_eval = np.linspace(0.0, h, samples_per_interval + 1)
    times, states, inputs = [], [], []
    for k in range(solution.N):
        def u_of_t(s, k=k):
            s = np.array([min(max(s, 0.0), h)])
            return solution.evaluate_interval(np.array([k]), s)["u"][0]

        t, X = plant.simulate(u_of_t, x, h, t_eval=s_eval, method=method, rtol=rtol, atol=atol)
        times.append(k * h + t)
        states.append(X)
        inputs.append(solution.evaluate_interval(np.full(t.size, k), t)["u"])
        x = X[-1]
    plan = solution.evaluate_interval(np.repeat(np.arange(solution.N), s_eval.size),
                              np.tile(s_eval, solution.N))
    t_all, X_all, U_all = np.concatenate(times), np.vstack(states), np.vstack(inputs)
    q_plan, theta_plan = plan["q"], plan["theta"]
    deviation = float(np.max(np.abs(X_all[:, :n] - q_plan)))
    deviation_theta = float(np.max(np.abs(X_all[:, 2 * n:3 * n] - theta_plan)))
    residual = 0.0
    if hold > 0:
        u_hold = solution.tau[-1]
        t_hold = np.linspace(0.0, hold, max(2, int(np.ceil(hold / h)) * samples_per_interval + 1))
        t, X = plant.simulate(lambda s: u_hold, x, hold, t_eval=t_hold, method=method,
                              rtol=rtol, atol=atol)
        residual = float(np.max(np.abs(X[:, :n] - solution.q[-1])))
        t_all = np.concatenate([t_all, solution.T + t])
        X_all = np.vstack([X_all, X])
        U_all = np.vstack([U_all, np.tile(u_hold, (t.size, 1))])
        q_plan = np.vstack([q_plan, np.tile(solution.q[-1], (t.size, 1))])
        theta_plan = np.vstack([theta_plan, np.tile(solution.theta[-1], (t.size, 1))])
    return SimulationResult(
        t=t_all, q=X_all[:, :n], dq=X_all[:, n:2 * n], theta=X_all[:, 2 * n:3 * n],
        dtheta=X_all[:, 3 * n:], q_plan=q_plan, theta_plan=theta_plan, u=U_all, T=solution.T,
        deviation=deviation, deviation_theta=deviation_theta, residual=residual,
    )
