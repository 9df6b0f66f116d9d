"""The elastic double pendulum that the planner's tests share: its drives, limits and task.

The drives' motor-side limits bind (the task is decided by the drives, like the elastic
Panda's); the fixtures that build it are in ``tests/conftest.py``.
"""

from __future__ import annotations

import ocp

LIMITS = dict(position_limits=([-3.0, -3.0], [3.0, 3.0]), velocity_limit=4.0,
              acceleration_limit=20.0, jerk_limit=200.0)
START, GOAL = [0.0, 0.0], [1.0, -0.5]


def pendulum_sea() -> ocp.SEAParameters:
    """Stiffness 50 Nm/rad, motor inertia 0.01 kg m^2, torque, motor velocity and spring torque
    limits."""
    return ocp.SEAParameters(2, stiffness=50.0, motor_inertia=0.01, torque_limit=[0.9, 0.6],
                             motor_velocity_limit=5.0, spring_torque_limit=3.0)
