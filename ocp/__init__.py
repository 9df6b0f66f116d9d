"""Trajectory optimisation of robots with series elastic actuators, on the flat outputs q."""

from . import animation, compiled, franka, limits, panda
from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, RuckigTrajectory, linear_guess, ruckig_guess
from .mpc import (
    CompiledMPC,
    MPCController,
    MPCOptions,
    MPCStatus,
    Reference,
    TrackingMPC,
    closed_loop,
    compile_mpc,
    export_mpc,
    flat_state_function,
    limit_report,
    load_reference,
    rest_to_rest,
)
from .plant import (  # noqa: F401 (payload_model, with_payload: transitional, for the MPC's callers)
    ElasticJointPlant,
    payload_model,
    with_payload,
)
from .problem import PointToPoint, Problem
from .sea import SEAParameters, flat_map_expressions, flat_maps
from .simulate import SimulationResult, simulate
from .solution import Solution
from .study import Study
from .terms import Frame, StagePoint, bounded
from .trajectory import QuarticTrajectory

__all__ = [
    "SEAParameters", "flat_maps", "flat_map_expressions", "ElasticJointPlant",
    "Problem", "PointToPoint", "bounded", "Frame", "StagePoint", "limits",
    "Solution", "QuarticTrajectory", "Guess", "RuckigTrajectory", "ruckig_guess", "linear_guess",
    "simulate", "SimulationResult", "OCPFailed", "InfeasibleLimits",
    "TrackingMPC", "MPCController", "MPCOptions", "MPCStatus", "CompiledMPC", "Reference",
    "export_mpc", "compile_mpc", "flat_state_function", "closed_loop", "limit_report",
    "load_reference", "rest_to_rest", "Study",
    "compiled", "animation", "panda", "franka",
]
