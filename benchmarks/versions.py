"""The kinematics-bound rows of :mod:`benchmarks.ocp` on this version and on an earlier one,
in alternating processes.

    python -m benchmarks.versions --old <commit> [--rounds 3] [--N 100]

Ratios to a baseline drift with the machine (the same code's IPOPT solve of the
kinematics-bound task took 1.1 s on one day and 2.4 s on another, its Opti baseline 8.2 and
8.5 s). This compares two versions of the planner directly: ``git worktree`` checks out
``--old`` in a temporary directory, and each round runs one process per version (old, then
this one), each of which builds the task (``ocp.panda.kinematics_bound_problem``, or
``ocp.franka.panda_point_to_point`` in versions before it) with a filled cache and times one
solve per row (IPOPT from the linear and the ruckig guess, fatrop from the linear guess). Both
versions compile at their full flags (``$PGA_CASADI_QUICK_BUILD=0``).

Writes benchmarks/results/versions.md and .json: the median solve time per row and version,
their ratio, the iterations and T.
"""

from __future__ import annotations

if not __package__:  # as a script, benchmarks/ would come first on sys.path (benchmarks/ocp.py shadows ocp)
    raise SystemExit("run it from the repository root as a module: python -m benchmarks.versions")

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
ROWS = (("ipopt", "linear"), ("ipopt", "ruckig"), ("fatrop", "linear"))

CHILD = """
import json, sys, time, warnings
warnings.filterwarnings("ignore")
try:
    from ocp.panda import kinematics_bound_problem as make
except ImportError:
    from ocp.franka import panda_point_to_point as make
N, rows = int(sys.argv[1]), json.loads(sys.argv[2])
out = {}
for solver, guess in rows:
    problem = make(N, solver=solver)
    problem.build() if hasattr(problem, "build") else problem._build()
    t0 = time.perf_counter()
    solution = problem.solve(guess)
    out[solver + " " + guess] = [time.perf_counter() - t0, int(solution.iterations),
                                 float(solution.T)]
print(json.dumps(out))
"""


def run_version(path: Path, N: int) -> dict:
    """One process on the checkout at ``path``: {row: [solve s, iterations, T]}."""
    env = dict(os.environ, PYTHONPATH=str(path), PGA_CASADI_QUICK_BUILD="0")
    run = subprocess.run([sys.executable, "-c", CHILD, str(N), json.dumps(ROWS)], env=env,
                         cwd=tempfile.gettempdir(), capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise RuntimeError(f"the version at {path} failed:\n{run.stderr[-2000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", required=True, help="the earlier commit")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--N", type=int, default=100)
    args = parser.parse_args(argv)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    old_dir = Path(tempfile.mkdtemp(prefix="pga-casadi-old-")) / "tree"
    subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old_dir), args.old], cwd=ROOT,
                   check=True)
    load_start = os.getloadavg()[0]
    runs = {"old": [], "new": []}
    try:
        for _ in range(args.rounds):
            runs["old"].append(run_version(old_dir, args.N))
            runs["new"].append(run_version(ROOT, args.N))
            print(json.dumps({"old": runs["old"][-1], "new": runs["new"][-1]}), flush=True)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(old_dir)], cwd=ROOT,
                       check=False)
    rows = []
    for solver, guess in ROWS:
        key = f"{solver} {guess}"
        times = {v: [r[key][0] for r in runs[v]] for v in runs}
        median = {v: statistics.median(times[v]) for v in times}
        rows.append({"row": key, "old_seconds": times["old"], "new_seconds": times["new"],
                     "old_median": median["old"], "new_median": median["new"],
                     "ratio": median["new"] / median["old"],
                     "old_iterations": runs["old"][0][key][1],
                     "new_iterations": runs["new"][0][key][1],
                     "old_T": runs["old"][0][key][2], "new_T": runs["new"][0][key][2]})
    result = {"old": args.old, "new": head, "N": args.N, "rounds": args.rounds,
              "load_average_start": load_start, "load_average_end": os.getloadavg()[0],
              "date": time.strftime("%Y-%m-%d"), "rows": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "versions.json").write_text(json.dumps(result, indent=1))
    lines = [f"# The kinematics-bound task, {args.old} against {head}",
             "",
             f"Command: `python -m benchmarks.versions --old {args.old} --rounds {args.rounds} "
             f"--N {args.N}`",
             "",
             f"N = {args.N}, {args.rounds} rounds of one process per version, alternating (load "
             f"average {load_start:.1f} at the start, {result['load_average_end']:.1f} at the "
             "end). Solve: median of the rounds (range).",
             "",
             "| row | old solve s | new solve s | new / old | iterations old, new | T old [s] | "
             "T new [s] |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['row']} | {r['old_median']:.2f} ({min(r['old_seconds']):.2f}-"
                     f"{max(r['old_seconds']):.2f}) | {r['new_median']:.2f} "
                     f"({min(r['new_seconds']):.2f}-{max(r['new_seconds']):.2f}) | "
                     f"{r['ratio']:.2f}x | {r['old_iterations']}, {r['new_iterations']} | "
                     f"{r['old_T']:.7f} | {r['new_T']:.7f} |")
    (RESULTS / "versions.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
