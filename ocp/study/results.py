"""A study's results: one table row per task, summary figures, and the status of a directory.

``<output>/results.csv`` has one row per task of the study (pandas reads it with
``pandas.read_csv``): the grid parameters, ``status``, ``success``, ``reason``, ``T`` [s],
``objective``, ``iterations``, ``solve_seconds`` (IPOPT), ``build_seconds`` (the NLP),
``model_seconds`` (robot and inverse dynamics, 0 when the worker had them cached),
``task_seconds`` (all of it, in the worker), ``worst_violation`` (largest ``Solution.verify``
entry in units of its limit) and its name, ``active_limits`` (';'-separated), ``usage_<limit>``
(largest use of each limit, 1 = on the bound), ``compiled`` (this task ran the compiler),
start and goal (JSON lists). Tasks without a result have status ``not_run``. The table grows
while a study runs: it is rewritten (atomically) as each row arrives. Where ``pyarrow`` is
installed (the ``parquet`` extra) ``results.parquet`` holds the same table.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from .storage import atomic_write, read_lost, task_dir

FIRST = ["id", "point", "task"]
RESULT = ["status", "success", "T", "objective", "iterations", "solve_seconds", "build_seconds",
          "model_seconds", "task_seconds", "worst_violation", "worst_violation_name",
          "active_limits"]
LAST = ["reason", "q_start", "q_goal", "worker"]
# Columns of study directories written before the durations were named ``*_seconds``: read
# under their current names, so an old directory resumes and reports like a new one.
RENAMED = {"solve_time_s": "solve_seconds", "build_time_s": "build_seconds",
           "model_time_s": "model_seconds", "task_time_s": "task_seconds",
           "timeout_s": "timeout_seconds"}


def current_names(row: dict) -> dict:
    """``row`` with the columns of :data:`RENAMED` under their current names."""
    return {RENAMED.get(key, key): value for key, value in row.items()}


def rows(tasks: list, output: Path) -> list[dict]:
    """One row per task: the written row, or ``status = "not_run"``."""
    out = []
    for task in tasks:
        path = task_dir(output, task["id"]) / "row.json"
        if path.exists():
            row = current_names(json.loads(path.read_text()))
        else:
            row = {"id": task["id"], "point": task["point"], "task": task["task"],
                   **task["grid"], "q_start": task["q_start"], "q_goal": task["q_goal"],
                   "status": "not_run", "success": False, "reason": "no result yet"}
        row.pop("details", None)
        out.append(row)
    return out


def _cell(value):
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return value


def write_table(tasks: list, output: Path, table: list | None = None) -> list[Path]:
    """Write ``results.csv`` (and ``results.parquet`` with pyarrow) of ``table`` (default the
    rows on disk, :func:`rows`); returns the paths."""
    table = rows(tasks, output) if table is None else table
    grid = list(tasks[0]["grid"]) if tasks else []
    usage = sorted({k for r in table for k in r if k.startswith("usage_")})
    columns = FIRST + grid + RESULT + usage + LAST
    extra = sorted({k for r in table for k in r} - set(columns))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns + extra, lineterminator="\n")
    writer.writeheader()
    for r in table:
        writer.writerow({k: _cell(v) for k, v in r.items()})
    path = output / "results.csv"
    atomic_write(path, buffer.getvalue().encode())
    return [path, *_write_parquet(table, columns + extra, output)]


def _write_parquet(table: list, columns: list, output: Path) -> list[Path]:
    """``results.parquet`` (lists as JSON text, as in the CSV), if pyarrow is installed."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return []
    data = {c: [_parquet_cell(r.get(c)) for r in table] for c in columns}
    for c, values in data.items():  # one type per column: text where the rows differ
        kinds = {type(v) for v in values if v is not None}
        if len(kinds) > 1 and not kinds <= {int, float}:
            data[c] = [None if v is None else str(v) for v in values]
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(data), sink)
    path = output / "results.parquet"
    atomic_write(path, sink.getvalue().to_pybytes())
    return [path]


def _parquet_cell(value):
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def read_table(path: str | Path) -> list[dict]:
    """``results.csv`` as a list of dicts with numbers parsed (``pandas.read_csv`` works
    too)."""
    with open(path, newline="") as f:
        out = []
        for r in csv.DictReader(f):
            for k, v in r.items():
                if v == "":
                    r[k] = None
                elif v in ("True", "False"):
                    r[k] = v == "True"
                else:
                    try:
                        r[k] = json.loads(v) if v[0] in "[{" else float(v)
                    except ValueError:
                        pass
            out.append(current_names(r))
        return out


def status(directory: str | Path) -> dict:
    """What a study directory holds: counts ``total``, ``succeeded``, ``failed`` (by status),
    ``not_run`` (tasks without a row, lost ones included), the first reason of each failure
    status, and the tasks by id: ``failed_tasks`` (id -> status and reason), ``lost_tasks``
    (id -> why its worker was lost; no row: the next run solves it) and ``not_run_tasks``
    (ids of the other tasks without a row: never run, or in flight when the client stopped)."""
    directory = Path(directory)
    path = directory / "tasks.json"
    if not directory.is_dir():
        raise ValueError(f"'{directory}' is not a directory")
    if not path.exists():
        raise ValueError(f"'{directory}' is not a study directory (no tasks.json)")
    table = rows(json.loads(path.read_text()), directory)
    lost = read_lost(directory)
    failed, reasons, failed_tasks, lost_tasks, not_run = {}, {}, {}, {}, []
    for r in table:
        if r["status"] == "not_run":
            if r["id"] in lost:
                lost_tasks[r["id"]] = lost[r["id"]]
            else:
                not_run.append(r["id"])
        elif not r["success"]:
            failed[r["status"]] = failed.get(r["status"], 0) + 1
            reasons.setdefault(r["status"], r.get("reason", ""))
            failed_tasks[r["id"]] = f"{r['status']}: {r.get('reason', '')}"
    return {"total": len(table), "succeeded": sum(bool(r["success"]) for r in table),
            "failed": failed, "not_run": sum(r["status"] == "not_run" for r in table),
            "reasons": reasons, "failed_tasks": failed_tasks, "lost_tasks": lost_tasks,
            "not_run_tasks": not_run}


def _label(key: str, value) -> str:
    if isinstance(value, list):
        return f"{key}=[{', '.join(f'{v:g}' for v in value)}]"
    return f"{key}={value:g}"


def write_plots(study, output: Path) -> list[Path]:
    """``minimum_time.png`` and ``active_limits.png`` (see docs/sweeps.md); returns paths.

    The first ``[grid]`` parameter is the x axis; every combination of the others is one
    curve. Left: the median T of the tasks solved at that grid point, with the 25-75 %
    range; right: T divided by the same task's T at the first x value of the curve (paired,
    so the spread between tasks cancels), median and largest over the tasks. The second figure has
    the share of tasks in which each limit is active, and the share that failed, per grid
    point.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = study.tasks()
    table = {r["id"]: r for r in rows(tasks, output)}
    points = study.points()
    keys = list(study.grid)
    x_key, others = (keys[0], keys[1:]) if keys else (None, [])
    xs = study.grid[x_key] if x_key else [None]
    numeric = x_key is not None and all(isinstance(v, float) for v in xs)
    x_of = (lambda v: v) if numeric else (lambda v: xs.index(v) if x_key else 0)
    n_pairs = max(t["task"] for t in tasks) + 1

    def T(point_index):
        return np.array([table[t["id"]]["T"] if table[t["id"]]["success"] else np.nan
                         for t in tasks if t["point"] == point_index])

    series = {}
    for p, point in enumerate(points):
        label = ", ".join(_label(k, point[k]) for k in others) or study.name
        series.setdefault(label, []).append((point[x_key] if x_key else None, p))
    fig, (ax, ax_ratio) = plt.subplots(1, 2, figsize=(11, 4))
    ratios = []
    for label, entries in series.items():
        x = [x_of(v) for v, _ in entries]
        times = [T(p) for _, p in entries]
        ref = times[0]
        med = [np.nanmedian(t) if np.any(np.isfinite(t)) else np.nan for t in times]
        q25 = [np.nanpercentile(t, 25) if np.any(np.isfinite(t)) else np.nan for t in times]
        q75 = [np.nanpercentile(t, 75) if np.any(np.isfinite(t)) else np.nan for t in times]
        line = ax.plot(x, med, "o-", label=label)[0]
        ax.fill_between(x, q25, q75, color=line.get_color(), alpha=0.2)
        finite = [t / ref for t in times]
        finite = [r[np.isfinite(r)] for r in finite]
        ax_ratio.plot(x, [np.median(r) if r.size else np.nan for r in finite], "o-",
                      color=line.get_color(), label=f"{label}, median")
        ax_ratio.plot(x, [np.max(r) if r.size else np.nan for r in finite], "v--",
                      color=line.get_color(), label=f"{label}, slowest task")
        ratios.extend(float(v) for r in finite for v in r)
    for a in (ax, ax_ratio):
        a.set_xlabel(x_key or "")
        a.grid(alpha=0.3)
        if not numeric and x_key:
            a.set_xticks(range(len(xs)), [_label(x_key, v).split("=", 1)[1] for v in xs])
    ax.set_ylabel(f"minimum T [s] (median of {n_pairs} tasks, 25-75 %)")
    ax_ratio.set_ylabel("T / T of the same task at the first value")
    ax_ratio.ticklabel_format(axis="y", useOffset=False)
    # at least +-0.5 %: differences of 1e-9 (solver tolerance) must not fill the axis
    ax_ratio.set_ylim(min([0.995, *ratios]) - 0.002, max([1.005, *ratios]) + 0.002)
    ax_ratio.legend(fontsize=7)
    ax.legend(fontsize=8)
    fig.suptitle(f"{study.name}: duration against {x_key}")
    fig.tight_layout()
    paths = [output / "minimum_time.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)

    limits = sorted({k[len("usage_"):] for r in table.values() for k in r
                     if k.startswith("usage_")})
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(points) + 2), 4))
    width = 0.8 / (len(limits) + 1)
    for i, name in enumerate(limits + ["failed"]):
        share = []
        for p in range(len(points)):
            rs = [table[t["id"]] for t in tasks if t["point"] == p]
            if name == "failed":
                share.append(np.mean([r["status"] != "not_run" and not r["success"] for r in rs]))
            else:
                share.append(np.mean([name in (r.get("active_limits") or "").split(";")
                                      for r in rs if r["success"]] or [np.nan]))
        ax.bar(np.arange(len(points)) + i * width, share, width, label=name)
    ax.set_xticks(np.arange(len(points)) + 0.4 - width / 2,
                  ["\n".join(_label(k, pt[k]) for k in keys) for pt in points], fontsize=7)
    ax.set_ylabel("share of tasks")
    ax.set_ylim(0, 1.3)  # room for the legend above the bars
    ax.legend(fontsize=8, ncol=len(limits) + 1, loc="upper center")
    ax.set_title(f"{study.name}: limits active in the solved tasks, and failures")
    fig.tight_layout()
    paths.append(output / "active_limits.png")
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    return paths


def summary(study, output: Path) -> str:
    """A Markdown table per grid point: tasks solved and failed, median T and its 25-75 %
    range, the median over tasks of T / T of the same task at the first value of the first
    grid parameter (other parameters equal), the largest ``worst_violation`` of the solved
    tasks (units of the limit, and its name), and the share of solved tasks in which each
    limit is active."""
    tasks = study.tasks()
    table = {r["id"]: r for r in rows(tasks, output)}
    points, keys = study.points(), list(study.grid)
    limits = sorted({k[len("usage_"):] for r in table.values() for k in r
                     if k.startswith("usage_")})
    by_point = [[table[t["id"]] for t in tasks if t["point"] == p] for p in range(len(points))]

    def reference(p):  # the grid point with the first value of the first parameter
        if not keys:
            return p
        target = {**points[p], keys[0]: study.grid[keys[0]][0]}
        return points.index(target)

    lines = ["| " + " | ".join(keys + ["solved", "failed", "median T [s] (25-75 %)",
                                       f"T / T at {keys[0] if keys else '-'}="
                                       f"{study.grid[keys[0]][0] if keys else ''}",
                                       "worst violation (max)"]
                               + [f"{k} active" for k in limits]) + " |",
             "|" + "---|" * (len(keys) + 5 + len(limits))]
    for p, point in enumerate(points):
        rs, ref = by_point[p], by_point[reference(p)]
        T = np.array([r["T"] if r["success"] else np.nan for r in rs])
        T_ref = np.array([r["T"] if r["success"] else np.nan for r in ref])
        solved = int(np.sum(np.isfinite(T)))
        failed = sum(r["status"] != "not_run" and not r["success"] for r in rs)
        ok = np.isfinite(T)
        ratio = T / T_ref
        cells = [_label(k, point[k]).split("=", 1)[1] for k in keys]
        cells += [str(solved), str(failed)]
        if solved:
            q25, q50, q75 = np.percentile(T[ok], [25, 50, 75])
            cells.append(f"{q50:.4f} ({q25:.4f}-{q75:.4f})")
        else:
            cells.append("-")
        cells.append(f"{np.nanmedian(ratio):.4f}" if np.any(np.isfinite(ratio)) else "-")
        worst = [(r["worst_violation"], r["worst_violation_name"]) for r in rs if r["success"]]
        cells.append(f"{max(worst)[0]:.2g} ({max(worst)[1]})" if worst else "-")
        for name in limits:
            share = [name in (r.get("active_limits") or "").split(";") for r in rs if r["success"]]
            cells.append(f"{np.mean(share):.0%}" if share else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
