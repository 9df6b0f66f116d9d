"""The tracking MPC's formulation: its options, the stage functions and the condensed QP.

Model: with the flat state ``x = (q, q', q'', q''')`` (4n) and ``v = q''''`` held over a
sample h, the elastic-joint robot is the exact linear chain ``x_(k+1) = A x_k + B v_k``
(:func:`chain_matrices`); only constraints and torque cost are nonlinear, through the flat maps
``u(x, v)``, ``theta'(x)``, ``tau(x)`` of :mod:`ocp.sea`.

QP of one real-time iteration, in deviations ``dv`` from the previous plan shifted by one
sample and rolled out from the estimated flat state, in units of the horizon ``T = N h``:

    min  sum_k  w_q |q_k - q_ref,k|^2 + w_dq |T (q'_k - q'_ref,k)|^2 + w_d4q |T^4 (v_k - v_ref,k)|^2
              + w_u |u_k / u_max|^2 + w_s s_k^2 + w_s1 s_k   +  LQR cost-to-go at k = N
    s.t. |u_k| <= u_max (hard, k < N);  theta'_k, tau_k + d_l, q_k, q'_k within their limits,
         relaxed by one slack s_k >= 0 per stage (k = 1..N); the rate limits tightened by
         ``limit_margin`` (they are imposed at the samples only).

Condensed in ``z = [dv~ (n nb), s (N)]``, one snap deviation per move block (``move_blocks``:
runs of samples sharing it; nb = N without blocking), one slack per stage: the Hessian is
constant (the Gauss-Newton term of the small torque cost stays in the gradient), so its inverse
Cholesky factor ``J0`` is computed once; the rows are the flat maps' Jacobians at the guess
times the condensing matrices.

Inner loop (``torque``, every inner period): the flat map at the estimated flat state with the
plan's snap plus ``sum_m k_m (x_plan^(m)(t) - x^(m))``, ``k = (w^4, 4 w^3, 6 w^2, 4 w)`` (four
poles at ``-w``, ``w = inner_bandwidth``, 200 rad/s by default, 50 on the Panda). Nominally
zero, it corrects model errors between the samples; its jerk gain ``4 w`` multiplies the
estimate's jerk error, which encoder noise sets. It does not by itself stabilise a stiffness
error: with the model stiffer by dK the deflection feeds back at the squared rate
``dK (1/m + 1/B)``, 2.25e4 s^-2 on the Panda's joint 7 for 10 %, above its ``6 w^2`` = 1.5e4;
the estimator's kappa and d_l take that error up (measured in ``docs/embedded-mpc.md``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi.parameters import check_physical, payload_attachment
from pga_casadi.validation import joint_vector

from ..integrator_chain import propagate_blocks, transition
from ..sea import SEAParameters, check_sea, flat_map_expressions
from .estimator import Estimator, EstimatorOptions
from .flat_state import bound_inverse_dynamics, flat_state_function


@dataclass
class MPCOptions:
    """Horizon, weights and solver settings of the tracking MPC (the cost: module docstring).

    Weights are per joint (a scalar for all), on the QP's variables scaled by ``T = horizon dt``.

    Parameters
    ----------
    horizon, dt : int, float
        N >= 2 samples of h > 0 s; ``step`` is called every dt.
    weight_q, weight_dq, weight_d4q, weight_u : float or (n,) array_like
        >= 0, on ``q - q_ref``, ``T (q' - q'_ref)``, ``T^4 (v - v_ref)`` and ``u / u_max``.
    slack_weight, slack_linear_weight : float
        ``w_s`` > 0 and ``w_s1`` >= 0, the costs of the soft limits' slacks (units of the limit).
    joint_margin : float
        >= 0 [rad or m], shrinks the joint range of the soft rows and of the reference clipping.
    limit_margin : float
        In [0, 1), tightens the rate limits imposed at the samples only.
    qp_max_iter, qp_tol : int, float
        The QP solver's iteration budget (spent: ``QP_BUDGET``, the shifted previous plan) and
        its tolerance (the distance of the solution to a violated row).
    move_blocks : sequence of int, optional
        Lengths (>= 1, summing to ``horizon``) of the runs of samples that share one snap
        deviation ``dv`` in the QP (move blocking: fewer QP variables, the rows stay per
        stage); None: every sample its own.
    qp_warm_start : bool
        The C solver adds the previous optimum's active rows, shifted by one stage, first; the
        optimum is the same, the iterations change. The Python twin starts cold.
    step_budget_seconds : float, optional
        [s] > 0: the C step's QP stops once the step has run this long on the user's clock
        (``<name>_set_clock``), with ``QP_BUDGET``; None, or no clock: no time budget.
    fallback_damping : float or (n,) array_like, optional
        ``D_fb`` >= 0 [Nm s/rad] of the fallback ``u = g(q) + d - D_fb theta'``; default
        ``motor_inertia / 0.05 s``.
    inner_bandwidth : float
        w >= 0 [rad/s], the inner loop's four poles ``-w``.
    inner_period : float
        [s] in (0, dt], dividing dt: the period of every call and of the state estimator.
    input_delay : int
        >= 0 inner periods from returning a torque to its acting (the estimate is predicted
        over it).
    estimator : EstimatorOptions
        The Kalman filter's tuning (:mod:`ocp.mpc.estimator`).
    envelope_limit : (float, float), optional
        Bounds (link, motor encoder) > 0 on the innovation monitor: the moving mean, over
        ``envelope_time_constant``, of each encoder's squared innovation over its predicted
        variance (1 when the encoders and the robot are what the filter assumes). Above either
        on any joint, a step that would be ``OK`` or ``REFERENCE_CLIPPED`` is ``BEYOND_ENVELOPE``
        (its torque is the MPC's). None: no monitor.
    envelope_time_constant : float
        [s] > 0, the time constant of the monitor's moving mean.
    payload_input : bool
        A rigid payload's 10 inertial parameters become the last input ``payload`` of every
        Function with the dynamics, held in the controller's memory (``set_payload``; 0 after
        init); False: the robot's inertias folded into constants.
    payload_frame : str, optional
        The payload's frame (:func:`pga_casadi.parameters.payload_attachment`); None: the last
        link's body frame. Needs ``payload_input``.

    Raises
    ------
    ValueError, TypeError
        Naming the option that is outside its range or of the wrong type (weights and
        ``fallback_damping`` are checked per joint by :class:`TrackingMPC`).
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
    move_blocks: Sequence[int] | None = None
    qp_warm_start: bool = True
    step_budget_seconds: float | None = None
    fallback_damping: float | Sequence[float] | None = None
    inner_bandwidth: float = 200.0
    inner_period: float = 0.001
    input_delay: int = 0
    estimator: EstimatorOptions = field(default_factory=EstimatorOptions)
    envelope_limit: tuple[float, float] | None = (4.0, 4.0)
    envelope_time_constant: float = 0.05
    payload_input: bool = False
    payload_frame: str | None = None

    def __post_init__(self):
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) \
                or self.horizon < 2:
            raise ValueError(f"horizon must be an integer >= 2, got {self.horizon!r}")
        self.horizon = int(self.horizon)
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive sample time in seconds, got {self.dt!r}")
        if self.move_blocks is not None:
            blocks = tuple(self.move_blocks)
            if not all(isinstance(b, (int, np.integer)) and not isinstance(b, bool) and b >= 1
                       for b in blocks) or sum(blocks) != self.horizon:
                raise ValueError("move_blocks must be None or positive whole numbers of samples "
                                 f"summing to horizon = {self.horizon}, got {self.move_blocks!r}")
            self.move_blocks = tuple(int(b) for b in blocks)
        if not (isinstance(self.qp_max_iter, (int, np.integer)) and self.qp_max_iter >= 1):
            raise ValueError(f"qp_max_iter must be a positive integer, got {self.qp_max_iter!r}")
        if self.step_budget_seconds is not None and not (
                isinstance(self.step_budget_seconds, (int, float, np.floating))
                and np.isfinite(self.step_budget_seconds) and self.step_budget_seconds > 0):
            raise ValueError("step_budget_seconds must be None or a positive number of seconds, "
                             f"got {self.step_budget_seconds!r}")
        if not (np.isfinite(self.inner_period) and 0 < self.inner_period <= self.dt):
            raise ValueError(f"inner_period must be in (0, dt = {self.dt}] s, "
                             f"got {self.inner_period!r}")
        ratio = self.dt / self.inner_period
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"dt = {self.dt} s must be a whole multiple of inner_period = "
                             f"{self.inner_period} s")
        if isinstance(self.input_delay, bool) or not isinstance(self.input_delay, (int, np.integer)) \
                or self.input_delay < 0:
            raise ValueError("input_delay must be a non-negative whole number of inner periods, "
                             f"got {self.input_delay!r}")
        self.input_delay = int(self.input_delay)
        if not isinstance(self.estimator, EstimatorOptions):
            raise TypeError("estimator must be ocp.mpc.estimator.EstimatorOptions, "
                            f"got {type(self.estimator).__name__}")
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
        if self.envelope_limit is not None:
            lim = tuple(self.envelope_limit)
            if len(lim) != 2 or not all(isinstance(v, (int, float, np.floating)) and np.isfinite(v)
                                        and v > 0 for v in lim):
                raise ValueError("envelope_limit must be None or two positive numbers (link, "
                                 f"motor encoder), got {self.envelope_limit!r}")
            self.envelope_limit = (float(lim[0]), float(lim[1]))
        if not (np.isfinite(self.envelope_time_constant) and self.envelope_time_constant > 0):
            raise ValueError("envelope_time_constant must be a positive time [s], "
                             f"got {self.envelope_time_constant!r}")
        if not isinstance(self.payload_input, (bool, np.bool_)):
            raise TypeError(f"payload_input must be True or False, got {self.payload_input!r}")
        self.payload_input = bool(self.payload_input)
        if self.payload_frame is not None and not isinstance(self.payload_frame, str):
            raise TypeError(f"payload_frame must be a frame name or None, got {self.payload_frame!r}")
        if self.payload_frame is not None and not self.payload_input:
            raise ValueError(f"payload_frame = {self.payload_frame!r} needs payload_input=True")




def _limit_or(limit, default: float, n: int) -> np.ndarray:
    """A per-joint limit as floats, ``default`` where it is None (no limit) or NaN."""
    if limit is None:
        return np.full(n, default)
    arr = np.asarray(limit, dtype=float).reshape(n)
    return np.where(np.isnan(arr), default, arr)


def row_shift(n: int, horizon: int, n_soft: int) -> np.ndarray:
    """Row i of a sample's condensed QP is row ``row_shift[i]`` of the previous one (-1: none).

    The QP is condensed at the previous plan shifted by one sample, so stage k now is stage
    k + 1 then. Row order: torque rows ``k n + c`` (k < N), soft rows ``n N + (k-1) n_soft + c``
    (k = 1..N), slack rows ``n N + N n_soft + k - 1``.
    """
    def block(stages: int, width: int, start: int) -> np.ndarray:
        idx = start + np.arange(stages * width).reshape(stages, width)
        prev = idx + width  # the same c one stage later
        prev[-1] = -1
        return prev.reshape(-1)

    N = horizon
    return np.concatenate([block(N, n, 0), block(N, n_soft, n * N),
                           block(N, 1, n * N + N * n_soft)]).astype(int)


def chain_matrices(n: int, dt: float):
    """``(A, B)`` of ``x_(k+1) = A x_k + B v_k``: the chain of four integrators per joint, exact
    for v held over dt (:func:`ocp.integrator_chain.transition`), x stacked block-wise.

    Parameters
    ----------
    n, dt : int, float
        Joints and step length h [s].

    Returns
    -------
    A, B : (4n, 4n) and (4n, n) arrays
        ``kron(A1, I_n)`` and ``kron(b1, I_n)``, ``b1 = [h^4/24, h^3/6, h^2/2, h]``.
    """
    Phi, Gamma = transition(dt)
    return np.kron(Phi, np.eye(n)), np.kron(Gamma[:, None], np.eye(n))


class TrackingMPC:
    """The tracking MPC of ``robot`` with actuators ``sea``: its CasADi Functions and QP solver.

    Limits: motor torque ``sea.torque_limit`` (else the URDF effort limit; required),
    ``sea.motor_velocity_limit``, spring torque ``min(sea.spring_torque_limit,
    K sea.deflection_limit)``, joint range (shrunk by ``joint_margin``) and joint velocity of
    ``robot``; an absent or infinite one has no rows. ``d = (d_l, d_m)`` (2n) are the
    estimator's disturbance torques: spring torque ``tau + d_l``, motor torque
    ``u + d_l + d_m``. With ``payload_input`` every Function with the dynamics takes
    ``payload`` (10) last.

    Parameters
    ----------
    robot, sea : pga_casadi.RobotModel, SEAParameters
        The robot (n joints) and its actuators, with their limits.
    options : MPCOptions, optional
        Default ``MPCOptions()``.

    Attributes
    ----------
    flat_state : casadi.Function
        ``(q, dq, theta, dtheta, d) -> x`` (:func:`flat_state_function`).
    qp_data : casadi.Function
        ``(xhat, vbar, qref, d) -> (g, at, lo, hi)``: gradient, rows (columns of A^T) and bounds.
    update : casadi.Function
        ``(xhat, vbar, dz, d) -> (u, vbar_next, v0)``: the new plan's torque, the shifted plan
        and its first snap.
    torque, fallback : casadi.Function
        ``(x, x0, v, t, d) -> u`` (inner loop); ``(q, dtheta, d) -> g(q) + d_l + d_m - D_fb
        theta'``, clipped.
    estimator : ocp.mpc.estimator.Estimator
        The Kalman filter's Functions.
    hessian, hessian_inverse_factor : (n_var, n_var) arrays
        H and J0 with ``H^-1 = J0 J0^T``.
    row_slack, row_shift : (n_con,) int arrays
        Each row's slack variable (-1: hard) and its row in the previous sample's QP
        (:func:`row_shift`, -1: none).
    qp : casadi.Function
        DAQP, the Python twin's solver, on ``reference_qp_data``'s one-sided rows.
    n, horizon, dt, substeps, delay, n_var, n_con, u_max, payload_input
        Joints, N, h, inner periods per sample, input delay, QP sizes, torque limit [Nm].

    Raises
    ------
    TypeError, ValueError
        A ``sea`` of another type or size, no finite torque limit, a ``joint_margin`` that
        leaves no range, a bad weight or ``fallback_damping``, an unknown ``payload_frame``
        (each naming it).
    """

    def __init__(self, robot: pc.RobotModel, sea: SEAParameters,
                 options: MPCOptions | None = None):
        check_sea(robot, sea)
        self.robot, self.sea = robot, sea
        self.options = opt = options if options is not None else MPCOptions()
        n, N, dt = robot.n, opt.horizon, opt.dt
        self.n, self.horizon, self.dt = n, N, dt
        self._limits()
        self.substeps = int(round(dt / opt.inner_period))
        self.inner_period = dt / self.substeps
        self.delay = opt.input_delay
        self.payload_input, self.payload_frame = opt.payload_input, opt.payload_frame
        if self.payload_input:
            payload_attachment(robot, self.payload_frame)  # an unknown frame raises here
        self.estimator = Estimator(robot, sea, self.inner_period, opt.estimator,
                                   self.payload_input, self.payload_frame)
        self.fallback_damping = (
            sea.motor_inertia / 0.05 if opt.fallback_damping is None
            else joint_vector(opt.fallback_damping, n, "fallback_damping", sign="nonnegative"))
        self.flat_state = flat_state_function(robot, sea, self.payload_input, self.payload_frame)
        # scaling of the snaps in the QP (see _build_qp): v = sv v~, sv = T^-4, T = N dt
        self._scale_v = (N * dt)**-4
        # move blocking: block b holds the samples block_start[b] .. block_start[b + 1] - 1
        self.move_blocks = opt.move_blocks if opt.move_blocks is not None else (1,) * N
        self._block_start = np.concatenate([[0], np.cumsum(self.move_blocks)]).astype(int)
        self._block_of = np.repeat(np.arange(len(self.move_blocks)), self.move_blocks)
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
        dtheta = _limit_or(sea.motor_velocity_limit, np.inf, n)
        margin = self.options.joint_margin
        # a robot without position or velocity limits (from_dh, a URDF without <limit>) has
        # None there: no such rows, and the reference is not clipped
        lower = _limit_or(robot.lower, -np.inf, n) + margin
        upper = _limit_or(robot.upper, np.inf, n) - margin
        if np.any(upper <= lower):
            bad = [robot.joint_names[j] for j in np.flatnonzero(upper <= lower)]
            raise ValueError(f"joint_margin {margin} leaves no range for joint(s) {bad}")
        self.q_lower, self.q_upper = lower, upper
        dq_max = _limit_or(robot.velocity_limit, np.inf, n)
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

    def _block_rows(self, JT: ca.SX, coef: ca.SX, JvT: ca.SX | None = None) -> list:
        """The rows of the condensed QP that a stage's transposed Jacobian ``JT`` (4n x c,
        w.r.t. the physical flat state) gives, one n x c block per snap block b: a snap change
        ``dv~`` at sample j moves the state of stage k > j by ``A^(k-1-j) B sv dv~``
        (``kron(beta_(k-1-j), I_n)``, beta_i = A1^i b1 sv), so block b's rows are
        ``sum_m coef[m, b] JT_m`` (JT_m the rows of state block m) with the stage's
        coefficients ``coef[:, b] = sum of beta_(k-1-j)`` over the samples j < k of block b
        (:meth:`_coefficients`); for a torque row also ``coef[4, b] sv JvT``, the stage's own
        snap (coef[4] marks its block)."""
        n = self.n
        out = []
        for b in range(len(self.move_blocks)):
            block = sum(coef[m, b] * JT[m * n:(m + 1) * n, :] for m in range(4))
            if JvT is not None:
                block = block + coef[4, b] * self._scale_v * JvT
            out.append(block)
        return out

    def _coefficients(self, k: int, own: bool) -> np.ndarray:
        """``coef`` of :meth:`_block_rows` at stage k: (5, nb) with ``own`` (the torque rows'
        own snap in row 4), else (4, nb)."""
        Phi, Gamma = transition(self.dt)
        beta = [np.linalg.matrix_power(Phi, i) @ Gamma * self._scale_v for i in range(self.horizon)]
        nb = len(self.move_blocks)
        C = np.zeros((5 if own else 4, nb))
        for j in range(k):
            C[:4, self._block_of[j]] += beta[k - 1 - j]
        if own:
            C[4, self._block_of[k]] = 1.0
        return C

    def _build_stage_functions(self):
        robot, sea, n = self.robot, self.sea, self.n
        # the payload (10), the last input of every Function, if selected
        p = [ca.SX.sym("payload", 10)] if self.payload_input else []
        pn = ["payload"] if p else []
        f2, f1, f0 = (bound_inverse_dynamics(robot, k, *p, payload_frame=self.payload_frame)
                      for k in (2, 1, 0))
        q, dq, ddq, d3q, d4q = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq", "d3q", "d4q"))
        x = ca.vertcat(q, dq, ddq, d3q)
        # constant disturbance torques (d_l, d_m): the spring torque shifts by d_l, u by both
        d = ca.SX.sym("d", 2 * n)
        dl, du = d[:n], d[:n] + d[n:]
        e = flat_map_expressions(robot, sea, q, dq, ddq, d3q, d4q, inverse_dynamics=f2)
        values = {"dtheta": e["dtheta"], "tau": e["tau"] + dl, "q": q, "dq": dq}
        soft = self._soft_values(values)
        u = e["u"] + du
        # stage k: u_k(x_k, v_k) / u_max for the torque constraint/cost, soft(x_k) for the state
        # limits, and their rows of the condensed QP (see _lag_blocks), as one vector
        un = u / ca.DM(self.u_max)
        JuT = ca.jacobian(un, ca.vertcat(x, d4q)).T
        JsT = ca.jacobian(soft, x).T
        # the stage's coefficients of each snap block (_block_rows), an input: one Function
        # for every stage
        nb = len(self.move_blocks)
        coef = ca.SX.sym("coef", 5, nb)
        blocks = {"u": self._block_rows(JuT[:4 * n, :], coef, JuT[4 * n:, :]),
                  "s": self._block_rows(JsT, coef)}
        rows, self._stage_layout = _stack_nonzeros(blocks)
        self.stage = ca.Function("mpc_stage", [x, d4q, d, coef, *p], ca.cse([un, soft, rows]),
                                 ["x", "v", "d", "coef", *pn], ["u", "soft", "rows"])
        xs = ca.SX.sym("x", 4 * n)
        tau, dtau = f1(xs[:n], xs[n:2 * n], xs[2 * n:3 * n], xs[3 * n:])
        soft_N = self._soft_values({"dtheta": xs[n:2 * n] + ca.DM(1 / sea.stiffness) * dtau,
                                    "tau": tau + dl, "q": xs[:n], "dq": xs[n:2 * n]})
        coef_N = ca.SX.sym("coef", 4, nb)
        rows_N, self._terminal_layout = _stack_nonzeros(
            {"s": self._block_rows(ca.jacobian(soft_N, xs).T, coef_N)})
        self.terminal = ca.Function("mpc_terminal", [xs, d, coef_N, *p], ca.cse([soft_N, rows_N]),
                                    ["x", "d", "coef", *pn], ["soft", "rows"])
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
        self.torque = ca.Function("mpc_torque", [x, x0, d4q, t, d, *p], ca.cse([u_fb]),
                                  ["x", "x0", "v", "t", "d", *pn], ["u"])
        g = f0(q, ca.DM.zeros(n), ca.DM.zeros(n))
        dth = ca.SX.sym("dtheta", n)
        u_fb = ca.fmin(ca.fmax(g + du - ca.DM(self.fallback_damping) * dth, -self.u_max),
                       self.u_max)
        self.fallback = ca.Function("mpc_fallback", [q, dth, d, *p], ca.cse([u_fb]),
                                    ["q", "dtheta", "d", *pn], ["u"])

    # -- the condensed QP -----------------------------------------------------------------
    def _build_qp(self):
        """The condensed QP of one real-time iteration (module docstring, "Condensed QP").

        Variables ``z = [dv~_0 .. dv~_(nb-1), s_1 .. s_N]`` (n nb scaled snap deviations, one per move
        block, then one slack per stage); rows ``[torque rows of stage 0..N-1 | soft rows of
        stage 1..N | s_k >= 0]``, each ``lo <= a' z <= hi``, a soft row of stage k relaxed by
        its stage's slack: ``lo - s_k <= a' z <= hi + s_k``. Built in three parts: the constant
        condensing and Hessian (:meth:`_condense`), the rows at the guess (:meth:`_rows`), the
        gradient and the row bounds (:meth:`_gradient_and_bounds`)."""
        n, N = self.n, self.horizon
        nv = n * N
        self._condense()
        xhat = ca.MX.sym("xhat", 4 * n)
        vbar = ca.MX.sym("vbar", n, N)
        qref = ca.MX.sym("qref", n, N + 1)
        dist = ca.MX.sym("d", 2 * n)
        p = [ca.MX.sym("payload", 10)] if self.payload_input else []
        pn = ["payload"] if p else []
        # guess: roll the shifted inputs out from the measured flat state (dx_0 = 0 then)
        A, B = (ca.DM(M) for M in chain_matrices(n, self.dt))
        X = [xhat]
        for k in range(N):
            X.append(ca.mtimes(A, X[k]) + ca.mtimes(B, vbar[:, k]))
        coefs = ca.DM(np.hstack([self._coefficients(k, own=True) for k in range(N)]))
        U, S, R = self.stage.map(N)(ca.horzcat(*X[:N]), vbar, ca.repmat(dist, 1, N), coefs,
                                    *[ca.repmat(pk, 1, N) for pk in p])
        S_N, R_N = self.terminal(X[N], dist, ca.DM(self._coefficients(N, own=False)), *p)
        AT = self._rows(R, R_N)
        g, lo, hi = self._gradient_and_bounds(X, vbar, qref, U, S, S_N, AT)
        nvb = self._blocking.shape[1] - N  # blocked snap variables
        m_hard, m_soft = nv, self.n_soft * N
        self.n_var, self.n_con = nvb + N, m_hard + m_soft + N
        # the slack of each row (-1: a hard row): soft rows of stage k use s_k = z[nvb + k - 1]
        self.row_slack = np.concatenate([np.full(m_hard, -1),
                                         np.repeat(nvb + np.arange(N), self.n_soft),
                                         np.full(N, -1)])
        self.n_torque_rows, self.n_soft_rows = m_hard, m_soft
        self.row_shift = row_shift(n, N, self.n_soft)
        self.qp_data = ca.Function(
            "mpc_qp_data", [xhat, vbar, qref, dist, *p],
            [ca.densify(g), AT, ca.densify(lo), ca.densify(hi)],
            ["xhat", "vbar", "qref", "d", *pn], ["g", "at", "lo", "hi"])
        self._build_reference_qp()
        self._build_update()

    def _condense(self):
        """The constant part of the QP: scaling, condensing matrices, terminal weight, Hessian.

        In physical units the QP is badly conditioned (B has entries h^4/24 ~ 4e-10, snap is
        ~1e3 while q is ~1). The QP variables are the derivatives in units of the horizon
        T = N h: x~ = [q, T q', T^2 q'', T^3 q^(3)], v~ = T^4 v, all of the size of the motion;
        the chain becomes A~ = S^-1 A S, B~ = S^-1 B T^-4; u rows are u / u_max. Condensing:
        ``x~_k = x~guess_k + G_k dv~`` with ``G_0 = 0``, ``G_(k+1) = A~ G_k + B~`` at block k.
        The Hessian is the exact Hessian of the tracking, snap and slack cost (constant: the
        chain is linear); the Gauss-Newton term of the small torque cost is left out so that H
        and its inverse factor J0 (``H^-1 = J0 J0^T``) are computed once here (its gradient
        is kept). Move blocking restricts the per-sample snaps to ``dv~ = E_v dv~_b``: the QP in
        the blocked variables has the Hessian ``E' H E``."""
        n, N, opt = self.n, self.horizon, self.options
        nv, nz = n * N, n * N + N
        A, B = chain_matrices(n, self.dt)
        self._wq, self._wdq, self._wv, self._wu = (
            joint_vector(getattr(opt, name), n, name, sign="nonnegative")
            for name in ("weight_q", "weight_dq", "weight_d4q", "weight_u"))
        T = N * self.dt
        self._sx = sx = np.concatenate([np.full(n, T**-j) for j in range(4)])  # x = diag(sx) x~
        As = np.diag(1 / sx) @ A @ np.diag(sx)
        Bs = np.diag(1 / sx) @ B * self._scale_v
        G = [np.zeros((4 * n, nv))]
        for k in range(N):
            Gk = As @ G[k]
            Gk[:, k * n:(k + 1) * n] += Bs
            G.append(Gk)
        self._G = G
        self._P_N = P_N = self._terminal_weight(As, Bs, self._wq, self._wdq, self._wv)
        D = np.diag(np.concatenate([self._wq, self._wdq, np.zeros(2 * n)]))
        Hv = np.diag(np.tile(self._wv, N)) + G[N].T @ P_N @ G[N]
        for k in range(1, N + 1):
            Hv += G[k].T @ D @ G[k]
        H = np.zeros((nz, nz))
        H[:nv, :nv] = 0.5 * (Hv + Hv.T)
        H[nv:, nv:] = opt.slack_weight * np.eye(N)
        # move blocking: z_per_sample = E z, E maps each block's dv to its samples (slacks 1:1)
        blocks = self.move_blocks
        E = np.zeros((nz, n * len(blocks) + N))
        start = 0
        for b, length in enumerate(blocks):
            for k in range(start, start + length):
                E[k * n:(k + 1) * n, b * n:(b + 1) * n] = np.eye(n)
            start += length
        E[nv:, n * len(blocks):] = np.eye(N)
        self._blocking = E
        self._G_blocked = [Gk @ E[:nv, :n * len(blocks)] for Gk in G]  # x~_k = ... + G_k E dz
        H = E.T @ H @ E
        self.hessian = H
        chol = np.linalg.cholesky(H)
        self.hessian_inverse_factor = np.linalg.solve(chol, np.eye(H.shape[0])).T

    def _rows(self, R: ca.MX, R_N: ca.MX) -> ca.MX:
        """A^T (nz x m, sparse): the stages' row blocks ``R`` (one column per stage) and the
        terminal stage's ``R_N`` gathered into place (:meth:`_rows_layout`). Its nonzeros come
        in three runs: from the stages k < N, from the terminal stage, the slack rows' ones."""
        N = self.horizon
        at_sparsity, at_source = self._rows_layout()
        end = R.shape[0] * N  # sources [0, end) are stage rows, then terminal rows, then the 1
        from_stages = at_source < end
        from_terminal = (at_source >= end) & (at_source < end + R_N.shape[0])
        n_ones = int(np.sum(at_source == end + R_N.shape[0]))
        if np.any(np.diff(from_stages.astype(int)) > 0) or n_ones != N:
            raise RuntimeError("A^T layout: the stage rows must come first (ocp.mpc bug)")
        return ca.sparsity_cast(ca.vertcat(R[at_source[from_stages].tolist()],
                                           R_N[(at_source[from_terminal] - end).tolist()],
                                           ca.DM.ones(n_ones)), at_sparsity)

    def _gradient_and_bounds(self, X, vbar, qref, U, S, S_N, AT):
        """Gradient ``g`` of the cost at the guess and the row bounds ``lo, hi`` (in deviations
        from the guess): snap cost about the reference's snap, torque cost through the torque
        rows, tracking and the terminal LQR cost-to-go through ``G_k``; the torque rows and the
        soft rows of every stage, then ``s_k >= 0``."""
        n, N, dt, opt = self.n, self.horizon, self.dt, self.options
        nv, T, sv, sx = n * N, N * dt, self._scale_v, self._sx
        wq, wdq, wv, wu = self._wq, self._wdq, self._wv, self._wu
        # reference velocity by differences of the window (central inside, one-sided at ends)
        dqref = [None] * (N + 1)
        for k in range(N + 1):
            lo, hi = max(k - 1, 0), min(k + 1, N)
            dqref[k] = (qref[:, hi] - qref[:, lo]) / ((hi - lo) * dt)
        # the reference's acceleration and jerk at the end of the window (backward differences)
        ddq_end = (qref[:, N] - 2 * qref[:, N - 1] + qref[:, N - 2]) / dt**2
        d3q_end = (qref[:, N] - 3 * qref[:, N - 1] + 3 * qref[:, N - 2] - qref[:, N - 3]) / dt**3 \
            if N >= 3 else ca.DM.zeros(n)
        # snap cost about the reference's snap (fourth differences of the window, the five
        # samples centred on the stage where the window allows)
        if N >= 4:
            vref = []
            for k in range(N):
                j = min(max(k - 2, 0), N - 4)
                vref.append((qref[:, j] - 4 * qref[:, j + 1] + 6 * qref[:, j + 2]
                             - 4 * qref[:, j + 3] + qref[:, j + 4]) / dt**4)
            vref = ca.horzcat(*vref)
        else:
            vref = ca.DM.zeros(n, N)
        nvb = self._blocking.shape[1] - N
        Ev = ca.DM(ca.sparsify(ca.DM(self._blocking[:nv, :nvb].T)))
        grad = ca.mtimes(Ev, ca.DM(np.tile(wv, N)) * (ca.vec(vbar - vref) / sv))
        # torque cost at the guess: its rows (the first nN columns of A^T) times w_u u
        grad = grad + ca.mtimes(AT[:nvb, :nv], ca.vec(ca.DM(wu) * U))
        lo = [-1 - U[:, k] for k in range(N)]  # torque of stage k: u_k(x_k, v_k)
        hi = [1 - U[:, k] for k in range(N)]
        errs = []
        for k in range(1, N + 1):  # tracking, soft state limits of stage k
            xk = X[k]
            err = ca.vertcat(wq * (xk[:n] - qref[:, k]), wdq * T * (xk[n:2 * n] - dqref[k]),
                             ca.DM.zeros(2 * n))
            if k == N:  # LQR cost-to-go of the scaled chain about the reference's end
                xr = ca.vertcat(qref[:, N], T * dqref[N], T**2 * ddq_end, T**3 * d3q_end)
                err = err + ca.mtimes(ca.DM(self._P_N), xk / ca.DM(sx) - xr)
            errs.append(err)
            if self.n_soft:
                s = S[:, k] if k < N else S_N
                lo.append(-1 - s)
                hi.append(1 - s)
        # tracking and cost-to-go through the condensing matrices, in one product
        G_all = np.vstack(self._G_blocked[1:]).T  # (nvb, 4n N)
        grad = grad + ca.mtimes(ca.sparsify(ca.DM(G_all)), ca.vertcat(*errs))
        lo.append(ca.DM.zeros(N))
        hi.append(ca.DM.inf(N))
        g = ca.vertcat(grad, ca.DM.ones(N) * opt.slack_linear_weight)
        return g, ca.vertcat(*lo), ca.vertcat(*hi)

    def _rows_layout(self):
        """Sparsity of A^T (nz x m) and, for each of its nonzeros, its source in
        ``[vec(stage rows, N stages), terminal rows, 1]``: the column of row c of stage k holds
        the blocks b of stage k's rows (:meth:`_block_rows`) of the snap blocks that reach it:
        those with a sample before k, and for a torque row the block of sample k itself; a
        slack row is the 1 at its slack."""
        n, N, ns = self.n, self.horizon, self.n_soft
        nb = len(self.move_blocks)
        nvb, nz = n * nb, n * nb + N
        L = self.stage.numel_out(2)
        L_N = self.terminal.numel_out(1)
        colind, row, src = [0], [], []

        def add(entries):
            for r, p in entries:
                row.append(r)
                src.append(p)
            colind.append(len(row))

        u = self._stage_layout["u"]
        for k in range(N):  # torque rows of stage k: blocks 0 .. the one of sample k
            for c in range(n):
                add([(b * n + r, L * k + p) for b in range(self._block_of[k] + 1)
                     for r, p in u[b][c]])
        for k in range(1, N + 1):  # soft rows of stage k: blocks 0 .. the one of sample k - 1
            blocks, base = ((self._stage_layout["s"], L * k) if k < N
                            else (self._terminal_layout["s"], L * N))
            for c in range(ns):
                add([(b * n + r, base + p) for b in range(self._block_of[k - 1] + 1)
                     for r, p in blocks[b][c]])
        for k in range(N):  # s_k >= 0
            add([(nvb + k, L * N + L_N)])
        return ca.Sparsity(nz, len(colind) - 1, colind, row), np.array(src)

    def _build_reference_qp(self):
        """The same QP for a general QP solver (the Python controller's): each soft row
        as two one-sided rows with its slack, ``a'z + s_k >= lo`` and ``a'z - s_k <= hi``,
        and the slacks' ``s >= 0`` as variable bounds. Every row is divided by its norm, so
        that DAQP's primal tolerance is, as ``qp_tol`` is in the C solver, the distance of z to
        the row's half-space."""
        nz, N = self.n_var, self.horizon
        nv = nz - N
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
        norm = ca.sqrt(ca.sum2(Aq * Aq))
        scale = ca.if_else(norm > 0, 1 / norm, 1)  # a zero row is left as it is
        Aq, lba, uba = ca.mtimes(ca.diag(scale), Aq), scale * lba, scale * uba
        self.reference_qp_data = ca.Function("mpc_reference_qp_data", [at, lo, hi], [Aq, lba, uba],
                                             ["at", "lo", "hi"], ["a", "lba", "uba"])
        self.lbx = np.concatenate([np.full(nv, -np.inf), np.zeros(N)])
        self.ubx = np.full(nz, np.inf)
        # DAQP (Arnstrom et al. 2022), a dual active-set method like the C solver but written
        # independently: the Python controller is a check of the exported one
        self.qp = ca.conic("mpc_qp", "daqp", {"h": ca.DM(self.hessian).sparsity(),
                                              "a": Aq.sparsity()},
                           {"error_on_fail": False,
                            "daqp": {"primal_tol": float(self.options.qp_tol), "dual_tol": 1e-12,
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
        dist = ca.MX.sym("d", 2 * n)
        p = [ca.MX.sym("payload", 10)] if self.payload_input else []
        Ev = ca.DM(ca.sparsify(ca.DM(self._blocking[:n * N, :self.n_var - N])))
        V = vb + self._scale_v * ca.reshape(ca.mtimes(Ev, dz[:self.n_var - N]), n, N)
        u = self.torque(xhat, xhat, V[:, 0], 0.0, dist, *p)
        v_next = ca.horzcat(V[:, 1:], V[:, N - 1])
        self.update = ca.Function("mpc_update", [xhat, vb, dz, dist, *p], [u, v_next, V[:, 0]],
                                  ["xhat", "vbar", "dz", "d", *(["payload"] if p else [])],
                                  ["u", "vbar_next", "v0"])

    # -- helpers --------------------------------------------------------------------------
    def clip_reference(self, q_ref: np.ndarray):
        """The reference window clipped into the joint range (shrunk by ``joint_margin``).

        Parameters
        ----------
        q_ref : (horizon + 1, n) array
            The window [rad].

        Returns
        -------
        clipped, was_clipped : (horizon + 1, n) array, bool
            The clipped window, and whether anything changed (status ``REFERENCE_CLIPPED``).
        """
        clipped = np.clip(q_ref, self.q_lower, self.q_upper)
        return clipped, bool(np.any(clipped != q_ref))

    def check_payload(self, payload) -> np.ndarray:
        """The payload as the 10 floats the Functions take.

        Parameters
        ----------
        payload : pga_casadi.Payload or array_like
            The body, on the frame ``payload_frame`` (None on both: the last link's body frame);
            or its ``[m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` in ``payload_frame``.

        Returns
        -------
        (10,) array

        Raises
        ------
        ValueError
            Without ``payload_input``, for a Payload on another frame, or for a body that is
            not physical (:func:`pga_casadi.parameters.check_physical`).
        """
        if not self.payload_input:
            raise ValueError("this MPC has no payload input: build it with "
                             "MPCOptions(payload_input=True)")
        if isinstance(payload, pc.Payload):
            if payload.frame != self.payload_frame:
                raise ValueError(f"the payload is on frame {payload.frame!r}, the MPC's "
                                 f"payload_frame is {self.payload_frame!r}")
            payload = payload.parameters()
        return check_physical(payload, "payload")

    def check_window(self, q_ref) -> np.ndarray:
        """The reference window as floats (NaN/Inf are left for the status).

        Parameters
        ----------
        q_ref : array_like
            (horizon + 1, n) [rad].

        Returns
        -------
        (horizon + 1, n) array

        Raises
        ------
        ValueError
            Naming the shape, if it is another.
        """
        q_ref = np.asarray(q_ref, dtype=float)
        if q_ref.shape != (self.horizon + 1, self.n):
            raise ValueError("q_ref must have shape (horizon + 1, n) = "
                             f"({self.horizon + 1}, {self.n}), "
                             f"got {q_ref.shape}")
        return q_ref

    def check_measurement(self, y) -> np.ndarray:
        """The encoders ``y = [q, theta]`` as a flat float array (NaN/Inf left for the status).

        Parameters
        ----------
        y : array_like
            2n entries [rad], any shape.

        Returns
        -------
        (2n,) array

        Raises
        ------
        ValueError
            Naming the size, if it is another.
        """
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (2 * self.n,):
            raise ValueError(f"measurement must have 2n = {2 * self.n} entries [q, theta] "
                             f"(the encoders), got {y.shape}")
        return y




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

