"""Operation counts, test trajectories and the C timing harness on small cases (the benchmarks
themselves are not run in CI).

The counts are checked against hand counts from the equations (the Newton-Euler step of
``dynamics.newton_euler``'s docstring, a cross-product bracket) and against the paper's Table 3
where our primitive is the paper's; the trajectories against finite differences.
"""

import os
import shutil
import subprocess
import sys
from math import comb
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import pga_casadi as pc
from pga_casadi import algebra, opcount
from pga_casadi.dynamics import newton_euler
from pga_casadi.kinematics import INPUT_NAMES
from pga_casadi.testing.chains import random_chain
from pga_casadi.trajectories import cosine_motion, polynomial_motion


def test_count_of_a_cross_product_bracket_is_the_hand_count():
    X, V = ca.SX.sym("X", 6), ca.SX.sym("V", 6)
    c = opcount.count_expr([X, V], [algebra.bracket(X, V)])
    # [w x x; w x y + v x x]: three cross products (6 mult, 3 add each) and one vector sum
    assert (c["mul"], c["add"]) == (18, 12)
    A, x = ca.SX.sym("A", 36), ca.SX.sym("x", 6)
    c = opcount.count_expr([A, x], [ca.mtimes(ca.reshape(A, 6, 6), x)])
    assert (c["mul"], c["add"]) == (36, 30)


def test_primitives_that_are_the_papers_have_the_papers_table_3_counts():
    X, V, M1, M2 = ca.SX.sym("X", 6), ca.SX.sym("V", 6), ca.SX.sym("M1", 8), ca.SX.sym("M2", 8)
    A, B, x = ca.SX.sym("A", 36), ca.SX.sym("B", 36), ca.SX.sym("x", 6)
    ours = {
        ("Lie bracket", "pga"): opcount.count_expr([X, V], [algebra.bracket(X, V)]),
        ("motor product (GP)", "pga"): opcount.count_expr([M1, M2], [algebra.motor_product(M1, M2)]),
        ("6x6 matrix-vector (6MV)", "pga"):
            opcount.count_expr([A, x], [ca.mtimes(ca.reshape(A, 6, 6), x)]),
        ("6x6 matrix product (6MM)", "poe"):
            opcount.count_expr([A, B], [ca.mtimes(ca.reshape(A, 6, 6), ca.reshape(B, 6, 6))]),
    }
    for (name, method), c in ours.items():
        assert (c["mul"], c["add"]) == opcount.PAPER_TABLE3[name][method], name


def newton_euler_hand_count(order: int) -> tuple:
    """Multiplications and additions of f^(0..order) by the formulas of newton_euler's docstring
    for a generic body (full I_c, c off the origin, dense twists), counted term by term:
    u^(m) = v^(m) + w^(m) x c and h^(m) = I_c w^(m) for m = 0..order+1; for each j a cross
    product per Leibniz term, a scaling per binomial C(j, m) > 1, the mass, c x f."""
    mul = (order + 2) * (6 + 9)  # w x c; I_c w
    add = (order + 2) * (6 + 6)  # w x c + v; I_c w
    for j in range(order + 1):
        scalings = sum(comb(j, m) > 1 for m in range(j + 1))
        mul += 2 * (6 * (j + 1) + 3 * scalings) + 3 + 6  # f and n sums; mass; c x f
        add += 2 * (3 * (j + 1) + 3 * (j + 1)) + 6  # crosses and sums of f and n; c x f + n
    return mul, add


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_newton_euler_step_is_the_hand_count(order):
    rng = np.random.default_rng(order)
    L = rng.normal(size=(3, 3))
    inertia = pc.model.spatial_inertia(2.5, rng.normal(size=3), L @ L.T + np.eye(3))
    Vb = [ca.SX.sym(f"V{m}", 6) for m in range(order + 2)]
    c = opcount.count_expr(Vb, newton_euler(inertia, Vb, order))
    assert (c["mul"], c["add"]) == newton_euler_hand_count(order)


@pytest.mark.parametrize("formulation", ["local", "paper"])
def test_newton_euler_phase_per_joint_is_the_hand_count(formulation):
    """The phase split of inverse_dynamics_phases on generic chains: one more joint adds one
    Newton-Euler step, and nothing of it is shared with the forward pass."""
    order, counts = 1, {}
    for n in (3, 4):
        robot = pc.RobotModel.from_pinocchio(random_chain(n, seed=1, prismatic_every=0))
        qd = [ca.SX.sym(INPUT_NAMES[j], n) for j in range(order + 3)]
        ph = pc.inverse_dynamics_phases(robot, qd, order, formulation)
        forward = [x for V in ph["twists"] for x in V]
        ne = forward + [x for f in ph["wrenches"] for x in f]
        a, b = opcount.count_expr(qd, forward), opcount.count_expr(qd, ne)
        counts[n] = (b["mul"] - a["mul"], b["add"] - a["add"])
        assert len(ph["twists"]) == n and len(ph["wrenches"][0]) == order + 1
        tau = ca.Function("t", qd, ph["tau"])
        ref = pc.inverse_dynamics(robot, order, formulation=formulation)
        x = [np.linspace(-1, 1, n) * (k + 1) for k in range(order + 3)]
        for got, want in zip(tau(*x), ref(*x)):
            assert np.allclose(np.array(got), np.array(want), rtol=1e-14, atol=1e-14)
    per_joint = tuple(counts[4][k] - counts[3][k] for k in range(2))
    assert per_joint == newton_euler_hand_count(order)


def test_the_cli_prints_the_counts_of_the_benchmark(capsys):
    """``pga-casadi info`` and ``benchmarks.opcount`` count the same Function the same way: the
    CLI's line for order 1 of the Panda holds the instruction count and the operation counts of
    ``opcount.count`` of ``inverse_dynamics(robot, 1)``, which are the benchmark's Panda total,
    and those add up to the graph's operations read independently from the Function's
    instruction list."""
    from benchmarks.opcount import algorithm_counts
    from pga_casadi.cli import main

    assert main(["info", "--robot", "panda", "--order", "1"]) == 0
    line = next(row for row in capsys.readouterr().out.splitlines() if "order 1:" in row)
    f = pc.inverse_dynamics(pc.RobotModel.from_example_robot_data("panda"), 1)
    c = opcount.count(f)
    benchmark = algorithm_counts(order=1, sizes=(2, 3))["panda"]["pga"]["total"]
    assert benchmark == c and c["instructions"] == f.n_instructions()
    assert f"{f.n_instructions()} instructions" in line
    for kind in ("mul", "add", "neg", "trig", "other"):
        assert (f"{c[kind]} {kind}" in line) == (c[kind] > 0), (kind, line)
    operations = sum(1 for k in range(f.n_instructions())
                     if f.instruction_id(k) not in (ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT))
    assert sum(c[k] for k in ("mul", "add", "neg", "trig", "other")) == operations
    y = ca.MX.sym("y")
    with pytest.raises(TypeError, match="SX casadi.Function"):
        opcount.count(ca.Function("g", [y], [2 * y]))


@pytest.mark.parametrize("motion", ["cosine", "polynomial"])
def test_trajectories_match_finite_differences(motion):
    coeffs = np.random.default_rng(5).normal(size=(6, 3))
    at = {"cosine": lambda t: cosine_motion(t, 5),
          "polynomial": lambda t: polynomial_motion(coeffs, t, 7)}[motion]
    h = 1e-5
    for k in range(len(at(0.7)) - 1):
        fd = (at(0.7 + h)[k] - at(0.7 - h)[k]) / (2 * h)
        assert np.allclose(fd, at(0.7)[k + 1], rtol=1e-6, atol=1e-6)
    assert np.allclose(polynomial_motion(coeffs, 0.0, 8)[:6], coeffs)
    assert not np.any(polynomial_motion(coeffs, 0.3, 8)[6:])


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_generated_c_timing_checks_its_outputs(tmp_path):
    """The harness's compiled C returns the Function's values (computed here with numpy), one
    timing per repeat, and refuses a program whose outputs disagree with CasADi's."""
    from benchmarks import ctiming  # the harness under test, not a fixture

    x = ca.SX.sym("x", 3)
    f = ca.Function("f", [x], [ca.sin(x) * x[0], ca.dot(x, x)])
    x0 = np.array([0.1, 0.2, 0.3])
    program = ctiming.build("tiny", f, [x0], "pytest", directory=tmp_path)
    assert program.folder.parent.parent == tmp_path
    out = program.run(1000, 3)
    np.testing.assert_allclose(out["outputs"][0], np.sin(x0) * x0[0], rtol=1e-15)
    np.testing.assert_allclose(out["outputs"][1], [x0 @ x0], rtol=1e-15)
    assert len(out["ns_per_call"]) == 3 and np.all(np.isfinite(out["ns_per_call"]))
    times = ctiming.time_functions({"tiny": f}, {"tiny": [x0]}, calls=100, repeats=2, tag="pytest",
                                   directory=tmp_path)
    assert list(times) == ["tiny"] and len(times["tiny"]) == 2
    with pytest.raises(RuntimeError, match="generated C of 'tiny' disagrees with CasADi"):
        ctiming.build("tiny", f, [x0], "pytest", rtol=-1.0, directory=tmp_path)  # any difference fails


BENCHMARKS = sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "benchmarks").glob("*.py")
                    if "__main__" in p.read_text())


@pytest.mark.parametrize("name", BENCHMARKS)
def test_a_benchmark_run_as_a_script_says_how_to_run_it(name):
    """``python benchmarks/x.py`` would import benchmarks/ocp.py as the package ocp: each
    benchmark stops with the module command instead, before importing anything."""
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run([sys.executable, f"benchmarks/{name}.py", "--help"], cwd=root,
                         capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(root)))
    assert run.returncode == 1
    assert run.stderr.strip() == f"run it from the repository root as a module: python -m benchmarks.{name}"


def test_every_benchmark_imports_as_a_module():
    root = Path(__file__).resolve().parents[1]
    code = "import importlib\n" + "".join(f"importlib.import_module('benchmarks.{n}')\n" for n in BENCHMARKS)
    subprocess.run([sys.executable, "-c", code], cwd=root, check=True,
                   env=dict(os.environ, PYTHONPATH=str(root)))


# The rockit baseline of benchmarks/ocp.py on CasADi's own fatrop plugin. rockit imposes the
# limits at its integrator grid only (the nodes and the inner points), with the same chain of
# integrators (RK4 is exact on it): its task is a relaxation of the planner's, which bounds the
# kinematic limits between the points and u on both sides of every node. So rockit's minimum
# time is at most the planner's, and close to it.

@pytest.fixture(scope="module")
def pendulum_task(pendulum):
    import ocp

    from pendulum_setup import GOAL, LIMITS, START

    robot, sea = pendulum
    problem = ocp.PointToPoint(robot, sea, START, GOAL, N=8, inner_points=1, solver="fatrop",
                               **LIMITS)
    return problem, pc.inverse_dynamics(robot, order=2)


@pytest.mark.usefixtures("compiled_cache")
def test_rockit_with_fatrop_solves_a_relaxation_of_the_planners_task(pendulum_task):
    from benchmarks.ocp_baselines import rockit_baseline
    from ocp.backends import solver_status

    problem, idf = pendulum_task
    plan = problem.solve(refine=False)
    # fatrop refuses an NLP whose rows it cannot assign to stages: a solve is the check
    task, T, _ = rockit_baseline(problem, idf, "fatrop", {"record_time": True})
    T_rockit = float(task.solve().value(T))
    assert solver_status("fatrop", task._method.opti.stats()) == "Solve_Succeeded"
    assert 0.9 * plan.T <= T_rockit <= plan.T * (1 + 1e-6)
    # the same rockit task with IPOPT, an independent solver, finds the same minimum time
    ipopt_task, T_ipopt, _ = rockit_baseline(problem, idf, "ipopt")
    assert float(ipopt_task.solve().value(T_ipopt)) == pytest.approx(T_rockit, rel=1e-6)


@pytest.mark.usefixtures("compiled_cache")
def test_rockit_baseline_refuses_what_it_cannot_run(pendulum_task):
    import ocp
    from benchmarks.ocp_baselines import rockit_baseline

    from pendulum_setup import GOAL, LIMITS, START

    problem, idf = pendulum_task
    ipopt_problem = ocp.PointToPoint(problem.robot, problem.sea, START, GOAL, N=8, **LIMITS)
    with pytest.raises(ValueError, match="objective_scale"):
        rockit_baseline(ipopt_problem, idf, "fatrop")
    with pytest.raises(ValueError, match="solver"):
        rockit_baseline(problem, idf, "snopt")


def test_the_slack_of_a_row_is_its_distance_to_the_nearer_finite_bound():
    """``solve_levers.slack_and_multiplier``: equalities and free rows are left out, a row
    beyond its bound has slack 0, the multiplier counts by its magnitude."""
    from benchmarks.solve_levers import slack_and_multiplier

    inf = np.inf
    value = np.array([0.5, 2.0, 0.9, -3.0, 1.0, 4.0])
    lower = np.array([0.0, 2.0, -inf, -inf, 0.0, -1.0])
    upper = np.array([1.0, 2.0, 1.0, inf, 0.5, inf])
    lam = np.array([-0.1, 7.0, 0.3, 0.0, 2.0, -0.2])
    s, z, rows = slack_and_multiplier(value, lower, upper, lam)
    assert rows.tolist() == [True, False, True, False, True, True]  # equality, free left out
    np.testing.assert_allclose(s, [0.5, 0.1, 0.0, 5.0])  # 1.0 lies 0.5 beyond its upper bound
    np.testing.assert_allclose(z, [0.1, 0.3, 2.0, 0.2])
    with pytest.raises(ValueError, match="lengths 6, 6, 6, 5"):
        slack_and_multiplier(value, lower, upper, lam[:5])
    with pytest.raises(ValueError, match=r"lower > upper at rows \[0\]"):
        slack_and_multiplier([0.0, 0.0], [2.0, 0.0], [1.0, 1.0], [0.0, 0.0])


def test_the_decades_count_every_ratio_once_with_open_ends():
    from benchmarks.solve_levers import decades

    ratio = np.array([0.0, 1e-20, 0.5, 1.0, 9.99, 10.0, 1e13, np.inf])
    counts = decades(ratio, low=-12, high=12)
    assert counts == {-13: 2, -1: 1, 0: 2, 1: 1, 12: 2}
    assert sum(counts.values()) == ratio.size
    with pytest.raises(ValueError, match="not NaN"):
        decades(np.array([1.0, np.nan]))


def test_the_velocity_row_at_a_node_is_the_b_spline_control_point():
    """``solve_levers.bspline_coefficients``: on a cubic spline with uniform knots 1/N
    (scipy's BSpline, random coefficients), the row of node k applied to (p0, f, f', f'', w)
    there gives the coefficient of the basis function centred at node k; the other rows are
    the Bernstein ones."""
    from scipy.interpolate import BSpline

    from benchmarks.solve_levers import bspline_coefficients
    from ocp.nlp import bernstein_coefficients

    N = 7
    h = 1.0 / N
    knots = h * np.arange(-3, N + 4)
    c = np.random.default_rng(3).normal(size=knots.size - 4)
    f = BSpline(knots, c, 3)
    B = bspline_coefficients(1, N)
    for k in range(N + 1):
        s = k * h
        y = np.array([0.3, f(s), f(s, 1), f(s, 2), -0.7])  # p0 and w: any values
        assert B[1] @ y == pytest.approx(c[k + 1], abs=1e-12)  # B_{k+1} peaks at node k
    np.testing.assert_array_equal(B[2], 0.0)
    np.testing.assert_array_equal(B[[0, 3]], bernstein_coefficients(1, N)[[0, 3]])
    for r in (2, 3):
        np.testing.assert_array_equal(bspline_coefficients(r, N), bernstein_coefficients(r, N))
