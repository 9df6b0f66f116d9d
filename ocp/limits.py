"""Limits: their collection from the robot and its actuators, and how much of them a motion uses.

One encoding everywhere: a limit is a pair ``(lower, upper)`` of arrays of shape (n,), one entry
per joint, in the quantity's unit; ``-inf`` / ``+inf`` mean "no limit" on that side. Every
limit-usage and violation figure of the planner, the study, the MPC's report and the benchmarks
is computed here:

* ``usage = |x - mid| / half`` with ``mid, half`` the middle and half width of ``[lower, upper]``
  (symmetric limits: ``|x| / limit``): 1 on the bound; NaN where a side is infinite;
* ``violation``: how far x leaves ``[lower, upper]`` (0 inside), in the quantity's unit;
* ``relative_violation``: the violation divided by the magnitude of the bound it crosses; a zero
  bound counts ``1e-6`` absolute as ``1e-3`` (:data:`ZERO_BOUND_SCALE`), the promise being
  "within 1e-3 of the bound, relative, or 1e-6 absolute for a zero bound".
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pga_casadi.validation import joint_vector

__all__ = ["KINEMATIC", "MOTOR_SIDE", "collect", "position_limits", "symmetric", "usage",
           "worst_usage", "violation", "relative_violation", "family_scale", "TOLERANCE",
           "ZERO_BOUND_SCALE"]

KINEMATIC = ("q", "dq", "ddq", "d3q")  # limits on q^(r), r = 0..3: polynomials in t
MOTOR_SIDE = ("u", "dtheta", "spring_torque", "deflection")  # through the flat maps
#: a motion keeps a limit if its relative violation is at most this
TOLERANCE = 1e-3
#: the magnitude a zero bound counts as in :func:`relative_violation` (1e-6 absolute = 1e-3)
ZERO_BOUND_SCALE = 1e-3


def symmetric(value, n: int, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(-value, value)`` per joint, or None for no limit.

    Parameters
    ----------
    value : None, "none", float or array_like, shape (n,)
        The symmetric bound (> 0); None or ``"none"``: no limit.
    n : int
        Number of joints.
    name : str
        The limit's name, for the message.

    Returns
    -------
    tuple of numpy.ndarray or None
        ``(lower, upper)``, each shape (n,).

    Raises
    ------
    ValueError
        Naming ``name`` for a non-positive, NaN or wrongly sized value.
    """
    if value is None or (isinstance(value, str) and value == "none"):
        return None
    bound = joint_vector(value, n, f"{name} limit", "positive", allow_infinite=True)
    return -bound, bound


def position_limits(value, robot) -> tuple[np.ndarray, np.ndarray]:
    """The joint range: ``value`` or, for None, the robot's (URDF) limits.

    Parameters
    ----------
    value : None or (array_like, array_like)
        ``(lower, upper)``, each of n entries; +-inf: no limit on that side.
    robot : pga_casadi.RobotModel
        The robot (its joint names and default limits).

    Returns
    -------
    tuple of numpy.ndarray
        ``(lower, upper)``, each shape (n,).

    Raises
    ------
    ValueError
        Naming the joint for NaN, a wrong size or ``lower >= upper``.
    """
    n = robot.n
    if value is None:
        lo = robot.lower if robot.lower is not None else np.full(n, -np.inf)
        hi = robot.upper if robot.upper is not None else np.full(n, np.inf)
    else:
        if len(value) != 2:
            raise ValueError("position_limits must be (lower, upper)")
        lo, hi = (np.asarray(v, dtype=float).reshape(-1) for v in value)
        for side, v in (("lower", lo), ("upper", hi)):
            if v.shape != (n,):
                raise ValueError(f"position_limits {side} must have {n} entries, got {v.shape}")
            if np.isnan(v).any():
                j = int(np.flatnonzero(np.isnan(v))[0])
                raise ValueError(f"position_limits {side} of joint '{robot.joint_names[j]}' is "
                                 "NaN (use -inf / inf for no limit)")
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    if np.any(lo >= hi):
        j = int(np.argmax(lo >= hi))
        raise ValueError(f"joint '{robot.joint_names[j]}': position lower limit {lo[j]} is not "
                         f"below the upper limit {hi[j]}")
    return lo, hi


def collect(robot, sea, position=None, velocity="robot", acceleration=None, jerk=None) -> dict:
    """Every limit of a plan as name -> (lower, upper).

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The robot.
    sea : ocp.SEAParameters
        Its actuators (torque, motor velocity, spring torque, deflection limits).
    position : None or (array_like, array_like)
        The joint range (:func:`position_limits`).
    velocity : "robot", None, float or array_like
        Symmetric bound on the joint velocity (``"robot"``: the robot's velocity limits).
    acceleration, jerk : None, float or array_like
        Symmetric bounds on the joint acceleration and jerk.

    Returns
    -------
    dict of str to (numpy.ndarray, numpy.ndarray)
        ``q`` always; ``dq, ddq, d3q, u, dtheta, spring_torque, deflection`` where given.
    """
    n = robot.n
    limits = {"q": position_limits(position, robot)}
    if isinstance(velocity, str) and velocity == "robot":
        velocity = robot.velocity_limit
    for name, value in (("dq", velocity), ("ddq", acceleration), ("d3q", jerk),
                        ("u", sea.torque_limit), ("dtheta", sea.motor_velocity_limit),
                        ("spring_torque", sea.spring_torque_limit),
                        ("deflection", sea.deflection_limit)):
        bounds = symmetric(value, n, name)
        if bounds is not None:
            limits[name] = bounds
    return limits


def usage(values: np.ndarray, lower, upper) -> np.ndarray:
    """``|x - mid| / half`` elementwise (1 = on a bound).

    Parameters
    ----------
    values : array_like, shape (..., n)
        The quantity.
    lower, upper : array_like, shape (n,)
        Its bounds.

    Returns
    -------
    numpy.ndarray
        The usage, shape of ``values``; NaN where a side is infinite.
    """
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    finite = np.isfinite(lower) & np.isfinite(upper)
    with np.errstate(invalid="ignore"):  # inf - inf where a side is unbounded: masked below
        mid = np.where(finite, (upper + lower) / 2, 0.0)
        half = np.where(finite, (upper - lower) / 2, 1.0)
    out = np.abs(np.asarray(values, dtype=float) - mid) / half
    return np.where(finite, out, np.nan)


def worst_usage(values: np.ndarray, lower, upper) -> float:
    """The largest :func:`usage` over all samples and limited joints.

    Parameters
    ----------
    values : array_like, shape (..., n)
        The quantity.
    lower, upper : array_like, shape (n,)
        Its bounds.

    Returns
    -------
    float
        The largest usage (NaN if no joint is limited on both sides).
    """
    u = usage(values, lower, upper)
    return float(np.nanmax(u)) if np.isfinite(u).any() else float("nan")


def _largest_excess(values, lower, upper, scale) -> float:
    """``max(0, max((lower - x) / scale(lower), (x - upper) / scale(upper)))``, infinite bounds
    ignored (0 for no values)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return 0.0
    lower = np.broadcast_to(np.asarray(lower, dtype=float), values.shape)
    upper = np.broadcast_to(np.asarray(upper, dtype=float), values.shape)
    with np.errstate(invalid="ignore"):
        below = np.where(np.isfinite(lower), (lower - values) / scale(lower), -np.inf)
        above = np.where(np.isfinite(upper), (values - upper) / scale(upper), -np.inf)
    return float(max(0.0, np.max(np.maximum(below, above))))


def violation(values: np.ndarray, lower, upper) -> float:
    """Largest amount by which ``values`` leave ``[lower, upper]``.

    Parameters
    ----------
    values : array_like, shape (..., n)
        The quantity.
    lower, upper : array_like, shape (n,)
        Its bounds (+-inf: none).

    Returns
    -------
    float
        The violation in the quantity's unit, 0 if inside.
    """
    return _largest_excess(values, lower, upper, lambda bound: 1.0)


def relative_violation(values: np.ndarray, lower, upper) -> float:
    """Largest violation divided by the magnitude of the bound crossed.

    Parameters
    ----------
    values : array_like, shape (..., n)
        The quantity.
    lower, upper : array_like, shape (n,)
        Its bounds (+-inf: none).

    Returns
    -------
    float
        The relative violation, 0 if inside; a zero bound counts as :data:`ZERO_BOUND_SCALE`
        (1e-6 absolute there is 1e-3).
    """
    def scale(bound):
        with np.errstate(invalid="ignore"):
            return np.where(np.abs(bound) > 0, np.abs(bound), ZERO_BOUND_SCALE)

    return _largest_excess(values, lower, upper, scale)


def family_scale(name: str, limits: Mapping) -> float:
    """One number per limit family to compare violations of different units.

    Parameters
    ----------
    name : str
        The limit's name.
    limits : mapping of str to (lower, upper)
        The limits.

    Returns
    -------
    float
        The largest finite bound magnitude of ``limits[name]`` (1 for the joint range ``q``,
        radians, and for names not in ``limits``).
    """

    if name == "q" or name not in limits:
        return 1.0
    b = np.abs(np.asarray(limits[name][1], dtype=float))
    b = b[np.isfinite(b)]
    return float(np.max(b)) if b.size else 1.0

