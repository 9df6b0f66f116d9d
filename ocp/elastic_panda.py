"""The Franka Panda with series elastic actuators, as a robot with SEA is limited: the tasks of
the planning examples.

A robot with series elastic actuators has link-side limits of its own (the joint range, the
link speed) and the limits of its drives and springs: the motor torque u, the motor velocity
theta' and the spring deflection theta - q. The acceleration and jerk limits of Franka's
controller (``ocp.franka``) belong to its rigid-joint position controller, not to the
mechanics; :func:`min_time_problem` leaves them out unless ``rigid_controller_limits``.

Data (see docs/elastic-joint-planning.md): the Panda of example-robot-data, Franka's joint
range and joint velocity limits (used for both the link velocity and the motor velocity), the
motor torque limits ``|u| <= (87, 87, 87, 87, 12, 12, 12)`` Nm and the FR3's reflected rotor
inertias (``ocp.franka``). The Panda has no springs: we choose series elastic actuators of
K = 1000 Nm/rad on joints 1-4 and 300 Nm/rad on joints 5-7, inside the 1e2-3e3 Nm/rad range
of SEA, and a deflection range of +-0.05 rad (spring torque 50 / 15 Nm at full deflection).
The locked-link motor frequencies sqrt(K / B) are 41 and 38 rad/s (6.5 and 6.1 Hz).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import pga_casadi as pc

from . import franka
from .problem import PointToPoint, Problem
from .sea import SEAParameters

__all__ = ["panda_sea", "rigid_sea", "min_time_problem", "throw_problem", "STIFFNESS",
           "DEFLECTION_LIMIT", "RIGID_STIFFNESS", "THROW_JOINT", "THROW_Q4", "THROW_SPEED_FACTOR",
           "pick_place_problem", "PICK_PLACE", "TOOL_DOWN"]

#: spring stiffness K of the elastic Panda [Nm/rad], joints 1-7
STIFFNESS = np.array([1000.0, 1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0])
#: deflection range ``|theta - q| <= DEFLECTION_LIMIT`` [rad], every joint
DEFLECTION_LIMIT = 0.05
# A rigid drive for comparison: springs stiffer than anything the plan excites (the flat maps
# then give the rigid-body torque M q'' + c + g + B q'' up to 1e-6 relative).
#: stiffness [Nm/rad] of the rigid drives of :func:`rigid_sea`
RIGID_STIFFNESS = 1e7

# The throw: joint 4 (elbow) from the ready pose to q4 = -1.2 rad, arriving at
# THROW_SPEED_FACTOR times its motor velocity limit.
#: index of the thrown joint (joint 4, the elbow)
THROW_JOINT = 3
#: its position at the end of the throw [rad]
THROW_Q4 = -1.2
#: its link speed at the end of the throw, in units of its motor velocity limit
THROW_SPEED_FACTOR = 1.4


def panda_sea(stiffness=STIFFNESS, deflection_limit: float | None = DEFLECTION_LIMIT
              ) -> SEAParameters:
    """SEA of the elastic Panda (module docstring).

    Franka's motor torque limits and joint velocity limits (for the motor velocity), the FR3's
    reflected rotor inertias (:mod:`ocp.franka`), no motor damping.

    Parameters
    ----------
    stiffness : float or array_like, shape (7,)
        Overrides K [Nm/rad] (default :data:`STIFFNESS`).
    deflection_limit : float or array_like, shape (7,), optional
        Bound on ``|theta - q|`` [rad] (default :data:`DEFLECTION_LIMIT`); None for none.

    Returns
    -------
    SEAParameters
        For the 7 joints of the Panda.
    """
    return SEAParameters(7, stiffness=stiffness, motor_inertia=franka.MOTOR_INERTIA,
                         torque_limit=franka.TAU_MAX, motor_velocity_limit=franka.DQ_MAX,
                         deflection_limit=deflection_limit)


def rigid_sea() -> SEAParameters:
    """The same drives with rigid joints: K = :data:`RIGID_STIFFNESS` on every joint.

    No deflection limit: the springs do not move.

    Returns
    -------
    SEAParameters
        For the 7 joints of the Panda.
    """
    return panda_sea(np.full(7, RIGID_STIFFNESS), deflection_limit=None)


def min_time_problem(N: int = 100, robot: pc.RobotModel | None = None,
                     sea: SEAParameters | None = None, rigid_controller_limits: bool = False,
                     **kwargs) -> PointToPoint:
    """Minimum-time rest-to-rest motion ``franka.Q_START -> franka.Q_GOAL`` of the elastic Panda.

    Under the limits of a robot with SEA (module docstring): Franka's joint range and joint
    velocity limits on the link side, the SEA limits of ``sea``; one inner point per interval
    for the motor-side constraints. Solved with fatrop (from the ruckig guess), the faster
    solver on this task (docs/elastic-joint-planning.md); ``solver="ipopt"`` overrides.

    Parameters
    ----------
    N : int
        Number of intervals.
    robot : pga_casadi.RobotModel, optional
        Default :func:`ocp.franka.panda_robot`.
    sea : SEAParameters, optional
        Default :func:`panda_sea`.
    rigid_controller_limits : bool
        Add the acceleration and jerk limits of Franka's rigid-joint controller.
    **kwargs
        Go to :class:`ocp.PointToPoint` (and override the options above, the solver too).

    Returns
    -------
    PointToPoint
        The problem, not solved yet.
    """
    options = dict(position_limits=(franka.Q_MIN, franka.Q_MAX), velocity_limit=franka.DQ_MAX,
                   inner_points=1, solver="fatrop")
    if rigid_controller_limits:
        options.update(acceleration_limit=franka.DDQ_MAX, jerk_limit=franka.D3Q_MAX)
    options.update(kwargs)
    return PointToPoint(robot if robot is not None else franka.panda_robot(),
                        sea if sea is not None else panda_sea(), franka.Q_START, franka.Q_GOAL,
                        N=N, **options)


def throw_problem(N: int = 60, robot: pc.RobotModel | None = None,
                  sea: SEAParameters | None = None, speed_factor: float = THROW_SPEED_FACTOR,
                  **kwargs) -> PointToPoint:
    """The explosive task: joint 4 faster than its motor, in minimum time.

    Joint 4 goes from the ready pose ``franka.Q_START`` to :data:`THROW_Q4` and arrives with
    a link speed of ``speed_factor`` times its motor velocity limit, the other joints back at
    rest; the acceleration and jerk at the end are free. The link speed limit is raised to the
    target (a link may outrun its motor while the spring unloads, theta' = q' + tau' / K).

    Parameters
    ----------
    N : int
        Number of intervals.
    robot : pga_casadi.RobotModel, optional
        Default :func:`ocp.franka.panda_robot`.
    sea : SEAParameters, optional
        Default :func:`panda_sea`; its ``motor_velocity_limit`` sets the target speed.
    speed_factor : float
        Link speed of joint 4 at T in units of its motor velocity limit.
    **kwargs
        Go to :class:`ocp.PointToPoint` (and override the options above).

    Returns
    -------
    PointToPoint
        The problem, not solved yet.
    """
    sea = sea if sea is not None else panda_sea()
    q_goal = franka.Q_START.copy()
    q_goal[THROW_JOINT] = THROW_Q4
    dq_goal = np.zeros(7)
    dq_goal[THROW_JOINT] = speed_factor * sea.motor_velocity_limit[THROW_JOINT]
    link_speed = np.maximum(franka.DQ_MAX, np.abs(dq_goal))
    options = dict(position_limits=(franka.Q_MIN, franka.Q_MAX), velocity_limit=link_speed,
                   goal_derivatives=(dq_goal, None, None), inner_points=1)
    options.update(kwargs)
    return PointToPoint(robot if robot is not None else franka.panda_robot(), sea,
                        franka.Q_START, q_goal, N=N, **options)


#: the pick-and-place task of :func:`pick_place_problem` (base frame, m; the table the robot
#: stands on is z = 0)
PICK_PLACE = {"frame": "panda_hand_tcp", "table_top": 0.0, "clearance": 0.05,
              "pose_height": 0.06, "via_height": 0.20, "via_at": 0.8, "speed_limit": 1.0,
              "payload_mass": 1.0, "pick": (0.55, -0.35), "place": (0.45, 0.40)}
#: the tool's axes at the pick and place poses: z down, x along the base's x
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def pick_place_problem(N: int = 60, robot: pc.RobotModel | None = None, **kwargs) -> Problem:
    """Pick and place over a table in minimum time, as an :class:`ocp.Problem`.

    The elastic Panda carries ``PICK_PLACE["payload_mass"]`` kg at its tool centre point from a
    pick pose to a place pose, the tool pointing down 6 cm above the table at both (joint
    positions by the problem's inverse kinematics); the tool stays 5 cm above the table along
    the whole path, passes over the place pose 20 cm above the table at 80 % of the motion and
    moves at most 1.0 m/s; the joint and actuator limits of :func:`min_time_problem`.

    Parameters
    ----------
    N : int
        Number of intervals.
    robot : pga_casadi.RobotModel, optional
        Default :func:`ocp.franka.panda_robot`.
    **kwargs
        Go to :class:`ocp.Problem` (and override the options above).

    Returns
    -------
    Problem
        The problem with its terms, not solved yet.
    """
    task = PICK_PLACE
    robot = robot if robot is not None else franka.panda_robot()
    options = dict(position_limits=(franka.Q_MIN, franka.Q_MAX), velocity_limit=franka.DQ_MAX,
                   inner_points=1, payload=(task["payload_mass"], (0.0, 0.0, 0.0)),
                   payload_frame=task["frame"])
    options.update(kwargs)
    z = task["table_top"] + task["pose_height"]
    pick, place = np.array([*task["pick"], z]), np.array([*task["place"], z])
    seed = Problem(robot, panda_sea(), franka.Q_START, franka.Q_START, N=N, **options)
    q_pick = seed.inverse_kinematics(task["frame"], pick, TOOL_DOWN, q0=franka.Q_START)
    q_place = seed.inverse_kinematics(task["frame"], place, TOOL_DOWN, q0=q_pick)
    problem = Problem(robot, panda_sea(), q_pick, q_place, N=N, **options)
    tool = problem.frame(task["frame"])
    problem.subject_to(tool.position[2] >= task["table_top"] + task["clearance"],
                       name="above table")
    problem.subject_to(ca.sumsqr(tool.velocity) <= task["speed_limit"] ** 2, name="tool speed")
    above = place + [0.0, 0.0, task["via_height"] - task["pose_height"]]
    problem.via(task["via_at"], frame=task["frame"], position=above, name="above place")
    return problem
