"""The Panda's MPC set-up: the tracking MPC, the mismatched plant and the minimum-time reference
of the elastic Panda of :mod:`ocp.panda` (its data, drives and tasks live there).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pga_casadi as pc

from .mpc import MPCOptions, Reference, TrackingMPC, load_reference
from .mpc.estimator import EstimatorOptions
from .panda import (  # noqa: F401 (the Panda's data, also reached through this module by its MPC users)
    D3Q_MAX,
    DDQ_MAX,
    DEFLECTION_MAX,
    DQ_MAX,
    MOTOR_INERTIA,
    Q_GOAL,
    Q_MAX,
    Q_MIN,
    Q_START,
    TAU_MAX,
    panda_robot,
)
from .panda import kinematics_bound_problem as panda_point_to_point
from .panda import stiff_sea as panda_sea
from .plant import ElasticJointPlant, with_payload
from .sea import SEAParameters

__all__ = [
    "panda_tracking_mpc", "mismatched_plant", "minimum_time_reference", "MIN_TIME_PLAN",
    "FLANGE_OFFSET", "PANDA_MPC_OPTIONS", "PANDA_LINK_NOISE", "PANDA_MOTOR_NOISE",
]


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
