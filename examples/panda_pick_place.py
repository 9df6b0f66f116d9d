"""Pick and place over a table with the elastic Panda, in minimum time.

    python examples/panda_pick_place.py [--N 60] [--out results/panda_pick_place]

The Panda of ``ocp.panda`` with its compliant drives carries a 1 kg object at its tool centre point
(``panda_hand_tcp``) from a pick pose to a place pose on a table. The task, written with
``ocp.Problem`` (``ocp.panda.pick_place_problem``):

* the tool points down at both poses, 6 cm above the table top (joint positions by the
  problem's inverse kinematics);
* the tool stays at least 5 cm above the table along the whole path (a path constraint on the
  frame's position);
* it passes over the place pose, 20 cm above the table, at 80 % of the motion (a via-point on
  the frame);
* the tool's linear speed is at most 1.0 m/s (a path constraint on the frame's velocity);
* the joint and actuator limits of the elastic Panda, minimum time.

The solve keeps every path constraint on the continuous motion (``Problem.solve`` refines where
a check on a 20x finer grid finds a violation); the example checks the tool's height and speed
independently with Pinocchio's forward kinematics on that grid, prints which limits are active
where, and writes path.png (the tool's path and speed), animation.html (with the table),
solution.npz/json and check.json under --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import ocp
from ocp import panda
from ocp.animation import write_animation
from ocp.pinocchio_check import frame_values
from ocp.solution import write_results

TASK = panda.PICK_PLACE
FRAME = TASK["frame"]
TABLE_TOP, CLEARANCE, SPEED_LIMIT = TASK["table_top"], TASK["clearance"], TASK["speed_limit"]
PICK = np.array([*TASK["pick"], TABLE_TOP + TASK["pose_height"]])
PLACE = np.array([*TASK["place"], TABLE_TOP + TASK["pose_height"]])


def tool_by_pinocchio(solution: ocp.Solution, samples: int = 20) -> dict:
    """The tool's position and speed along the plan by Pinocchio (independent of the
    planner's kinematics), on a grid ``samples`` times finer."""
    tool = frame_values(solution, FRAME, samples)
    return {"t": tool["t"], "position": tool["position"],
            "speed": np.linalg.norm(tool["velocity"], axis=1)}


def plot_tool(tool: dict, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = tool["position"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    axes[0].plot(p[:, 0], p[:, 1])
    axes[0].plot(*PICK[:2], "go", label="pick")
    axes[0].plot(*PLACE[:2], "rs", label="place")
    axes[0].set(xlabel="x [m]", ylabel="y [m]", title="tool path, top view")
    axes[1].plot(tool["t"], p[:, 2], label="tool height")
    axes[1].axhline(TABLE_TOP + CLEARANCE, color="r", ls="--", lw=0.8, label="5 cm above table")
    axes[1].axhline(TABLE_TOP, color="k", lw=1.5, label="table")
    axes[1].set(xlabel="t [s]", ylabel="z [m]", title="height")
    axes[2].plot(tool["t"], tool["speed"], label="tool speed (Pinocchio)")
    axes[2].axhline(SPEED_LIMIT, color="r", ls="--", lw=0.8, label="limit")
    axes[2].set(xlabel="t [s]", ylabel="[m/s]", title="linear speed")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "path.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, default=60)
    parser.add_argument("--out", type=Path, default=Path("results/panda_pick_place"))
    args = parser.parse_args(argv)

    problem = panda.pick_place_problem(args.N)
    solution = problem.solve()
    print(f"minimum time T = {solution.T:.4f} s ({solution.iterations} iterations, "
          f"{solution.refinements} refinements, {solution.solve_seconds:.1f} s)")
    tool = tool_by_pinocchio(solution)
    height = float(tool["position"][:, 2].min() - TABLE_TOP)
    speed = float(tool["speed"].max())
    print(f"Pinocchio on a 20x finer grid: lowest tool height {100 * height:.2f} cm above the "
          f"table (>= {100 * CLEARANCE:.0f} cm), top speed {speed:.4f} m/s (<= {SPEED_LIMIT})")
    report = solution.verify(20, relative=True)
    name = max(report, key=report.get)
    print(f"verify(samples=20): worst relative violation {report[name]:.2e} ({name})")
    print("active limits (>= 99 % used), per limit: joints, spans, time in all:")
    spans = {}
    for row in solution.active_limits(0.99, samples=20):
        entry = spans.setdefault(row["limit"], {"joints": set(), "spans": 0, "time": 0.0})
        entry["joints"].add(row["joint"].replace("panda_joint", ""))
        entry["spans"] += 1
        entry["time"] += row["end"] - row["start"]
    on = tool["speed"] >= 0.99 * SPEED_LIMIT
    if on.any():
        spans["tool speed"] = {"joints": set(), "spans": int(np.sum(np.diff(on.astype(int)) == 1)
                                                             + on[0]),
                               "time": float(np.sum(on) / on.size * solution.T)}
    for name, entry in spans.items():
        joints = ",".join(sorted(entry["joints"])) or "-"
        print(f"  {name:>13}: joints {joints:<14} {entry['spans']:3d} spans, {entry['time']:.3f} s")
    args.out.mkdir(parents=True, exist_ok=True)
    plots = [plot_tool(tool, args.out)]
    table = ((1.2, 1.6, 0.02), (0.5, 0.0, TABLE_TOP - 0.011))
    plots.append(write_animation(solution.robot, solution.t, solution.q,
                                 args.out / "animation.html", boxes=[table]))
    check = {"T": solution.T, "lowest_tool_height_m": height, "top_tool_speed_m_s": speed,
             "verify_relative": report, "refinements": solution.refinements}
    write_results(solution, args.out, check, plots)
    return json.loads(json.dumps(check))


if __name__ == "__main__":
    main()
