"""The robot and actuators of a study's task, built from its plain data (a leaf module).

A task carries its robot as a spec (``[robot]``: a preset, an example-robot-data name or a URDF,
with locked joints), its payload as ``{"mass", "offset", "joint"}`` and its actuators as the
fields of :class:`ocp.SEAParameters`; these functions turn that data into the objects the
planner and the plants take, wherever the task runs.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

import pga_casadi as pc

from ..panda import panda_robot
from ..sea import SEAParameters

SEA_FIELDS = ("stiffness", "motor_inertia", "motor_damping", "torque_limit",
              "motor_velocity_limit", "spring_torque_limit", "deflection_limit")


def load_robot(spec: Mapping) -> pc.RobotModel:
    """The :class:`pga_casadi.RobotModel` of a robot spec (:func:`ocp.study.definition.robot_spec`)."""
    if "preset" in spec:
        return panda_robot()
    if "example_robot_data" in spec:
        return pc.RobotModel.from_example_robot_data(spec["example_robot_data"],
                                                     locked_joints=spec.get("locked_joints"))
    return pc.RobotModel.from_urdf(spec["urdf"], locked_joints=spec.get("locked_joints", ()))


def study_payload(robot: pc.RobotModel, payload: Mapping) -> pc.Payload:
    """The :class:`pga_casadi.Payload` of a study's payload: a point mass ``payload["mass"]``
    [kg] centred at ``payload["offset"]`` [m] in the frame of Pinocchio joint
    ``payload["joint"]`` (None: the last joint). ``study_payload(robot, p).attach(robot)`` is
    the robot carrying it, for the planner and the plants alike (mass 0: ``robot`` itself).

    Raises
    ------
    ValueError
        If the robot has no Pinocchio model, the joint is not one of its joint indices, or the
        mass or offset are not those of a body (:class:`pga_casadi.Payload`).
    """
    model = robot.pinocchio_model
    if model is None:
        raise ValueError(f"robot '{robot.name}' has no Pinocchio model to carry a payload")
    joint = payload["joint"]
    if joint is not None and (isinstance(joint, bool) or not isinstance(joint, (int, np.integer))
                              or not 1 <= joint < model.njoints):
        raise ValueError(f"payload joint must be a Pinocchio joint index 1 .. {model.njoints - 1} "
                         f"of robot '{robot.name}', got {joint!r}")
    return pc.Payload(payload["mass"], payload["offset"],
                      frame=None if joint is None else model.names[int(joint)])


def make_sea(fields: Mapping, n: int) -> SEAParameters:
    """:class:`ocp.SEAParameters` from plain fields (lists or None)."""
    return SEAParameters(n, **{k: fields.get(k) for k in SEA_FIELDS if k != "motor_damping"},
                         motor_damping=fields.get("motor_damping") or 0.0)


def position_bounds(limits: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) arrays of a limits table, infinite where there is no limit."""
    pos = limits["position"]
    return (np.array([-np.inf if v is None else v for v in pos["lower"]]),
            np.array([np.inf if v is None else v for v in pos["upper"]]))
