"""Running a study on Dask: one task per (grid point, start/goal pair), results on disk.

Workers solve; the client writes. Each finished task comes back to the client as its row and
the bytes of its ``solution.npz``/``solution.json`` (written by :meth:`ocp.Solution.save` on
the worker), and the client writes them into ``<output>/tasks/<id>/``, each file to a
temporary name first and then ``os.replace``-d into place, the row last. A task is done when
its ``row.json`` exists, so a run that is killed, or a worker that dies, loses at most the
tasks in flight, and the next run skips every task that is done. Workers need no shared file
system.

A task that fails (:class:`ocp.OCPFailed`, or any exception in the worker) is a row with its
status and reason. A task whose worker dies before it returns (Dask's ``KilledWorker`` once
``distributed.scheduler.allowed-failures`` retries are used up, 3 by default) is *lost*: it
gets no row and the next run solves it.

Compiled-code sharing: every worker process keeps the robot model (with its payload) and its
``pga_casadi.inverse_dynamics(order=2)`` per (robot, payload), built on the first task that
needs them and shared by every later task of that structure (:func:`_structure`). With the
present :class:`ocp.PointToPoint` the start and goal are constants of the NLP, so the NLP
itself is built per task (:func:`plan`).
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import limits as limit_tools

if TYPE_CHECKING:
    import casadi as ca

    import pga_casadi as pc

    from ..sea import SEAParameters
    from ..solution import Solution

# Limits within this fraction of their bound count as active in a row.
ACTIVE_TOLERANCE = 1e-3
# Threads of the numerical libraries in a worker: the worker processes are the parallelism.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def plan(robot: pc.RobotModel, sea: SEAParameters, task: dict,
         inverse_dynamics: ca.Function) -> tuple[Solution, float]:
    """Solve one task with :class:`ocp.PointToPoint` (the one place that calls the planner).

    Returns ``(solution, build_time_s)``; raises what ``PointToPoint`` raises
    (:class:`ocp.OCPFailed`, :class:`ocp.InfeasibleLimits`, ``ValueError``).
    """
    from ..problem import PointToPoint
    from .definition import position_bounds

    limits, p = task["limits"], task["problem"]
    problem = PointToPoint(
        robot, sea, task["q_start"], task["q_goal"], N=p["N"], objective=p["objective"],
        T=p["T"], T_bounds=p["T_bounds"], inner_points=p["inner_points"],
        position_limits=position_bounds(limits),
        velocity_limit=limits["velocity"], acceleration_limit=limits["acceleration"],
        jerk_limit=limits["jerk"], solver_options=task["solver"],
        inverse_dynamics=inverse_dynamics, threads=1)  # the worker processes are the parallelism
    solution = problem.solve(guess=p["guess"])
    return solution, float(getattr(problem, "build_time_s", np.nan))


# --- in the worker ------------------------------------------------------------------------------

_STRUCTURES: dict = {}
_LOCK = threading.Lock()  # one solve at a time per process (CasADi graphs, MUMPS)


def _structure(task: dict):
    """(robot with payload, its inverse dynamics, seconds spent building them now), cached in
    this process per (robot, payload)."""
    import pga_casadi as pc

    from .definition import load_robot, loaded_robot

    key = json.dumps([task["robot"], task["payload"]], sort_keys=True)
    if key in _STRUCTURES:
        return (*_STRUCTURES[key], 0.0)
    t0 = time.perf_counter()
    robot = loaded_robot(load_robot(task["robot"]), task["payload"])
    built = (robot, pc.inverse_dynamics(robot, order=2))
    _STRUCTURES[key] = built
    return (*built, time.perf_counter() - t0)


def usage(solution: Solution, refine: int = 10) -> dict:
    """How much of each limit the plan uses: ``max (x - mid) / half`` over the joints and a
    grid ``refine`` times finer than the plan's, with ``mid, half`` the middle and half width
    of the limit interval (1 = on the bound; symmetric limits: ``max |x| / limit``)."""
    from ..problem import constraint_values

    values = constraint_values(solution.on_intervals(refine), solution.sea)
    out = {}
    for name, (lo, hi) in solution.limits.items():
        value = limit_tools.worst_usage(values[name], lo, hi)
        if np.isfinite(value):  # a limit on at least one joint
            out[name] = value
    return out


def worst_violation(report: dict, limits: dict) -> tuple[float, str]:
    """The largest entry of ``Solution.verify`` in units of its limit (the largest bound of
    that family; radians for ``q`` and ``dynamics``), and its name."""
    scaled = {}
    for name, value in report.items():
        scaled[name] = value / limit_tools.family_scale(name, limits)
    name = max(scaled, key=scaled.get)
    return float(scaled[name]), name


def solve_task(task: dict) -> dict:
    """Run one task (in a worker): ``{"row": dict, "files": {name: bytes}}``, never raises."""
    from ..errors import OCPFailed
    from .definition import make_sea

    t0 = time.perf_counter()
    row = {"id": task["id"], "point": task["point"], "task": task["task"],
           **{k: v for k, v in task["grid"].items()},
           "q_start": task["q_start"], "q_goal": task["q_goal"],
           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    files, details = {}, {}
    with _LOCK:
        try:
            robot, inverse_dynamics, model_time = _structure(task)
            row["model_time_s"] = model_time
            sea = make_sea(task["sea"], robot.n)
            solution, build_time = plan(robot, sea, task, inverse_dynamics)
            report = solution.verify(refine=10)
            worst, worst_name = worst_violation(report, solution.limits)
            use = usage(solution)
            row.update(status=solution.status, success=True, reason="", T=solution.T,
                       objective=solution.objective, iterations=solution.iterations,
                       solve_time_s=solution.solve_time_s, build_time_s=build_time,
                       worst_violation=worst, worst_violation_name=worst_name,
                       active_limits=";".join(k for k, v in sorted(use.items())
                                              if v >= 1 - ACTIVE_TOLERANCE),
                       **{f"usage_{k}": v for k, v in sorted(use.items())})
            details["verify"] = report
            with tempfile.TemporaryDirectory() as tmp:
                for path in solution.save(Path(tmp) / "solution"):
                    files[path.name] = path.read_bytes()
        except OCPFailed as exc:
            row.update(status=exc.status, success=False, reason=str(exc),
                       iterations=-1 if exc.iterations is None else exc.iterations)
            details["violations"] = exc.violations
        except Exception as exc:  # any failure is a row with its reason, never dropped
            row.update(status="exception", success=False, reason=f"{type(exc).__name__}: {exc}")
            details["traceback"] = traceback.format_exc()
    row["task_time_s"] = time.perf_counter() - t0
    row["details"] = details
    return {"row": row, "files": files}


# --- on the client ------------------------------------------------------------------------------


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same directory and
    ``os.replace``: a reader sees the old file or the whole new one, never a part."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def task_dir(output: Path, task_id: str) -> Path:
    return output / "tasks" / task_id


def is_done(output: Path, task_id: str) -> bool:
    return (task_dir(output, task_id) / "row.json").exists()


def write_result(output: Path, result: dict) -> Path:
    """Write a task's solution files, then its row (the mark that the task is done)."""
    folder = task_dir(output, result["row"]["id"])
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in result["files"].items():
        atomic_write(folder / name, data)
    path = folder / "row.json"
    atomic_write(path, (json.dumps(result["row"], indent=1) + "\n").encode())
    return path


class Progress:
    """One status line on a stream: tasks done of total, failed, lost, elapsed, ETA."""

    def __init__(self, total: int, already: int, stream=None, enabled: bool = True):
        self.total, self.already, self.done, self.failed, self.lost = total, already, 0, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = -1.0

    def update(self, success: bool | None) -> None:
        if success is None:
            self.lost += 1
        else:
            self.done += 1
            self.failed += not success
        self.show()

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        finished = self.done + self.lost
        remaining = self.total - self.already - finished
        eta = elapsed / finished * remaining if finished else float("nan")
        width = 30
        filled = int(width * (self.already + finished) / max(self.total, 1))
        return (f"[{'#' * filled}{'.' * (width - filled)}] {self.already + self.done}/"
                f"{self.total} done ({self.already} before this run), {self.failed} failed, "
                f"{self.lost} lost, {_clock(elapsed)} elapsed, ETA {_clock(eta)}")

    def show(self, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not (final or self.tty or now - self._last >= 10.0):
            return  # a log file gets a line every 10 s, a terminal every update
        self._last = now
        end = "\n" if final or not self.tty else ""
        print(("\r" if self.tty else "") + self.line(), end=end, file=self.stream, flush=True)


def _clock(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "--"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


@dataclass
class RunReport:
    """What a run did: task ids solved now (``ran``; ``failed`` among them), ``lost`` (no
    row: solve them by running again; ``errors`` counts why, e.g. ``KilledWorker``),
    ``skipped`` (done before), wall time, files written."""

    total: int
    skipped: list = field(default_factory=list)
    ran: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    lost: list = field(default_factory=list)
    errors: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    workers: int = 0
    files: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Every task of the study has a row."""
        return not self.lost and len(self.skipped) + len(self.ran) == self.total

    def __str__(self) -> str:
        text = (f"{self.total} tasks: {len(self.skipped)} done before, {len(self.ran)} solved "
                f"now ({len(self.failed)} failed), {len(self.lost)} lost, on {self.workers} "
                f"workers in {self.wall_time_s:.1f} s")
        if self.lost:
            reason, count = max(self.errors.items(), key=lambda kv: kv[1])
            text += (f"; run the study again to solve the lost tasks ({count} x {reason}"
                     f"{', ...' if len(self.errors) > 1 else ''})")
        return text


def _local_cluster(workers: int | None):
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, dashboard_address=None, silence_logs=logging.ERROR,
                           env=WORKER_ENV)
    return cluster, Client(cluster)


def run(study, client=None, workers: int | None = None, output=None, progress: bool = True,
        on_result=None) -> RunReport:
    """See :meth:`ocp.study.Study.run`."""
    from concurrent.futures import CancelledError

    from .results import summary, write_plots, write_table

    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if client is not None and workers is not None:
        raise ValueError("give client= (an existing cluster) or workers= (a local one), not both")
    output = Path(output) if output is not None else study.output
    output.mkdir(parents=True, exist_ok=True)
    tasks = study.tasks()
    atomic_write(output / "study.json", (json.dumps(
        {"name": study.name, "definition": study.definition, "grid": study.grid,
         "generator": study.generator_report}, indent=1) + "\n").encode())
    atomic_write(output / "tasks.json", (json.dumps(tasks) + "\n").encode())
    report = RunReport(total=len(tasks))
    pending = []
    for task in tasks:
        (report.skipped if is_done(output, task["id"]) else pending).append(task)
    report.skipped = [t["id"] for t in report.skipped]
    bar = Progress(len(tasks), len(report.skipped), enabled=progress)
    t0 = time.perf_counter()
    if pending:
        from distributed import as_completed

        cluster = None
        if client is None:
            cluster, client = _local_cluster(workers)
        try:
            report.workers = len(client.scheduler_info(n_workers=-1)["workers"]) \
                if _accepts_n_workers(client) else len(client.scheduler_info()["workers"])
            bar.show()
            futures = client.map(solve_task, pending, pure=False)
            ids = {f.key: t["id"] for f, t in zip(futures, pending)}
            for future in as_completed(futures):
                task_id = ids[future.key]
                try:
                    result = future.result()
                except (Exception, CancelledError) as exc:  # no row: the next run solves it
                    report.lost.append(task_id)
                    reason = f"{type(exc).__name__}: {exc}"
                    report.errors[reason] = report.errors.get(reason, 0) + 1
                    bar.update(None)
                    continue
                finally:
                    future.release()
                write_result(output, result)
                report.ran.append(task_id)
                if not result["row"]["success"]:
                    report.failed.append(task_id)
                bar.update(bool(result["row"]["success"]))
                if on_result is not None:
                    on_result(result["row"])
        finally:
            if cluster is not None:
                client.close()
                cluster.close()
    report.wall_time_s = time.perf_counter() - t0
    bar.show(final=True)
    atomic_write(output / "summary.md", summary(study, output).encode())
    report.files = [*write_table(tasks, output), output / "summary.md",
                    *write_plots(study, output)]
    return report


def _accepts_n_workers(client) -> bool:
    import inspect

    return "n_workers" in inspect.signature(client.scheduler_info).parameters
