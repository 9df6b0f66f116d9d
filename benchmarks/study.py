"""Benchmark: one planning study run as a Python loop, and on Dask with 1 and 2 workers.

    python -m benchmarks.study [--N 20] [--tasks 6] [--scales 1.0 0.5] [--robot panda]

The study: minimum-time motions of the elastic Panda (``ocp.panda``, the study preset; ``--robot pendulum``:
the double pendulum, where every solve takes ~0.1 s and overheads dominate) between
``--tasks`` seeded reachable start/goal pairs, at every stiffness scale. Side by side in one
run on this machine:

* ``loop``: what a user writes without the study: one process, the robot and its inverse
  dynamics built once, ``ocp.PointToPoint(...).solve()`` and ``Solution.save`` per task;
* ``dask 1`` and ``dask 2``: ``Study.run(workers=k)`` into a fresh directory, wall time from
  the call to its return (starting the local cluster, importing in the workers, scheduling,
  writing, the table and the figures included).

Reported: wall time, tasks per minute, speedup over ``dask 1`` and over the loop, the median
time of one task (it grows when other programs share the cores), and where
the worker time goes: the share of ``wall x workers`` spent in IPOPT (``solve_seconds``), in
building the NLPs (``build_seconds``) and the models (``model_seconds``), and the rest
(verification, saving, scheduling, cluster start-up, idle workers at the end). Writes
benchmarks/results/study.md and study.json.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.study")

import argparse
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import ocp
import pga_casadi as pc
from ocp.study import Study
from ocp.study.results import read_table
from ocp.study.robots import make_sea, position_bounds, study_payload

RESULTS = Path(__file__).resolve().parent / "results"


def definition(robot: str, N: int, tasks: int, scales: list, output: str) -> dict:
    base = {"name": f"benchmark-{robot}", "output": output,
            "grid": {"stiffness_scale": scales}, "tasks": {"count": tasks, "seed": 1},
            "problem": {"N": N, "objective": "time"}}
    if robot == "panda":
        return {**base, "robot": {"preset": "franka_panda"}, "sea": {"preset": "franka_panda"}}
    return {**base, "robot": {"example_robot_data": "double_pendulum"},
            "sea": {"stiffness": 50.0, "motor_inertia": 0.01, "torque_limit": [0.9, 0.6],
                    "motor_velocity_limit": 5.0, "spring_torque_limit": 3.0},
            "limits": {"position": {"lower": [-3.0, -3.0], "upper": [3.0, 3.0]},
                       "velocity": 4.0, "acceleration": 20.0, "jerk": 200.0}}


def loop(study: Study, out: Path) -> dict:
    """The study's tasks in a plain loop (module docstring)."""
    t0 = time.perf_counter()
    robot = study_payload(study.robot, study.payload_at({})).attach(study.robot)
    inverse_dynamics = pc.inverse_dynamics(robot, order=2)
    model_time = time.perf_counter() - t0
    solve = build = 0.0
    failed = 0
    lim = study.limits
    task_times = []
    for task in study.tasks():
        t_task = time.perf_counter()
        problem = ocp.PointToPoint(
            robot, make_sea(task["sea"], robot.n), task["q_start"], task["q_goal"],
            N=task["problem"]["N"], position_limits=position_bounds(lim),
            velocity_limit=lim["velocity"], acceleration_limit=lim["acceleration"],
            jerk_limit=lim["jerk"], inverse_dynamics=inverse_dynamics)
        try:
            sol = problem.solve()
        except ocp.OCPFailed:
            failed += 1
            continue
        finally:
            build += getattr(problem, "build_seconds", 0.0)
        solve += sol.solve_seconds
        sol.save(out / task["id"] / "solution")
        task_times.append(time.perf_counter() - t_task)
    wall = time.perf_counter() - t0
    return {"run": "loop", "workers": 1, "wall_seconds": wall, "failed": failed,
            "solve_seconds": solve, "build_seconds": build, "model_seconds": model_time,
            "median_task_seconds": statistics.median(task_times)}


def dask_run(study: Study, workers: int, out: Path) -> dict:
    t0 = time.perf_counter()
    report = study.run(workers=workers, directory=out, progress=False)
    wall = time.perf_counter() - t0
    rows = read_table(out / "results.csv")
    if not report.complete:
        raise RuntimeError(f"the benchmark run lost tasks: {report}")
    total = lambda key: sum(r[key] for r in rows if isinstance(r.get(key), float))  # noqa: E731
    return {"run": f"dask {workers}", "workers": workers, "wall_seconds": wall,
            "failed": len(report.failed), "solve_seconds": total("solve_seconds"),
            "build_seconds": total("build_seconds"), "model_seconds": total("model_seconds"),
            "median_task_seconds": statistics.median(r["task_seconds"] for r in rows)}


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=["panda", "pendulum"], default="panda")
    parser.add_argument("--N", type=int, default=20)
    parser.add_argument("--tasks", type=int, default=6)
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5])
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="study-bench-"))
    try:
        study = Study(definition(args.robot, args.N, args.tasks, args.scales, str(tmp / "x")))
        n_tasks = len(study.tasks())
        load = os.getloadavg()[0]
        runs = [loop(study, tmp / "loop"), dask_run(study, 1, tmp / "d1"),
                dask_run(study, 2, tmp / "d2")]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load_end = os.getloadavg()[0]
    base = {r["run"]: r["wall_seconds"] for r in runs}
    for r in runs:
        busy = r["wall_seconds"] * r["workers"]
        r.update(tasks=n_tasks, tasks_per_minute=60.0 * n_tasks / r["wall_seconds"],
                 speedup_vs_dask1=base["dask 1"] / r["wall_seconds"],
                 speedup_vs_loop=base["loop"] / r["wall_seconds"],
                 share_ipopt=r["solve_seconds"] / busy, share_build=r["build_seconds"] / busy,
                 share_model=r["model_seconds"] / busy,
                 share_outside_solving=1.0 - r["solve_seconds"] / busy)
    command = "python -m benchmarks.study " + " ".join(
        [f"--robot {args.robot}", f"--N {args.N}", f"--tasks {args.tasks}",
         "--scales " + " ".join(map(str, args.scales))])
    lines = [f"Command: `{command}` ({n_tasks} tasks; {platform.node()}, {os.cpu_count()} cores, "
             f"load average {load:.2f} at the start, {load_end:.2f} at the end)", "",
             "| run | wall [s] | tasks/min | speedup vs dask 1 | speedup vs loop | median task [s] | "
             "IPOPT | NLP build | models | outside solving |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['run']} | {r['wall_s']:.1f} | {r['tasks_per_minute']:.1f} | "
                     f"{r['speedup_vs_dask1']:.2f} | {r['speedup_vs_loop']:.2f} | "
                     f"{r['median_task_s']:.2f} | "
                     f"{r['share_ipopt']:.0%} | {r['share_build']:.0%} | {r['share_model']:.0%} | "
                     f"{r['share_outside_solving']:.0%} |")
    lines += ["", "Shares are of wall time x workers. Outside solving = 1 - IPOPT share. Median "
              "task: one task's time in its process (loop) or worker (task_seconds)."]
    RESULTS.mkdir(exist_ok=True)
    name = "study" if args.robot == "panda" else f"study_{args.robot}"
    (RESULTS / f"{name}.md").write_text("\n".join(lines) + "\n")
    (RESULTS / f"{name}.json").write_text(json.dumps({"command": command, "runs": runs},
                                                     indent=2) + "\n")
    print("\n".join(lines))
    return runs


if __name__ == "__main__":
    main()
