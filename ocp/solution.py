"""The optimal plan: arrays on the grid, the exact state in between, verification, saving.

The plan is the piecewise polynomial q(t) of degree 4 whose fourth derivative is constant on
each interval ``[t_k, t_{k+1}]``, ``t_k = k T / N``. On interval k the state is
``x(t_k + s) = Phi(s) x_k + Gamma(s) q''''_k`` (:mod:`ocp.integrator_chain`), and every other
quantity (theta, theta', u, tau, ...) is the flat map of that state. u and tau'' jump at the
nodes with q''''; the arrays on the grid hold their right limits ``u(t_k^+)`` for k < N and
the left limit ``u(T^-)`` at k = N.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import numpy as np

import pga_casadi as pc

from . import limits as limit_tools
from .integrator_chain import propagate
from .sea import FLAT_INPUTS, FLAT_OUTPUTS, LIMIT_FIELDS, SEAParameters, constraint_values, flat_maps
from .trajectory import QuarticTrajectory

# Keys of the saved .npz: (N+1) x n arrays on the grid, and q'''' per interval (N x n).
GRID_KEYS = ("q", "dq", "ddq", "d3q", "tau", "dtau", "ddtau", "theta", "dtheta", "u")


class Solution:
    """A solved point-to-point plan (see the module docstring).

    Made by :meth:`ocp.PointToPoint.solve` or read by :meth:`load`. The state between the
    nodes is exact: ``x(t_k + s) = Phi(s) x_k + Gamma(s) q''''_k`` on interval k, every other
    quantity its flat map.

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The robot (n joints).
    sea : SEAParameters
        Its actuators.
    limits : dict of str to (numpy.ndarray, numpy.ndarray)
        Constraint name (``"q"``, ``"dq"``, ..., ``"u"``, ``"dtheta"``, ...) to its
        ``(lower, upper)`` bounds per joint, each shape (n,), in the constraint's unit
        (infinite: no bound).
    trajectory : QuarticTrajectory
        The plan: ``(q, q', q'', q''')`` at the nodes ``t_k = k T / N`` and q'''' on each
        interval (:meth:`ocp.trajectory.QuarticTrajectory.on_grid`).
    status : str
        The solver's return status.
    success : bool
        Whether the solver reported success.
    objective : float
        The objective value at the solution.
    iterations : int
        Number of solver iterations (-1: unknown).
    solve_seconds : float
        Wall time of the solve [s].
    point_function : casadi.Function, optional
        The flat maps of one point; default ``flat_maps(robot, sea)`` (:func:`ocp.flat_maps`).
    payload : pga_casadi.Payload, optional
        The rigid payload the plan was made for (``PointToPoint(payload=...)``); None without
        one.
    design : dict, optional
        The design variables' optimum (e.g. the stiffness of each group) when the plan was
        solved with ``PointToPoint(design=...)``; None otherwise.
    constraints : list of dict, optional
        The user's constraints of :meth:`ocp.Problem.subject_to`: ``name``, ``function`` (one
        point ``(q, dq, ddq, d3q, d4q)`` stacked -> values), ``lower``, ``upper`` and ``node``
        (None for a path constraint, else the node index of a point constraint). Checked by
        :meth:`verify`; not saved (a loaded plan checks the limits only).

    Attributes
    ----------
    T : float
        Duration [s].
    d4q : numpy.ndarray, shape (N, n)
        q'''' on each interval [rad/s^4] (``trajectory.d4q``).
    q, dq, ddq, d3q, tau, dtau, ddtau, theta, dtheta, ddtheta, u : numpy.ndarray, shape (N+1, n)
        Every quantity on the grid: right limits ``x(t_k^+)`` for k < N and the left limit at
        k = N (u, tau'' and theta'' jump at the nodes).
    t : numpy.ndarray, shape (N+1,)
        The grid times [s].
    N, n : int
        Number of intervals and of joints.

    Raises
    ------
    TypeError
        If ``trajectory`` is not a :class:`~ocp.trajectory.QuarticTrajectory`.
    ValueError
        If its grid is not ``t_k = k T / N`` from 0.
    """

    def __init__(self, robot: pc.RobotModel, sea: SEAParameters, limits: dict,
                 trajectory: QuarticTrajectory, status: str = "", success: bool = False,
                 objective: float = math.nan, iterations: int = -1, solve_seconds: float = math.nan,
                 point_function: ca.Function | None = None, payload: pc.Payload | None = None,
                 design: dict | None = None, constraints: list | None = None):
        self.robot, self.sea, self.limits = robot, sea, dict(limits)
        if not isinstance(trajectory, QuarticTrajectory):
            raise TypeError(f"trajectory must be an ocp.trajectory.QuarticTrajectory, got "
                            f"{type(trajectory).__name__}")
        self.trajectory = trajectory
        self.T, self.N, self.n, self.d4q = trajectory.T, trajectory.N, trajectory.n, trajectory.d4q
        if not np.allclose(trajectory.t, np.linspace(0.0, self.T, self.N + 1), rtol=0.0,
                           atol=1e-12 * self.T):
            raise ValueError("a plan's trajectory must be on the grid t_k = k T / N from 0")
        self._nodes = trajectory.nodes  # (N+1, 4, n): q, q', q'', q''' at t_k
        self.status, self.success, self.objective = status, bool(success), float(objective)
        self.iterations, self.solve_seconds = int(iterations), float(solve_seconds)
        # the payload planned for and the designed SEA constants ({"stiffness": (n_g,)
        # [Nm/rad], "stiffness_groups": joint indices})
        if payload is not None and not isinstance(payload, pc.Payload):
            raise ValueError(f"payload must be a pga_casadi.Payload or None, got {payload!r}")
        self.payload = payload
        self.design = {k: (np.asarray(v, dtype=float) if k == "stiffness" else v)
                       for k, v in dict(design or {}).items()}
        if point_function is None:
            model = robot if self.payload is None else self.payload.attach(robot)
            point_function = flat_maps(robot, sea, pc.inverse_dynamics(model, order=2))
        self._point = point_function
        self._maps = {}
        self.constraints = list(constraints or [])
        #: warm re-solves of the adaptive refinement (:meth:`ocp.Problem.solve`)
        self.refinements = 0
        self.t = np.linspace(0.0, self.T, self.N + 1)
        # Grid values: right limits on every interval's start, the left limit at T.
        k = np.r_[np.arange(self.N), self.N - 1]
        s = np.r_[np.zeros(self.N), self.T / self.N]
        grid = self.evaluate_interval(k, s)
        for key in GRID_KEYS:
            setattr(self, key, grid[key])
        self.ddtheta = grid["ddtheta"]

    @property
    def h(self) -> float:
        """Interval length T / N [s]."""
        return self.T / self.N

    # --- the exact state between the nodes ----------------------------------------------------

    def _flat_map(self, m: int) -> ca.Function:
        if m not in self._maps:
            self._maps[m] = self._point.map(m)
        return self._maps[m]

    def evaluate_interval(self, k: np.ndarray, s: np.ndarray) -> dict:
        """Everything at times ``t_k + s`` on intervals k (with that interval's q'''').

        Parameters
        ----------
        k : array_like of int, shape (m,)
            Interval indices, 0 <= k < N.
        s : array_like, shape (m,)
            Times [s] from the start of each interval, 0 <= s <= T / N (s = T / N gives the
            left limit at the next node).

        Returns
        -------
        dict of str to numpy.ndarray
            ``q, dq, ddq, d3q, d4q, theta, dtheta, ddtheta, u, tau, dtau, ddtau``, each of shape
            (m, n), and ``t`` of shape (m,) [s].
        """
        motion = self.motion_on_interval(k, s)
        inputs = [motion[name].T for name in FLAT_INPUTS]
        outputs = self._flat_map(motion["t"].size)(*inputs)
        values = {name: np.asarray(v).T for name, v in zip(FLAT_OUTPUTS, outputs, strict=True)}
        values.update(motion)
        return values

    def motion_on_interval(self, k: np.ndarray, s: np.ndarray) -> dict:
        """The polynomial motion alone at times ``t_k + s`` on intervals k (no flat map).

        Parameters
        ----------
        k : array_like of int, shape (m,)
            Interval indices, 0 <= k < N.
        s : array_like, shape (m,)
            Times [s] from the start of each interval, 0 <= s <= T / N.

        Returns
        -------
        dict of str to numpy.ndarray
            ``q, dq, ddq, d3q, d4q`` of shape (m, n) and ``t`` of shape (m,) [s], as
            :meth:`evaluate_interval` gives them.
        """
        k = np.asarray(k, dtype=int).reshape(-1)
        s = np.asarray(s, dtype=float).reshape(-1)
        x = propagate(self._nodes[k], self.d4q[k], s)  # (m, 4, n)
        values = {name: x[:, i] for i, name in enumerate(FLAT_INPUTS[:4])}
        values["d4q"] = self.d4q[k]
        values["t"] = k * self.h + s
        return values

    def evaluate(self, t) -> dict:
        """All quantities at the times ``t``.

        At a node the interval to its right is used (at T the last interval).

        Parameters
        ----------
        t : float or array_like, shape (m,)
            Times [s] in [0, T].

        Returns
        -------
        dict of str to numpy.ndarray
            q, dq, ddq, d3q, d4q, theta, dtheta, ddtheta, u, tau, dtau, ddtau, each of shape
            (m, n), and ``t`` of shape (m,), as :meth:`evaluate_interval`.

        Raises
        ------
        ValueError
            For times outside [0, T].
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if np.any(t < -1e-12 * self.T) or np.any(t > self.T * (1 + 1e-12)):
            raise ValueError(f"times must lie in [0, T = {self.T}]")
        k = np.clip(np.floor(t / self.h).astype(int), 0, self.N - 1)
        return self.evaluate_interval(k, t - k * self.h)

    def on_intervals(self, samples: int) -> dict:
        """All quantities at ``samples + 1`` equally spaced points of every interval, ends included.

        Both one-sided limits at each node appear.

        Parameters
        ----------
        samples : int
            Subintervals per interval, >= 1.

        Returns
        -------
        dict of str to numpy.ndarray
            As :meth:`evaluate_interval`: arrays of shape (N * (samples + 1), n) (``t``:
            (N * (samples + 1),)), ordered by interval.

        Raises
        ------
        ValueError
            If ``samples`` is not an integer >= 1.
        """
        return self.evaluate_interval(*self._fine_grid(samples))

    def motion_on_intervals(self, samples: int) -> dict:
        """The polynomial motion alone at the points of :meth:`on_intervals` (no flat map):
        what a check that evaluates rows of its own needs.

        Parameters
        ----------
        samples : int
            Subintervals per interval, >= 1.

        Returns
        -------
        dict of str to numpy.ndarray
            ``q, dq, ddq, d3q, d4q`` of shape (N * (samples + 1), n) and ``t``, ordered by
            interval.

        Raises
        ------
        ValueError
            If ``samples`` is not an integer >= 1.
        """
        return self.motion_on_interval(*self._fine_grid(samples))

    def _fine_grid(self, samples: int) -> tuple[np.ndarray, np.ndarray]:
        if int(samples) != samples or samples < 1:
            raise ValueError(f"samples must be an integer >= 1, got {samples}")
        k = np.repeat(np.arange(self.N), samples + 1)
        s = np.tile(np.linspace(0.0, self.h, samples + 1), self.N)
        return k, s

    # --- checks -------------------------------------------------------------------------------

    def verify(self, samples: int = 20, relative: bool = False) -> dict:
        """Worst violation of every constraint, from the exact polynomial state.

        Checked on a grid ``samples`` times finer than the optimisation grid (both ends of every
        interval included, :meth:`on_intervals`); a point constraint at its node.

        Parameters
        ----------
        samples : int
            Subintervals per interval, >= 1.
        relative : bool
            Violations in units of the bound crossed (:func:`ocp.limits.relative_violation`;
            a zero bound counts 1e-6 absolute as 1e-3), instead of the constraint's unit.

        Returns
        -------
        dict of str to float
            Name -> violation (0.0 = satisfied), one key per entry of ``limits`` (``"q"``,
            ``"dq"``, ..., ``"u"``, ``"dtheta"``, ...), one per user constraint (its name),
            and ``"dynamics"``: the largest mismatch between the polynomial at the end of an
            interval and the next node, ``max |(x_k(h) - x_{k+1})_i T^i|`` with the derivative
            order i scaled by T^i so that every entry is in radians (absolute in both modes).
        """
        measure = limit_tools.relative_violation if relative else limit_tools.violation
        fine = self.on_intervals(samples)
        values = constraint_values(fine, self.sea)
        report = {name: measure(values[name], lo, hi) for name, (lo, hi) in self.limits.items()}
        for c in self.constraints:
            if c["node"] is None:
                x = fine
            else:
                k = min(c["node"], self.N - 1)
                x = self.evaluate_interval([k], [self.h if c["node"] == self.N else 0.0])
            report[c["name"]] = measure(self.constraint_values(c, x), c["lower"], c["upper"])
        end = propagate(self._nodes[:-1], self.d4q, self.h)
        scale = (self.T ** np.arange(4))[None, :, None]
        report["dynamics"] = float(np.max(np.abs((end - self._nodes[1:]) * scale)))
        return report

    @staticmethod
    def constraint_values(constraint: dict, values: dict) -> np.ndarray:
        """A user constraint's expression at samples of the plan.

        Parameters
        ----------
        constraint : dict
            An entry of ``constraints``.
        values : dict
            Samples as :meth:`evaluate` returns them (``q`` ... ``d4q`` of shape (m, n)).

        Returns
        -------
        numpy.ndarray
            Shape (m, size of the constraint).
        """

        inputs = np.hstack([values[k] for k in FLAT_INPUTS])
        f = constraint["function"]
        return np.asarray(f.map(inputs.shape[0])(inputs.T)).T

    def limit_usage(self, samples: int = 10) -> tuple[np.ndarray, dict]:
        """How much of each limit the plan uses, on a grid ``samples`` times finer.

        Usage is ``|value| / limit`` for the symmetric limits and ``|q - centre| / half-range``
        for the joint range: 1 = on the limit.

        Parameters
        ----------
        samples : int
            Subintervals per interval, >= 1 (both ends of every interval are sampled).

        Returns
        -------
        t : numpy.ndarray, shape (m,)
            The sample times [s], m = N * (samples + 1).
        usage : dict of str to numpy.ndarray
            For each entry of ``limits``, the usage of shape (m, n) (NaN where a joint has no
            such limit).
        """
        fine = self.on_intervals(samples)
        values = constraint_values(fine, self.sea)
        usage = {name: limit_tools.usage(values[name], lo, hi)
                 for name, (lo, hi) in self.limits.items()}
        return fine["t"], usage

    def active_limits(self, threshold: float = 0.99, samples: int = 10) -> list:
        """Where the limits are active.

        A limit is active on a joint in every maximal time span in which its usage
        (:meth:`limit_usage`) is at least ``threshold``.

        Parameters
        ----------
        threshold : float
            Usage from which a limit counts as active (1 = on the limit).
        samples : int
            Subintervals per interval of the sampling grid, as in :meth:`limit_usage`.

        Returns
        -------
        list of dict
            One row per limit, joint and span: ``limit`` (name), ``joint`` (joint name),
            ``start``, ``end`` [s] (first and last sample in the span) and ``peak`` (largest
            usage in the span), ordered by start time.
        """
        t, usage = self.limit_usage(samples)
        rows = []
        for name, u in usage.items():
            for j in range(self.n):
                on = np.nan_to_num(u[:, j]) >= threshold
                edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
                for a, b in zip(edges[::2], edges[1::2]):
                    rows.append({"limit": name, "joint": self.robot.joint_names[j],
                                 "start": float(t[a]), "end": float(t[b - 1]),
                                 "peak": float(np.max(u[a:b, j]))})
        return sorted(rows, key=lambda r: (r["start"], r["limit"], r["joint"]))

    # --- saving -------------------------------------------------------------------------------

    def info(self) -> dict:
        """The JSON record (see :meth:`save`).

        Returns
        -------
        dict
            ``status, success, objective, T, iterations, solve_seconds, n, N, joint_names,
            robot`` (its name), the SEA constants ``stiffness, motor_inertia, motor_damping``
            (lists of n floats) and ``limits``: name -> ``{"lower": [...], "upper": [...]}``
            (None for an infinite bound).
        """
        def bounds(v):
            return [None if not np.isfinite(x) else float(x) for x in np.asarray(v)]

        return {
            "status": self.status, "success": self.success, "objective": self.objective,
            "T": self.T, "iterations": self.iterations, "solve_seconds": self.solve_seconds,
            "n": self.n, "N": self.N, "joint_names": list(self.robot.joint_names),
            "robot": self.robot.name,
            "stiffness": self.sea.stiffness.tolist(),
            "motor_inertia": self.sea.motor_inertia.tolist(),
            "motor_damping": self.sea.motor_damping.tolist(),
            "payload": None if self.payload is None else {
                "mass": self.payload.mass, "centre": self.payload.centre.tolist(),
                "inertia": self.payload.inertia.tolist(), "frame": self.payload.frame},
            "design": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                       for k, v in self.design.items()},
            "limits": {name: {"lower": bounds(lo), "upper": bounds(hi)}
                       for name, (lo, hi) in self.limits.items()},
        }

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write the plan to ``<path>.npz`` and ``<path>.json``.

        The ``.npz`` holds t (N+1), q, dq, ddq, d3q, tau, dtau, ddtau, theta, dtheta, u of
        shape (N+1, n) and d4q of shape (N, n); the ``.json`` holds :meth:`info`. Missing
        directories are created.

        Parameters
        ----------
        path : str or pathlib.Path
            The file name without suffix; it may end in ``.npz``.

        Returns
        -------
        npz, json : pathlib.Path
            Both paths written.
        """
        path = Path(path)
        if path.suffix == ".npz":
            path = path.with_suffix("")
        path.parent.mkdir(parents=True, exist_ok=True)
        npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
        np.savez(npz, t=self.t, d4q=self.d4q, **{k: getattr(self, k) for k in GRID_KEYS})
        js.write_text(json.dumps(self.info(), indent=2) + "\n")
        return npz, js

    @classmethod
    def load(cls, path: str | Path, robot: pc.RobotModel) -> Solution:
        """Read a plan written by :meth:`save` for ``robot``.

        The SEA parameters and limits are those saved; the grid values are recomputed from the
        nodes and q''''.

        Parameters
        ----------
        path : str or pathlib.Path
            As given to :meth:`save`; it may end in ``.npz`` or ``.json``.
        robot : pga_casadi.RobotModel
            The robot of the plan (the joint names must match).

        Returns
        -------
        Solution
            The plan.

        Raises
        ------
        ValueError
            If the joint names of the plan and of ``robot`` differ.
        """
        path = Path(path)
        if path.suffix in (".npz", ".json"):
            path = path.with_suffix("")
        info = json.loads(path.with_suffix(".json").read_text())
        if list(info["joint_names"]) != list(robot.joint_names):
            raise ValueError(f"the plan is for joints {info['joint_names']}, the robot has "
                             f"{robot.joint_names}")
        data = np.load(path.with_suffix(".npz"))
        nodes = np.stack([data[k] for k in ("q", "dq", "ddq", "d3q")], axis=1)

        def arr(v, missing):
            return np.array([missing if x is None else x for x in v], dtype=float)

        limits = {name: (arr(b["lower"], -np.inf), arr(b["upper"], np.inf))
                  for name, b in info["limits"].items()}
        sea = SEAParameters(info["n"], info["stiffness"], info["motor_inertia"],
                            info["motor_damping"],
                            **{field: limits[name][1] for name, field in LIMIT_FIELDS.items()
                               if name in limits})
        return cls(robot, sea, limits, QuarticTrajectory.on_grid(info["T"], nodes, data["d4q"]),
                   info["status"],
                   info["success"], info["objective"], info["iterations"],
                   info.get("solve_seconds", info.get("solve_time_s", math.nan)),
                   payload=_saved_payload(info.get("payload")), design=info.get("design"))


def _saved_payload(saved: dict | None) -> pc.Payload | None:
    """The payload of a ``solution.json``: its mass, centre, inertia and frame, or its 10
    inertial parameters and frame."""
    if saved is None:
        return None
    if "parameters" in saved:
        return pc.Payload.from_parameters(saved["parameters"], saved.get("frame"))
    return pc.Payload(saved["mass"], saved["centre"], saved["inertia"], saved.get("frame"))


def write_results(solution: Solution, directory, check: dict, plots=()) -> list:
    """What an example leaves behind: ``solution.npz``/``solution.json`` and ``check.json``
    (the example's own figures, ``check``) in ``directory``; prints and returns every path
    written, ``plots`` first."""
    out = Path(directory)
    npz, js = solution.save(out / "solution")
    (out / "check.json").write_text(json.dumps(check, indent=2) + "\n")
    paths = [*plots, npz, js, out / "check.json"]
    for p in paths:
        print(f"wrote {p}")
    return paths
