"""The Panda set-up (ocp.panda) carries Franka's published numbers, read here from
docs/reference/franka-panda.md, and builds the problems its docstrings describe."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ocp import panda

REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "reference" / "franka-panda.md"


def _reference() -> dict:
    """The limit rows ``| name (unit) | j1 | ... | j7 |`` and the rotor inertias ``B = ...``."""
    rows = {}
    for line in REFERENCE.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0].split(" ")[0].isidentifier():
            try:
                rows[cells[0].split(" ")[0]] = np.array([float(c) for c in cells[1:]])
            except ValueError:
                continue  # the header row
        if line.startswith("B = "):
            rows["B"] = np.array([float(v) for v in line[4:].split("kg")[0].split(",")])
    return rows


REF = _reference()


def test_franka_limits_are_the_published_ones():
    for name, value in (("q_min", panda.Q_MIN), ("q_max", panda.Q_MAX), ("dq_max", panda.DQ_MAX),
                        ("ddq_max", panda.DDQ_MAX), ("d3q_max", panda.D3Q_MAX),
                        ("tau_max", panda.TAU_MAX), ("B", panda.MOTOR_INERTIA)):
        np.testing.assert_array_equal(value, REF[name], err_msg=name)
    assert np.all(panda.Q_MIN < panda.Q_START) and np.all(panda.Q_START < panda.Q_MAX)
    assert np.all(panda.Q_MIN < panda.Q_GOAL) and np.all(panda.Q_GOAL < panda.Q_MAX)


@pytest.mark.parametrize("make, stiffness, deflection", [
    (panda.stiff_sea, [3000.0] * 4 + [1000.0] * 3, 0.05),
    (panda.compliant_sea, [1000.0] * 4 + [300.0] * 3, 0.05),
])
def test_sea_factories_have_franka_drives_and_their_springs(make, stiffness, deflection):
    sea = make()
    np.testing.assert_array_equal(sea.stiffness, stiffness)
    np.testing.assert_array_equal(sea.motor_inertia, REF["B"])
    np.testing.assert_array_equal(sea.torque_limit, REF["tau_max"])
    np.testing.assert_array_equal(sea.motor_velocity_limit, REF["dq_max"])
    np.testing.assert_array_equal(sea.deflection_limit, np.full(7, deflection))
    np.testing.assert_array_equal(sea.motor_damping, 0.0)
    np.testing.assert_array_equal(panda.panda_sea(500.0).stiffness, np.full(7, 500.0))
    free = panda.panda_sea(500.0, deflection_limit=None).deflection_limit
    assert free is None or np.all(np.isinf(free))


def test_rigid_sea_is_stiff_without_a_deflection_limit():
    rigid = panda.rigid_sea()
    np.testing.assert_array_equal(rigid.stiffness, np.full(7, panda.K_RIGID))
    assert rigid.deflection_limit is None or np.all(np.isinf(rigid.deflection_limit))
    np.testing.assert_array_equal(rigid.torque_limit, REF["tau_max"])


@pytest.fixture(scope="module")
def robot():
    return panda.panda_robot()


def _bounds(problem, key):
    lo, hi = problem.limits[key]
    return np.asarray(lo), np.asarray(hi)


def test_point_to_point_has_the_task_and_the_controller_limits(robot):
    problem = panda.kinematics_bound_problem(N=5, robot=robot)
    assert robot.n == 7 and problem.N == 5
    np.testing.assert_array_equal(problem.q_start, panda.Q_START)
    np.testing.assert_array_equal(problem.q_goal, panda.Q_GOAL)
    for key, ref in (("dq", "dq_max"), ("ddq", "ddq_max"), ("d3q", "d3q_max"), ("u", "tau_max")):
        lo, hi = _bounds(problem, key)
        np.testing.assert_array_equal(hi, REF[ref], err_msg=key)
        np.testing.assert_array_equal(lo, -REF[ref], err_msg=key)
    np.testing.assert_array_equal(_bounds(problem, "q")[0], REF["q_min"])
    np.testing.assert_array_equal(_bounds(problem, "q")[1], REF["q_max"])
    # keyword arguments override the defaults
    slower = panda.kinematics_bound_problem(N=5, robot=robot, velocity_limit=1.0)
    np.testing.assert_array_equal(_bounds(slower, "dq")[1], np.ones(7))


def test_min_time_problem_adds_controller_limits_only_when_asked(robot):
    elastic = panda.min_time_problem(N=5, robot=robot)
    assert elastic.inner_points == 1 and "ddq" not in elastic.limits and "d3q" not in elastic.limits
    np.testing.assert_array_equal(elastic.sea.stiffness, panda.K_COMPLIANT)
    np.testing.assert_array_equal(_bounds(elastic, "deflection")[1], np.full(7, 0.05))
    limited = panda.min_time_problem(N=5, robot=robot, rigid_controller_limits=True)
    np.testing.assert_array_equal(_bounds(limited, "ddq")[1], REF["ddq_max"])
    np.testing.assert_array_equal(_bounds(limited, "d3q")[1], REF["d3q_max"])


def test_throw_problem_arrives_faster_than_its_motor(robot):
    problem = panda.throw_problem(N=5, robot=robot)
    j = panda.THROW_JOINT
    goal = panda.Q_START.copy()
    goal[j] = panda.THROW_Q4
    np.testing.assert_array_equal(problem.q_goal, goal)
    speed = panda.THROW_SPEED_FACTOR * REF["dq_max"][j]
    expected = np.zeros(7)
    expected[j] = speed
    np.testing.assert_allclose(problem.goal_derivatives[0], expected, rtol=1e-15)
    assert np.all(np.isnan(problem.goal_derivatives[1:]))  # acceleration and jerk free at T
    assert _bounds(problem, "dq")[1][j] == pytest.approx(speed) and speed > REF["dq_max"][j]
    np.testing.assert_array_equal(np.delete(_bounds(problem, "dq")[1], j), np.delete(REF["dq_max"], j))


def test_pick_place_problem_carries_its_payload_between_the_poses_it_names(robot):
    """The problem's start and goal put the tool where PICK_PLACE says, pointing down (by
    Pinocchio's forward kinematics), and it plans for the 1 kg Payload on the tool frame."""
    import pinocchio as pin

    import pga_casadi as pc

    task = panda.PICK_PLACE
    problem = panda.pick_place_problem(N=4, robot=robot, compile=False)
    assert problem.payload == pc.Payload(task["payload_mass"], frame=task["frame"])
    np.testing.assert_array_equal(problem.sea.stiffness, panda.K_COMPLIANT)
    model = robot.pinocchio_model
    data, frame = model.createData(), model.getFrameId(task["frame"])
    z = task["table_top"] + task["pose_height"]
    for q, xy in ((problem.q_start, task["pick"]), (problem.q_goal, task["place"])):
        pin.framesForwardKinematics(model, data, robot.pinocchio_configuration(q))
        pose = data.oMf[frame]
        np.testing.assert_allclose(pose.translation, [*xy, z], atol=1e-6)
        np.testing.assert_allclose(pose.rotation, panda.TOOL_DOWN, atol=1e-6)
