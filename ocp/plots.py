"""Matplotlib figures of a plan: link and motor angles, motor torque, deflection, motor velocity.

Every curve is drawn from the exact polynomial state between the nodes (``samples + 1`` points
per interval, ends included), so the jumps of u at the nodes and any overshoot between them are visible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .solution import Solution


def _new_figure(width: float, height: float):
    """A figure of its own, through matplotlib's object interface: no pyplot, so neither the
    user's backend nor pyplot's figure list changes (``savefig`` renders the file with Agg)."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height))


def _figure(n: int, title: str):
    cols = 2 if n > 3 else 1
    rows = int(np.ceil(n / cols))
    fig = _new_figure(10 if cols == 2 else 6, 1.9 * rows + 0.8)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    fig.suptitle(title)
    axes = axes.ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def _layout(fig, top: float, bottom: float = 0.5, left: float = 0.75, hspace: float = 0.45) -> None:
    """Fixed margins in inches (``tight_layout`` would draw the figure once more to measure
    it: 40 % of the time of these figures)."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - 0.2 / width, bottom=bottom / height,
                        top=1 - top / height, hspace=hspace, wspace=0.2)


def _limit_lines(ax, limits, key, j, scale=1.0):
    if limits is not None and key in limits:
        lo, hi = limits[key]
        for v in (lo[j], hi[j]):
            if np.isfinite(v):
                ax.axhline(v * scale, color="r", lw=0.8, ls="--")


#: the figures of :func:`plot_solution`, in the order drawn
SOLUTION_FIGURES = ("q_theta", "motor_torque", "deflection", "motor_velocity")


def plot_solution(solution: Solution, directory, samples: int = 10, prefix: str = "",
                  title: str | None = None, figures=None) -> list:
    """Write ``q_theta.png``, ``motor_torque.png``, ``deflection.png`` and
    ``motor_velocity.png`` (with ``prefix``), or only the ``figures`` named (of
    :data:`SOLUTION_FIGURES`), to ``directory`` (created if missing); returns their paths."""
    figures = SOLUTION_FIGURES if figures is None else tuple(figures)
    unknown = sorted(set(figures) - set(SOLUTION_FIGURES))
    if unknown:
        raise ValueError(f"figures: no figure named {', '.join(unknown)}; plot_solution draws "
                         f"{', '.join(SOLUTION_FIGURES)}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    v = solution.on_intervals(samples)
    t, names, lim = v["t"], solution.robot.joint_names, solution.limits
    title = title or f"{solution.robot.name}: T = {solution.T:.4f} s, N = {solution.N}"
    paths = []
    panels = [
        ("q_theta.png", "link q (solid) and motor theta (dashed) [rad]",
         lambda j: [(v["q"][:, j], "-", "q"), (v["theta"][:, j], "--", "theta")], "q", 1.0),
        ("motor_torque.png", "motor torque u [Nm] and its limits",
         lambda j: [(v["u"][:, j], "-", "u")], "u", 1.0),
        ("deflection.png", "spring deflection theta - q [mrad]",
         lambda j: [(1e3 * (v["theta"][:, j] - v["q"][:, j]), "-", "deflection")],
         "deflection", 1e3),
        ("motor_velocity.png", "motor velocity theta' [rad/s] and its limits",
         lambda j: [(v["dtheta"][:, j], "-", "dtheta")], "dtheta", 1.0),
    ]
    for fname, ylabel, curves, key, scale in panels:
        if fname[:-len(".png")] not in figures:
            continue
        fig, axes = _figure(solution.n, f"{title}\n{ylabel}")
        for j, ax in enumerate(axes):
            for y, style, label in curves(j):
                ax.plot(t, y, style, lw=1.2, label=label)
            if key != "q":
                _limit_lines(ax, lim, key, j, scale)
            if key == "deflection" and "spring_torque" in lim:
                ax.axhline(1e3 * lim["spring_torque"][1][j] / solution.sea.stiffness[j],
                           color="r", lw=0.8, ls="--")
                ax.axhline(-1e3 * lim["spring_torque"][1][j] / solution.sea.stiffness[j],
                           color="r", lw=0.8, ls="--")
            ax.set_title(names[j], fontsize=9, y=1.0)
            ax.grid(alpha=0.3)
        for ax in axes[-2:]:
            ax.set_xlabel("t [s]")
        _layout(fig, top=0.75)
        path = directory / f"{prefix}{fname}"
        fig.savefig(path, dpi=110)
        paths.append(path)
    return paths


LIMIT_LABELS = {"q": "joint range |q - centre| / half range", "dq": "link velocity |q'|",
                "ddq": "link acceleration |q''|", "d3q": "link jerk |q'''|",
                "u": "motor torque |u|", "dtheta": "motor velocity |theta'|",
                "spring_torque": "spring torque |tau|", "deflection": "deflection |theta - q|"}


def plot_active_limits(solution: Solution, directory, threshold: float = 0.99,
                       samples: int = 10, name: str = "active_limits.png",
                       title: str | None = None) -> Path:
    """One panel per limit: the usage (value / limit, :meth:`Solution.limit_usage`) of every
    joint over time, the spans at or above ``threshold`` shaded, written to ``directory/name``.
    Returns the path."""
    t, usage = solution.limit_usage(samples)
    names = list(usage)
    fig = _new_figure(9, 1.7 * len(names) + 0.8)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)
    fig.suptitle(title or f"{solution.robot.name}: limit usage, shaded where >= {threshold:g}")
    for ax, key in zip(axes[:, 0], names):
        for j in range(solution.n):
            line, = ax.plot(t, usage[key][:, j], lw=1.0, label=solution.robot.joint_names[j])
            on = np.nan_to_num(usage[key][:, j]) >= threshold
            ax.fill_between(t, 0, 1.05, where=on, color=line.get_color(), alpha=0.25, lw=0)
        ax.axhline(1.0, color="r", lw=0.8, ls="--")
        ax.set_ylim(0, 1.1)
        ax.set_ylabel("usage", fontsize=8)
        ax.set_title(LIMIT_LABELS.get(key, key), fontsize=9, y=1.0)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=min(solution.n, 7), loc="lower center")
    axes[-1, 0].set_xlabel("t [s]")
    _layout(fig, top=0.7, hspace=0.4)
    path = Path(directory) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
