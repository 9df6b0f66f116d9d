"""Planning studies (``ocp.study``) on a local Dask cluster of 2 worker processes.

References: each task solved directly with ``ocp.PointToPoint`` from the test's own robot,
actuators and payload (Pinocchio's model with an added inertia); rows read back with the csv
module; Pinocchio's distance computation for the self-collision filter; the planner's own
rest check (``InfeasibleLimits``) for the holding filter.
"""

from __future__ import annotations

import csv
import json
import os
import signal

import numpy as np
import pinocchio as pin
import pytest

import ocp
import pga_casadi as pc
from ocp import franka
from ocp.study import Study
from ocp.study.cli import main as study_main
from ocp.study.execute import solve_task
from ocp.study.tasks import SelfCollision, holding_check
from pga_casadi.cli import main as cli_main

distributed = pytest.importorskip("distributed")

SEA = {"stiffness": 50.0, "motor_inertia": 0.01, "torque_limit": [0.9, 0.6],
       "motor_velocity_limit": 5.0, "spring_torque_limit": 3.0}
LIMITS = {"position": {"lower": [-3.0, -3.0], "upper": [3.0, 3.0]}, "velocity": 4.0,
          "acceleration": 20.0, "jerk": 200.0}
OFFSET = [0.0, 0.0, 0.2]


def pendulum_study(output, grid=None, tasks=None, N=12) -> dict:
    return {"name": "pendulum", "output": str(output),
            "robot": {"example_robot_data": "double_pendulum"}, "sea": dict(SEA),
            "limits": LIMITS, "payload": {"offset": OFFSET},
            "grid": grid if grid is not None else {"stiffness_scale": [1.0, 0.5],
                                                   "payload": [0.0, 0.05]},
            "tasks": tasks if tasks is not None else {"count": 2, "seed": 3},
            "problem": {"N": N, "objective": "time"}}


@pytest.fixture(scope="module")
def cluster():
    """2 worker processes; a task whose worker dies is not retried (allowed-failures = 0),
    so that killing a worker loses exactly the tasks it had in flight."""
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=50)
        client = distributed.Client(cluster)
        yield cluster, client
        client.close()
        cluster.close()


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _row_bytes(output, ids):
    return {i: (output / "tasks" / i / "row.json").read_bytes() for i in ids}


def test_study_gives_the_results_of_solving_each_task_directly(cluster, tmp_path):
    _, client = cluster
    study = Study(pendulum_study(tmp_path / "out"))
    report = study.run(client=client, progress=False)
    tasks = study.tasks()
    assert report.complete and len(tasks) == 8 and sorted(report.ran) == sorted(t["id"] for t in tasks)
    # the same start/goal pairs at every grid point
    for t in tasks:
        assert t["q_start"] == tasks[t["task"]]["q_start"]
    table = _csv_rows(tmp_path / "out" / "results.csv")
    assert [r["id"] for r in table] == [t["id"] for t in tasks]  # one row per task
    base = pc.RobotModel.from_example_robot_data("double_pendulum")
    for t, row in zip(tasks, table):
        scale, mass = t["grid"]["stiffness_scale"], t["grid"]["payload"]
        robot = _direct_robot(base, mass)
        sea = ocp.SEAParameters(2, **{**SEA, "stiffness": 50.0 * scale})
        direct = ocp.PointToPoint(
            robot, sea, t["q_start"], t["q_goal"], N=12,
            position_limits=([-3.0, -3.0], [3.0, 3.0]), velocity_limit=4.0,
            acceleration_limit=20.0, jerk_limit=200.0).solve()
        assert row["status"] == direct.status == "Solve_Succeeded"
        assert float(row["T"]) == pytest.approx(direct.T, rel=1e-9, abs=0)
        assert int(row["iterations"]) == direct.iterations
        saved = np.load(tmp_path / "out" / "tasks" / t["id"] / "solution.npz")
        np.testing.assert_allclose(saved["q"], direct.q, atol=1e-9)
        np.testing.assert_allclose(saved["u"], direct.u, atol=1e-7)
        assert float(row["worst_violation"]) <= 1e-6
        # the active limits are those the direct plan reaches, on a fine time grid
        fine = direct.evaluate(np.linspace(0, direct.T, 2001))
        for name in ("dq", "u"):
            reached = np.max(np.abs(fine[name]) / direct.limits[name][1]) >= 1 - 2e-3
            if reached != (name in row["active_limits"].split(";")):
                assert abs(float(row[f"usage_{name}"]) - 1) < 2e-3  # borderline only
    # a rerun solves nothing and rewrites no result
    before = _row_bytes(tmp_path / "out", [t["id"] for t in tasks])
    again = study.run(client=client, progress=False)
    assert again.ran == [] and len(again.skipped) == 8
    assert _row_bytes(tmp_path / "out", [t["id"] for t in tasks]) == before


def test_killed_worker_loses_no_result_and_rerun_solves_exactly_the_missing(cluster, tmp_path):
    _, client = cluster
    out = tmp_path / "out"
    study = Study(pendulum_study(out, grid={"stiffness_scale": [1.0, 0.7, 0.5]},
                                 tasks={"count": 4, "seed": 5}))
    killed = {}

    def kill_a_busy_worker(row):
        if killed:
            return
        busy = {w: len(keys) for w, keys in client.processing().items() if keys}
        address = max(busy, key=busy.get)
        killed["pid"] = client.run(os.getpid, workers=[address])[address]
        killed["done"] = {p.parent.name for p in (out / "tasks").glob("*/row.json")}
        os.kill(killed["pid"], signal.SIGKILL)

    first = study.run(client=client, progress=False, on_result=kill_a_busy_worker)
    ids = {t["id"] for t in study.tasks()}
    assert killed and first.lost, "the killed worker had tasks in flight"
    assert list(first.errors) and all(r.startswith("KilledWorker") for r in first.errors)
    done = {p.parent.name for p in (out / "tasks").glob("*/row.json")}
    # every task finished before or after the kill has its result; only in-flight ones lack it
    assert killed["done"] <= done and done == set(first.ran)
    assert done | set(first.lost) == ids and not done & set(first.lost)
    status = ocp.study.status(out)
    assert status["not_run"] == len(first.lost) and status["total"] == len(ids)
    rows_before = _row_bytes(out, done)
    second = study.run(client=client, progress=False)
    assert sorted(second.ran) == sorted(first.lost) and set(second.skipped) == done
    assert second.complete and not second.lost
    assert _row_bytes(out, done) == rows_before  # results of the first run untouched
    table = _csv_rows(out / "results.csv")
    assert len(table) == len(ids) and {r["id"] for r in table} == ids
    assert all(r["status"] == "Solve_Succeeded" for r in table)


def test_failing_task_is_a_row_with_its_reason(cluster, tmp_path):
    _, client = cluster
    out = tmp_path / "out"
    pairs = [[[0.0, 0.0], [1.0, -0.5]], [[0.0, 0.0], [1.0, -3.5]]]  # goal 2 beyond joint2's limit
    study = Study(pendulum_study(out, grid={}, tasks={"pairs": pairs}))
    report = study.run(client=client, progress=False)
    assert report.complete and len(report.failed) == 1
    table = _csv_rows(out / "results.csv")
    assert len(table) == 2
    good, bad = table
    assert good["status"] == "Solve_Succeeded" and good["success"] == "True"
    assert bad["status"] == "infeasible_limits" and bad["success"] == "False"
    assert "q_goal" in bad["reason"] and "joint2" in bad["reason"]
    assert not (out / "tasks" / bad["id"] / "solution.npz").exists()
    assert (out / "tasks" / good["id"] / "solution.npz").exists()
    # any other exception in a worker is a row too (here run in-process: no robot file)
    task = dict(study.tasks()[0], robot={"urdf": str(tmp_path / "missing.urdf")})
    row = solve_task(task)["row"]
    assert row["status"] == "exception" and row["success"] is False
    assert "cannot read URDF" in row["reason"] and "missing.urdf" in row["reason"]
    assert "Traceback" in row["details"]["traceback"]


def test_cli_runs_on_a_scheduler_and_reports_status(cluster, tmp_path, capsys):
    local, _ = cluster
    out = tmp_path / "out"
    toml = tmp_path / "study.toml"
    toml.write_text(f"""
name = "cli"
output = "{out}"
[robot]
example_robot_data = "double_pendulum"
[sea]
stiffness = 50.0
motor_inertia = 0.01
torque_limit = [0.9, 0.6]
[limits]
position = {{lower = [-3.0, -inf], upper = [3.0, inf]}}
velocity = 4.0
[tasks]
pairs = [[[0.0, 0.0], [1.0, -0.5]], [[0.0, 0.0], [1.0, -3.5]]]
[problem]
N = 10
""")
    assert cli_main(["study", "run", str(toml), "--scheduler", local.scheduler_address,
                     "--no-progress"]) == 0
    assert "2 solved now (0 failed)" in capsys.readouterr().out  # no limit on joint2 here
    assert study_main(["status", str(out)]) == 0
    assert "2 tasks: 2 succeeded, 0 failed, 0 lost, 0 not run" in capsys.readouterr().out
    toml.write_text(toml.read_text().replace("[problem]", "[problems]"))
    assert cli_main(["study", "run", str(toml)]) == 2
    assert "unknown section(s) ['problems']" in capsys.readouterr().err


def test_run_without_a_client_starts_a_local_cluster_of_processes(tmp_path, capsys):
    study = Study(pendulum_study(tmp_path / "out", grid={},
                                 tasks={"pairs": [[[0.0, 0.0], [0.8, -0.4]]]}))
    report = study.run(workers=1)
    assert report.complete and report.workers == 1 and len(report.ran) == 1
    progress = capsys.readouterr().err
    assert "1/1 done (0 before this run), 0 failed, 0 lost" in progress and "ETA" in progress
    row = json.loads((tmp_path / "out" / "tasks" / report.ran[0] / "row.json").read_text())
    assert row["status"] == "Solve_Succeeded" and int(row["worker"].split(":")[1]) != os.getpid()


# --- the definition and the task generator (no cluster) -----------------------------------------


def test_generated_tasks_are_seeded_inside_the_margin_and_held_at_rest(tmp_path):
    definition = pendulum_study(tmp_path, tasks={"count": 6, "seed": 11, "margin": 0.2,
                                                 "min_distance": 0.5, "holding_margin": 0.0})
    definition["sea"]["torque_limit"] = [0.5, 0.6]  # below the largest g(q) of joint 1
    study = Study(definition)
    pairs = study.pairs()
    assert pairs == Study(definition).pairs()  # seeded
    other = Study({**definition, "tasks": {**definition["tasks"], "seed": 12}}).pairs()
    assert other != pairs
    assert study.generator_report["rejected"]["holding"] > 0  # the torque limit rejects some
    q = np.array(pairs)
    assert np.all(q >= -3.0 + 0.2 * 6.0) and np.all(q <= 3.0 - 0.2 * 6.0)
    assert np.all(np.max(np.abs(q[:, 1] - q[:, 0]), axis=1) >= 0.5)
    # the holding filter agrees with the planner's own rest check at every grid point
    holds = holding_check(study, 0.0)
    base = pc.RobotModel.from_example_robot_data("double_pendulum")
    robots = {m: _direct_robot(base, m) for m in study.grid["payload"]}
    rejected = 0
    for q0 in np.random.default_rng(0).uniform(-2.5, 2.5, size=(10, 2)):
        by_planner = False
        for point in study.points():
            sea = ocp.SEAParameters(2, **{**definition["sea"],
                                          "stiffness": 50.0 * point["stiffness_scale"]})
            try:
                ocp.PointToPoint(robots[point["payload"]], sea, q0, [0.0, 0.0], N=4,
                                 velocity_limit=4.0)
            except ocp.InfeasibleLimits as exc:
                by_planner |= "q_start" in str(exc)
        assert by_planner == (holds(q0) is not None), q0
        rejected += by_planner
    assert 0 < rejected < 10


def _direct_robot(base, mass):
    """The pendulum carrying ``mass`` at OFFSET in link 2's frame (Pinocchio, no study code)."""
    model = base.pinocchio_model.copy()
    if mass:
        model.inertias[2] = model.inertias[2] + pin.Inertia(mass, np.array(OFFSET), np.zeros((3, 3)))
    return pc.RobotModel.from_pinocchio(model)


def test_self_collision_filter_against_pinocchio_distances():
    robot = pc.RobotModel.from_example_robot_data("panda")
    check = SelfCollision("panda", robot.joint_names)
    assert not check(franka.Q_START)
    model, geom = check._model, check._geom
    data, gdata = model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(2)
    flagged = 0
    for _ in range(60):
        q = rng.uniform(franka.Q_MIN, franka.Q_MAX)
        pin.computeDistances(model, data, geom, gdata, q)
        closest = min(r.min_distance for r in gdata.distanceResults)
        collides = check(q)
        flagged += collides
        assert collides == (closest <= 1e-9), (q, closest)
    assert flagged > 0  # some random configurations of the Panda collide


def test_bad_definitions_name_the_section_and_key(tmp_path):
    good = pendulum_study(tmp_path)
    for change, match in [({"grid": {"stiffnes_scale": [1.0]}}, r"\[grid\].*stiffnes_scale"),
                          ({"problem": {"N": 1}}, r"\[problem\]: N must be"),
                          ({"tasks": {"count": 0}}, r"\[tasks\]: count"),
                          ({"sea": {"motor_inertia": 0.01}}, r"\[sea\]: stiffness is required"),
                          ({"grid": {"stiffness_scale": [1.0, -0.5]}}, "positive"),
                          ({"robot": {"urdf": "a.urdf", "example_robot_data": "ur5"}},
                           r"\[robot\]: give exactly one"),
                          ({"solvers": {}}, r"unknown section")]:
        with pytest.raises(ValueError, match=match):
            Study({**good, **change}).tasks()
    json.dumps(Study(good).tasks())  # tasks are plain data


def test_the_panda_example_study_is_3_scales_x_2_payloads_x_20_reachable_tasks():
    from pathlib import Path

    study = Study.from_toml(Path(__file__).resolve().parents[1] / "examples"
                            / "panda_stiffness_study.toml")
    tasks = study.tasks()
    assert len(study.grid["stiffness_scale"]) >= 3 and len(study.grid["payload"]) == 2
    assert len(tasks) == len(study.points()) * 20 and len({t["id"] for t in tasks}) == len(tasks)
    check = SelfCollision("panda", study.robot.joint_names)
    lo, hi, width = franka.Q_MIN, franka.Q_MAX, franka.Q_MAX - franka.Q_MIN
    for t in tasks[:20]:
        for q in (t["q_start"], t["q_goal"]):
            assert np.all(q >= lo + 0.1 * width) and np.all(q <= hi - 0.1 * width)
            assert not check(q)
