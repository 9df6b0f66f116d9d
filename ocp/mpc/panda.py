"""The embedded MPC set up for the elastic Panda: its options, its plant with model errors, its task.

The Panda's data (limits, actuators, the task ``Q_START -> Q_GOAL``) are in :mod:`ocp.panda`;
this module holds what the MPC adds to them: :data:`PANDA_MPC_OPTIONS` (chosen by measurement,
``docs/embedded-mpc.md``), :func:`panda_tracking_mpc`, :func:`mismatched_plant` (the "true"
arm of closed-loop studies) and :func:`minimum_time_reference` (the minimum-time plan as an
exact reference, cached in the user's cache directory). Importing it computes nothing and
writes nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

import pga_casadi as pc

from ..compiled import cache_directory
from ..panda import kinematics_bound_problem, panda_robot, stiff_sea
from ..plant import ElasticJointPlant
from ..sea import SEAParameters
from .estimator import EstimatorOptions
from .formulation import MPCOptions, TrackingMPC
from .reference import Reference, load_reference

__all__ = [
    "PANDA_LINK_NOISE", "PANDA_MOTOR_NOISE", "PANDA_MPC_OPTIONS", "FLANGE_OFFSET",
    "panda_tracking_mpc", "mismatched_plant", "minimum_time_reference", "reference_cache",
]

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
#: their noise, the link encoder's at three times :data:`PANDA_LINK_NOISE` (set at the noise
#: itself the loop breaks when the noise triples), and has almost no process noise on the link
#: acceleration, so the link motion comes from the fine motor encoder through the model and the
#: spring rather than from differentiated link readings; the motor's acceleration noise is
#: larger, so the motor's motion comes partly from its fine encoder (which keeps an unknown
#: delay of 3 ms harmless); much larger (1 and more) and the filter explains an unknown payload
#: or friction by motor motion rather than by the disturbance torques (``benchmarks/mpc_design.py``).
#: The stiffness error is a bounded, almost constant parameter; the initial disturbance and
#: stiffness deviations are small, since init takes them from the static deflection (larger
#: ones let the first innovations of a noisy link encoder kick the arm). The inner loop's poles
#: at -50 rad/s (the general default -200 turns the estimate's jerk error into tens of Nm).
#: The innovation monitor's link bound 0.5: the filter is told 3x the envelope's link noise, so
#: at the envelope the link ratio is about 1/9, at 3x the envelope about 1 (``benchmarks/mpc.py``
#: records the monitor). Move blocking (9 snap blocks of 1, 1, 1, 1, 2, 2, 3, 4, 5 samples)
#: and the step's time budget keep every call inside the 1 ms inner period
#: (``benchmarks/mpc.py``; the budget needs a clock, ``CompiledMPC.set_clock`` or
#: ``<name>_set_clock``).
PANDA_MPC_OPTIONS = dict(
    inner_bandwidth=50.0,
    step_budget_seconds=0.9e-3,
    move_blocks=(1, 1, 1, 1, 2, 2, 3, 4, 5),
    envelope_limit=(0.5, 1.0),
    estimator=EstimatorOptions(link_noise=3 * PANDA_LINK_NOISE, motor_noise=PANDA_MOTOR_NOISE,
                               acceleration_noise=0.01, motor_acceleration_noise=0.3,
                               link_disturbance_rate=0.5, motor_disturbance_rate=2.0,
                               stiffness_rate=0.001, stiffness_limit=0.3,
                               initial_disturbance=1.0, initial_stiffness=0.05),
)


def panda_tracking_mpc(horizon: int = 20, dt: float = 0.01, robot: pc.RobotModel | None = None,
                       sea: SEAParameters | None = None, **options) -> TrackingMPC:
    """The tracking MPC of the elastic Panda (:func:`ocp.panda.panda_robot`,
    :func:`ocp.panda.stiff_sea`) with :data:`PANDA_MPC_OPTIONS`.

    Parameters
    ----------
    horizon : int
        Number of samples of the horizon.
    dt : float
        Sampling time [s].
    robot : pga_casadi.RobotModel, optional
        Default :func:`ocp.panda.panda_robot`.
    sea : SEAParameters, optional
        Default :func:`ocp.panda.stiff_sea`.
    **options
        Further keyword arguments of :class:`ocp.mpc.MPCOptions`; they override
        :data:`PANDA_MPC_OPTIONS` (a ``horizon`` other than 20 needs its own ``move_blocks``).

    Returns
    -------
    TrackingMPC
        The controller.
    """
    robot = robot if robot is not None else panda_robot()
    sea = sea if sea is not None else stiff_sea()
    merged = {**PANDA_MPC_OPTIONS, **options}
    if horizon != 20 and "move_blocks" not in options:
        merged["move_blocks"] = None
    return TrackingMPC(robot, sea, MPCOptions(horizon=horizon, dt=dt, **merged))


def mismatched_plant(robot: pc.RobotModel, sea: SEAParameters, payload: pc.Payload | None = None,
                     stiffness_error: float = 0.0, motor_coulomb=None, motor_viscous=None,
                     link_damping=None) -> ElasticJointPlant:
    """The 'true' elastic Panda for closed-loop studies: the model's robot with what the model does not know.

    A payload (e.g. ``pga_casadi.Payload(1.0, FLANGE_OFFSET)``, a point mass at the flange), a
    stiffness error and the friction of a real drive (:class:`ocp.ElasticJointPlant`).

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The model's robot.
    sea : SEAParameters
        The model's actuators (K, B, D; limits are not used).
    payload : pga_casadi.Payload, optional
        The body the model does not know (its frame: default the last link's); None for none.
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
    TypeError
        If ``payload`` is not a :class:`pga_casadi.Payload` (or None).
    ValueError
        If a friction parameter is negative or of the wrong size (naming it).
    """
    if payload is not None and not isinstance(payload, pc.Payload):
        raise TypeError("payload must be a pga_casadi.Payload or None, got "
                        f"{type(payload).__name__} (a point mass at the flange: "
                        "pga_casadi.Payload(mass, FLANGE_OFFSET))")
    damping = sea.motor_damping if motor_viscous is None else sea.motor_damping + motor_viscous
    true_sea = SEAParameters(robot.n, (1.0 + stiffness_error) * sea.stiffness,
                             sea.motor_inertia, damping)
    model = (payload.attach_pinocchio(robot.require_pinocchio()) if payload is not None
             else robot.pinocchio_model)
    return ElasticJointPlant(robot, true_sea, model, link_damping=link_damping,
                             motor_coulomb=motor_coulomb)


def reference_cache() -> Path:
    """Where :func:`minimum_time_reference` caches the plan by default. Nothing is created.

    Returns
    -------
    pathlib.Path
        ``<cache>/panda_mpc/min_time_plan.npz`` in the user cache directory
        (:func:`ocp.compiled.cache_directory`: ``$PGA_CASADI_CACHE``,
        ``$XDG_CACHE_HOME/pga-casadi`` or ``~/.cache/pga-casadi``).
    """
    return cache_directory() / "panda_mpc" / "min_time_plan.npz"


def minimum_time_reference(path: str | os.PathLike | None = None, t_start: float = 0.1,
                           cache: bool = True) -> Reference:
    """The minimum-time plan of :func:`ocp.panda.kinematics_bound_problem` (Franka's limits, the
    actuators of :func:`ocp.panda.stiff_sea`) as an exact MPC reference starting at
    ``t_start`` [s].

    Parameters
    ----------
    path : str or os.PathLike, optional
        The plan's file (an ``.npz`` of :meth:`ocp.Solution.save`): read when it exists, else
        solved and written there. Default :func:`reference_cache` (with ``cache``).
    t_start : float
        Time of the plan's start in the reference [s] (rest before it).
    cache : bool
        Without ``path``: read and write :func:`reference_cache`; False: solve, write nothing.

    Returns
    -------
    ocp.mpc.Reference
        The plan's exact piecewise quartic (:meth:`Reference.from_trajectory`; read back from
        the file when one is written, as the file holds the left limits at the last node).

    Raises
    ------
    OCPFailed
        If the plan has to be solved and the solver fails.
    """
    if path is None and cache:
        path = reference_cache()
    if path is not None and Path(path).exists():
        return load_reference(path, t_start=t_start)
    problem = kinematics_bound_problem()
    solution = problem.solve(problem.ruckig_guess())
    if path is None:
        return Reference.from_trajectory(solution, t_start=t_start)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    solution.save(Path(path))
    return load_reference(path, t_start=t_start)  # the same reference as a later cache hit
