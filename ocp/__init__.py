"""Trajectory optimisation of robots with series elastic actuators, on the flat outputs q."""

from . import animation, compiled, elastic_panda, franka, limits
from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, RuckigTrajectory, linear_guess, ruckig_guess
from .plant import ElasticJointPlant, payload_model, with_payload
from .problem import PointToPoint, Problem
from .sea import SEAParameters, check_sea, flat_map_expressions, flat_maps
from .simulate import SimulationResult, simulate
from .solution import Solution
from .study import Study
from .terms import Frame, StagePoint, bounded

__all__ = [
    "SEAParameters", "check_sea", "flat_maps", "flat_map_expressions", "ElasticJointPlant", "with_payload",
    "payload_model",
    "Problem", "PointToPoint", "bounded", "Frame", "StagePoint", "limits",
    "Solution", "Guess", "RuckigTrajectory", "ruckig_guess", "linear_guess",
    "simulate", "SimulationResult", "OCPFailed", "InfeasibleLimits",
    "Study", "compiled", "animation", "franka", "elastic_panda",
]
