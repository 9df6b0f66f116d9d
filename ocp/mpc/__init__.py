"""Embedded tracking MPC for robots with series elastic actuators, in the flat coordinates.

For Spong's elastic-joint model (:mod:`ocp.sea`) the link positions q are flat outputs: with
the flat state ``x = (q, q', q'', q''')`` and the input ``v = q''''`` the dynamics are the exact
chain of four integrators per joint, the MPC's prediction model. The package, in the order
data flows through it:

* :mod:`ocp.mpc.estimator`: the Kalman filter from the encoders ``y = (q, theta)`` (2n) to the
  state estimate, :class:`EstimatorOptions` and :func:`encoder_noise` (its noise from data);
* :mod:`ocp.mpc.flat_state`: the estimated state ``(q, q', theta, theta')`` to the flat state;
* :mod:`ocp.mpc.reference`: reference trajectories (the exact piecewise quartic of a plan);
* :mod:`ocp.mpc.formulation`: :class:`MPCOptions` and :class:`TrackingMPC`, its CasADi
  Functions and the condensed QP with a constant Hessian;
* :mod:`ocp.mpc.controller`: :class:`MPCController`, the real-time iteration in Python, the
  same contract as the C driver;
* :mod:`ocp.mpc.status`: :class:`MPCStatus`, what a step did and which torque it returned;
* :mod:`ocp.mpc.export`: :func:`export_mpc` (one C99 file, :class:`MPCExport`),
  :func:`compile_mpc`, :class:`CompiledMPC` (ctypes); the C sources are in ``ocp/mpc/c/``;
* :mod:`ocp.mpc.dualqp`: the dual active-set QP solver's ctypes binding; :mod:`ocp.testing.qp_problems`
  random QPs with planted solutions for its tests and benchmark;
* :mod:`ocp.mpc.closed_loop`: :func:`closed_loop` with the independent plant
  (:class:`ocp.plant.ElasticJointPlant`), its :class:`ClosedLoopResult`, and :func:`limit_report`;
* :mod:`ocp.mpc.panda`: the set-up of the elastic Panda of :mod:`ocp.panda` (its options,
  the plant with model errors, the minimum-time reference).
"""

from . import panda
from .closed_loop import ClosedLoopResult, closed_loop, limit_report
from .controller import MPCController
from .estimator import EstimatorOptions, encoder_noise
from .export import CompiledMPC, MPCExport, compile_mpc, dualqp_work_sizes, export_mpc
from .flat_state import MEASUREMENT_NAMES, flat_state_expressions, flat_state_function
from .formulation import MPCOptions, TrackingMPC, chain_matrices
from .reference import Reference, load_reference, rest_to_rest
from .status import MPCStatus

__all__ = [
    "MPCOptions", "EstimatorOptions", "encoder_noise", "TrackingMPC", "MPCController",
    "MPCStatus", "CompiledMPC", "MPCExport", "Reference",
    "export_mpc", "compile_mpc", "dualqp_work_sizes", "flat_state_function",
    "flat_state_expressions", "chain_matrices", "closed_loop", "ClosedLoopResult", "limit_report",
    "load_reference", "rest_to_rest", "MEASUREMENT_NAMES", "panda",
]
