"""Inertial parameters as 10-vectors (Pinocchio's convention), frame changes of them, payloads.

The 10 inertial parameters of a rigid body in a frame are, in Pinocchio's order
(``pinocchio.Inertia.toDynamicParameters()``),

    pi = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

with m the mass [kg], c the centre of mass [m] and I the 3x3 inertia about the frame's origin
[kg m^2] (not about the centre of mass: ``I = I_c - m [c]^2``). The general inertia of eq. (68)
is linear in them, ``N(pi) = [[-[m c], m I3], [I, [m c]]]``, which makes every wrench and torque
of the inverse dynamics linear in pi (:mod:`pga_casadi.regressor`). For a robot, ``pi`` stacks
the links' vectors, link 1 first, each in its body frame (Pinocchio's joint frame).

A payload is a rigid body fixed to a frame of the robot (:class:`pga_casadi.Payload`: mass,
centre of mass, inertia about it, frame): its 10-vector in that frame
(:func:`payload_parameters`), moved to the body frame of the link carrying it by
:func:`frame_change` and added to that link's vector (:func:`payload_attachment`,
:meth:`pga_casadi.Payload.attach`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import algebra
from .model import RobotModel

#: Names of the 10 parameters of one body, in Pinocchio's order.
PARAMETER_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: What ``inverse_dynamics(..., parameters=...)`` can make an input, in the order of the inputs,
#: with the input's name.
PARAMETER_INPUTS = {"inertia": "pi", "payload": "payload", "gravity": "gravity", "armature": "armature"}

#: What the exporter writes in a C header for each parameter input.
INPUT_DESCRIPTIONS = {
    "pi": "inertial parameters, 10 per link in its body frame: m [kg], m c [kg m], "
          "I_xx, I_xy, I_yy, I_xz, I_yz, I_zz about the frame origin [kg m^2]",
    "payload": "payload's 10 inertial parameters in its frame (same layout and units as pi)",
    "gravity": "gravity vector in the base frame [m/s^2]",
    "armature": "rotor inertia per joint [kg m^2 or kg], adds armature_i * ddq_i to tau_i",
}

# index of I_ab in the 10-vector, for a, b in 0..2
_INERTIA_INDEX = {(0, 0): 4, (0, 1): 5, (1, 1): 6, (0, 2): 7, (1, 2): 8, (2, 2): 9}
for (_a, _b), _k in list(_INERTIA_INDEX.items()):
    _INERTIA_INDEX[(_b, _a)] = _k


def _skew(c) -> np.ndarray:
    return np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


def _vector10(pi, name: str) -> np.ndarray:
    try:
        arr = np.array(pi, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be 10 numbers, got {pi!r}") from exc
    if arr.shape != (10,):
        raise ValueError(f"{name} must have 10 entries {PARAMETER_NAMES}, got shape {np.shape(pi)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def split_parameters(pi) -> tuple:
    """``(m, m c, I)`` of a 10-vector.

    Works on numpy arrays and on casadi columns (SX, MX, DM).

    Parameters
    ----------
    pi : array_like or casadi column
        The 10 inertial parameters, Pinocchio's order (module docstring).

    Returns
    -------
    m : scalar
        Mass, kg.
    mc : list
        First moment ``m c``, 3 entries, kg m.
    I : list of list
        3x3 inertia about the frame origin, kg m^2.
    """
    I = [[pi[_INERTIA_INDEX[(a, b)]] for b in range(3)] for a in range(3)]
    return pi[0], [pi[1], pi[2], pi[3]], I


def inertial_parameters(inertia) -> np.ndarray:
    """The 10-vector of a 6x6 general inertia ``N`` (eq. 68, as ``RobotModel.inertias[i]``).

    ``N = [[m [c]^T, m I3], [I_O, m [c]]]`` gives ``m = N[0, 3]``, ``[m c] = N[3:, 3:]`` and
    ``I_O = N[3:, :3]``.

    Parameters
    ----------
    inertia : array_like
        The general inertia, shape (6, 6).

    Returns
    -------
    numpy.ndarray
        ``pi``, shape (10,), in Pinocchio's order (kg, kg m, kg m^2).
    """
    N = np.asarray(inertia, dtype=float).reshape(6, 6)
    mc = N[3:6, 3:6]
    I = N[3:6, 0:3]
    return np.array([N[0, 3], mc[2, 1], mc[0, 2], mc[1, 0],
                     I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])


def general_inertia(pi) -> np.ndarray:
    """The 6x6 general inertia ``N(pi) = [[-[m c], m I3], [I, [m c]]]`` (eq. 68) of a 10-vector.

    Parameters
    ----------
    pi : array_like
        The 10 inertial parameters ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz,
        I_zz]`` (kg, kg m, kg m^2 about the frame origin).

    Returns
    -------
    numpy.ndarray
        ``N``, shape (6, 6): twist ``[w; v]`` to momentum ``[p; h]``.

    Raises
    ------
    ValueError
        If ``pi`` is not 10 finite numbers.
    """
    pi = _vector10(pi, "pi")
    m, mc, I = split_parameters(pi)
    mcx = _skew(mc)
    return np.block([[-mcx, m * np.eye(3)], [np.array(I, dtype=float), mcx]])


def model_parameters(robot: RobotModel) -> np.ndarray:
    """The robot's own inertial parameters ``pi``, link i's in its body frame.

    Parameters
    ----------
    robot : RobotModel
        The robot.

    Returns
    -------
    numpy.ndarray
        Shape (10n,), link 1 first, each in Pinocchio's order.
    """
    return np.concatenate([inertial_parameters(N) for N in robot.inertias])


def parameter_names(robot: RobotModel) -> list:
    """Names ``"m_1", "mcx_1", ..., "Izz_n"`` of the entries of ``pi`` (joint numbers from 1).

    Parameters
    ----------
    robot : RobotModel
        The robot.

    Returns
    -------
    list of str
        10n names, in the order of :func:`model_parameters`.
    """
    return [f"{p}_{i + 1}" for i in range(robot.n) for p in PARAMETER_NAMES]


def frame_change(rotation, translation) -> np.ndarray:
    """The 10x10 matrix ``T`` with ``pi_A = T pi_B``: parameters of a body given in frame B,
    expressed in frame A, where ``x_A = R x_B + t``.

    ``m_A = m``, ``(m c)_A = R (m c)_B + m t``, and the inertia about A's origin
    ``I_A = R I_B R^T - [t][R m c_B] - [R m c_B][t] - m [t]^2`` (parallel axes), all linear in pi.

    Parameters
    ----------
    rotation : array_like
        ``R``, shape (3, 3).
    translation : array_like
        ``t``, shape (3,), m.

    Returns
    -------
    numpy.ndarray
        ``T``, shape (10, 10).
    """
    R = np.asarray(rotation, dtype=float).reshape(3, 3)
    t = np.asarray(translation, dtype=float).reshape(3)
    T = np.zeros((10, 10))
    tx = _skew(t)
    for k in range(10):
        e = np.zeros(10)
        e[k] = 1.0
        m, mc, I = split_parameters(e)
        mc_A = R @ np.array(mc) + m * t
        Rmc = _skew(R @ np.array(mc))
        I_A = R @ np.array(I) @ R.T - tx @ Rmc - Rmc @ tx - m * tx @ tx
        T[:, k] = [m, *mc_A, I_A[0, 0], I_A[0, 1], I_A[1, 1], I_A[0, 2], I_A[1, 2], I_A[2, 2]]
    T[np.abs(T) < 1e-14] = 0.0
    return T


def check_physical(pi, name: str = "pi") -> np.ndarray:
    """``pi`` if it is a physically consistent rigid body.

    Consistent: ``m >= 0``; and for ``m > 0`` the inertia about the centre of mass is positive
    semidefinite with the triangle inequalities of its principal moments; a massless body has
    zero first moment and inertia (it is no body at all).

    Parameters
    ----------
    pi : array_like
        The 10 inertial parameters ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz,
        I_zz]`` (kg, kg m, kg m^2 about the frame origin).
    name : str
        Name of the argument, for the message.

    Returns
    -------
    numpy.ndarray
        ``pi`` as floats, shape (10,).

    Raises
    ------
    ValueError
        Naming ``name`` and the violated condition.
    """
    pi = _vector10(pi, name)
    m, mc, I = split_parameters(pi)
    scale = max(1.0, float(np.max(np.abs(pi))))
    if m < 0:
        raise ValueError(f"{name}: mass must be non-negative, got {m} kg")
    if m == 0:
        if np.any(np.abs(pi[1:]) > 1e-12 * scale):
            raise ValueError(f"{name}: a zero mass needs zero first moment and inertia, got {pi}")
        return pi
    c = np.array(mc) / m
    I_c = np.array(I) + m * _skew(c) @ _skew(c)  # I_O = I_c - m [c]^2
    moments = np.linalg.eigvalsh(0.5 * (I_c + I_c.T))
    tol = 1e-12 * scale
    if moments[0] < -tol:
        raise ValueError(f"{name}: inertia about the centre of mass is not positive semidefinite "
                         f"(principal moments {moments} kg m^2)")
    a, b, d = moments
    if a + b < d - tol:
        raise ValueError(f"{name}: principal moments of the inertia {moments} kg m^2 break the triangle "
                         "inequality (no rigid body has them)")
    return pi


def payload_parameters(mass: float, com=(0.0, 0.0, 0.0), inertia_com=None) -> np.ndarray:
    """The 10-vector of a payload, in the frame its centre of mass and inertia are given in
    (:meth:`pga_casadi.Payload.parameters`).

    Parameters
    ----------
    mass : float
        Mass, kg, non-negative.
    com : array_like
        Centre of mass, shape (3,), m.
    inertia_com : array_like, optional
        Inertia about the centre of mass, shape (3, 3), kg m^2; default 0 (a point mass).

    Returns
    -------
    numpy.ndarray
        ``pi``, shape (10,), inertia about the frame origin.

    Raises
    ------
    ValueError
        For a body that cannot exist (negative mass, inertia not physical).
    """
    c = np.asarray(com, dtype=float).reshape(3)
    I_c = np.zeros((3, 3)) if inertia_com is None else np.asarray(inertia_com, dtype=float).reshape(3, 3)
    if not np.isfinite(mass) or mass < 0:
        raise ValueError(f"payload mass must be a non-negative number, got {mass!r}")
    I = I_c - mass * _skew(c) @ _skew(c)  # about the frame origin
    pi = np.array([mass, *(mass * c), I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])
    return check_physical(pi, "payload")


def _pose(motor) -> tuple:
    R, t = algebra.motor_rotation_translation(np.asarray(motor, dtype=float))
    return np.array(R, dtype=float), np.array(t, dtype=float).reshape(3)


def realignment(robot: RobotModel, aligned: RobotModel) -> list:
    """Per link, the 10x10 :func:`frame_change` from ``robot``'s body frame to ``aligned``'s.

    Parameters
    ----------
    robot, aligned : RobotModel
        Two models of the same robot whose body frames differ, e.g. ``robot`` and
        ``robot.with_axis_aligned_body_frames()``.

    Returns
    -------
    list
        n entries: a (10, 10) numpy.ndarray, or ``None`` where the two frames are the same.
    """
    out = []
    for Mo, Ma in zip(robot.home_motors, aligned.home_motors):
        if np.array_equal(Mo, Ma):
            out.append(None)
            continue
        Ro, to = _pose(Mo)
        Ra, ta = _pose(Ma)
        # x_base = Ro x_o + to = Ra x_a + ta  =>  x_a = Ra^T Ro x_o + Ra^T (to - ta)
        out.append(frame_change(Ra.T @ Ro, Ra.T @ (to - ta)))
    return out


def payload_attachment(robot: RobotModel, frame: str | None = None, name: str = "payload_frame") -> tuple:
    """Where a payload on ``frame`` rides, and how its parameters map to that link's body frame.

    Parameters
    ----------
    robot : RobotModel
        The robot.
    frame : str, optional
        A frame of the robot's Pinocchio model (e.g. ``"panda_link8"``, the Panda's flange) or
        a joint name; ``None`` is the body frame of the last link (its joint frame).
    name : str
        What the error messages call ``frame`` (the caller's argument).

    Returns
    -------
    i : int
        The link carrying the payload, 0-based.
    T : numpy.ndarray
        Shape (10, 10): the payload's parameters in ``frame`` to link i's body frame.

    Raises
    ------
    ValueError
        Naming the frame if the robot has no such frame, or if the frame is on the fixed base
        (a payload there moves nothing).
    """
    if frame is None:
        return robot.n - 1, np.eye(10)
    link, R, t = robot.frame_placement(frame, name)
    return link, frame_change(R, t)


def parse_parameters(parameters) -> tuple:
    """The selection of ``inverse_dynamics(..., parameters=...)`` as a tuple in input order.

    Parameters
    ----------
    parameters : str, sequence of str or None
        A name, a comma-separated string (``"inertia,payload"``) or a sequence of names from
        :data:`PARAMETER_INPUTS`; ``None`` or empty selects nothing.

    Returns
    -------
    tuple of str
        The names, in the order of :data:`PARAMETER_INPUTS`.

    Raises
    ------
    ValueError
        An unknown or repeated name, or a value that is neither a string nor a sequence.
    """
    if parameters is None:
        return ()
    if isinstance(parameters, str):
        names = [p.strip() for p in parameters.split(",") if p.strip()]
    elif isinstance(parameters, Sequence):
        names = list(parameters)
    else:
        raise ValueError(f"parameters must be a string or a sequence of names, got {parameters!r}")
    for p in names:
        if p not in PARAMETER_INPUTS:
            raise ValueError(f"unknown parameter {p!r}; choose from {tuple(PARAMETER_INPUTS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"parameters lists a name twice: {names}")
    return tuple(p for p in PARAMETER_INPUTS if p in names)
