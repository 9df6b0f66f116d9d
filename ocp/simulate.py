"""Independent check of a plan: run its motor torque open loop on the elastic-joint robot.

The plant (:class:`ocp.ElasticJointPlant`) integrates Spong's model with Pinocchio's ABA on the
link side, so none of our inverse dynamics is in the loop. The input is the plan's u(t): on
interval k it is the flat map of the exact polynomial state, ``u = B theta'' + D theta' + tau``
evaluated at ``t_k + s`` with that interval's q'''' (u jumps at the nodes, so each interval is
integrated separately, restarting the stiff integrator at the jump). After T the input is the
planned static torque at the goal, ``tau(T) = g(q_goal)`` for a rest-to-rest plan, which holds
the elastic robot still if the plan ended at rest.

If the plan is right, the simulated link positions stay on the plan up to the integrator's
tolerance; with a model mismatch (e.g. a payload, :meth:`pga_casadi.Payload.attach_pinocchio`) they do not.
:func:`track` runs a reference through the motor-position loop of an SEA drive instead. Both
are built on :meth:`ElasticJointPlant.simulate`.

The integrator asks for the input at every stage of every step, tens of thousands of times per
plan: :class:`PlanInterpolant` gives the plan's signals there in microseconds (Chebyshev
polynomials fitted on each interval to the exact values), where the flat map of
:meth:`Solution.evaluate` takes about a millisecond per call. The plant is not stiff without
Coulomb friction (its fastest modes, the springs against the link and motor inertias, are a
few hundred rad/s, far below what the tolerances ask of the step), so the default integrator
is the explicit 8th-order ``"DOP853"``: on the Panda's plans it takes a third to a fifth of
the CPU time of the implicit ``"Radau"`` at its default tolerances and is the more accurate
of the two (``benchmarks/results/cold_start.md``). With Coulomb friction, whose smoothing over
``coulomb_velocity`` is stiff, the default is ``"Radau"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev

from .plant import ElasticJointPlant, PlantTrajectory
from .solution import Solution


@dataclass
class SimulationResult(PlantTrajectory):
    """The simulated plant (a :class:`~ocp.plant.PlantTrajectory`) beside the plan, on the
    same times ``t`` (each (len(t), n)), and the largest deviations.

    Returned by :func:`simulate`. The times run over [0, T], ``samples + 1`` per
    interval (so the nodes appear twice), then over the hold phase after T if one was simulated.

    Parameters
    ----------
    t : numpy.ndarray, shape (m,)
        Times [s].
    q, dq : numpy.ndarray, shape (m, n)
        Simulated link positions and velocities [rad, rad/s; m, m/s for a prismatic joint].
    theta, dtheta : numpy.ndarray, shape (m, n)
        Simulated motor angles and velocities [rad, rad/s].
    q_plan, theta_plan : numpy.ndarray, shape (m, n)
        Planned link positions and motor angles (in the hold phase those at T).
    u : numpy.ndarray, shape (m, n)
        The applied motor torque [Nm].
    T : float
        Duration of the plan [s].
    deviation : float
        ``max |q_sim - q_plan|`` over [0, T] [rad or m].
    deviation_theta : float
        The same for the motor angle, ``max |theta_sim - theta_plan|`` over [0, T] [rad].
    residual : float
        ``max |q_sim - q_goal|`` over the hold phase after T [rad or m] (0 if no hold was
        simulated).
    """

    q_plan: np.ndarray
    theta_plan: np.ndarray
    T: float
    deviation: float
    deviation_theta: float
    residual: float


#: degree of the Chebyshev polynomials of :class:`PlanInterpolant` (relative error about 1e-13
#: on the Panda's plans at N = 100, against :meth:`Solution.evaluate`)
INTERPOLANT_DEGREE = 10


class PlanInterpolant:
    """A plan's signals as one polynomial per interval: cheap to evaluate at one time.

    On every interval k the signals (e.g. ``u``, ``theta``, ``dtheta``: any key of
    :meth:`Solution.evaluate_interval`) are analytic in the time s from the node; they are
    sampled exactly (:meth:`Solution.evaluate_interval`, one vectorised call) at the
    ``degree + 1`` Chebyshev points of the interval and interpolated there. The error is
    that of Chebyshev interpolation of an analytic function, tested against the exact
    evaluation; it falls geometrically with ``degree``.

    Parameters
    ----------
    solution : Solution
        The plan.
    keys : sequence of str
        The signals, each (n,) at a time.
    degree : int
        Polynomial degree per interval, >= 1 (default :data:`INTERPOLANT_DEGREE`).

    Raises
    ------
    ValueError
        For an unknown key or a degree < 1.
    """

    def __init__(self, solution: Solution, keys: Sequence[str], degree: int = INTERPOLANT_DEGREE):
        if int(degree) != degree or degree < 1:
            raise ValueError(f"degree must be an integer >= 1, got {degree!r}")
        self.keys, self.degree = tuple(keys), int(degree)
        self.N, self.n, self.h, self.T = solution.N, solution.n, solution.h, solution.T
        x = np.cos(np.pi * (np.arange(self.degree + 1) + 0.5) / (self.degree + 1))
        values = solution.evaluate_interval(np.repeat(np.arange(self.N), x.size),
                                            np.tile((x + 1.0) * self.h / 2, self.N))
        unknown = [key for key in self.keys if key not in values or key == "t"]
        if unknown:
            raise ValueError(f"unknown signals {unknown}; known: {sorted(set(values) - {'t'})}")
        samples = np.concatenate([values[key].reshape(self.N, x.size, self.n)
                                  for key in self.keys], axis=2)
        # coefficients (N, degree + 1, keys * n): the Vandermonde system of the Chebyshev
        # points, solved once for all intervals
        self._c = np.einsum("ij,kjl->kil", np.linalg.inv(chebyshev.chebvander(x, self.degree)),
                            samples)

    def on_interval(self, k: int, s: float) -> tuple[np.ndarray, ...]:
        """The signals (in the order of ``keys``, each (n,)) at ``t_k + s`` with interval k's
        polynomial (``s`` in [0, T/N]; s = T/N gives the left limit at node k + 1)."""
        x = 2.0 * s / self.h - 1.0
        basis = [1.0, x]
        for _ in range(self.degree - 1):
            basis.append(2.0 * x * basis[-1] - basis[-2])
        row = np.asarray(basis[:self.degree + 1]) @ self._c[k]
        n = self.n
        return tuple(row[i * n:(i + 1) * n] for i in range(len(self.keys)))

    def __call__(self, t: float) -> tuple[np.ndarray, ...]:
        """The signals at time ``t`` in [0, T]: at a node the interval to its right (at T the
        last), as :meth:`Solution.evaluate`."""
        k = min(max(int(t // self.h), 0), self.N - 1)
        return self.on_interval(k, t - k * self.h)


#: the default tolerance (rtol = atol) of :func:`simulate` and of :func:`track` per integrator:
#: DOP853's global error is larger than Radau's at the same tolerance, these give both about
#: 1e-10 rad on the Panda's plan (simulate) and 1e-9 rad (track)
DEFAULT_TOLERANCE = {"simulate": {"DOP853": 1e-12, "Radau": 1e-10},
                     "track": {"DOP853": 1e-11, "Radau": 1e-9}}


def default_method(plant: ElasticJointPlant) -> str:
    """The integrator of :func:`simulate` and :func:`track` for ``plant`` (module docstring):
    ``"Radau"`` with Coulomb friction, else ``"DOP853"``."""
    return "Radau" if plant.motor_coulomb is not None else "DOP853"


def _tolerances(of: str, method: str, rtol: float | None, atol: float | None) -> tuple[float, float]:
    default = DEFAULT_TOLERANCE[of].get(method, DEFAULT_TOLERANCE[of]["Radau"])
    return (default if rtol is None else rtol), (default if atol is None else atol)


def simulate(solution: Solution, plant: ElasticJointPlant | None = None, hold: float = 0.0,
             samples: int = 10, rtol: float | None = None,
             atol: float | None = None, method: str | None = None) -> SimulationResult:
    """Integrate the elastic robot from the plan's initial state under the plan's u(t).

    Open loop (module docstring): interval k is integrated on its own under
    ``u = B theta'' + D theta' + tau`` at ``t_k + s``, restarting the integrator at the jump of
    u at each node; after T the input is the static goal torque ``tau(T)``.

    Parameters
    ----------
    solution : Solution
        The plan.
    plant : ElasticJointPlant, optional
        The simulated robot; defaults to ``ElasticJointPlant(solution.robot, solution.sea)``.
        Pass one with another Pinocchio model to study a mismatch.
    hold : float
        Duration [s] of the hold phase after T, with the static goal torque (default 0: none).
    samples : int
        The comparison uses ``samples + 1`` points per interval (ends included).
    rtol, atol : float, optional
        Relative and absolute tolerances of the integrator (default
        :data:`DEFAULT_TOLERANCE` of the method).
    method : str, optional
        The ``scipy.integrate.solve_ivp`` method (default :func:`default_method`).

    Returns
    -------
    SimulationResult
        Simulated and planned trajectories, each of shape (m, n) with
        m = N (samples + 1) plus the points of the hold phase, and the largest
        deviations from the plan.

    Raises
    ------
    ValueError
        If the plant and the plan have different numbers of joints, or ``hold < 0``.
    RuntimeError
        If the integrator fails (:meth:`ElasticJointPlant.simulate`).
    """
    if plant is None:  # the plan's own robot, with the payload it was planned for
        model = None if solution.payload is None else solution.payload.attach_pinocchio(
            solution.robot.require_pinocchio())
        plant = ElasticJointPlant(solution.robot, solution.sea, model)
    if plant.n != solution.n:
        raise ValueError(f"the plant has {plant.n} joints, the plan {solution.n}")
    if hold < 0:
        raise ValueError(f"hold must be >= 0, got {hold}")
    method = method or default_method(plant)
    rtol, atol = _tolerances("simulate", method, rtol, atol)
    h = solution.h
    start = solution.evaluate([0.0])
    x = np.concatenate([start["q"][0], start["dq"][0], start["theta"][0], start["dtheta"][0]])
    s_eval = np.linspace(0.0, h, samples + 1)
    u_plan = PlanInterpolant(solution, ("u",))
    parts = []
    for k in range(solution.N):  # u jumps at the nodes: one integration per interval
        def u_of_t(s, k=k):
            return u_plan.on_interval(k, min(max(s, 0.0), h))[0]

        run = plant.simulate(u_of_t, x, h, t_eval=s_eval, method=method, rtol=rtol, atol=atol)
        run.t = k * h + run.t
        parts.append(run)
        x = run.x[-1]
    plan = solution.evaluate_interval(np.repeat(np.arange(solution.N), s_eval.size),
                                      np.tile(s_eval, solution.N))
    q_plan, theta_plan = plan["q"], plan["theta"]
    during = PlantTrajectory.concatenate(parts)
    deviation = float(np.max(np.abs(during.q - q_plan)))
    deviation_theta = float(np.max(np.abs(during.theta - theta_plan)))
    residual = 0.0
    if hold > 0:
        u_hold = solution.tau[-1]
        t_hold = np.linspace(0.0, hold, max(2, int(np.ceil(hold / h)) * samples + 1))
        after = plant.simulate(lambda s: u_hold, x, hold, t_eval=t_hold, method=method, rtol=rtol, atol=atol)
        residual = float(np.max(np.abs(after.q - solution.q[-1])))
        after.t = solution.T + after.t
        parts.append(after)
        q_plan = np.vstack([q_plan, np.tile(solution.q[-1], (after.t.size, 1))])
        theta_plan = np.vstack([theta_plan, np.tile(solution.theta[-1], (after.t.size, 1))])
    run = PlantTrajectory.concatenate(parts)
    return SimulationResult(
        run.t, run.q, run.dq, run.theta, run.dtheta, run.u, q_plan=q_plan, theta_plan=theta_plan,
        T=solution.T, deviation=deviation, deviation_theta=deviation_theta, residual=residual,
    )


def track(plant: ElasticJointPlant, reference, x0: np.ndarray, breaks, bandwidth: float = 40.0,
          damping: float = 0.7, max_step: float = 2e-3, rtol: float | None = None,
          atol: float | None = None, method: str | None = None) -> PlantTrajectory:
    """Run ``u = u_ff + Kp (theta_ref - theta) + Kd (theta_ref' - theta')`` on the plant,
    the motor-position loop of an SEA drive, with ``Kp = B wc^2``, ``Kd = 2 zeta wc B``
    (``wc = bandwidth`` [rad/s], ``zeta = damping``).

    ``reference(t)`` returns ``(u_ff, theta_ref, dtheta_ref)`` at time t [s] (of a plan: a
    :class:`PlanInterpolant`, which is called at every stage of every step). The plant is
    simulated (:meth:`ElasticJointPlant.simulate` with ``method``, default
    :func:`default_method`) from ``x0`` at ``breaks[0]`` piece by piece between consecutive
    ``breaks`` (sorted times, first and last the ends), where u_ff may jump, reporting at
    least every ``max_step`` seconds (so a break appears twice), with the tolerances
    ``rtol``, ``atol`` (default :data:`DEFAULT_TOLERANCE` of the method).

    Raises
    ------
    ValueError
        If ``breaks`` is not sorted or has fewer than two times, ``bandwidth`` or ``damping``
        is not positive, or ``max_step`` is not positive.
    RuntimeError
        If the integrator fails, with the time.
    """
    breaks = np.asarray(breaks, dtype=float).reshape(-1)
    if breaks.size < 2 or np.any(np.diff(breaks) < 0) or not np.all(np.isfinite(breaks)):
        raise ValueError(f"breaks must be at least two sorted finite times [s], got {breaks}")
    for name, value in (("bandwidth", bandwidth), ("damping", damping), ("max_step", max_step)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    n, B = plant.n, plant.sea.motor_inertia
    Kp, Kd = B * bandwidth ** 2, 2 * damping * bandwidth * B
    method = method or default_method(plant)
    rtol, atol = _tolerances("track", method, rtol, atol)

    def torque(t, x):
        u_ff, th, dth = reference(t)
        return u_ff + Kp * (th - x[2 * n:3 * n]) + Kd * (dth - x[3 * n:])

    parts, x = [], np.asarray(x0, dtype=float)
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        if b <= a:
            continue
        s_eval = np.linspace(0.0, b - a, max(2, int(np.ceil((b - a) / max_step)) + 1))
        try:
            run = plant.simulate(lambda s, x, a=a: torque(a + s, x), x, b - a, t_eval=s_eval,
                                 method=method, rtol=rtol, atol=atol, feedback=True)
        except RuntimeError as exc:
            raise RuntimeError(f"tracking from t = {a:.6g} s: {exc}") from None
        run.t = a + run.t
        parts.append(run)
        x = run.x[-1]
    return PlantTrajectory.concatenate(parts)
