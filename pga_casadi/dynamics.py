"""High-order inverse dynamics: tau and its time derivatives by O(n) recursions (Algorithm 2).

Two exact formulations of the same map, both closed-form recursions of Lie brackets and
sandwiches generalised to any derivative order by the Leibniz rule (``kinematics.transport``):

``"local"`` (default)
    Every quantity is kept in the body frame of its link (as Featherstone's and Pinocchio's
    RNEA do), so the frame change from link i-1 to link i is a constant motor followed by the
    joint motor ``exp(-q_i/2 A_i)`` about the constant body-frame joint line ``A_i``: its
    sandwiches and brackets touch the few non-zero entries of ``A_i`` only, and the constant
    parts fold. Forward: ``V_i^b = T_i(V_{i-1}^b) + q_i' A_i`` with derivatives by
    ``transport_images`` (rate ``q_i' A_i`` on the child side); backward: body Newton-Euler
    ``f^b = N^b V^b' + [N^b V^b, V^b]`` (eq. 73-81 moved to the body frame) differentiated by
    Leibniz, ``w_i = f_i + T_{i+1}^{-1}(w_{i+1})`` and ``tau_i = A_i * w_i`` (eq. 95, 96).
    The derivation is in ``docs/theory.md``.

``"paper"``
    The paper's Algorithms 1 and 2 as written: Algorithm 1 in the base frame, each link's
    twists moved to its body frame (eq. 74-77), momenta there (eq. 78-80), their derivatives
    moved back to the base frame (eq. 81-83), wrenches summed in the base frame (eq. 90-92) and
    ``tau^(j) = sum C(j,m) L_i^(m) * w_i^(j-m)`` (eq. 96-98).

Gravity is a base acceleration ``[0; -g]`` (the standard RNEA trick): the recursions then
describe the motion seen from a frame falling freely, which by Galilean invariance has the same
joint torques and the same time derivatives of them.
"""

from __future__ import annotations

from math import comb
from typing import Sequence

import casadi as ca
import numpy as np

from . import algebra
from .kinematics import (
    INPUT_NAMES,
    derivative_names,
    forward_recursion,
    joint_twist,
    transport,
    transport_images,
)
from .model import RobotModel, mass_properties, snap
from .parameters import (
    PARAMETER_INPUTS,
    model_parameters,
    parse_parameters,
    payload_attachment,
    realignment,
    split_parameters,
)
from .validation import check_order

FORMULATIONS = ("local", "paper")
#: Largest derivative order of tau: the inputs are q and its first MAX_ORDER + 2 derivatives.
MAX_ORDER = len(INPUT_NAMES) - 3


def _adjoint(motor) -> ca.DM:
    """Numeric 6x6 matrix of ``X -> M~ X M`` (sparse, for CasADi to skip the zeros)."""
    cols = [np.array(algebra.sandwich(motor, e)).reshape(6) for e in np.eye(6)]
    # zeros of rounding only (model.snap): a 2e-13 residue of rpy = 3.14159265359 is real
    return ca.sparsify(ca.DM(snap(np.column_stack(cols))))


def newton_euler(inertia: np.ndarray, Vb: Sequence, order: int) -> list:
    """Body wrench ``f^b = N V' + [N V, V]`` (eq. 73, 78-81 in the body frame) and its time
    derivatives 0..order by the Leibniz rule.

    ``Vb[m]`` is the m-th time derivative of the body twist ``[w; v]`` (m = 0..order+1), the
    gravity trick's base acceleration included. The bracket is evaluated at the centre of mass
    ``c``: there the momentum is ``P_c = [m u; I_c w]`` with ``u = v + w x c`` the velocity of
    the centre of mass, and the part ``u x m u`` of ``[P_c, V_c]`` vanishes (at every order:
    ``sum_m C(j, m) u^(m) x u^(j-m) = 0`` by antisymmetry). So, exactly,

        f^(j) = m (u^(j+1) + sum_m C(j, m) w^(m) x u^(j-m))
        n^(j) = I_c w^(j+1) + sum_m C(j, m) w^(m) x (I_c w^(j-m)) + c x f^(j)

    (Newton's and Euler's equations), a fifth fewer operations than ``N V`` and the full
    6-vector bracket.
    """
    mass, com, I_c = mass_properties(inertia)
    w = [V[0:3] for V in Vb]
    u = [V[3:6] + ca.cross(wj, ca.DM(com)) for V, wj in zip(Vb, w)]  # velocity of the centre of mass
    h = [ca.mtimes(ca.DM(I_c), wj) for wj in w]  # angular momentum about the centre of mass
    out = []
    for j in range(order + 1):
        f = mass * (u[j + 1] + sum(comb(j, m) * ca.cross(w[m], u[j - m]) for m in range(j + 1)))
        n = h[j + 1] + sum(comb(j, m) * ca.cross(w[m], h[j - m]) for m in range(j + 1))
        out.append(ca.vertcat(f, n + ca.cross(ca.DM(com), f)))
    return out


def _base_acceleration(robot: RobotModel) -> np.ndarray:
    return np.concatenate([np.zeros(3), -robot.gravity])


class _BodyFrameRecursion:
    """The ``"local"`` formulation, one link at a time (see the module docstring).

    ``forward(i, V_prev, q)`` maps the body twist derivatives of link i-1 (``None`` at the base)
    and joint i's derivatives ``q[0..order+2]`` to those of link i; ``backward(i, Vb, child, q)``
    maps link i's twists and the wrench derivatives ``child`` it receives from link i+1
    (``None`` at the tip, already in link i's frame) to ``tau_i, ..., tau_i^(order)`` and the
    wrench derivatives link i passes to link i-1 (``None`` at the base).
    """

    def __init__(self, robot: RobotModel, order: int, trace: list | None = None):
        self.trace = trace  # if a list: (Vb, f) of every link's Newton-Euler step is appended
        self.robot = robot.with_axis_aligned_body_frames()
        self.order, self.K = order, order + 1
        self.A = self.robot.body_lines()
        C = self.robot.parent_motors()
        self.to_child = [_adjoint(algebra.reverse(c)) for c in C]  # X -> C X C~
        self.to_parent = [_adjoint(c) for c in C]  # X -> C~ X C
        self.lines = [ca.DM(a) for a in self.A]

    def base(self) -> list:
        V = [ca.DM.zeros(6, 1)] * (self.K + 1)
        V[1] = ca.DM(_base_acceleration(self.robot))
        return V

    def forward(self, i: int, V_prev, q: Sequence) -> list:
        K, A = self.K, self.A[i]
        V_prev = self.base() if V_prev is None else V_prev
        # exp(-q/2 A) as the reverse of exp(q/2 A): the backward pass reuses its sin and cos
        rotate = algebra.reverse(algebra.joint_motor(q[0], A, self.robot.is_prismatic(i)))
        images = [algebra.sandwich(rotate, ca.mtimes(self.to_child[i], x)) for x in V_prev]
        U = transport_images(images, joint_twist(q, A, K), K)  # parent twist, child frame
        return [U[r] + q[r + 1] * self.lines[i] for r in range(K + 1)]

    def backward(self, i: int, Vb: Sequence, child, q: Sequence, wrench=None):
        """``wrench`` (derivatives 0..order of link i's body wrench) replaces the Newton-Euler
        wrench of its constant inertia, e.g. one linear in symbolic inertial parameters."""
        order = self.order
        f = newton_euler(self.robot.inertias[i], Vb, order) if wrench is None else wrench
        if self.trace is not None:
            self.trace.append((list(Vb), list(f)))
        w = f if child is None else [f[j] + child[j] for j in range(order + 1)]
        tau = [algebra.pairing(self.lines[i], w[j]) for j in range(order + 1)]
        return tau, (None if i == 0 else self.wrench_to_parent(i, w, q))

    def wrench_to_parent(self, i: int, w: Sequence, q: Sequence) -> list:
        """Derivatives 0..order of a wrench of link i's frame, written in link i-1's frame
        (``transport`` through joint i's motion, then the joint motor and the constant motor)."""
        order, A = self.order, self.A[i]
        D = transport(w, joint_twist(q, -A, order), order)
        rotate = algebra.joint_motor(q[0], A, self.robot.is_prismatic(i))
        return [ca.mtimes(self.to_parent[i], algebra.sandwich(rotate, D[r])) for r in range(order + 1)]


def _local(robot: RobotModel, qd: Sequence, order: int, trace: list | None = None) -> list:
    rec = _BodyFrameRecursion(robot, order, trace)
    n = robot.n
    q = [[qd[j][i] for j in range(order + 3)] for i in range(n)]
    Vb, V = [], None
    for i in range(n):
        V = rec.forward(i, V, q[i])
        Vb.append(V)
    tau, child = [None] * n, None
    for i in reversed(range(n)):
        tau[i], child = rec.backward(i, Vb[i], child, q[i])
    return [ca.vertcat(*[tau[i][j] for i in range(n)]) for j in range(order + 1)]


def _split(x, count: int) -> list:
    return [x[6 * r : 6 * r + 6] for r in range(count)]


def _local_split(robot: RobotModel, qd: Sequence, order: int, cse: bool) -> list:
    """The same recursion with each link's forward and backward step a separate SX Function,
    called from an MX graph: the generated C is 2n small functions instead of one large one,
    so compilers need time linear in n (see docs/export-to-c.md)."""
    rec = _BodyFrameRecursion(robot, order)
    n, K = robot.n, order + 1
    simplify = ca.cse if cse else (lambda x: x)
    q = [ca.vertcat(*[qd[j][i] for j in range(order + 3)]) for i in range(n)]
    Vb, V = [], None
    for i in range(n):
        qs = ca.SX.sym("q", order + 3)
        Vs = None if i == 0 else ca.SX.sym("V_prev", 6 * (K + 1))
        out = ca.vertcat(*rec.forward(i, None if Vs is None else _split(Vs, K + 1), ca.vertsplit(qs)))
        inputs = [qs] if Vs is None else [Vs, qs]
        step = ca.Function(f"forward_{i + 1}", inputs, [simplify(out)])
        V = step(q[i]) if Vs is None else step(V, q[i])
        Vb.append(V)
    tau, child = [None] * n, None
    for i in reversed(range(n)):
        qs, Vs = ca.SX.sym("q", order + 3), ca.SX.sym("Vb", 6 * (K + 1))
        cs = None if child is None else ca.SX.sym("child", 6 * (order + 1))
        t, c = rec.backward(i, _split(Vs, K + 1), None if cs is None else _split(cs, order + 1),
                            ca.vertsplit(qs))
        outputs = [ca.vertcat(*t)] + ([] if c is None else [ca.vertcat(*c)])
        inputs = [Vs, qs] + ([] if cs is None else [cs])
        step = ca.Function(f"backward_{i + 1}", inputs, [simplify(x) for x in outputs])
        res = step.call([Vb[i], q[i]] + ([] if child is None else [child]))
        tau[i], child = res[0], (res[1] if len(res) > 1 else None)
    return [ca.vertcat(*[tau[i][j] for i in range(n)]) for j in range(order + 1)]


def _paper(robot: RobotModel, qd: Sequence, order: int, trace: list | None = None) -> list:
    n, K = robot.n, order + 1
    _, body_motors, lines, twists = forward_recursion(robot, qd, K, _base_acceleration(robot))
    N = robot.inertias
    tau = [[None] * n for _ in range(order + 1)]
    w_next = [ca.DM.zeros(6, 1)] * (order + 1)
    for i in reversed(range(n)):
        MN, V = body_motors[i], twists[i]
        to_body = algebra.reverse(MN)  # X^b = M^N X M^N~ (eq. 74)
        Vb = [algebra.sandwich(to_body, D) for D in transport(V, V, K)]  # eq. 74-77
        fb = newton_euler(N[i], Vb, order)
        if trace is not None:
            trace.append((list(Vb), list(fb)))
        f = [algebra.sandwich(MN, D) for D in transport(fb, [-x for x in Vb], order)]  # eq. 81-83
        w = [f[j] + w_next[j] for j in range(order + 1)]  # eq. 90-92
        for j in range(order + 1):  # eq. 96-98
            tau[j][i] = sum(comb(j, m) * algebra.pairing(lines[i][m], w[j - m]) for m in range(j + 1))
        w_next = w
    return [ca.vertcat(*t) for t in tau]


def _check(robot: RobotModel, qd: Sequence, order, formulation: str) -> int:
    order = check_order(order, MAX_ORDER)
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    if len(qd) != order + 3:
        raise ValueError(f"order {order} needs q and {order + 2} derivatives, got {len(qd)} inputs")
    for j, x in enumerate(qd):
        if x.numel() != robot.n:
            raise ValueError(f"{INPUT_NAMES[j]} must have {robot.n} entries, got shape {x.shape}")
    return order


def _with_armature(robot: RobotModel, qd: Sequence, tau: list) -> list:
    if np.any(robot.armature):  # rotor inertia of rigid drives, as pin.rnea adds it
        tau = [t + ca.DM(robot.armature) * qd[j + 2] for j, t in enumerate(tau)]
    return tau


def inverse_dynamics_expressions(
    robot: RobotModel, qd: Sequence, order: int = 2, formulation: str = "local"
) -> list:
    """Symbolic ``[tau, tau', ..., tau^(order)]`` for given derivatives of q.

    Parameters
    ----------
    robot : RobotModel
        The serial robot.
    qd : sequence of casadi.SX or casadi.MX
        ``[q, q', ..., q^(order+2)]``, each an (n, 1) column (rad, rad/s, ... or m, m/s, ...).
    order : int
        Highest time derivative of tau, ``0 .. MAX_ORDER``.
    formulation : str
        ``"local"`` or ``"paper"``, as :func:`inverse_dynamics`.

    Returns
    -------
    list of casadi.SX or casadi.MX
        ``order + 1`` columns (n, 1): tau and its time derivatives (N m or N, per s^k).

    Raises
    ------
    ValueError
        A bad order or formulation, or ``qd`` not ``order + 3`` columns of n entries.
    """
    order = _check(robot, qd, order, formulation)
    build = _local if formulation == "local" else _paper
    return _with_armature(robot, qd, build(robot, qd, order))


def inverse_dynamics_phases(
    robot: RobotModel, qd: Sequence, order: int = 2, formulation: str = "local"
) -> dict:
    """The recursion's intermediate results, phase by phase, as symbolic expressions.

    Counting the operations of the cumulative Functions (twists; + wrenches; + tau) splits the
    algorithm into forward pass, Newton-Euler and backward pass (``benchmarks/opcount.py``).

    Parameters
    ----------
    robot : RobotModel
        The serial robot.
    qd : sequence of casadi.SX or casadi.MX
        ``[q, q', ..., q^(order+2)]``, each an (n, 1) column.
    order : int
        Highest time derivative of tau.
    formulation : str
        ``"local"`` or ``"paper"``, as :func:`inverse_dynamics`.

    Returns
    -------
    dict
        ``"twists"``: per link (base to tip), the body twists ``V^b, V^b', ..., V^b(order+1)``
        (6-vectors) that enter its Newton-Euler step (the end of the forward pass, gravity
        included); ``"wrenches"``: per link, its body Newton-Euler wrenches
        ``f^b, ..., f^b(order)`` (:func:`newton_euler`); ``"tau"``: ``[tau, ..., tau^(order)]``
        as :func:`inverse_dynamics_expressions` gives them.

    Raises
    ------
    ValueError
        As :func:`inverse_dynamics_expressions`.
    """
    order = _check(robot, qd, order, formulation)
    trace: list = []
    build = _local if formulation == "local" else _paper
    tau = _with_armature(robot, qd, build(robot, qd, order, trace))
    trace = trace[::-1]  # the backward pass visits the tip first
    return {"twists": [V for V, _ in trace], "wrenches": [f for _, f in trace], "tau": tau}


# --- linear in the inertial parameters: tau with pi, a payload, gravity, armature as inputs ---


def newton_euler_linear(pi, Vb: Sequence, order: int) -> list:
    """Body wrench ``[f; n]`` (moment about the body origin) and its time derivatives 0..order
    from the 10 inertial parameters ``pi`` (casadi column, any type) and the body twist
    derivatives ``Vb[0..order+1]``; linear in ``pi`` (see the module docstring)."""
    m, mc, I = split_parameters(pi)
    mc = ca.vertcat(*mc)
    I = ca.vertcat(*[ca.horzcat(*row) for row in I])
    w = [V[0:3] for V in Vb]
    v = [V[3:6] for V in Vb]
    p = [m * vj + ca.cross(wj, mc) for wj, vj in zip(w, v)]
    h = [ca.mtimes(I, wj) + ca.cross(mc, vj) for wj, vj in zip(w, v)]
    out = []
    for j in range(order + 1):
        f = p[j + 1] + sum(comb(j, k) * ca.cross(w[k], p[j - k]) for k in range(j + 1))
        n = h[j + 1] + sum(
            comb(j, k) * (ca.cross(w[k], h[j - k]) + ca.cross(v[k], p[j - k])) for k in range(j + 1)
        )
        out.append(ca.vertcat(f, n))
    return out


def _constant(T) -> ca.DM:
    return ca.sparsify(ca.DM(T))


class _Passes:
    """The forward pass of the body-frame recursion, shared by tau and the regressor."""

    def __init__(self, robot: RobotModel, qd: Sequence, order: int, gravity=None):
        self.rec = _BodyFrameRecursion(robot, order)
        self.realign = realignment(robot, self.rec.robot)
        self.order, n = order, robot.n
        self.q = [[qd[j][i] for j in range(order + 3)] for i in range(n)]
        V = self.rec.base()
        if gravity is not None:
            V[1] = ca.vertcat(ca.DM.zeros(3, 1), -gravity)
        self.Vb = []
        for i in range(n):
            V = self.rec.forward(i, V, self.q[i])
            self.Vb.append(V)

    def body_frame(self, i: int, pi):
        """Parameters of link i given in the robot's body frame, in the recursion's frame."""
        T = self.realign[i]
        return pi if T is None else ca.mtimes(_constant(T), pi)


def _check_motion(robot: RobotModel, qd: Sequence, order: int) -> None:
    if len(qd) != order + 3:
        raise ValueError(f"order {order} needs q and {order + 2} derivatives, got {len(qd)} inputs")
    for j, x in enumerate(qd):
        if x.numel() != robot.n:
            raise ValueError(f"{INPUT_NAMES[j]} must have {robot.n} entries, got shape {x.shape}")


def _check_symbol(x, size: int, name: str) -> None:
    if x is not None and x.numel() != size:
        raise ValueError(f"{name} must have {size} entries, got shape {x.shape}")


def parameterised_expressions(
    robot: RobotModel,
    qd: Sequence,
    order: int,
    pi=None,
    payload=None,
    payload_frame: str | None = None,
    gravity=None,
    armature=None,
) -> list:
    """Symbolic ``[tau, ..., tau^(order)]`` with any of ``pi`` (10n), ``payload`` (10, in
    ``payload_frame``), ``gravity`` (3) and ``armature`` (n) given as casadi columns; those
    left ``None`` are the robot's constants (folded as in :func:`pga_casadi.inverse_dynamics`).

    Raises ``ValueError`` naming the argument of the wrong size or the unknown frame.
    """
    order = check_order(order, MAX_ORDER)
    n = robot.n
    _check_motion(robot, qd, order)
    for x, size, name in ((pi, 10 * n, "pi"), (payload, 10, "payload"), (gravity, 3, "gravity"),
                          (armature, n, "armature")):
        _check_symbol(x, size, name)
    attach = payload_attachment(robot, payload_frame) if payload is not None else None
    passes = _Passes(robot, qd, order, gravity)
    own = model_parameters(robot)
    tau, child = [None] * n, None
    for i in reversed(range(n)):
        carries = attach is not None and attach[0] == i
        wrench = None
        if pi is not None or carries:
            pi_i = pi[10 * i : 10 * i + 10] if pi is not None else ca.DM(own[10 * i : 10 * i + 10])
            if carries:
                pi_i = pi_i + ca.mtimes(_constant(attach[1]), payload)
            wrench = newton_euler_linear(passes.body_frame(i, pi_i), passes.Vb[i], order)
        tau[i], child = passes.rec.backward(i, passes.Vb[i], child, passes.q[i], wrench)
    out = [ca.vertcat(*[tau[i][j] for i in range(n)]) for j in range(order + 1)]
    if armature is None:
        return _with_armature(robot, qd, out)
    return [t + armature * qd[j + 2] for j, t in enumerate(out)]


def parameterised_inverse_dynamics(
    robot: RobotModel,
    order: int = 2,
    parameters=("inertia",),
    payload_frame: str | None = None,
    formulation: str = "local",
    cse: bool = True,
    split: bool = False,
) -> ca.Function:
    """``inverse_dynamics(robot, order, parameters=...)``: tau, ..., tau^(order) with the
    selected quantities as inputs after the motion inputs.

    Parameters
    ----------
    robot : RobotModel
    order : int
        highest derivative of tau.
    parameters : str or sequence of str
        any of ``"inertia"`` (input ``pi``, 10n: link i's parameters in its body frame,
        Pinocchio's order m, mc, I_origin), ``"payload"`` (input ``payload``, 10, in
        ``payload_frame``), ``"gravity"`` (input ``gravity``, 3 [m/s^2], base frame),
        ``"armature"`` (input ``armature``, n [kg m^2 or kg]). Inputs appear in this order,
        whatever the order given. Empty or ``None``: the folded Function.
    payload_frame : str, optional
        frame of the payload (a frame of the Pinocchio model, e.g. ``"panda_link8"``, or a
        joint name); default the last link's body frame. Only with ``"payload"``.

    Returns
    -------
    casadi.Function
        inputs ``q, dq, ..., d^(order+2)q`` then ``pi, payload, gravity, armature`` (those
        selected); outputs ``tau, dtau, ...`` (n each).

    Raises
    ------
    ValueError
        unknown parameter name, ``payload_frame`` without ``"payload"``, an unknown frame,
        ``split=True`` or the ``"paper"`` formulation (not parameterised).
    """
    order = check_order(order, MAX_ORDER)
    selection = parse_parameters(parameters)
    if payload_frame is not None and "payload" not in selection:
        raise ValueError(f"payload_frame={payload_frame!r} needs 'payload' in parameters, got {selection}")
    if not selection:
        return inverse_dynamics(robot, order, formulation=formulation, cse=cse, split=split)
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    if formulation != "local" or split:
        raise ValueError("parameters need formulation='local' and split=False")
    if "payload" in selection:
        payload_attachment(robot, payload_frame)  # unknown frame: fail before building
    n = robot.n
    sizes = {"inertia": 10 * n, "payload": 10, "gravity": 3, "armature": n}
    qd = [ca.SX.sym(INPUT_NAMES[j], n) for j in range(order + 3)]
    symbols = {p: ca.SX.sym(PARAMETER_INPUTS[p], sizes[p]) for p in selection}
    out = parameterised_expressions(
        robot, qd, order, pi=symbols.get("inertia"), payload=symbols.get("payload"),
        payload_frame=payload_frame, gravity=symbols.get("gravity"), armature=symbols.get("armature"),
    )
    if cse:
        out = ca.cse(out)
    names_in = INPUT_NAMES[: order + 3] + [PARAMETER_INPUTS[p] for p in selection]
    return ca.Function("inverse_dynamics", qd + [symbols[p] for p in selection], out, names_in,
                       derivative_names("tau", order + 1))


def inverse_dynamics(
    robot: RobotModel,
    order: int = 2,
    formulation: str = "local",
    cse: bool = True,
    split: bool = False,
    parameters=None,
    payload_frame: str | None = None,
) -> ca.Function:
    """The inverse dynamics and its first ``order`` time derivatives as a ``casadi.Function``.

    Inputs ``q, dq, ddq, d3q, ...`` (q and its first ``order + 2`` time derivatives), outputs
    ``tau, dtau, ddtau, d3tau, ...`` (``order + 1`` of them), all n-vectors (radians, metres,
    newton metres, newtons and their time derivatives). Order 0 is plain inverse dynamics
    ``tau(q, dq, ddq)``. The expression graph is built once in SX and simplified by
    ``casadi.cse``; call the Function with numbers, SX or MX, or export it as C.

    Parameters
    ----------
    robot : RobotModel
        The serial robot; its constants (lines, motors, inertias, gravity) fold into the graph.
    order : int
        Highest time derivative of tau, ``0 .. MAX_ORDER``.
    formulation : str
        ``"local"`` (default): the body-frame recursion (derivations on the theory page);
        ``"paper"``: the paper's Algorithms 1 and 2 as written, same numbers, more operations.
    cse : bool
        Apply ``casadi.cse`` to the outputs (default True).
    split : bool
        ``"local"`` formulation only: the same map as an MX Function that calls one small SX
        Function per link and pass, for C export of long chains (its C compiles in time linear
        in n, at a small cost per call).
    parameters : str or sequence of str, optional
        ``"inertia"``, ``"payload"``, ``"gravity"``, ``"armature"``, or several as a sequence or
        a comma-separated string: those quantities become inputs after the motion inputs, in
        this order: ``pi`` (10n inertial parameters, Pinocchio's convention, see
        :mod:`pga_casadi.parameters`), ``payload`` (10, in ``payload_frame``), ``gravity`` (3,
        m/s^2, base frame), ``armature`` (n). Without it the constants fold and the Function is
        the unparameterised one (see
        :func:`parameterised_inverse_dynamics`).
    payload_frame : str, optional
        Frame of the payload (a frame of the Pinocchio model or a joint name); default the
        last link's body frame.

    Returns
    -------
    casadi.Function
        ``(q, dq, ..., d^(order+2)q[, pi, payload, gravity, armature]) -> (tau, ...,
        d^order tau)``, each an (n, 1) column.

    Raises
    ------
    ValueError
        An order outside ``0 .. MAX_ORDER``, an unknown formulation or parameter name,
        ``split=True`` with ``formulation="paper"``, an unknown payload frame.

    Examples
    --------
    >>> f = inverse_dynamics(RobotModel.from_example_robot_data("panda"), order=2)
    >>> tau, dtau, ddtau = f(q, dq, ddq, d3q, d4q)  # doctest: +SKIP
    """
    if parameters is not None or payload_frame is not None:
        return parameterised_inverse_dynamics(
            robot, order, parameters, payload_frame=payload_frame, formulation=formulation,
            cse=cse, split=split,
        )
    order = check_order(order, MAX_ORDER)
    names_in, names_out = INPUT_NAMES[: order + 3], derivative_names("tau", order + 1)
    if split:
        if formulation != "local":
            raise ValueError(f"split=True needs formulation='local', got {formulation!r}")
        qd = [ca.MX.sym(INPUT_NAMES[j], robot.n) for j in range(order + 3)]
        _check(robot, qd, order, formulation)
        out = _with_armature(robot, qd, _local_split(robot, qd, order, cse))
        return ca.Function("inverse_dynamics", qd, out, names_in, names_out)
    qd = [ca.SX.sym(INPUT_NAMES[j], robot.n) for j in range(order + 3)]
    out = inverse_dynamics_expressions(robot, qd, order, formulation)
    if cse:
        out = ca.cse(out)
    return ca.Function("inverse_dynamics", qd, out, names_in, names_out)
