"""Solution.limit_usage and Solution.active_limits on a plan whose motion is known in closed
form: the line q(t) = q_start + (t / T) (q_goal - q_start) at the constant velocity
(q_goal - q_start) / T, given as the plan's trajectory. Its usage of the joint range and of
the velocity limit follows from that formula, its deflection tau / K from Pinocchio's RNEA;
the spans are read off those numbers."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ocp
import pga_casadi as pc
from pga_casadi.testing.chains import random_chain

Q_START, Q_GOAL, T, N, SAMPLES = np.array([0.0, 0.2]), np.array([0.6, -0.3]), 0.8, 6, 5


@pytest.fixture(scope="module")
def plan():
    robot = pc.RobotModel.from_pinocchio(random_chain(2, 3))
    sea = ocp.SEAParameters(2, 400.0, 0.05, torque_limit=[8.0, 3.0], deflection_limit=0.04)
    limits = {"q": (np.array([-0.1, -np.inf]), np.array([0.7, np.inf])),  # joint 2: no range
              "dq": (np.full(2, -0.75), np.full(2, 0.75)),
              "deflection": (-sea.deflection_limit, sea.deflection_limit)}
    nodes = np.zeros((N + 1, 4, 2))  # the node states; constant velocity, no q'''' either
    nodes[:, 0] = Q_START + np.linspace(0.0, 1.0, N + 1)[:, None] * (Q_GOAL - Q_START)
    nodes[:, 1] = (Q_GOAL - Q_START) / T
    trajectory = ocp.QuarticTrajectory.on_grid(T, nodes, np.zeros((N, 2)))
    return ocp.Solution(robot, sea, limits, trajectory)


def test_limit_usage_is_each_quantity_over_its_limit(plan):
    t, usage = plan.limit_usage(SAMPLES)
    grid = np.tile(np.linspace(0.0, T / N, SAMPLES + 1), N) + np.repeat(np.arange(N) * T / N, SAMPLES + 1)
    np.testing.assert_allclose(t, grid, rtol=0, atol=1e-15)
    assert set(usage) == {"q", "dq", "deflection"}
    q = Q_START + np.outer(t / T, Q_GOAL - Q_START)
    dq = (Q_GOAL - Q_START) / T  # (0.75, -0.625)
    # the range (-0.1, 0.7): centre 0.3, half-range 0.4; no range on joint 2
    np.testing.assert_allclose(usage["q"][:, 0], np.abs(q[:, 0] - 0.3) / 0.4, rtol=1e-12, atol=1e-15)
    assert np.all(np.isnan(usage["q"][:, 1]))
    np.testing.assert_allclose(usage["dq"], np.tile(np.abs(dq) / 0.75, (t.size, 1)), rtol=1e-12)
    model = plan.robot.pinocchio_model
    data = model.createData()
    tau = np.array([pin.rnea(model, data, qk, dq, np.zeros(2)) for qk in q])  # q'' = 0
    np.testing.assert_allclose(usage["deflection"], np.abs(tau / plan.sea.stiffness) / 0.04,
                               rtol=1e-9, atol=1e-12)


def _spans(t, on):
    """(start, end) times of the maximal runs of True in ``on``."""
    out, start = [], None
    for k, flag in enumerate(on):
        if flag and start is None:
            start = k
        if start is not None and (not flag or k == len(on) - 1):
            end = k if flag else k - 1
            out.append((t[start], t[end]))
            start = None
    return out


def test_active_limits_are_the_spans_at_the_threshold(plan):
    """At threshold 0.52 (no sample's usage is that close) the range is used near both ends
    (two spans), the velocity of joint 1 all the time (usage 1) and that of joint 2 at 0.833;
    at 0.9 only joint 1's velocity is active."""
    rows = plan.active_limits(threshold=0.52, samples=SAMPLES)
    t, _ = plan.limit_usage(SAMPLES)
    q0 = Q_START[0] + t / T * (Q_GOAL[0] - Q_START[0])
    range_use = np.abs(q0 - 0.3) / 0.4
    expected = [("q", "joint1", a, b, 0.75) for a, b in _spans(t, range_use >= 0.52)]
    expected += [("dq", "joint1", 0.0, T, 1.0), ("dq", "joint2", 0.0, T, 0.625 / 0.75)]
    kinematic = [(r["limit"], r["joint"], r["start"], r["end"], r["peak"]) for r in rows
                 if r["limit"] in ("q", "dq")]
    assert len(expected) == 4 and len(kinematic) == 4
    for got, want in zip(sorted(kinematic), sorted(expected), strict=True):
        assert got[:2] == want[:2]
        np.testing.assert_allclose(got[2:], want[2:], rtol=1e-12, atol=1e-15)
    assert [r["start"] for r in rows] == sorted(r["start"] for r in rows)
    above = [(r["limit"], r["joint"]) for r in plan.active_limits(threshold=0.9, samples=SAMPLES)
             if r["limit"] == "dq"]
    assert above == [("dq", "joint1")]
