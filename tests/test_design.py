"""SEA constants as inputs and design variables, and planning with a payload.

References: the flat maps with the SEA constants folded (today's Function) and finite
differences of it over SEA parameters built with other K; plain problems with K fixed (the
stiffness folded into the code, another path than K as a variable); CasADi's AD of the
expanded NLP; Pinocchio's ABA with the payload added by Pinocchio's inertia algebra (a point mass on
the Pinocchio model, not our inertial parameters).
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

import ocp
import ocp.compiled
import pga_casadi as pc
from pga_casadi.testing.chains import random_chain

from nlp_checks import DERIVATIVE_CASES, assert_stage_derivatives_equal_ad

LIMITS = dict(position_limits=([-3.0, -3.0], [3.0, 3.0]), velocity_limit=4.0, inner_points=1)
START, GOAL = [0.0, 0.0], [1.0, -0.5]


pytestmark = pytest.mark.usefixtures("compiled_cache")  # a fresh cache (tests/conftest.py)


@pytest.fixture(scope="module")
def robot(double_pendulum):
    return double_pendulum


def sea(K=50.0, **kwargs):
    """Pendulum drives without acceleration or jerk limits: the springs decide."""
    options = dict(motor_inertia=0.01, torque_limit=[0.9, 0.6], motor_velocity_limit=4.0,
                   deflection_limit=0.05)
    options.update(kwargs)
    return ocp.SEAParameters(2, stiffness=K, **options)


# --- flat maps with K, B, D as inputs ---------------------------------------------------------


@pytest.mark.parametrize("robot_name", ["double_pendulum", "chain3"])
def test_flat_maps_with_sea_inputs_equal_the_folded_ones(robot_name):
    if robot_name == "chain3":
        model = pc.RobotModel.from_pinocchio(random_chain(3, seed=3, prismatic_every=2))
    else:
        model = pc.RobotModel.from_example_robot_data(robot_name)
    n = model.n
    actuators = ocp.SEAParameters(n, stiffness=np.linspace(40.0, 90.0, n),
                                  motor_inertia=np.linspace(0.01, 0.03, n),
                                  motor_damping=np.linspace(0.1, 0.3, n))
    folded = ocp.flat_maps(model, actuators)
    free = ocp.sea.flat_maps(model, actuators,
                             parameters=("stiffness", "motor_inertia", "motor_damping"))
    assert free.name_in() == ["q", "dq", "ddq", "d3q", "d4q", "K", "B", "D"]
    assert folded.name_in() == ["q", "dq", "ddq", "d3q", "d4q"]
    rng = np.random.default_rng(1)
    x = [rng.normal(size=n) for _ in range(5)]
    K, B, D = actuators.stiffness, actuators.motor_inertia, actuators.motor_damping
    for a, b in zip(folded(*x), free(*x, K, B, D), strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=0, atol=1e-12 * (
            1 + np.abs(np.asarray(a)).max()))
    # the derivative in K against central differences of the folded maps at other K
    import casadi as ca

    Ks = ca.SX.sym("K", n)
    jac = ca.Function("j", [Ks], [ca.jacobian(ca.vertcat(*free(*x, Ks, B, D)), Ks)])(K).full()
    h = 1e-4 * K
    for j in range(n):
        up, down = K.copy(), K.copy()
        up[j] += h[j]
        down[j] -= h[j]
        f = [np.concatenate([np.asarray(v).ravel() for v in ocp.flat_maps(model, ocp.SEAParameters(
            n, k, B, D))(*x)]) for k in (up, down)]
        fd = (f[0] - f[1]) / (2 * h[j])
        assert np.abs(fd).max() > 1e-6  # theta, u depend on K
        np.testing.assert_allclose(jac[:, j], fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max())


def test_flat_maps_reject_unknown_parameters(robot):
    with pytest.raises(ValueError, match="unknown SEA parameter 'damping'"):
        ocp.sea.flat_maps(robot, sea(), parameters=("damping",))


# --- stiffness as a design variable -----------------------------------------------------------


@pytest.fixture(scope="module")
def designed(robot):
    """K shared by both joints, in [12, 200] Nm/rad."""
    problem = ocp.PointToPoint(robot, sea(), START, GOAL, N=16, design=("stiffness",),
                               stiffness_bounds=(12.0, 200.0), stiffness_groups=[[0, 1]],
                               **LIMITS)
    # the optimum of the NLP itself: the refinement's tightened bounds depend on its path, and
    # the comparisons below are between optima of the same NLP with K free or fixed
    return problem, problem.solve(refine=False)


def test_designed_stiffness_is_the_optimum_of_the_sweep(robot, designed):
    problem, sol = designed
    assert sol.success
    K = sol.design["stiffness"]
    assert K.shape == (1,) and 12.0 < K[0] < 200.0
    np.testing.assert_allclose(sol.sea.stiffness, [K[0], K[0]])
    assert max(v for k, v in sol.verify(1).items()) <= 1e-6
    # re-solved with K folded in at the optimum: the same minimum time
    fixed = ocp.PointToPoint(robot, sea(K[0]), START, GOAL, N=16, **LIMITS).solve(refine=False)
    assert fixed.T == pytest.approx(sol.T, rel=1e-6)
    # no spring of the grid makes the task faster
    grid = {}
    for k in (12.0, 20.0, 50.0, 200.0):
        grid[k] = ocp.PointToPoint(robot, sea(k), START, GOAL, N=16, **LIMITS).solve(
            refine=False).T
        assert sol.T <= grid[k] * (1 + 1e-8), (k, grid[k], sol.T)
    assert max(grid.values()) > 1.01 * sol.T  # the stiffness matters for this task


def test_designed_plan_runs_on_the_designed_robot(designed):
    _, sol = designed
    res = ocp.simulate(sol, hold=0.1, rtol=1e-10, atol=1e-10)
    assert res.deviation < 1e-9 and res.residual < 1e-9


@pytest.mark.parametrize("case", ["free T", "fixed T"])
def test_stage_derivatives_with_free_stiffness_equal_casadi_ad(robot, case, tmp_path):
    assert_stage_derivatives_equal_ad(
        lambda solver, options: ocp.PointToPoint(robot, sea(), START, GOAL, N=6, solver=solver,
                                                 design=("stiffness",),
                                         stiffness_bounds=([10.0, 20.0], [100.0, 200.0]),
                                         cache_dir=tmp_path, **LIMITS, **DERIVATIVE_CASES[case],
                                         solver_options=options))


def test_fatrop_solves_the_design_problem(robot, designed, tmp_path):
    _, reference = designed
    problem = ocp.PointToPoint(robot, sea(), START, GOAL, N=16, design=("stiffness",),
                               stiffness_bounds=(12.0, 200.0), stiffness_groups=[[0, 1]],
                               solver="fatrop", **LIMITS)
    sol = problem.solve(refine=False)  # the same NLP optimum as the reference
    assert sol.T == pytest.approx(reference.T, rel=1e-6)
    # the same spring: the designed stiffness is what the test claims, not only the time. T is
    # flat in K at the optimum (the two solvers' K differ by 2.5e-5 relative and their T by
    # 3e-7, fatrop's the lower), so K is compared to 1e-4
    np.testing.assert_allclose(sol.design["stiffness"], reference.design["stiffness"], rtol=1e-4)


@pytest.mark.parametrize("kwargs, match", [
    (dict(design=("stiffness",), stiffness_bounds=(0.0, 100.0)), "stiffness_bounds lower"),
    (dict(design=("stiffness",), stiffness_bounds=(-5.0, 100.0)), "stiffness_bounds lower"),
    (dict(design=("stiffness",), stiffness_bounds=(200.0, 100.0)), "lower 200.0 is not below"),
    (dict(design=("stiffness",)), "needs stiffness_bounds"),
    (dict(design=("spring",), stiffness_bounds=(1.0, 2.0)), "unknown design variable 'spring'"),
    (dict(design=("stiffness",), stiffness_bounds=(1.0, 2.0), stiffness_groups=[[0], [0, 1]]),
     "in two groups"),
    (dict(design=("stiffness",), stiffness_bounds=(1.0, 2.0), stiffness_groups=[["elbow"]]),
     "no joint 'elbow'"),
    (dict(stiffness_bounds=(1.0, 2.0)), "need design"),
    (dict(payload=(0.1, (0.0, 0.0, 0.1))), "payload must be a pga_casadi.Payload"),
    (dict(payload=[0.1] + [0.0] * 9), "payload must be a pga_casadi.Payload"),
    (dict(payload=pc.Payload(0.1, frame="nowhere")), "payload frame 'nowhere'"),
])
def test_bad_design_and_payload_inputs_raise_clear_errors(robot, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ocp.PointToPoint(robot, sea(), START, GOAL, N=8, **kwargs, **LIMITS)


# --- planning with a payload ------------------------------------------------------------------

MASS, OFFSET = 0.2, (0.0, 0.0, 0.2)  # on the last link's body frame


@pytest.fixture(scope="module")
def payload_plans(robot):
    actuators = sea(50.0)
    plain = ocp.PointToPoint(robot, actuators, START, GOAL, N=16, **LIMITS).solve()
    loaded = ocp.PointToPoint(robot, actuators, START, GOAL, N=16, payload=pc.Payload(MASS, OFFSET),
                              **LIMITS).solve()
    return plain, loaded


def test_payload_plan_runs_on_the_plant_with_the_payload(robot, payload_plans):
    plain, loaded = payload_plans
    assert loaded.payload == pc.Payload(MASS, OFFSET)
    model = robot.pinocchio_model.copy()  # the point mass added by Pinocchio's inertia algebra
    model.inertias[robot.n] = model.inertias[robot.n] + pin.Inertia(MASS, np.array(OFFSET), np.zeros((3, 3)))
    plant = ocp.ElasticJointPlant(robot, loaded.sea, model)
    res = ocp.simulate(loaded, plant=plant, hold=0.2, rtol=1e-10, atol=1e-10)
    assert res.deviation < 1e-9 and res.residual < 1e-9
    # the default plant of a payload plan carries the payload
    assert ocp.simulate(loaded, rtol=1e-10, atol=1e-10).deviation < 1e-9
    # the payload changes the plan, and the plan without it misses on the loaded robot
    assert abs(loaded.T - plain.T) > 1e-3 * plain.T
    assert np.abs(loaded.u[0] - plain.u[0]).max() > 1e-2
    off = ocp.simulate(plain, plant=plant, rtol=1e-8, atol=1e-8)
    assert off.deviation > 1e3 * res.deviation


def test_payload_is_saved_and_loaded(payload_plans, tmp_path, robot):
    _, loaded = payload_plans
    loaded.save(tmp_path / "plan")
    again = ocp.Solution.load(tmp_path / "plan", robot)
    assert again.payload == loaded.payload
    np.testing.assert_allclose(again.u, loaded.u, atol=1e-12)
    # a solution.json holding the payload as its 10 inertial parameters loads the same body
    info = json.loads((tmp_path / "plan.json").read_text())
    info["payload"] = {"parameters": loaded.payload.parameters().tolist(), "frame": None}
    (tmp_path / "plan.json").write_text(json.dumps(info))
    other = ocp.Solution.load(tmp_path / "plan", robot).payload
    assert other.mass == MASS and other.frame is None
    np.testing.assert_allclose(other.centre, OFFSET, rtol=1e-15)
    np.testing.assert_allclose(other.inertia, 0.0, atol=1e-15)

