"""Closed loop of a controller with an independently simulated plant, and its limit report.

The plant is :class:`ocp.plant.ElasticJointPlant` (Pinocchio's ABA on the link side), which may
differ from the controller's model (payload, stiffness error), so the loop checks the exported
controller against an implementation that shares no code with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import limits as limit_tools
from ..plant import PlantTrajectory
from .formulation import TrackingMPC
from .reference import Reference


@dataclass
class ClosedLoopResult(PlantTrajectory):
    """A :func:`closed_loop` run: the plant's trajectory every inner period and what the
    controller saw and did.

    With K samples, P = K substeps inner periods and n joints:

    Parameters
    ----------
    t : (P + 1,) array
        Every inner period [s], the last at the end of the run.
    q, dq, theta, dtheta : (P + 1, n) arrays
        The plant's state at ``t`` (:class:`ocp.plant.PlantTrajectory`).
    u : (P + 1, n) array
        The torque acting from ``t`` on [Nm] (the last one repeated at the end).
    q_ref : (P + 1, n) array
        The reference at ``t`` [rad].
    measurement : (P, 2n) array
        The encoders ``(q, theta)`` given at every call [rad].
    step_t : (K,) array
        The sample times of the steps [s].
    step_measurement, step_u : (K, 2n), (K, n) arrays
        The encoders given at each step and the torque it returned [rad, Nm].
    status, qp_iterations : (K,) int arrays
        Each step's :class:`MPCStatus` and QP iterations.
    windows : (K, horizon + 1, n) array
        The reference windows given to the steps [rad].
    shadow_max_du : float
        ``max |u - u_shadow|`` [Nm] over every call (0 without a shadow).
    shadow_status_equal : bool
        Whether the shadow's statuses were the controller's (True without a shadow).
    """

    q_ref: np.ndarray
    measurement: np.ndarray
    step_t: np.ndarray
    step_measurement: np.ndarray
    step_u: np.ndarray
    status: np.ndarray
    qp_iterations: np.ndarray
    windows: np.ndarray
    shadow_max_du: float
    shadow_status_equal: bool


def closed_loop(controller, plant, reference: Reference, t_final: float, dt: float,
                x0: np.ndarray | None = None, shadow=None, noise=None, seed: int = 0,
                encoder_counts: int | None = None, delay: int = 0) -> ClosedLoopResult:
    """Run ``controller`` against ``plant`` for ``t_final`` seconds, as an embedded torque loop.

    Every inner period ``h = dt / controller.substeps`` the controller gets the encoders
    ``y = (q, theta)`` and returns a torque: ``step(y, window)`` at the samples k dt and
    ``torque(y, t)`` in between; the torque is held over the period (zero-order hold). The
    plant is integrated by :meth:`ocp.plant.ElasticJointPlant.simulate` (RK45, rtol 1e-9,
    atol 1e-11) over each period. The reference window given at time t starts where the
    torque will act, at ``t + delay h``. The plant and the recorded states are free of noise.

    Parameters
    ----------
    controller : MPCController or CompiledMPC
        Anything with ``step(y, q_ref) -> (u, status)``, ``torque(y, t) -> u``,
        ``qp_iterations``, ``horizon`` and ``substeps``.
    plant : ocp.ElasticJointPlant
        The simulated robot (Pinocchio ABA), which may differ from the controller's model
        (payload, stiffness, friction).
    reference : Reference
        The joint reference; each step gets ``reference.window(t + delay h, horizon, dt)``.
    t_final : float
        Duration of the run [s]; ``round(t_final / dt)`` samples.
    dt : float
        Sample time of the MPC [s] (that of the controller's :class:`MPCOptions`).
    x0 : (4n,) array, optional
        Initial plant state ``[q, q', theta, theta']``; default the plant's rest state at the
        reference's first sample, ``plant.rest_state(reference.q[0])``.
    shadow : MPCController or CompiledMPC, optional
        A second controller called with the very same inputs (its u is not applied): the
        result records ``max |u - u_shadow|`` and whether the statuses agree.
    noise : sequence of 2 float or (n,) arrays, optional
        Standard deviations of ``(q, theta)`` [rad] (scalars or (n,) each) of white Gaussian
        noise on every measurement. None for none.
    seed : int
        Seed of the ``numpy`` generator of the noise.
    encoder_counts : int, optional
        Counts per revolution of the encoders (e.g. ``2**21``): the measured angles are
        rounded to whole counts (after the noise). None for exact angles.
    delay : int
        Input delay in inner periods: the torque returned at one call acts ``delay`` periods
        later (before that the previous torques act; at the start the plant's static torque
        ``K (theta - q)``).

    Returns
    -------
    ClosedLoopResult
        The plant every inner period, the reference, the measurements, and each step's
        torque, status and QP iterations.

    Raises
    ------
    ValueError
        If ``dt`` is not the controller's sample time, ``noise`` is not 2 non-negative finite
        standard deviations (scalars or (n,) each),
        ``encoder_counts`` is not a positive integer or ``delay`` not a non-negative integer.
    RuntimeError
        If the plant simulation fails (with the time it failed at).
    """
    horizon, substeps = controller.horizon, controller.substeps
    n = plant.n
    built_dt = getattr(controller, "dt", None)
    if not (np.isfinite(dt) and dt > 0) or (built_dt is not None and
                                              abs(dt - built_dt) > 1e-12 * built_dt):
        raise ValueError(f"dt = {dt!r} s must be the sample time the controller was built for, "
                         f"MPCOptions.dt = {built_dt!r} s")
    h = dt / substeps
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ValueError(f"delay must be a non-negative whole number of periods, got {delay!r}")
    std = np.zeros(2 * n)
    if noise is not None:
        std = np.concatenate([np.broadcast_to(np.asarray(s, dtype=float), (n,)) for s in noise])
        if std.shape != (2 * n,) or np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ValueError("noise must be 2 non-negative standard deviations (q, theta) [rad], "
                             f"scalars or ({n},) each, got {noise!r}")
    if encoder_counts is not None and not (int(encoder_counts) == encoder_counts > 0):
        raise ValueError(f"encoder_counts must be a positive integer, got {encoder_counts!r}")
    quantum = None if encoder_counts is None else 2 * np.pi / int(encoder_counts)
    rng = np.random.default_rng(seed)

    def measure(state):
        y = np.concatenate([state[:n], state[2 * n:3 * n]])
        if noise is not None:
            y = y + std * rng.standard_normal(2 * n)
        if quantum is not None:
            y = np.round(y / quantum) * quantum
        return y

    x = plant.rest_state(reference.q[0]) if x0 is None else np.asarray(x0, dtype=float).copy()
    pipe = [plant.sea.stiffness * (x[2 * n:3 * n] - x[:n])] * delay  # torques not yet acting
    steps = int(round(t_final / dt))
    rec = {k: [] for k in ("t", "y", "u", "status", "qp_iterations", "windows")}
    t_fine, x_fine, u_fine, y_fine = [0.0], [x.copy()], [], []
    max_du, same_status = 0.0, True
    for k in range(steps):
        t = k * dt
        window = reference.window(t + delay * h, horizon, dt)
        for j in range(substeps):
            y = measure(x)
            y_fine.append(y)
            if j == 0:
                u, status = controller.step(y, window)
                if shadow is not None:
                    u2, status2 = shadow.step(y, window)
                    same_status &= int(status) == int(status2)
                for key, value in (("t", t), ("y", y), ("u", u.copy()), ("status", int(status)),
                                   ("qp_iterations", controller.qp_iterations),
                                   ("windows", window)):
                    rec[key].append(value)
            else:
                u = controller.torque(y, j * h)
                if shadow is not None:
                    u2 = shadow.torque(y, j * h)
            if shadow is not None:
                max_du = max(max_du, float(np.max(np.abs(u - u2))))
            pipe.append(np.asarray(u, dtype=float).copy())
            u_acting = pipe.pop(0)
            ta = t + j * h
            try:
                X = plant.simulate(lambda _t, ua=u_acting: ua, x, h, method="RK45",
                                   rtol=1e-9, atol=1e-11).x
            except RuntimeError as exc:
                raise RuntimeError(f"plant simulation failed at t = {ta:.4f} s: {exc}") from exc
            x = X[-1].copy()
            t_fine.append(ta + h)
            x_fine.append(x.copy())
            u_fine.append(u_acting)
    rec = {k: np.array(v) for k, v in rec.items()}
    t_fine, X = np.array(t_fine), np.array(x_fine)
    U = np.array(u_fine).reshape(-1, n)
    U = np.vstack([U, U[-1:]]) if len(U) else np.zeros((1, n))
    return ClosedLoopResult(
        t_fine, X[:, :n], X[:, n:2 * n], X[:, 2 * n:3 * n], X[:, 3 * n:], U,
        q_ref=reference.sample(t_fine), measurement=np.array(y_fine).reshape(-1, 2 * n),
        step_t=rec["t"], step_measurement=rec["y"], step_u=rec["u"], status=rec["status"],
        qp_iterations=rec["qp_iterations"], windows=rec["windows"], shadow_max_du=max_du,
        shadow_status_equal=same_status)


def limit_report(mpc: TrackingMPC, plant, result: ClosedLoopResult) -> dict:
    """Worst use of every limit over a :func:`closed_loop` result, and the tracking error.

    Each limit's use is ``max |value| / limit`` over all joints and fine samples (<= 1 means
    kept), from the simulated plant states (with the plant's true stiffness for the spring
    torque) and all applied torques (the steps' and the inner loop's); the joint range's is
    ``max |q - mid| / half`` of the range. The limits are those of the controller's model
    (``mpc.robot``, ``mpc.sea``, ``mpc.u_max``), without ``joint_margin`` or
    ``limit_margin``; each optional one is left out where absent.

    Parameters
    ----------
    mpc : TrackingMPC
        The controller's formulation: its limits.
    plant : ocp.ElasticJointPlant
        The plant of the run (its stiffness gives the spring torque).
    result : ClosedLoopResult
        What :func:`closed_loop` returned.

    Returns
    -------
    dict
        ``limits``: {name: fraction} for ``u``, and where limited ``dtheta``,
        ``spring_torque``, ``deflection``, ``q``, ``dq``; ``worst_limit_violation``:
        ``max(0, max fraction - 1)``; ``tracking_rms_rad`` and ``tracking_max_rad``: RMS and
        max of ``|q - q_ref|`` [rad] over all joints and fine samples.
    """
    q, dq, th, dth = result.q, result.dq, result.theta, result.dtheta
    spring = plant.sea.stiffness * (th - q)
    sea, robot = mpc.sea, mpc.robot
    values = {"u": (result.u[:-1], mpc.u_max), "dtheta": (dth, sea.motor_velocity_limit),
              "spring_torque": (spring, sea.spring_torque_limit),
              "deflection": (th - q, sea.deflection_limit), "dq": (dq, robot.velocity_limit)}
    out = {}
    for name, (value, bound) in values.items():  # one encoding: +-inf is no limit
        if bound is not None:
            bound = np.asarray(bound, dtype=float)
            out[name] = limit_tools.worst_usage(value, -bound, bound)
    if robot.lower is not None and robot.upper is not None:
        out["q"] = limit_tools.worst_usage(q, robot.lower, robot.upper)
    out = {name: value for name, value in out.items() if np.isfinite(value)}
    order = ("u", "dtheta", "spring_torque", "deflection", "q", "dq")
    out = {name: out[name] for name in order if name in out}
    err = q - result.q_ref
    return {"limits": out, "worst_limit_violation": max(0.0, max(out.values()) - 1.0),
            "tracking_rms_rad": float(np.sqrt(np.mean(err**2))),
            "tracking_max_rad": float(np.max(np.abs(err)))}
