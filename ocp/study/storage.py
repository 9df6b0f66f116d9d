"""A study directory on disk: one folder per task, each file written atomically.

``<output>/tasks/<id>/`` holds a task's files (``solution.npz``/``solution.json``,
``solver.log``) and, written last, its ``row.json``: a task is done when its row exists.
``<output>/lost.json`` lists the tasks lost with their worker (no row yet). Every file is
written to a temporary name in the same directory and then ``os.replace``-d into place, so a
reader (or a run killed half-way) sees the old file or the whole new one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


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

