"""The state of the elastic-joint robot to the flat state of the MPC.

The state ``(q, q', theta, theta')`` is the Kalman filter's estimate (:mod:`ocp.mpc.estimator`,
from the encoders ``y = (q, theta)``, 2n). The link side gives
``M(q) q'' = K (theta - q) - h(q, q')`` with ``h = tau(q, q', 0)``, and differentiating it,
``tau'(q, q', q'', q''') = M(q) q''' + r(q, q', q'')`` with ``r = tau'(q, q', q'', 0)``, so
``M q''' = K (theta' - q') - r``. M is the exact Jacobian ``d tau / d q''`` of our own inverse
dynamics (tau is affine in q''); both systems are solved with one explicit Cholesky
factorisation ``M = L L^T`` written in CasADi (n^3/6 multiplications, no symbolic inverse).
"""

from __future__ import annotations

import casadi as ca

import pga_casadi as pc

from ..sea import SEAParameters, check_sea

#: Names of the four blocks of the state ``(q, q', theta, theta')`` (n entries each, in this
#: order): the inputs of :func:`flat_state_function`.
MEASUREMENT_NAMES = ["q", "dq", "theta", "dtheta"]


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


def bound_inverse_dynamics(robot: pc.RobotModel, order: int, payload=None,
                           payload_frame: str | None = None):
    """``pc.inverse_dynamics(robot, order)`` as a callable of the motion inputs alone.

    Without a payload it is the Function itself (the robot's inertias folded into constants).
    With one, it is the Function with ``parameters="payload"`` and its payload input bound to
    ``payload``: the payload's 10 inertial parameters on ``payload_frame`` added to the link
    that carries it (:mod:`pga_casadi.parameters`).

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The serial robot.
    order : int
        Highest time derivative of tau, as :func:`pga_casadi.inverse_dynamics`.
    payload : casadi.SX or casadi.MX, optional
        (10, 1) the payload's ``[m, m c, I about the frame origin]`` [kg, kg m, kg m^2];
        None: no payload input.
    payload_frame : str, optional
        Its frame, as :func:`pga_casadi.parameters.payload_attachment` (None: the last
        link's body frame).

    Returns
    -------
    callable
        ``(q, dq, ..., d^(order+2) q) -> tau`` (order 0) or the list ``[tau, ..., tau^(order)]``,
        as calling the Function.

    Raises
    ------
    ValueError
        An unknown ``payload_frame``.
    """
    if payload is None:
        return pc.inverse_dynamics(robot, order=order)
    f = pc.inverse_dynamics(robot, order=order, parameters="payload", payload_frame=payload_frame)
    return lambda *motion: f(*motion, payload)


def flat_state_expressions(robot: pc.RobotModel, sea: SEAParameters, q, dq, theta, dtheta,
                           inverse_dynamics_1=None, disturbance=None):
    """The joint acceleration and jerk ``(q'', q''')`` of a state, as SX expressions.

    With a constant disturbance torque d acting on the links with the spring (the estimate of
    the model error), the link dynamics and their time derivative are::

        M(q) q''  + h(q, q')      + d = K (theta - q),     h = tau(q, q', 0)
        M(q) q''' + r(q, q', q'')     = K (theta' - q'),   r = tau'(q, q', q'', 0)

    two linear systems in the same M, solved with one Cholesky factorisation (module
    docstring).

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The serial robot, n joints.
    sea : SEAParameters
        Its actuators; only the stiffness K [Nm/rad] enters.
    q : casadi.SX
        (n, 1) joint positions [rad].
    dq : casadi.SX
        (n, 1) joint velocities [rad/s].
    theta : casadi.SX
        (n, 1) motor positions [rad] (motor side referred to the joint).
    dtheta : casadi.SX
        (n, 1) motor velocities [rad/s].
    inverse_dynamics_1 : casadi.Function or callable, optional
        A prebuilt ``pc.inverse_dynamics(robot, order=1)`` or a :func:`bound_inverse_dynamics`
        of order 1 (e.g. with a payload input); built here, without payload, if None.
    disturbance : casadi.SX or casadi.DM, optional
        (n, 1) constant joint torque d [Nm] of ``M q'' + c + g + d = K (theta - q)``;
        None for 0.

    Returns
    -------
    ddq : casadi.SX
        (n, 1) joint acceleration q'' [rad/s^2].
    d3q : casadi.SX
        (n, 1) joint jerk q''' [rad/s^3].
    """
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


def flat_state_function(robot: pc.RobotModel, sea: SEAParameters, payload_input: bool = False,
                        payload_frame: str | None = None) -> ca.Function:
    """The (estimated) state of the elastic-joint robot to the flat state, as a ``casadi.Function``.

    ``(q, dq, theta, dtheta, d[, payload]) -> x`` with the flat state ``x = [q; q'; q''; q''']`` (4n;
    module docstring, :func:`flat_state_expressions`) and a constant disturbance torque d
    (0 for the plain model).

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The serial robot, n joints.
    sea : SEAParameters
        Its actuators (the stiffness K enters).
    payload_input : bool
        Make a rigid payload's 10 inertial parameters the last input ``payload`` (10, 1)
        (:func:`bound_inverse_dynamics`); False: the robot's inertias alone, folded.
    payload_frame : str, optional
        The payload's frame (None: the last link's body frame).

    Returns
    -------
    casadi.Function
        ``mpc_flat_state``: inputs ``q, dq, theta, dtheta`` (the names of
        :data:`MEASUREMENT_NAMES`) and ``d`` [Nm], (n, 1) each, then ``payload`` with
        ``payload_input``; output ``x`` (4n, 1)
        [rad, rad/s, rad/s^2, rad/s^3].

    Raises
    ------
    TypeError
        If ``sea`` is not an :class:`ocp.SEAParameters`.
    ValueError
        If ``sea`` is for another number of joints than ``robot``, or ``payload_frame`` is
        not a frame of it.
    """
    check_sea(robot, sea)
    y = [ca.SX.sym(name, robot.n) for name in MEASUREMENT_NAMES]
    d = ca.SX.sym("d", robot.n)
    p = [ca.SX.sym("payload", 10)] if payload_input else []
    f1 = bound_inverse_dynamics(robot, 1, *p, payload_frame=payload_frame)
    ddq, d3q = flat_state_expressions(robot, sea, *y, inverse_dynamics_1=f1, disturbance=d)
    x = ca.cse(ca.vertcat(y[0], y[1], ddq, d3q))
    return ca.Function("mpc_flat_state", [*y, d, *p], [x],
                       [*MEASUREMENT_NAMES, "d", *(["payload"] if p else [])], ["x"])
