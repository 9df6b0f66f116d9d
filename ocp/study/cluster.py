"""Where a study runs: a local cluster of worker processes, a running scheduler (by address or
scheduler file), or a batch cluster of SLURM jobs with adaptive scaling (``dask-jobqueue``).

Every worker is a process with one thread (the solves are the parallelism, each in its own
solver process: :mod:`.solver_process`), with one thread for the numerical libraries, and
imports the study's code when it starts (``--preload ocp.study.execute``): imported at the
first task instead, its seconds of import stall the worker's event loop.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

# Threads of the numerical libraries in a worker: the worker processes are the parallelism.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: what a worker imports when it starts (``dask worker --preload``)
PRELOAD = "ocp.study.execute"
#: default seconds to wait for a scheduler before giving up
CONNECT_TIMEOUT = 10.0
#: the dashboard of a local cluster: loopback only (``bokeh`` installed: the ``dashboard`` extra)
DASHBOARD = "127.0.0.1:8787"


def has_dashboard() -> bool:
    """True if Dask can serve its dashboard here (``bokeh`` is importable)."""
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def local_cluster(workers: int | None, dashboard: str | None = None):
    """``(cluster, client)``: ``workers`` single-threaded worker processes on 127.0.0.1 (default
    one per core), with the dashboard at ``dashboard`` (``"host:port"``) if given and
    ``bokeh`` is installed."""
    from distributed import Client, LocalCluster

    show = bool(dashboard) and has_dashboard()
    # the scheduler's HTTP server runs in any case: on loopback, a free port without dashboard
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, host="127.0.0.1",
                           dashboard_address=dashboard if show else "127.0.0.1:0",
                           scheduler_kwargs={"dashboard": show}, silence_logs=logging.ERROR,
                           env=WORKER_ENV, preload=[PRELOAD])
    return cluster, Client(cluster)


def check_address(address: str) -> str:
    """``address`` as Dask reads it (``tcp://host:port``, or ``host:port``), else a
    ValueError naming ``--scheduler``."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--scheduler must be an address such as tcp://10.0.0.1:8786, "
                         f"got {address!r}")
    try:
        scheme, location = parse_address(address if "://" in address else f"tcp://{address}")
        if scheme not in ("tcp", "tls", "ws", "wss"):
            raise ValueError(f"unknown protocol {scheme!r}")
        host, port = parse_host_port(location)
        if not host or port is None or not 0 < int(port) < 65536:
            raise ValueError("no host and port")
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--scheduler {address!r} is not a scheduler address such as "
                         f"tcp://10.0.0.1:8786 ({exc})") from None
    return address if "://" in address else f"tcp://{address}"


def connect(address: str | None = None, scheduler_file: str | None = None,
            timeout: float = CONNECT_TIMEOUT):
    """A ``distributed.Client`` of a running scheduler, given by address or scheduler file.

    Raises
    ------
    ValueError
        A bad address, a missing scheduler file, or no scheduler that answers within
        ``timeout`` seconds; the message names the address.
    """
    from distributed import Client

    if not timeout > 0:
        raise ValueError(f"--connect-timeout must be > 0 s, got {timeout}")
    if scheduler_file is not None:
        path = Path(scheduler_file)
        if not path.is_file():
            raise ValueError(f"--scheduler-file '{path}' does not exist (the scheduler writes "
                             f"it: dask scheduler --scheduler-file {path})")
        try:
            import json

            address = json.loads(path.read_text())["address"]
        except (ValueError, KeyError) as exc:
            raise ValueError(f"--scheduler-file '{path}' holds no scheduler address "
                             f"({type(exc).__name__}: {exc})") from None
    address = check_address(address)
    try:
        return Client(address, timeout=f"{timeout}s")
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"no Dask scheduler answers at {address} within {timeout:g} s "
                         f"({type(exc).__name__}); is it running and reachable?") from None


def slurm_cluster(minimum_jobs: int = 0, maximum_jobs: int = 10, **options):
    """A ``dask_jobqueue.SLURMCluster`` that scales adaptively between ``minimum_jobs`` and
    ``maximum_jobs`` batch jobs (docs/sweeps.md: "On a batch cluster").

    Each job runs ``cores`` single-threaded worker processes (``processes = cores``), with the
    threads of the numerical libraries at one. ``options`` go to ``SLURMCluster`` (``queue``,
    ``account``, ``walltime``, ``memory``, ``cores``, ...); what is not given comes from the
    Dask configuration (``jobqueue.slurm`` in ``~/.config/dask/jobqueue.yaml``).

    Raises
    ------
    ValueError
        Bad job counts; ``dask-jobqueue`` not installed (the ``slurm`` extra).
    """
    if (isinstance(minimum_jobs, bool) or int(minimum_jobs) != minimum_jobs or minimum_jobs < 0
            or int(maximum_jobs) != maximum_jobs or maximum_jobs < max(1, minimum_jobs)):
        raise ValueError(f"--slurm needs 0 <= MIN <= MAX, MAX >= 1 jobs, got "
                         f"{minimum_jobs}:{maximum_jobs}")
    try:
        import dask
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise ValueError("--slurm needs dask-jobqueue: pip install 'pga-casadi[slurm]'") from None
    cores = options.pop("cores", None) or dask.config.get("jobqueue.slurm.cores", None) or 1
    prologue = [f"export {k}={v}" for k, v in WORKER_ENV.items()]
    options.setdefault("job_script_prologue", [
        *(dask.config.get("jobqueue.slurm.job-script-prologue", None) or []), *prologue])
    options.setdefault("memory", dask.config.get("jobqueue.slurm.memory", None) or f"{2 * cores}GB")
    options.setdefault("worker_extra_args", [
        *(dask.config.get("jobqueue.slurm.worker-extra-args", None) or []), "--preload", PRELOAD])
    cluster = SLURMCluster(cores=cores, processes=cores, **options)
    cluster.adapt(minimum_jobs=int(minimum_jobs), maximum_jobs=int(maximum_jobs))
    return cluster
