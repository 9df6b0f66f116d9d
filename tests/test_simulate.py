"""The fast path of the simulations (ocp.simulate): the plan's interpolated signals against its
exact evaluation, the explicit default integrator against an implicit one."""

from __future__ import annotations

import numpy as np
import pytest

import ocp
import pga_casadi as pc
from ocp.simulate import DEFAULT_TOLERANCE, PlanInterpolant, default_method, track


@pytest.fixture(scope="module")
def plan():
    robot = pc.RobotModel.from_example_robot_data("double_pendulum")
    sea = ocp.SEAParameters(2, stiffness=50.0, motor_inertia=0.01, torque_limit=[0.9, 0.6],
                            motor_velocity_limit=5.0, spring_torque_limit=3.0)
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=12, compile=False,
                               position_limits=([-3.0, -3.0], [3.0, 3.0]), velocity_limit=4.0,
                               acceleration_limit=20.0, jerk_limit=200.0)
    solution = problem.solve(refine=False)
    assert solution.success
    return solution


def test_interpolant_is_the_exact_plan(plan):
    """Between its fit points (random times, and the interval ends with their one-sided
    limits) the interpolant gives what Solution.evaluate computes, to 1e-11 relative."""
    keys = ("u", "theta", "dtheta", "tau", "q")
    signals = PlanInterpolant(plan, keys)
    t = np.random.default_rng(3).uniform(0.0, plan.T, 300)
    exact = plan.evaluate(t)
    for i, key in enumerate(keys):
        got = np.array([signals(ti)[i] for ti in t])
        scale = np.max(np.abs(exact[key]))
        assert np.max(np.abs(got - exact[key])) <= 1e-11 * scale, key
    # the left limit at a node is the interval's own polynomial at s = h (u jumps there)
    k = np.arange(plan.N)
    left = plan.evaluate_interval(k, np.full(plan.N, plan.h))["u"]
    got = np.array([signals.on_interval(j, plan.h)[0] for j in k])
    np.testing.assert_allclose(got, left, rtol=0, atol=1e-11 * np.max(np.abs(left)))
    # a low degree is visibly worse: the test can fail
    coarse = PlanInterpolant(plan, ("u",), degree=2)
    worst = max(np.max(np.abs(coarse(ti)[0] - exact["u"][j])) for j, ti in enumerate(t))
    assert worst > 1e-8 * np.max(np.abs(exact["u"]))
    with pytest.raises(ValueError, match="unknown signals"):
        PlanInterpolant(plan, ("u", "torque"))
    with pytest.raises(ValueError, match="degree"):
        PlanInterpolant(plan, ("u",), degree=0)


def test_default_integrator_agrees_with_radau(plan):
    """The default DOP853 of simulate and track against scipy's implicit Radau at a 100x
    tighter tolerance, on the nonlinear double pendulum (the plan open loop, and the motor
    PD loop tracking it from a perturbed start)."""
    plant = ocp.ElasticJointPlant(plan.robot, plan.sea)
    assert default_method(plant) == "DOP853"
    fast = ocp.simulate(plan, hold=0.1)
    radau = ocp.simulate(plan, hold=0.1, method="Radau", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast.x, radau.x, rtol=0, atol=1e-9)
    assert fast.deviation < 1e-9 and radau.deviation < 1e-9

    reference = PlanInterpolant(plan, ("u", "theta", "dtheta"))
    x0 = np.concatenate([plan.q[0] + 0.01, np.zeros(2), plan.theta[0], np.zeros(2)])
    breaks = list(plan.t)
    a = track(plant, reference, x0, breaks)
    b = track(plant, reference, x0, breaks, method="Radau", rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-8)
    assert np.max(np.abs(a.q[-1] - plan.q[-1])) > 1e-4  # the perturbation is still there


def test_default_integrator_is_implicit_with_coulomb_friction(plan):
    """The smoothed Coulomb friction is stiff: the default switches to Radau and its
    tolerance."""
    plant = ocp.ElasticJointPlant(plan.robot, plan.sea, motor_coulomb=0.01)
    assert default_method(plant) == "Radau"
    assert DEFAULT_TOLERANCE["simulate"]["Radau"] > DEFAULT_TOLERANCE["simulate"]["DOP853"]
