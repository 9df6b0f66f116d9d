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
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from compile_race import build_twice_at_once

import ocp
import pga_casadi as pc
from ocp import panda
from ocp.problem import DEFAULT_SOLVER_OPTIONS, PLANNER_OPTIONS
from ocp.solver_options import SolverOptionError, check_solver_options
from ocp.study import Study
from ocp.study.cli import main as study_main
from ocp.study.cluster import local_cluster, slurm_cluster
from ocp.study.execute import solve_task
from ocp.study.results import read_table, summary, write_plots, write_table
from ocp.study.robots import study_payload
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
        cluster, client = local_cluster(2, dashboard="127.0.0.1:0")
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
    # the summary counts and medians are those of the table
    cells = _summary_cells((tmp_path / "out" / "summary.md").read_text())
    for p, cell in enumerate(cells):
        T = [float(r["T"]) for r in table if int(r["point"]) == p and r["success"] == "True"]
        assert (cell["solved"], cell["failed"]) == (str(len(T)), str(2 - len(T)))
        assert cell["median T [s] (25-75 %)"].startswith(f"{np.median(T):.4f} (")
    assert (tmp_path / "out" / "minimum_time.png").stat().st_size > 0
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
    # reasons grouped by what happened, not by the task key in Dask's message
    assert first.errors == {"KilledWorker": len(first.lost)}
    assert f"{len(first.lost)} x KilledWorker" in str(first)
    done = {p.parent.name for p in (out / "tasks").glob("*/row.json")}
    # every task finished before or after the kill has its result; only in-flight ones lack it
    assert killed["done"] <= done and done == set(first.ran)
    assert done | set(first.lost) == ids and not done & set(first.lost)
    status = ocp.study.status(out)
    assert status["not_run"] == len(first.lost) and status["total"] == len(ids)
    assert set(status["lost_tasks"]) == set(first.lost) and not status["not_run_tasks"]
    assert all(r.startswith("KilledWorker: ") for r in status["lost_tasks"].values())
    rows_before = _row_bytes(out, done)
    second = study.run(client=client, progress=False)
    assert sorted(second.ran) == sorted(first.lost) and set(second.skipped) == done
    assert second.complete and not second.lost
    assert _row_bytes(out, done) == rows_before  # results of the first run untouched
    table = _csv_rows(out / "results.csv")
    assert len(table) == len(ids) and {r["id"] for r in table} == ids
    assert all(r["status"] == "Solve_Succeeded" for r in table)
    assert ocp.study.status(out)["lost_tasks"] == {}  # solved: no longer lost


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
    # no limit on joint2: an inf in TOML
    toml.write_text(_toml(out, [[[0.0, 0.0], [1.0, -0.5]], [[0.0, 0.0], [1.0, -3.5]]],
                          position="{lower = [-3.0, -inf], upper = [3.0, inf]}"))
    scheduler_file = tmp_path / "scheduler.json"
    scheduler_file.write_text(json.dumps({"address": local.scheduler_address}))
    assert cli_main(["study", "run", str(toml), "--scheduler-file", str(scheduler_file),
                     "--no-progress"]) == 0
    assert "2 solved now (0 failed)" in capsys.readouterr().out  # no limit on joint2 here
    assert study_main(["status", str(out)]) == 0
    assert "2 tasks: 2 succeeded, 0 failed, 0 lost, 0 not run" in capsys.readouterr().out
    toml.write_text(toml.read_text().replace("[problem]", "[problems]"))
    assert cli_main(["study", "run", str(toml)]) == 2
    assert "unknown section(s) ['problems']" in capsys.readouterr().err


def test_local_cluster_on_a_cold_cache_compiles_once_and_logs_each_task(tmp_path, monkeypatch,
                                                                         capsys):
    cache = tmp_path / "cache"
    monkeypatch.setenv("PGA_CASADI_CACHE", str(cache))  # the workers inherit it
    # two tasks of one structure (same robot, actuators, limits: one library) on two workers
    pairs = [[[0.0, 0.0], [0.8, -0.4]], [[0.0, 0.0], [-0.6, 0.5]]]
    study = Study(pendulum_study(tmp_path / "out", grid={}, tasks={"pairs": pairs}))
    report = study.run(workers=2)
    assert report.complete and report.workers == 2 and len(report.ran) == 2
    progress = capsys.readouterr().err
    assert "2/2 done (0 before this run), 0 failed, 0 lost" in progress and "ETA" in progress
    rows = [json.loads((tmp_path / "out" / "tasks" / i / "row.json").read_text())
            for i in report.ran]
    assert all(r["status"] == "Solve_Succeeded" for r in rows)
    assert all(int(r["worker"].split(":")[1]) != os.getpid() for r in rows)
    assert sorted(r["compiled"] for r in rows) == [False, True]  # one compile, one load
    assert len(list(cache.glob("ocp_point_*.so"))) == 1
    for task_id in report.ran:  # the solver's own output, per task
        log = (tmp_path / "out" / "tasks" / task_id / "solver.log").read_text()
        assert "This is Ipopt" in log and "EXIT: Optimal Solution Found." in log


def test_compile_functions_builds_once_when_processes_start_together(tmp_path):
    runs, cache = build_twice_at_once(tmp_path, quick=False)
    assert [code for code, _, _ in runs] == [0, 0], runs
    assert sorted(out[0] for _, out, _ in runs) == ["False", "True"]  # one compiled, one loaded
    for _, out, _ in runs:
        assert float(out[-1]) == pytest.approx(np.sin(2.0) * 0.5, rel=1e-12)
    logs = "".join(err for _, _, err in runs)
    assert logs.count("compiling locked\n") == 1
    assert "waiting for another process's build" in logs
    assert len(list(cache.glob("locked_*.so"))) == 1


def test_timeout_is_a_row_and_retry_failed_solves_only_the_failures(cluster, tmp_path):
    _, client = cluster
    out = tmp_path / "out"
    good, slow = [[0.0, 0.0], [1.0, -0.5]], [[0.0, 0.0], [-1.0, 0.7]]
    first = Study(pendulum_study(out, grid={}, tasks={"pairs": [good]}))
    assert first.run(client=client, progress=False).complete
    good_id = first.tasks()[0]["id"]
    before = _row_bytes(out, [good_id])
    limited = {**pendulum_study(out, grid={}, tasks={"pairs": [good, slow]}),
               "timeout_seconds": 1e-3}
    second = Study(limited).run(client=client, progress=False)
    assert second.skipped == [good_id] and len(second.ran) == 1 and second.failed == second.ran
    assert second.reasons == {"timeout": 1} and "1 x timeout" in str(second)
    row = json.loads((out / "tasks" / second.ran[0] / "row.json").read_text())
    assert row["status"] == "timeout" and "timeout_seconds = 0.001 s" in row["reason"]
    assert row["reason"] in (out / "tasks" / row["id"] / "solver.log").read_text()
    status = ocp.study.status(out)
    assert list(status["failed_tasks"]) == second.ran and status["failed"] == {"timeout": 1}
    # the same tasks without the limit: a plain rerun keeps the failure, --retry-failed solves it
    unlimited = Study({k: v for k, v in limited.items() if k != "timeout_seconds"})
    assert unlimited.run(client=client, progress=False).ran == []
    again = unlimited.run(client=client, progress=False, retry_failed=True)
    assert again.ran == second.ran and again.skipped == [good_id] and not again.failed
    assert _row_bytes(out, [good_id]) == before
    assert {r["status"] for r in _csv_rows(out / "results.csv")} == {"Solve_Succeeded"}


def test_the_table_grows_as_rows_arrive_and_files_are_readable_by_the_group(cluster, tmp_path):
    _, client = cluster
    out = tmp_path / "out"
    study = Study(pendulum_study(out, grid={"stiffness_scale": [1.0, 0.5]},
                                 tasks={"pairs": [[[0.0, 0.0], [0.8, -0.4]]]}))
    seen = []

    def count_rows(row):  # the table on disk already holds every row received
        table = _csv_rows(out / "results.csv")
        seen.append(row["id"])
        finished = {r["id"] for r in table if r["status"] != "not_run"}
        assert finished == set(seen) and len(table) == 2

    mask = os.umask(0o022)
    try:
        report = study.run(client=client, progress=False, on_result=count_rows)
    finally:
        os.umask(mask)
    assert len(seen) == 2 and report.complete
    for path in [out / "results.csv", out / "results.parquet", out / "tasks.json",
                 *(out / "tasks").glob("*/*")]:
        assert path.stat().st_mode & 0o777 == 0o644, path
    import pyarrow.parquet as pq

    parquet = pq.read_table(out / "results.parquet").to_pylist()
    table = ocp.study.read_table(out / "results.csv")
    assert [r["id"] for r in parquet] == [r["id"] for r in table]
    assert [r["T"] for r in parquet] == [r["T"] for r in table]


def test_a_killed_client_leaves_the_table_of_finished_tasks(cluster, tmp_path):
    local, client = cluster
    out = tmp_path / "out"
    toml = tmp_path / "study.toml"
    toml.write_text(_toml(out, pairs=[[[0.0, 0.0], [1.0, -0.5]], [[0.0, 0.0], [-1.0, 0.5]],
                                      [[0.0, 0.0], [0.7, 0.9]], [[0.0, 0.0], [-0.9, -0.8]]],
                          N=30))
    env = {**os.environ, "PYTHONPATH": str(Path(ocp.__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "ocp.study.cli", "run", str(toml),
                             "--scheduler", local.scheduler_address, "--no-progress"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("tasks/*/row.json")) and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.kill()  # SIGKILL: no cleanup of any kind
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    done = {p.parent.name for p in out.glob("tasks/*/row.json")}
    assert done
    table = _csv_rows(out / "results.csv")
    finished = {r["id"] for r in table if r["status"] != "not_run"}
    assert len(table) == 4 and finished <= done and len(finished) >= len(done) - 1
    study = Study.from_toml(toml)
    rerun = study.run(client=client, progress=False)
    assert set(rerun.skipped) == done and set(rerun.ran) == {t["id"] for t in study.tasks()} - done


def _toml(out, pairs, N=10, extra="", position="{lower = [-3.0, -3.0], upper = [3.0, 3.0]}"):
    return f"""
name = "cli"
output = "{out}"
[robot]
example_robot_data = "double_pendulum"
[sea]
stiffness = 50.0
motor_inertia = 0.01
torque_limit = [0.9, 0.6]
[limits]
position = {position}
velocity = 4.0
[tasks]
pairs = {json.dumps(pairs)}
[problem]
N = {N}
{extra}
"""


def test_bad_values_and_environments_are_refused_before_dispatch(tmp_path, capsys):
    out = tmp_path / "out"
    toml = tmp_path / "study.toml"
    pairs = [[[0.0, 0.0], [1.0, -0.5]]]
    unreachable = ["--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1"]
    for extra, message in [('[solver]\n"ipopt.max_itr" = 500',
                            "study [solver]: ipopt: option 'ipopt.max_itr' = 500: No such IPOPT "
                            "option: max_itr"),
                           ('[solver]\n"ipopt.tol" = "tight"', "'ipopt.tol' = 'tight': type "
                                                             "mismatch"),
                           ('objective = "tme"', "objective = 'tme' is not one of"),
                           ('T_bounds = [2.0, 1.0]', "T_bounds must be (lower, upper)"),
                           ('[grid]\nstiffness_scale = [1.0, 0.5, -0.5]',
                            "study [grid]: stiffness_scale[2] = -0.5"),
                           ('[grid]\npayload = [0.0, "heavy"]', "payload[1] = 'heavy'")]:
        toml.write_text(_toml(out, pairs, extra=extra))
        assert study_main(["run", str(toml), *unreachable]) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (extra, err)
        assert not out.exists()  # nothing written, nothing sent
    toml.write_text(_toml(out, pairs))
    environment = [(unreachable, "no Dask scheduler answers at tcp://127.0.0.1:1 within 1 s"),
                   (["--scheduler", "127.0.0.1:notaport"],
                    "--scheduler '127.0.0.1:notaport' is not a scheduler address"),
                   (["--scheduler-file", str(tmp_path / "none.json")], "--scheduler-file"),
                   (["--out", str(toml)], "is a file, not a directory"),
                   (["--slurm", "4"], "--slurm must be MIN:MAX")]
    if shutil.which("sbatch") is None:  # a machine without SLURM, like this one
        environment.append((["--slurm", "0:2"], "no sbatch on PATH"))
    for args, message in environment:
        assert study_main(["run", str(toml), *args]) == 2, args
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (args, err)
    assert study_main(["check", str(toml)]) == 0
    assert "1 tasks; the definition is valid" in capsys.readouterr().out


def test_solver_options_are_checked_by_the_solver_plugin():
    # the planner's defaults, less its own keys, are what it hands the solver
    solver_defaults = {solver: {k: v for k, v in options.items() if k not in PLANNER_OPTIONS}
                       for solver, options in DEFAULT_SOLVER_OPTIONS.items()}
    for solver, options in solver_defaults.items():
        check_solver_options(solver, options)
        check_solver_options(solver, {})
    check_solver_options("ipopt", {"ipopt.max_iter": 10, "ipopt.linear_solver": "mumps",
                                   "expand": True})
    for solver, options, key, words in [
            ("ipopt", {"ipopt.max_itr": 500}, "ipopt.max_itr", "No such IPOPT option"),
            ("ipopt", {"ipopt.tol": 1e-6, "ipopt.max_iter": "many"}, "ipopt.max_iter",
             "expects an integer"),
            ("ipopt", {"ipopt.mu_strategy": "bogus"}, "ipopt.mu_strategy", "Invalid options"),
            ("ipopt", {"max_itr": 5}, "max_itr", "Unknown option"),
            ("fatrop", {**solver_defaults["fatrop"], "fatrop.max_itr": 5},
             "fatrop.max_itr", "not supported"),
            ("fatrop", {"fatrop.tol": "small"}, "fatrop.tol", "expects a number")]:
        with pytest.raises(SolverOptionError, match=words) as info:
            check_solver_options(solver, options)
        assert isinstance(info.value, ValueError)
        assert (info.value.solver, info.value.key) == (solver, key)
        assert str(info.value).startswith(f"{solver}: option {key!r} = {options[key]!r}")
    with pytest.raises(ValueError, match="no such nlpsol plugin"):
        check_solver_options("ipopts", {})


def test_dashboard_on_loopback_and_a_slurm_cluster_object(cluster):
    local, _ = cluster
    link = local.dashboard_link
    assert link.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(link, timeout=30) as page:  # bokeh serves it
        assert page.status == 200
    # a real SLURM cluster cannot run here: the object is built, its job script and its
    # adaptive range checked (no job is submitted at minimum 0 with no work)
    slurm = slurm_cluster(0, 3, cores=4, queue="short", walltime="01:00:00",
                          scheduler_options={"host": "127.0.0.1",
                                             "dashboard_address": "127.0.0.1:0"})
    try:
        script = slurm.job_script()
        assert "#SBATCH -p short" in script and "#SBATCH -t 01:00:00" in script
        assert "--nthreads 1" in script and "--nworkers 4" in script
        assert "export OMP_NUM_THREADS=1" in script and "--preload ocp.study.execute" in script
        assert (slurm._adaptive.minimum, slurm._adaptive.maximum) == (0, 12)  # workers
    finally:
        slurm.close()
    with pytest.raises(ValueError, match="0 <= MIN <= MAX"):
        slurm_cluster(3, 1)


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


@pytest.mark.parametrize("preset, joint", [(False, None), (False, 1), (True, None), (True, 4)])
def test_the_loaded_robot_is_pinocchios_model_with_the_body_appended(tmp_path, preset, joint):
    """The planner's model and the plants' Pinocchio model of a study's payload, both against
    the robot's own Pinocchio model with the point mass added to the joint's body."""
    definition = pendulum_study(tmp_path, grid={"payload": [0.0, 0.7]})
    if preset:
        definition.update(robot={"preset": "franka_panda"}, sea={"preset": "franka_panda"})
        definition.pop("limits")
    definition["payload"] = {"offset": [0.03, -0.02, 0.107], **({} if joint is None else {"joint": joint})}
    study = Study(definition)
    loaded = study_payload(study.robot, study.payload_at({"payload": 0.7})).attach(study.robot)
    assert study_payload(study.robot, study.payload_at({"payload": 0.0})).attach(study.robot) is study.robot
    reference = study.robot.pinocchio_model.copy()
    j = reference.njoints - 1 if joint is None else joint
    reference.inertias[j] = reference.inertias[j] + pin.Inertia(
        0.7, np.array([0.03, -0.02, 0.107]), np.zeros((3, 3)))
    tau = pc.inverse_dynamics(loaded, order=0)
    unloaded, plant = study.robot.pinocchio_model, loaded.pinocchio_model
    rng = np.random.default_rng(5)
    n = study.robot.n
    for _ in range(5):
        q, dq, ddq = rng.uniform(-1.5, 1.5, (3, n))
        x = study.robot.pinocchio_configuration(q)
        expected = pin.rnea(reference, reference.createData(), x, dq, ddq)
        without = pin.rnea(unloaded, unloaded.createData(), x, dq, ddq)
        assert np.abs(expected - without).max() > 1e-3  # the payload is felt
        np.testing.assert_allclose(np.array(tau(q, dq, ddq)).ravel(), expected, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pin.rnea(plant, plant.createData(), x, dq, ddq), expected,
                                   rtol=0, atol=1e-9)


def test_a_payload_on_no_joint_of_the_robot_is_refused_by_the_definition(tmp_path):
    for joint, match in [(3, r"\[payload\]: payload joint must be a Pinocchio joint index 1 .. 2"),
                         (0, r"joint index 1 .. 2"), ("link2", r"\[payload\]: joint must be")]:
        definition = pendulum_study(tmp_path)
        definition["payload"] = {"offset": OFFSET, "joint": joint}
        with pytest.raises(ValueError, match=match):
            Study(definition)
    definition["payload"] = {"offset": [0.0, float("nan"), 0.2]}
    with pytest.raises(ValueError, match=r"\[payload\].*centre must be finite"):
        Study(definition)


def _summary_cells(text):
    """summary.md as one dict per grid point (header -> cell)."""
    lines = [line.strip().strip("|").split("|") for line in text.strip().splitlines()]
    header = [c.strip() for c in lines[0]]
    assert set(lines[1]) <= {"---", ""}
    return [dict(zip(header, (c.strip() for c in line))) for line in lines[2:]]


def test_summary_and_figures_say_what_the_rows_say(tmp_path, monkeypatch):
    """Rows written by hand (4 grid points x 3 tasks: solved, failed with several statuses,
    one not run); the expected numbers are worked out by hand from them."""
    import matplotlib.figure

    out = tmp_path / "out"
    pairs = [[[0.0, 0.0], [1.0, -0.5]], [[0.0, 0.0], [0.5, 0.5]], [[0.2, 0.0], [-1.0, 1.0]]]
    study = Study(pendulum_study(out, grid={"stiffness_scale": [1.0, 0.5], "payload": [0.0, 0.05]},
                                 tasks={"pairs": pairs}))
    # per grid point (stiffness_scale, payload) = (1, 0), (1, 0.05), (0.5, 0), (0.5, 0.05):
    # per task T [s], or a failure status, or None (no row: not run); active limits; worst violation
    solved = {(0, 0): (1.0, "dq", 1e-8), (0, 1): (2.0, "dq;u", 3e-7), (0, 2): (3.0, "", 2e-9),
              (1, 0): (1.1, "u", 1e-9), (1, 2): (3.3, "", 4e-8),
              (2, 0): (1.5, "dq;u", 5e-9), (2, 2): (0.6, "dq", 6e-9)}  # (2, 2): the fastest, 0.2 of (0, 2)
    failed = {(1, 1): "Maximum_Iterations_Exceeded", (3, 0): "timeout", (3, 1): "solver_died",
              (3, 2): "exception"}
    tasks = study.tasks()
    assert len(tasks) == 12
    for task in tasks:
        key = (task["point"], task["task"])
        row = {"id": task["id"], "point": task["point"], "task": task["task"], **task["grid"],
               "q_start": task["q_start"], "q_goal": task["q_goal"]}
        if key in solved:
            T, active, worst = solved[key]
            row.update(status="Solve_Succeeded", success=True, reason="", T=T, worst_violation=worst,
                       worst_violation_name="u" if worst == 3e-7 else "dq", active_limits=active,
                       usage_dq=1.0 if "dq" in active else 0.5, usage_u=1.0 if "u" in active else 0.4)
        elif key in failed:
            row.update(status=failed[key], success=False, reason=f"it {failed[key]}")
        else:
            continue  # (2, 1): not run
        folder = out / "tasks" / task["id"]
        folder.mkdir(parents=True)
        (folder / "row.json").write_text(json.dumps(row))

    (out / "tasks.json").write_text(json.dumps(tasks))
    counts = ocp.study.status(out)
    assert (counts["total"], counts["succeeded"], counts["not_run"]) == (12, 7, 1)
    assert counts["failed"] == {"Maximum_Iterations_Exceeded": 1, "timeout": 1, "solver_died": 1,
                                "exception": 1}
    cells = _summary_cells(summary(study, out))
    assert [(c["stiffness_scale"], c["payload"]) for c in cells] == [("1", "0"), ("1", "0.05"),
                                                                     ("0.5", "0"), ("0.5", "0.05")]
    assert [(c["solved"], c["failed"]) for c in cells] == [("3", "0"), ("2", "1"), ("2", "0"), ("0", "3")]
    assert [c["median T [s] (25-75 %)"] for c in cells] == [
        "2.0000 (1.5000-2.5000)", "2.2000 (1.6500-2.7500)", "1.0500 (0.8250-1.2750)", "-"]
    # T over the same task's T at stiffness_scale = 1 (same payload): (1.5, -, 0.2) at (0.5, 0)
    assert [c["T / T at stiffness_scale=1.0"] for c in cells] == ["1.0000", "1.0000", "0.8500", "-"]
    assert [c["worst violation (max)"] for c in cells] == ["3e-07 (u)", "4e-08 (dq)", "6e-09 (dq)", "-"]
    assert [(c["dq active"], c["u active"]) for c in cells] == [("67%", "33%"), ("0%", "50%"),
                                                                ("100%", "50%"), ("-", "-")]

    figures = {}
    save = matplotlib.figure.Figure.savefig

    def keep(fig, path, *args, **kwargs):
        figures[Path(path).name] = fig
        return save(fig, path, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    paths = write_plots(study, out)
    assert [p.name for p in paths] == ["minimum_time.png", "active_limits.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    left, right = figures["minimum_time.png"].axes
    curves = {line.get_label(): (list(line.get_xdata()), list(line.get_ydata())) for line in left.lines}
    assert curves["payload=0"] == ([1.0, 0.5], [2.0, 1.05])
    assert curves["payload=0.05"][0] == [1.0, 0.5] and curves["payload=0.05"][1][0] == pytest.approx(2.2)
    assert np.isnan(curves["payload=0.05"][1][1])  # nothing solved there
    ratios = {line.get_label(): list(line.get_ydata()) for line in right.lines}
    assert ratios["payload=0, median"] == pytest.approx([1.0, 0.85])
    assert ratios["payload=0, slowest task"] == pytest.approx([1.0, 1.5])
    low, high = right.get_ylim()
    assert low < 0.2 and high > 1.5  # the fastest and the slowest task are on the axis
    bars = {c.get_label(): [r.get_height() for r in c]
            for c in figures["active_limits.png"].axes[0].containers}
    np.testing.assert_allclose(bars["dq"], [2 / 3, 0.0, 1.0, np.nan])
    np.testing.assert_allclose(bars["u"], [1 / 3, 0.5, 0.5, np.nan])
    np.testing.assert_allclose(bars["failed"], [0.0, 1 / 3, 0.0, 1.0])  # not run is not failed


def test_a_directory_written_with_the_old_duration_names_reads_under_the_new_ones(tmp_path):
    """A row and a table of a study run before the durations were named ``*_seconds``."""
    out = tmp_path / "out"
    study = Study(pendulum_study(out, grid={}, tasks={"pairs": [[[0.0, 0.0], [1.0, -0.5]]]}))
    task = study.tasks()[0]
    old = {"id": task["id"], "point": task["point"], "task": task["task"], "status": "Solve_Succeeded",
           "success": True, "T": 1.0, "solve_time_s": 0.25, "build_time_s": 1.5, "model_time_s": 0.0,
           "task_time_s": 2.0, "q_start": task["q_start"], "q_goal": task["q_goal"]}
    (out / "tasks" / task["id"]).mkdir(parents=True)
    (out / "tasks" / task["id"] / "row.json").write_text(json.dumps(old))
    (out / "tasks.json").write_text(json.dumps(study.tasks()))
    path, *_ = write_table(study.tasks(), out)
    row, = _csv_rows(path)
    assert {k: row[k] for k in ("solve_seconds", "build_seconds", "model_seconds", "task_seconds")} == {
        "solve_seconds": "0.25", "build_seconds": "1.5", "model_seconds": "0.0", "task_seconds": "2.0"}
    assert not any(k.endswith("_time_s") for k in row)
    # an old results.csv read directly
    with open(tmp_path / "old.csv", "w", newline="") as f:
        csv.writer(f).writerows([["id", "solve_time_s", "task_time_s"], [task["id"], "0.25", "2.0"]])
    assert read_table(tmp_path / "old.csv") == [{"id": task["id"], "solve_seconds": 0.25,
                                                 "task_seconds": 2.0}]


def test_the_old_timeout_key_is_deprecated_and_means_the_same(tmp_path):
    good = pendulum_study(tmp_path)
    with pytest.warns(DeprecationWarning, match="timeout_seconds"):
        old = Study({**good, "timeout_s": 30})
    assert old.timeout_seconds == Study({**good, "timeout_seconds": 30}).timeout_seconds == 30.0
    with pytest.raises(ValueError, match=r"\[timeout_s\]: is the old name of timeout_seconds"):
        Study({**good, "timeout_s": 30, "timeout_seconds": 30})


def test_self_collision_filter_against_pinocchio_distances():
    robot = pc.RobotModel.from_example_robot_data("panda")
    check = SelfCollision("panda", robot.joint_names)
    assert not check(panda.Q_START)
    model, geom = check._model, check._geom
    data, gdata = model.createData(), pin.GeometryData(geom)
    rng = np.random.default_rng(2)
    flagged = 0
    for _ in range(60):
        q = rng.uniform(panda.Q_MIN, panda.Q_MAX)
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
    lo, hi, width = panda.Q_MIN, panda.Q_MAX, panda.Q_MAX - panda.Q_MIN
    for t in tasks[:20]:
        for q in (t["q_start"], t["q_goal"]):
            assert np.all(q >= lo + 0.1 * width) and np.all(q <= hi - 0.1 * width)
            assert not check(q)
