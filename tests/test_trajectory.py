"""The sampled trajectory type (ocp.trajectory): its exact state against numpy polynomials built
from the node values, its shape checks, and the guess and the solution that carry it."""

from __future__ import annotations

import json
from math import factorial

import numpy as np
import pytest

import ocp
import pga_casadi as pc
from ocp.trajectory import QuarticTrajectory
from pga_casadi.testing.chains import random_chain


def _random_trajectory(rng, t, n=3) -> QuarticTrajectory:
    N = t.size - 1
    return QuarticTrajectory(t, *(rng.normal(size=(N + 1, n)) for _ in range(4)),
                             rng.normal(size=(N, n)))


def test_state_is_the_taylor_polynomial_of_the_interval_on_its_right():
    rng = np.random.default_rng(5)
    t = np.array([0.0, 0.3, 0.5, 1.2])  # a non-uniform grid
    traj = _random_trajectory(rng, t)
    times = np.r_[rng.uniform(0.0, 1.2, 20), t]
    state = traj.state(times)
    assert state.shape == (times.size, 4, traj.n)
    for m, tm in enumerate(times):
        k = min(int(np.searchsorted(t, tm, side="right")) - 1, traj.N - 1)
        coeffs = [traj.q[k], traj.dq[k], traj.ddq[k], traj.d3q[k], traj.d4q[k]]
        for j in range(traj.n):
            p = np.polynomial.Polynomial([c[j] / factorial(i) for i, c in enumerate(coeffs)])
            expected = [p.deriv(r)(tm - t[k]) if r else p(tm - t[k]) for r in range(4)]
            np.testing.assert_allclose(state[m, :, j], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(traj.state(t[:-1]), traj.nodes[:-1])  # a node: its own state
    with pytest.raises(ValueError, match="times must lie"):
        traj.state(1.3)


def test_bad_shapes_and_grids_are_refused_naming_the_array():
    rng = np.random.default_rng(1)
    good = _random_trajectory(rng, np.linspace(0.0, 1.0, 5))
    arrays = {name: getattr(good, name) for name in ("t", "q", "dq", "ddq", "d3q", "d4q")}
    for name, value, match in [("d4q", good.d4q[:-1], r"d4q must have shape \(4, 3\)"),
                               ("ddq", good.ddq[:, :2], r"ddq must have shape \(5, 3\)"),
                               ("q", good.q[:-1], r"q must have shape \(N\+1, n\)"),
                               ("t", good.t[::-1], "strictly increasing"),
                               ("t", np.r_[good.t[:-1], np.nan], "finite")]:
        with pytest.raises(ValueError, match=match):
            QuarticTrajectory(**{**arrays, name: value})
    with pytest.raises(ValueError, match=r"nodes must have shape \(N\+1, 4, n\)"):
        QuarticTrajectory.on_grid(1.0, good.nodes[:-1], good.d4q)
    with pytest.raises(ValueError, match="T must be a positive duration"):
        QuarticTrajectory.on_grid(-1.0, good.nodes, good.d4q)


@pytest.fixture(scope="module")
def chain():
    robot = pc.RobotModel.from_pinocchio(random_chain(2, 3))
    sea = ocp.SEAParameters(2, 400.0, 0.05, torque_limit=[8.0, 3.0])
    return robot, sea, {"u": (-sea.torque_limit, sea.torque_limit)}


def test_a_guess_and_the_solution_made_of_it_carry_one_trajectory(chain, tmp_path):
    robot, sea, limits = chain
    guess = ocp.ruckig_guess([[0.0, 0.2], [0.0, 0.0], [0.0, 0.0]], [[0.6, -0.3], [0.0, 0.0], [0.0, 0.0]],
                             N=8, velocity_limit=1.0, acceleration_limit=4.0, jerk_limit=40.0)
    traj = guess.trajectory
    assert (guess.T, guess.N) == (traj.T, traj.N) and guess.t is traj.t
    np.testing.assert_allclose(traj.t, np.linspace(0.0, guess.T, 9), rtol=0, atol=1e-15)
    plan = ocp.Solution(robot, sea, limits, traj, solve_seconds=0.5)
    assert plan.trajectory is traj and (plan.T, plan.N, plan.n) == (traj.T, 8, 2)
    times = np.linspace(0.0, plan.T, 37)
    values = plan.evaluate(times)
    state = traj.state(times)
    for i, name in enumerate(("q", "dq", "ddq", "d3q")):
        np.testing.assert_allclose(values[name], state[:, i], rtol=1e-12, atol=1e-12)
    # a plan saved before durations were *_seconds reads its solve time under the new name
    npz, js = plan.save(tmp_path / "plan")
    info = json.loads(js.read_text())
    assert info["solve_seconds"] == 0.5
    info["solve_time_s"] = info.pop("solve_seconds")
    js.write_text(json.dumps(info))
    again = ocp.Solution.load(tmp_path / "plan", robot)
    assert again.solve_seconds == 0.5
    # (the file holds the left limits at T: the guess's last node is not its polynomial's end)
    np.testing.assert_allclose(again.trajectory.nodes[:-1], traj.nodes[:-1], rtol=0, atol=1e-12)
    with pytest.raises(TypeError, match="QuarticTrajectory"):
        ocp.Solution(robot, sea, limits, traj.nodes)
    uneven = QuarticTrajectory(traj.t ** 2 / traj.t[-1], traj.q, traj.dq, traj.ddq, traj.d3q, traj.d4q)
    with pytest.raises(ValueError, match="t_k = k T / N"):
        ocp.Solution(robot, sea, limits, uneven)
