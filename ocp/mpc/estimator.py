"""State estimator of the elastic-joint robot: an extended Kalman filter on Spong's model.

State ``xe = (q, q', theta, theta', d_l, d_m, kappa)`` (7n, blocks of n): link and motor
positions and velocities, the disturbance torques on the link side (payload, model error of the
link dynamics, link friction) and on the motor side (friction, torque error), and the relative
stiffness error kappa of every joint:

    M(q) q'' + c(q, q') + g(q) + d_l = K (1 + kappa) (theta - q)
    B theta'' + D theta' + K (1 + kappa) (theta - q) + d_m = u

d_l and d_m are random walks; kappa reverts slowly to 0 (``kappa' = -kappa / T_k + w``), is
clipped to ``|kappa| <= stiffness_limit`` and exists only on the joints of
``stiffness_joints``. A stiffness error is a parameter, not a disturbance: as kappa its torque
``kappa K (theta - q)`` follows the spring deflection at once, where a random walk on d_l would
follow it late. At rest kappa K (theta - q) and d_l are one static torque; only motion (the
spring mode) separates them, so a fast kappa fits encoder noise and a bounded, reverting one
does not run away when the motion does not excite it.

Input: the motor torque u acting on the robot over the last period (held constant); measurement
``y = (q, theta)`` (2n), the encoders, with the noise ``R_j = diag(link_noise_j^2,
motor_noise_j^2)``: the filter weighs a fine motor encoder more than a coarse link encoder
and takes the link-side motion from the model through the spring. No velocity and no
differentiated encoder enters.

Every period h (the inner-loop period, e.g. 1 ms):

    predict (mean):        xe- = RK4 step of length h of the nonlinear model above from xe+
    predict (covariance):  P-_j = F_j P+_j F_j^T + Q_j             for every joint j
    correct:               xe+ = xe- + L (y - (q-, theta-)),  L_j = P-_j C^T (C P-_j C^T + R)^-1
                           P+_j = P-_j - L_j C P-_j

The correction also returns each encoder's squared innovation over its predicted variance,
``e_q^2 / S_qq`` and ``e_theta^2 / S_theta,theta`` per joint (1 on average when the noise and
the model are what the filter assumes): the controller's innovation monitor
(``MPCOptions.envelope_limit``).

The mean is the full model (our inverse dynamics gives ``M(q)`` as the exact Jacobian of tau in
q'', ``c + g = tau(q, q', 0)``; one Cholesky factorisation per evaluation, as in
:mod:`ocp.mpc.flat_state`). The covariance is propagated per joint (7x7, the joints decoupled):
``F_j = exp(A_j h)`` (Taylor series to 4th order; ``|A_j h| < 0.4`` on the Panda at 1 ms) of the
joint's linearisation at the current estimate, with the joint's effective link inertia
``1 / (M(q)^-1)_jj`` (the exact sensitivity of q''_j to its own torque) and
``Q_j = G h + (A_j G + G A_j^T) h^2 / 2 + A_j G A_j^T h^3 / 3`` (G the process-noise intensities).
All of it is straight-line CasADi code, exported to C with the rest of the controller.

With a known input delay of ``delay`` periods (the torque returned now acts from ``delay h``
later), the controller predicts the mean over the delay with the torques already sent
(:meth:`ocp.mpc.controller.MPCController.step`), so its plan starts where the robot will be.

What the MPC receives (:meth:`Estimator.model`): ``(q, q', theta_s, theta_s', d_l, d_m)`` with
the *effective* motor angle ``theta_s = q + (1 + kappa)(theta - q)``, whose nominal spring
torque ``K (theta_s - q)`` is the estimated true one: the flat state of the MPC's nominal model
at it has the estimated q'' and q'''.

What it needs from the robot: link and motor encoders at every period, the torque it applied
(the torque returned is the one applied, ``delay`` periods later), the model's K, B, D and the
link inertia; nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi.validation import joint_vector

from ..sea import SEAParameters
from .flat_state import bound_inverse_dynamics, cholesky, cholesky_solve

#: entries of the upper triangle of a joint's 7x7 covariance, row by row
_TRI = [(i, j) for i in range(7) for j in range(i, 7)]


@dataclass
class EstimatorOptions:
    """Tuning of the extended Kalman filter (standard deviations and intensities).

    ``link_noise`` and ``motor_noise`` are the encoders' noise (white, quantisation included),
    a scalar for every joint or one value per joint; :func:`encoder_noise` estimates them from
    a stationary recording. The rest is the same for every joint.

    Parameters
    ----------
    link_noise : float or (n,) array_like
        [rad] standard deviation of the link encoder's q.
    motor_noise : float or (n,) array_like
        [rad] of the motor encoder's theta (joint side; motor encoders behind a gear are
        typically ten to a hundred times finer).
    acceleration_noise : float
        [rad/s^2 / sqrt(s)] white noise on q'' (model error of the link side).
    motor_acceleration_noise : float, optional
        The same on theta''; None: ``acceleration_noise``. With a fine motor encoder a large
        value lets the filter take the motor's motion from its encoder rather than from the
        torque it believes acted (an unknown delay, a torque error).
    link_disturbance_rate : float
        [Nm / sqrt(s)] random-walk intensity of d_l.
    motor_disturbance_rate : float
        [Nm / sqrt(s)] random-walk intensity of d_m.
    stiffness_rate : float
        [1 / sqrt(s)] intensity of the white noise driving kappa.
    stiffness_time_constant : float
        [s] > 0, kappa reverts to 0 with this time constant (``kappa' = -kappa / T_k + w``, so
        its stationary standard deviation is ``stiffness_rate sqrt(T_k / 2)``); inf: a random
        walk.
    stiffness_limit : float
        kappa is clipped to ``[-stiffness_limit, stiffness_limit]`` after every correction,
        in (0, 1): the spring stays a spring whatever the noise.
    stiffness_joints : sequence of bool, optional
        The joints with a stiffness-error state; kappa of the others is 0 with zero variance
        (a joint whose spring torque carries no static load separates kappa from d_l only
        through the fast spring mode, where it fits noise). None: every joint.
    initial_disturbance : float
        [Nm] initial standard deviation of d_l and d_m.
    initial_stiffness : float
        Initial standard deviation of kappa (a fraction of K).

    Raises
    ------
    ValueError
        Naming the option, if one is not finite and > 0 (``stiffness_time_constant`` may be
        inf, ``stiffness_limit`` must be < 1); a wrong number of per-joint values is found by
        :class:`Estimator`.
    """

    link_noise: float | Sequence[float] = 1e-5
    motor_noise: float | Sequence[float] = 1e-5
    acceleration_noise: float = 50.0
    motor_acceleration_noise: float | None = None
    link_disturbance_rate: float = 200.0
    motor_disturbance_rate: float = 200.0
    stiffness_rate: float = 30.0
    stiffness_time_constant: float = np.inf
    stiffness_limit: float = 0.5
    stiffness_joints: Sequence[bool] | None = None
    initial_disturbance: float = 5.0
    initial_stiffness: float = 0.2

    def __post_init__(self):
        for name in ("link_noise", "motor_noise"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim > 1 or not np.all(np.isfinite(value) & (value > 0)):
                raise ValueError(f"{name} must be finite and > 0 [rad] (a scalar or one per "
                                 f"joint), got {getattr(self, name)!r}")
        for name in ("acceleration_noise", "link_disturbance_rate", "motor_disturbance_rate",
                     "stiffness_rate", "initial_disturbance", "initial_stiffness"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if self.motor_acceleration_noise is not None and not (
                np.isfinite(self.motor_acceleration_noise) and self.motor_acceleration_noise > 0):
            raise ValueError("motor_acceleration_noise must be None or finite and > 0, got "
                             f"{self.motor_acceleration_noise!r}")
        if not (self.stiffness_time_constant > 0):
            raise ValueError("stiffness_time_constant must be > 0 [s] (inf: a random walk), "
                             f"got {self.stiffness_time_constant!r}")
        if not (0 < self.stiffness_limit < 1):
            raise ValueError(f"stiffness_limit must be in (0, 1), got {self.stiffness_limit!r}")


def encoder_noise(recording, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Link and motor encoder noise from a stationary recording, for :class:`EstimatorOptions`.

    The arm holds still (under any controller) while the encoders ``y = (q, theta)`` are
    recorded every period. A slow drift cancels in the first differences, so the noise of each
    encoder is ``std(diff(y)) / sqrt(2)`` (white noise; the quantisation of an encoder is part
    of it).

    Parameters
    ----------
    recording : (T, 2n) array_like
        T >= 10 finite samples of ``[q, theta]`` [rad].
    n : int
        Number of joints.

    Returns
    -------
    link_noise, motor_noise : (n,) arrays
        [rad] standard deviations of q and of theta, per joint.

    Raises
    ------
    ValueError
        If ``recording`` is not (T, 2n) with T >= 10, or not finite.
    """
    y = np.asarray(recording, dtype=float)
    if y.ndim != 2 or y.shape[1] != 2 * n or y.shape[0] < 10:
        raise ValueError(f"recording must be (T >= 10, 2n = {2 * n}) samples of [q, theta], "
                         f"got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("recording has NaN or Inf entries")
    std = np.std(np.diff(y, axis=0), axis=0) / np.sqrt(2.0)
    return std[:n], std[n:]


def _mass_matrix(f0: ca.Function, q, dq, n: int):
    a = ca.SX.sym("a", n)
    M = ca.jacobian(f0(q, dq, a), a)  # tau is affine in q'': the exact mass matrix
    return 0.5 * (M + M.T)


def _inverse_diagonal(L: list, n: int) -> list:
    """``(M^-1)_jj = |L^-1 e_j|^2`` for ``M = L L^T`` (forward substitutions)."""
    out = []
    for j in range(n):
        y = [0.0] * n
        y[j] = 1.0 / L[j][j]
        for i in range(j + 1, n):
            y[i] = -sum(L[i][k] * y[k] for k in range(j, i)) / L[i][i]
        out.append(sum(v * v for v in y[j:]))
    return out


def _rhs(sea: SEAParameters, f0: ca.Function, xe, u, n: int, reversion: float):
    """Time derivative of the estimator state under motor torque u (module docstring);
    ``reversion = 1 / stiffness_time_constant``."""
    q, dq, th, dth, dl, dm, kap = (xe[i * n:(i + 1) * n] for i in range(7))
    L = cholesky(_mass_matrix(f0, q, dq, n))
    spring = ca.DM(sea.stiffness) * (1 + kap) * (th - q)
    ddq = cholesky_solve(L, spring - f0(q, dq, ca.DM.zeros(n)) - dl)
    ddth = (u - ca.DM(sea.motor_damping) * dth - spring - dm) / ca.DM(sea.motor_inertia)
    return ca.vertcat(dq, ddq, dth, ddth, ca.DM.zeros(2 * n), -reversion * kap)


def _rk4(f, x, u, h: float, *payload):
    k1 = f(x, u, *payload)
    k2 = f(x + h / 2 * k1, u, *payload)
    k3 = f(x + h / 2 * k2, u, *payload)
    k4 = f(x + h * k3, u, *payload)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _unpack(p):
    """Symmetric 7x7 SX from its 28 upper-triangle entries."""
    P = ca.SX.zeros(7, 7)
    for k, (i, j) in enumerate(_TRI):
        P[i, j] = p[k]
        P[j, i] = p[k]
    return P


def _pack(P):
    return ca.vertcat(*[P[i, j] for i, j in _TRI])


class Estimator:
    """The extended Kalman filter's CasADi Functions (module docstring), written as C by
    :func:`ocp.mpc.export_mpc`.

    The filter state ``s`` (35n) is the estimate ``xe`` (7n, module docstring) followed by, for
    every joint, the 28 upper-triangle entries (row by row) of its covariance over
    ``(q_j, q'_j, theta_j, theta'_j, d_l_j, d_m_j, kappa_j)``.

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The serial robot, n joints (its inverse dynamics gives M, c and g).
    sea : SEAParameters
        Its actuators: the nominal stiffness K, motor inertia B and damping D.
    h : float
        The period [s] of the filter (the inner-loop period).
    options : EstimatorOptions, optional
        The tuning; default ``EstimatorOptions()``.
    payload_input : bool
        Make a rigid payload's 10 inertial parameters (:mod:`pga_casadi.parameters`) the last
        input ``payload`` of ``init``, ``filter``, ``propagate`` and ``predict``: their M, c and
        g are the robot's with the payload; False: the robot's alone, folded.
    payload_frame : str, optional
        The payload's frame (None: the last link's body frame).

    Attributes
    ----------
    init : casadi.Function
        ``y[, payload] -> (s, u)``: the first filter state from the encoders ``y = (q, theta)`` (2n), the
        robot assumed at rest (zero velocities, ``d_l = K (theta - q) - g(q)``, ``d_m = 0``,
        ``kappa = 0``), and the torque ``u = K (theta - q)`` that holds it there.
    filter : casadi.Function
        ``(s, u, y[, payload]) -> s_next``: one period: prediction under the torque u [Nm] that acted over
        it, correction with the encoders y [rad].
    propagate : casadi.Function
        ``(s, u[, payload]) -> s_next``: the prediction alone (no measurement).
    predict : casadi.Function
        ``(xe, u[, payload]) -> xe_next``: one RK4 step of the mean (the prediction over the delay).
    model : casadi.Function
        ``xe -> (y4, d)``: what the MPC plans from: ``y4 = (q, q', theta_s, theta_s')`` (4n)
        with the effective motor angle ``theta_s = q + (1 + kappa)(theta - q)``, and
        ``d = (d_l, d_m)`` (2n) [Nm].
    n_state : int
        7n, the size of xe.
    n_filter : int
        35n, the size of s.
    """

    def __init__(self, robot: pc.RobotModel, sea: SEAParameters, h: float,
                 options: EstimatorOptions | None = None, payload_input: bool = False,
                 payload_frame: str | None = None):
        opt = options if options is not None else EstimatorOptions()
        n = robot.n
        self.n, self.h, self.options = n, float(h), opt
        self.n_state, self.n_filter = 7 * n, 35 * n
        # the payload (10), the last input of every Function with the dynamics, if selected
        pay = [ca.SX.sym("payload", 10)] if payload_input else []
        pn = ["payload"] if payload_input else []
        f0 = bound_inverse_dynamics(robot, 0, *pay, payload_frame=payload_frame)
        K, B, D = (np.asarray(v, dtype=float) for v in
                   (sea.stiffness, sea.motor_inertia, sea.motor_damping))
        xe, u, y = ca.SX.sym("xe", 7 * n), ca.SX.sym("u", n), ca.SX.sym("y", 2 * n)
        reversion = 1.0 / opt.stiffness_time_constant
        f = ca.Function("f", [xe, u, *pay], [_rhs(sea, f0, xe, u, n, reversion)])
        r_link = joint_vector(opt.link_noise, n, "link_noise") ** 2
        r_motor = joint_vector(opt.motor_noise, n, "motor_noise") ** 2
        if opt.stiffness_joints is None:
            has_kappa = np.ones(n, dtype=bool)
        else:
            has_kappa = np.asarray(opt.stiffness_joints, dtype=bool).reshape(-1)
            if has_kappa.shape != (n,):
                raise ValueError(f"stiffness_joints must have {n} entries (one per joint), "
                                 f"got {opt.stiffness_joints!r}")
        self.stiffness_joints = has_kappa
        mean_next = _rk4(f, xe, u, h, *pay)
        self.predict = ca.Function("mpc_predict", [xe, u, *pay], [ca.cse(ca.densify(mean_next))],
                                   ["xe", "u", *pn], ["xe_next"])
        # covariance propagation at the prior estimate
        s = ca.SX.sym("s", 35 * n)
        x, p = s[:7 * n], s[7 * n:]
        q, dq, th, kap = x[:n], x[n:2 * n], x[2 * n:3 * n], x[6 * n:]
        Lc = cholesky(_mass_matrix(f0, q, dq, n))
        minv = _inverse_diagonal(Lc, n)
        a_motor = (opt.acceleration_noise if opt.motor_acceleration_noise is None
                   else opt.motor_acceleration_noise)
        G_joint = [np.diag([0.0, opt.acceleration_noise**2, 0.0, a_motor**2,
                            opt.link_disturbance_rate**2, opt.motor_disturbance_rate**2,
                            opt.stiffness_rate**2 if has_kappa[j] else 0.0]) for j in range(n)]
        x_pred = ca.Function("m", [xe, u, *pay], [mean_next])(x, u, *pay)
        p_pred = []
        for j in range(n):
            kj = K[j] * (1 + kap[j])
            A = ca.SX.zeros(7, 7)
            A[0, 1] = A[2, 3] = 1.0
            A[1, 0], A[1, 2], A[1, 4] = -kj * minv[j], kj * minv[j], -minv[j]
            A[1, 6] = K[j] * (th[j] - q[j]) * minv[j]
            A[3, 0], A[3, 2], A[3, 3], A[3, 5] = kj / B[j], -kj / B[j], -D[j] / B[j], -1 / B[j]
            A[3, 6] = -K[j] * (th[j] - q[j]) / B[j]
            A[6, 6] = -reversion
            G = G_joint[j]
            Ah = A * h
            Ah2 = ca.mtimes(Ah, Ah)
            Ah3 = ca.mtimes(Ah2, Ah)
            F = ca.SX.eye(7) + Ah + Ah2 / 2 + Ah3 / 6 + ca.mtimes(Ah3, Ah) / 24
            AG = ca.mtimes(A, G)
            Q = G * h + (AG + AG.T) * h**2 / 2 + ca.mtimes(AG, A.T) * h**3 / 3
            P = _unpack(p[28 * j:28 * (j + 1)])
            p_pred.append(ca.mtimes([F, P, F.T]) + Q)
        s_prop = ca.vertcat(x_pred, *[_pack(P) for P in p_pred])
        self.propagate = ca.Function("mpc_estimator_propagate", [s, u, *pay], [ca.cse(s_prop)],
                                     ["s", "u", *pn], ["s_next"])
        # correction of the predicted filter state sp with y
        sp = ca.SX.sym("sp", 35 * n)
        xp, pp = sp[:7 * n], sp[7 * n:]
        x_new = [xp[i * n:(i + 1) * n] for i in range(7)]
        x_new = [[x_new[i][j] for j in range(n)] for i in range(7)]
        p_new, ratio_link, ratio_motor = [], [], []
        for j in range(n):
            P = _unpack(pp[28 * j:28 * (j + 1)])
            PC = ca.horzcat(P[:, 0], P[:, 2])  # P C^T, 7x2
            S = ca.vertcat(ca.horzcat(P[0, 0] + r_link[j], P[0, 2]),
                           ca.horzcat(P[2, 0], P[2, 2] + r_motor[j]))
            det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
            Sinv = ca.vertcat(ca.horzcat(S[1, 1], -S[0, 1]), ca.horzcat(-S[1, 0], S[0, 0])) / det
            L = ca.mtimes(PC, Sinv)
            innov = ca.vertcat(y[j] - xp[j], y[n + j] - xp[2 * n + j])
            # each encoder's squared innovation over its predicted variance: 1 on average when
            # the noise and the model are those the filter assumes
            ratio_link.append(innov[0]**2 / S[0, 0])
            ratio_motor.append(innov[1]**2 / S[1, 1])
            dx = ca.mtimes(L, innov)
            for i in range(7):
                x_new[i][j] = x_new[i][j] + dx[i]
            # bounded: 1 + kappa stays a positive stiffness whatever the innovations
            x_new[6][j] = ca.fmin(ca.fmax(x_new[6][j], -opt.stiffness_limit), opt.stiffness_limit)
            p_new.append(_pack(P - ca.mtimes(L, PC.T)))
        s_corr = ca.vertcat(*[ca.vertcat(*x_new[i]) for i in range(7)], *p_new)
        ratio = ca.vertcat(*ratio_link, *ratio_motor)
        correct = ca.Function("c", [sp, y], [s_corr, ratio])
        self.correct = ca.Function("mpc_estimator_correct", [sp, y], ca.cse([s_corr, ratio]),
                                   ["s", "y"], ["s_next", "innovation"])
        self.filter = ca.Function("mpc_estimator_filter", [s, u, y, *pay],
                                  ca.cse(list(correct(s_prop, y))), ["s", "u", "y", *pn],
                                  ["s_next", "innovation"])
        # initial filter state
        qy, thy = y[:n], y[n:]
        spring = ca.DM(K) * (thy - qy)
        dl = spring - f0(qy, ca.DM.zeros(n), ca.DM.zeros(n))
        z = ca.DM.zeros(n)
        x0 = ca.vertcat(qy, z, thy, z, dl, z, z)
        p0 = []
        for j in range(n):
            P0 = np.diag([r_link[j], 1e-4, r_motor[j], 1e-4, opt.initial_disturbance**2,
                          opt.initial_disturbance**2,
                          opt.initial_stiffness**2 if has_kappa[j] else 0.0])
            p0.append([P0[a, b] for a, b in _TRI])
        p0 = np.concatenate(p0)
        self.init = ca.Function("mpc_estimator_init", [y, *pay], [ca.cse(ca.vertcat(x0, p0)),
                                                                ca.cse(spring)], ["y", *pn], ["s", "u"])
        # what the MPC plans from
        dth = xe[3 * n:4 * n]
        qe, dqe, the, kape = xe[:n], xe[n:2 * n], xe[2 * n:3 * n], xe[6 * n:]
        y4 = ca.vertcat(qe, dqe, qe + (1 + kape) * (the - qe), dqe + (1 + kape) * (dth - dqe))
        self.model = ca.Function("mpc_estimate_model", [xe], [ca.cse(y4), xe[4 * n:6 * n]],
                                 ["xe"], ["y4", "d"])

    @property
    def functions(self) -> list:
        """The Functions the C export writes (list of casadi.Function)."""
        return [self.init, self.filter, self.propagate, self.predict, self.model]
