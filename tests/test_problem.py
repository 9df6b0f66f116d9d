"""Tests of the composable OCP ``ocp.Problem``: signals, frames, user terms, limits on the
continuous motion.

References are independent of the planner: Pinocchio's forward kinematics (frame placements,
velocities, classical accelerations) and finite differences in time of them for the jerk;
CasADi's AD of the expanded NLP for the derivatives; the ``PointToPoint`` plan for a problem
whose user terms do not bind.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import ocp
import ocp.compiled
import pga_casadi as pc

from nlp_checks import DERIVATIVE_CASES, assert_stage_derivatives_equal_ad
from pendulum_setup import GOAL, LIMITS, START

pytestmark = pytest.mark.usefixtures("compiled_cache")  # a fresh cache (tests/conftest.py)


def _motion(n, seed):
    """q(t) a random polynomial of degree 5 and its derivatives at t (numpy, exact)."""
    c = np.random.default_rng(seed).normal(scale=0.7, size=(6, n))
    polys = [np.polynomial.Polynomial(c[:, i]) for i in range(n)]
    return lambda t, k: np.array([p.deriv(k)(t) if k else p(t) for p in polys])


def _pinocchio_frame(model, data, frame, q, dq, ddq):
    pin.forwardKinematics(model, data, q, dq, ddq)
    pin.updateFramePlacements(model, data)
    fid = model.getFrameId(frame)
    frame_ = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return (data.oMf[fid].translation.copy(), data.oMf[fid].rotation.copy(),
            pin.getFrameVelocity(model, data, fid, frame_).linear.copy(),
            pin.getFrameVelocity(model, data, fid, frame_).angular.copy(),
            pin.getFrameClassicalAcceleration(model, data, fid, frame_).linear.copy())


@pytest.mark.parametrize("robot_name, frame", [("panda", "panda_hand"), ("panda", "panda_link4"),
                                               ("double_pendulum", "link2")])
def test_frame_signals_match_pinocchio(robot_name, frame):
    robot = pc.RobotModel.from_example_robot_data(robot_name)
    n = robot.n
    free = (np.full(n, -np.inf), np.full(n, np.inf))
    problem = ocp.Problem(robot, ocp.SEAParameters(n, 100.0, 0.01), np.zeros(n), np.full(n, 0.1),
                          N=4, velocity_limit=1.0, position_limits=free, compile=False)
    f = problem.frame(frame)
    p = problem.point
    fun = ca.Function("f", [p.q, p.dq, p.ddq, p.d3q],
                      [f.position, f.rotation, f.velocity, f.angular_velocity, f.acceleration,
                       f.jerk])
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    qt = _motion(n, seed=3)
    t0, h = 0.4, 1e-3
    got = [np.asarray(v) for v in fun(*[qt(t0, k) for k in range(4)])]
    ref = _pinocchio_frame(model, data, frame, qt(t0, 0), qt(t0, 1), qt(t0, 2))
    for a, b in zip(got[:5], ref, strict=True):
        np.testing.assert_allclose(a.reshape(b.shape), b, atol=1e-10 * (1 + np.abs(b).max()))
    acc = {k: _pinocchio_frame(model, data, frame, qt(t0 + k * h, 0), qt(t0 + k * h, 1),
                               qt(t0 + k * h, 2))[4] for k in (-2, -1, 1, 2)}
    jerk = (-acc[2] + 8 * acc[1] - 8 * acc[-1] + acc[-2]) / (12 * h)
    assert np.abs(jerk).max() > 0.1
    np.testing.assert_allclose(got[5].reshape(-1), jerk, atol=1e-7 * (1 + np.abs(jerk).max()))


def test_unknown_frame_and_bad_terms_raise_before_any_solve(pendulum):
    robot, sea = pendulum
    problem = ocp.Problem(robot, sea, START, GOAL, N=8, **LIMITS)
    with pytest.raises(ValueError, match="frame 'hand' is not a frame of robot"):
        problem.frame("hand")
    with pytest.raises(ValueError, match="fixed to the base"):
        problem.frame("base_link")
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="'stray' depends on symbols that are not"):
        problem.subject_to(x <= 1.0, name="stray")
    other = ocp.Problem(robot, sea, START, GOAL, N=8, **LIMITS)
    with pytest.raises(ValueError, match="'mixed' depends on symbols"):
        problem.subject_to(other.q[0] <= 1.0, name="mixed")
    with pytest.raises(ValueError, match="'plain' entry 0 is not a comparison"):
        problem.subject_to(problem.q[0] + 1.0, name="plain")
    with pytest.raises(ValueError, match="must be a casadi.SX expression"):
        problem.subject_to(ca.MX.sym("m") <= 1, name="mx")
    with pytest.raises(ValueError, match="'late': at = 1.5 is outside the motion"):
        problem.subject_to(problem.q[0] <= 2.0, at=1.5, name="late")
    with pytest.raises(ValueError, match="via-point 'v': position must be 3"):
        problem.via(0.5, frame="link2", position=[0.1, 0.2], name="v")
    with pytest.raises(ValueError, match="'early': at = -0.1"):
        problem.via(-0.1, q=[0.1, 0.1], name="early")
    with pytest.raises(ValueError, match="integral needs a scalar"):
        problem.integral(problem.q)
    with pytest.raises(ValueError, match="minimize: unknown term"):
        problem.minimize("speed")
    # the start already violates it: an error naming the constraint, before solving
    with pytest.raises(ocp.InfeasibleLimits, match="'above' is violated by the start"):
        problem.subject_to(problem.frame("link2").position[2] >= 10.0, name="above")
    with pytest.raises(ocp.InfeasibleLimits, match="'reach' is violated by the goal"):
        problem.subject_to(problem.q[0] <= 0.9, at="end", name="reach")
    with pytest.raises(ValueError, match="PointToPoint needs q_goal"):
        ocp.PointToPoint(robot, sea, START, None, **LIMITS)
    with pytest.raises(ValueError, match="needs a Cartesian goal"):
        ocp.Problem(robot, sea, START, N=8, **LIMITS).solve()


@pytest.mark.parametrize("kwargs, match", [
    (dict(N=0), "N must be an integer >= 1"),
    (dict(N=2.5), "N must be an integer >= 1"),
    (dict(T=-1.0), "T must be a positive duration"),
    (dict(T=float("nan")), "T must be a positive duration"),
])
def test_linear_guess_rejects_bad_grids(kwargs, match):
    args = dict(q_start=[0.0, 0.0], q_goal=[1.0, 0.0], N=4, T=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ocp.linear_guess(**args)


def test_coarse_problem_is_built_from_its_arguments(pendulum):
    """The coarse grid's scaling is that of a problem built with the coarse N, whether or not
    the fine problem was built first."""
    robot, sea = pendulum
    fresh = ocp.PointToPoint(robot, sea, START, GOAL, N=5, **LIMITS)
    fresh._build()
    for build_fine_first in (False, True):
        fine = ocp.PointToPoint(robot, sea, START, GOAL, N=25, **LIMITS)
        if build_fine_first:
            fine._build()
        coarse = fine.on_grid(5)
        coarse._build()
        np.testing.assert_array_equal(coarse._D, fresh._D)
        assert coarse.N == 5 and fine.N == 25


def _with_terms(problem):
    """Every kind of user term on the pendulum: path constraints on a frame's position and
    speed and on a flat-map signal, a point constraint, a via-point in joint space, an
    integral and an end term in the objective."""
    tip = problem.frame("link2")
    problem.subject_to(tip.position[1] >= -0.2, name="tip y")
    problem.subject_to(ca.sumsqr(tip.velocity) <= 0.3 ** 2, name="tip speed")
    problem.subject_to(ocp.bounded(-2.0, problem.u[0] + problem.dtheta[1], 2.0), name="mixed")
    problem.subject_to(problem.q[0] >= 0.2, at=0.5, name="half way")
    problem.via(0.25, q=[0.3, -0.1], name="quarter")
    problem.minimize(problem.integral(ca.sumsqr(tip.acceleration)), 1e-3)
    problem.minimize(problem.at_end(ca.sumsqr(tip.velocity) + problem.dtheta[0] ** 2), 0.1)
    return problem


@pytest.mark.parametrize("case", ["free T", "fixed T"])
def test_user_terms_join_the_stage_derivatives(pendulum, case, tmp_path):
    """User terms are rows and integrands of the same point function: the hand-assembled
    Jacobian and Hessian equal CasADi's AD of the expanded NLP (IPOPT's and fatrop's)."""
    robot, sea = pendulum
    options = dict(DERIVATIVE_CASES[case])
    if case == "fixed T":
        options.update(T=2.0, goal_derivatives=None)
    assert_stage_derivatives_equal_ad(
        lambda solver, solver_options: _with_terms(ocp.Problem(
            robot, sea, START, GOAL, N=6, solver=solver, inner_points=1, cache_dir=tmp_path,
            solver_options=solver_options, **LIMITS, **options)))


def _tip_values(sol, samples=20):
    """The frame 'link2' along the plan by Pinocchio's forward kinematics (not the planner's
    kinematics): position and speed on a grid ``samples`` times finer."""
    model, data = sol.robot.pinocchio_model, sol.robot.pinocchio_model.createData()
    fine = sol.on_intervals(samples)
    fid = model.getFrameId("link2")
    pos, speed = [], []
    for q, dq in zip(fine["q"], fine["dq"], strict=True):
        pin.forwardKinematics(model, data, q, dq)
        pin.updateFramePlacements(model, data)
        pos.append(data.oMf[fid].translation.copy())
        v = pin.getFrameVelocity(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
        speed.append(np.linalg.norm(v))
    return np.array(pos), np.array(speed)


@pytest.fixture(scope="module")
def plans(pendulum, tmp_path_factory):
    """The pendulum's minimum-time plan with a binding speed bound of the frame 'link2' and a
    position bound that does not bind, with IPOPT and fatrop; and the PointToPoint plan."""
    robot, sea = pendulum
    cache = tmp_path_factory.mktemp("plans")
    reference = ocp.PointToPoint(robot, sea, START, GOAL, N=24, cache_dir=cache, **LIMITS).solve()
    out = {"reference": reference}
    for solver in ("ipopt", "fatrop"):
        problem = ocp.Problem(robot, sea, START, GOAL, N=24, solver=solver, cache_dir=cache,
                              **LIMITS)
        tip = problem.frame("link2")
        problem.subject_to(ca.sumsqr(tip.velocity) <= 0.25 ** 2, name="tip speed")
        problem.subject_to(tip.position[1] >= -0.1, name="tip y")
        out[solver] = problem.solve()
        loose = ocp.Problem(robot, sea, START, GOAL, N=24, solver=solver, cache_dir=cache,
                            **LIMITS)
        loose.subject_to(ca.sumsqr(loose.frame("link2").velocity) <= 10.0, name="tip speed")
        out[solver, "loose"] = loose.solve()
    return out


def test_user_path_constraints_hold_on_the_continuous_motion(plans):
    for solver in ("ipopt", "fatrop"):
        sol = plans[solver]
        pos, speed = _tip_values(sol)
        # the speed bound binds (minimum time) and holds between the nodes, by Pinocchio
        assert speed.max() > 0.25 * (1 - 1e-3), solver
        assert speed.max() <= 0.25 * (1 + 1e-3), (solver, speed.max())
        assert pos[:, 1].min() >= -0.1 * (1 + 1e-3)
        report = sol.verify(20, relative=True)
        assert {"tip speed", "tip y"} <= set(report)
        assert max(report.values()) <= 1e-3, report
        assert sol.T > plans["reference"].T * 1.01  # the bound costs time
    # fatrop's re-solves stop early, within the refinement's objective gap (IPOPT's do not)
    assert plans["fatrop"].T == pytest.approx(plans["ipopt"].T, rel=ocp.problem.REFINE_GAP)


def test_bounds_that_do_not_bind_give_the_point_to_point_plan(plans):
    reference = plans["reference"]
    for solver in ("ipopt", "fatrop"):
        assert plans[solver, "loose"].T == pytest.approx(reference.T, rel=1e-6), solver


def test_cartesian_goal_and_via_points(pendulum, tmp_path):
    robot, sea = pendulum
    model, data = robot.pinocchio_model, robot.pinocchio_model.createData()
    fid = model.getFrameId("link2")
    pin.framesForwardKinematics(model, data, np.array(GOAL))
    target = data.oMf[fid].translation.copy()
    problem = ocp.Problem(robot, sea, START, N=20, cache_dir=tmp_path, **LIMITS)
    problem.goal("link2", target)
    problem.via(0.5, q=[0.6, -0.2], name="middle")
    sol = problem.solve()
    pin.framesForwardKinematics(model, data, sol.q[-1])
    np.testing.assert_allclose(data.oMf[fid].translation, target, atol=1e-8)
    np.testing.assert_allclose(sol.q[10], [0.6, -0.2], atol=1e-9)
    np.testing.assert_allclose(sol.dq[-1], 0.0, atol=1e-9)  # rest at the goal
    assert sol.verify(20, relative=True)["goal_position"] <= 1e-6
    with pytest.raises(ValueError, match="has a q_goal or a goal"):
        problem.goal("link2", target)


def test_refinement_keeps_the_motor_torque_between_the_points(pendulum, tmp_path):
    """Without kinematic limits the minimum-time plan is torque-bound and, constrained at the
    nodes only, overshoots the torque limit between them (the independent check with Pinocchio
    sees it); the refined plan keeps it on a 20x finer grid, by Pinocchio."""
    from ocp import pinocchio_check

    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, START, GOAL, N=8, velocity_limit=8.0,
                               position_limits=([-3.0, -3.0], [3.0, 3.0]),
                               guess_limits=(8.0, 40.0, 1000.0), cache_dir=tmp_path)
    sampled = problem.solve(refine=False)
    assert pinocchio_check.relative_violations(sampled)["u"] > 0.1
    refined = problem.solve()
    assert refined.refinements >= 1
    report = pinocchio_check.relative_violations(refined)
    assert max(report.values()) <= 1e-3, report
    assert max(refined.verify(20, relative=True).values()) <= 1e-3
    assert refined.T > sampled.T  # the gaps it used cost time to close


@pytest.fixture(scope="module")
def fatrop_torque_bound(pendulum, tmp_path_factory):
    """The torque-bound pendulum task of the test above with fatrop: the plan at the points,
    the refined plan (early-stopped re-solves) and the problem."""
    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, START, GOAL, N=8, velocity_limit=8.0,
                               position_limits=([-3.0, -3.0], [3.0, 3.0]),
                               guess_limits=(8.0, 40.0, 1000.0), solver="fatrop",
                               cache_dir=tmp_path_factory.mktemp("fatrop_refine"))
    return problem.solve(refine=False), problem.solve(), problem


def test_fatrop_refined_plan_holds_between_the_points(fatrop_torque_bound):
    """fatrop's re-solves stop at a looser tolerance; the refined plan still keeps every limit
    on a 20x finer grid by Pinocchio."""
    from ocp import pinocchio_check

    sampled, refined, _ = fatrop_torque_bound
    assert pinocchio_check.relative_violations(sampled)["u"] > 0.1
    assert refined.success and refined.refinements >= 1
    report = pinocchio_check.relative_violations(refined)
    assert max(report.values()) <= 1e-3, report
    assert refined.T > sampled.T


def test_refinement_gap_calls_an_accurate_re_solve(fatrop_torque_bound, monkeypatch):
    """Here the refined T lies 35 % above the plan at the points (its lower bound), far more
    than the objective gap: the early-stopped re-solves are followed by an accurate one, which
    the plan without the gap check lacks (one re-solve less, a T no smaller)."""
    from ocp import pinocchio_check
    from ocp import problem as problem_module

    sampled, refined, problem = fatrop_torque_bound
    assert refined.T > sampled.T * (1 + problem_module.REFINE_GAP)
    monkeypatch.setattr(problem_module, "REFINE_GAP", np.inf)
    early = problem.solve()
    assert refined.refinements == early.refinements + 1
    assert refined.T <= early.T * (1 + 1e-9)
    assert max(pinocchio_check.relative_violations(early).values()) <= 1e-3


def test_early_stop_outside_a_bound_at_a_node_is_finished_accurately(fatrop_torque_bound,
                                                                      monkeypatch):
    """Where an early-stopped re-solve leaves a row outside its bound at a node (made to
    happen here once), that re-solve is finished at the first solve's tolerance, and the plan
    still keeps its limits on the continuous motion (Pinocchio)."""
    from ocp import pinocchio_check

    _, _, problem = fatrop_torque_bound
    original, flagged = problem._node_violation, []

    def node_violation(solution, worst=None):
        if worst is None and not flagged:  # the check after an early-stopped re-solve
            flagged.append(solution)
            return 1.0
        return original(solution, worst)

    log = []  # (solver, checks flagged before the call)

    class Logged:
        def __init__(self, solver, label):
            self.solver, self.label = solver, label

        def __call__(self, **kwargs):
            log.append((self.label, len(flagged)))
            return self.solver(**kwargs)

        def stats(self):
            return self.solver.stats()

    monkeypatch.setattr(problem, "_node_violation", node_violation)
    monkeypatch.setattr(problem, "_solver", Logged(problem._solver, "accurate"))
    monkeypatch.setattr(problem, "_warm", Logged(problem._warm_solver(), "early"))
    # fatrop's accurate re-solves from a previous solution: the re-solves' scaled NLP
    monkeypatch.setattr(problem, "_accurate", Logged(problem._accurate_resolver(), "accurate"))
    sol = problem.solve()
    assert len(flagged) == 1
    after = [label for label, n in log if n == 1]
    assert after[0] == "accurate", log  # the flagged re-solve finished accurately
    assert sol.success
    assert max(pinocchio_check.relative_violations(sol).values()) <= 1e-3


def test_a_fatrop_failure_names_the_solver_that_converges_there(pendulum, tmp_path):
    """fatrop stopped before it converges: OCPFailed with its status, its iterations, and the
    hint to solve with IPOPT; IPOPT's failures carry no such hint."""
    robot, sea = pendulum
    kwargs = dict(N=8, velocity_limit=8.0, position_limits=([-3.0, -3.0], [3.0, 3.0]),
                  guess_limits=(8.0, 40.0, 1000.0), cache_dir=tmp_path)
    stopped = {"fatrop": {"fatrop.max_iter": 2}, "ipopt": {"ipopt.max_iter": 2}}
    for solver, options in stopped.items():
        problem = ocp.PointToPoint(robot, sea, START, GOAL, solver=solver,
                                   solver_options=options, **kwargs)
        with pytest.raises(ocp.OCPFailed, match="did not find a solution") as err:
            problem.solve(refine=False)
        assert err.value.iterations <= 3
        assert ("solver='ipopt'" in str(err.value)) == (solver == "fatrop"), str(err.value)


def test_re_solves_solver_is_built_in_a_thread_beside_the_first_solve(fatrop_torque_bound,
                                                                       monkeypatch):
    """The refinement's solver is constructed while the first solve runs, in a thread of its
    own, once per problem, and the re-solves use it; solve(refine=False) does not build it."""
    import threading

    _, refined, problem = fatrop_torque_bound
    build, threads = problem._build_warm_solver, []

    def recorded():
        threads.append(threading.current_thread())
        return build()

    monkeypatch.setattr(problem, "_build_warm_solver", recorded)
    monkeypatch.setattr(problem, "_warm", None)
    problem.solve(refine=False)
    assert threads == []
    sol = problem.solve()
    assert len(threads) == 1 and threads[0] is not threading.main_thread()
    assert sol.refinements == refined.refinements >= 1 and sol.T == pytest.approx(refined.T, rel=1e-9)
    problem.solve()
    assert len(threads) == 1  # built once


def test_an_error_building_the_re_solves_solver_is_raised_by_the_solve(fatrop_torque_bound,
                                                                       monkeypatch):
    _, _, problem = fatrop_torque_bound

    def broken():
        raise RuntimeError("the re-solves' solver refused its options")

    monkeypatch.setattr(problem, "_build_warm_solver", broken)
    monkeypatch.setattr(problem, "_warm", None)
    with pytest.raises(RuntimeError, match="refused its options"):
        problem.solve()
    assert problem._warm is None  # tried again at the next solve, not the old error kept


def test_independent_check_carries_the_payload(pendulum, tmp_path):
    """A payload plan holds its limits on the loaded robot by Pinocchio (the payload added with
    Pinocchio's own inertia algebra) and not on the bare one: the check sees the payload."""
    from ocp import pinocchio_check

    robot, sea = pendulum
    sol = ocp.PointToPoint(robot, sea, START, GOAL, N=16, payload=pc.Payload(0.1, (0.0, 0.0, 0.1)),
                           cache_dir=tmp_path, **LIMITS).solve()
    assert max(pinocchio_check.relative_violations(sol).values()) <= 1e-3
    loaded = pinocchio_check.continuous_values(sol, refine=5)
    bare = pinocchio_check.continuous_values(sol, refine=5, model=robot.pinocchio_model)
    plan = sol.evaluate(loaded["t"])["u"]
    scale = np.abs(plan).max()
    assert np.abs(loaded["u"] - plan).max() <= 1e-5 * scale  # finite differences in time
    assert np.abs(bare["u"] - plan).max() > 1e-2 * scale


def test_designed_stiffness_plan_holds_on_the_continuous_motion(pendulum, tmp_path):
    """With K a decision variable the refinement checks the rows with the plan's K; Pinocchio
    with that K confirms the limits on the 20x finer grid."""
    from ocp import pinocchio_check

    robot, _ = pendulum
    sea = ocp.SEAParameters(2, stiffness=50.0, motor_inertia=0.01, torque_limit=[0.9, 0.6],
                            motor_velocity_limit=4.0, deflection_limit=0.05)
    sol = ocp.PointToPoint(robot, sea, START, GOAL, N=12, design=("stiffness",),
                           stiffness_bounds=(12.0, 200.0), velocity_limit=8.0,
                           position_limits=([-3.0, -3.0], [3.0, 3.0]),
                           guess_limits=(8.0, 40.0, 1000.0), cache_dir=tmp_path).solve()
    report = pinocchio_check.relative_violations(sol)
    assert sol.refinements >= 1  # constrained at the nodes only, u overshoots by 84 % here
    assert max(report.values()) <= 1e-3, (sol.refinements, report)


def test_end_term_sets_the_final_velocity(pendulum, tmp_path):
    """A fixed-duration motion with the velocity at T free: an end term pulls it to a target,
    which the plan reaches (the term is zero there) while the limits hold."""
    robot, sea = pendulum
    problem = ocp.Problem(robot, sea, START, GOAL, N=16, T=1.5, objective="jerk",
                          goal_derivatives=(None, None, None), cache_dir=tmp_path, **LIMITS)
    target = np.array([0.3, -0.2])
    problem.minimize(problem.at_end(ca.sumsqr(problem.dq - ca.DM(target))), 1e6)
    sol = problem.solve()
    np.testing.assert_allclose(sol.dq[-1], target, atol=1e-3)
    assert max(sol.verify(20, relative=True).values()) <= 1e-3
    with pytest.raises(ValueError, match="depends on d4q"):
        problem.at_end(problem.u[0])


@pytest.mark.parametrize("solver, options, key", [
    ("ipopt", {"ipopt.max_itr": 50}, "ipopt.max_itr"),
    ("ipopt", {"ipopt.tol": "tight"}, "ipopt.tol"),
    ("fatrop", {"fatrop.max_itr": 50}, "fatrop.max_itr"),
])
def test_a_solver_option_the_solver_refuses_raises_at_construction(pendulum, solver, options, key):
    robot, sea = pendulum
    with pytest.raises(ocp.solver_options.SolverOptionError, match=key.replace(".", r"\.")) as err:
        ocp.Problem(robot, sea, START, GOAL, N=8, solver=solver, solver_options=options, **LIMITS)
    assert err.value.key == key
    # the planner's own keys are not passed to the solver's check
    ocp.Problem(robot, sea, START, GOAL, N=8, solver=solver,
                solver_options={"structured_derivatives": True, "objective_scale": 10.0}, **LIMITS)



def test_linear_guess_is_a_straight_line_at_rest_that_keeps_the_chain():
    """The straight-line guess: rest at both ends, every node on the line, and its nodes the
    exact Taylor steps of constant q'''' per interval (the planner's chain), by numpy; its
    default duration puts the fastest joint's peak speed on its limit."""
    from math import factorial

    q0, q1, N = np.array([0.2, -0.4, 1.0]), np.array([1.0, 0.6, 1.0]), 17
    v = np.array([2.0, 0.5, 1.0])
    T = ocp.guess.line_duration(q0, q1, [v])
    g = ocp.linear_guess(q0, q1, N, T)
    np.testing.assert_allclose(g.trajectory.nodes[0], np.vstack([q0, np.zeros((3, 3))]), atol=1e-12)
    np.testing.assert_allclose(g.trajectory.nodes[-1], np.vstack([q1, np.zeros((3, 3))]), atol=1e-9)
    s = (g.trajectory.nodes[:, 0, :2] - q0[:2]) / (q1 - q0)[:2]  # the fraction of the line, per joint
    np.testing.assert_allclose(s[:, 0], s[:, 1], atol=1e-12)
    np.testing.assert_allclose(g.trajectory.nodes[:, :, 2], np.tile([1.0, 0, 0, 0], (N + 1, 1)), atol=0)
    h = T / N
    for k in range(N):
        for r in range(4):
            step = sum(g.trajectory.nodes[k, r + j] * h ** j / factorial(j) for j in range(4 - r))
            step = step + g.trajectory.d4q[k] * h ** (4 - r) / factorial(4 - r)
            np.testing.assert_allclose(g.trajectory.nodes[k + 1, r], step, rtol=1e-9, atol=1e-9 / T ** r)
    # the speed on a fine grid of the exact polynomial pieces: the slowest joint (index 1,
    # 1.0 rad at 0.5 rad/s) reaches its limit, none exceeds it
    fine = ocp.linear_guess(q0, q1, 400, T)
    speed = np.max(np.abs(fine.trajectory.nodes[:, 1]), axis=0)
    assert speed[1] == pytest.approx(v[1], rel=1e-3)
    assert np.all(speed <= v * (1 + 1e-3))
