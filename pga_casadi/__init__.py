"""CasADi symbolic high-order inverse dynamics of serial robots in projective geometric algebra.

>>> import pga_casadi as pc
>>> robot = pc.RobotModel.from_example_robot_data("panda")
>>> f = pc.inverse_dynamics(robot, order=2)       # casadi.Function
>>> tau, dtau, ddtau = f(q, dq, ddq, d3q, d4q)    # doctest: +SKIP
"""

from . import algebra, codegen, opcount, parameters, trajectories
from .base_parameters import BaseParameters, base_parameters
from .dynamics import (
    MAX_ORDER,
    inverse_dynamics,
    inverse_dynamics_expressions,
    inverse_dynamics_phases,
)
from .kinematics import forward_kinematics
from .model import RobotModel
from .payload import Payload
from .regressor import regressor

__version__ = "0.1.0"
__all__ = [
    "algebra",
    "codegen",
    "opcount",
    "trajectories",
    "RobotModel",
    "Payload",
    "inverse_dynamics",
    "inverse_dynamics_expressions",
    "inverse_dynamics_phases",
    "forward_kinematics",
    "MAX_ORDER",
    "parameters",
    "regressor",
    "base_parameters",
    "BaseParameters",
]
