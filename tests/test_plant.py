"""The friction of the simulated plant (ocp.plant) against Pinocchio's ABA."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ocp
import pga_casadi as pc
from pga_casadi.testing.chains import random_chain


@pytest.fixture(scope="module")
def chain():
    robot = pc.RobotModel.from_pinocchio(random_chain(2, 3))
    sea = ocp.SEAParameters(2, 500.0, 0.05)
    return robot, sea


def test_plant_friction_is_the_documented_model(chain):
    """Link-side damping enters Pinocchio's ABA as a joint torque, motor Coulomb friction as
    F_c tanh(theta' / v_c); bad friction arguments are refused by name."""
    robot, sea = chain
    plain = ocp.ElasticJointPlant(robot, sea)
    rough = ocp.ElasticJointPlant(robot, sea, link_damping=[0.2, 0.1], motor_coulomb=0.5,
                                  coulomb_velocity=1e-2)
    x = np.array([0.3, -0.2, 0.5, -0.4, 0.31, -0.19, 0.02, -0.03])
    u = np.array([0.4, -0.2])
    a0, a1 = plain.rhs(x, u), rough.rhs(x, u)
    data = robot.pinocchio_model.createData()
    spring = sea.stiffness * (x[4:6] - x[:2])
    ddq = pin.aba(robot.pinocchio_model, data, x[:2], x[2:4], spring - [0.2, 0.1] * x[2:4])
    np.testing.assert_allclose(a1[2:4], ddq, rtol=1e-12)
    np.testing.assert_allclose(a0[6:] - a1[6:], 0.5 * np.tanh(x[6:] / 1e-2) / sea.motor_inertia,
                               rtol=1e-12)
    with pytest.raises(ValueError, match="motor_coulomb"):
        ocp.ElasticJointPlant(robot, sea, motor_coulomb=-1.0)
    with pytest.raises(ValueError, match="link_damping"):
        ocp.ElasticJointPlant(robot, sea, link_damping=[0.1, 0.2, 0.3])
