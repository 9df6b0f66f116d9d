"""The optimised build of a compiled library, run as a detached process after a quick first build.

:func:`ocp.compiled.compile_functions` answers a cache miss with a library compiled at -O0
(seconds) and starts this script to build the library at the full flags (-Og) beside it:

    python -I ocp/background_build.py <job.json>

(it forks, the parent returns at once, and the build runs in the forked process, in the
process group the caller started it in)

The job names the compile commands (one per C file, run in parallel at the lowest priority,
so that the solve which runs meanwhile keeps its core), the link command, the staged output,
the library it becomes (an atomic ``os.replace``: a process loads the old or the new file,
never half of one), the quick library it makes obsolete (deleted once the library is in
place) and the file that records a failure (the command and the compiler's output). The
staging directory is removed in every case. The parent holds the job's lock file open for
this process (an inherited ``flock``), so the lock is released when it ends, also when it
is killed: the next load then sees no build running and no library, and starts another.

It imports the standard library only (``-I``: no user site, no ``PYTHONPATH``, not this
directory), so it runs in a second and costs no memory beyond the compilers'.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def _run(command: list) -> tuple[list, int, str]:
    try:
        proc = subprocess.run(command, capture_output=True, text=True)
    except OSError as exc:
        return command, -1, str(exc)
    return command, proc.returncode, (proc.stdout + proc.stderr).strip()


#: Linux's nice value of this process's autogroup (sched(7)): the scheduler shares the CPU
#: fairly between autogroups (one per session) before it weighs the nice values inside each
AUTOGROUP = Path("/proc/self/autogroup")


def lowest_priority() -> None:
    """Run at the lowest priority: nice 19 and, where the kernel groups processes by session
    (autogroup, the default of desktop and server distributions), the same for the group.
    The build has a session of its own, so nice alone would leave it an equal share of the
    CPU beside the solve that runs meanwhile (benchmarks/results/cold_start.md)."""
    try:
        os.nice(19)
    except OSError:  # pragma: no cover - not permitted
        pass
    try:
        AUTOGROUP.write_text("19")
    except OSError:  # no autogroup (other kernels, a read-only /proc): nice is what there is
        pass


def run(job: dict) -> bool:
    """Compile, link and install the library of ``job`` (module docstring); True on success,
    False after writing the failure file."""
    lowest_priority()
    staging = Path(job["staging"])
    try:
        workers = max(1, min(len(job["compiles"]), os.cpu_count() or 1))
        with ThreadPoolExecutor(workers) as pool:
            results = list(pool.map(_run, job["compiles"]))
        results.append(_run(job["link"]) if all(code == 0 for _, code, _ in results)
                       else (job["link"], None, "not linked: a compile failed"))
        failed = [(command, code, text) for command, code, text in results if code != 0]
        if failed:
            Path(job["failed"]).write_text("\n\n".join(
                f"exit status {code}: {shlex.join(command)}\n{text}" for command, code, text in failed)
                + "\n")
            return False
        os.replace(job["output"], job["library"])
        Path(job["quick"]).unlink(missing_ok=True)
        return True
    finally:
        shutil.rmtree(staging, ignore_errors=True)


if __name__ == "__main__":
    # the parent waits for this process only until it has forked the build: the build is
    # then nobody's child to wait for (no zombie, no process left running in the parent)
    if os.fork():
        os._exit(0)
    sys.exit(0 if run(json.loads(Path(sys.argv[1]).read_text())) else 1)
