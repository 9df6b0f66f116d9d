"""Müller's POE / spatial-twist algorithm for the high-order inverse dynamics (baseline).

A. Müller, "An O(n)-algorithm for the higher-order kinematics and inverse dynamics of serial
manipulators using spatial representation of twists", IEEE RA-L 6(2), 397-404, 2021: the
algorithm the PGA paper compares against (its Sect. 4). Written independently of the PGA code
(no motor, no bracket from :mod:`pga_casadi.algebra`): 4x4 homogeneous transforms, twists
``V = [w; v]`` (angular velocity; velocity of the body point at the base origin), wrenches
``W = [n; f]`` (moment about the base origin; force), and the 6x6 matrices of screw theory

    Ad_g = [[R, 0], [p^ R, R]],     ad_V = [[w^, 0], [v^, w^]],     ad_V X = [V, X].

Forward (base to tip), all in the spatial (base) frame:

    g_i = g_{i-1} exp(Y_i^ q_i)                      product of exponentials, Y_i the joint screw
    S_i = Ad_{g_{i-1}} Y_i                           current joint screw
    S_i^(l) = sum_m C(l-1, m) [V_{i-1}^(m), S_i^(l-1-m)]          (S_i' = [V_{i-1}, S_i])
    V_i^(l) = V_{i-1}^(l) + sum_m C(l, m) S_i^(m) q_i^(l-m+1)

Backward (tip to base): the spatial inertia ``M_i = Ad_{g_i}^-T M_i^0 Ad_{g_i}^-1`` (``M_i^0`` the
inertia at q = 0 in the base frame) moves with the body, ``M_i' = -ad_{V_i}^T M_i - M_i ad_{V_i}``;
the momentum ``Pi_i = M_i V_i`` gives the Newton-Euler wrench ``W_i = Pi_i' = M_i V_i' -
ad_{V_i}^T Pi_i``. Its derivatives are Müller's recursions written matrix-free: with
``D X = X' - [V, X]`` (the rate seen from the body) and ``u_j = M_i D^j V_i``,

    (u_j)^(l) = (u_{j+1})^(l-1) - sum_m C(l-1, m) ad_{V^(m)}^T (u_j)^(l-1-m),   Pi = u_0,

which is ``M_i^(r)`` of the Leibniz rule applied to vectors (never forming a 6x6 product). Then

    W_i^(k) = Pi_i^(k+1) + W_{i+1}^(k),     tau_i^(k) = sum_m C(k, m) S_i^(m)T W_i^(k-m).

Gravity is the base acceleration ``V_0' = [0; -g]``, as in the RNEA.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from math import comb

import casadi as ca
import numpy as np

from ..dynamics import MAX_ORDER
from ..kinematics import INPUT_NAMES, derivative_names
from ..validation import check_order
from .rnea import _joint_axis  # the same reading of Pinocchio joint types

# --- screw theory on casadi 3-vectors -------------------------------------------------------


def _hat(w) -> ca.SX:
    """3x3 skew matrix ``w^`` with ``w^ x = w x x``."""
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0)
    )


def ad(V, X):
    """Lie bracket ``[V, X] = ad_V X = [w x x; w x y + v x x]`` of twists ``V = [w; v]``,
    ``X = [x; y]`` (the 6x6 ``ad_V`` applied without forming it: 18 multiplications)."""
    w, v, x, y = V[0:3], V[3:6], X[0:3], X[3:6]
    return ca.vertcat(ca.cross(w, x), ca.cross(w, y) + ca.cross(v, x))


def ad_dual(V, W):
    """``ad_V^T W`` for a twist ``V = [w; v]`` and a wrench ``W = [n; f]``:
    ``[-(w x n) - (v x f); -(w x f)]`` (the coadjoint action with a sign; 18 multiplications)."""
    w, v, n, f = V[0:3], V[3:6], W[0:3], W[3:6]
    return ca.vertcat(-ca.cross(w, n) - ca.cross(v, f), -ca.cross(w, f))


def adjoint(R, p, X):
    """``Ad_g X = [R x; R y + p x (R x)]`` for ``g = (R, p)`` and a twist ``X = [x; y]``."""
    Rx = ca.mtimes(R, X[0:3])
    return ca.vertcat(Rx, ca.mtimes(R, X[3:6]) + ca.cross(p, Rx))


def screw_exponential(screw, q, prismatic: bool):
    """``exp(Y^ q)`` of a unit joint screw ``Y = [w; v]`` as ``(R, p)``.

    Revolute (``|w| = 1``, zero pitch, axis through ``r = w x v``): Rodrigues'
    ``R = I + sin q w^ + (1 - cos q) w^2`` and ``p = (I - R) r``. Prismatic (``w = 0``,
    ``|v| = 1``): ``R = I``, ``p = v q``. ``screw`` is numeric (then ``w^``, ``w^2`` and ``r``
    are constants) or a casadi 6-vector.
    """
    Y = _const(screw)
    w, v = Y[0:3], Y[3:6]
    if prismatic:
        return ca.DM.eye(3), v * q
    K = _hat(w)
    R = ca.DM.eye(3) + ca.sin(q) * K + (1 - ca.cos(q)) * ca.mtimes(K, K)
    r = ca.cross(w, v)
    return R, r - ca.mtimes(R, r)


def _const(x):
    """Model data as casadi: numeric arrays become DM (folded by CasADi), SX stays symbolic."""
    return x if isinstance(x, (ca.SX, ca.MX)) else ca.DM(np.asarray(x, dtype=float))


def _hat_np(w) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def spatial_inertia(mass, com, inertia_com):
    """6x6 inertia ``M`` with ``[n; f] = M [w; v]`` of a body of mass ``m``, centre of mass
    ``c`` and inertia ``I_c`` about it (all in the frame the twist is written in):
    ``M = [[I_c + m c^ c^T, m c^], [m c^T, m I]]`` (casadi or numpy entries)."""
    C = _hat(com)
    mass = _const(mass) if not isinstance(mass, (int, float)) else mass
    return ca.vertcat(
        ca.horzcat(inertia_com + mass * ca.mtimes(C, C.T), mass * C),
        ca.horzcat(mass * C.T, mass * ca.DM.eye(3)),
    )


# --- the chain ------------------------------------------------------------------------------


@dataclass
class ScrewChain:
    """A serial chain in POE data: everything in the base frame at ``q = 0``.

    ``screws`` (n, 6): joint screws ``Y_i = [w; v]``; ``kinds``: "revolute"/"prismatic";
    ``masses`` (n,), ``coms`` (n, 3), ``inertias`` (n, 3, 3): each link's mass, centre of mass
    and inertia about the centre of mass at ``q = 0``; ``gravity`` (3,).
    """

    screws: np.ndarray
    kinds: list
    masses: np.ndarray
    coms: np.ndarray
    inertias: np.ndarray
    gravity: np.ndarray

    @property
    def n(self) -> int:
        return len(self.kinds)

    @classmethod
    def from_pinocchio(cls, model, gravity=None) -> ScrewChain:
        """From a ``pinocchio.Model`` of a serial chain with one coordinate per joint (revolute
        or prismatic, any axis); the zero configuration is q = 0 (angle 0 for continuous
        joints)."""
        screws, kinds, masses, coms, inertias = [], [], [], [], []
        R0, p0 = np.eye(3), np.zeros(3)
        for j in range(1, model.njoints):
            if model.parents[j] != j - 1:
                raise ValueError(f"joint '{model.names[j]}' does not hang from the previous one")
            if model.joints[j].nv != 1:
                raise ValueError(f"joint '{model.names[j]}' has {model.joints[j].nv} dofs; need 1")
            kind, axis = _joint_axis(model.joints[j])
            M = model.jointPlacements[j]
            p0 = p0 + R0 @ np.asarray(M.translation)
            R0 = R0 @ np.asarray(M.rotation)
            u = R0 @ axis
            screws.append(np.concatenate([u, np.cross(p0, u)]) if kind == "revolute"
                          else np.concatenate([np.zeros(3), u]))
            kinds.append(kind)
            inertia = model.inertias[j]
            masses.append(inertia.mass)
            coms.append(p0 + R0 @ np.asarray(inertia.lever))
            inertias.append(R0 @ np.asarray(inertia.inertia) @ R0.T)
        g = np.asarray(model.gravity.linear if gravity is None else gravity, dtype=float)
        return cls(np.array(screws), kinds, np.array(masses), np.array(coms),
                   np.array(inertias), g)

    @classmethod
    def from_robot_model(cls, robot) -> ScrewChain:
        """From a :class:`pga_casadi.RobotModel`'s numeric data: its joint lines are the joint
        screws (``[d; r x d]``), and its home motors and general inertias (eq. 68 layout
        ``[[m c^T, m I], [J_O, m c^]]`` in the body frame) give each link's mass, centre of mass
        and inertia at q = 0 in the base frame."""
        masses, coms, inertias = [], [], []
        for i in range(robot.n):
            R, t = _motor_to_transform(robot.home_motors[i])
            N = np.asarray(robot.inertias[i])
            m = N[0, 3]
            c = np.array([N[5, 4], N[3, 5], N[4, 3]]) / m if m > 0 else np.zeros(3)  # m c^ block
            J_O = N[3:, :3]
            Ic = J_O - m * _hat_np(c).T @ _hat_np(c)
            masses.append(m)
            coms.append(R @ c + t)
            inertias.append(R @ Ic @ R.T)
        return cls(np.array(robot.lines, dtype=float), list(robot.joint_types),
                   np.array(masses), np.array(coms), np.array(inertias),
                   np.asarray(robot.gravity, dtype=float))


def _motor_to_transform(motor):
    """(R, t) of the rigid motion stored as an 8-vector motor ``[s, a, b, p]`` in the project's
    convention (docs/theory.md, "Storage and signs"): R the rotation of the unit quaternion (s, a),
    ``t = 2 (s b + p a + a x b)``."""
    m = np.asarray(motor, dtype=float)
    s, a, b, p = m[0], m[1:4], m[4:7], m[7]
    R = (s * s - a @ a) * np.eye(3) + 2 * np.outer(a, a) + 2 * s * _hat_np(a)
    return R, 2 * (s * b + p * a + np.cross(a, b))


def _as_chain(model) -> ScrewChain:
    if isinstance(model, ScrewChain):
        return model
    if hasattr(model, "jointPlacements"):
        return ScrewChain.from_pinocchio(model)
    if hasattr(model, "home_motors"):
        return ScrewChain.from_robot_model(model)
    raise ValueError(
        f"model must be a pinocchio.Model, RobotModel or ScrewChain, got {type(model).__name__}"
    )


# --- the algorithm --------------------------------------------------------------------------


def _body_rates(x: Sequence, V: Sequence, count: int) -> list:
    """``[D^0 x, ..., D^count x]`` with ``D X = X' - [V, X]``, from the derivatives of the
    spatial twist ``x[0..count]`` and of the body twist ``V[0..count-1]``:
    ``(D^r x)^(l) = (D^(r-1) x)^(l+1) - sum_m C(l, m) [V^(m), (D^(r-1) x)^(l-m)]``."""
    rows, out = list(x[: count + 1]), [x[0]]
    for r in range(1, count + 1):
        rows = [rows[l + 1] - sum(comb(l, m) * ad(V[m], rows[l - m]) for m in range(l + 1))
                for l in range(count - r + 1)]
        out.append(rows[0])
    return out


def _momentum_derivatives(u: Sequence, V: Sequence, count: int) -> list:
    """``[Pi, Pi', ..., Pi^(count)]`` from ``u_j = M D^j V`` (j = 0..count):
    ``(u_j)' = u_{j+1} - ad_V^T u_j``, differentiated by the Leibniz rule."""
    # table[j][l] = (u_j)^(l); only j + l <= count is needed
    table = [[u[j]] for j in range(count + 1)]
    for l in range(1, count + 1):
        for j in range(count + 1 - l):
            table[j].append(table[j + 1][l - 1] - sum(
                comb(l - 1, m) * ad_dual(V[m], table[j][l - 1 - m]) for m in range(l)))
    return table[0]


def poe_forward(model, qd: Sequence, order: int) -> tuple:
    """The forward pass to twist derivative ``order``: per link ``S_i^(0..order)``,
    ``V_i^(0..order)`` (spatial, gravity as base acceleration) and the spatial inertia
    ``M_i`` (6x6). ``qd[j]`` (j = 0..order+1) are q and its derivatives."""
    chain = _as_chain(model)
    zero = ca.DM.zeros(6, 1)
    V_prev = [zero] * (order + 1)
    if order >= 1:
        V_prev[1] = ca.vertcat(ca.DM.zeros(3, 1), -_const(chain.gravity))  # gravity trick
    R, p = ca.DM.eye(3), ca.DM.zeros(3, 1)
    S_all, V_all, M_all = [], [], []
    for i in range(chain.n):
        q = [qd[j][i] for j in range(order + 2)]
        S = [adjoint(R, p, _const(chain.screws[i]))]
        for l in range(1, order + 1):
            S.append(sum(comb(l - 1, m) * ad(V_prev[m], S[l - 1 - m]) for m in range(l)))
        V = [V_prev[l] + sum(comb(l, m) * S[m] * q[l - m + 1] for m in range(l + 1))
             for l in range(order + 1)]
        Re, pe = screw_exponential(chain.screws[i], q[0], chain.kinds[i] == "prismatic")
        R, p = ca.mtimes(R, Re), p + ca.mtimes(R, pe)  # g_i = g_{i-1} exp(Y_i q_i)
        # spatial inertia of link i: centre of mass and inertia carried by g_i
        com = ca.mtimes(R, _const(chain.coms[i])) + p
        Ic = ca.mtimes(ca.mtimes(R, _const(chain.inertias[i])), R.T)
        M_all.append(spatial_inertia(_const(chain.masses[i]), com, Ic))
        S_all.append(S)
        V_all.append(V)
        V_prev = V
    return S_all, V_all, M_all


def poe_momenta(V: Sequence, M, count: int) -> list:
    """``[Pi, Pi', ..., Pi^(count)]`` of one link, ``Pi = M V``, from its twist derivatives
    ``V[0..count]`` and spatial inertia ``M``; ``W = Pi'`` is its Newton-Euler wrench."""
    # D V = V' - [V, V] = V': start the body rates from V' ([V, V] = 0 exactly, which the
    # expression graph would not see)
    u = [ca.mtimes(M, x) for x in [V[0]] + _body_rates(V[1:], V, count - 1)]
    return _momentum_derivatives(u, V, count)


def poe_inverse_dynamics_expressions(model, qd: Sequence, order: int = 2) -> list:
    """Symbolic ``[tau, tau', ..., tau^(order)]`` by Müller's spatial algorithm (module
    docstring) for ``qd[0..order+2]`` (q and its derivatives, casadi n-vectors)."""
    chain = _as_chain(model)
    if len(qd) != order + 3:
        raise ValueError(f"order {order} needs q and {order + 2} derivatives, got {len(qd)}")
    K = order + 1  # twists are needed to derivative order + 1
    S_all, V_all, M_all = poe_forward(chain, qd, K)
    tau = [[None] * chain.n for _ in range(order + 1)]
    W_next = [ca.DM.zeros(6, 1)] * (order + 1)
    for i in reversed(range(chain.n)):
        Pi = poe_momenta(V_all[i], M_all[i], K)
        W = [Pi[k + 1] + W_next[k] for k in range(order + 1)]
        for k in range(order + 1):
            tau[k][i] = sum(comb(k, m) * ca.dot(S_all[i][m], W[k - m]) for m in range(k + 1))
        W_next = W
    return [ca.vertcat(*t) for t in tau]


def poe_inverse_dynamics(model, order: int = 2, cse: bool = True) -> ca.Function:
    """tau and its first ``order`` time derivatives by Müller's POE algorithm, as a
    ``casadi.Function`` with the signature of :func:`pga_casadi.inverse_dynamics`
    (inputs ``q, dq, ..., d^(order+2)q``, outputs ``tau, dtau, ...``).

    ``model``: a ``pinocchio.Model`` (serial chain, one coordinate per joint), a
    :class:`pga_casadi.RobotModel` or a :class:`ScrewChain`.
    """
    order = check_order(order, MAX_ORDER)
    chain = _as_chain(model)
    qd = [ca.SX.sym(INPUT_NAMES[j], chain.n) for j in range(order + 3)]
    out = poe_inverse_dynamics_expressions(chain, qd, order)
    if cse:
        out = ca.cse(out)
    return ca.Function("poe_inverse_dynamics", qd, out, INPUT_NAMES[: order + 3],
                       derivative_names("tau", order + 1))
