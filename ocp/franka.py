"""The Franka Emika Panda with series elastic actuators: limits and a standard task.

Shared by the Panda examples, tests and benchmarks (planning and MPC) so that they use the
same robot, actuators and motion.

Numbers (with their sources in ``docs/reference/franka-panda.md``):

* joint position, velocity, acceleration and jerk limits: Franka's "FER/Panda" joint-space
  control parameters;
* motor torque limits ``|u| <= (87, 87, 87, 87, 12, 12, 12)`` Nm (Franka's tau_max);
* reflected rotor inertias B = (0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055) kg m^2
  (FR3, as published with Drake's Franka description).

The Panda has no published joint stiffness. We choose series elastic actuators of
K = 3000 Nm/rad on joints 1-4 and 1000 Nm/rad on joints 5-7 (inside the SEA range 1e2-3e3
Nm/rad of the reference): locked-link motor frequencies sqrt(K/B) of 70 rad/s (11 Hz), low
enough that a rigid-body plan makes the arm ring. The motor velocity limit is the joint
velocity limit, the spring deflection limit 0.05 rad.
"""

from __future__ import annotations

import numpy as np

import pga_casadi as pc

from .problem import PointToPoint
from .sea import SEAParameters

__all__ = [
    "panda_robot", "panda_sea", "panda_point_to_point", "Q_MIN", "Q_MAX", "DQ_MAX", "DDQ_MAX",
    "D3Q_MAX", "TAU_MAX", "MOTOR_INERTIA", "STIFFNESS", "DEFLECTION_MAX", "Q_START", "Q_GOAL",
]

#: lower joint position limits [rad]
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
#: upper joint position limits [rad]
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: joint velocity limits [rad/s] (also the motor velocity limits)
DQ_MAX = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
#: joint acceleration limits [rad/s^2] of Franka's controller
DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: joint jerk limits [rad/s^3] of Franka's controller
D3Q_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
#: motor torque limits [Nm] (Franka's tau_max)
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: reflected rotor inertias B [kg m^2] (FR3)
MOTOR_INERTIA = np.array([0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055])
#: the chosen spring stiffness K [Nm/rad]
STIFFNESS = np.array([3000.0, 3000.0, 3000.0, 3000.0, 1000.0, 1000.0, 1000.0])
#: spring deflection limit ``|theta - q|`` [rad]
DEFLECTION_MAX = 0.05

# The task: from the usual "ready" pose to a pose across the workspace, both inside the limits.
#: start of the task: the usual "ready" pose [rad]
Q_START = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: goal of the task: a pose across the workspace [rad]
Q_GOAL = np.array([1.2, 0.2, -0.6, -1.4, 0.8, 2.2, -0.4])


def panda_robot() -> pc.RobotModel:
    """The 7-joint Panda of example-robot-data (fingers locked).

    Returns
    -------
    pga_casadi.RobotModel
        The robot, joints 1-7.
    """
    return pc.RobotModel.from_example_robot_data("panda")


def panda_sea(stiffness=STIFFNESS) -> SEAParameters:
    """SEA parameters of the elastic Panda (module docstring).

    Motor inertias :data:`MOTOR_INERTIA`, torque limits :data:`TAU_MAX`, motor velocity limits
    :data:`DQ_MAX`, deflection limit :data:`DEFLECTION_MAX`, no motor damping.

    Parameters
    ----------
    stiffness : float or array_like, shape (7,)
        Overrides K [Nm/rad] (default :data:`STIFFNESS`).

    Returns
    -------
    SEAParameters
        For the 7 joints of the Panda.
    """
    return SEAParameters(7, stiffness=stiffness, motor_inertia=MOTOR_INERTIA,
                         torque_limit=TAU_MAX, motor_velocity_limit=DQ_MAX,
                         deflection_limit=DEFLECTION_MAX)


def panda_point_to_point(N: int = 60, robot: pc.RobotModel | None = None,
                         sea: SEAParameters | None = None, **kwargs) -> PointToPoint:
    """Minimum-time rest-to-rest motion ``Q_START -> Q_GOAL`` under Franka's limits.

    Joint range :data:`Q_MIN`, :data:`Q_MAX`, velocity, acceleration and jerk limits
    :data:`DQ_MAX`, :data:`DDQ_MAX`, :data:`D3Q_MAX`, and the SEA limits of ``sea``.

    Parameters
    ----------
    N : int
        Number of intervals.
    robot : pga_casadi.RobotModel, optional
        Default :func:`panda_robot`.
    sea : SEAParameters, optional
        Default :func:`panda_sea`.
    **kwargs
        Go to :class:`ocp.PointToPoint` (e.g. ``objective``, ``solver_options``), overriding
        the limits above.

    Returns
    -------
    PointToPoint
        The problem, not solved yet.
    """
    robot = robot if robot is not None else panda_robot()
    sea = sea if sea is not None else panda_sea()
    options = dict(position_limits=(Q_MIN, Q_MAX), velocity_limit=DQ_MAX,
                   acceleration_limit=DDQ_MAX, jerk_limit=D3Q_MAX)
    options.update(kwargs)
    return PointToPoint(robot, sea, Q_START, Q_GOAL, N=N, **options)
