"""Tests of the elastic-joint OCP (package ``ocp``).

References are independent of the code under test: Spong's model evaluated with Pinocchio
(``pin.crba``, ``pin.rnea``) and finite differences in time along a polynomial trajectory, the
plant's ABA, ruckig's own sampling, polynomial evaluation with numpy, and a forward simulation.
"""

from __future__ import annotations

import json
from math import comb

import numpy as np
import pinocchio as pin
import pytest

import ocp
import ocp.animation
import ocp.compiled
import pga_casadi as pc
from ocp.integrator_chain import propagate, transition
from ocp.problem import bernstein_inner
from pga_casadi.testing.chains import random_chain

from nlp_checks import DERIVATIVE_CASES, assert_stage_derivatives_equal_ad
from pendulum_setup import GOAL, LIMITS, START

# --- flat maps against Spong's model -----------------------------------------------------------


def _poly_trajectory(n, seed, degree=6):
    """q(t) = sum_j c_j t^j and its derivatives (numpy, exact)."""
    c = np.random.default_rng(seed).normal(scale=0.6, size=(degree + 1, n))
    polys = [np.polynomial.Polynomial(c[:, i]) for i in range(n)]

    def derivative(t, k):
        return np.array([p.deriv(k)(t) if k else p(t) for p in polys])

    return derivative


def _spong_tau(model, data, q, dq, ddq):
    """Link-side torque M(q) q'' + c(q, q') + g(q) from crba and rnea (with zero q'')."""
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    return M @ ddq + pin.rnea(model, data, q, dq, np.zeros_like(q))


@pytest.mark.parametrize("robot_name", ["panda", "chain3"])
def test_flat_maps_match_spong_model_by_finite_differences(robot_name):
    if robot_name == "panda":
        robot = pc.RobotModel.from_example_robot_data("panda")
    else:
        robot = pc.RobotModel.from_pinocchio(random_chain(3, seed=4, prismatic_every=0))
    n = robot.n
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    rng = np.random.default_rng(1)
    sea = ocp.SEAParameters(n, stiffness=rng.uniform(200, 2000, n),
                            motor_inertia=rng.uniform(0.05, 0.5, n),
                            motor_damping=rng.uniform(0.0, 2.0, n))
    F = ocp.flat_maps(robot, sea)
    qt = _poly_trajectory(n, seed=2)

    def tau_at(t):
        return _spong_tau(model, data, qt(t, 0), qt(t, 1), qt(t, 2))

    t0, h = 0.3, 1e-2
    f = {k: tau_at(t0 + k * h) for k in (-2, -1, 0, 1, 2)}
    dtau = (-f[2] + 8 * f[1] - 8 * f[-1] + f[-2]) / (12 * h)  # O(h^4) stencils
    ddtau = (-f[2] + 16 * f[1] - 30 * f[0] + 16 * f[-1] - f[-2]) / (12 * h ** 2)
    K, B, D = sea.stiffness, sea.motor_inertia, sea.motor_damping
    theta = qt(t0, 0) + f[0] / K
    dtheta = qt(t0, 1) + dtau / K
    ddtheta = qt(t0, 2) + ddtau / K
    u = B * ddtheta + D * dtheta + f[0]
    out = [np.asarray(v).reshape(-1) for v in F(*[qt(t0, k) for k in range(5)])]
    got = dict(zip(ocp.sea.FLAT_OUTPUTS, out, strict=True))
    scale = 1 + np.abs(f[0]).max()
    np.testing.assert_allclose(got["tau"], f[0], atol=1e-9 * scale)
    np.testing.assert_allclose(got["dtau"], dtau, atol=1e-6 * scale)
    np.testing.assert_allclose(got["ddtau"], ddtau, atol=1e-5 * scale)
    np.testing.assert_allclose(got["theta"], theta, atol=1e-9)
    np.testing.assert_allclose(got["dtheta"], dtheta, atol=1e-7)
    np.testing.assert_allclose(got["ddtheta"], ddtheta, atol=1e-6)
    np.testing.assert_allclose(got["u"], u, atol=1e-5 * scale)


def test_flat_maps_are_consistent_with_the_aba_plant():
    """With theta, theta' and u from the flat maps, the plant (Pinocchio ABA + motor ODE) must
    return exactly q'' and theta'' of the flat outputs."""
    robot = pc.RobotModel.from_pinocchio(random_chain(3, seed=7, prismatic_every=0))
    sea = ocp.SEAParameters(3, stiffness=[300, 500, 800], motor_inertia=[0.2, 0.1, 0.05],
                            motor_damping=0.3)
    x = list(np.random.default_rng(3).normal(size=(5, 3)))
    out = ocp.flat_maps(robot, sea)(*x)
    theta, dtheta, ddtheta, u, *_ = (np.asarray(v).reshape(-1) for v in out)
    plant = ocp.ElasticJointPlant(robot, sea)
    rate = plant.rhs(np.concatenate([x[0], x[1], theta, dtheta]), u)
    np.testing.assert_allclose(rate[3:6], x[2], atol=1e-9)
    np.testing.assert_allclose(rate[9:], ddtheta, atol=1e-8)


# --- the exact chain, Bernstein bounds, ruckig -------------------------------------------------


def test_integrator_chain_is_the_exact_polynomial():
    rng = np.random.default_rng(0)
    x0, v = rng.normal(size=(4, 2)), rng.normal(size=2)
    h = 0.37
    # q(t) = sum_j x_j t^j / j! + v t^4 / 24, differentiated with numpy
    coeffs = [x0[j] / np.prod(np.arange(1, j + 1)) for j in range(4)] + [v / 24]
    for i in range(2):
        p = np.polynomial.Polynomial([c[i] for c in coeffs])
        expected = [p.deriv(k)(h) if k else p(h) for k in range(4)]
        np.testing.assert_allclose(propagate(x0, v, h)[:, i], expected, atol=1e-13)
    Phi_a, _ = transition(0.2)
    Phi_b, _ = transition(0.3)
    np.testing.assert_allclose(Phi_a @ Phi_b, transition(0.5)[0], atol=1e-15)


@pytest.mark.parametrize("r", [0, 1, 2])
def test_bernstein_coefficients_reproduce_and_bound_the_polynomial(r):
    N = 7
    y = np.random.default_rng(r).normal(size=5)  # p0..p3, w at the interval start
    d = 4 - r
    a = [y[r + i] / (N ** i * np.prod(np.arange(1, i + 1))) for i in range(d + 1)]
    poly = np.polynomial.Polynomial(a)
    b = np.concatenate([[poly(0.0)], bernstein_inner(r, N) @ y, [poly(1.0)]])
    s = np.linspace(0, 1, 201)
    bernstein = sum(b[j] * comb(d, j) * s ** j * (1 - s) ** (d - j) for j in range(d + 1))
    np.testing.assert_allclose(bernstein, poly(s), atol=1e-12)
    assert b.min() - 1e-12 <= poly(s).min() and poly(s).max() <= b.max() + 1e-12


def test_ruckig_jerk_is_the_derivative_of_its_acceleration():
    traj = ocp.RuckigTrajectory(([0.0, 0.0], [0, 0], [0, 0]), ([1.0, -0.4], [0, 0], [0, 0]),
                                [1.0, 2.0], [3.0, 3.0], [20.0, 40.0])
    t = np.linspace(0.01, traj.duration - 0.01, 37)
    eps = 1e-7
    x = traj.sample(t)
    x_eps = traj.sample(t + eps)
    fd = (x_eps[:, 2] - x[:, 2]) / eps
    np.testing.assert_allclose(x[:, 3], fd, atol=1e-5)  # piecewise constant jerk, right limits
    assert np.all(np.abs(x[:, 1]) <= np.array([1.0, 2.0]) + 1e-9)
    # time-synchronised: every joint reaches the goal at the same time
    np.testing.assert_allclose(traj.sample([traj.duration])[0, 0], [1.0, -0.4], atol=1e-12)


# --- a small OCP -------------------------------------------------------------------------------

pytestmark = pytest.mark.usefixtures("compiled_cache")  # a fresh cache (tests/conftest.py)


def worst_relative(sol) -> float:
    """Largest violation of verify(10) in units of the limit."""
    report = sol.verify(10)
    return max(v / (np.max(sol.limits[k][1]) if k in sol.limits and k != "q" else 1.0)
               for k, v in report.items())


@pytest.fixture(scope="module")
def min_time(pendulum):
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=24, **LIMITS)
    return problem, problem.solve()


def test_min_time_solves_and_verifies_between_nodes(min_time):
    problem, sol = min_time
    assert sol.success and sol.status == "Solve_Succeeded"
    report = sol.verify(samples=10)
    assert set(problem.limits) <= set(report)
    assert max(report.values()) <= 1e-6, report
    # minimum time pushes a limit: some constraint is active
    active = [np.max(np.abs(getattr(sol, k)) / problem.limits[k][1])
              for k in ("dq", "ddq", "d3q", "u", "dtheta")]
    assert max(active) > 1 - 1e-4
    # the OCP keeps ruckig's kinematic limits and adds more: ruckig's time is a lower bound
    assert sol.T >= problem.ruckig_guess().T - 1e-9
    # rest at both ends on the link and the motor side
    for k in (0, -1):
        np.testing.assert_allclose(sol.dq[k], 0, atol=1e-9)
        np.testing.assert_allclose(sol.ddq[k], 0, atol=1e-9)
        np.testing.assert_allclose(sol.dtheta[k], 0, atol=1e-9)
    np.testing.assert_allclose(sol.q[-1], [1.0, -0.5], atol=1e-12)


def test_simulation_tracks_the_plan(min_time):
    """The plan has no discretisation error: what the independent simulation (Pinocchio's
    ABA, Radau at rtol = atol = 1e-10) shows is its own tolerance (about 4e-11 rad here)."""
    _, sol = min_time
    res = ocp.simulate(sol, hold=0.2, rtol=1e-10, atol=1e-10)
    assert res.deviation < 1e-9
    assert res.deviation_theta < 1e-9
    assert res.residual < 1e-9  # the plan ends in the elastic robot's equilibrium
    # with a payload the open-loop plan no longer tracks (the check can fail)
    model = pc.Payload(0.2, (0.0, 0.0, 0.2)).attach_pinocchio(sol.robot.pinocchio_model)
    off = ocp.simulate(sol, plant=ocp.ElasticJointPlant(sol.robot, sol.sea, model),
                       rtol=1e-6, atol=1e-6)
    assert off.deviation > 10 * res.deviation


def test_save_writes_npz_and_json(min_time, tmp_path):
    problem, sol = min_time
    npz, js = sol.save(tmp_path / "out" / "solution.npz")
    data = np.load(npz)
    N, n = sol.N, sol.n
    assert data["t"].shape == (N + 1,)
    for key in ("q", "dq", "ddq", "d3q", "tau", "dtau", "ddtau", "theta", "dtheta", "u"):
        assert data[key].shape == (N + 1, n), key
    assert data["d4q"].shape == (N, n)
    info = json.loads(js.read_text())
    for key in ("status", "success", "objective", "T", "iterations", "solve_seconds", "n", "N",
                "joint_names", "stiffness", "motor_inertia", "motor_damping", "limits"):
        assert key in info, key
    assert info["limits"]["u"]["upper"] == [0.9, 0.6]
    assert set(info["limits"]) == set(problem.limits)
    again = ocp.Solution.load(js, sol.robot)
    np.testing.assert_allclose(again.u, sol.u, atol=1e-12)
    assert again.verify(10) == pytest.approx(sol.verify(10), abs=1e-12)


def test_min_jerk_and_energy_objectives(pendulum):
    robot, sea = pendulum
    T = 1.2
    sols = {}
    for objective in ("jerk", "energy"):
        problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [0.6, -0.3], N=16, T=T,
                                   objective=objective, **LIMITS)
        sols[objective] = sol = problem.solve()
        assert sol.T == T and max(sol.verify(5).values()) <= 1e-6
    # the objective values are the integrals, checked by quadrature on a fine grid
    fine = sols["jerk"].on_intervals(200)
    dt = sols["jerk"].h / 200
    simpson = np.ones(201)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0  # exact for the quadratic jerk squared
    w = np.tile(simpson / 3, sols["jerk"].N) * dt
    assert sols["jerk"].objective == pytest.approx(np.sum(w[:, None] * fine["d3q"] ** 2), rel=1e-6)
    fine = sols["energy"].on_intervals(200)
    f = np.sum(fine["u"] ** 2, axis=1)
    energy = np.sum(w * f)
    # The objective is Simpson's rule on every interval with the points t_k, t_k + h/2 and
    # t_{k+1}^- (u is smooth inside an interval, it jumps at the nodes): its error is at
    # most N (h/2)^5 / 90 max |f''''| with f = |u|^2. f'''' from 4th differences of the fine
    # samples, every 10th, per interval.
    h = sols["energy"].h
    d = 10 * dt
    per_interval = f.reshape(sols["energy"].N, 201)[:, ::10]
    d4 = np.abs(np.diff(per_interval, 4, axis=1)).max() / d ** 4
    bound = sols["energy"].N * (h / 2) ** 5 / 90 * d4
    assert abs(sols["energy"].objective - energy) <= 1.5 * bound  # 1.5: f'''' between samples
    assert bound < 0.1 * energy  # the bound is not vacuous (3.5 % of the energy here)
    # each optimum beats the other's plan on its own objective
    jerk_of_energy = np.sum(w[:, None] * sols["energy"].on_intervals(200)["d3q"] ** 2)
    assert sols["jerk"].objective <= jerk_of_energy


def test_infeasible_dynamics_raise_ocp_failed(pendulum):
    robot, _ = pendulum
    # torque just above what holds the arm still, with a fixed short duration: IPOPT must fail
    static = ocp.flat_maps(robot, ocp.SEAParameters(2, 50.0, 0.01))([1.0, -0.5], *[[0, 0]] * 4)
    hold = np.abs(np.asarray(static[4]).reshape(-1))
    sea = ocp.SEAParameters(2, stiffness=50.0, motor_inertia=0.01, torque_limit=hold * 1.05 + 1e-3)
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=12, T=0.6,
                               objective="jerk", solver_options={"ipopt.max_iter": 150}, **LIMITS)
    with pytest.raises(ocp.OCPFailed) as info:
        problem.solve()
    assert info.value.status != "Solve_Succeeded"
    assert info.value.violations and max(info.value.violations.values()) > 1e-6


def test_data_contradicting_the_limits_are_rejected(pendulum):
    robot, sea = pendulum
    with pytest.raises(ocp.InfeasibleLimits, match="q_goal.*joint2"):
        ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -3.5], **LIMITS)
    weak = ocp.SEAParameters(2, stiffness=50.0, motor_inertia=0.01, torque_limit=1e-3)
    with pytest.raises(ocp.InfeasibleLimits, match="u of joint"):  # cannot hold the arm
        ocp.PointToPoint(robot, weak, [0.0, 0.0], [1.0, -0.5], **LIMITS)
    with pytest.raises(ValueError) as info:  # also a ValueError (bad input)
        ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -3.5], **LIMITS)
    assert isinstance(info.value, ocp.OCPFailed) and info.value.status == "infeasible_limits"


@pytest.mark.parametrize("kwargs, match", [
    (dict(q_goal=[1.0, 0.0, 0.0]), "q_goal must have 2 entries"),
    (dict(q_start=[0.0, 1.0, 2.0]), "q_start must have 2 entries"),
    (dict(q_goal=0.5), "q_goal must have 2 entries"),  # a scalar is not broadcast
    (dict(q_goal=[1.0, np.nan]), "q_goal must be finite"),
    (dict(position_limits=([-3.0, np.nan], [3.0, 3.0])),
     "position_limits lower of joint 'joint2' is NaN"),
    (dict(N=1), "N must be an integer"),
    (dict(objective="fast"), "unknown objective"),
    (dict(objective="energy"), "give a fixed duration T"),
    (dict(T=-1.0), "T must be a positive"),
    (dict(velocity_limit=[1.0, 2.0, 3.0]), "dq limit"),
    (dict(start_derivatives=([0, 0], [0, 0])), "start_derivatives must be"),
])
def test_bad_inputs_raise_clear_errors(pendulum, kwargs, match):
    robot, sea = pendulum
    args = dict(q_start=[0.0, 0.0], q_goal=[1.0, -0.5], **LIMITS)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ocp.PointToPoint(robot, sea, **args)


def test_wrong_sea_size_and_guess_shape(pendulum):
    robot, _ = pendulum
    with pytest.raises(ValueError, match="SEAParameters are for 3 joints"):
        ocp.PointToPoint(robot, ocp.SEAParameters(3, 50.0, 0.01), [0, 0], [1, 0], **LIMITS)
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, [0, 0], [1, 0], N=10, **LIMITS)
    other = ocp.linear_guess([0, 0], [1, 0], 12, 1.0)
    with pytest.raises(ValueError, match="guess has N = 12"):
        problem.solve(other)


@pytest.mark.parametrize("case", ["free T", "fixed T"])
def test_stage_derivatives_equal_casadi_ad_of_the_expanded_nlp(pendulum, case, tmp_path):
    """The hand-assembled Jacobian and Hessian (per-point derivatives, compiled, placed stage
    by stage) against CasADi's AD of the whole expanded NLP, at a perturbed guess."""
    robot, sea = pendulum
    assert_stage_derivatives_equal_ad(
        lambda solver, options: ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=6,
                                                 solver=solver,
                                         inner_points=1, cache_dir=tmp_path, **LIMITS,
                                         **DERIVATIVE_CASES[case], solver_options=options))


def test_ipopt_and_fatrop_agree_from_every_guess(pendulum, tmp_path):
    """Both solvers, from the linear and from the coarse-grid guess, reach the same T; the
    coarse grid's solve is counted in the solve time."""
    robot, sea = pendulum
    T = {}
    for solver in ocp.problem.SOLVERS:
        problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=20, solver=solver,
                                   cache_dir=tmp_path, **LIMITS)
        for guess in ("linear", problem.coarse_guess()):
            sol = problem.solve(guess)
            assert sol.success and worst_relative(sol) <= 1e-8
            T[solver, getattr(guess, "source", guess)] = sol.T
        assert guess.source == "coarse" and sol.solve_seconds > guess.solve_seconds > 0
    reference = T["ipopt", "linear"]
    for key, value in T.items():
        assert abs(value - reference) <= 1e-6 * reference, key


def test_compiled_cache_is_reused_and_invalidated(tmp_path):
    """A second build of the same problem loads the library; another robot compiles anew."""
    def problem(seed):
        robot = pc.RobotModel.from_pinocchio(random_chain(2, seed=seed, prismatic_every=0))
        sea = ocp.SEAParameters(2, stiffness=300.0, motor_inertia=0.05, torque_limit=40.0)
        p = ocp.PointToPoint(robot, sea, [0.0, 0.0], [0.5, -0.3], N=8, T=1.0, objective="jerk",
                             velocity_limit=3.0, cache_dir=tmp_path)
        p._build()
        return p

    first = problem(seed=1)
    libraries = sorted(tmp_path.glob("*.so"))
    assert first.compiled and len(libraries) == 1
    again = problem(seed=1)
    assert not again.compiled and sorted(tmp_path.glob("*.so")) == libraries
    other = problem(seed=2)
    assert other.compiled and len(list(tmp_path.glob("*.so"))) == 2
    assert again.solve().objective == pytest.approx(first.solve().objective, rel=1e-12)


def test_without_a_compiler_the_virtual_machine_gives_the_same_plan(pendulum, tmp_path,
                                                                    monkeypatch, min_time):
    _, reference = min_time
    robot, sea = pendulum
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=24,
                               cache_dir=tmp_path / "empty", **LIMITS)
    with pytest.warns(ocp.compiled.CompileWarning, match="no-such-compiler"):
        sol = problem.solve()
    assert not problem.compiled and not list((tmp_path / "empty").glob("*.so"))
    assert sol.T == pytest.approx(reference.T, rel=1e-9)


def test_given_boundary_derivatives(pendulum):
    robot, sea = pendulum
    start = ([0.5, -0.3], [0.0, 0.0], [0.0, 0.0])
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [0.8, -0.4], N=12,
                               start_derivatives=start, **LIMITS)
    sol = problem.solve()
    np.testing.assert_allclose(sol.dq[0], start[0], atol=1e-9)
    np.testing.assert_allclose(sol.dq[-1], 0.0, atol=1e-9)
    assert max(sol.verify(10).values()) <= 1e-6


def test_free_goal_derivatives_keep_the_kinematic_limits_at_the_goal(pendulum):
    """With the goal's acceleration and jerk free, the last node's values are decision
    variables and must be bounded too (a minimum-time plan pushes them to the limits): the plan
    keeps every limit to the final time, by the independent check on a 10x finer grid."""
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, START, GOAL, N=12,
                               goal_derivatives=([0.0, 0.0], None, None), **LIMITS)
    sol = problem.solve()
    assert max(sol.verify(samples=10).values()) <= 1e-6
    for name, value in (("ddq", sol.ddq[-1]), ("d3q", sol.d3q[-1])):
        assert np.all(np.abs(value) <= problem.limits[name][1] * (1 + 1e-6)), name
    # minimum time pushes the free end onto a limit: the end rows are what holds it
    assert np.max(np.abs(sol.ddq[-1]) / problem.limits["ddq"][1]) > 1 - 1e-4


# --- the examples' tasks and the animation -----------------------------------------------------


def test_throw_outruns_the_motor_in_the_independent_simulation():
    """The explosive task of examples/panda_throw.py (coarse grid): joint 4 arrives faster than
    its motor can turn, in Pinocchio's simulation of the plan's motor torque."""
    from ocp import panda

    problem = panda.throw_problem(N=10, inner_points=0, compile=False)
    # this grid is too coarse to keep the motor velocity between its nodes (the refinement
    # says so: OCPFailed); the simulation checks the plan at the points
    sol = problem.solve("ruckig", refine=False)
    j, limit = panda.THROW_JOINT, problem.sea.motor_velocity_limit[panda.THROW_JOINT]
    sim = ocp.simulate(sol, rtol=1e-9, atol=1e-9)
    assert sim.deviation < 1e-7
    assert sim.dq[-1, j] == pytest.approx(panda.THROW_SPEED_FACTOR * limit, rel=1e-6)
    assert sim.dq[-1, j] > 1.3 * limit
    assert abs(sol.dtheta[-1, j]) <= limit * (1 + 1e-6)  # the motor is within its limit


@pytest.mark.parametrize("robot_name", ["panda", "chain3"])
def test_animation_holds_the_robot_geometry_and_the_motion(robot_name, tmp_path):
    import base64
    import re

    import umsgpack

    if robot_name == "panda":
        robot = pc.RobotModel.from_example_robot_data("panda")
    else:
        robot = pc.RobotModel.from_pinocchio(random_chain(3, seed=4, prismatic_every=0))
    t = np.linspace(0.0, 0.5, 6)
    q = np.outer(t, np.linspace(0.2, 1.0, robot.n))
    path = ocp.animation.write_animation(robot, t, q, tmp_path / "a.html")
    html = path.read_text()
    assert "MeshCat.Viewer" in html  # the viewer itself is inlined: no server, no download
    commands = [umsgpack.unpackb(base64.b64decode(c))
                for c in re.findall(r"atob\('([A-Za-z0-9+/=]+)'\)", html)]
    objects = [c["object"] for c in commands if c["type"] == "set_object"]
    if robot_name == "panda":  # the collection's link meshes, embedded
        meshes = [o["object"] for o in objects if o["object"].get("type") == "_meshfile_object"]
        assert len(meshes) == len(objects) >= 8
        assert all(m["format"] == "dae" and len(m["data"]) > 1000 for m in meshes)
    else:  # primitives: a sphere per joint, a capsule (triangle mesh) per link
        kinds = [o["geometries"][0]["type"] for o in objects]
        assert kinds.count("SphereGeometry") == robot.n
        assert kinds.count("BufferGeometry") >= robot.n - 1
    animation = [c for c in commands if c["type"] == "set_animation"]
    assert len(animation) == 1 and len(animation[0]["animations"]) >= len(objects)


def test_plan_respects_its_limits_by_an_independent_evaluation(min_time):
    """verify() uses the flat maps that built the NLP; here the motor-side quantities along the
    plan come from Pinocchio (crba, rnea) and finite differences in time of the polynomial
    q(t), evaluated with numpy from the nodes: |u|, |theta'|, |tau| must stay within their
    limits up to the sampling overshoot between the constrained points and the FD error."""
    problem, sol = min_time
    model = sol.robot.pinocchio_model
    data = model.createData()
    K, B = sol.sea.stiffness, sol.sea.motor_inertia
    h, d = sol.h, 1e-3 * sol.h
    worst = {"u": 0.0, "dtheta": 0.0, "spring_torque": 0.0}
    for k in range(sol.N):
        x, v = sol.trajectory.nodes[k], sol.d4q[k]
        coeffs = [x[j] / np.prod(np.arange(1, j + 1)) for j in range(4)] + [v / 24]
        polys = [np.polynomial.Polynomial([c[i] for c in coeffs]) for i in range(sol.n)]

        def tau(s, polys=polys):
            q, dq, ddq = (np.array([p.deriv(m)(s) if m else p(s) for p in polys]) for m in range(3))
            return _spong_tau(model, data, q, dq, ddq), q, dq, ddq

        for s in np.linspace(3 * d, h - 3 * d, 7):
            f = {m: tau(s + m * d)[0] for m in (-2, -1, 0, 1, 2)}
            _, q, dq, ddq = tau(s)
            dtau = (-f[2] + 8 * f[1] - 8 * f[-1] + f[-2]) / (12 * d)
            ddtau = (-f[2] + 16 * f[1] - 30 * f[0] + 16 * f[-1] - f[-2]) / (12 * d ** 2)
            values = {"u": B * (ddq + ddtau / K) + f[0], "dtheta": dq + dtau / K,
                      "spring_torque": f[0]}
            for name, value in values.items():
                worst[name] = max(worst[name], float(np.max(np.abs(value) / problem.limits[name][1])))
    # the limits bind (minimum time: u reaches 0.990 of its limit inside the intervals) and
    # hold; 1e-5 covers the finite differences (about 1e-7 of the limit here)
    assert max(worst.values()) > 0.98
    assert max(worst.values()) < 1 + 1e-5, worst


# --- the coarse-grid guess ---------------------------------------------------------------------


def _taylor_step(x, d4q, h):
    """The state after h of a polynomial of degree 4 (numpy, exact)."""
    q, dq, ddq, d3q = x
    return np.array([q + dq * h + ddq * h**2 / 2 + d3q * h**3 / 6 + d4q * h**4 / 24,
                     dq + ddq * h + d3q * h**2 / 2 + d4q * h**3 / 6,
                     ddq + d3q * h + d4q * h**2 / 2,
                     d3q + d4q * h])


def test_coarse_guess_is_the_coarse_plan_on_the_fine_grid(pendulum, tmp_path):
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=24, cache_dir=tmp_path,
                               **LIMITS)
    guess = problem.coarse_guess(6)
    coarse = problem._coarse[6].solve("linear")
    assert guess.source == "coarse" and guess.N == 24 and guess.solve_seconds > 0
    assert guess.T == coarse.T
    # every fourth node is a coarse node; between them the coarse polynomial (Taylor, numpy)
    x, d4q = guess.trajectory.nodes, guess.trajectory.d4q
    np.testing.assert_allclose(x[::4], coarse.trajectory.nodes, rtol=0, atol=1e-12)
    h = guess.T / guess.N
    for k in range(guess.N):
        np.testing.assert_allclose(x[k + 1], _taylor_step(x[k], d4q[k], h),
                                   rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(d4q, np.repeat(coarse.d4q, 4, axis=0))
    # the coarse plan's kinematic limits hold on the fine guess between its nodes
    s = np.linspace(0.0, h, 11)
    dq = np.array([_taylor_step(x[k], d4q[k], t)[1]
                   for k in range(guess.N) for t in s])
    assert np.abs(dq).max() <= problem.limits["dq"][1].max() * (1 + 1e-9)


def test_a_failing_coarse_grid_falls_back_to_the_linear_guess(pendulum, tmp_path, monkeypatch):
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, [0.0, 0.0], [1.0, -0.5], N=10, cache_dir=tmp_path,
                               **LIMITS)
    solve = ocp.PointToPoint.solve

    def failing(self, guess="linear", **options):
        if self.N == 2:
            raise ocp.OCPFailed("planted failure", "Maximum_Iterations_Exceeded")
        return solve(self, guess, **options)

    monkeypatch.setattr(ocp.PointToPoint, "solve", failing)
    with pytest.warns(UserWarning, match="Maximum_Iterations_Exceeded"):
        guess = problem.coarse_guess()
    assert guess.source == "linear"
    np.testing.assert_array_equal(guess.trajectory.nodes, problem.linear_guess().trajectory.nodes)
    for bad in (1, 11, 2.5):
        with pytest.raises(ValueError, match="coarse grid"):
            problem.coarse_guess(bad)
