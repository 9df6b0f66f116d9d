"""Embedded tracking MPC for elastic-joint robots, in the flat coordinates, exported as plain C.

Flat state and model
--------------------
For Spong's elastic-joint model (see :mod:`ocp.sea`) the link positions q are flat outputs:
with the flat state ``x = (q, q', q'', q''')`` (4n) and the input ``v = q''''`` (n), the
dynamics are the exact, linear, decoupled chain of four integrators per joint. With v held
constant over a sample of length h,

    x_{k+1} = A x_k + B v_k,   A = kron(A1, I_n),   B = kron(b1, I_n),
    A1 = [[1, h, h^2/2, h^3/6], [0, 1, h, h^2/2], [0, 0, 1, h], [0, 0, 0, 1]],
    b1 = [h^4/24, h^3/6, h^2/2, h],

so the prediction model of the MPC is exact; only the constraints and the torque cost are
nonlinear, through the flat maps ``u(x, v)``, ``theta'(x)``, ``tau(x)`` of :mod:`ocp.sea`.

State conversion (:func:`flat_state_function`)
    The measurement is ``y = (q, q', theta, theta')``. The link side gives
    ``M(q) q'' = K (theta - q) - h(q, q')`` with ``h = tau(q, q', 0)``, and differentiating it,
    ``tau'(q, q', q'', q''') = M(q) q''' + r(q, q', q'')`` with ``r = tau'(q, q', q'', 0)``, so
    ``M q''' = K (theta' - q') - r``. M is the exact Jacobian ``d tau / d q''`` of our own inverse
    dynamics (tau is affine in q''), both systems are solved with one explicit Cholesky
    factorisation ``M = L L^T`` written in CasADi (n^3/6 multiplications, no symbolic inverse).

Real-time iteration (:class:`TrackingMPC`, :class:`MPCController`)
    One QP per sample, in deviations ``dv`` from a guess: the previous solution's ``v`` shifted
    by one sample and rolled out from the measured flat state (so the guess satisfies the
    dynamics and ``dx_0 = 0``). With the horizon length ``T = N h`` as time unit (the QP
    variables are ``x~ = [q, T q', T^2 q'', T^3 q^(3)]`` and ``v~ = T^4 v``, which makes the QP
    well scaled), the QP is the model at the guess of

        sum_k  w_q |q_k - q_ref,k|^2 + w_dq |T (q'_k - q'_ref,k)|^2
             + w_d4q |T^4 (v_k - v_ref,k)|^2 + w_u |u_k / u_max|^2
             + w_s |s_k|^2 + w_s1 s_k     +   LQR cost-to-go of the chain at k = N

    subject to hard motor-torque limits ``|u_k| <= u_max`` (k = 0..N-1) and soft limits on
    ``theta'_k``, the spring torque ``tau_k + d`` (deflection limits are spring-torque limits
    ``K * deflection``), ``q_k`` and ``q'_k`` (k = 1..N), all rows of stage k relaxed by one
    slack ``s_k >= 0`` in units of the limit. The rate limits (theta', spring torque, q') are
    tightened by ``limit_margin`` (5 %) because they are imposed at the samples only. ``q'_ref``
    and the reference snap ``v_ref`` are differences of the reference window. The torque limit
    at stage 0 is exact: with x_0 fixed, u_0 is affine in v_0 (``tau''`` is ``M(q) v +`` terms
    in x). The states are soft so that the QP stays feasible when model mismatch or noise puts
    the measured state at a limit; every QP is feasible (each stage's snap moves its torque
    through the invertible ``B K^-1 M(q)``).

Condensed QP
    The chain is linear, so ``x~_k = x~guess_k + G_k dv~`` with constant G_k, and the QP is
    written in ``z = [dv~ (nN), s (N)]`` alone (:meth:`TrackingMPC._build_qp`): the Hessian
    ``sum G_k' D G_k + w_d4q I + G_N' P_N G_N`` (and ``w_s I`` for the slacks) is constant, and
    so is its inverse Cholesky factor J0 (``H^-1 = J0 J0'``), computed once. The Gauss-Newton
    term of the torque cost (``w_u = 1e-6``) is left out of H and kept in the gradient, so
    fixed points of the iteration are still stationary points of the cost above. The rows
    are the Jacobians of u, theta', tau at the guess times G_k, built as the columns of A' in
    compressed-column form. Only a few of the rows are active at a time: a dual active-set
    method (``ocp/mpc_c/dualqp.c``, Goldfarb and Idnani 1983) starts from the unconstrained
    minimum ``-J0 J0' g`` and works only with them; CasADi's code-generated ``qrqp`` factorises
    the whole KKT matrix at every iteration (see ``benchmarks/mpc.py``).

Inner loop (:meth:`MPCController.torque`)
    Between samples (e.g. every ms) the torque is the flat map at the measured flat state with
    the plan's snap plus a feedback on the flat error to the plan's own state at that time,
    ``v = v_0 + sum_m k_m (x_plan^(m)(t) - x^(m))`` with ``x_plan(t)`` the chain from the plan's
    initial state and gains ``k = (w^4, 4 w^3, 6 w^2, 4 w)`` (four poles at ``-w``,
    ``w = inner_bandwidth``, 200 rad/s). Nominally the feedback vanishes. It is what keeps the
    spring modes stable under model errors: with the model stiffer than the robot by ``dK``
    the deflection of a joint of link inertia m and motor inertia B obeys
    ``delta'' = dK (1/m + 1/B) delta + (m/K) v``, a positive feedback (unstable, 150 1/s on the
    Panda's last joint for dK = 10 %) that the q'' gain ``6 w^2`` must exceed.

Disturbance estimate
    ``d <- d + gamma (r - d)`` with the residual ``r = K (theta - q) - tau(q, q', dq/dt)`` of
    the link dynamics (the acceleration differenced from the joint velocities of the last two
    samples). With ``gamma = disturbance_gain = 1`` d is the residual of each sample: it holds
    the payload's torque and the stiffness error, and the flat state computed with it has the
    measured acceleration. A filter (gamma < 1) lags, and the lag closes a loop through the
    flat state: gamma = 0.2 made the Panda with the 1 kg payload oscillate at 12 Hz.

C export (:func:`export_mpc`)
    The conversion, the QP data, the update, the inner-loop torque and the fallback are CasADi
    Functions; one generated C file holds them with the QP solver and a small hand-written
    driver (``ocp/mpc_c/driver.c``) that checks the inputs, calls them in order and falls back
    to a safe torque. The Python controller drives the very same Functions in the CasADi
    virtual machine with DAQP (Arnstrom et al. 2022, through CasADi) as its QP solver, an
    independent dual active-set implementation: both give the same torques to 1e-10.

Statuses and fallback (:class:`MPCStatus`)
    ``OK``; ``REFERENCE_CLIPPED`` (the reference window left the joint limits and was clipped
    into them; u is the MPC solution for the clipped window); ``BAD_MEASUREMENT`` (a NaN or Inf
    in the measurement, or a flat state that is not finite: u is the gravity torque ``g(q)`` at
    the last valid measured q, 0 if there was none); ``BAD_REFERENCE`` (NaN or Inf in the
    reference) and ``QP_FAILED`` (the QP solver failed, e.g. ``qp_max_iter`` reached, or
    returned a non-finite step; the plan is reset): u is the motor-side gravity compensation
    with damping ``u = g(q) - D_fb theta'`` at the measurement. Every returned u is clipped to
    ``|u| <= u_max``.
"""

from __future__ import annotations

import ctypes
import enum
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

import pga_casadi as pc

from .integrator_chain import propagate_blocks, transition
from .sea import SEAParameters, flat_map_expressions

MEASUREMENT_NAMES = ["q", "dq", "theta", "dtheta"]
_C_DIR = Path(__file__).with_name("mpc_c")
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


class MPCStatus(enum.IntEnum):
    """What :meth:`MPCController.step` did (the same codes are returned by the C ``step``)."""

    OK = 0
    REFERENCE_CLIPPED = 1
    BAD_MEASUREMENT = 2
    BAD_REFERENCE = 3
    QP_FAILED = 4


# --------------------------------------------------------------------------------------------
# State conversion
# --------------------------------------------------------------------------------------------


def cholesky(M: ca.SX) -> list:
    """Lower factor ``L`` (rows of SX scalars) of a symmetric positive definite ``M = L L^T``:
    ``n^3/6`` multiplications and n square roots, straight-line code (no pivoting, no branch:
    M is a mass matrix)."""
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(M[j, j] - sum(L[j][k] * L[j][k] for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    return L


def cholesky_solve(L: list, b: ca.SX) -> ca.SX:
    """``x = (L L^T)^-1 b`` by forward and back substitution (``n^2`` multiplications)."""
    n = len(L)
    y = [None] * n
    for i in range(n):  # L y = b
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):  # L^T x = y
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return ca.vertcat(*x)


def flat_state_expressions(robot: pc.RobotModel, sea: SEAParameters, q, dq, theta, dtheta,
                           inverse_dynamics_1: ca.Function | None = None, disturbance=None):
    """``(ddq, d3q)`` (SX) of the measured state (module docstring, "State conversion").

    ``disturbance`` is a constant joint torque d acting on the links with the spring,
    ``M q'' + c + g + d = K (theta - q)`` (the estimate of the model error; None for 0).
    ``inverse_dynamics_1`` may pass a prebuilt ``pc.inverse_dynamics(robot, order=1)``."""
    n = robot.n
    f1 = inverse_dynamics_1
    if f1 is None:
        f1 = pc.inverse_dynamics(robot, order=1)
    K = ca.DM(sea.stiffness)
    zero = ca.SX.zeros(n)
    a = ca.SX.sym("a", n)
    tau_a, _ = f1(q, dq, a, zero)
    M = ca.jacobian(tau_a, a)  # tau is affine in q'': the exact mass matrix, a function of q
    L = cholesky(0.5 * (M + M.T))  # symmetric by construction; average the two halves' rounding
    h, _ = f1(q, dq, zero, zero)
    spring = K * (theta - q) if disturbance is None else K * (theta - q) - disturbance
    ddq = cholesky_solve(L, spring - h)
    _, r = f1(q, dq, ddq, zero)  # tau' = M q''' + r(q, q', q'')
    d3q = cholesky_solve(L, K * (dtheta - dq) - r)
    return ddq, d3q


def flat_state_function(robot: pc.RobotModel, sea: SEAParameters) -> ca.Function:
    """``casadi.Function`` ``(q, dq, theta, dtheta, d) -> x``: the measured state of the
    elastic-joint robot to the flat state ``x = [q; q'; q''; q''']`` (4n; module docstring,
    "State conversion"), with a constant disturbance torque d (0 for the plain model)."""
    _check_sea(robot, sea)
    y = [ca.SX.sym(name, robot.n) for name in MEASUREMENT_NAMES]
    d = ca.SX.sym("d", robot.n)
    ddq, d3q = flat_state_expressions(robot, sea, *y, disturbance=d)
    x = ca.cse(ca.vertcat(y[0], y[1], ddq, d3q))
    return ca.Function("mpc_flat_state", [*y, d], [x], [*MEASUREMENT_NAMES, "d"], ["x"])


def _check_sea(robot: pc.RobotModel, sea: SEAParameters) -> None:
    if not isinstance(sea, SEAParameters):
        raise TypeError(f"sea must be ocp.SEAParameters, got {type(sea).__name__}")
    if sea.n != robot.n:
        raise ValueError(f"SEAParameters are for {sea.n} joints, "
                         f"the robot '{robot.name}' has {robot.n}")


# --------------------------------------------------------------------------------------------
# Reference trajectories
# --------------------------------------------------------------------------------------------


@dataclass
class Reference:
    """A joint reference ``q(t)`` sampled at times ``t`` (shape (T,), (T, n)), optionally with
    its derivatives at the samples and the snap ``d4q`` on each interval ((T-1, n)): with all
    of ``dq, ddq, d3q, d4q`` the reference is the exact piecewise-quartic of the flat chain
    (an OCP solution of :mod:`ocp.problem`), else q is interpolated linearly."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None = None
    ddq: np.ndarray | None = None
    d3q: np.ndarray | None = None
    d4q: np.ndarray | None = None

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float).reshape(-1)
        self.q = np.atleast_2d(np.asarray(self.q, dtype=float))
        if self.q.shape[0] != self.t.size:
            raise ValueError(f"q must have one row per time sample ({self.t.size}), "
                             f"got {self.q.shape}")
        if self.t.size < 2 or np.any(np.diff(self.t) <= 0):
            raise ValueError("t must be strictly increasing with at least 2 samples")
        for name in ("dq", "ddq", "d3q"):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value, dtype=float).reshape(self.q.shape)
                setattr(self, name, value)
        if self.d4q is not None:
            self.d4q = np.asarray(self.d4q, dtype=float).reshape(self.t.size - 1, self.n)

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def exact(self) -> bool:
        """True when q(t) is the piecewise quartic of the samples' derivatives and snaps."""
        return all(getattr(self, k) is not None for k in ("dq", "ddq", "d3q", "d4q"))

    def sample(self, times) -> np.ndarray:
        """q at ``times``, shape (len, n), held outside ``[t0, t_end]``: the Taylor polynomial
        of the sample before each time when :attr:`exact`, linear interpolation otherwise."""
        times = np.asarray(times, dtype=float).reshape(-1)
        if not self.exact:
            return np.column_stack([np.interp(times, self.t, self.q[:, j])
                                    for j in range(self.n)])
        tc = np.clip(times, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        q = propagate_blocks([self.q[k], self.dq[k], self.ddq[k], self.d3q[k]], self.d4q[k],
                             (tc - self.t[k])[:, None])[0]
        q[tc >= self.t[-1]] = self.q[-1]
        return q

    def window(self, t: float, horizon: int, dt: float) -> np.ndarray:
        """The MPC reference window: q at ``t, t + dt, ..., t + horizon dt``, (horizon+1, n)."""
        return self.sample(t + dt * np.arange(horizon + 1))


def load_reference(path: str | os.PathLike, t_start: float = 0.0) -> Reference:
    """A :class:`Reference` from an ``.npz`` with keys ``t``, ``q`` and optionally ``dq``,
    ``ddq``, ``d3q``, ``d4q`` (the layout of ``results/panda_min_time/solution.npz``, which
    makes it exact), its time shifted to start at ``t_start``."""
    with np.load(path) as data:
        if "t" not in data or "q" not in data:
            raise ValueError(f"{path} must hold arrays 't' and 'q', it has {sorted(data.files)}")
        values = {k: data[k] for k in ("t", "q", "dq", "ddq", "d3q", "d4q") if k in data}
    values["t"] = values["t"] - values["t"][0] + t_start
    return Reference(**values)


def rest_to_rest(q_start, q_goal, duration: float, samples: int = 1001,
                 t_start: float = 0.0) -> Reference:
    """Smooth point-to-point motion ``q(t) = q0 + (q1 - q0) s(t / T)`` with the 9th-order
    polynomial ``s = 126 r^5 - 420 r^6 + 540 r^7 - 315 r^8 + 70 r^9``, whose first four
    derivatives vanish at both ends (rest to rest in q, q', q'', q''', q'''')."""
    q0 = np.asarray(q_start, dtype=float).reshape(-1)
    q1 = np.asarray(q_goal, dtype=float).reshape(-1)
    if q0.shape != q1.shape:
        raise ValueError(f"q_start and q_goal must have the same shape, "
                         f"got {q0.shape} and {q1.shape}")
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration}")
    c = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float)
    r = np.linspace(0.0, 1.0, samples)
    poly = np.polynomial.Polynomial(c)
    s = [poly.deriv(m)(r) / duration**m if m else poly(r) for m in range(4)]
    dqs = q1 - q0
    return Reference(t_start + r * duration, q0 + np.outer(s[0], dqs), np.outer(s[1], dqs),
                     np.outer(s[2], dqs), np.outer(s[3], dqs))


# --------------------------------------------------------------------------------------------
# The MPC formulation
# --------------------------------------------------------------------------------------------


@dataclass
class MPCOptions:
    """Horizon, weights and solver settings of the tracking MPC (module docstring for the cost).

    * ``horizon`` samples of ``dt`` seconds (defaults: 20 of 10 ms).
    * Weights are per joint (scalar broadcast): ``weight_q`` on q, ``weight_dq`` on T q',
      ``weight_d4q`` on T^4 (q - q_ref), ``weight_u`` on u / u_max (T = horizon dt).
    * ``slack_weight`` and ``slack_linear_weight``: quadratic and linear cost of the slacks of
      the soft limits (in units of the limit).
    * ``joint_margin`` [rad or m] shrinks the joint range used both for the soft constraints and
      for clipping the reference; ``limit_margin`` (fraction) tightens the rate limits (motor
      velocity, spring torque, joint velocity) that are imposed only at the samples.
    * ``qp_max_iter``, ``qp_tol``: iteration limit and tolerance (distance to a violated row) of
      the QP solver; reaching the limit gives ``QP_FAILED``.
    * ``fallback_damping`` is ``D_fb`` of the fallback torque, default ``motor_inertia / 0.05 s``.
    * ``disturbance_gain`` gamma of the disturbance estimate; ``inner_bandwidth`` [rad/s] the
      poles of the inner loop's flat-error feedback (module docstring).
    """

    horizon: int = 20
    dt: float = 0.01
    weight_q: float | Sequence[float] = 1.0
    weight_dq: float | Sequence[float] = 1.0
    weight_d4q: float | Sequence[float] = 1e-7
    weight_u: float | Sequence[float] = 1e-6
    slack_weight: float = 1e2
    slack_linear_weight: float = 0.0
    joint_margin: float = 0.0
    limit_margin: float = 0.05
    qp_max_iter: int = 200
    qp_tol: float = 1e-8
    fallback_damping: float | Sequence[float] | None = None
    disturbance_gain: float = 1.0
    inner_bandwidth: float = 200.0

    def __post_init__(self):
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) \
                or self.horizon < 2:
            raise ValueError(f"horizon must be an integer >= 2, got {self.horizon!r}")
        self.horizon = int(self.horizon)
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive sample time in seconds, got {self.dt!r}")
        if not (isinstance(self.qp_max_iter, (int, np.integer)) and self.qp_max_iter >= 1):
            raise ValueError(f"qp_max_iter must be a positive integer, got {self.qp_max_iter!r}")
        if not (0.0 <= self.disturbance_gain <= 1.0):
            raise ValueError(f"disturbance_gain must be in [0, 1], got {self.disturbance_gain!r}")
        if not (np.isfinite(self.inner_bandwidth) and self.inner_bandwidth >= 0):
            raise ValueError("inner_bandwidth must be finite and >= 0 [rad/s], "
                             f"got {self.inner_bandwidth!r}")
        if not (np.isfinite(self.slack_weight) and self.slack_weight > 0):
            raise ValueError(f"slack_weight must be finite and > 0, got {self.slack_weight!r}")
        if not (0.0 <= self.limit_margin < 1.0):
            raise ValueError(f"limit_margin must be in [0, 1), got {self.limit_margin!r}")
        for name in ("slack_linear_weight", "joint_margin"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)!r}")


def _weights(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, arr[0])
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be a non-negative scalar or {n} values (one per joint), "
                         f"got {value!r}")
    return arr


def chain_matrices(n: int, dt: float):
    """Exact zero-order-hold discretisation ``(A, B)`` of ``x' = (q', q'', q''', v)`` for the
    flat state ``x = (q, q', q'', q''')`` stacked joint-block-wise (4n) and ``v = q''''`` (n):
    the one-joint step of :func:`ocp.integrator_chain.transition` for every joint."""
    Phi, Gamma = transition(dt)
    return np.kron(Phi, np.eye(n)), np.kron(Gamma[:, None], np.eye(n))


class TrackingMPC:
    """The tracking MPC of ``robot`` with actuators ``sea``: its CasADi Functions and QP solver.

    Limits: motor torque ``sea.torque_limit`` (the URDF effort limit if None; required),
    ``sea.motor_velocity_limit``, spring torque ``min(sea.spring_torque_limit,
    K sea.deflection_limit)``, joint range ``robot.lower/upper`` shrunk by
    ``options.joint_margin``, joint velocity ``robot.velocity_limit``; each optional one is
    left out where absent or infinite.

    Attributes: ``flat_state``, ``qp_data``, ``update``, ``torque``, ``fallback``,
    ``residual`` (casadi Functions that :func:`export_mpc` writes as C); the condensed QP's
    constants ``hessian``, ``hessian_inverse_factor`` (J0, ``H^-1 = J0 J0^T``) and
    ``row_slack`` (the slack variable of each row, -1 for a hard row); ``qp`` (DAQP through
    CasADi, the Python controller's solver) with ``reference_qp_data`` (the rows in its
    one-sided form); ``n``, ``horizon``, ``dt``, ``n_var``, ``n_con``.
    """

    def __init__(self, robot: pc.RobotModel, sea: SEAParameters,
                 options: MPCOptions | None = None):
        _check_sea(robot, sea)
        self.robot, self.sea = robot, sea
        self.options = opt = options if options is not None else MPCOptions()
        n, N, dt = robot.n, opt.horizon, opt.dt
        self.n, self.horizon, self.dt = n, N, dt
        self._limits()
        self.disturbance_gain = float(opt.disturbance_gain)
        self.fallback_damping = (sea.motor_inertia / 0.05 if opt.fallback_damping is None
                                 else _weights(opt.fallback_damping, n, "fallback_damping"))
        self.flat_state = flat_state_function(robot, sea)
        # scaling of the snaps in the QP (see _build_qp): v = sv v~, sv = T^-4, T = N dt
        self._scale_v = (N * dt)**-4
        self._build_stage_functions()
        self._build_qp()

    # -- limits ---------------------------------------------------------------------------
    def _limits(self):
        robot, sea, n = self.robot, self.sea, self.robot.n
        u_max = sea.torque_limit if sea.torque_limit is not None else robot.effort_limit
        u_max = np.asarray(u_max, dtype=float).reshape(-1)
        if u_max.shape != (n,) or not np.all(np.isfinite(u_max) & (u_max > 0)):
            raise ValueError("the MPC needs finite positive motor torque limits: set "
                             "sea.torque_limit (the URDF effort limit is used if it is None), "
                             f"got {u_max}")
        self.u_max = u_max
        spring = np.full(n, np.inf)
        if sea.spring_torque_limit is not None:
            spring = np.minimum(spring, sea.spring_torque_limit)
        if sea.deflection_limit is not None:
            spring = np.minimum(spring, sea.stiffness * sea.deflection_limit)
        dtheta = sea.motor_velocity_limit
        if dtheta is None:
            dtheta = np.full(n, np.inf)
        margin = self.options.joint_margin
        lower = np.asarray(robot.lower, dtype=float) + margin
        upper = np.asarray(robot.upper, dtype=float) - margin
        if np.any(upper <= lower):
            bad = [robot.joint_names[j] for j in np.flatnonzero(upper <= lower)]
            raise ValueError(f"joint_margin {margin} leaves no range for joint(s) {bad}")
        self.q_lower, self.q_upper = lower, upper
        dq_max = np.asarray(robot.velocity_limit, dtype=float)
        # soft constraint groups on the state: (name, lower, upper) per joint, x -> value
        # the rate limits are enforced at the samples: a margin keeps them between samples too
        c = 1.0 - self.options.limit_margin
        groups = [("dtheta", -c * dtheta, c * dtheta), ("tau", -c * spring, c * spring),
                  ("q", lower, upper), ("dq", -c * dq_max, c * dq_max)]
        self.soft_groups = []
        for name, lo, hi in groups:
            keep = np.flatnonzero(np.isfinite(lo) & np.isfinite(hi))
            if keep.size:
                self.soft_groups.append((name, keep, lo[keep], hi[keep]))
        self.n_soft = sum(g[1].size for g in self.soft_groups)

    # -- stage functions ------------------------------------------------------------------
    def _soft_values(self, values: dict) -> ca.SX:
        """Soft-constrained quantities normalised to [-1, 1] (centre and half-width)."""
        rows = []
        for name, keep, lo, hi in self.soft_groups:
            mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            rows.append((values[name][keep.tolist()] - ca.DM(mid)) / ca.DM(half))
        return ca.vertcat(*rows)

    def _lag_blocks(self, JT: ca.SX, lags: int) -> list:
        """The rows of the condensed QP that a stage's transposed Jacobian ``JT`` (4n x c,
        w.r.t. the physical flat state) gives, one block per lag i = 0..lags-1: a snap change
        ``dv~`` at stage j moves the state of stage k = j + 1 + i by ``A^i B sv dv~``
        (``kron(beta_i, I_n)``, beta_i = A1^i b1 sv), so its column block is
        ``sum_m beta_i[m] JT_m`` (n x c, JT_m the rows of state block m)."""
        n = self.n
        Phi, Gamma = transition(self.dt)
        beta = [np.linalg.matrix_power(Phi, i) @ Gamma * self._scale_v for i in range(lags)]
        return [sum(float(b[m]) * JT[m * n:(m + 1) * n, :] for m in range(4)) for b in beta]

    def _build_stage_functions(self):
        robot, sea, n = self.robot, self.sea, self.n
        f2 = pc.inverse_dynamics(robot, order=2)
        q, dq, ddq, d3q, d4q = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "d3q", "d4q"))
        x = ca.vertcat(q, dq, ddq, d3q)
        d = ca.SX.sym("d", n)  # constant disturbance torque: spring torque and u shift by d
        e = flat_map_expressions(robot, sea, q, dq, ddq, d3q, d4q, inverse_dynamics=f2)
        values = {"dtheta": e["dtheta"], "tau": e["tau"] + d, "q": q, "dq": dq}
        soft = self._soft_values(values)
        u = e["u"] + d
        # stage k: u_k(x_k, v_k) / u_max for the torque constraint/cost, soft(x_k) for the state
        # limits, and their rows of the condensed QP (see _lag_blocks), as one vector
        un = u / ca.DM(self.u_max)
        JuT = ca.jacobian(un, ca.vertcat(x, d4q)).T
        JsT = ca.jacobian(soft, x).T
        # (stage k < N needs lags up to k - 1 <= N - 2; the terminal stage up to N - 1)
        lags = self.horizon - 1
        blocks = {"u": self._lag_blocks(JuT[:4 * n, :], lags),
                  "v": [self._scale_v * JuT[4 * n:, :]], "s": self._lag_blocks(JsT, lags)}
        rows, self._stage_layout = _stack_nonzeros(blocks)
        self.stage = ca.Function("mpc_stage", [x, d4q, d], ca.cse([un, soft, rows]),
                                 ["x", "v", "d"], ["u", "soft", "rows"])
        xs = ca.SX.sym("x", 4 * n)
        f1 = pc.inverse_dynamics(robot, order=1)
        tau, dtau = f1(xs[:n], xs[n:2 * n], xs[2 * n:3 * n], xs[3 * n:])
        soft_N = self._soft_values({"dtheta": xs[n:2 * n] + ca.DM(1 / sea.stiffness) * dtau,
                                    "tau": tau + d, "q": xs[:n], "dq": xs[n:2 * n]})
        rows_N, self._terminal_layout = _stack_nonzeros(
            {"s": self._lag_blocks(ca.jacobian(soft_N, xs).T, self.horizon)})
        self.terminal = ca.Function("mpc_terminal", [xs, d], ca.cse([soft_N, rows_N]),
                                    ["x", "d"], ["soft", "rows"])
        # inner-loop torque: the flat map at the measured flat state x with the snap of the plan
        # plus a linear feedback on the flat error to the plan's state at time t in the sample,
        # x_plan(t) = A(t) x0 + B(t) v0 (the exact chain); the gains place the poles of every
        # joint's error chain at -omega (4 fold). Nominally x = x_plan and v = v0; with model
        # errors the feedback is what keeps the spring modes (far above the MPC's Nyquist rate)
        # stable (module docstring, "Inner loop").
        x0, t = ca.SX.sym("x0", 4 * n), ca.SX.sym("t")
        x_plan = propagate_blocks([x0[m * n:(m + 1) * n] for m in range(4)], d4q, t)
        w = float(self.options.inner_bandwidth)
        gains = [w**4, 4 * w**3, 6 * w**2, 4 * w]
        v = d4q + sum(gains[m] * (x_plan[m] - x[m * n:(m + 1) * n]) for m in range(4))
        u_fb = ca.substitute(u, d4q, v)
        self.torque = ca.Function("mpc_torque", [x, x0, d4q, t, d], ca.cse([u_fb]),
                                  ["x", "x0", "v", "t", "d"], ["u"])
        f0 = pc.inverse_dynamics(robot, order=0)
        g = f0(q, ca.DM.zeros(n), ca.DM.zeros(n))
        dth = ca.SX.sym("dtheta", n)
        u_fb = ca.fmin(ca.fmax(g + d - ca.DM(self.fallback_damping) * dth, -self.u_max), self.u_max)
        self.fallback = ca.Function("mpc_fallback", [q, dth, d], ca.cse([u_fb]),
                                    ["q", "dtheta", "d"], ["u"])
        # disturbance residual: spring torque minus the model's torque at the acceleration
        # measured by the difference of two joint-velocity samples dt apart
        th, dq_prev = ca.SX.sym("theta", n), ca.SX.sym("dq_prev", n)
        resid = ca.DM(sea.stiffness) * (th - q) - f0(q, dq, (dq - dq_prev) / self.dt)
        self.residual = ca.Function("mpc_residual", [q, dq, th, dq_prev], ca.cse([resid]),
                                    ["q", "dq", "theta", "dq_prev"], ["r"])

    # -- the condensed QP -----------------------------------------------------------------
    def _build_qp(self):
        """The condensed QP of one real-time iteration (module docstring, "Condensed QP").

        Variables ``z = [dv~_0 .. dv~_(N-1), s_1 .. s_N]`` (nN scaled snaps, then one slack per
        stage); rows ``[torque rows of stage 0..N-1 | soft rows of stage 1..N | s_k >= 0]``,
        each ``lo <= a' z <= hi``, a soft row of stage k relaxed by its stage's slack:
        ``lo - s_k <= a' z <= hi + s_k``."""
        n, N, dt, opt = self.n, self.horizon, self.dt, self.options
        ns = self.n_soft
        nv, nz = n * N, n * N + N
        A, B = chain_matrices(n, dt)
        wq = _weights(opt.weight_q, n, "weight_q")
        wdq = _weights(opt.weight_dq, n, "weight_dq")
        wv = _weights(opt.weight_d4q, n, "weight_d4q")
        wu = _weights(opt.weight_u, n, "weight_u")  # on u / u_max
        # Scaling: in physical units the QP is badly conditioned (B has entries h^4/24 ~ 4e-10,
        # snap is ~1e3 while q is ~1). The QP variables are the derivatives in units of the
        # horizon T = N h: x~ = [q, T q', T^2 q'', T^3 q^(3)], v~ = T^4 v, all of the size of
        # the motion; the chain becomes A~ = S^-1 A S, B~ = S^-1 B T^-4; u rows are u / u_max.
        T = N * dt
        sx = np.concatenate([np.full(n, T**-j) for j in range(4)])  # x = diag(sx) x~
        sv = self._scale_v  # v = sv v~, sv = T^-4
        As = np.diag(1 / sx) @ A @ np.diag(sx)
        Bs = np.diag(1 / sx) @ B * sv
        # condensing: x~_k = x~guess_k + G_k dv~, G_0 = 0, G_(k+1) = A~ G_k + B~ at block k
        G = [np.zeros((4 * n, nv))]
        for k in range(N):
            Gk = As @ G[k]
            Gk[:, k * n:(k + 1) * n] += Bs
            G.append(Gk)
        D = np.diag(np.concatenate([wq, wdq, np.zeros(2 * n)]))
        P_N = self._terminal_weight(As, Bs, wq, wdq, wv)
        # Hessian: the exact Hessian of the tracking, snap and slack cost (constant: the chain
        # is linear); the Gauss-Newton term of the small torque cost is left out so that H and
        # its inverse factor are computed once here, its gradient is kept (module docstring)
        Hv = np.diag(np.tile(wv, N)) + G[N].T @ P_N @ G[N]
        for k in range(1, N + 1):
            Hv += G[k].T @ D @ G[k]
        H = np.zeros((nz, nz))
        H[:nv, :nv] = 0.5 * (Hv + Hv.T)
        H[nv:, nv:] = opt.slack_weight * np.eye(N)
        self.hessian = H
        chol = np.linalg.cholesky(H)
        self.hessian_inverse_factor = np.linalg.solve(chol, np.eye(nz)).T  # J0: H^-1 = J0 J0^T

        xhat = ca.MX.sym("xhat", 4 * n)
        vbar = ca.MX.sym("vbar", n, N)
        qref = ca.MX.sym("qref", n, N + 1)
        dist = ca.MX.sym("d", n)
        # guess: roll the shifted inputs out from the measured flat state (dx_0 = 0 then)
        A_dm, B_dm = ca.DM(A), ca.DM(B)
        X = [xhat]
        for k in range(N):
            X.append(ca.mtimes(A_dm, X[k]) + ca.mtimes(B_dm, vbar[:, k]))
        U, S, R = self.stage.map(N)(ca.horzcat(*X[:N]), vbar, ca.repmat(dist, 1, N))
        S_N, R_N = self.terminal(X[N], dist)
        at_sparsity, at_source = self._rows_layout()
        # A^T: the stages' row blocks gathered into place; its nonzeros come in three runs,
        # from the stages k < N, from the terminal stage, and the slack rows' ones
        end = R.shape[0] * N  # sources [0, end) are stage rows, then terminal rows, then the 1
        from_stages = at_source < end
        from_terminal = (at_source >= end) & (at_source < end + R_N.shape[0])
        n_ones = int(np.sum(at_source == end + R_N.shape[0]))
        if np.any(np.diff(from_stages.astype(int)) > 0) or n_ones != N:
            raise RuntimeError("A^T layout: the stage rows must come first (ocp.mpc bug)")
        AT = ca.sparsity_cast(ca.vertcat(R[at_source[from_stages].tolist()],
                                         R_N[(at_source[from_terminal] - end).tolist()],
                                         ca.DM.ones(n_ones)), at_sparsity)
        GT = [ca.sparsify(ca.DM(G[k].T)) for k in range(N + 1)]
        # reference velocity by differences of the window (central inside, one-sided at ends)
        dqref = [None] * (N + 1)
        for k in range(N + 1):
            lo, hi = max(k - 1, 0), min(k + 1, N)
            dqref[k] = (qref[:, hi] - qref[:, lo]) / ((hi - lo) * dt)
        # the reference's acceleration and jerk at the end of the window (backward differences)
        ddq_end = (qref[:, N] - 2 * qref[:, N - 1] + qref[:, N - 2]) / dt**2
        d3q_end = (qref[:, N] - 3 * qref[:, N - 1] + 3 * qref[:, N - 2] - qref[:, N - 3]) / dt**3 \
            if N >= 3 else ca.DM.zeros(n)

        lo, hi = [], []
        # snap cost at the guess, about the reference's snap (fourth differences of the window,
        # the five samples centred on the stage where the window allows)
        if N >= 4:
            vref = []
            for k in range(N):
                j = min(max(k - 2, 0), N - 4)
                vref.append((qref[:, j] - 4 * qref[:, j + 1] + 6 * qref[:, j + 2]
                             - 4 * qref[:, j + 3] + qref[:, j + 4]) / dt**4)
            vref = ca.horzcat(*vref)
        else:
            vref = ca.DM.zeros(n, N)
        grad = ca.DM(np.tile(wv, N)) * (ca.vec(vbar - vref) / sv)
        for k in range(N):  # torque of stage k: u_k(x_k, v_k), x_k moved by dv_0..dv_(k-1)
            lo.append(-1 - U[:, k])
            hi.append(1 - U[:, k])
        # torque cost at the guess: its rows (the first nN columns of A^T) times w_u u
        grad = grad + ca.mtimes(AT[:nv, :nv], ca.vec(ca.DM(wu) * U))
        for k in range(1, N + 1):  # tracking, soft state limits of stage k
            xk = X[k]
            err = ca.vertcat(wq * (xk[:n] - qref[:, k]), wdq * T * (xk[n:2 * n] - dqref[k]),
                             ca.DM.zeros(2 * n))
            if k == N:  # LQR cost-to-go of the scaled chain about the reference's end
                xr = ca.vertcat(qref[:, N], T * dqref[N], T**2 * ddq_end, T**3 * d3q_end)
                err = err + ca.mtimes(ca.DM(P_N), xk / ca.DM(sx) - xr)
            grad = grad + ca.mtimes(GT[k], err)
            if ns:
                s = S[:, k] if k < N else S_N
                lo.append(-1 - s)
                hi.append(1 - s)
        m_hard, m_soft = nv, ns * N
        lo.append(ca.DM.zeros(N))
        hi.append(ca.DM.inf(N))
        g = ca.vertcat(grad, ca.DM.ones(N) * opt.slack_linear_weight)
        self.n_var, self.n_con = nz, m_hard + m_soft + N
        # the slack of each row (-1: a hard row): soft rows of stage k use s_k = z[nv + k - 1]
        self.row_slack = np.concatenate([np.full(m_hard, -1),
                                         np.repeat(nv + np.arange(N), ns), np.full(N, -1)])
        self.n_torque_rows, self.n_soft_rows = m_hard, m_soft
        self.qp_data = ca.Function(
            "mpc_qp_data", [xhat, vbar, qref, dist],
            [ca.densify(g), AT, ca.densify(ca.vertcat(*lo)), ca.densify(ca.vertcat(*hi))],
            ["xhat", "vbar", "qref", "d"], ["g", "at", "lo", "hi"])
        self._build_reference_qp()
        self._build_update()

    def _rows_layout(self):
        """Sparsity of A^T (nz x m) and, for each of its nonzeros, its source in
        ``[vec(stage rows, N stages), terminal rows, 1]``: the column of row c of stage k holds,
        for each earlier stage j < k, the lag-(k-1-j) block of stage k (then, for a torque row,
        stage k's own snap block); a slack row is the 1 at its slack."""
        n, N, ns = self.n, self.horizon, self.n_soft
        nv, nz = n * N, n * N + N
        L = self.stage.numel_out(2)
        L_N = self.terminal.numel_out(1)
        colind, row, src = [0], [], []

        def add(entries):
            for r, p in entries:
                row.append(r)
                src.append(p)
            colind.append(len(row))

        u, v = self._stage_layout["u"], self._stage_layout["v"][0]
        for k in range(N):  # torque rows of stage k
            for c in range(n):
                entries = [(j * n + r, L * k + p) for j in range(k)
                           for r, p in u[k - 1 - j][c]]
                add(entries + [(k * n + r, L * k + p) for r, p in v[c]])
        for k in range(1, N + 1):  # soft rows of stage k
            blocks, base = ((self._stage_layout["s"], L * k) if k < N
                            else (self._terminal_layout["s"], L * N))
            for c in range(ns):
                add([(j * n + r, base + p) for j in range(k) for r, p in blocks[k - 1 - j][c]])
        for k in range(N):  # s_k >= 0
            add([(nv + k, L * N + L_N)])
        return ca.Sparsity(nz, len(colind) - 1, colind, row), np.array(src)

    def _build_reference_qp(self):
        """The same QP for a general QP solver (the Python controller's): each soft row
        as two one-sided rows with its slack, ``a'z + s_k >= lo`` and ``a'z - s_k <= hi``,
        and the slacks' ``s >= 0`` as variable bounds."""
        nz, N, nv = self.n_var, self.horizon, self.n * self.horizon
        at = ca.MX.sym("at", self.qp_data.sparsity_out("at"))
        lo, hi = ca.MX.sym("lo", self.n_con), ca.MX.sym("hi", self.n_con)
        A = at.T
        m_hard, m_soft = self.n_torque_rows, self.n_soft_rows
        soft = slice(m_hard, m_hard + m_soft)
        E = np.zeros((m_soft, nz))
        E[np.arange(m_soft), self.row_slack[soft]] = 1.0
        E = ca.DM(ca.sparsify(ca.DM(E)))
        Aq = ca.vertcat(A[:m_hard, :], A[soft, :] + E, A[soft, :] - E)
        inf = ca.DM.inf(m_soft)
        lba = ca.vertcat(lo[:m_hard], lo[soft], -inf)
        uba = ca.vertcat(hi[:m_hard], inf, hi[soft])
        self.reference_qp_data = ca.Function("mpc_reference_qp_data", [at, lo, hi], [Aq, lba, uba],
                                             ["at", "lo", "hi"], ["a", "lba", "uba"])
        self.lbx = np.concatenate([np.full(nv, -np.inf), np.zeros(N)])
        self.ubx = np.full(nz, np.inf)
        # DAQP (Arnstrom et al. 2022), a dual active-set method like the C solver but written
        # independently: the Python controller is a check of the exported one
        self.qp = ca.conic("mpc_qp", "daqp", {"h": ca.DM(self.hessian).sparsity(),
                                              "a": Aq.sparsity()},
                           {"error_on_fail": False,
                            "daqp": {"primal_tol": 1e-10, "dual_tol": 1e-12,
                                     "iter_limit": int(self.options.qp_max_iter)}})

    def _terminal_weight(self, As, Bs, wq, wdq, wv) -> np.ndarray:
        """Terminal weight P (4n x 4n, on the scaled x~): per joint the solution of the discrete
        algebraic Riccati equation of the scaled chain with the stage weights diag(wq, wdq, 0, 0)
        and wv (the infinite-horizon cost-to-go of the unconstrained tracking problem, which
        makes the short horizon stabilising; joints decouple in the chain)."""
        from scipy.linalg import solve_discrete_are

        n = self.n
        idx = lambda j: [j, n + j, 2 * n + j, 3 * n + j]  # noqa: E731
        P = np.zeros((4 * n, 4 * n))
        for j in range(n):
            i = idx(j)
            Q = np.diag([wq[j], wdq[j], 0.0, 0.0])
            R = np.array([[max(wv[j], 1e-12)]])
            Pj = solve_discrete_are(As[np.ix_(i, i)], Bs[i, j:j + 1], Q, R)
            P[np.ix_(i, i)] = 0.5 * (Pj + Pj.T)
        return P

    def _build_update(self):
        """``(xhat, vbar, dz, d) -> (u, vbar_next, v0)``: the torque of the new plan at the
        measured state, the plan shifted by one sample as the next guess (the last stage
        repeated), and the plan's first snap."""
        n, N = self.n, self.horizon
        dz = ca.MX.sym("dz", self.n_var)
        xhat = ca.MX.sym("xhat", 4 * n)
        vb = ca.MX.sym("vbar", n, N)
        dist = ca.MX.sym("d", n)
        V = vb + self._scale_v * ca.reshape(dz[:n * N], n, N)
        u = self.torque(xhat, xhat, V[:, 0], 0.0, dist)
        v_next = ca.horzcat(V[:, 1:], V[:, N - 1])
        self.update = ca.Function("mpc_update", [xhat, vb, dz, dist], [u, v_next, V[:, 0]],
                                  ["xhat", "vbar", "dz", "d"], ["u", "vbar_next", "v0"])

    # -- helpers --------------------------------------------------------------------------
    def clip_reference(self, q_ref: np.ndarray):
        """``(clipped window, was_clipped)`` for a window of shape (horizon+1, n)."""
        clipped = np.clip(q_ref, self.q_lower, self.q_upper)
        return clipped, bool(np.any(clipped != q_ref))

    def check_window(self, q_ref) -> np.ndarray:
        q_ref = np.asarray(q_ref, dtype=float)
        if q_ref.shape != (self.horizon + 1, self.n):
            raise ValueError("q_ref must have shape (horizon + 1, n) = "
                             f"({self.horizon + 1}, {self.n}), "
                             f"got {q_ref.shape}")
        return q_ref

    def check_measurement(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (4 * self.n,):
            raise ValueError(f"measurement must have 4n = {4 * self.n} entries "
                             "[q, dq, theta, dtheta], "
                             f"got {y.shape}")
        return y


# --------------------------------------------------------------------------------------------
# The Python controller
# --------------------------------------------------------------------------------------------


class MPCController:
    """The real-time-iteration controller in Python (CasADi virtual machine), step by step the
    same as the exported C ``step`` (``ocp/mpc_c/driver.c``).

    Each :meth:`step` (called every ``dt``): check the measurement; update the disturbance
    estimate ``d <- d + gamma (r - d)`` from the residual r of the link dynamics (spring torque
    minus the model torque at the acceleration differenced from the last two joint velocity
    samples; ``gamma = options.disturbance_gain``); flat state; check and clip the reference;
    QP data at the shifted guess; one warm-started QP; torque of the new plan.

    >>> ctrl = MPCController(TrackingMPC(robot, sea))            # doctest: +SKIP
    >>> u, status = ctrl.step(measurement, q_ref_window)          # doctest: +SKIP
    """

    def __init__(self, mpc: TrackingMPC):
        self.mpc = mpc
        self.horizon = mpc.horizon
        self.reset()

    def reset(self) -> None:
        """Forget the warm start, the disturbance estimate and the last valid measurement."""
        m = self.mpc
        self.vbar = np.zeros((m.n, m.horizon))
        self.lam_x = np.zeros(m.n_var)
        self.lam_a = np.zeros(m.qp.size1_in("lam_a0"))
        self.q_last = None
        self.dq_prev = None
        self.v0 = None  # d4q of the current plan's first sample (None: no valid plan)
        self.x0 = None  # the flat state the plan starts from
        self.d = np.zeros(m.n)
        self.last_qp = None  # the arguments of the last QP (for inspection and benchmarks)
        self.status = MPCStatus.OK
        self.qp_iterations = 0

    def _reset_warm_start(self) -> None:
        self.vbar[:] = 0.0
        self.lam_x[:] = 0.0
        self.lam_a[:] = 0.0

    def _fallback(self, q, dtheta) -> np.ndarray:
        if q is None:
            return np.zeros(self.mpc.n)
        return np.array(self.mpc.fallback(q, dtheta, self.d)).reshape(-1)

    def _flat(self, y) -> np.ndarray:
        n = self.mpc.n
        return np.array(self.mpc.flat_state(y[:n], y[n:2 * n], y[2 * n:3 * n], y[3 * n:],
                                            self.d)).reshape(-1)

    def step(self, measurement, q_ref):
        """One control step: ``(u, status)`` for the measurement ``[q, dq, theta, dtheta]`` (4n)
        and the reference window ``q_ref`` (horizon+1, n) at ``t, t + dt, ...``."""
        m = self.mpc
        y = m.check_measurement(measurement)
        q_ref = m.check_window(q_ref)
        n = m.n
        self.qp_iterations = 0
        if not np.all(np.isfinite(y)):
            self.dq_prev = None
            return self._done(self._fallback(self.q_last, np.zeros(n)), MPCStatus.BAD_MEASUREMENT)
        if m.disturbance_gain > 0:
            # first sample (or after a bad one): assume zero acceleration and take the residual
            first = self.dq_prev is None
            dq_prev = y[n:2 * n] if first else self.dq_prev
            r = np.array(m.residual(y[:n], y[n:2 * n], y[2 * n:3 * n], dq_prev)).reshape(-1)
            if np.all(np.isfinite(r)):
                self.d = r if first else self.d + m.disturbance_gain * (r - self.d)
        self.dq_prev = y[n:2 * n].copy()
        xhat = self._flat(y)
        if not np.all(np.isfinite(xhat)):
            return self._done(self._fallback(self.q_last, np.zeros(n)), MPCStatus.BAD_MEASUREMENT)
        self.q_last = y[:n].copy()
        if not np.all(np.isfinite(q_ref)):
            return self._done(self._fallback(y[:n], y[3 * n:]), MPCStatus.BAD_REFERENCE)
        q_ref, clipped = m.clip_reference(q_ref)
        g, at, lo, hi = m.qp_data(xhat, self.vbar, q_ref.T, self.d)
        a, lba, uba = m.reference_qp_data(at, lo, hi)
        self.last_qp = dict(h=m.hessian, g=g, a=a, lba=lba, uba=uba, lbx=m.lbx, ubx=m.ubx)
        sol = m.qp(**self.last_qp, lam_x0=self.lam_x, lam_a0=self.lam_a)
        stats = m.qp.stats()
        self.qp_iterations = int(stats.get("iter_count", -1))  # DAQP does not report it: -1
        dz = np.array(sol["x"]).reshape(-1)
        if not stats["success"] or not np.all(np.isfinite(dz)):
            self._reset_warm_start()
            return self._done(self._fallback(y[:n], y[3 * n:]), MPCStatus.QP_FAILED)
        # the QP's active set as the next warm start (the QP is re-solved to optimality, the
        # warm start only saves iterations)
        self.lam_x = np.array(sol["lam_x"]).reshape(-1)
        self.lam_a = np.array(sol["lam_a"]).reshape(-1)
        u, vnext, v0 = m.update(xhat, self.vbar, dz, self.d)
        self.vbar = np.array(vnext)
        self.v0 = np.array(v0).reshape(-1)
        self.x0 = xhat
        u = np.array(u).reshape(-1)
        if not np.all(np.isfinite(u)):
            self._reset_warm_start()
            return self._done(self._fallback(y[:n], y[3 * n:]), MPCStatus.QP_FAILED)
        return self._done(u, MPCStatus.REFERENCE_CLIPPED if clipped else MPCStatus.OK)

    def torque(self, measurement, t: float) -> np.ndarray:
        """Inner-loop torque ``t`` seconds after the last :meth:`step` (``0 <= t < dt``, e.g.
        every ms): the flat map at the measured flat state with the plan's first snap plus the
        flat-error feedback to the plan (module docstring, "Inner loop"), the model's feedback
        linearisation as an embedded 1 kHz torque loop would run it. Falls back as :meth:`step`
        does when there is no valid plan or the measurement is not finite; changes neither
        status nor estimates."""
        m, n = self.mpc, self.mpc.n
        y = m.check_measurement(measurement)
        if not np.isfinite(t):
            raise ValueError(f"t must be the finite time since the last step, got {t!r}")
        if not np.all(np.isfinite(y)):
            u = self._fallback(self.q_last, np.zeros(n))
        elif self.v0 is None:
            u = self._fallback(y[:n], y[3 * n:])
        else:
            u = np.array(m.torque(self._flat(y), self.x0, self.v0, t, self.d)).reshape(-1)
            if not np.all(np.isfinite(u)):
                u = self._fallback(y[:n], y[3 * n:])
        return np.clip(u, -m.u_max, m.u_max)

    def _done(self, u, status):
        if status not in (MPCStatus.OK, MPCStatus.REFERENCE_CLIPPED):
            self.v0 = None
        self.status = MPCStatus(status)
        return np.clip(u, -self.mpc.u_max, self.mpc.u_max), self.status


# --------------------------------------------------------------------------------------------
# C export
# --------------------------------------------------------------------------------------------



def _c_array(values) -> str:
    def one(v: float) -> str:
        if np.isposinf(v):
            return "INFINITY"
        if np.isneginf(v):
            return "-INFINITY"
        return repr(float(v))
    return ", ".join(one(v) for v in np.asarray(values, dtype=float).reshape(-1))


def _stack_nonzeros(blocks: dict) -> tuple:
    """One column of the nonzeros of the SX matrices in ``blocks`` (name -> list of matrices)
    and where each entry went: ``layout[name][i][c]`` lists ``(row, position)`` of column c of
    matrix i, rows increasing."""
    parts, layout, pos = [], {}, 0
    for name, mats in blocks.items():
        layout[name] = []
        for M in mats:
            rows, cols = M.sparsity().get_triplet()
            cols_of = [[] for _ in range(M.shape[1])]
            for r, c in zip(rows, cols):  # CCS order: by column, rows increasing
                cols_of[c].append((r, pos))
                pos += 1
            parts += M.nonzeros()
            layout[name].append(cols_of)
    return ca.vertcat(*parts), layout


def dualqp_work_sizes(n_var: int, n_con: int) -> tuple[int, int]:
    """Doubles and ints of work memory ``ocp/mpc_c/dualqp.c`` needs for a QP of ``n_var``
    variables and ``n_con`` rows (its ``dualqp_work_size`` and ``dualqp_iwork_size``; the
    exported ``init`` checks that they agree)."""
    return 2 * n_var**2 + 5 * n_var + 2 + 3 * n_con, n_var + 1 + n_con


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under another name (a thin wrapper, so that exported symbols carry a prefix)."""
    args = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    return ca.Function(name, args, f.call(args), f.name_in(), f.name_out())


def export_mpc(mpc: TrackingMPC, directory: str | os.PathLike, name: str = "mpc") -> dict:
    """Write the controller as ``<directory>/<name>.c`` and ``<name>.h``: plain C99, no heap,
    linked only with libm (see the header for the API: ``<name>_init``, ``<name>_step``,
    ``<name>_status``, ``<name>_qp_iterations``). Returns ``{"c": path, "h": path}``.

    The C file holds the generated CasADi Functions (state conversion, condensed QP data,
    update, torque, fallback, residual; the inverse dynamics they need is inlined in them), the
    dual active-set QP solver ``ocp/mpc_c/dualqp.c`` with the constant inverse Hessian factor,
    and the driver ``ocp/mpc_c/driver.c``. All work memory is in the fixed-size
    ``<name>_memory``.
    """
    if not isinstance(mpc, TrackingMPC):
        raise TypeError(f"mpc must be an ocp.mpc.TrackingMPC, got {type(mpc).__name__}")
    if not (name.isidentifier() and name.isascii()):
        raise ValueError(f"name must be a C identifier, got {name!r}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    functions = [_renamed(f, f"{name}_{f.name()}") for f in
                 (mpc.flat_state, mpc.qp_data, mpc.update, mpc.fallback, mpc.torque,
                  mpc.residual)]
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    code = cg.dump()
    sizes = {k: max(getattr(f, k)() for f in functions)
             for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    at = mpc.qp_data.sparsity_out("at")
    qp_w, qp_iw = dualqp_work_sizes(mpc.n_var, mpc.n_con)
    subs = {
        "@NAME@": name, "@UNAME@": name.upper(), "@GUARD@": f"{name.upper()}_H",
        "@ROBOT@": mpc.robot.name, "@NJ@": str(mpc.n), "@NH@": str(mpc.horizon),
        "@DT@": repr(float(mpc.dt)), "@NVAR@": str(mpc.n_var), "@NCON@": str(mpc.n_con),
        "@NNZA@": str(at.nnz()),
        "@SZARG@": str(sizes["sz_arg"]), "@SZRES@": str(sizes["sz_res"]),
        "@SZIW@": str(max(sizes["sz_iw"], 1)), "@SZW@": str(max(sizes["sz_w"], 1)),
        "@QPSZW@": str(qp_w), "@QPSZIW@": str(qp_iw),
        "@QPMAXITER@": str(int(mpc.options.qp_max_iter)),
        "@QPTOL@": repr(float(mpc.options.qp_tol)),
        "@J0@": _c_array(mpc.hessian_inverse_factor.T),  # column-major
        "@ATCOLIND@": ", ".join(map(str, at.colind())),
        "@ATROW@": ", ".join(map(str, at.row())),
        "@ROWSLACK@": ", ".join(map(str, mpc.row_slack.tolist())),
        "@QLO@": _c_array(mpc.q_lower), "@QHI@": _c_array(mpc.q_upper),
        "@UMAX@": _c_array(mpc.u_max), "@GAIN@": repr(float(mpc.disturbance_gain)),
    }

    def fill(text: str) -> str:
        for key, value in subs.items():
            text = text.replace(key, value)
        return text

    header = fill((_C_DIR / "mpc.h.in").read_text())
    driver = fill((_C_DIR / "driver.c").read_text())
    source = (
        f"/* {name}.c: embedded tracking MPC generated by ocp.mpc.export_mpc (pga-casadi).\n"
        f" * CasADi {ca.__version__} generated functions followed by the driver; see {name}.h. */\n"
        f'#include "{name}.h"\n'
        "/* generated code: unused parameters are part of CasADi's calling convention */\n"
        "#pragma GCC diagnostic push\n"
        '#pragma GCC diagnostic ignored "-Wunused-parameter"\n'
        f"#define CODEGEN_PREFIX {name}_\n"
        f"{code}\n"
        "#pragma GCC diagnostic pop\n"
        "#define DUALQP_API static\n"
        f"{(_C_DIR / 'dualqp.c').read_text()}\n{driver}"
    )
    c_path, h_path = directory / f"{name}.c", directory / f"{name}.h"
    c_path.write_text(source)
    h_path.write_text(header)
    return {"c": c_path, "h": h_path}


def compile_mpc(c_path: str | os.PathLike, output: str | os.PathLike | None = None,
                cc: str | None = None, extra_flags: Sequence[str] = ()) -> Path:
    """Compile an exported controller into a shared library with
    ``cc -std=c99 -Wall -Wextra -Werror -O2 -fPIC -shared ... -lm``. Raises ``RuntimeError``
    with the compiler's output if it fails."""
    c_path = Path(c_path)
    output = Path(output) if output is not None else c_path.with_suffix(".so")
    compiler = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler found (set CC or install cc)")
    cmd = [compiler, *CFLAGS, *extra_flags, "-fPIC", "-shared", str(c_path), "-o", str(output),
           "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {c_path} failed ({' '.join(cmd)}):\n{proc.stderr}")
    return output


class CompiledMPC:
    """The exported C controller loaded with ``ctypes``: ``step(measurement, q_ref) -> (u,
    status)`` as :meth:`MPCController.step`, on the C code."""

    def __init__(self, library: str | os.PathLike, name: str, n: int, horizon: int):
        self.lib = ctypes.CDLL(str(library))
        self.name, self.n, self.horizon = name, int(n), int(horizon)
        dbl = ctypes.POINTER(ctypes.c_double)
        self._step = getattr(self.lib, f"{name}_step")
        self._step.argtypes = [ctypes.c_void_p, dbl, dbl, dbl]
        self._step.restype = ctypes.c_int
        self._torque = getattr(self.lib, f"{name}_torque")
        self._torque.argtypes = [ctypes.c_void_p, dbl, ctypes.c_double, dbl]
        self._torque.restype = None
        self._iters = getattr(self.lib, f"{name}_qp_iterations")
        self._iters.argtypes = [ctypes.c_void_p]
        self._iters.restype = ctypes.c_int
        size_fn = getattr(self.lib, f"{name}_memory_size")
        size_fn.restype = ctypes.c_ulong
        self.memory_bytes = int(size_fn())
        self._mem = ctypes.create_string_buffer(self.memory_bytes)
        self._init = getattr(self.lib, f"{name}_init")
        self._init.argtypes = [ctypes.c_void_p]
        self.reset()

    @classmethod
    def build(cls, mpc: TrackingMPC, directory: str | os.PathLike | None = None,
              name: str = "mpc") -> CompiledMPC:
        """Export ``mpc``, compile it and load it (into a temporary directory by default)."""
        if directory is None:
            directory = tempfile.mkdtemp(prefix="mpc_")
        directory = Path(directory)
        paths = export_mpc(mpc, directory, name)
        return cls(compile_mpc(paths["c"]), name, mpc.n, mpc.horizon)

    def reset(self) -> None:
        self._init(self._mem)
        self.qp_iterations = 0

    def torque(self, measurement, t: float) -> np.ndarray:
        """The C inner-loop torque (see :meth:`MPCController.torque`)."""
        y = np.ascontiguousarray(measurement, dtype=float).reshape(-1)
        u = np.zeros(self.n)
        dbl = ctypes.POINTER(ctypes.c_double)
        self._torque(self._mem, y.ctypes.data_as(dbl), float(t), u.ctypes.data_as(dbl))
        return u

    def step(self, measurement, q_ref):
        y = np.ascontiguousarray(measurement, dtype=float).reshape(-1)
        r = np.ascontiguousarray(q_ref, dtype=float)
        if y.shape != (4 * self.n,):
            raise ValueError(f"measurement must have 4n = {4 * self.n} entries, got {y.shape}")
        if r.shape != (self.horizon + 1, self.n):
            raise ValueError(f"q_ref must have shape ({self.horizon + 1}, {self.n}), got {r.shape}")
        u = np.zeros(self.n)
        dbl = ctypes.POINTER(ctypes.c_double)
        status = self._step(self._mem, y.ctypes.data_as(dbl), r.ctypes.data_as(dbl),
                            u.ctypes.data_as(dbl))
        self.qp_iterations = int(self._iters(self._mem))
        return u, MPCStatus(status)


# --------------------------------------------------------------------------------------------
# Closed loop with an independently simulated plant
# --------------------------------------------------------------------------------------------


def rest_state(plant, q) -> np.ndarray:
    """The plant's static equilibrium at q: ``theta = q + K^-1 g(q)`` with the plant's own
    (Pinocchio) gravity torque, zero velocities; ``[q, 0, theta, 0]``."""
    import pinocchio as pin

    q = np.asarray(q, dtype=float)
    g = pin.computeGeneralizedGravity(plant.model, plant.data,
                                      plant.robot.pinocchio_configuration(q))
    z = np.zeros_like(q)
    return np.concatenate([q, z, q + g / plant.sea.stiffness, z])


def closed_loop(controller, plant, reference: Reference, t_final: float, dt: float,
                x0: np.ndarray | None = None, substeps: int = 10, inner_loop: bool = True,
                shadow=None, noise=None, seed: int = 0) -> dict:
    """Run ``controller`` (``step(y, q_ref) -> (u, status)``, e.g. :class:`MPCController` or
    :class:`CompiledMPC`) against ``plant`` (:class:`ocp.ElasticJointPlant`, Pinocchio ABA, which
    may differ from the controller's model) for ``t_final`` seconds: one MPC step per sample of
    length ``dt``; with ``inner_loop`` the torque is recomputed ``substeps`` times per sample
    by ``controller.torque(y, t)`` (module docstring, "Inner loop"; as an embedded 1 kHz torque
    loop would) and held in between, else the MPC torque is held over the sample. The plant is
    integrated with RK45 (rtol 1e-9) between torque updates.

    ``noise`` = standard deviations ``(q, dq, theta, dtheta)`` (scalars or (n,) each) adds
    white Gaussian noise (``numpy`` generator seeded with ``seed``) to every measurement the
    controllers see; the plant and the recorded states are noise-free.

    ``shadow`` is a second controller stepped on the very same inputs (its u is not applied):
    the result records ``max |u - u_shadow|`` and whether the statuses agree.

    Returns a dict: ``t`` (samples), ``y`` (measurements), ``u``, ``status``, ``qp_iterations``,
    ``windows`` (the reference windows given), ``t_fine``/``x_fine`` (the plant state at
    ``substeps`` points per sample), ``q_ref_fine``, and ``shadow_max_du``/``shadow_status_equal``.
    """
    from scipy.integrate import solve_ivp

    horizon = controller.horizon if hasattr(controller, "horizon") else controller.mpc.horizon
    n = plant.n
    if noise is None:
        def measure(state):
            return state
    else:
        std = np.concatenate([np.broadcast_to(np.asarray(s, dtype=float), (n,)) for s in noise])
        if std.shape != (4 * n,) or np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ValueError("noise must be 4 non-negative standard deviations (q, dq, theta, "
                             f"dtheta), scalars or ({n},) each, got {noise!r}")
        rng = np.random.default_rng(seed)

        def measure(state):
            return state + std * rng.standard_normal(4 * n)
    x = rest_state(plant, reference.q[0]) if x0 is None else np.asarray(x0, dtype=float).copy()
    steps = int(round(t_final / dt))
    rec = {k: [] for k in ("t", "y", "u", "status", "qp_iterations", "windows")}
    t_fine, x_fine = [0.0], [x.copy()]
    max_du, same_status = 0.0, True
    rec_u_inner = []
    for k in range(steps):
        t = k * dt
        window = reference.window(t, horizon, dt)
        y = measure(x)
        u, status = controller.step(y, window)
        if shadow is not None:
            u2, status2 = shadow.step(y, window)
            max_du = max(max_du, float(np.max(np.abs(u - u2))))
            same_status &= int(status) == int(status2)
        for key, value in (("t", t), ("y", y.copy()), ("u", u.copy()), ("status", int(status)),
                           ("qp_iterations", controller.qp_iterations), ("windows", window)):
            rec[key].append(value)
        u_applied = u
        for j in range(substeps):
            if inner_loop and j > 0:
                y = measure(x)
                u_applied = controller.torque(y, j * dt / substeps)
                if shadow is not None:
                    u_shadow = shadow.torque(y, j * dt / substeps)
                    max_du = max(max_du, float(np.max(np.abs(u_applied - u_shadow))))
                rec_u_inner.append(u_applied.copy())
            ta, tb = t + j * dt / substeps, t + (j + 1) * dt / substeps
            sol = solve_ivp(lambda _t, s, ua=u_applied: plant.rhs(s, ua), (ta, tb), x,
                            method="RK45", rtol=1e-9, atol=1e-11)
            if not sol.success:
                raise RuntimeError(f"plant simulation failed at t = {ta:.4f} s: {sol.message}")
            x = sol.y[:, -1].copy()
            t_fine.append(tb)
            x_fine.append(x.copy())
    out = {k: np.array(v) for k, v in rec.items()}
    out["t_fine"], out["x_fine"] = np.array(t_fine), np.array(x_fine)
    out["q_ref_fine"] = reference.sample(out["t_fine"])
    out["shadow_max_du"], out["shadow_status_equal"] = max_du, same_status
    out["u_inner"] = np.array(rec_u_inner).reshape(-1, plant.n)
    return out


def limit_report(mpc: TrackingMPC, plant, result: dict) -> dict:
    """Worst use of every limit over a :func:`closed_loop` result, as a fraction of the limit
    (<= 1 means kept), from the simulated plant states (true stiffness) and applied torques,
    and the tracking error ``q - q_ref`` (RMS and max over all joints and fine samples)."""
    n = mpc.n
    X = result["x_fine"]
    q, dq, th, dth = X[:, :n], X[:, n:2 * n], X[:, 2 * n:3 * n], X[:, 3 * n:]
    u_all = np.vstack([result["u"], result.get("u_inner", np.zeros((0, n)))])
    out = {"u": float(np.max(np.abs(u_all) / mpc.u_max))}
    sea = mpc.sea
    if sea.motor_velocity_limit is not None:
        out["dtheta"] = float(np.max(np.abs(dth) / sea.motor_velocity_limit))
    spring = np.abs(plant.sea.stiffness * (th - q))
    if sea.spring_torque_limit is not None:
        out["spring_torque"] = float(np.max(spring / sea.spring_torque_limit))
    if sea.deflection_limit is not None:
        out["deflection"] = float(np.max(np.abs(th - q) / sea.deflection_limit))
    lo, hi = np.asarray(mpc.robot.lower), np.asarray(mpc.robot.upper)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    out["q"] = float(np.max(np.abs(q - mid) / half))
    out["dq"] = float(np.max(np.abs(dq) / np.asarray(mpc.robot.velocity_limit)))
    err = q - result["q_ref_fine"]
    return {"limits": out, "worst_limit_violation": max(0.0, max(out.values()) - 1.0),
            "tracking_rms_rad": float(np.sqrt(np.mean(err**2))),
            "tracking_max_rad": float(np.max(np.abs(err)))}
