"""An independent closed loop for the exported MPC: its own plant, integrator and limit checks.

Nothing of the project's simulator (``ocp.plant``, ``ocp.mpc.closed_loop``) is used. The plant
is Spong's elastic-joint model with Pinocchio's ABA on the link side and the motor and spring
equations written here,

    q''     = ABA(q, q', K_p (theta - q) - D_l q')
    theta'' = (u - F_c tanh(theta' / v_c) - D_m theta' - K_p (theta - q)) / B

(``K_p`` the plant's stiffness, a payload added to the last link's inertia, friction ``F_c``,
``D_m``, ``D_l``), integrated by a fixed-step RK4 of 25 us. Every limit is checked at every
RK4 step. The controller is called every inner period with encoder readings that carry white
noise and are quantised to whole counts, link and motor side separately; its torque acts
after its known input delay plus an unknown one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

#: the RK4 step of the plant [s]
H_PLANT = 25e-6
#: the smoothing velocity of the motor's Coulomb friction [rad/s]
COULOMB_VELOCITY = 1e-3


@dataclass
class Condition:
    """One row of a robustness map: sensors, delays and what the plant differs in.

    Noise in rad (standard deviation), encoder resolution in bits (None: exact), delays in
    inner periods, ``stiffness_error`` relative (plant K = (1 + e) K), ``payload`` a point mass
    [kg] at ``payload_offset`` in the last joint's frame, friction per joint (or scalars).
    """

    name: str
    link_noise: float = 1e-5
    motor_noise: float = 1e-6
    link_bits: int | None = 21
    motor_bits: int | None = 21
    unknown_delay: int = 0
    stiffness_error: float = 0.0
    payload: float = 0.0
    payload_offset: tuple = (0.0, 0.0, 0.107)
    motor_coulomb: object = 0.0
    motor_viscous: object = 0.0
    link_damping: object = 0.0
    known_delay: int = 1
    extra: dict = field(default_factory=dict)


class Plant:
    """The elastic-joint plant of the module docstring, for one :class:`Condition`."""

    def __init__(self, pin_model, stiffness, motor_inertia, cond: Condition):
        self.model = pin_model.copy()
        if cond.payload:
            j = self.model.njoints - 1
            self.model.inertias[j] = self.model.inertias[j] + pin.Inertia(
                cond.payload, np.asarray(cond.payload_offset, dtype=float), np.zeros((3, 3)))
        self.data = self.model.createData()
        n = self.model.nv
        self.n = n
        self.K = (1.0 + cond.stiffness_error) * np.asarray(stiffness, dtype=float)
        self.B = np.asarray(motor_inertia, dtype=float)
        self.Fc = np.broadcast_to(np.asarray(cond.motor_coulomb, dtype=float), (n,))
        self.Dm = np.broadcast_to(np.asarray(cond.motor_viscous, dtype=float), (n,))
        self.Dl = np.broadcast_to(np.asarray(cond.link_damping, dtype=float), (n,))

    def rhs(self, x, u):
        n = self.n
        q, dq, th, dth = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
        spring = self.K * (th - q)
        ddq = pin.aba(self.model, self.data, q, dq, spring - self.Dl * dq)
        ddth = (u - self.Fc * np.tanh(dth / COULOMB_VELOCITY) - self.Dm * dth - spring) / self.B
        return np.concatenate([dq, ddq, dth, ddth])

    def rest(self, q):
        """At rest at q: theta = q + K^-1 g(q) with the plant's own gravity torque."""
        g = pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float))
        z = np.zeros(self.n)
        return np.concatenate([q, z, q + g / self.K, z])


def run(controller, pin_model, sea, limits: dict, reference, t_final: float, dt: float,
        cond: Condition, seed: int, record: bool = False) -> dict:
    """The closed loop of ``controller`` (``step``/``torque``, e.g. ocp.mpc.CompiledMPC built
    with ``input_delay = cond.known_delay``) and the plant of ``cond`` for ``t_final`` seconds.

    ``limits``: ``u`` [Nm], ``dtheta`` [rad/s], ``deflection`` [rad], ``dq`` [rad/s] (n,) each
    and ``q`` as (lower, upper). Returns the worst use of each limit over every RK4 step, the
    tracking error over every period, the statuses of the steps and whether every torque was
    finite; with ``record`` also ``calls``: per call (flag 1 step / 0 torque, time since the
    step, y, reference window) as one row, the input of benchmarks/mpc_replay.c, and ``u`` the
    torque of every call.
    """
    n = pin_model.nv
    plant = Plant(pin_model, sea.stiffness, sea.motor_inertia, cond)
    substeps = controller.substeps
    h = dt / substeps
    n_rk = int(round(h / H_PLANT))
    hs = h / n_rk
    rng = np.random.default_rng(seed)
    std = np.concatenate([np.full(n, cond.link_noise), np.full(n, cond.motor_noise)])
    quantum = np.concatenate([np.full(n, 2 * np.pi / 2**cond.link_bits if cond.link_bits else 0.0),
                              np.full(n, 2 * np.pi / 2**cond.motor_bits if cond.motor_bits else 0.0)])
    x = plant.rest(reference.q[0])
    delay = cond.known_delay + cond.unknown_delay
    pipe = [plant.K * (x[2 * n:3 * n] - x[:n])] * delay
    lo_q, hi_q = limits["q"]
    mid, half = 0.5 * (lo_q + hi_q), 0.5 * (hi_q - lo_q)
    use = dict(u=0.0, dtheta=0.0, deflection=0.0, q=0.0, dq=0.0)
    statuses, iters, err2, err_max, finite, count = [], [], 0.0, 0.0, True, 0
    monitor = []  # per step: the innovation monitor's largest link and motor entries
    calls, torques = [], []
    steps = int(round(t_final / dt))
    for k in range(steps):
        t = k * dt
        window = reference.window(t + cond.known_delay * h, controller.horizon, dt)
        for j in range(substeps):
            y = np.concatenate([x[:n], x[2 * n:3 * n]]) + std * rng.standard_normal(2 * n)
            y = np.where(quantum > 0, np.round(y / np.where(quantum > 0, quantum, 1.0)) * quantum, y)
            if j == 0:
                u, status = controller.step(y, window)
                statuses.append(int(status))
                iters.append(controller.qp_iterations)
                if hasattr(controller, "monitor"):
                    mon = controller.monitor
                    monitor.append([float(np.max(mon[:n])), float(np.max(mon[n:]))])
            else:
                u = controller.torque(y, j * h)
            finite &= bool(np.all(np.isfinite(u)))
            if record:
                calls.append(np.concatenate([[float(j == 0), j * h], y, window.reshape(-1)]))
                torques.append(np.array(u, dtype=float))
            pipe.append(np.array(u, dtype=float))
            ua = pipe.pop(0)
            use["u"] = max(use["u"], float(np.max(np.abs(ua) / limits["u"])))
            for _ in range(n_rk):
                k1 = plant.rhs(x, ua)
                k2 = plant.rhs(x + 0.5 * hs * k1, ua)
                k3 = plant.rhs(x + 0.5 * hs * k2, ua)
                k4 = plant.rhs(x + hs * k3, ua)
                x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                q, dq, th, dth = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
                use["dtheta"] = max(use["dtheta"], float(np.max(np.abs(dth) / limits["dtheta"])))
                use["deflection"] = max(use["deflection"],
                                        float(np.max(np.abs(th - q) / limits["deflection"])))
                use["q"] = max(use["q"], float(np.max(np.abs(q - mid) / half)))
                use["dq"] = max(use["dq"], float(np.max(np.abs(dq) / limits["dq"])))
            if not np.all(np.isfinite(x)):
                finite = False
                break
            e = x[:n] - reference.sample(np.array([t + (j + 1) * h]))[0]
            err2 += float(e @ e) / n
            err_max = max(err_max, float(np.max(np.abs(e))))
            count += 1
        if not finite:
            break
    statuses = np.array(statuses)
    # a fallback: any status but OK, REFERENCE_CLIPPED and BEYOND_ENVELOPE (the MPC's torque)
    is_fallback = np.isin(statuses, (2, 3, 4, 5))
    fallback = int(np.sum(is_fallback))
    run_len, longest = 0, 0
    for s in is_fallback:
        run_len = run_len + 1 if s else 0
        longest = max(longest, run_len)
    out = {} if not record else {"calls": np.array(calls), "u": np.array(torques)}
    if hasattr(controller, "estimate"):  # the stiffness errors the filter ends with
        out["kappa_final"] = [float(v) for v in controller.estimate[6 * n:7 * n]]
    return out | {"condition": cond.name, "seed": seed, "limit_use": use,
            "worst_limit_use": max(use.values()),
            "worst_limit": max(use, key=use.get),
            "tracking_rms_mrad": 1e3 * np.sqrt(err2 / max(count, 1)),
            "tracking_max_mrad": 1e3 * err_max,
            "fallback_steps": fallback, "longest_fallback_run": longest,
            "beyond_envelope_steps": int(np.sum(statuses == 6)),
            "monitor_max": [float(v) for v in np.max(monitor, axis=0)] if monitor else None,
            "monitor_p50": [float(v) for v in np.median(monitor, axis=0)] if monitor else None,
            "monitor": monitor,
            "statuses": {int(s): int(np.sum(statuses == s)) for s in np.unique(statuses)},
            "qp_iterations_max": int(max(iters) if iters else 0),
            "all_torques_finite": finite, "steps": int(statuses.size)}


def panda_limits(sea, robot) -> dict:
    """The limits the loop checks, from the controller's model (without its margins)."""
    return {"u": np.asarray(sea.torque_limit, dtype=float),
            "dtheta": np.asarray(sea.motor_velocity_limit, dtype=float),
            "deflection": np.broadcast_to(np.asarray(sea.deflection_limit, dtype=float),
                                          (robot.n,)),
            "dq": np.asarray(robot.velocity_limit, dtype=float),
            "q": (np.asarray(robot.lower, dtype=float), np.asarray(robot.upper, dtype=float))}
