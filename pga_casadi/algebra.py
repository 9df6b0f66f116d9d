"""Projective geometric algebra R(3,0,1) over CasADi types (SX, MX, DM) and numpy arrays.

Storage (the paper's, Sect. 4.1):

* line / bivector ``L``: 6-vector on ``[e23, e31, e12, e01, e02, e03]``. For a line with unit
  direction ``d`` through a point ``r`` this is the Plücker vector ``[d; r x d]``; a twist
  ``[w; v]`` and a wrench ``[f; n]`` (force, moment about the origin) have the same layout.
* motor ``M``: 8-vector on ``[1, e23, e31, e12, e01, e02, e03, e0123]``.
* plane ``p = a e1 + b e2 + c e3 + d e0``: 4-vector ``[a, b, c, d]`` (the plane ax+by+cz+d=0).
* point: 4-vector ``[x, y, z, w]`` on ``[e032, e013, e021, e123]`` (Euclidean point: w = 1).

Motion is ``X = M~ X0 M`` (eq. 41); note the reverse order of the ``M X M~`` of Klein, kingdon and
ganja. With this convention ``exp(q/2 L)`` moves by +q about (or along) ``L`` (right hand rule).

Every operation is written once over casadi types and takes numpy arrays, lists or casadi
SX/MX/DM of the sizes above (any shape with that many entries); numpy input becomes
``casadi.DM``, and the result, a column, has the casadi type of the input. An argument of the
wrong size raises ``ValueError`` naming it and its shape. Constants stay numeric so CasADi
folds them.

The closed forms below use the isomorphism of the even subalgebra with the dual quaternions:
a motor is ``R + T I`` with ``R = s + a.B``, ``T = p - b.B`` (B = [e23, e31, e12],
I = e0123 central, I^2 = 0) and ``(a.B)(c.B) = -a.c - (a x c).B``. They are tested against a
generic 16-component geometric product (``tests/ga_reference.py``).
"""

from __future__ import annotations

from typing import Union

import casadi as ca
import numpy as np

Casadi = Union[ca.SX, ca.MX, ca.DM]
ArrayLike = Union[Casadi, np.ndarray, list, tuple]

LINE_SIZE = 6
MOTOR_SIZE = 8
PLANE_SIZE = 4
POINT_SIZE = 4


def as_casadi(x: ArrayLike, size: int, name: str = "argument") -> Casadi:
    """``x`` as a casadi column of ``size`` entries (numpy input becomes ``casadi.DM``, casadi
    input keeps its type); ValueError naming ``name`` and the shape otherwise.

    Parameters
    ----------
    x : array_like or casadi
        Any shape with ``size`` entries.
    size : int, entries required
    name : str
        What ``x`` is, for the message.

    Returns
    -------
    casadi.SX, MX or DM, shape (size, 1)
    """
    if not isinstance(x, (ca.SX, ca.MX, ca.DM)):
        x = ca.DM(np.asarray(x, dtype=float).reshape(-1, 1))
    if x.numel() != size:
        raise ValueError(f"{name} must have {size} entries, got shape {x.shape}")
    if x.shape != (size, 1):
        x = ca.reshape(x, size, 1)
    return x


def _split_line(L: Casadi):
    return L[0:3], L[3:6]


def _split_motor(M: Casadi):
    return M[0], M[1:4], M[4:7], M[7]


def _motor(s, a, b, p) -> Casadi:
    return ca.vertcat(s, a, b, p)


# --- motors -----------------------------------------------------------------------------------


def reverse(M: ArrayLike) -> Casadi:
    """Reverse ``M~`` of a motor (eq. 28): the bivector part negated; for a normalised motor its
    inverse.

    Parameters
    ----------
    M : array_like or casadi, motor, 8 entries

    Returns
    -------
    casadi.SX, MX or DM, motor, shape (8, 1)
    """
    M = as_casadi(M, MOTOR_SIZE, "motor")
    s, a, b, p = _split_motor(M)
    return _motor(s, -a, -b, p)


def motor_product(M1: ArrayLike, M2: ArrayLike) -> Casadi:
    """Geometric product ``M1 M2`` of two motors, 48 multiplications: with ``M = R + T I``,
    ``M1 M2 = R1 R2 + (R1 T2 + T1 R2) I``, each a quaternion product
    ``(s, a)(t, c) = (s t - a.c, s c + t a - a x c)``. Under ``X -> M~ X M`` it applies ``M1``
    first, then ``M2``.

    Parameters
    ----------
    M1, M2 : array_like or casadi, motors, 8 entries each

    Returns
    -------
    casadi.SX, MX or DM, motor, shape (8, 1)
    """
    M1 = as_casadi(M1, MOTOR_SIZE, "first motor")
    M2 = as_casadi(M2, MOTOR_SIZE, "second motor")
    s1, a1, b1, p1 = _split_motor(M1)
    s2, a2, b2, p2 = _split_motor(M2)
    s = s1 * s2 - ca.dot(a1, a2)
    a = s1 * a2 + s2 * a1 - ca.cross(a1, a2)
    p = s1 * p2 + p1 * s2 + ca.dot(a1, b2) + ca.dot(b1, a2)
    b = s1 * b2 + s2 * b1 - p2 * a1 - p1 * a2 - ca.cross(a1, b2) - ca.cross(b1, a2)
    return _motor(s, a, b, p)


def motor_rotation_translation(M: ArrayLike):
    """Rotation ``R`` (3, 3) and translation ``t`` (3, 1) of ``X -> M~ X M``: a point x goes to
    ``R x + t``, with R the rotation of the unit quaternion ``(s, a)`` and
    ``t = 2 (s b + p a + a x b)``. ``M`` must be normalised (not checked).

    Parameters
    ----------
    M : array_like or casadi, normalised motor, 8 entries

    Returns
    -------
    R, t : casadi.SX, MX or DM, shapes (3, 3) and (3, 1) [m]
    """
    M = as_casadi(M, MOTOR_SIZE, "motor")
    s, a, b, p = _split_motor(M)
    ax, ay, az = a[0], a[1], a[2]
    # R = (s^2 - a.a) I + 2 a a^T + 2 s [a]x
    xx, yy, zz = ax * ax, ay * ay, az * az
    xy, xz, yz = ax * ay, ax * az, ay * az
    sx, sy, sz = s * ax, s * ay, s * az
    R = ca.vertcat(
        ca.horzcat(1 - 2 * (yy + zz), 2 * (xy - sz), 2 * (xz + sy)),
        ca.horzcat(2 * (xy + sz), 1 - 2 * (xx + zz), 2 * (yz - sx)),
        ca.horzcat(2 * (xz - sy), 2 * (yz + sx), 1 - 2 * (xx + yy)),
    )
    t = 2 * (s * b + p * a + ca.cross(a, b))
    return R, t


def sandwich(M: ArrayLike, L: ArrayLike) -> Casadi:
    """Rigid motion ``M~ L M`` of a line, twist or wrench (eq. 41, 43):
    ``[R d; R m + t x R d]`` for ``L = [d; m]``, the 6x6 adjoint of screw theory (``casadi.cse``
    shares R and t between lines moved by one motor).

    Parameters
    ----------
    M : array_like or casadi, normalised motor, 8 entries
    L : array_like or casadi, line, twist or wrench, 6 entries

    Returns
    -------
    casadi.SX, MX or DM, shape (6, 1)
    """
    L = as_casadi(L, LINE_SIZE, "line")
    R, t = motor_rotation_translation(M)
    d, m = _split_line(L)
    Rd = ca.mtimes(R, d)
    return ca.vertcat(Rd, ca.mtimes(R, m) + ca.cross(t, Rd))


def sandwich_point(M: ArrayLike, P: ArrayLike) -> Casadi:
    """Rigid motion ``M~ P M`` of a point ``[x, w]``: ``[R x + w t; w]``.

    Parameters
    ----------
    M : array_like or casadi, normalised motor, 8 entries
    P : array_like or casadi, point, 4 entries

    Returns
    -------
    casadi.SX, MX or DM, point, shape (4, 1)
    """
    P = as_casadi(P, POINT_SIZE, "point")
    R, t = motor_rotation_translation(M)
    return ca.vertcat(ca.mtimes(R, P[0:3]) + P[3] * t, P[3])


# --- bivectors --------------------------------------------------------------------------------


def bracket(X: ArrayLike, V: ArrayLike) -> Casadi:
    """Lie bracket ``[X, V] = (X V - V X)/2`` of two bivectors (eq. 48), 18 multiplications: with
    ``X = [x; y]``, ``V = [w; v]`` it is ``[w x x; w x y + v x x]`` (screw theory's ``ad_V X``),
    so a line on a body of twist V moves as ``X' = [X, V]`` (eq. 46).

    Parameters
    ----------
    X, V : array_like or casadi
        Bivectors, 6 entries each (V a twist ``[w; v]`` in eq. 46).

    Returns
    -------
    casadi.SX, MX or DM, bivector, shape (6, 1)
    """
    X = as_casadi(X, LINE_SIZE, "first bivector")
    V = as_casadi(V, LINE_SIZE, "second bivector")
    x, y = _split_line(X)
    w, v = _split_line(V)
    return ca.vertcat(ca.cross(w, x), ca.cross(w, y) + ca.cross(v, x))


def pairing(L: ArrayLike, w: ArrayLike) -> Casadi:
    """Joint torque ``tau = L * w = Delta(w ^ L)`` (eq. 95, 96): ``f . m_L + n . d_L`` for
    ``L = [d_L; m_L]``, ``w = [f; n]``; a torque [N m] about a unit line, a force [N] along an
    ideal line, a power [W] for a twist. Shape (1, 1).

    Parameters
    ----------
    L : array_like or casadi, joint line or twist, 6 entries
    w : array_like or casadi
        Wrench ``[f; n]``, 6 entries.

    Returns
    -------
    casadi.SX, MX or DM, shape (1, 1)
    """
    L = as_casadi(L, LINE_SIZE, "line")
    w = as_casadi(w, LINE_SIZE, "wrench")
    return ca.dot(w[0:3], L[3:6]) + ca.dot(w[3:6], L[0:3])


def dual_line(L: ArrayLike) -> Casadi:
    """Poincaré dual ``J(L)`` of a bivector (eq. 19): the swap ``e23 <-> e01, e31 <-> e02,
    e12 <-> e03``, i.e. ``[L[3:6]; L[0:3]]``. On planes and points J keeps the 4 coordinates.

    Parameters
    ----------
    L : array_like or casadi, bivector, 6 entries

    Returns
    -------
    casadi.SX, MX or DM, shape (6, 1)
    """
    L = as_casadi(L, LINE_SIZE, "line")
    return ca.vertcat(L[3:6], L[0:3])


def joint_motor(q, L: ArrayLike, prismatic: bool = False) -> Casadi:
    """Joint motor ``exp(q/2 L)`` (eq. 33, 40), closed form without branch:
    ``cos(q/2) + sin(q/2) L`` for a unit line (revolute, q in rad), ``1 + (q/2) L`` for an ideal
    line ``[0; u]`` (prismatic, q in m). ``X -> M~ X M`` then turns by +q about L (right-hand
    rule) or moves by q along it.

    Parameters
    ----------
    q : float or casadi scalar, joint position [rad or m]
    L : array_like or casadi, joint line, 6 entries
    prismatic : bool, whether the joint is prismatic

    Returns
    -------
    casadi.SX, MX or DM, motor, shape (8, 1)
    """
    L = as_casadi(L, LINE_SIZE, "joint line")
    if prismatic:
        return ca.vertcat(1, (0.5 * q) * L, 0)
    half = 0.5 * q  # a multiplication, cheaper than a division in the generated code
    return ca.vertcat(ca.cos(half), ca.sin(half) * L, 0)


# Taylor coefficients in x = theta^2 of sin(t)/t and (t cos t - sin t)/t^3 (both even in t).
_SINC_SERIES = [(-1) ** k / float(np.prod(np.arange(1, 2 * k + 2))) for k in range(10)]
_G_SERIES = [(-1) ** (k + 1) * 2 * (k + 1) / float(np.prod(np.arange(1, 2 * k + 4))) for k in range(10)]
_COS_SERIES = [(-1) ** k / float(np.prod(np.arange(1, 2 * k + 1))) for k in range(10)]
_SERIES_BOUND = 0.25  # use the series for theta^2 below this; both forms agree to ~1e-16 there


def _even_function(x, series, exact):
    """f(theta) of ``x = theta^2``, smooth at 0: the Taylor series below the bound, the exact
    form above. Both branches are finite everywhere (the exact one sees x clipped to the bound),
    so every derivative is right, at theta = 0 too."""
    taylor = 0
    for c in reversed(series):
        taylor = taylor * x + c
    xs = ca.fmax(x, _SERIES_BOUND)
    return ca.if_else(x < _SERIES_BOUND, taylor, exact(xs))


def _sinc(x):
    return _even_function(x, _SINC_SERIES, lambda xs: ca.sin(ca.sqrt(xs)) / ca.sqrt(xs))


def _g(x):
    def exact(xs):
        t = ca.sqrt(xs)
        return (t * ca.cos(t) - ca.sin(t)) / (xs * t)

    return _even_function(x, _G_SERIES, exact)


def exp_bivector(B: ArrayLike) -> Casadi:
    """Exponential ``exp(B)`` of a bivector ``B = [a; b]`` (eq. 32, 38): with ``theta = |a|``,
    ``h = a.b``, ``exp(B) = [cos theta, sinc(theta) a, sinc(theta) b + h g(theta) a,
    h sinc(theta)]``, ``g(theta) = (theta cos theta - sin theta) / theta^3``. Taylor-safe at
    theta = 0 (every derivative right there), so ``exp(q/2 L)`` is :func:`joint_motor`.

    Parameters
    ----------
    B : array_like or casadi
        Bivector ``[a; b]``, 6 entries.

    Returns
    -------
    casadi.SX, MX or DM, motor, shape (8, 1)
    """
    B = as_casadi(B, LINE_SIZE, "bivector")
    a, b = _split_line(B)
    x = ca.dot(a, a)
    h = ca.dot(a, b)
    sinc = _sinc(x)
    cos = _even_function(x, _COS_SERIES, lambda xs: ca.cos(ca.sqrt(xs)))
    return _motor(cos, sinc * a, sinc * b + h * _g(x) * a, h * sinc)


# --- planes, points: meet and join ------------------------------------------------------------


def meet_planes(p1: ArrayLike, p2: ArrayLike) -> Casadi:
    """Meet ``p1 ^ p2`` of two planes ``[n; d]``: their line ``[n1 x n2; d1 n2 - d2 n1]``
    (eq. 5, 6), not normalised; ideal if the planes are parallel.

    Parameters
    ----------
    p1, p2 : array_like or casadi, planes, 4 entries each

    Returns
    -------
    casadi.SX, MX or DM, line, shape (6, 1)
    """
    p1 = as_casadi(p1, PLANE_SIZE, "first plane")
    p2 = as_casadi(p2, PLANE_SIZE, "second plane")
    n1, d1, n2, d2 = p1[0:3], p1[3], p2[0:3], p2[3]
    return ca.vertcat(ca.cross(n1, n2), d1 * n2 - d2 * n1)


def meet_line_plane(L: ArrayLike, p: ArrayLike) -> Casadi:
    """Meet ``L ^ p`` of a line ``[a; b]`` and a plane ``[n; d]``: the homogeneous point
    ``[n x b - d a; a . n]`` (ideal if they are parallel).

    Parameters
    ----------
    L : array_like or casadi, line, 6 entries
    p : array_like or casadi, plane, 4 entries

    Returns
    -------
    casadi.SX, MX or DM, point, shape (4, 1)
    """
    L = as_casadi(L, LINE_SIZE, "line")
    p = as_casadi(p, PLANE_SIZE, "plane")
    a, b = _split_line(L)
    n, d = p[0:3], p[3]
    return ca.vertcat(ca.cross(n, b) - d * a, ca.dot(a, n))


def meet_planes3(p1: ArrayLike, p2: ArrayLike, p3: ArrayLike) -> Casadi:
    """Meet ``p1 ^ p2 ^ p3`` of three planes: their common homogeneous point (eq. 7, 8).

    Parameters
    ----------
    p1, p2, p3 : array_like or casadi, planes, 4 entries each

    Returns
    -------
    casadi.SX, MX or DM, point, shape (4, 1)
    """
    return meet_line_plane(meet_planes(p1, p2), p3)


def join_points(P1: ArrayLike, P2: ArrayLike) -> Casadi:
    """Join ``P1 v P2 = J(J(P1) ^ J(P2))`` (eq. 64): the line through both, for Euclidean points
    ``[P2 - P1; P1 x P2]`` (not normalised).

    Parameters
    ----------
    P1, P2 : array_like or casadi, points, 4 entries each

    Returns
    -------
    casadi.SX, MX or DM, line, shape (6, 1)
    """
    P1 = as_casadi(P1, POINT_SIZE, "first point")
    P2 = as_casadi(P2, POINT_SIZE, "second point")
    return dual_line(meet_planes(P1, P2))  # J keeps plane/point coordinates


def join_line_point(L: ArrayLike, P: ArrayLike) -> Casadi:
    """Join ``L v P = J(J(L) ^ J(P))``: the plane ``[a, b, c, d]`` containing the line and the
    point.

    Parameters
    ----------
    L : array_like or casadi, line, 6 entries
    P : array_like or casadi, point, 4 entries

    Returns
    -------
    casadi.SX, MX or DM, plane, shape (4, 1)
    """
    L = as_casadi(L, LINE_SIZE, "line")
    P = as_casadi(P, POINT_SIZE, "point")
    return meet_line_plane(dual_line(L), P)


def join_points3(P1: ArrayLike, P2: ArrayLike, P3: ArrayLike) -> Casadi:
    """Join ``P1 v P2 v P3``: the plane through three points.

    Parameters
    ----------
    P1, P2, P3 : array_like or casadi, points, 4 entries each

    Returns
    -------
    casadi.SX, MX or DM, plane, shape (4, 1)
    """
    return join_line_point(join_points(P1, P2), P3)


# --- conversions ------------------------------------------------------------------------------


def motor_from_rotation_translation(R, t) -> np.ndarray:
    """Numeric normalised motor (8,) with ``X -> M~ X M`` the motion ``x -> R x + t``, scalar
    part >= 0: the inverse of :func:`motor_rotation_translation`.

    Parameters
    ----------
    R : array_like, rotation matrix, (3, 3)
    t : array_like, translation, 3 entries [m]

    Returns
    -------
    numpy.ndarray, motor, shape (8,)
    """
    R = np.asarray(R, dtype=float).reshape(3, 3)
    t = np.asarray(t, dtype=float).reshape(3)
    s, a = _quaternion_from_matrix(R)
    # Solves t = 2 (s b + p a + a x b) together with the motor constraint s p = a . b.
    b = 0.5 * (s * t + np.cross(t, a))
    p = 0.5 * float(a @ t)
    return np.concatenate([[s], a, b, [p]])


def _quaternion_from_matrix(R: np.ndarray):
    """Unit quaternion (s, a) with R = (s^2 - a.a) I + 2 a a^T + 2 s [a]x (Shepperd's method)."""
    tr = np.trace(R)
    cands = [tr, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        s = 0.5 * np.sqrt(1.0 + tr)
        a = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (4 * s)
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        ai = 0.5 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[m, m], 0.0))
        s = (R[m, j] - R[j, m]) / (4 * ai)
        a = np.zeros(3)
        a[i] = ai
        a[j] = (R[j, i] + R[i, j]) / (4 * ai)
        a[m] = (R[m, i] + R[i, m]) / (4 * ai)
    if s < 0:
        s, a = -s, -a
    return s, a


def line_from_point_direction(point, direction) -> np.ndarray:
    """Numeric unit line ``[d; r x d]`` (6,) through ``point`` r along ``direction`` (normalised
    here); ValueError for a zero direction.

    Parameters
    ----------
    point : array_like, a point of the line, 3 entries [m]
    direction : array_like, its direction, 3 entries, non-zero

    Returns
    -------
    numpy.ndarray, unit line, shape (6,)
    """
    d = np.asarray(direction, dtype=float).reshape(3)
    nrm = np.linalg.norm(d)
    if nrm == 0:
        raise ValueError("direction of a line must not be zero")
    d = d / nrm
    r = np.asarray(point, dtype=float).reshape(3)
    return np.concatenate([d, np.cross(r, d)])
