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


def test_rhs_names_a_state_or_torque_of_the_wrong_size(chain):
    robot, sea = chain
    plant = ocp.ElasticJointPlant(robot, sea)
    with pytest.raises(ValueError, match=r"x must have shape \(4n,\) = \(8,\).*got \(6,\)"):
        plant.rhs(np.zeros(6), np.zeros(2))
    with pytest.raises(ValueError, match=r"u must have shape \(n,\) = \(2,\), got \(3,\)"):
        plant.rhs(np.zeros(8), np.zeros(3))
    with pytest.raises(ValueError, match="t_final"):
        plant.simulate(lambda t: np.zeros(2), np.zeros(8), -1.0)
    with pytest.raises(TypeError, match="u_of_t must be a function of t"):  # arguments swapped
        plant.simulate(np.zeros(8), lambda t: np.zeros(2), 1.0)


def test_a_payload_on_the_plant_model_is_pinocchios_inertia_sum(chain):
    """``Payload.attach_pinocchio`` on a joint's frame adds ``pin.Inertia(m, c, I)`` to that
    joint's body and nothing else; a frame the model lacks is named."""
    robot, _ = chain
    model = robot.pinocchio_model
    I_c = np.array([[0.004, 0.001, 0.0], [0.001, 0.005, 0.0], [0.0, 0.0, 0.003]])
    heavy = pc.Payload(0.7, (0.01, 0.02, 0.05), I_c, frame=model.names[1]).attach_pinocchio(model)
    expected = model.inertias[1] + pin.Inertia(0.7, np.array([0.01, 0.02, 0.05]), I_c)
    np.testing.assert_allclose(heavy.inertias[1].toDynamicParameters(), expected.toDynamicParameters(),
                               rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(heavy.inertias[2].toDynamicParameters(),
                                  model.inertias[2].toDynamicParameters())
    last = pc.Payload(0.7).attach_pinocchio(model)  # default: the last joint
    np.testing.assert_allclose(last.inertias[2].toDynamicParameters(),
                               (model.inertias[2] + pin.Inertia(0.7, np.zeros(3), np.zeros((3, 3))))
                               .toDynamicParameters(), rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="payload frame 'joint3' is not a frame"):
        pc.Payload(1.0, frame="joint3").attach_pinocchio(model)
    with pytest.raises(ValueError, match="payload frame 'universe' is on the fixed base"):
        pc.Payload(1.0, frame="universe").attach_pinocchio(model)


def _linear_joint():
    """One revolute joint without gravity: the plant is linear, J q'' = K (theta - q),
    B theta'' = u - D theta' - K (theta - q), with J Pinocchio's (constant) joint inertia."""
    model = random_chain(1, 4)
    model.gravity = pin.Motion.Zero()
    robot = pc.RobotModel.from_pinocchio(model)
    sea = ocp.SEAParameters(1, 200.0, 0.02, motor_damping=0.3)
    J = pin.crba(model, model.createData(), np.zeros(1))[0, 0]
    return ocp.ElasticJointPlant(robot, sea, pinocchio_model=model), J


def test_track_is_the_motor_pd_loop_solved_exactly():
    """``track`` on the linear joint: u = Kp (theta_r - theta) - Kd theta' toward a constant
    theta_r is a linear ODE whose solution is x_ss + expm(A t) (x0 - x_ss); the simulation is
    checked against it at every returned time, across restarts at the breaks."""
    from scipy.linalg import expm

    from ocp.simulate import track

    plant, J = _linear_joint()
    K, B, D = plant.sea.stiffness[0], plant.sea.motor_inertia[0], plant.sea.motor_damping[0]
    wc, zeta, target = 30.0, 0.7, 0.4
    Kp, Kd = B * wc ** 2, 2 * zeta * wc * B
    x0 = np.array([0.1, -0.5, 0.0, 0.2])
    run = track(plant, lambda t: (np.zeros(1), np.array([target]), np.zeros(1)), x0, [0.0, 0.13, 0.4],
                bandwidth=wc, damping=zeta, max_step=0.01, rtol=1e-11, atol=1e-12)
    A = np.array([[0, 1, 0, 0], [-K / J, 0, K / J, 0], [0, 0, 0, 1],
                  [K / B, 0, -(K + Kp) / B, -(D + Kd) / B]])
    x_ss = np.array([target, 0.0, target, 0.0])
    exact = np.array([x_ss + expm(A * t) @ (x0 - x_ss) for t in run.t])
    assert run.t[0] == 0.0 and run.t[-1] == 0.4 and np.sum(run.t == 0.13) == 2
    np.testing.assert_allclose(run.x, exact, atol=1e-8)
    np.testing.assert_allclose(run.u[:, 0], Kp * (target - run.theta[:, 0]) - Kd * run.dtheta[:, 0],
                               rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="breaks"):
        track(plant, lambda t: None, x0, [0.2, 0.1])
    with pytest.raises(ValueError, match="bandwidth"):
        track(plant, lambda t: None, x0, [0.0, 0.1], bandwidth=0.0)


def test_open_loop_simulation_is_the_linear_solution():
    """The plant simulator under a constant torque against the same closed form (B theta'' =
    u0 - D theta' - K (theta - q)), with the torque it reports."""
    from scipy.linalg import expm

    plant, J = _linear_joint()
    K, B, D = plant.sea.stiffness[0], plant.sea.motor_inertia[0], plant.sea.motor_damping[0]
    u0, x0 = 0.3, np.array([0.0, 0.2, 0.05, 0.0])
    t = np.linspace(0.0, 0.3, 31)
    run = plant.simulate(lambda t: np.array([u0]), x0, 0.3, t_eval=t, rtol=1e-11, atol=1e-12)
    A = np.array([[0, 1, 0, 0], [-K / J, 0, K / J, 0], [0, 0, 0, 1], [K / B, 0, -K / B, -D / B]])
    b = np.array([0, 0, 0, u0 / B])
    # x' = A x + b: x(t) = expm(A t) x0 + int_0^t expm(A s) ds b, from the augmented exponential
    E = [expm(np.block([[A, b[:, None]], [np.zeros((1, 5))]]) * ti) for ti in t]
    exact = np.array([e[:4, :4] @ x0 + e[:4, 4] for e in E])
    np.testing.assert_allclose(run.x, exact, atol=1e-8)
    np.testing.assert_array_equal(run.u, u0)
    fb = plant.simulate(lambda t, x: np.array([u0]), x0, 0.3, t_eval=t, rtol=1e-11, atol=1e-12, feedback=True)
    np.testing.assert_allclose(fb.x, run.x, atol=1e-12)
