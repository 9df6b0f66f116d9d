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

The solving itself is :mod:`.solve` (in the worker's solver process), the files of a study
directory :mod:`.storage`, the table and figures :mod:`.results`.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cluster import has_dashboard, local_cluster
from .results import rows, summary, write_plots, write_table
from .solve import base_row
from .solver_process import ChildDied, SolverProcess, new_log_path
from .storage import atomic_write, read_lost, write_result

PROGRESS_TOPIC = "pga-casadi-study"  # the Dask event topic of the tasks' stages

# --- in the worker ------------------------------------------------------------------------------

_LOCK = threading.Lock()  # one solve at a time per worker process
_CHILD = None  # the worker's solver process (ocp.study.solver_process)


def _publish(task_id: str, stage: str) -> None:
    """Tell the client which stage a task is in (Dask's event log; nothing outside a worker)."""
    try:
        from distributed import get_worker

        get_worker().log_event(PROGRESS_TOPIC, {"id": task_id, "stage": stage})
    except (ImportError, ValueError):
        pass


def solve_task(task: dict, timeout_seconds: float | None = None) -> dict:
    """Run one task in this worker's solver process (:mod:`.solver_process`):
    ``{"row": dict, "files": {name: bytes}}`` with the solver's log as ``solver.log``; never
    raises. ``timeout_seconds`` limits the solve (default :func:`default_timeout`)."""
    global _CHILD
    if timeout_seconds is None:
        timeout_seconds = default_timeout(task)
    t0 = time.perf_counter()
    with _LOCK:
        if _CHILD is None:
            _CHILD = SolverProcess()
        log = new_log_path()
        try:
            result = _CHILD.run(task, timeout_seconds, log, lambda s: _publish(task["id"], s))
        except TimeoutError as exc:
            row = base_row(task)
            row.update(status="timeout", success=False, reason=f"{exc} (while {exc.stage})",
                       timeout_seconds=timeout_seconds, details={})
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
        result["row"]["task_seconds"] = time.perf_counter() - t0
        return result


def default_timeout(task: dict) -> float:
    """The default time limit of a task [s] (compiles excluded): two minutes, plus 20 times what
    ``ipopt.max_iter`` iterations take at a per-iteration cost proportional to ``N n^2``
    (the Panda, n = 7, N = 100: 21 iterations in 1.3 s, benchmarks/ocp.py)."""
    n = len(task["q_start"])
    max_iter = task["solver"].get("ipopt.max_iter", 1000)
    per_iteration = 1.3 / 21 / (100 * 7**2) * task["problem"]["N"] * n**2
    return 120.0 + 20.0 * max_iter * per_iteration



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
    wall_seconds: float = 0.0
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
                  f"{self.wall_seconds:.1f} s")
        if self.lost:
            groups = ", ".join(f"{c} x {r}" for r, c in sorted(self.errors.items()))
            text += f"; run the study again to solve the lost tasks ({groups})"
        return text


def run(study, client=None, workers: int | None = None, directory=None, progress: bool = True,
        on_result=None, retry_failed: bool = False, dashboard: str | None = None) -> RunReport:
    """See :meth:`ocp.study.Study.run`."""
    from concurrent.futures import CancelledError

    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if client is not None and workers is not None:
        raise ValueError("give client= (an existing cluster) or workers= (a local one), not both")
    directory = Path(directory) if directory is not None else study.output
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"output directory '{directory}' is a file, not a directory")
    study.validate()  # the whole definition, before anything is written or sent
    tasks = study.tasks()
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write(directory / "study.json", (json.dumps(
        {"name": study.name, "definition": study.definition, "grid": study.grid,
         "generator": study.generator_report}, indent=1) + "\n").encode())
    atomic_write(directory / "tasks.json", (json.dumps(tasks) + "\n").encode())
    report = RunReport(total=len(tasks))
    table = {r["id"]: r for r in rows(tasks, directory)}
    lost = read_lost(directory)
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
        write_table(tasks, directory, [table[t["id"]] for t in tasks])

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
            futures = client.map(solve_task, pending, timeout_seconds=study.timeout_seconds, pure=False)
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
                    atomic_write(directory / "lost.json", (json.dumps(lost, indent=1) + "\n").encode())
                    bar.update(None, task_id)
                    continue
                finally:
                    future.release()
                write_result(directory, result)
                row = {k: v for k, v in result["row"].items() if k != "details"}
                table[task_id] = row
                grow_table()
                if lost.pop(task_id, None) is not None:
                    atomic_write(directory / "lost.json", (json.dumps(lost, indent=1) + "\n").encode())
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
    report.wall_seconds = time.perf_counter() - t0
    bar.show(final=True)
    atomic_write(directory / "summary.md", summary(study, directory).encode())
    report.files = [*write_table(tasks, directory), directory / "summary.md",
                    *write_plots(study, directory)]
    return report


def _accepts_n_workers(client) -> bool:
    import inspect

    return "n_workers" in inspect.signature(client.scheduler_info).parameters
