"""Stiffness design of the elastic Panda as a study: 3 stiffness scales x 2 payloads x 20
random reachable tasks, on a local Dask cluster or on any Dask cluster.

    python examples/panda_stiffness_study.py [--study examples/panda_stiffness_study.toml]
        [--workers 2 | --scheduler tcp://HOST:8786] [--count 20] [--out DIR]

``--count`` overrides the number of tasks (a smaller study for a quick look; its output
directory gets the count appended unless ``--out`` is given). Rerunning skips the tasks that
are done. Writes results.csv, summary.md, minimum_time.png and active_limits.png into the
output directory and prints summary.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ocp.study import Study
from ocp.study.definition import read_toml

HERE = Path(__file__).resolve().parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default=str(HERE / "panda_stiffness_study.toml"))
    parser.add_argument("--count", type=int, default=None, help="tasks per grid point")
    parser.add_argument("--out", default=None)
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None)
    where.add_argument("--scheduler", default=None)
    args = parser.parse_args(argv)
    definition = read_toml(args.study)
    output = Path(args.out or definition["output"])
    if args.count is not None:
        definition["tasks"]["count"] = args.count
        if args.out is None:
            output = output.with_name(f"{output.name}_{args.count}")
    study = Study(definition, base_dir=Path(args.study).resolve().parent)
    client = None
    if args.scheduler:
        from distributed import Client

        client = Client(args.scheduler)
    try:
        report = study.run(client=client, workers=args.workers, directory=output)
    finally:
        if client is not None:
            client.close()
    print(report)
    print(f"generator: {study.generator_report}")
    print((output / "summary.md").read_text())
    for path in report.files:
        print(f"wrote {path}")
    return report


if __name__ == "__main__":
    main()
