"""Trajectory optimisation of robots with series elastic actuators, on the flat outputs q."""

from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, RuckigTrajectory, linear_guess, ruckig_guess
from .plant import ElasticJointPlant, with_payload
from .problem import PointToPoint
from .sea import SEAParameters, flat_map_expressions, flat_maps
from .simulate import SimulationResult, simulate
from .solution import Solution

__all__ = [
    "SEAParameters", "flat_maps", "flat_map_expressions", "ElasticJointPlant", "with_payload",
    "PointToPoint", "Solution", "Guess", "RuckigTrajectory", "ruckig_guess", "linear_guess",
    "simulate", "SimulationResult", "OCPFailed", "InfeasibleLimits",
]
