"""The real-time-iteration controller in Python: the same contract as the exported C ``step``.

Every call, ``step`` at the samples and ``torque`` in between, is one period of the inner loop
(``MPCOptions.inner_period``): the Kalman filter (:mod:`ocp.mpc.estimator`) predicts the state
with the torque that acted over the last period and corrects it with the measured (q, theta);
the estimate is predicted over the input delay with the torques already sent; the flat state of
that prediction is what the MPC plans from (``step``) or the inner loop feeds back (``torque``).

One contract with C
    :class:`MPCController` runs the very same CasADi Functions in the virtual machine, in the
    order of ``ocp/mpc/c/driver.c``, and solves the same condensed QP, started cold from the
    unconstrained minimum as the C solver is, with DAQP (Arnstrom et al. 2022, through
    CasADi; an independent dual active-set implementation) at the tolerance ``qp_tol`` and the
    iteration budget ``qp_max_iter``. Input checks, statuses and fallback torques are the same,
    including a non-finite inner-loop time (fallback, as in C). So the Python controller is a
    check of the exported one: ``tests/test_mpc.py`` compares them in closed loop. Where the
    budget is reached the two solvers stop at different iterates; both then apply the shifted
    previous plan (status ``QP_BUDGET``), but may reach the budget at different samples.
"""

from __future__ import annotations

import numpy as np

from .formulation import TrackingMPC
from .status import MPCStatus


class MPCController:
    """The real-time-iteration controller in Python (CasADi virtual machine), step by step the
    same as the exported C ``step`` and ``torque`` (``ocp/mpc/c/driver.c``; module docstring).

    Each :meth:`step` (every ``dt``): check the measurement ``y = (q, theta)``; update the
    state estimate and predict it over the input delay; flat state; check and clip the
    reference; QP data at the shifted guess; one QP, started cold; torque of the new plan.
    :meth:`torque` (every ``inner_period`` in between): the estimate, and the inner-loop torque
    of the plan.

    Parameters
    ----------
    mpc : TrackingMPC
        The formulation: its CasADi Functions, QP, estimator and limits. The controller starts
        with no plan, no state estimate and no valid measurement (:meth:`reset`).

    Examples
    --------
    >>> ctrl = MPCController(TrackingMPC(robot, sea))            # doctest: +SKIP
    >>> u, status = ctrl.step(measurement, q_ref_window)          # doctest: +SKIP
    """

    def __init__(self, mpc: TrackingMPC):
        self.mpc = mpc
        self.horizon, self.substeps, self.delay = mpc.horizon, mpc.substeps, mpc.delay
        self.dt = mpc.dt
        self._alpha = min(1.0, mpc.inner_period / mpc.options.envelope_time_constant)
        self.reset()

    def reset(self) -> None:
        """Forget the plan, the state estimate and the last valid measurement; the payload
        is 0 again."""
        m = self.mpc
        self.vbar = np.zeros((m.n, m.horizon))
        self.q_last = None
        self.v0 = None  # d4q of the current plan's first sample (None: no valid plan)
        self.x0 = None  # the flat state the plan starts from
        self.s = None  # the filter state (estimate and covariances); None before a finite y
        self.xp = None  # the estimate predicted over the input delay (7n)
        self.y4 = None  # what the MPC plans from: (q, dq, theta_s, dtheta_s) of xp
        self.pipe = None  # torques sent and not yet acting (the input delay), oldest first
        self.d = np.zeros(2 * m.n)  # disturbance torques (d_l, d_m) of the last estimate
        self.last_qp = None  # the arguments of the last QP (for inspection and benchmarks)
        self.status = MPCStatus.OK
        self.qp_iterations = 0
        self.monitor = np.zeros(2 * m.n)  # innovation monitor: (link, motor) per joint
        # the payload input (options.payload_input): 0 after a reset, as in C
        self._payload = (np.zeros(10),) if m.payload_input else ()

    def set_payload(self, payload) -> None:
        """The payload the model's dynamics use from the next call on (``<name>_set_payload``).

        Needs ``MPCOptions(payload_input=True)``; :meth:`reset` sets it back to 0 (no payload).
        A change is a step in the model: the estimator's link disturbance ``d_l``, which held
        the payload's torque while it was unknown, settles to the remaining error within its
        time constant.

        Parameters
        ----------
        payload : pga_casadi.Payload or (10,) array_like
            The payload on ``MPCOptions.payload_frame``, or its inertial parameters there:
            ``[m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` [kg, kg m, kg m^2 about the frame
            origin] (:meth:`pga_casadi.Payload.parameters`).

        Raises
        ------
        ValueError
            If the MPC has no payload input, or ``payload`` is not 10 finite numbers of a
            physical body (:meth:`TrackingMPC.check_payload`).
        """
        self._payload = (self.mpc.check_payload(payload),)

    @property
    def payload(self) -> np.ndarray | None:
        """The payload's 10 inertial parameters in use (None without a payload input)."""
        return self._payload[0].copy() if self._payload else None

    # -- the estimate -------------------------------------------------------------------------
    def _estimate(self, y: np.ndarray):
        """Filter one period and predict over the delay (module docstring); None before the
        first finite measurement."""
        est = self.mpc.estimator
        finite = bool(np.all(np.isfinite(y)))
        if self.s is None:
            if not finite:
                return None
            s, u0 = est.init(y, *self._payload)
            self.s = np.array(s).reshape(-1)
            self.pipe = [np.array(u0).reshape(-1)] * self.delay
        else:
            u = self.pipe.pop(0)
            if finite:
                s, ratio = est.filter(self.s, u, y, *self._payload)
                ratio = np.array(ratio).reshape(-1)
                if np.all(np.isfinite(ratio)):  # the monitor's moving mean (as in C)
                    self.monitor += self._alpha * (ratio - self.monitor)
            else:
                s = est.propagate(self.s, u, *self._payload)
            self.s = np.array(s).reshape(-1)
        xp = self.s[:est.n_state]
        for u in self.pipe:
            xp = np.array(est.predict(xp, u, *self._payload)).reshape(-1)
        y4, d = est.model(xp)
        y4, d = np.array(y4).reshape(-1), np.array(d).reshape(-1)
        if np.all(np.isfinite(d)):
            self.d = d
        self.xp, self.y4 = xp, y4
        return xp

    @property
    def estimate(self) -> np.ndarray:
        """The last state estimate predicted over the input delay.

        Returns
        -------
        (7n,) array
            ``(q, dq, theta, dtheta, d_l, d_m, kappa)`` [rad, rad/s, rad, rad/s, Nm, Nm, 1]
            (:mod:`ocp.mpc.estimator`); NaN before the first finite measurement.
        """
        return np.full(7 * self.mpc.n, np.nan) if self.xp is None else self.xp.copy()

    def _flat(self) -> np.ndarray:
        n, y4 = self.mpc.n, self.y4
        return np.array(self.mpc.flat_state(y4[:n], y4[n:2 * n], y4[2 * n:3 * n],
                                            y4[3 * n:], self.d[:n], *self._payload)).reshape(-1)

    def _fallback(self, q, dtheta) -> np.ndarray:
        if q is None:
            return np.zeros(self.mpc.n)
        return np.array(self.mpc.fallback(q, dtheta, self.d, *self._payload)).reshape(-1)

    def _send(self, u: np.ndarray) -> np.ndarray:
        u = np.clip(u, -self.mpc.u_max, self.mpc.u_max)
        if self.pipe is not None:
            self.pipe.append(u)
        return u

    # -- the calls --------------------------------------------------------------------------------
    def step(self, measurement, q_ref):
        """One control step: the motor torque for the encoders and a reference window.

        Call it every ``dt``, and :meth:`torque` every ``inner_period`` in between (each call
        is one period of the state estimator). The statuses and their torques are those of
        :class:`MPCStatus`; after any status other than ``OK``, ``REFERENCE_CLIPPED`` and
        ``QP_BUDGET`` there is no valid plan until the next good step (:meth:`torque` falls
        back).

        Parameters
        ----------
        measurement : (2n,) array_like
            The encoders ``[q, theta]`` [rad].
        q_ref : (horizon + 1, n) array
            The reference window [rad] at the times the torque acts, ``t + delay h``,
            ``t + delay h + dt``, ..., with h the inner period (:meth:`Reference.window`).

        Returns
        -------
        u : (n,) array
            Motor torque [Nm], finite and clipped to ``|u| <= u_max``.
        status : MPCStatus
            What the step did (also kept in ``status``); ``qp_iterations`` is set too
            (-1: DAQP does not report it).

        Raises
        ------
        ValueError
            If ``measurement`` has not 2n entries or ``q_ref`` has not the shape
            (horizon + 1, n); NaN or Inf in them is a status, not an exception.
        """
        m = self.mpc
        y = m.check_measurement(measurement)
        q_ref = m.check_window(q_ref)
        n = m.n
        self.qp_iterations = 0
        xp = self._estimate(y)
        if not np.all(np.isfinite(y)):
            return self._done(self._fallback(self.q_last, np.zeros(n)), MPCStatus.BAD_MEASUREMENT)
        self.q_last = y[:n].copy()
        xhat = self._flat()
        dtheta = xp[3 * n:4 * n]
        if not np.all(np.isfinite(xhat)):
            return self._done(self._fallback(y[:n], np.zeros(n)), MPCStatus.BAD_MEASUREMENT)
        if not np.all(np.isfinite(q_ref)):
            return self._done(self._fallback(y[:n], dtheta), MPCStatus.BAD_REFERENCE)
        q_ref, clipped = m.clip_reference(q_ref)
        g, at, lo, hi = m.qp_data(xhat, self.vbar, q_ref.T, self.d, *self._payload)
        a, lba, uba = m.reference_qp_data(at, lo, hi)
        self.last_qp = dict(h=m.hessian, g=g, a=a, lba=lba, uba=uba, lbx=m.lbx, ubx=m.ubx)
        sol = m.qp(**self.last_qp)  # cold, as the C solver starts
        stats = m.qp.stats()
        self.qp_iterations = int(stats.get("iter_count", -1))  # DAQP does not report it: -1
        dz = np.array(sol["x"]).reshape(-1)
        status = MPCStatus.REFERENCE_CLIPPED if clipped else MPCStatus.OK
        if self.beyond_envelope:
            status = MPCStatus.BEYOND_ENVELOPE
        if not stats["success"] or not np.all(np.isfinite(dz)):
            dz = np.zeros(m.n_var)  # the budget is spent: the shifted previous plan
            status = MPCStatus.QP_BUDGET
        u, vnext, v0 = m.update(xhat, self.vbar, dz, self.d, *self._payload)
        u = np.array(u).reshape(-1)
        if not np.all(np.isfinite(u)):
            self.vbar[:] = 0.0
            return self._done(self._fallback(y[:n], dtheta), MPCStatus.QP_FAILED)
        self.vbar = np.array(vnext)
        self.v0 = np.array(v0).reshape(-1)
        self.x0 = xhat
        return self._done(u, status)

    def torque(self, measurement, t: float) -> np.ndarray:
        """Inner-loop torque ``t`` seconds after the last :meth:`step`.

        One period of the state estimator, then the flat map at the estimate's flat state with
        the plan's first snap plus the flat-error feedback to the plan (:mod:`ocp.mpc.formulation`,
        "Inner loop"). Falls back as :meth:`step` does (gravity torque at the last valid q for a
        non-finite measurement; the damped gravity compensation when there is no valid plan,
        ``t`` is not finite or the torque is not); changes no status.

        Parameters
        ----------
        measurement : (2n,) array_like
            The encoders ``[q, theta]`` [rad].
        t : float
            Time since the last :meth:`step` [s], a whole number of inner periods in (0, dt).

        Returns
        -------
        (n,) array
            Motor torque [Nm], clipped to ``|u| <= u_max``.

        Raises
        ------
        ValueError
            If ``measurement`` has not 2n entries.
        """
        m, n = self.mpc, self.mpc.n
        y = m.check_measurement(measurement)
        xp = self._estimate(y)
        if not np.all(np.isfinite(y)):
            u = self._fallback(self.q_last, np.zeros(n))
        elif self.v0 is None or not np.isfinite(t):
            u = self._fallback(y[:n], xp[3 * n:4 * n])
        else:
            u = np.array(m.torque(self._flat(), self.x0, self.v0, t, self.d,
                                  *self._payload)).reshape(-1)
            if not np.all(np.isfinite(u)):
                u = self._fallback(y[:n], xp[3 * n:4 * n])
        return self._send(u)

    @property
    def beyond_envelope(self) -> bool:
        """Whether the innovation monitor is above ``MPCOptions.envelope_limit`` on any joint."""
        lim = self.mpc.options.envelope_limit
        n = self.mpc.n
        return lim is not None and bool(np.any(self.monitor[:n] > lim[0])
                                        or np.any(self.monitor[n:] > lim[1]))

    def _done(self, u, status):
        if status not in (MPCStatus.OK, MPCStatus.REFERENCE_CLIPPED, MPCStatus.QP_BUDGET,
                          MPCStatus.BEYOND_ENVELOPE):
            self.v0 = None
        self.status = MPCStatus(status)
        return self._send(u), self.status
