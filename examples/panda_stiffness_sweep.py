"""How soft may the Panda's springs be? Minimum time against the SEA stiffness.

    python examples/panda_stiffness_sweep.py [--N 40] [--scales 3 1.5 1 0.75 0.5]
        [--out results/panda_stiffness_sweep]

The task of ``examples/panda_min_time.py`` (``ocp.panda.min_time_problem``: SEA limits, no
acceleration or jerk limits) with K scaled by each factor (K = 1000/300 Nm/rad at scale 1;
the scales keep K in the SEA range 1e2-3e3 Nm/rad). For each: the minimum time, the
iterations, and how close each family of limits comes to binding (max |value| / limit on a
10x finer grid). The stage functions run in CasADi's virtual machine (``compile=False``:
every K is new code, and a compile takes longer than these solves). Writes sweep.md,
sweep.json and animation.html (the softest plan) under --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import ocp
from ocp import panda
from ocp.animation import write_animation
from ocp.sea import constraint_values


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument("--N", type=int, default=40)
    parser.add_argument("--scales", type=float, nargs="+", default=[3.0, 1.5, 1.0, 0.75, 0.5])
    parser.add_argument("--out", default="results/panda_stiffness_sweep")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = panda.panda_robot()
    rows, softest = [], None
    for scale in args.scales:
        sea = panda.panda_sea(panda.K_COMPLIANT * scale)
        row = {"scale": scale, "K": (panda.K_COMPLIANT * scale).tolist()}
        try:
            sol = panda.min_time_problem(args.N, robot=robot, sea=sea,
                                                 compile=False).solve()
            softest = sol
        except ocp.OCPFailed as exc:
            row.update(status=exc.status, message=str(exc))
            rows.append(row)
            print(json.dumps(row), flush=True)
            continue
        values = constraint_values(sol.on_intervals(10), sea)
        usage = {k: float(np.max(np.abs(values[k]) / hi)) for k, (lo, hi) in sol.limits.items()
                 if k != "q"}
        row.update(status=sol.status, T=sol.T, iterations=sol.iterations,
                   solve_seconds=sol.solve_seconds, usage=usage,
                   worst_verify=max(sol.verify(10).values()))
        rows.append(row)
        print(json.dumps(row), flush=True)
    (out / "sweep.json").write_text(json.dumps(rows, indent=2) + "\n")
    if softest is not None:
        t = np.linspace(0.0, softest.T, int(np.ceil(softest.T * 200)) + 1)
        write_animation(robot, t, softest.evaluate(t)["q"], out / "animation.html")
    keys = [k for k in ("dq", "ddq", "d3q", "u", "dtheta", "deflection")
            if any(k in r.get("usage", {}) for r in rows)]
    lines = [f"Command: `python examples/panda_stiffness_sweep.py --N {args.N} --scales "
             + " ".join(map(str, args.scales)) + "`", "",
             "| K scale | K joints 1-4 / 5-7 [Nm/rad] | status | T [s] | iterations | "
             + " | ".join(f"max {k} / limit" for k in keys) + " |",
             "|---|---|---|---|---|" + "---|" * len(keys)]
    for r in rows:
        K = r["K"]
        if "T" in r:
            use = " | ".join(f"{r['usage'].get(k, float('nan')):.2f}" for k in keys)
            lines.append(f"| {r['scale']} | {K[0]:.0f} / {K[4]:.0f} | {r['status']} | "
                         f"{r['T']:.4f} | {r['iterations']} | {use} |")
        else:
            lines.append(f"| {r['scale']} | {K[0]:.0f} / {K[4]:.0f} | {r['status']} | - | - | "
                         + " | ".join("-" for _ in keys) + " |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'sweep.md'}, {out / 'sweep.json'} and {out / 'animation.html'}")
    return rows


if __name__ == "__main__":
    main()
