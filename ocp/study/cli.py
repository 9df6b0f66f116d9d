"""``pga-casadi study``: check or run a study file, or report on a study directory.

::

    pga-casadi study check STUDY.toml
    pga-casadi study run STUDY.toml [--out DIR] [--retry-failed] [--no-progress]
        [--workers N [--dashboard HOST:PORT | --no-dashboard]
         | --scheduler tcp://HOST:8786 | --scheduler-file FILE | --slurm MIN:MAX]
        [--connect-timeout SECONDS]
    pga-casadi study status DIR

``run`` exits 0 when every task has a result (failed tasks are results), 1 when tasks were
lost with their worker (run again to solve them), 2 for a bad study file, bad arguments or a
scheduler that does not answer; nothing is sent to the cluster before the whole study is
checked.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .cluster import CONNECT_TIMEOUT, DASHBOARD


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pga-casadi study",
                     description="Planning studies of elastic-joint robots on Dask.")
    commands = parser.add_subparsers(dest="command", required=True,
                                     metavar="{check,run,status}")
    check = commands.add_parser("check", help="check a study file and count its tasks")
    check.add_argument("study", help="study file (TOML)")
    run = commands.add_parser("run", help="solve every task of a study not yet done")
    run.add_argument("study", help="study file (TOML)")
    run.add_argument("--out", default=None, help="output directory (default: the study's output)")
    run.add_argument("--retry-failed", action="store_true",
                     help="solve the tasks whose row is a failure again (and only those)")
    where = run.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="worker processes of the local cluster (default: one per core)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running Dask scheduler, e.g. tcp://10.0.0.1:8786")
    where.add_argument("--scheduler-file", default=None, metavar="FILE",
                       help="the scheduler file of a running scheduler (dask scheduler "
                            "--scheduler-file FILE)")
    where.add_argument("--slurm", default=None, metavar="MIN:MAX",
                       help="a SLURM batch cluster of MIN to MAX jobs, scaled to the work "
                            "(dask-jobqueue; job settings from the Dask config jobqueue.slurm)")
    run.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT, metavar="SECONDS",
                     help=f"how long to wait for the scheduler (default {CONNECT_TIMEOUT:g} s)")
    run.add_argument("--dashboard", default=DASHBOARD, metavar="HOST:PORT",
                     help=f"the local cluster's dashboard, when bokeh is installed (default "
                          f"{DASHBOARD})")
    run.add_argument("--no-dashboard", dest="dashboard", action="store_const", const=None)
    run.add_argument("--no-progress", dest="progress", action="store_false")
    status = commands.add_parser("status", help="tasks done, failed, lost and not run in DIR")
    status.add_argument("directory")
    return parser


def _status(directory: str) -> int:
    from .results import status

    s = status(directory)
    failed = sum(s["failed"].values())
    lost = len(s["lost_tasks"])
    print(f"{s['total']} tasks: {s['succeeded']} succeeded, {failed} failed, {lost} lost, "
          f"{s['not_run'] - lost} not run")
    for name, count in sorted(s["failed"].items()):
        print(f"  {count} x {name}: e.g. {s['reasons'][name]}")
    for title, tasks in (("failed (study run --retry-failed solves them again)", s["failed_tasks"]),
                         ("lost with their worker (study run solves them)", s["lost_tasks"])):
        if tasks:
            print(f"{title}:")
            for task_id, reason in tasks.items():
                print(f"  {task_id}  {' '.join(reason.split())}")
    if s["not_run_tasks"]:
        print("not run:")
        for task_id in s["not_run_tasks"]:
            print(f"  {task_id}")
    return 0


def _check(path: str) -> int:
    from .definition import Study

    study = Study.from_toml(path)
    study.validate()
    tasks = study.tasks()
    points = len(study.points())
    print(f"{study.name}: {points} grid points x {len(tasks) // points} tasks = "
          f"{len(tasks)} tasks; the definition is valid")
    return 0


def _slurm_jobs(value: str) -> tuple[int, int]:
    try:
        low, high = (int(v) for v in value.split(":"))
    except ValueError:
        raise ValueError(f"--slurm must be MIN:MAX jobs, e.g. 0:20, got {value!r}") from None
    return low, high


def _run(args) -> int:
    from .cluster import check_address, connect, slurm_cluster
    from .definition import Study

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler is not None:
        check_address(args.scheduler)  # a typo fails before the study is loaded
    if args.slurm is not None:
        _slurm_jobs(args.slurm)
        import shutil

        if shutil.which("sbatch") is None:  # else the jobs fail and the run waits for ever
            raise ValueError("--slurm: no sbatch on PATH; run it on a SLURM login node")
    study = Study.from_toml(args.study)
    out = args.out if args.out is not None else study.output
    from pathlib import Path

    if Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"--out '{out}' is a file, not a directory")
    study.validate()  # before any cluster is started or reached
    client = cluster = None
    if args.slurm is not None:
        cluster = slurm_cluster(*_slurm_jobs(args.slurm))
        from distributed import Client

        client = Client(cluster)
    elif args.scheduler is not None or args.scheduler_file is not None:
        client = connect(args.scheduler, args.scheduler_file, args.connect_timeout)
    if client is not None and client.dashboard_link:
        print(f"dashboard: {client.dashboard_link}", file=sys.stderr)
    try:
        report = study.run(client=client, workers=args.workers, directory=out,
                           progress=args.progress, retry_failed=args.retry_failed,
                           dashboard=args.dashboard)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    print(report)
    for path in report.files:
        print(f"wrote {path}")
    return 0 if report.complete else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pga-casadi study``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command == "status":
            return _status(args.directory)
        return _check(args.study) if args.command == "check" else _run(args)
    except ValueError as exc:
        print(f"pga-casadi study: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        return int(exc.code or 0)


if __name__ == "__main__":
    sys.exit(main())
