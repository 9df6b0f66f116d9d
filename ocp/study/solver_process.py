"""A study's solves run in a child process of the worker: a time limit that holds, a free event
loop, and the solver's console output in a log per task.

A Dask worker runs tasks in a thread; a solve in that thread holds the GIL for seconds (the
worker's event loop stalls: "Event loop was unresponsive") and cannot be interrupted when it
hangs. So each worker process keeps one child (:data:`CHILD_COMMAND`, this module's ``main``), and
hands it one task at a time (:class:`SolverProcess`). The worker thread waits on a pipe (no
GIL held); the child keeps the robot models and their compiled code between tasks, like the
worker did. The child reports the stage it is in ("solving", "compiling", "compiled",
"verifying"). The task has ``timeout_seconds`` seconds, counted from its start and again from the end
of a compile (a compile, or the wait for another process's, is not limited: it happens once
per cache key); then the child is killed, the task is a row with status ``timeout`` and the
next task starts a fresh child. A child that crashes
(a segmentation fault in a solver) is a row with status ``solver_died``; the worker lives on.

While a task runs, the child's file descriptors 1 and 2 point to the task's log file: the
solver's iteration output (printed from C) and the ``ocp.compiled`` messages land there, and
the worker returns the log with the task's files. Protocol: pickled messages with an 8-byte
length, tasks on the child's stdin, replies on a duplicate of its original stdout.
"""

from __future__ import annotations

import logging
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

_HEADER = struct.Struct("!Q")


class ChildDied(RuntimeError):
    """The solver process ended without a reply."""


#: the child's program: ``main`` imported, not ``-m`` (``ocp.study`` imports this module, and
#: running a module its package has imported makes runpy warn)
CHILD_COMMAND = "from ocp.study.solver_process import main; main()"


def _send(stream, message) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _read_exact(fd: int, size: int, deadline: float | None) -> bytes:
    """``size`` bytes from ``fd``; TimeoutError after ``deadline`` (time.monotonic), ChildDied
    at end of file."""
    chunks, got = [], 0
    while got < size:
        wait = None if deadline is None else max(0.0, deadline - time.monotonic())
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            raise TimeoutError
        chunk = os.read(fd, min(size - got, 1 << 20))
        if not chunk:
            raise ChildDied
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


class SolverProcess:
    """The worker side: one child process, started on first use and after a kill."""

    def __init__(self):
        self.process: subprocess.Popen | None = None

    def _start(self) -> None:
        root = str(Path(__file__).resolve().parents[2])  # the same ocp in the child
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        self.process = subprocess.Popen(
            [sys.executable, "-c", CHILD_COMMAND], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, env=env, close_fds=True)

    def stop(self) -> None:
        """Kill the child (it holds nothing that must be saved)."""
        if self.process is not None:
            if self.process.poll() is None:
                self.process.kill()
            self.process.wait()
            self.process = None

    def run(self, task: dict, timeout_seconds: float, log_path: Path, on_stage=None) -> dict:
        """The child's result of ``task`` (``{"row", "files"}``, see
        :func:`ocp.study.solve.solve_in_process`).

        Raises
        ------
        TimeoutError
            The solve took longer than ``timeout_seconds`` (the child is killed); ``.stage`` holds
            the stage it was in.
        ChildDied
            The child ended without a reply; the message names its exit code or signal.
        """
        if self.process is None or self.process.poll() is not None:
            self._start()
        fd = self.process.stdout.fileno()
        try:
            _send(self.process.stdin, (task, str(log_path)))
        except (BrokenPipeError, OSError) as exc:
            self.stop()
            raise ChildDied(f"the solver process did not take the task ({exc})") from exc
        stage, deadline = "starting", time.monotonic() + timeout_seconds + 60.0  # + the child's start
        while True:
            try:
                size, = _HEADER.unpack(_read_exact(fd, _HEADER.size, deadline))
                kind, value = pickle.loads(_read_exact(fd, size, deadline))
            except TimeoutError:
                self.stop()
                error = TimeoutError(f"the solve took longer than timeout_seconds = {timeout_seconds:g} s "
                                     f"and was stopped")
                error.stage = stage
                raise error from None
            except ChildDied:
                code = self.process.wait()
                self.process = None
                how = (f"signal {signal.Signals(-code).name}" if code < 0
                       else f"exit code {code}")
                raise ChildDied(f"the solver process died ({how}) while {stage}") from None
            if kind == "result":
                return value
            stage = value
            if stage == "compiling":
                deadline = None
            elif stage in ("solving", "compiled"):
                deadline = time.monotonic() + timeout_seconds
            if on_stage is not None:
                on_stage(stage)


# --- the child ----------------------------------------------------------------------------------


class _StageHandler(logging.Handler):
    """Turns the ``ocp.compiled`` messages into "compiling" and "compiled" stage reports."""

    def __init__(self, report):
        super().__init__(logging.INFO)
        self.report = report

    def emit(self, record: logging.LogRecord) -> None:
        for stage in ("compiling", "compiled"):
            if record.getMessage().startswith(stage):
                self.report(stage)


def _watch_parent(parent: int) -> None:
    """End the child when its worker dies (it would otherwise finish a task nobody awaits)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:
            os._exit(1)


def _line_buffered_c_stdout() -> None:
    """Make C's ``stdout`` line buffered (glibc): the log of a task that is killed at its time
    limit then holds the solver's iterations up to the kill, not an unflushed buffer."""
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        stdout = ctypes.c_void_p.in_dll(libc, "stdout")
        libc.setvbuf(stdout, None, 1, 0)  # _IOLBF
    except (OSError, ValueError, AttributeError):  # pragma: no cover - not glibc
        pass


def main() -> None:
    """The child's loop: read a task, solve it with its output in the task's log, reply."""
    replies = os.fdopen(os.dup(1), "wb")
    requests = sys.stdin.buffer
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)  # nothing but replies reaches the worker's pipe
    os.close(null)
    _line_buffered_c_stdout()
    from .solve import solve_in_process  # after fd 1 is /dev/null: no print reaches the replies

    def report(stage: str) -> None:
        _send(replies, ("stage", stage))

    logger = logging.getLogger("ocp.compiled")
    logger.setLevel(logging.INFO)
    logger.addHandler(_StageHandler(report))
    to_log = logging.StreamHandler(sys.stderr)
    to_log.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
    logger.addHandler(to_log)
    while True:
        header = requests.read(_HEADER.size)
        if len(header) < _HEADER.size:
            return  # the worker closed the pipe
        size, = _HEADER.unpack(header)
        task, log_path = pickle.loads(requests.read(size))
        log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        saved = os.dup(2)
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(log, 1)
        os.dup2(log, 2)
        try:
            result = solve_in_process(task, report)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.close(null)
            os.dup2(saved, 2)
            os.close(saved)
            os.close(log)
        _send(replies, ("result", result))


def new_log_path() -> Path:
    """A fresh log file for one task (the worker reads and removes it)."""
    fd, path = tempfile.mkstemp(prefix="pga-casadi-task-", suffix=".log")
    os.close(fd)
    return Path(path)


if __name__ == "__main__":
    main()
