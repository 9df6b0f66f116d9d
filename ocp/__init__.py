"""Trajectory optimisation of robots with series elastic actuators, on the flat outputs q."""

from . import animation, compiled, limits, panda
from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, RuckigTrajectory, linear_guess, ruckig_guess
from .plant import ElasticJointPlant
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
    "Study", "compiled", "animation", "panda",
]
