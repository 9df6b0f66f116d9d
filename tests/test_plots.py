"""The figures of a plan (ocp.plots) draw the plan's own values: each panel's curves are the
quantities of Solution.on_intervals / limit_usage, the dashed lines the limits, the shading the
spans at a limit; the files are written where asked."""

from __future__ import annotations

import matplotlib
import matplotlib.figure
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

import ocp
import pga_casadi as pc
from ocp import plots
from pga_casadi.testing.chains import random_chain


@pytest.fixture(scope="module")
def solution():
    """A plan that is not optimal but exact in itself: the linear guess of a 2-joint chain."""
    robot = pc.RobotModel.from_pinocchio(random_chain(2, 3))
    sea = ocp.SEAParameters(2, 400.0, 0.05, torque_limit=[8.0, 3.0], motor_velocity_limit=[2.0, 5.0],
                            deflection_limit=0.04)
    guess = ocp.linear_guess([0.0, 0.2], [0.6, -0.3], N=6, T=0.8)
    limits = {"u": (-sea.torque_limit, sea.torque_limit),
              "dtheta": (np.array([-2.0, -np.inf]), np.array([2.0, np.inf])),  # joint 2 unbounded
              "deflection": (-sea.deflection_limit, sea.deflection_limit),
              "dq": (np.full(2, -0.75), np.full(2, 0.75))}
    return ocp.Solution(robot, sea, limits, guess.trajectory)


@pytest.fixture
def kept_figures(monkeypatch):
    """The figures the plots save, kept to be read."""
    figures, savefig = [], matplotlib.figure.Figure.savefig

    def kept(fig, *args, **kwargs):
        figures.append(fig)
        return savefig(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", kept)
    return figures


def _curves(ax):
    return [line for line in ax.get_lines()
            if line.get_linestyle() in ("-", "--") and len(line.get_xdata()) > 2]


def _hlines(ax):
    return sorted(line.get_ydata()[0] for line in ax.get_lines() if len(line.get_xdata()) == 2
                  and line.get_color() == "r")


def test_plot_solution_draws_the_plan_and_its_limits(solution, kept_figures, tmp_path):
    paths = plots.plot_solution(solution, tmp_path / "out", samples=4, prefix="p_")
    names = ["p_q_theta.png", "p_motor_torque.png", "p_deflection.png", "p_motor_velocity.png"]
    assert [p.name for p in paths] == names and all(p.stat().st_size > 0 for p in paths)
    v = solution.on_intervals(4)
    figures = dict(zip(names, kept_figures))
    for j in range(2):
        q_theta = figures["p_q_theta.png"].axes[j]
        q, theta = _curves(q_theta)
        np.testing.assert_array_equal(q.get_xdata(), v["t"])
        np.testing.assert_array_equal(q.get_ydata(), v["q"][:, j])
        np.testing.assert_array_equal(theta.get_ydata(), v["theta"][:, j])
        torque = figures["p_motor_torque.png"].axes[j]
        np.testing.assert_array_equal(_curves(torque)[0].get_ydata(), v["u"][:, j])
        assert _hlines(torque) == [-solution.sea.torque_limit[j], solution.sea.torque_limit[j]]
        deflection = figures["p_deflection.png"].axes[j]
        np.testing.assert_allclose(_curves(deflection)[0].get_ydata(), 1e3 * (v["theta"] - v["q"])[:, j])
        assert _hlines(deflection) == pytest.approx([-40.0, 40.0])  # mrad
        velocity = figures["p_motor_velocity.png"].axes[j]
        np.testing.assert_array_equal(_curves(velocity)[0].get_ydata(), v["dtheta"][:, j])
    assert _hlines(figures["p_motor_velocity.png"].axes[0]) == [-2.0, 2.0]
    assert _hlines(figures["p_motor_velocity.png"].axes[1]) == []  # no limit, no line


def test_active_limits_shade_where_a_limit_is_used(solution, kept_figures, tmp_path):
    path = plots.plot_active_limits(solution, tmp_path, threshold=0.9, samples=4, name="a.png")
    assert path == tmp_path / "a.png" and path.stat().st_size > 0
    t, usage = solution.limit_usage(4)
    (fig,) = kept_figures
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in axes] == [plots.LIMIT_LABELS[k] for k in usage]
    at_limit = False
    for ax, key in zip(axes, usage):
        lines = [line for line in ax.get_lines() if len(line.get_xdata()) == len(t)]
        assert len(lines) == 2
        for j, line in enumerate(lines):
            np.testing.assert_array_equal(line.get_ydata(), usage[key][:, j])
        shaded = len(ax.collections) and any(len(c.get_paths()) and c.get_paths()[0].vertices.size
                                              for c in ax.collections)
        used = bool(np.any(np.nan_to_num(usage[key]) >= 0.9))
        assert bool(shaded) == used, key
        at_limit |= used
    assert at_limit  # the linear guess's velocity jump uses some limit fully


def test_plot_solution_draws_only_the_figures_asked_for(solution, kept_figures, tmp_path):
    paths = plots.plot_solution(solution, tmp_path, samples=4, figures=("motor_velocity", "q_theta"))
    assert [p.name for p in paths] == ["q_theta.png", "motor_velocity.png"]  # in the usual order
    assert sorted(p.name for p in tmp_path.iterdir()) == ["motor_velocity.png", "q_theta.png"]
    assert len(kept_figures) == 2
    with pytest.raises(ValueError, match="no figure named torque"):
        plots.plot_solution(solution, tmp_path, figures=("torque",))


def test_fixed_layout_keeps_every_panel_inside_the_figure(solution, kept_figures, tmp_path):
    """The fixed margins (instead of tight_layout) leave every panel's title and tick labels
    inside the figure, below the figure's title, and the panels apart."""
    plots.plot_solution(solution, tmp_path, samples=4)
    plots.plot_active_limits(solution, tmp_path, samples=4)
    for fig in kept_figures:
        renderer = FigureCanvasAgg(fig).get_renderer()  # the renderer savefig drew with
        box = fig.bbox
        panels = [ax for ax in fig.axes if ax.get_visible()]
        for ax in panels:
            tight = ax.get_tightbbox(renderer)
            assert tight.x0 >= box.x0 - 1 and tight.x1 <= box.x1 + 1
            assert tight.y0 >= box.y0 - 1 and tight.y1 <= box.y1 + 1
        title = fig._suptitle.get_window_extent(renderer)
        assert not any(title.overlaps(ax.get_tightbbox(renderer)) for ax in panels)
        for a in panels:  # no panel's frame overlaps another's
            for b in panels:
                if a is not b:
                    assert not a.get_window_extent(renderer).overlaps(b.get_window_extent(renderer))


def test_figures_leave_the_users_backend_alone(solution, tmp_path):
    """A session's matplotlib backend (here svg) stays what it was: the figures are drawn
    through the object interface, not through pyplot after switching to Agg."""
    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        paths = plots.plot_solution(solution, tmp_path, figures=("q_theta",))
        paths.append(plots.plot_active_limits(solution, tmp_path))
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(before)
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # still PNG files
