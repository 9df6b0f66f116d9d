"""The Franka Emika Panda with series elastic actuators: its data, its drives and its planning tasks.

One module for the Panda the examples, tests, benchmarks and studies use (sources of every
number in ``docs/reference/franka-panda.md``):

* the arm: the 7-joint Panda of example-robot-data (:func:`panda_robot`; inertial parameters
  of Gaz et al. 2019);
* Franka's joint range and joint velocity limits (:data:`Q_MIN`, :data:`Q_MAX`,
  :data:`DQ_MAX`; the motor velocity limits are the joint velocity limits), the acceleration
  and jerk limits of Franka's rigid-joint controller (:data:`DDQ_MAX`, :data:`D3Q_MAX`: limits
  of that controller, not of the mechanics), the motor torque limits (:data:`TAU_MAX`,
  Franka's tau_max) and the FR3's reflected rotor inertias (:data:`MOTOR_INERTIA`, Drake's
  Franka description);
* the drives: the Panda has no springs and no published stiffness, so the elastic Panda's
  springs are chosen inside the 1e2-3e3 Nm/rad range of series elastic actuators, with a
  deflection range of +-0.05 rad (:data:`DEFLECTION_MAX`):

  - :func:`stiff_sea`, K = :data:`K_STIFF` = 3000 Nm/rad on joints 1-4 and 1000 Nm/rad on
    joints 5-7: locked-link motor frequencies sqrt(K/B) of about 70 rad/s (11 Hz), low enough
    that a rigid-body plan makes the arm ring; the MPC's and the kinematics-bound task's;
  - :func:`compliant_sea`, K = :data:`K_COMPLIANT` = 1000 / 300 Nm/rad: sqrt(K/B) of 41 and
    38 rad/s (6.5 and 6.1 Hz), soft enough that the drives and springs bind before Franka's
    kinematic limits; the SEA-bound tasks';
  - :func:`rigid_sea`, springs of :data:`K_RIGID` on every joint, the rigid comparison;

* the tasks, minimum-time rest-to-rest motions from the "ready" pose :data:`Q_START`:
  :func:`kinematics_bound_problem` (Franka's controller limits), :func:`min_time_problem` (the
  limits of a robot with SEA), :func:`throw_problem` and :func:`pick_place_problem`.

Importing this module builds nothing, writes nothing and imports no controller.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import pga_casadi as pc

from .problem import PointToPoint, Problem
from .sea import SEAParameters

__all__ = [
    "panda_robot", "panda_sea", "stiff_sea", "compliant_sea", "rigid_sea",
    "kinematics_bound_problem", "min_time_problem", "throw_problem", "pick_place_problem",
    "Q_MIN", "Q_MAX", "DQ_MAX", "DDQ_MAX", "D3Q_MAX", "TAU_MAX", "MOTOR_INERTIA",
    "K_STIFF", "K_COMPLIANT", "K_RIGID", "DEFLECTION_MAX", "Q_START", "Q_GOAL",
    "THROW_JOINT", "THROW_Q4", "THROW_SPEED_FACTOR", "PICK_PLACE", "TOOL_DOWN",
]

#: lower joint position limits [rad] (Franka's FER/Panda joint-space parameters)
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
#: upper joint position limits [rad]
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
#: joint velocity limits [rad/s] (also the motor velocity limits)
DQ_MAX = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
#: joint acceleration limits [rad/s^2] of Franka's rigid-joint controller
DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: joint jerk limits [rad/s^3] of Franka's rigid-joint controller
D3Q_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
#: motor torque limits [Nm] (Franka's tau_max)
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: reflected rotor inertias B [kg m^2] (FR3)
MOTOR_INERTIA = np.array([0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055])

#: spring stiffness K [Nm/rad] of the stiff drives (:func:`stiff_sea`)
K_STIFF = np.array([3000.0, 3000.0, 3000.0, 3000.0, 1000.0, 1000.0, 1000.0])
#: spring stiffness K [Nm/rad] of the compliant drives (:func:`compliant_sea`)
K_COMPLIANT = np.array([1000.0, 1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0])
# Springs stiffer than anything a plan excites: the flat maps then give the rigid-body torque
# M q'' + c + g + B q'' up to 1e-6 relative.
#: spring stiffness K [Nm/rad] of the rigid comparison drives (:func:`rigid_sea`), every joint
K_RIGID = 1e7
#: spring deflection limit ``|theta - q|`` [rad], every joint
DEFLECTION_MAX = 0.05

#: start of the tasks: the usual "ready" pose [rad]
Q_START = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: goal of the point-to-point tasks: a pose across the workspace [rad]
Q_GOAL = np.array([1.2, 0.2, -0.6, -1.4, 0.8, 2.2, -0.4])

# The throw: joint 4 (elbow) from the ready pose to q4 = -1.2 rad, arriving at
# THROW_SPEED_FACTOR times its motor velocity limit.
#: index of the thrown joint (joint 4, the elbow)
THROW_JOINT = 3
#: its position at the end of the throw [rad]
THROW_Q4 = -1.2
#: its link speed at the end of the throw, in units of its motor velocity limit
THROW_SPEED_FACTOR = 1.4

#: the pick-and-place task of :func:`pick_place_problem` (base frame, m; the table the robot
#: stands on is z = 0)
PICK_PLACE = {"frame": "panda_hand_tcp", "table_top": 0.0, "clearance": 0.05,
              "pose_height": 0.06, "via_height": 0.20, "via_at": 0.8, "speed_limit": 1.0,
              "payload_mass": 1.0, "pick": (0.55, -0.35), "place": (0.45, 0.40)}
#: the tool's axes at the pick and place poses: z down, x along the base's x
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def panda_robot() -> pc.RobotModel:
    """The 7-joint Panda of example-robot-data (fingers locked).

    Returns
    -------
    pga_casadi.RobotModel
        The robot, joints 1-7.
    """
    return pc.RobotModel.from_example_robot_data("panda")


def panda_sea(stiffness, deflection_limit: float | None = DEFLECTION_MAX) -> SEAParameters:
    """Franka's drives with springs of ``stiffness``: motor inertias :data:`MOTOR_INERTIA`,
    torque limits :data:`TAU_MAX`, motor velocity limits :data:`DQ_MAX`, no motor damping.

    Parameters
    ----------
    stiffness : float or array_like, shape (7,)
        Spring stiffness K [Nm/rad].
    deflection_limit : float or array_like, shape (7,), optional
        Bound on ``|theta - q|`` [rad] (default :data:`DEFLECTION_MAX`); None for none.

    Returns
    -------
    SEAParameters
        For the 7 joints of the Panda.
    """
    return SEAParameters(7, stiffness=stiffness, motor_inertia=MOTOR_INERTIA,
                         torque_limit=TAU_MAX, motor_velocity_limit=DQ_MAX,
                         deflection_limit=deflection_limit)


def stiff_sea() -> SEAParameters:
    """The stiff drives (module docstring), those of the MPC and :func:`kinematics_bound_problem`.

    Returns
    -------
    SEAParameters
        :func:`panda_sea` with K = :data:`K_STIFF`.
    """
    return panda_sea(K_STIFF)


def compliant_sea() -> SEAParameters:
    """The compliant drives (module docstring): their springs bind before Franka's kinematic
    limits, in :func:`min_time_problem`, :func:`throw_problem` and :func:`pick_place_problem`.

    Returns
    -------
    SEAParameters
        :func:`panda_sea` with K = :data:`K_COMPLIANT`, deflection limit :data:`DEFLECTION_MAX`.
    """
    return panda_sea(K_COMPLIANT)


def rigid_sea() -> SEAParameters:
    """Franka's drives with rigid joints, to compare a rigid-body plan with.

    Returns
    -------
    SEAParameters
        K = :data:`K_RIGID` on every joint and no deflection limit (the springs do not move).
    """
    return panda_sea(np.full(7, K_RIGID), deflection_limit=None)


def _rest_to_rest(robot, sea, q_goal, N: int, options: dict, kwargs: dict) -> PointToPoint:
    """``Q_START -> q_goal`` on ``robot`` (default :func:`panda_robot`) with ``options``,
    overridden by the caller's ``kwargs``."""
    options.update(kwargs)
    return PointToPoint(robot if robot is not None else panda_robot(), sea, Q_START, q_goal,
                        N=N, **options)


def kinematics_bound_problem(N: int = 60, robot: pc.RobotModel | None = None,
                             sea: SEAParameters | None = None, **kwargs) -> PointToPoint:
    """Minimum-time rest-to-rest motion ``Q_START -> Q_GOAL`` under Franka's controller limits.

    Joint range :data:`Q_MIN`, :data:`Q_MAX`, velocity, acceleration and jerk limits
    :data:`DQ_MAX`, :data:`DDQ_MAX`, :data:`D3Q_MAX`, and the SEA limits of ``sea``; with
    the stiff drives the kinematic limits decide T.

    Parameters
    ----------
    N : int
        Number of intervals of the plan over [0, T].
    robot, sea : pga_casadi.RobotModel, SEAParameters, optional
        The arm and its drives, default :func:`panda_robot` and :func:`stiff_sea`.
    **kwargs
        Go to :class:`ocp.PointToPoint` (e.g. ``objective``, ``solver_options``), overriding
        the limits above.

    Returns
    -------
    PointToPoint
        The problem, not solved yet.
    """
    options = dict(position_limits=(Q_MIN, Q_MAX), velocity_limit=DQ_MAX,
                   acceleration_limit=DDQ_MAX, jerk_limit=D3Q_MAX)
    return _rest_to_rest(robot, sea if sea is not None else stiff_sea(), Q_GOAL, N, options, kwargs)


def min_time_problem(N: int = 100, robot: pc.RobotModel | None = None,
                     sea: SEAParameters | None = None, rigid_controller_limits: bool = False,
                     **kwargs) -> PointToPoint:
    """Minimum-time rest-to-rest motion ``Q_START -> Q_GOAL`` under the limits of a robot with SEA.

    A robot with series elastic actuators has link-side limits of its own (Franka's joint
    range and joint velocity limits) and the limits of its drives and springs (motor torque,
    motor velocity, deflection: those of ``sea``); one inner point per interval for the
    motor-side constraints. The acceleration and jerk limits of Franka's controller belong to
    its rigid-joint position controller, not to the mechanics: they are left out unless
    ``rigid_controller_limits``. Solved with fatrop (from the ruckig guess), the faster solver
    on this task (docs/elastic-joint-planning.md); ``solver="ipopt"`` overrides.

    Parameters
    ----------
    N : int
        Number of intervals.
    robot, sea : pga_casadi.RobotModel, SEAParameters, optional
        The arm and its drives, default :func:`panda_robot` and :func:`compliant_sea`.
    rigid_controller_limits : bool
        Add the acceleration and jerk limits of Franka's rigid-joint controller.
    **kwargs
        Go to :class:`ocp.PointToPoint` (and override the options above, the solver too).

    Returns
    -------
    PointToPoint
        The problem, not solved yet.
    """
    options = dict(position_limits=(Q_MIN, Q_MAX), velocity_limit=DQ_MAX,
                   inner_points=1, solver="fatrop")
    if rigid_controller_limits:
        options.update(acceleration_limit=DDQ_MAX, jerk_limit=D3Q_MAX)
    return _rest_to_rest(robot, sea if sea is not None else compliant_sea(), Q_GOAL, N, options, kwargs)


def throw_problem(N: int = 60, robot: pc.RobotModel | None = None,
                  sea: SEAParameters | None = None, speed_factor: float = THROW_SPEED_FACTOR,
                  **kwargs) -> PointToPoint:
    """The explosive task: joint 4 faster than its motor, in minimum time.

    Joint 4 goes from the ready pose :data:`Q_START` to :data:`THROW_Q4` and arrives with a
    link speed of ``speed_factor`` times its motor velocity limit, the other joints back at
    rest; the acceleration and jerk at the end are free. The link speed limit is raised to the
    target (a link may outrun its motor while the spring unloads, theta' = q' + tau' / K).

    Parameters
    ----------
    N : int
        Number of intervals.
    robot, sea : pga_casadi.RobotModel, SEAParameters, optional
        The arm and its drives, default :func:`panda_robot` and :func:`compliant_sea`; the
        drives' ``motor_velocity_limit`` sets the target speed.
    speed_factor : float
        Link speed of joint 4 at T in units of its motor velocity limit.
    **kwargs
        Go to :class:`ocp.PointToPoint` (and override the options above).

    Returns
    -------
    PointToPoint
        The problem, not solved yet.
    """
    sea = sea if sea is not None else compliant_sea()
    q_goal = Q_START.copy()
    q_goal[THROW_JOINT] = THROW_Q4
    dq_goal = np.zeros(7)
    dq_goal[THROW_JOINT] = speed_factor * sea.motor_velocity_limit[THROW_JOINT]
    link_speed = np.maximum(DQ_MAX, np.abs(dq_goal))
    options = dict(position_limits=(Q_MIN, Q_MAX), velocity_limit=link_speed,
                   goal_derivatives=(dq_goal, None, None), inner_points=1)
    return _rest_to_rest(robot, sea, q_goal, N, options, kwargs)


def pick_place_problem(N: int = 60, robot: pc.RobotModel | None = None, **kwargs) -> Problem:
    """Pick and place over a table in minimum time, as an :class:`ocp.Problem`.

    The Panda with the compliant drives carries ``PICK_PLACE["payload_mass"]`` kg at its tool
    centre point from a pick pose to a place pose, the tool pointing down 6 cm above the
    table at both (joint positions by the problem's inverse kinematics); the tool stays 5 cm
    above the table along the whole path, passes over the place pose 20 cm above the table at
    80 % of the motion and moves at most 1.0 m/s; the joint and actuator limits of
    :func:`min_time_problem`.

    Parameters
    ----------
    N : int
        Number of intervals.
    robot : pga_casadi.RobotModel, optional
        Default :func:`panda_robot`.
    **kwargs
        Go to :class:`ocp.Problem` (and override the options above).

    Returns
    -------
    Problem
        The problem with its terms, not solved yet.
    """
    task = PICK_PLACE
    robot = robot if robot is not None else panda_robot()
    options = dict(position_limits=(Q_MIN, Q_MAX), velocity_limit=DQ_MAX, inner_points=1,
                   payload=pc.Payload(task["payload_mass"], frame=task["frame"]))
    options.update(kwargs)
    z = task["table_top"] + task["pose_height"]
    pick, place = np.array([*task["pick"], z]), np.array([*task["place"], z])
    seed = Problem(robot, compliant_sea(), Q_START, Q_START, N=N, **options)
    q_pick = seed.inverse_kinematics(task["frame"], pick, TOOL_DOWN, q0=Q_START)
    q_place = seed.inverse_kinematics(task["frame"], place, TOOL_DOWN, q0=q_pick)
    problem = Problem(robot, compliant_sea(), q_pick, q_place, N=N, **options)
    tool = problem.frame(task["frame"])
    problem.subject_to(tool.position[2] >= task["table_top"] + task["clearance"],
                       name="above table")
    problem.subject_to(ca.sumsqr(tool.velocity) <= task["speed_limit"] ** 2, name="tool speed")
    above = place + [0.0, 0.0, task["via_height"] - task["pose_height"]]
    problem.via(task["via_at"], frame=task["frame"], position=above, name="above place")
    return problem
