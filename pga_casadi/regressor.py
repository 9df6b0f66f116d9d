"""The regressor of the inverse dynamics and of its time derivatives: tau^(j) = Y^(j) pi.

The body wrench of a link is linear in its 10 inertial parameters ``pi_i`` (Pinocchio's
convention, :mod:`pga_casadi.parameters`): with the body twist ``V = [w; v]`` (gravity trick
included), the momentum ``P = N(pi) V = [m v + w x mc; I w + mc x v]`` (eq. 68, 73) and

    f^(j) = p^(j+1) + sum_m C(j, m) w^(m) x p^(j-m)
    n^(j) = h^(j+1) + sum_m C(j, m) (w^(m) x h^(j-m) + v^(m) x p^(j-m))

(eq. 78-81 in the body frame, differentiated by the Leibniz rule; ``P = [p; h]``). Every later
step of Algorithm 2 (wrench transport, eq. 90-92; torque, eq. 96-98) is linear in the wrench.

* :func:`pga_casadi.inverse_dynamics` with ``parameters=`` runs the recursion with this wrench
  (:func:`pga_casadi.dynamics.newton_euler_linear`) and symbolic parameters (``pi``, a payload,
  gravity, armature as Function inputs).
* :func:`regressor` runs the same O(n) passes on the wrench's coefficients: for each link k the
  6x10 matrices ``F_k^(j) = d f_k^(j) / d pi_k`` (the per-link regressor) are moved down the
  chain column by column with the same wrench transport, and ``Y^(j)[i, k] = A_i * F_{k->i}^(j)``.
  So ``tau^(j) = Y^(j) pi`` exactly (plus ``armature * q^(j+2)`` where the model has armature).
* :func:`base_parameters` (in :mod:`pga_casadi.base_parameters`) reduces ``pi`` to the
  identifiable combinations.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca

from . import algebra
from .dynamics import MAX_ORDER, _check_motion, _constant, _Passes, newton_euler_linear
from .kinematics import INPUT_NAMES, derivative_names
from .model import RobotModel
from .parameters import payload_attachment
from .validation import check_order


def regressor_expressions(
    robot: RobotModel, qd: Sequence, order: int, payload: bool = False, payload_frame: str | None = None
) -> list:
    """Symbolic ``[Y, Y', ..., Y^(order)]``, each n x 10n (n x (10n + 10) with ``payload``: the
    last 10 columns are the payload's parameters in ``payload_frame``), for casadi ``qd``."""
    order = check_order(order, MAX_ORDER)
    n = robot.n
    _check_motion(robot, qd, order)
    attach = payload_attachment(robot, payload_frame) if payload else None
    passes = _Passes(robot, qd, order)
    rec, lines = passes.rec, passes.rec.lines
    unit = ca.SX.sym("pi", 10)
    Y = [ca.SX.zeros(n, 10 * n) for _ in range(order + 1)]
    carried = []  # (column of Y, derivatives 0..order of that column's wrench in the current frame)
    for i in reversed(range(n)):
        f = newton_euler_linear(passes.body_frame(i, unit), passes.Vb[i], order)
        F = [ca.jacobian(fj, unit) for fj in f]  # 6 x 10, independent of pi: f is linear in it
        carried = [(10 * i + c, [Fj[:, c] for Fj in F]) for c in range(10)] + carried
        for column, w in carried:
            for j in range(order + 1):
                Y[j][i, column] = algebra.pairing(lines[i], w[j])
        if i > 0:
            carried = [(column, rec.wrench_to_parent(i, w, passes.q[i])) for column, w in carried]
    if attach is not None:
        i, T = attach
        Y = [ca.horzcat(Yj, ca.mtimes(Yj[:, 10 * i : 10 * i + 10], _constant(T))) for Yj in Y]
    return Y


def regressor(
    robot: RobotModel,
    order: int = 2,
    payload: bool = False,
    payload_frame: str | None = None,
    cse: bool = True,
) -> ca.Function:
    """The regressor of the inverse dynamics and of its time derivatives as a casadi.Function.

    Parameters
    ----------
    robot : RobotModel
    order : int
        highest time derivative of the regressor (order 0: ``Y(q, dq, ddq)``).
    payload : bool
        add 10 columns for a payload's parameters in ``payload_frame`` (default the last
        link's body frame).
    payload_frame : str, optional
        see :func:`pga_casadi.parameters.payload_attachment`; only with ``payload=True``.
    cse : bool
        apply ``casadi.cse`` to the outputs (default True).

    Returns
    -------
    casadi.Function
        inputs ``q, dq, ..., d^(order+2)q`` (n each, as :func:`pga_casadi.inverse_dynamics`);
        outputs ``Y, dY, ddY, d3Y, ...`` (``order + 1`` of them), each n x 10n (+ 10 with the
        payload), columns in the order of ``pi`` (:func:`pga_casadi.parameters.model_parameters`),
        such that ``tau^(j) = Y^(j) [pi; payload] + armature * q^(j+2)``. Gravity is the robot's.

    Raises
    ------
    ValueError
        bad order, unknown frame, ``payload_frame`` without ``payload``.
    """
    order = check_order(order, MAX_ORDER)
    if payload_frame is not None and not payload:
        raise ValueError(f"payload_frame={payload_frame!r} needs payload=True")
    qd = [ca.SX.sym(INPUT_NAMES[j], robot.n) for j in range(order + 3)]
    out = regressor_expressions(robot, qd, order, payload, payload_frame)
    if cse:
        out = ca.cse(out)
    return ca.Function("regressor", qd, out, INPUT_NAMES[: order + 3], derivative_names("Y", order + 1))
