"""Running a study on Dask: one task per (grid point, start/goal pair), results on disk.

Workers solve; the client writes. Each finished task comes back to the client as its row and
the bytes of its ``solution.npz``/``solution.json`` (written by :meth:`ocp.Solution.save` on
the worker), and the client writes them into ``<output>/tasks/<id>/``, each file to a
temporary name first and then ``os.replace``-d into place, the row last. A task is done when
its ``row.json`` exists, so a run that is killed, or a worker that dies, loses at most the
tasks in flight, and the next run skips every task that is done. Workers need no shared file
system. The table ``results.csv`` is rewritten as each row arrives; tasks lost with their
worker are kept in ``lost.json`` until solved.

A worker runs each task in its solver process (:mod:`.solver_process`: a time limit, a free
event loop, the solver's output in ``tasks/<id>/solver.log``). A task that fails
(:class:`ocp.OCPFailed`, any exception, its time limit, a crashed solver) is a row with its
status and reason. A task whose worker dies before it returns (Dask's ``KilledWorker`` once
``distributed.scheduler.allowed-failures`` retries are used up, 3 by default) is *lost*: it
gets no row and the next run solves it.

Compiled-code sharing: every solver process keeps the robot model (with its payload) and its
``pga_casadi.inverse_dynamics(order=2)`` per (robot, payload), built on the first task that
needs them and shared by every later task of that structure (:func:`_structure`). With the
present :class:`ocp.PointToPoint` the start and goal are constants of the NLP, so the NLP
itself is built per task (:func:`plan`).
"""

from __future__ import annotations

import json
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

if TYPE_CHECKING:
    import casadi as ca

    import pga_casadi as pc

    from ..sea import SEAParameters
    from ..solution import Solution

# Limits within this fraction of their bound count as active in a row.
ACTIVE_TOLERANCE = 1e-3
# Threads of the numerical libraries in a worker: the worker processes are the parallelism.
PROGRESS_TOPIC = "pga-casadi-study"  # the Dask event topic of the tasks' stages
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# Solver options for the task's log (docs: "Per-task logs"); the study's [solver] table
# overrides them. They change what is printed, not the result, so they are not in the task id.
LOG_OPTIONS = {"ipopt": {"print_time": True, "ipopt.print_level": 5},
               "fatrop": {"print_time": True, "fatrop.print_level": 10}}


def plan(robot: pc.RobotModel, sea: SEAParameters, task: dict,
         inverse_dynamics: ca.Function) -> tuple[Solution, float, bool]:
    """Solve one task with :class:`ocp.PointToPoint` (the one place that calls the planner).

    Returns ``(solution, build_time_s, compiled)``; raises what ``PointToPoint`` raises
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
        jerk_limit=limits["jerk"], solver_options={**LOG_OPTIONS["ipopt"], **task["solver"]},
        inverse_dynamics=inverse_dynamics, threads=1)  # the worker processes are the parallelism
    solution = problem.solve(guess=p["guess"])
    return (solution, float(getattr(problem, "build_time_s", np.nan)),
            bool(getattr(problem, "compiled", False)))


# --- in the worker ------------------------------------------------------------------------------

_STRUCTURES: dict = {}
_LOCK = threading.Lock()  # one solve at a time per worker process
_CHILD = None  # the worker's solver process (ocp.study.solver_process)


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
        finite = np.isfinite(lo) & np.isfinite(hi)
        if not np.any(finite):
            continue
        mid, half = (hi + lo)[finite] / 2, (hi - lo)[finite] / 2
        out[name] = float(np.max(np.abs(values[name][:, finite] - mid) / half))
    return out


def worst_violation(report: dict, limits: dict) -> tuple[float, str]:
    """The largest entry of ``Solution.verify`` in units of its limit (the largest bound of
    that family; radians for ``q`` and ``dynamics``), and its name."""
    scaled = {}
    for name, value in report.items():
        scale = 1.0
        if name in limits and name != "q":
            scale = float(np.max(np.abs(limits[name][1])))
        scaled[name] = value / scale
    name = max(scaled, key=scaled.get)
    return float(scaled[name]), name


def base_row(task: dict) -> dict:
    """The columns of a row that come from the task itself."""
    return {"id": task["id"], "point": task["point"], "task": task["task"],
            **{k: v for k, v in task["grid"].items()},
            "q_start": task["q_start"], "q_goal": task["q_goal"],
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def solve_in_process(task: dict, stage=None) -> dict:
    """Run one task in this process: ``{"row": dict, "files": {name: bytes}}``, never raises.

    ``stage`` is called with "solving" and "verifying" (the solver process adds "compiling"
    and "compiled" from the ``ocp.compiled`` log, :mod:`.solver_process`)."""
    from ..errors import OCPFailed
    from .definition import make_sea

    def report(name):
        if stage is not None:
            stage(name)

    t0 = time.perf_counter()
    row = base_row(task)
    files, details = {}, {}
    try:
        report("solving")
        robot, inverse_dynamics, model_time = _structure(task)
        row["model_time_s"] = model_time
        sea = make_sea(task["sea"], robot.n)
        solution, build_time, compiled = plan(robot, sea, task, inverse_dynamics)
        report("verifying")
        verified = solution.verify(refine=10)
        worst, worst_name = worst_violation(verified, solution.limits)
        use = usage(solution)
        row.update(status=solution.status, success=True, reason="", T=solution.T,
                   objective=solution.objective, iterations=solution.iterations,
                   solve_time_s=solution.solve_time_s, build_time_s=build_time,
                   compiled=compiled, worst_violation=worst, worst_violation_name=worst_name,
                   active_limits=";".join(k for k, v in sorted(use.items())
                                          if v >= 1 - ACTIVE_TOLERANCE),
                   **{f"usage_{k}": v for k, v in sorted(use.items())})
        details["verify"] = verified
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


def _publish(task_id: str, stage: str) -> None:
    """Tell the client which stage a task is in (Dask's event log; nothing outside a worker)."""
    try:
        from distributed import get_worker

        get_worker().log_event(PROGRESS_TOPIC, {"id": task_id, "stage": stage})
    except (ImportError, ValueError):
        pass


def solve_task(task: dict, timeout_s: float | None = None) -> dict:
    """Run one task in this worker's solver process (:mod:`.solver_process`):
    ``{"row": dict, "files": {name: bytes}}`` with the solver's log as ``solver.log``; never
    raises. ``timeout_s`` limits the solve (default :func:`default_timeout`)."""
    from .solver_process import ChildDied, SolverProcess, new_log_path

    global _CHILD
    if timeout_s is None:
        timeout_s = default_timeout(task)
    t0 = time.perf_counter()
    with _LOCK:
        if _CHILD is None:
            _CHILD = SolverProcess()
        log = new_log_path()
        try:
            result = _CHILD.run(task, timeout_s, log, lambda s: _publish(task["id"], s))
        except TimeoutError as exc:
            row = base_row(task)
            row.update(status="timeout", success=False, reason=f"{exc} (while {exc.stage})",
                       timeout_s=timeout_s, details={})
            result = {"row": row, "files": {}}
        except ChildDied as exc:
            row = base_row(task)
            row.update(status="solver_died", success=False, reason=str(exc), details={})
            result = {"row": row, "files": {}}
        finally:
            text = log.read_bytes() if log.exists() else b""
            log.unlink(missing_ok=True)
        if result["row"]["status"] in ("timeout", "solver_died"):
            text += f"\n{result['row']['reason']}\n".encode()
        result["files"]["solver.log"] = text
        result["row"]["task_time_s"] = time.perf_counter() - t0
        return result


def default_timeout(task: dict) -> float:
    """The default time limit of a task [s] (compiles excluded): two minutes, plus 20 times what
    ``ipopt.max_iter`` iterations take at a per-iteration cost proportional to ``N n^2``
    (the Panda, n = 7, N = 100: 21 iterations in 1.3 s, benchmarks/ocp.py)."""
    n = len(task["q_start"])
    max_iter = task["solver"].get("ipopt.max_iter", 1000)
    per_iteration = 1.3 / 21 / (100 * 7**2) * task["problem"]["N"] * n**2
    return 120.0 + 20.0 * max_iter * per_iteration


# --- on the client ------------------------------------------------------------------------------


def _file_mode() -> int:
    """The mode of a new file under this process's umask (0644 with the usual 022)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same directory and
    ``os.replace``: a reader sees the old file or the whole new one, never a part. The file
    gets the mode of a newly created file (``0666`` less the umask: colleagues on a shared
    file system read it), not ``mkstemp``'s 0600."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _file_mode())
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
    """Write a task's files (solution, ``solver.log``), then its row (the mark that the task
    is done)."""
    folder = task_dir(output, result["row"]["id"])
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in result["files"].items():
        atomic_write(folder / name, data)
    path = folder / "row.json"
    atomic_write(path, (json.dumps(result["row"], indent=1) + "\n").encode())
    return path


def read_lost(output: Path) -> dict:
    """``lost.json``: task id -> why it was lost (its worker died), for tasks with no row."""
    path = output / "lost.json"
    return json.loads(path.read_text()) if path.exists() else {}


def reason_name(exc: BaseException) -> str:
    """What a lost task's error is, without the task key Dask puts in its message."""
    return type(exc).__name__


class Progress:
    """One status line on a stream: tasks done of total, failed, lost, compiling, elapsed,
    ETA. A terminal gets every change, a log file a line at most every 10 s (and every 10 s
    while tasks run, so a long compile shows)."""

    def __init__(self, total: int, already: int, stream=None, enabled: bool = True):
        self.total, self.already, self.done, self.failed, self.lost = total, already, 0, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = -1.0
        self.stages: dict = {}  # task id -> its stage in a worker
        self._lock = threading.Lock()

    def update(self, success: bool | None, task_id: str | None = None) -> None:
        self.stages.pop(task_id, None)
        if success is None:
            self.lost += 1
        else:
            self.done += 1
            self.failed += not success
        self.show()

    def stage(self, event) -> None:
        """A Dask event of the progress topic: ``(time, {"id", "stage"})``."""
        message = event[1] if isinstance(event, tuple) else event
        self.stages[message["id"]] = message["stage"]
        self.show(force=message["stage"] == "compiling")

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        finished = self.done + self.lost
        remaining = self.total - self.already - finished
        eta = elapsed / finished * remaining if finished else float("nan")
        width = 30
        filled = int(width * (self.already + finished) / max(self.total, 1))
        compiling = sum(s == "compiling" for s in list(self.stages.values()))
        return (f"[{'#' * filled}{'.' * (width - filled)}] {self.already + self.done}/"
                f"{self.total} done ({self.already} before this run), {self.failed} failed, "
                f"{self.lost} lost, " + (f"{compiling} compiling, " if compiling else "")
                + f"{_clock(elapsed)} elapsed, ETA {_clock(eta)}")

    def show(self, final: bool = False, force: bool = False) -> None:
        if not self.enabled:
            return
        with self._lock:
            now = time.perf_counter()
            if not (final or force or self.tty or now - self._last >= 10.0):
                return
            self._last = now
            end = "\n" if final or not self.tty else ""
            print(("\r" if self.tty else "") + self.line(), end=end, file=self.stream,
                  flush=True)


def _clock(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "--"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


@dataclass
class RunReport:
    """What a run did: task ids solved now (``ran``; ``failed`` among them, with ``reasons``
    counting their statuses), ``lost`` (no row: solve them by running again; ``errors``
    counts why, e.g. ``KilledWorker``), ``skipped`` (done before), wall time, files."""

    total: int
    skipped: list = field(default_factory=list)
    ran: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    lost: list = field(default_factory=list)
    errors: dict = field(default_factory=dict)
    reasons: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    workers: int = 0
    files: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Every task of the study has a row."""
        return not self.lost and len(self.skipped) + len(self.ran) == self.total

    def __str__(self) -> str:
        text = (f"{self.total} tasks: {len(self.skipped)} done before, {len(self.ran)} solved "
                f"now ({len(self.failed)} failed"
                + "".join(f", {c} x {r}" for r, c in sorted(self.reasons.items()))
                + f"), {len(self.lost)} lost, on {self.workers} workers in "
                  f"{self.wall_time_s:.1f} s")
        if self.lost:
            groups = ", ".join(f"{c} x {r}" for r, c in sorted(self.errors.items()))
            text += f"; run the study again to solve the lost tasks ({groups})"
        return text


def run(study, client=None, workers: int | None = None, output=None, progress: bool = True,
        on_result=None, retry_failed: bool = False, dashboard: str | None = None) -> RunReport:
    """See :meth:`ocp.study.Study.run`."""
    from concurrent.futures import CancelledError

    from .cluster import has_dashboard, local_cluster
    from .results import rows, summary, write_plots, write_table

    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if client is not None and workers is not None:
        raise ValueError("give client= (an existing cluster) or workers= (a local one), not both")
    output = Path(output) if output is not None else study.output
    if output.exists() and not output.is_dir():
        raise ValueError(f"output '{output}' is a file, not a directory")
    study.validate()  # the whole definition, before anything is written or sent
    tasks = study.tasks()
    output.mkdir(parents=True, exist_ok=True)
    atomic_write(output / "study.json", (json.dumps(
        {"name": study.name, "definition": study.definition, "grid": study.grid,
         "generator": study.generator_report}, indent=1) + "\n").encode())
    atomic_write(output / "tasks.json", (json.dumps(tasks) + "\n").encode())
    report = RunReport(total=len(tasks))
    table = {r["id"]: r for r in rows(tasks, output)}
    lost = read_lost(output)
    pending = []
    for task in tasks:
        row = table[task["id"]]
        if row["status"] == "not_run" or (retry_failed and not row["success"]):
            pending.append(task)
        else:
            report.skipped.append(task["id"])
    bar = Progress(len(tasks), len(report.skipped), enabled=progress)
    t0 = time.perf_counter()

    def grow_table():  # every finished task in the table, as it finishes (atomic)
        write_table(tasks, output, [table[t["id"]] for t in tasks])

    grow_table()  # from the start: a run killed before its first row leaves the table too
    if pending:
        from distributed import as_completed

        cluster = None
        if client is None:
            cluster, client = local_cluster(workers, dashboard=dashboard)
            if dashboard and has_dashboard():
                print(f"dashboard: {cluster.dashboard_link}", file=sys.stderr)
        ticking = threading.Event()

        def tick():  # a line every 10 s in a log, also while a long compile runs
            while not ticking.wait(10.0):
                bar.show()

        ticker = threading.Thread(target=tick, daemon=True)
        try:
            client.subscribe_topic(PROGRESS_TOPIC, bar.stage)
            info = client.scheduler_info(n_workers=-1) if _accepts_n_workers(client) \
                else client.scheduler_info()
            report.workers = len(info["workers"])
            bar.show(force=True)
            ticker.start()
            futures = client.map(solve_task, pending, timeout_s=study.timeout_s, pure=False)
            ids = {f.key: t["id"] for f, t in zip(futures, pending)}
            for future in as_completed(futures):
                task_id = ids[future.key]
                try:
                    result = future.result()
                except (Exception, CancelledError) as exc:  # no row: the next run solves it
                    report.lost.append(task_id)
                    reason = reason_name(exc)
                    report.errors[reason] = report.errors.get(reason, 0) + 1
                    lost[task_id] = f"{reason}: {' '.join(str(exc).split())}"
                    atomic_write(output / "lost.json", (json.dumps(lost, indent=1) + "\n").encode())
                    bar.update(None, task_id)
                    continue
                finally:
                    future.release()
                write_result(output, result)
                row = {k: v for k, v in result["row"].items() if k != "details"}
                table[task_id] = row
                grow_table()
                if lost.pop(task_id, None) is not None:
                    atomic_write(output / "lost.json", (json.dumps(lost, indent=1) + "\n").encode())
                report.ran.append(task_id)
                if not row["success"]:
                    report.failed.append(task_id)
                    report.reasons[row["status"]] = report.reasons.get(row["status"], 0) + 1
                bar.update(bool(row["success"]), task_id)
                if on_result is not None:
                    on_result(result["row"])
        finally:
            ticking.set()
            try:
                client.unsubscribe_topic(PROGRESS_TOPIC)
            except Exception:  # noqa: BLE001 - a closed client has nothing to unsubscribe
                pass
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
