"""A plain recursive Newton-Euler algorithm in 3-vectors and rotation matrices, over CasADi SX.

Written independently of the PGA code (no motor, no line, no bracket): it reads the joint
placements, axes and inertias straight from a ``pinocchio.Model`` and follows the textbook RNEA
in link frames (Featherstone, Rigid Body Dynamics Algorithms, Table 5.1, with 3-vectors). It is

* the test oracle for the higher derivatives: CasADi AD of this tau along a trajectory, and
* the ``ad_rnea`` baseline of the benchmarks: what a user of pinocchio.casadi, adam or
  casadi_kin_dyn would build, ``jtimes`` applied ``order`` times to tau(q, dq, ddq).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..kinematics import INPUT_NAMES, derivative_names

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_axis(joint):
    """('revolute' | 'prismatic', unit axis in the joint frame) of a Pinocchio joint."""
    short = joint.shortname()
    kind = "prismatic" if short.startswith("JointModelP") else "revolute"
    if short[-1] in _AXES and "Unaligned" not in short:
        return kind, np.array(_AXES[short[-1]])
    # not every joint class has .axis (JointModelRevoluteUnboundedUnaligned has not): read it
    # from the constant motion subspace S = [v; w] at the neutral configuration
    data = joint.createData()
    q = np.zeros(joint.idx_q + joint.nq)
    q[joint.idx_q] = 1.0 if joint.nq == 2 else 0.0  # (cos, sin) = (1, 0) for unbounded joints
    joint.calc(data, q)
    S = np.asarray(data.S, dtype=float).reshape(6)
    axis = S[:3] if kind == "prismatic" else S[3:]
    return kind, axis / np.linalg.norm(axis)


def _rotation(axis, angle):
    """Rodrigues' formula: rotation by ``angle`` about the unit ``axis`` (numeric axis)."""
    K = ca.DM([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * ca.mtimes(K, K)


def rnea_expression(model, q, dq, ddq, gravity=None):
    """Joint torques of the serial chain ``model`` (one coordinate per joint, angles for
    continuous joints) for SX vectors q, dq, ddq. ``gravity`` defaults to the model's."""
    n = model.njoints - 1
    g = np.asarray(model.gravity.linear if gravity is None else gravity, dtype=float)
    R_list, p_list, s_list, kinds = [], [], [], []
    for j in range(1, n + 1):
        kind, axis = _joint_axis(model.joints[j])
        M = model.jointPlacements[j]
        R0, p0 = ca.DM(M.rotation), ca.DM(M.translation)
        if kind == "revolute":
            R = ca.mtimes(R0, _rotation(axis, q[j - 1]))  # parent <- child
            p = p0
        else:
            R = R0
            p = p0 + ca.mtimes(R0, ca.DM(axis)) * q[j - 1]
        R_list.append(R)
        p_list.append(p)
        s_list.append(ca.DM(axis))
        kinds.append(kind)

    w = ca.DM.zeros(3)  # angular velocity, in the link frame
    dw = ca.DM.zeros(3)
    a = ca.DM(-g)  # linear acceleration of the frame origin (gravity trick)
    forces, torques = [], []
    for j in range(n):
        Rt = R_list[j].T
        s = s_list[j]
        # parent quantities in the child frame
        w_p, dw_p, a_p = ca.mtimes(Rt, w), ca.mtimes(Rt, dw), ca.mtimes(Rt, a)
        # origin acceleration of the child: parent origin accel + dw x p + w x (w x p), in child
        p_c = ca.mtimes(Rt, p_list[j])
        a_c = a_p + ca.cross(dw_p, p_c) + ca.cross(w_p, ca.cross(w_p, p_c))
        if kinds[j] == "revolute":
            w = w_p + s * dq[j]
            dw = dw_p + s * ddq[j] + ca.cross(w_p, s * dq[j])
            a = a_c
        else:
            w, dw = w_p, dw_p
            a = a_c + s * ddq[j] + 2 * ca.cross(w_p, s * dq[j])
        inertia = model.inertias[j + 1]
        m, c, Ic = inertia.mass, ca.DM(inertia.lever), ca.DM(inertia.inertia)
        a_com = a + ca.cross(dw, c) + ca.cross(w, ca.cross(w, c))
        F = m * a_com
        N = ca.mtimes(Ic, dw) + ca.cross(w, ca.mtimes(Ic, w))
        forces.append(F)
        torques.append(N + ca.cross(c, F))  # moment about the link origin

    tau = [None] * n
    f_child, n_child = ca.DM.zeros(3), ca.DM.zeros(3)
    for j in reversed(range(n)):
        f = forces[j] + f_child
        nn = torques[j] + n_child
        tau[j] = ca.dot(s_list[j], nn if kinds[j] == "revolute" else f)
        # move to the parent frame: f_parent = R f, n_parent = R n + p x (R f)
        Rf = ca.mtimes(R_list[j], f)
        f_child = Rf
        n_child = ca.mtimes(R_list[j], nn) + ca.cross(p_list[j], Rf)
    armature = np.asarray(model.armature, dtype=float)  # rotor inertia, as pin.rnea adds it
    return ca.vertcat(*tau) + ca.DM(armature) * ddq


def ad_inverse_dynamics(model, order: int = 2, gravity=None) -> ca.Function:
    """tau and its first ``order`` time derivatives by CasADi forward AD (``jtimes``) of the
    plain RNEA: ``tau^(j+1) = jtimes(tau^(j), (q, ..., q^(j+2)), (dq, ..., q^(j+3)))``.

    Same signature as :func:`pga_casadi.inverse_dynamics` (inputs q, dq, ..., outputs tau, ...).
    """
    n = model.njoints - 1
    qd = [ca.SX.sym(INPUT_NAMES[j], n) for j in range(order + 3)]
    out = [rnea_expression(model, qd[0], qd[1], qd[2], gravity)]
    for j in range(order):
        x = ca.vertcat(*qd[: j + 3])
        xdot = ca.vertcat(*qd[1 : j + 4])
        out.append(ca.jtimes(out[-1], x, xdot))
    out = ca.cse(out)
    return ca.Function(
        "ad_inverse_dynamics", qd, out, INPUT_NAMES[: order + 3], derivative_names("tau", order + 1)
    )
