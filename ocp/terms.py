"""The problem description's vocabulary: the signals of one point of the motion, and the terms
(constraints, integrals) a user writes with them.

A signal is a CasADi SX expression of one *stage point*: the link positions and their first
four time derivatives ``q, dq, ddq, d3q, d4q`` at one time (physical units), and, when the
stiffness is designed, the group stiffnesses. The planner evaluates every term at the points
where it imposes the built-in motor-side limits (and at the ones it adds between them,
:meth:`ocp.Problem.solve`), so a user term joins the same compiled stage functions.

* joint space: ``q, dq, ddq, d3q, d4q``;
* the flat maps (:mod:`ocp.sea`): ``tau, dtau, ddtau, theta, dtheta, ddtheta, u``,
  ``spring_torque`` (= tau) and ``deflection`` (= tau / K);
* a frame (:meth:`StagePoint.frame`): ``position`` (3, base frame), ``rotation`` (3x3),
  ``velocity`` and ``angular_velocity`` (3, base frame), ``acceleration`` and ``jerk`` (3, of
  the frame origin), from the high-order forward kinematics (the paper's Algorithm 1,
  :func:`pga_casadi.kinematics.forward_recursion`): the twists V, V', V'' of the link give
  ``v_p = v + w x p``, ``a_p = v' + w' x p + w x v_p`` and
  ``j_p = v'' + w'' x p + 2 w' x v_p + w x a_p`` (``V = [w; v]``, v the velocity of the body
  point at the base origin).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi import algebra
from pga_casadi.kinematics import forward_recursion

from .sea import FLAT_INPUTS, SEAParameters, constraint_values, flat_map_expressions

__all__ = ["StagePoint", "Frame", "Constraint", "bounded"]

#: the signals of a stage point besides the frames
SIGNALS = ("q", "dq", "ddq", "d3q", "d4q", "tau", "dtau", "ddtau", "theta", "dtheta",
           "ddtheta", "u", "spring_torque", "deflection")


@dataclass(frozen=True)
class Frame:
    """A frame of the robot at one stage point (module docstring).

    Parameters
    ----------
    name : str
        The frame's name.
    link : int
        The link carrying it (0-based).
    position : casadi.SX
        (3,) origin in the base frame [m].
    rotation : casadi.SX
        (3, 3) axes in the base frame.
    velocity, angular_velocity : casadi.SX
        (3,) linear velocity of the origin [m/s] and angular velocity [rad/s], base frame.
    acceleration, jerk : casadi.SX
        (3,) of the origin [m/s^2, m/s^3], base frame.
    """

    name: str
    link: int
    position: ca.SX
    rotation: ca.SX
    velocity: ca.SX
    angular_velocity: ca.SX
    acceleration: ca.SX
    jerk: ca.SX


class StagePoint:
    """The symbols of one point of the motion and the signals built on them (module docstring).

    Parameters
    ----------
    robot, sea
        The robot and its actuators.
    inverse_dynamics : casadi.Function
        ``pc.inverse_dynamics(robot, order=2)`` (with the payload folded in, if any).
    stiffness : tuple, optional
        ``(K_fixed, G)`` of a designed stiffness ``K = K_fixed + G K_g``; the symbols then end
        with the group stiffnesses K_g.
    """

    def __init__(self, robot: pc.RobotModel, sea: SEAParameters, inverse_dynamics: ca.Function,
                 stiffness: tuple | None = None):
        n = robot.n
        self.robot = robot
        self.n = n
        self.q, self.dq, self.ddq, self.d3q, self.d4q = (ca.SX.sym(name, n) for name in FLAT_INPUTS)
        n_g = 0 if stiffness is None else stiffness[1].shape[1]
        self.stiffness_groups = ca.SX.sym("K_g", n_g)
        K = None if stiffness is None else (
            ca.DM(stiffness[0]) + ca.mtimes(ca.DM(stiffness[1]), self.stiffness_groups))
        motion = [self.q, self.dq, self.ddq, self.d3q, self.d4q]
        flat = flat_map_expressions(robot, sea, *motion, inverse_dynamics=inverse_dynamics,
                                    stiffness=K)
        values = constraint_values({**dict(zip(FLAT_INPUTS, motion, strict=True)), **flat}, sea,
                                   stiffness=K)
        for name in ("tau", "dtau", "ddtau", "theta", "dtheta", "ddtheta", "u"):
            setattr(self, name, flat[name])
        self.spring_torque, self.deflection = values["spring_torque"], values["deflection"]
        #: every symbol of the stage point, in the order of the planner's point function
        self.symbols = ca.vertcat(*motion, self.stiffness_groups)
        #: the symbols a value at a node with a fixed state still depends on
        self.free_at_fixed_state = ca.vertcat(self.d4q, self.stiffness_groups)
        self._twists = None
        self._frames = {}

    def frame(self, name: str) -> Frame:
        """A frame of the robot at this stage point.

        Parameters
        ----------
        name : str
            A frame of the robot's Pinocchio model (e.g. ``"panda_hand"``) or a joint name
            (that link's body frame).

        Returns
        -------
        Frame
            Its position, rotation, velocity, angular velocity, acceleration and jerk.

        Raises
        ------
        ValueError
            Naming the frame if the robot has no such frame or it is fixed to the base.
        """
        if name in self._frames:
            return self._frames[name]
        link, R_f, t_f = self.robot.frame_placement(name)
        if self._twists is None:  # Algorithm 1 once for every frame: motors, V, V', V''
            _, body, _, twists = forward_recursion(self.robot, [self.q, self.dq, self.ddq,
                                                                self.d3q], 2)
            self._twists = body, twists
        body, twists = self._twists
        R_i, t_i = algebra.motor_rotation_translation(body[link])
        p = ca.mtimes(R_i, ca.DM(t_f)) + t_i
        R = ca.mtimes(R_i, ca.DM(R_f))
        (w, v), (dw, dv), (ddw, ddv) = ((V[:3], V[3:]) for V in twists[link])
        vel = v + ca.cross(w, p)
        acc = dv + ca.cross(dw, p) + ca.cross(w, vel)
        jerk = ddv + ca.cross(ddw, p) + 2 * ca.cross(dw, vel) + ca.cross(w, acc)
        frame = Frame(name, link, p, R, vel, w, acc, jerk)
        self._frames[name] = frame
        return frame


@dataclass
class Constraint:
    """``lower <= expr <= upper`` elementwise (expr a column of SX; bounds of its size, +-inf:
    no bound)."""

    expr: ca.SX
    lower: np.ndarray
    upper: np.ndarray


def bounded(lower, expr, upper) -> Constraint:
    """The double-sided constraint ``lower <= expr <= upper``, for :meth:`ocp.Problem.subject_to`.

    Parameters
    ----------
    lower, upper : float or array_like
        Bounds, scalars or of the size of ``expr`` (+-inf: none).
    expr : casadi.SX
        An expression of the problem's signals.

    Returns
    -------
    Constraint
        The constraint.
    """

    expr = _column(expr, "bounded(expr)")
    size = expr.shape[0]
    lo, hi = (np.broadcast_to(np.asarray(b, dtype=float).reshape(-1), (size,)).copy()
              for b in (lower, upper))
    return Constraint(expr, lo, hi)


def _column(expr, what: str) -> ca.SX:
    if isinstance(expr, (ca.MX, ca.DM)) or not isinstance(expr, ca.SX):
        raise ValueError(f"{what} must be a casadi.SX expression of the problem's signals, got "
                         f"{type(expr).__name__}")
    return ca.vec(expr)


def parse_constraint(constraint, name: str) -> Constraint:
    """A :class:`Constraint` from an SX comparison (``a <= b``, ``a >= b``, ``a == b``,
    elementwise; a constant side becomes the bound) or a :func:`bounded`."""
    if isinstance(constraint, Constraint):
        return constraint
    if isinstance(constraint, (bool, np.bool_)):
        raise ValueError(f"constraint '{name}' is a constant ({constraint}), not an expression "
                         "of the problem's signals")
    c = _column(constraint, f"constraint '{name}'")
    exprs, lo, hi = [], [], []
    for i in range(c.shape[0]):
        e = c[i]
        if e.is_op(ca.OP_LE) or e.is_op(ca.OP_LT):
            a, b = e.dep(0), e.dep(1)  # a <= b
            if a.is_constant():
                exprs.append(b), lo.append(float(a)), hi.append(np.inf)
            elif b.is_constant():
                exprs.append(a), lo.append(-np.inf), hi.append(float(b))
            else:
                exprs.append(a - b), lo.append(-np.inf), hi.append(0.0)
        elif e.is_op(ca.OP_EQ):
            a, b = e.dep(0), e.dep(1)
            if a.is_constant() or b.is_constant():
                value, other = (float(a), b) if a.is_constant() else (float(b), a)
                exprs.append(other), lo.append(value), hi.append(value)
            else:
                exprs.append(a - b), lo.append(0.0), hi.append(0.0)
        else:
            raise ValueError(f"constraint '{name}' entry {i} is not a comparison (<=, >=, ==); "
                             "write e.g. hand.position[2] >= 0.3, or ocp.bounded(lo, expr, hi)")
    return Constraint(ca.vertcat(*exprs), np.array(lo), np.array(hi))
