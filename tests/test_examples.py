"""The main example and its comparison example run as a user runs them, on a small task: the
Panda's task of ``ocp.panda`` is swapped for the double pendulum's (no compile), so that they
run in seconds. Checked: what each writes by default and with its options, and what each
prints and records (the main example's plan holds its limits on the continuous motion)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import ocp
import pga_casadi as pc
from ocp import panda

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sea(stiffness=50.0):
    return ocp.SEAParameters(2, stiffness=stiffness, motor_inertia=0.01, torque_limit=[0.9, 0.6],
                             motor_velocity_limit=5.0, deflection_limit=0.06)


@pytest.fixture
def small_task(monkeypatch):
    """ocp.panda's robot, drives and task, as the examples call them, on the double pendulum."""
    robot = pc.RobotModel.from_example_robot_data("double_pendulum")

    def min_time_problem(N, sea=None, robot=robot, solver="ipopt", rigid_controller_limits=False):
        return ocp.PointToPoint(robot, sea or _sea(), [0.0, 0.0], [1.0, -0.5], N=12, compile=False,
                                solver=solver, position_limits=([-3.0, -3.0], [3.0, 3.0]),
                                velocity_limit=4.0, acceleration_limit=20.0, jerk_limit=200.0)

    monkeypatch.setattr(panda, "panda_robot", lambda: robot)
    monkeypatch.setattr(panda, "min_time_problem", min_time_problem)
    monkeypatch.setattr(panda, "compliant_sea", _sea)
    monkeypatch.setattr(panda, "rigid_sea", lambda: _sea(1e7))
    return robot


def _written(directory: Path) -> list:
    return sorted(p.name for p in directory.iterdir())


def test_main_example_plans_checks_and_draws_two_figures_by_default(small_task, tmp_path, capsys):
    check = _example("panda_min_time").main(["--solver", "ipopt", "--out", str(tmp_path)])
    assert _written(tmp_path) == ["active_limits.png", "check.json", "q_theta.png",
                                  "solution.json", "solution.npz"]
    printed = capsys.readouterr().out
    for line in ("plan: T = ", "active limits", "verify(samples=20)", "open loop on Pinocchio's ABA"):
        assert line in printed
    recorded = json.loads((tmp_path / "check.json").read_text())
    assert recorded["T"] == pytest.approx(check["T"]) and recorded["iterations"] > 0
    # the plan holds every limit on the 20x finer grid, and the ABA simulation follows it
    assert max(recorded["verify"].values()) <= 1e-3
    assert recorded["simulate_deviation"] < 1e-6


def test_main_example_draws_the_rest_when_asked(small_task, tmp_path):
    _example("panda_min_time").main(["--solver", "ipopt", "--all-figures", "--animation",
                                     "--out", str(tmp_path)])
    assert _written(tmp_path) == ["active_limits.png", "animation.html", "check.json",
                                  "deflection.png", "motor_torque.png", "motor_velocity.png",
                                  "q_theta.png", "solution.json", "solution.npz"]
    assert "<html>" in (tmp_path / "animation.html").read_text()[:200]


def test_rigid_against_elastic_runs_both_plans_on_the_elastic_robot(small_task, tmp_path, capsys):
    check = _example("panda_rigid_vs_elastic").main(["--solver", "ipopt", "--hold", "0.3",
                                                     "--out", str(tmp_path)])
    assert _written(tmp_path) == ["animation.html", "check.json", "execution.png",
                                  "solution.json", "solution.npz"]
    printed = capsys.readouterr().out
    assert "rigid plan:" in printed and "on the elastic robot, same motor PD loop" in printed
    elastic, rigid = check["executed"]["elastic"], check["executed"]["rigid"]
    # the plan that knows its springs is followed; the one that does not misses its path
    assert elastic["tracking_max_rad"] < 1e-6 < rigid["tracking_max_rad"]
    assert np.isfinite(check["T_rigid"]) and check["T_rigid"] > 0
