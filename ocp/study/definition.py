"""The declarative study: robot, actuators, the grid of varying parameters, tasks, problem.

A study is plain data, a dict or a TOML file with the same keys (docs/sweeps.md), so the same
study runs on a laptop or on a cluster (abridged, one line per table)::

    name = "pendulum"
    output = "results/pendulum_study"        # relative to the working directory
    timeout_seconds = 120                     # per task (default: from the task's size)
    [robot]   example_robot_data = "double_pendulum"   # or urdf = "arm.urdf", or preset
    [sea]     stiffness = 50.0   motor_inertia = 0.01   torque_limit = [0.9, 0.6]
    [limits]  position = {lower = [-3, -3], upper = [3, 3]}   velocity = 4.0
    [payload] offset = [0, 0, 0.2]            # where the grid's payload mass sits
    [grid]    stiffness_scale = [1.0, 0.5]   payload = [0.0, 0.1]
    [tasks]   count = 10   seed = 1           # or pairs = [[q_start, q_goal], ...]
    [problem] N = 20   objective = "time"
    [solver]  "ipopt.max_iter" = 300

Every grid point (the Cartesian product of the ``[grid]`` lists) is solved for every task, so
the tasks are the same at every grid point and results compare task by task. A task is
identified by a hash of everything that defines it (robot, payload, actuators, limits, start,
goal, problem, solver options): rerunning an edited study reuses exactly the results whose
problem did not change.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

import pga_casadi as pc
from pga_casadi.validation import joint_vector

from .. import panda
from ..errors import InfeasibleLimits
from ..problem import DEFAULT_SOLVER_OPTIONS, GUESSES, OBJECTIVES, PLANNER_OPTIONS, PointToPoint
from ..solver_options import check_solver_options
from .execute import RunReport
from .execute import run as run_study
from .results import rows as result_rows
from .robots import SEA_FIELDS, load_robot, make_sea, position_bounds, study_payload
from .tasks import generate_pairs

SEA_SIGNS = {"motor_damping": "nonnegative"}  # every other field is positive
SECTIONS = ("name", "output", "timeout_seconds", "timeout_s", "robot", "sea", "limits", "payload", "grid",
            "tasks", "problem", "solver")
ROBOT_KEYS = ("preset", "example_robot_data", "urdf", "locked_joints")
LIMIT_KEYS = ("position", "velocity", "acceleration", "jerk")
PAYLOAD_KEYS = ("offset", "joint")
TASK_KEYS = ("pairs", "count", "seed", "margin", "min_distance", "collision", "holding_margin")
PROBLEM_KEYS = ("N", "objective", "T", "T_bounds", "inner_points", "guess")
PRESETS = ("franka_panda",)  # ocp.panda: the Panda, Franka's controller limits, the stiff drives


def _fail(where: str, message: str):
    raise ValueError(f"study [{where}]: {message}")


def _table(definition: Mapping, key: str, allowed: tuple) -> dict:
    value = definition.get(key, {})
    if not isinstance(value, Mapping):
        _fail(key, f"must be a table (mapping), got {type(value).__name__}")
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        _fail(key, f"unknown key(s) {unknown}; allowed: {list(allowed)}")
    return dict(value)


def read_toml(path: str | Path) -> dict:
    """The study of a TOML file (``tomllib`` on Python >= 3.11, ``tomli`` before)."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised on Python 3.10 only
        import tomli as tomllib
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise ValueError(f"cannot read the study file '{path}': {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"the study file '{path}' is not valid TOML: {exc}") from exc


# --- robot --------------------------------------------------------------------------------------


def robot_spec(robot: Mapping, base_dir: Path) -> dict:
    """The ``[robot]`` table checked, with a URDF path made absolute (relative to the study
    file), so that the spec means the same robot in any working directory."""
    sources = [k for k in ("preset", "example_robot_data", "urdf") if k in robot]
    if len(sources) != 1:
        _fail("robot", "give exactly one of preset, example_robot_data, urdf")
    spec = dict(robot)
    if "preset" in spec and spec["preset"] not in PRESETS:
        _fail("robot", f"unknown preset {spec['preset']!r}; presets: {list(PRESETS)}")
    if "preset" in spec and "locked_joints" in spec:
        _fail("robot", "a preset fixes its locked joints; remove locked_joints")
    if "urdf" in spec:
        spec["urdf"] = str((base_dir / spec["urdf"]).resolve())
    if "locked_joints" in spec:
        spec["locked_joints"] = [str(j) for j in spec["locked_joints"]]
    return spec


def _preset_limits() -> dict:
    return {"position": {"lower": panda.Q_MIN.tolist(), "upper": panda.Q_MAX.tolist()},
            "velocity": panda.DQ_MAX.tolist(), "acceleration": panda.DDQ_MAX.tolist(),
            "jerk": panda.D3Q_MAX.tolist()}


def _preset_sea() -> dict:
    return panda.stiff_sea().as_dict()


def _limits(table: dict, robot: pc.RobotModel, preset: bool) -> dict:
    """Link-side limits as plain data: position {lower, upper} lists (None = no limit),
    velocity/acceleration/jerk a list per joint or "none"."""
    n = robot.n
    base = _preset_limits() if preset else {"position": "robot", "velocity": "robot",
                                            "acceleration": "none", "jerk": "none"}
    base.update(table)
    out = {}
    pos = base["position"]
    if pos == "robot":
        lo = robot.lower if robot.lower is not None else np.full(n, -np.inf)
        hi = robot.upper if robot.upper is not None else np.full(n, np.inf)
    elif isinstance(pos, Mapping) and set(pos) == {"lower", "upper"}:
        lo, hi = (np.array(pos[k], dtype=float).reshape(-1) for k in ("lower", "upper"))
        if lo.shape != (n,) or hi.shape != (n,):
            _fail("limits", f"position lower and upper must have {n} entries (TOML: inf, -inf "
                            f"for no limit)")
        if np.any(np.isnan(lo) | np.isnan(hi) | (lo >= hi)):
            j = int(np.flatnonzero(np.isnan(lo) | np.isnan(hi) | (lo >= hi))[0])
            _fail("limits", f"position of joint '{robot.joint_names[j]}': lower {lo[j]} is not "
                            f"below upper {hi[j]}")
    else:
        _fail("limits", f"position must be \"robot\" or {{lower = [...], upper = [...]}}, "
                        f"got {pos!r}")
    out["position"] = {"lower": [None if not np.isfinite(v) else float(v) for v in lo],
                       "upper": [None if not np.isfinite(v) else float(v) for v in hi]}
    for key in ("velocity", "acceleration", "jerk"):
        value = base[key]
        if isinstance(value, str) and value in ("none", "robot"):
            if value == "robot" and key != "velocity":
                _fail("limits", f"{key} = \"robot\": the robot has no {key} limit")
            if value == "robot":
                if robot.velocity_limit is None or not np.all(np.isfinite(robot.velocity_limit)):
                    _fail("limits", f"robot '{robot.name}' has no finite velocity limit; give "
                                    f"limits.velocity")
                value = robot.velocity_limit
            else:
                out[key] = "none"
                continue
        out[key] = joint_vector(value, n, f"study [limits] {key}", sign="positive").tolist()
    return out


# --- the grid -----------------------------------------------------------------------------------


def _grid(table: dict, n: int) -> dict:
    allowed = ("payload",) + SEA_FIELDS + tuple(f"{f}_scale" for f in SEA_FIELDS)
    for key, values in table.items():
        if key not in allowed:
            _fail("grid", f"unknown parameter {key!r}; vary payload, a SEAParameters field "
                          f"({', '.join(SEA_FIELDS)}) or <field>_scale")
        if not isinstance(values, list) or not values:
            _fail("grid", f"{key} must be a non-empty list of values")
        for i, v in enumerate(values):
            if key == "payload":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                    _fail("grid", f"{key}[{i}] = {v!r}: payload masses are numbers >= 0 kg")
            else:
                try:
                    joint_vector(v, n, "value", sign="positive")
                except (ValueError, TypeError) as exc:
                    _fail("grid", f"{key}[{i}] = {v!r}: {exc}")
    return {k: [float(v) if isinstance(v, (int, float)) else [float(x) for x in v]
                for v in values] for k, values in table.items()}


def _sea_at(base: dict, point: Mapping, n: int) -> dict:
    """The SEAParameters fields at a grid point: ``<field>`` replaces, ``<field>_scale``
    multiplies the base value (scalar or per joint)."""
    sea = dict(base)
    for key, value in point.items():
        if key in SEA_FIELDS:
            sea[key] = joint_vector(value, n, key).tolist()
        elif key.endswith("_scale"):
            field = key[: -len("_scale")]
            if sea.get(field) is None:
                _fail("grid", f"{key}: the [sea] table has no {field} to scale")
            sea[field] = (np.asarray(sea[field]) * joint_vector(value, n, key)).tolist()
    return sea


# --- the study ----------------------------------------------------------------------------------


def task_id(task: Mapping) -> str:
    """Hash of everything that defines a task's problem (16 hex digits)."""
    content = {k: v for k, v in task.items() if k not in ("id", "point", "task")}
    text = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Study:
    """A planning study: every grid point of actuator parameters and payloads, for every task.

    Parameters
    ----------
    definition
        The study as plain data (module docstring; the full reference is docs/sweeps.md).
    base_dir
        Directory that relative file names in the definition (a URDF) are relative to; the
        study file's directory for :meth:`from_toml`, else the working directory.

    Raises
    ------
    ValueError
        naming the section and key of a bad or unknown entry.
    """

    def __init__(self, definition: Mapping, base_dir: str | Path | None = None):
        if not isinstance(definition, Mapping):
            raise ValueError(f"a study is a mapping, got {type(definition).__name__}")
        unknown = sorted(set(definition) - set(SECTIONS))
        if unknown:
            raise ValueError(f"study: unknown section(s) {unknown}; allowed: {list(SECTIONS)}")
        base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
        self.name = str(definition.get("name", "study"))
        self.output = Path(definition.get("output", f"results/{self.name}"))
        self.robot_spec = robot_spec(_table(definition, "robot", ROBOT_KEYS), base_dir)
        self.robot = load_robot(self.robot_spec)
        n, preset = self.robot.n, "preset" in self.robot_spec
        sea = _table(definition, "sea", ("preset",) + SEA_FIELDS)
        if sea.pop("preset", None) not in (None, *PRESETS):
            _fail("sea", f"unknown preset; presets: {list(PRESETS)}")
        base_sea = {"motor_damping": 0.0,
                    **(_preset_sea() if "preset" in definition.get("sea", {}) else {}), **sea}
        for field in ("stiffness", "motor_inertia"):
            if base_sea.get(field) is None:
                _fail("sea", f"{field} is required (a number or one per joint)")
        self.base_sea = {k: (None if base_sea.get(k) is None else
                             joint_vector(base_sea[k], n, f"study [sea] {k}",
                                          sign=SEA_SIGNS.get(k, "positive")).tolist())
                         for k in SEA_FIELDS}
        self.limits = _limits(_table(definition, "limits", LIMIT_KEYS), self.robot, preset)
        payload = _table(definition, "payload", PAYLOAD_KEYS)
        offset = payload.get("offset", [0.0, 0.0, 0.0])
        if np.shape(offset) != (3,):
            _fail("payload", f"offset must be 3 numbers [m], got {offset!r}")
        joint = payload.get("joint")
        if joint is not None and (isinstance(joint, bool) or not isinstance(joint, (int, np.integer))):
            _fail("payload", f"joint must be a Pinocchio joint index (an integer), got {joint!r}")
        self.payload = {"offset": [float(v) for v in offset], "joint": None if joint is None else int(joint)}
        self.grid = _grid(_table(definition, "grid", ("payload",) + SEA_FIELDS
                                 + tuple(f"{f}_scale" for f in SEA_FIELDS)), n)
        if any(mass > 0 for mass in self.grid.get("payload", ())):
            try:  # the body every task carries (ocp.study.robots.study_payload)
                study_payload(self.robot, {"mass": max(self.grid["payload"]), **self.payload})
            except ValueError as exc:
                _fail("payload", str(exc))
        self.problem = self._problem(_table(definition, "problem", PROBLEM_KEYS))
        self.solver = dict(definition.get("solver", {}))
        if not isinstance(definition.get("solver", {}), Mapping):
            _fail("solver", "must be a table of casadi/IPOPT options")
        self.task_options = _table(definition, "tasks", TASK_KEYS)
        timeout = definition.get("timeout_seconds")
        if "timeout_s" in definition:  # the key's name before durations were *_seconds
            if timeout is not None:
                _fail("timeout_s", "is the old name of timeout_seconds; give one of them")
            warnings.warn("study key 'timeout_s' is deprecated; name it 'timeout_seconds'",
                          DeprecationWarning, stacklevel=2)
            timeout = definition["timeout_s"]
        if timeout is not None and (isinstance(timeout, bool) or not isinstance(timeout, (int, float))
                                    or not 0 < timeout < np.inf):
            _fail("timeout_seconds", f"must be a number of seconds > 0, got {timeout!r}")
        self.timeout_seconds = None if timeout is None else float(timeout)
        self.definition = json.loads(json.dumps(definition))  # plain data, as given
        self._tasks = None
        self._validated = False
        self.generator_report = {}
        for point in self.points():  # every grid point must give valid actuators
            make_sea(self.sea_at(point), n)

    @classmethod
    def from_toml(cls, path: str | Path) -> Study:
        """The study of a TOML file; relative paths in it are relative to the file.

        Parameters
        ----------
        path : str or pathlib.Path
            The study file (docs/sweeps.md describes its sections).

        Returns
        -------
        Study
            The study.
        """
        return cls(read_toml(path), base_dir=Path(path).resolve().parent)

    def validate(self) -> None:
        """Check what only the planner and the solver know, on this machine, in seconds: the
        ``[solver]`` options (asked of IPOPT itself: :func:`ocp.solver_options.check_solver_options`)
        and the ``[problem]`` table with the limits and the actuators of every grid point (a
        :class:`ocp.PointToPoint` is set up, not solved, per grid point). :meth:`run` calls
        it before any task is sent.

        Raises
        ------
        ValueError
            Naming the section, key and value at fault.
        """
        if self._validated:
            return
        # the planner's own options are not the solver's
        options = {k: v for k, v in self.solver.items() if k not in PLANNER_OPTIONS}
        try:
            check_solver_options("ipopt", {**DEFAULT_SOLVER_OPTIONS["ipopt"], **options})
        except ValueError as exc:
            _fail("solver", str(exc))
        lo, hi = position_bounds(self.limits)
        # a configuration inside the limits: only the definition is checked here
        q = np.array([(a + b) / 2 if np.isfinite(a) and np.isfinite(b) else a + 0.1
                      if np.isfinite(a) else b - 0.1 if np.isfinite(b) else 0.0
                      for a, b in zip(lo, hi)])
        p = self.problem
        inverse_dynamics = pc.inverse_dynamics(self.robot, order=2)
        for i, point in enumerate(self.points()):
            try:
                PointToPoint(self.robot, make_sea(self.sea_at(point), self.robot.n), q, q,
                             N=p["N"], objective=p["objective"], T=p["T"],
                             T_bounds=p["T_bounds"], inner_points=p["inner_points"],
                             position_limits=(lo, hi), velocity_limit=self.limits["velocity"],
                             acceleration_limit=self.limits["acceleration"],
                             jerk_limit=self.limits["jerk"], inverse_dynamics=inverse_dynamics,
                             threads=1)
            except InfeasibleLimits:
                pass  # the data of a task (a configuration the actuators cannot hold): its row
            except (ValueError, TypeError) as exc:
                where = f" at grid point {i} {point}" if point else ""
                _fail("problem", f"the planner refuses the study{where}: {exc}")
        self._validated = True

    def _problem(self, table: dict) -> dict:
        # the planner's own default guess (the faster one in benchmarks/ocp.py)
        out = {"N": 30, "objective": "time", "T": None, "T_bounds": None, "inner_points": 0,
               "guess": "linear", **table}
        if isinstance(out["N"], bool) or not isinstance(out["N"], int) or out["N"] < 2:
            _fail("problem", f"N must be an integer >= 2, got {out['N']!r}")
        if out["guess"] not in GUESSES:
            _fail("problem", f"guess must be one of {GUESSES}, got {out['guess']!r}")
        if isinstance(out["objective"], str) and out["objective"] not in OBJECTIVES:
            _fail("problem", f"objective = {out['objective']!r} is not one of {OBJECTIVES}")
        if isinstance(out["objective"], Mapping):
            for name in out["objective"]:
                if name not in OBJECTIVES:
                    _fail("problem", f"objective key {name!r} is not one of {OBJECTIVES}")
        return out

    def points(self) -> list[dict]:
        """The grid points: every combination of the ``[grid]`` lists.

        Returns
        -------
        list of dict
            One dict (parameter -> value) per combination, in the order of the ``[grid]``
            lists (the last one varies fastest).
        """
        keys = list(self.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*self.grid.values())]

    def sea_at(self, point: Mapping) -> dict:
        """The actuator parameters at a grid point.

        Parameters
        ----------
        point : Mapping
            A grid point (:meth:`points`).

        Returns
        -------
        dict
            The fields of :class:`ocp.SEAParameters` as plain lists (n entries each; limits
            None where absent).
        """
        return _sea_at(self.base_sea, point, self.robot.n)

    def payload_at(self, point: Mapping) -> dict:
        """The payload at a grid point.

        Parameters
        ----------
        point : Mapping
            A grid point (:meth:`points`).

        Returns
        -------
        dict
            ``mass`` [kg] (0 without a ``payload`` grid entry) and the study's payload offset.
        """
        return {"mass": float(point.get("payload", 0.0)), **self.payload}

    def pairs(self) -> list[tuple[list, list]]:
        """The start and goal configurations of the tasks.

        Returns
        -------
        list of (list, list)
            The ``(q_start, q_goal)`` pairs [rad]: given in the study, or drawn by the seeded
            generator of reachable tasks (:func:`ocp.study.tasks.generate_pairs`).
        """
        pairs, self.generator_report = generate_pairs(self)
        return pairs

    def tasks(self) -> list[dict]:
        """Every task (grid point x pair) as plain data; built once.

        Returns
        -------
        list of dict
            One task per grid point and pair, with its ``id`` (:func:`task_id`), the grid
            point, the configurations, the robot, payload, actuators, limits, problem and
            solver options.
        """
        if self._tasks is None:
            tasks = []
            pairs = self.pairs()
            for p, point in enumerate(self.points()):
                for t, (q0, q1) in enumerate(pairs):
                    task = {"point": p, "task": t, "grid": point, "q_start": list(q0),
                            "q_goal": list(q1), "robot": self.robot_spec,
                            "payload": self.payload_at(point), "sea": self.sea_at(point),
                            "limits": self.limits, "problem": self.problem, "solver": self.solver}
                    task["id"] = task_id(task)
                    tasks.append(task)
            self._tasks = tasks
        return self._tasks

    def run(self, client=None, workers: int | None = None, directory: str | Path | None = None,
            progress: bool = True, on_result=None, retry_failed: bool = False,
            dashboard: str | None = None) -> RunReport:
        """Solve every task not yet done in the output directory, on Dask.

        The definition is checked first (:meth:`validate`); each task runs in its worker's
        solver process with the time limit ``timeout_seconds`` (:mod:`ocp.study.solver_process`),
        and the table grows as the rows arrive.

        Parameters
        ----------
        client
            A ``distributed.Client`` of an existing cluster; ``None`` starts a local cluster
            of ``workers`` worker processes (one thread each) for this run.
        workers
            Worker processes of the local cluster (default: one per core); ignored with a
            ``client``.
        directory
            Output directory (default the study's ``output``).
        progress
            Print a progress line (tasks done, failed, ETA) to stderr.
        on_result
            Called with each new row (a dict) as it is written, in the calling thread.
        retry_failed
            Solve the tasks whose row is a failure again (and only those, with the tasks
            without a row).
        dashboard
            ``"host:port"`` of the local cluster's dashboard (needs ``bokeh``).

        Returns
        -------
        ocp.study.execute.RunReport
        """
        return run_study(self, client=client, workers=workers, directory=directory,
                         progress=progress, on_result=on_result, retry_failed=retry_failed,
                         dashboard=dashboard)

    def rows(self, directory: str | Path | None = None) -> list[dict]:
        """The results table: one row per task.

        Parameters
        ----------
        directory : str or pathlib.Path, optional
            Output directory (default the study's ``output``).

        Returns
        -------
        list of dict
            One row per task, in the order of :meth:`tasks`; status ``"not_run"`` where no
            result is written yet.
        """
        return result_rows(self.tasks(), Path(directory) if directory is not None else self.output)
