"""Which springs make the Panda's task fastest? The stiffness as a decision variable.

    python examples/panda_stiffness_design.py [--N 40] [--scales 3 1.5 1 0.75]
        [--out results/panda_stiffness_design]

The task of ``examples/panda_stiffness_sweep.py`` (``ocp.panda.min_time_problem``: the elastic Panda's
SEA limits, minimum time, rest to rest), with the stiffness free: one K for joints 1-4 and one
for joints 5-7 (``stiffness_groups``), within the box the sweep spans, K scaled by 0.75 to 3
(750-3000 Nm/rad on joints 1-4, 225-900 Nm/rad on joints 5-7). The sweep's grid (K scaled on
both groups together) lies in that box, so the optimum's T is at most the grid's. The optimum
is then checked by re-solving the plain problem with K fixed at it (K folded into the code:
another path than K as a variable). Writes summary.md and summary.json under --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ocp import panda

GROUPS = [[0, 1, 2, 3], [4, 5, 6]]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--N", type=int, default=40)
    parser.add_argument("--scales", type=float, nargs="+", default=[3.0, 1.5, 1.0, 0.75])
    parser.add_argument("--out", default="results/panda_stiffness_design")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = panda.panda_robot()
    nominal = panda.K_COMPLIANT[[0, 4]]  # per group
    lo, hi = min(args.scales) * nominal, max(args.scales) * nominal
    problem = panda.min_time_problem(args.N, robot=robot, design=("stiffness",),
                                             stiffness_bounds=(lo, hi), stiffness_groups=GROUPS)
    best = problem.solve()
    K = best.design["stiffness"]
    report = {"N": args.N, "bounds": [lo.tolist(), hi.tolist()],
              "optimum": {"K": K.tolist(), "T": best.T, "iterations": best.iterations,
                          "solve_seconds": best.solve_seconds, "build_seconds": problem.build_seconds,
                          "worst_verify": best.verify(10)}}
    print(json.dumps(report["optimum"]), flush=True)
    fixed = panda.min_time_problem(args.N, robot=robot, sea=best.sea,
                                           compile=False).solve()
    report["fixed"] = {"T": fixed.T, "relative_difference": (fixed.T - best.T) / best.T}
    print(json.dumps(report["fixed"]), flush=True)
    grid = []
    for scale in args.scales:
        sea = panda.panda_sea(panda.K_COMPLIANT * scale)
        sol = panda.min_time_problem(args.N, robot=robot, sea=sea, compile=False).solve()
        grid.append({"scale": scale, "K": (nominal * scale).tolist(), "T": sol.T,
                     "T_vs_optimum": sol.T / best.T - 1})
        print(json.dumps(grid[-1]), flush=True)
    report["grid"] = grid
    (out / "summary.json").write_text(json.dumps(report, indent=2) + "\n")
    cmd = "python examples/panda_stiffness_design.py --N {} --scales {}".format(
        args.N, " ".join(map(str, args.scales)))
    lines = [f"Command: `{cmd}`", "",
             "| springs | K joints 1-4 / 5-7 [Nm/rad] | T [s] | T / T* - 1 |", "|---|---|---|---|",
             f"| optimal (K free in [{lo[0]:.0f}, {hi[0]:.0f}] / [{lo[1]:.0f}, {hi[1]:.0f}]) | "
             f"{K[0]:.1f} / {K[1]:.1f} | {best.T:.6f} | 0 |",
             f"| K fixed at the optimum | {K[0]:.1f} / {K[1]:.1f} | {fixed.T:.6f} | "
             f"{fixed.T / best.T - 1:.1e} |"]
    for r in grid:
        lines.append(f"| sweep, scale {r['scale']} | {r['K'][0]:.0f} / {r['K'][1]:.0f} | "
                     f"{r['T']:.6f} | {r['T_vs_optimum']:.2e} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if abs(fixed.T - best.T) > 1e-6 * best.T:
        raise SystemExit(f"re-solved with K fixed, T = {fixed.T} differs from {best.T}")
    if any(r["T"] < best.T * (1 - 1e-8) for r in grid):
        raise SystemExit("a grid stiffness is faster than the optimum (a local optimum)")
    print(f"wrote {out / 'summary.md'} and {out / 'summary.json'}")
    return report


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
