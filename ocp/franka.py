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

import tempfile
from pathlib import Path

import numpy as np

import pga_casadi as pc

from .mpc import MPCOptions, Reference, TrackingMPC, load_reference
from .mpc.estimator import EstimatorOptions
from .plant import ElasticJointPlant, with_payload
from .problem import PointToPoint
from .sea import SEAParameters

__all__ = [
    "panda_robot", "panda_sea", "panda_point_to_point", "panda_tracking_mpc", "mismatched_plant",
    "minimum_time_reference", "Q_MIN", "Q_MAX", "DQ_MAX", "DDQ_MAX", "D3Q_MAX", "TAU_MAX",
    "MOTOR_INERTIA", "STIFFNESS", "DEFLECTION_MAX", "Q_START", "Q_GOAL", "MIN_TIME_PLAN",
    "FLANGE_OFFSET", "PANDA_MPC_OPTIONS", "PANDA_LINK_NOISE", "PANDA_MOTOR_NOISE",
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


#: the cache of :func:`minimum_time_reference` the benchmarks and examples pass (relative to the
#: working directory)
MIN_TIME_PLAN = Path("results/panda_mpc/reference.npz")
#: the flange of the Panda in the frame of joint 7 [m]
FLANGE_OFFSET = (0.0, 0.0, 0.107)


#: [rad] the link-encoder noise the Panda's MPC is set up for (its envelope, no published value:
#: measure an arm's with :func:`ocp.mpc.encoder_noise` from a recording at rest)
PANDA_LINK_NOISE = 1e-4
#: [rad] the motor-encoder noise, joint side (a 21-bit encoder behind the gear: its quantum
#: 3.0e-6 rad is 0.9e-6 rad RMS)
PANDA_MOTOR_NOISE = 1e-6

#: The Panda's MPC settings for encoder-only state estimation (``docs/embedded-mpc.md``).
#: Joint 7 has K/M = 1.5e5 s^-2, so the flat state's jerk ``q3 = K/M (theta' - q') + ...`` turns
#: a deflection-rate error of 1e-3 rad/s into 150 rad/s^3. The filter weighs the encoders by
#: their noise, the link encoder's at three times :data:`PANDA_LINK_NOISE` (measured: set at the
#: noise itself the loop breaks when the noise triples), and has almost no process noise on the
#: link acceleration, so the link motion comes from the fine motor encoder through the model
#: and the spring rather than from differentiated link readings; the motor's acceleration noise
#: is larger, so the motor's motion comes partly from its fine encoder (which keeps an unknown
#: delay of 3 ms harmless); much larger (1 and more) and the filter explains an unknown payload
#: or friction by motor motion rather than by the disturbance torques (measured,
#: ``benchmarks/mpc_design.py``). The stiffness error is a bounded, almost constant parameter; the initial
#: disturbance and stiffness deviations are small, since init takes them from the static
#: deflection (larger ones let the first innovations of a noisy link encoder kick the arm).
#: The inner loop's poles at -50 rad/s (the general default -200 turns the estimate's jerk
#: error into tens of Nm). The step's time budget keeps every call inside the 1 ms inner
#: period (with a clock given, ``CompiledMPC.set_clock`` or ``<name>_set_clock``).
PANDA_MPC_OPTIONS = dict(
    inner_bandwidth=50.0,
    step_time_budget=0.9e-3,
    estimator=EstimatorOptions(link_noise=3 * PANDA_LINK_NOISE, motor_noise=PANDA_MOTOR_NOISE,
                               acceleration_noise=0.01, motor_acceleration_noise=0.3,
                               link_disturbance_rate=0.5, motor_disturbance_rate=2.0,
                               stiffness_rate=0.001, stiffness_limit=0.3,
                               initial_disturbance=1.0, initial_stiffness=0.05),
)


def panda_tracking_mpc(horizon: int = 20, dt: float = 0.01, robot: pc.RobotModel | None = None,
                       sea: SEAParameters | None = None, **options) -> TrackingMPC:
    """The tracking MPC of the elastic Panda (:func:`panda_robot`, :func:`panda_sea`).

    Parameters
    ----------
    horizon : int
        Number of samples of the horizon.
    dt : float
        Sampling time [s].
    robot : pga_casadi.RobotModel, optional
        Default :func:`panda_robot`.
    sea : SEAParameters, optional
        Default :func:`panda_sea`.
    **options
        Further keyword arguments of :class:`ocp.mpc.MPCOptions`; they override
        :data:`PANDA_MPC_OPTIONS`.

    Returns
    -------
    TrackingMPC
        The controller.
    """
    robot = robot if robot is not None else panda_robot()
    sea = sea if sea is not None else panda_sea()
    return TrackingMPC(robot, sea, MPCOptions(horizon=horizon, dt=dt,
                                              **{**PANDA_MPC_OPTIONS, **options}))


def mismatched_plant(robot: pc.RobotModel, sea: SEAParameters, payload: float = 0.0,
                     stiffness_error: float = 0.0, motor_coulomb=None, motor_viscous=None,
                     link_damping=None) -> ElasticJointPlant:
    """The 'true' elastic Panda for closed-loop studies: the model's robot with what the model does not know.

    A point mass at the flange (:data:`FLANGE_OFFSET`, :func:`ocp.with_payload`), a stiffness
    error and the friction of a real drive (:class:`ocp.ElasticJointPlant`).

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The model's robot.
    sea : SEAParameters
        The model's actuators (K, B, D; limits are not used).
    payload : float
        The point mass at the flange [kg].
    stiffness_error : float
        Relative error of the stiffness: the plant's is ``(1 + stiffness_error) K``.
    motor_coulomb : float or array_like, shape (n,), optional
        Motor Coulomb friction [Nm]; None for none.
    motor_viscous : float or array_like, shape (n,), optional
        Motor viscous friction [Nm s/rad], on top of the model's D; None for none.
    link_damping : float or array_like, shape (n,), optional
        Link-side viscous friction [Nm s/rad]; None for none.

    Returns
    -------
    ElasticJointPlant
        The plant.

    Raises
    ------
    ValueError
        If a friction parameter is negative or of the wrong size (naming it).
    """
    damping = sea.motor_damping if motor_viscous is None else sea.motor_damping + motor_viscous
    true_sea = SEAParameters(robot.n, (1.0 + stiffness_error) * sea.stiffness,
                             sea.motor_inertia, damping)
    model = with_payload(robot.pinocchio_model, payload, FLANGE_OFFSET)
    return ElasticJointPlant(robot, true_sea, model, link_damping=link_damping,
                             motor_coulomb=motor_coulomb)


def minimum_time_reference(path: str | Path | None = None, t_start: float = 0.1) -> Reference:
    """The minimum-time plan of :func:`panda_point_to_point` (Franka's limits, the actuators of
    :func:`panda_sea`) as an exact MPC reference starting at ``t_start`` [s].

    Parameters
    ----------
    path : str or pathlib.Path, optional
        A cache of the plan (an ``.npz`` of :meth:`ocp.Solution.save`, e.g.
        :data:`MIN_TIME_PLAN`): read when it exists, else solved and written there. None: solved
        and nothing written.
    t_start : float
        Time of the plan's start in the reference [s] (rest before it).

    Returns
    -------
    ocp.mpc.Reference
        The plan's exact piecewise quartic.

    Raises
    ------
    OCPFailed
        If the plan has to be solved and the solver fails.
    """
    if path is not None and Path(path).exists():
        return load_reference(path, t_start=t_start)
    problem = panda_point_to_point()
    solution = problem.solve(problem.ruckig_guess())
    if path is not None:
        solution.save(Path(path))
        return load_reference(path, t_start=t_start)
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "plan.npz"
        solution.save(file)
        return load_reference(file, t_start=t_start)
