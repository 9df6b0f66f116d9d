"""Optimal control of a robot with series elastic actuators (IPOPT or fatrop): ``Problem``, the
composable description, and the ``PointToPoint`` preset.

A :class:`Problem` holds the description (boundary data, built-in limits, objective, and the
user's terms of :mod:`ocp.terms`: path and point constraints, via-points, a Cartesian goal,
integrals) and its point function. The layers below it, each in its own module: the
transcription, the stage-ordered NLP described here (one stage: :mod:`ocp.stages`; the NLP with
its banded derivatives: :mod:`ocp.nlp`; the point derivatives, compiled and cached:
:mod:`ocp.transcription`, :mod:`ocp.compiled`), and the solver back-ends, IPOPT and fatrop
through ``casadi.nlpsol`` (:mod:`ocp.backends`). After a solve, the nonlinear path constraints
are checked on a finer grid and refined where they are exceeded (:meth:`Problem.solve`).

The link positions q are flat outputs of Spong's elastic-joint model (see :mod:`ocp.sea`), so
the OCP is posed on q alone: the state is ``x = (q, q', q'', q''')`` per joint, the control is
q'''' held constant on each of N equal intervals of the horizon [0, T], and the chain of four
integrators is discretised exactly (:mod:`ocp.integrator_chain`). Motor angle, velocity and
torque follow from the flat maps ``theta = q + K^-1 tau``, ``theta' = q' + K^-1 tau'``,
``u = B theta'' + D theta' + tau``, with tau, tau', tau'' from ``pc.inverse_dynamics(order=2)``.

Time is normalised, ``s = t / T`` in [0, 1], and the decision variables are the derivatives
with respect to s, ``p_i = T^i d^i q / dt^i`` and ``w = T^4 q''''``. Then the discretised chain
is a set of *linear* equalities with constant coefficients and T enters only the path
constraints. The solver sees every variable divided by a scale per derivative order
(:meth:`Problem._scale`).

**Stage order.** The variables are ordered stage by stage, ``(x_0, u_0, x_1, u_1, ..., x_N)``
with ``x_k = (q, p1, p2, p3, T)`` at node k (T copied from stage to stage by
``T_{k+1} = T_k``) and ``u_k = w`` on interval k, and the constraints likewise: the gap
``x_{k+1} - F(x_k, u_k)`` of stage k first, then its path constraints. Every path constraint
of stage k depends on (x_k, u_k) only, so the KKT matrix is banded and fatrop's Riccati
recursion applies (``solver="fatrop"``).

Path constraints, each normalised by its limit so that every row is O(1):

* joint position, velocity, acceleration and jerk limits on the whole of every interval: the
  polynomial d^r q / dt^r lies in the convex hull of its Bernstein coefficients, which are
  linear in (p, w) (:func:`ocp.nlp.bernstein_coefficients`); bounding them is sufficient. The
  first and the last coefficient are node values. At an inner node the value of q, q' or q''
  is the mean of the inner coefficients next to it (the next derivative is continuous), so
  those bound it: only q (as simple bounds) and the linear q''' have node bounds of their
  own. The boundary conditions fix the nodes 0 and N (a free goal derivative is a row of the
  last stage);
* motor velocity |theta'| and spring torque |tau| or deflection |theta - q| = |tau| / K at
  the inner nodes and at ``inner_points`` equally spaced points inside every interval (at
  the nodes 0 and N they are constants of the boundary state, checked before solving);
* the motor torque u depends on q'''', which jumps at the nodes, so |u| <= u_max is imposed
  at both ends of every interval (t_k^+ and t_{k+1}^-) and at the inner points.

The motor-side rows are the expensive part (the flat map, i.e. inverse dynamics of order 2, at
2N points or more). Their exact Jacobian and Hessian are assembled stage by stage from the
derivatives of one sample point (:func:`ocp.stages.stage_functions`), compiled to C once
and cached on disk (:mod:`ocp.compiled`), and evaluated on all stages in parallel
(``casadi.Function.map(..., "thread")``).

Objectives (a weighted sum; ``objective="time"`` means ``{"time": 1}``; a term of weight 0
is left out, its Hessian included):

* ``time``: T;
* ``energy``: the motor energy proxy ``int_0^T u^T u dt`` (composite Simpson rule on every
  interval over the points where u is constrained; an even ``inner_points`` gets one more point
  so that the interval midpoint is one of them);
* ``jerk``: ``int_0^T q'''^T q''' dt``, exact (q''' is linear on each interval).
"""

from __future__ import annotations

import inspect
import os
import time
import warnings
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi import parameters as inertial
from pga_casadi.validation import joint_vector

from . import backends, nlp, stages
from . import limits as limit_tools
from .backends import SOLVERS, WARM_OPTIONS  # noqa: F401 (re-exported: ocp.problem.WARM_OPTIONS)
from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, line_duration, linear_guess, ruckig_guess
from .nlp import bernstein_inner  # noqa: F401 (re-exported: ocp.problem.bernstein_inner)
from .objective_scale import AUTO, RELATIVE_TOLERANCE, barrier_scale, objective_scale
from .sea import FLAT_INPUTS, SEAParameters, check_sea, constraint_values, flat_map_expressions, flat_maps
from .solution import Solution
from .solver_options import check_solver_options
from .terms import SIGNALS, Frame, StagePoint, parse_constraint
from .trajectory import QuarticTrajectory

OBJECTIVES = ("time", "energy", "jerk")
KINEMATIC, MOTOR_SIDE = limit_tools.KINEMATIC, limit_tools.MOTOR_SIDE
DESIGN = ("stiffness",)  # SEA constants that can be decision variables
GUESSES = ("linear", "ruckig", "coarse")
# the guess of solve() without one, per solver: the one with fewer iterations on the SEA-bound
# Panda task (benchmarks/results/sea_levers.md)
DEFAULT_GUESS = {"ipopt": "linear", "fatrop": "ruckig"}
#: keys of ``solver_options`` that the planner takes itself; the rest go to ``casadi.nlpsol``
PLANNER_OPTIONS = ("structured_derivatives", "objective_scale")
#: the coarse grid of ``guess="coarse"`` has ``max(2, round(N / COARSE_FACTOR))`` intervals
COARSE_FACTOR = 5

# Solver defaults: exact Hessian, tight tolerances (rows are normalised, so 1e-9 is 1e-9 of a
# limit), quiet. Any key can be overridden through ``solver_options``.
DEFAULT_SOLVER_OPTIONS = {
    "ipopt": {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.hessian_approximation": "exact",
        "ipopt.tol": 1e-8,
        "ipopt.constr_viol_tol": 1e-9,
        "ipopt.max_iter": 1000,
        "ipopt.mu_strategy": "adaptive",
        # MUMPS with the AMD ordering instead of its automatic choice: fewer iterations and
        # less time on the SEA-bound Panda task (benchmarks/results/sea_levers.md)
        "ipopt.mumps_pivot_order": 0,
    },
    "fatrop": {
        "print_time": False,
        "fatrop.print_level": 0,
        # fatrop's barrier is monotone: the objective scaled so that the barrier's weight at
        # the start is a small share of it keeps its first barrier problems near the optimum
        # where thousands of rows are inequalities (ocp.objective_scale: the SEA-bound Panda
        # task converges instead of stopping at max_iter); its dual tolerance is then scaled
        # with it ("fatrop.tol", unless given, is 1e-9 times the scale)
        "objective_scale": "auto",
        "fatrop.max_iter": 1000,
        # A small initial barrier parameter and slacks pushed little off their bounds keep a
        # good guess good (guess="coarse") and cost nothing from a cold start (benchmarks/ocp.py)
        "fatrop.mu_init": 1e-4,
        "fatrop.bound_push": 1e-6,
        "fatrop.bound_frac": 1e-6,
    },
}

#: what a fatrop failure adds to its message: where fatrop stalls (its Riccati recursion on a
#: degenerate optimum, docs/elastic-joint-planning.md), IPOPT's factorisation with pivoting
#: converges
FATROP_HINT = ("; fatrop stalls on some tasks (where the active limits leave the optimum "
               "degenerate, for example the Panda throw, or min_time_problem from N = 180 on): "
               "solver='ipopt' solves them")
#: the solvers' own initial barrier parameter (where ``solver_options`` does not set one)
MU_INIT = {"ipopt": 0.1, "fatrop": 0.1}

# A node violation above this (in units of the limit) after "success" is a solver failure.
NODE_TOLERANCE = 1e-6
#: the adaptive refinement of :meth:`Problem.solve`: checked on a grid this many times finer,
#: a bound moves where a row exceeds it by more than REFINE_TRIGGER (in units of the bound),
#: at most MAX_REFINEMENTS warm re-solves
REFINE_GRID = 20
REFINE_TRIGGER = 1e-4
REFINE_FACTOR = 1.2  # the bound moves by this times the overshoot between the points
MAX_REFINEMENTS = 6
#: the refinement only tightens, so the first solve's objective bounds the refined plan's
#: optimum from below: where the re-solves stopped early (fatrop,
#: :data:`ocp.backends.REFINE_TOLERANCE`) leave the refined objective more than this fraction
#: above it, one accurate re-solve follows
REFINE_GAP = 1e-3


def _gap(objective: float, bound: float) -> float:
    """How far ``objective`` lies above its lower bound ``bound``, as a fraction of |bound|."""
    return (objective - bound) / max(abs(bound), 1e-12)


def _objective_weights(objective) -> dict:
    if isinstance(objective, str):
        objective = {objective: 1.0}
    if not isinstance(objective, Mapping) or not objective:
        raise ValueError(f"objective must be one of {OBJECTIVES} or a mapping of weights, "
                         f"got {objective!r}")
    weights = {}
    for name, w in objective.items():
        if name not in OBJECTIVES:
            raise ValueError(f"unknown objective '{name}'; use {OBJECTIVES}")
        w = float(w)
        if not np.isfinite(w) or w < 0:
            raise ValueError(f"objective weight of '{name}' must be finite and >= 0, got {w}")
        if w > 0:
            weights[name] = w
    if not weights:
        raise ValueError("all objective weights are zero")
    return weights


def _joint_positions(value, n: int, name: str) -> np.ndarray:
    """Link positions: exactly n finite numbers (a scalar is refused: a position common to
    every joint is rarely meant)."""
    arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else np.array(value)
    if arr.ndim != 1 or arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries (one per joint), got shape "
                         f"{np.shape(value)}")
    return joint_vector(arr, n, name)


def _payload(robot: pc.RobotModel, payload) -> pc.Payload | None:
    """The payload a problem plans for: a :class:`pga_casadi.Payload` on a frame of ``robot``,
    or None.

    Raises
    ------
    ValueError
        A payload of another type, or a frame the robot does not have (naming it).
    """
    if payload is None:
        return None
    if not isinstance(payload, pc.Payload):
        raise ValueError(f"payload must be a pga_casadi.Payload (mass, centre, inertia, frame) or None, "
                         f"got {payload!r}")
    inertial.payload_attachment(robot, payload.frame, "payload frame")  # an unknown frame raises here
    return payload


class Problem:
    """Motion of ``robot`` with elastic joints ``sea`` from ``q_start`` to ``q_goal`` (or to a
    Cartesian goal, :meth:`goal`), with the user's terms: signals (``problem.q``,
    ``problem.u``, ..., :meth:`frame`), :meth:`subject_to`, :meth:`via`, :meth:`minimize`
    (docs: "Build your own OCP").

    Solving: :meth:`solve` returns a :class:`Solution` or raises :class:`OCPFailed`.
    After the first solve, ``build_seconds`` is the time spent building the solver and
    ``compiled`` tells whether the compiler ran (False: loaded from the cache, or fallback).

    Parameters
    ----------
    robot, sea
        The robot (a :class:`pga_casadi.RobotModel`) and its actuators (:class:`SEAParameters`,
        with the motor-side limits ``torque_limit``, ``motor_velocity_limit`` and
        ``spring_torque_limit`` or ``deflection_limit``).
    q_start, q_goal
        Link positions at t = 0 and t = T (n-vectors, no scalar); ``q_goal=None`` leaves the
        goal to :meth:`goal`.
    N
        Number of intervals of the grid.
    objective
        ``"time"``, ``"energy"``, ``"jerk"`` or a mapping of weights, e.g.
        ``{"time": 1.0, "energy": 1e-4}``.
    T
        Fixed duration [s]; ``None`` makes T a decision variable (needed for ``"time"``) in
        ``T_bounds``.
    T_bounds
        ``(lower, upper)`` bounds [s] of a free T, ``0 < lower < upper`` (default: 0.5x to
        20x the duration of the ruckig guess). Without a time weight in the objective, give
        ``T`` or ``T_bounds``.
    position_limits
        ``(lower, upper)``; default the robot's (URDF) limits. Infinite entries mean no limit.
    velocity_limit, acceleration_limit, jerk_limit
        Symmetric bounds on q', q'', q'''; ``velocity_limit`` defaults to the robot's, the
        others to no limit. ``"none"``/``None`` disables.
    start_derivatives, goal_derivatives
        ``(q', q'', q''')`` at the ends; default rest. An entry of ``goal_derivatives`` may
        be None: that derivative is free at T (e.g. a throw: ``(dq_goal, None, None)``).
        Rest (q' = q'' = q''' = 0) means the link is still and, since
        theta' = q' + K^-1 (M q''' + ...) = 0, so is the motor: the elastic robot is in its
        static equilibrium theta = q + K^-1 g(q).
    inner_points
        Extra points inside each interval where the motor-side constraints (u, theta',
        spring) are imposed too. The kinematic limits need none: they are imposed on the
        Bernstein coefficients of the polynomial, which bound it on the whole interval.
    guess_limits
        ``(velocity, acceleration, jerk)`` limits for the ruckig guess where the problem has
        none (default: 4 x velocity limit per second for the acceleration, 25 x acceleration
        per second for the jerk).
    solver
        ``"ipopt"`` (default) or ``"fatrop"`` (both in CasADi's wheel; see
        docs/elastic-joint-planning.md for their speed).
    solver_options
        Options of ``casadi.nlpsol(solver)``, merged over :data:`DEFAULT_SOLVER_OPTIONS`.
        Two extra keys: ``"structured_derivatives"`` (default True) assembles the exact
        Jacobian and Hessian stage by stage from the derivatives of one sample point; False
        lets CasADi differentiate the whole expanded NLP (same numbers, far slower to build
        for a 7-joint arm; used by the tests as the reference). ``"objective_scale"``
        multiplies the NLP objective (:mod:`ocp.objective_scale`; default ``"auto"`` with
        fatrop, from the problem's rows and objective, with ``"fatrop.tol"`` 1e-9 times it
        unless given; 1 with IPOPT); the plan's ``objective`` is unscaled.
    compile
        Compile the stage functions to C (cached, :mod:`ocp.compiled`); False, or no working
        C compiler (then with a warning), runs them in CasADi's virtual machine.
    cache_dir
        Directory of the compiled functions (default :func:`ocp.compiled.cache_directory`).
    threads
        Threads that evaluate the stages (default: the number of CPUs).
    inverse_dynamics
        A prebuilt ``pc.inverse_dynamics(robot, order=2)`` to share between problems.
    design
        SEA constants that become decision variables: ``("stiffness",)`` makes K [Nm/rad]
        one value per group, shared over the horizon (copied stage to stage like T, so the
        NLP stays banded). The plan's K: ``Solution.design["stiffness"]``, and
        ``Solution.sea``. Default none: K is the constant of ``sea``.
    stiffness_bounds
        ``(lower, upper)`` of the designed K [Nm/rad], > 0, lower < upper: scalars or one
        value per group. The deflection limit then binds through ``|tau| / K``.
    stiffness_groups
        Joints (indices or names) sharing one K, e.g. ``[[0, 1, 2, 3], [4, 5, 6]]``; joints
        in no group keep the K of ``sea``. Default: one group per joint.
    payload
        A rigid payload planned for, a :class:`pga_casadi.Payload` on a frame of the robot
        (:meth:`pga_casadi.Payload.attach`: its constants fold into the inverse dynamics, one
        compiled library per payload). ``Solution.payload`` records it.

    Raises
    ------
    ValueError
        For bad arguments, naming the argument (or the joint): ``N < 2``, a negative
        ``inner_points``, an unknown ``solver`` or objective, a non-positive ``T``, bad
        ``T_bounds``, limits of the wrong shape or sign, ``threads < 1``, no velocity limit
        for the ruckig guess, an unknown design name, stiffness bounds not positive or not
        increasing, a joint in two stiffness groups, a payload that is not a
        :class:`pga_casadi.Payload`, an unknown payload frame, both ``payload`` and
        ``inverse_dynamics``.
    InfeasibleLimits
        If the data contradict the limits before solving: ``q_start`` or ``q_goal`` outside
        the joint range, boundary derivatives beyond their limits, or a boundary state whose
        motor velocity, spring torque, deflection or (at rest) holding torque exceeds its
        limit. It is also a ``ValueError``.
    TypeError
        If ``sea`` is not an :class:`SEAParameters`.
    """

    def __init__(
        self,
        robot: pc.RobotModel,
        sea: SEAParameters,
        q_start,
        q_goal=None,
        N: int = 50,
        objective: str | Mapping[str, float] = "time",
        T: float | None = None,
        T_bounds: Sequence[float] | None = None,
        position_limits: Sequence | None = None,
        velocity_limit="robot",
        acceleration_limit=None,
        jerk_limit=None,
        start_derivatives: Sequence | None = None,
        goal_derivatives: Sequence | None = None,
        inner_points: int = 0,
        guess_limits: Sequence | None = None,
        solver: str = "ipopt",
        solver_options: Mapping | None = None,
        compile: bool = True,
        cache_dir: str | os.PathLike | None = None,
        threads: int | None = None,
        inverse_dynamics: ca.Function | None = None,
        design: Sequence[str] = (),
        stiffness_bounds: Sequence | None = None,
        stiffness_groups: Sequence | None = None,
        payload: pc.Payload | None = None,
    ):
        arguments = {key: value for key, value in locals().items()
                     if key not in ("self", "__class__")}
        self._init(arguments)

    def _init(self, arguments: dict, shared: tuple | None = None) -> None:
        """Build the description from the constructor's ``arguments`` (nothing else: derived
        problems such as the coarse grid's are built the same way); ``shared``: the inverse
        dynamics and the stage point of a problem with the same model, to reuse."""
        self._arguments = dict(arguments)
        a = self._arguments
        robot, sea, N, inner_points, solver = (a[k] for k in ("robot", "sea", "N",
                                                              "inner_points", "solver"))
        check_sea(robot, sea)
        n = robot.n
        if isinstance(N, bool) or int(N) != N or N < 2:
            raise ValueError(f"N must be an integer >= 2, got {N}")
        if int(inner_points) != inner_points or inner_points < 0:
            raise ValueError(f"inner_points must be an integer >= 0, got {inner_points}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.robot, self.sea, self.n, self.N = robot, sea, n, int(N)
        self.inner_points = int(inner_points)
        self.q_start = _joint_positions(a["q_start"], n, "q_start")
        self.q_goal = None if a["q_goal"] is None else _joint_positions(a["q_goal"], n, "q_goal")
        self.weights = _objective_weights(a["objective"])
        self.start_derivatives = self._derivatives(a["start_derivatives"], "start_derivatives")
        self.goal_derivatives = self._derivatives(a["goal_derivatives"], "goal_derivatives",
                                                  allow_free=True)
        self._goal_free = np.isnan(self.goal_derivatives[:, 0])

        T, T_bounds = a["T"], a["T_bounds"]
        if T is not None:
            T = float(T)
            if not np.isfinite(T) or T <= 0:
                raise ValueError(f"T must be a positive duration, got {T}")
        elif "time" not in self.weights and T_bounds is None:
            raise ValueError("without a time weight in the objective, give a fixed duration T "
                             "or T_bounds")
        self.T_fixed = T
        if T_bounds is not None:
            T_bounds = tuple(float(v) for v in T_bounds)
            if len(T_bounds) != 2 or not 0 < T_bounds[0] < T_bounds[1]:
                raise ValueError(f"T_bounds must be (lower, upper) with 0 < lower < upper, "
                                 f"got {T_bounds}")
        self.T_bounds = T_bounds

        self.limits = limit_tools.collect(robot, sea, a["position_limits"], a["velocity_limit"],
                                          a["acceleration_limit"], a["jerk_limit"])
        self.guess_limits = self._guess_limits(a["guess_limits"])
        self.solver = solver
        self.solver_options = {**DEFAULT_SOLVER_OPTIONS[solver],
                               **dict(a["solver_options"] or {})}
        # a typo surfaces here, naming the key, not at the first solve
        check_solver_options(solver, {k: v for k, v in self.solver_options.items()
                                      if k not in PLANNER_OPTIONS})
        objective_scale(self.solver_options.get("objective_scale", 1.0))
        self.compile, self.cache_dir = bool(a["compile"]), a["cache_dir"]
        threads = a["threads"]
        self.threads = int(threads) if threads is not None else (os.cpu_count() or 1)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.payload = _payload(robot, a["payload"])
        inverse_dynamics = a["inverse_dynamics"]
        if self.payload is not None and inverse_dynamics is not None:
            raise ValueError("give either payload or inverse_dynamics: the payload folds into "
                             "the inverse dynamics the problem builds")
        self._set_design(a["design"], a["stiffness_bounds"], a["stiffness_groups"])
        if shared is not None:
            inverse_dynamics, self.point = shared
        else:
            if inverse_dynamics is None:
                model = robot if self.payload is None else self.payload.attach(robot)
                inverse_dynamics = pc.inverse_dynamics(model, order=2)
            #: the symbols of one point of the motion and the signals on them (ocp.terms)
            self.point = StagePoint(robot, sea, inverse_dynamics,
                                    (self._K_fixed, self._G) if self._n_design else None)
        self._id = inverse_dynamics
        self._point = flat_maps(robot, sea, self._id)
        # the user's terms (ocp.terms), in the order they were added
        self._path, self._at, self._integrals, self._via_q, self._goal_pose = [], [], [], [], None
        self._end_terms = []
        self._check_data()
        self._solver = None
        self._coarse = {}  # the coarse-grid problems of coarse_guess, by N
        self.build_seconds, self.compiled = float("nan"), False
        self.refinements = 0

    # --- signals and terms (the problem description) -----------------------------------------

    def __getattr__(self, name):
        # the signals of one stage point (ocp.terms.SIGNALS) read as problem.q, problem.u, ...
        if name in SIGNALS and "point" in self.__dict__:
            return getattr(self.__dict__["point"], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def frame(self, name: str) -> Frame:
        """The frame ``name`` of the robot at one stage point.

        Parameters
        ----------
        name : str
            A frame of the robot's Pinocchio model (e.g. ``"panda_hand_tcp"``) or a joint name.

        Returns
        -------
        ocp.terms.Frame
            ``position``, ``rotation``, ``velocity``, ``angular_velocity``, ``acceleration``,
            ``jerk``: expressions of the stage point, from the high-order forward kinematics.

        Raises
        ------
        ValueError
            For an unknown frame or one fixed to the base.
        """
        return self.point.frame(name)

    def subject_to(self, constraint, at=None, name: str | None = None) -> None:
        """Add a constraint on the signals (:mod:`ocp.terms`).

        Parameters
        ----------
        constraint
            An SX comparison, elementwise (``hand.position[2] >= 0.3``,
            ``ca.sumsqr(hand.velocity) <= 1.0``, ``problem.q[0] == 0.2``) or
            :func:`ocp.bounded` ``(lower, expr, upper)``.
        at : None, "start", "end" or float
            None: a path constraint, on the whole motion (imposed at the points of the
            motor-side limits and kept between them by :meth:`solve`); else a point
            constraint at the start, the end, or the node nearest to that fraction of the
            duration (in [0, 1]).
        name : str, optional
            Its name in :meth:`Solution.verify` and in errors (default ``constraint<i>``).

        Raises
        ------
        ValueError
            Naming the constraint: not a comparison of the signals, symbols of something
            else, ``at`` outside [0, 1]. :class:`InfeasibleLimits` if the fixed start or goal
            state already violates it.
        """
        name = name or f"constraint{len(self._path) + len(self._at)}"
        if any(term["name"] == name for term in self._path + self._at) or name in self.limits:
            raise ValueError(f"a constraint named '{name}' exists already")
        c = parse_constraint(constraint, name)
        self._check_symbols(c.expr, name)
        if np.any(np.isnan(c.lower)) or np.any(np.isnan(c.upper)) or np.any(c.lower > c.upper):
            raise ValueError(f"constraint '{name}' has NaN bounds or lower > upper")
        term = {"name": name, "expr": c.expr, "lower": c.lower, "upper": c.upper,
                "at": self._fraction(at, name)}
        self._check_fixed_nodes(term)
        (self._path if at is None else self._at).append(term)
        self._changed()

    def via(self, at: float, q=None, frame: str | None = None, position=None,
            name: str | None = None) -> None:
        """Pass through a via-point at the node nearest to the fraction ``at`` of the duration.

        Parameters
        ----------
        at : float
            Fraction of the duration, in [0, 1].
        q : array_like, shape (n,), optional
            Joint positions there (a bound on that node's q).
        frame : str, optional
            Or a frame whose origin is at ``position`` there (a point constraint).
        position : array_like, shape (3,), optional
            The frame origin's position [m], base frame.
        name : str, optional
            Its name in reports and errors.

        Raises
        ------
        ValueError
            Naming the via-point for a fraction outside [0, 1], both or none of ``q`` and
            ``frame``, wrong sizes, or q outside the joint range.
        """
        name = name or f"via{len(self._via_q) + len(self._at)}"
        s = self._fraction(at, name)
        if s is None or (q is None) == (frame is None):
            raise ValueError(f"via-point '{name}': give the fraction 'at' and either q or "
                             "frame with position")
        if q is not None:
            q = _joint_positions(q, self.n, f"via-point '{name}' q")
            lo, hi = self.limits["q"]
            if np.any((q < lo) | (q > hi)):
                j = int(np.argmax((q < lo) | (q > hi)))
                raise InfeasibleLimits(f"via-point '{name}': joint '{self.robot.joint_names[j]}'"
                                       f" at {q[j]:.6g} is outside its range", {"q": 0.0})
            self._via_q.append({"name": name, "q": q, "at": s})
            self._changed()
            return
        p = np.asarray(position, dtype=float).reshape(-1) if position is not None else None
        if p is None or p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"via-point '{name}': position must be 3 finite numbers [m]")
        self.subject_to(self.frame(frame).position == ca.DM(p), at=s, name=name)

    def goal(self, frame: str, position, rotation=None, q_guess=None) -> None:
        """A Cartesian goal at T, the joint goal free (build the problem with ``q_goal=None``).

        Parameters
        ----------
        frame : str
            The frame whose origin reaches the goal.
        position : array_like, shape (3,)
            Its position at T [m], base frame.
        rotation : array_like, shape (3, 3), optional
            Its rotation at T (else free).
        q_guess : array_like, shape (n,), optional
            Joint positions at the goal for the guesses and the scaling; default
            :meth:`inverse_kinematics` from q_start.

        Raises
        ------
        ValueError
            If the problem has a ``q_goal`` or a goal already, for wrong sizes or a rotation
            that is not one, and if the inverse kinematics fails.
        """
        if self.q_goal is not None or self._goal_pose is not None:
            raise ValueError("goal(): the problem has a q_goal or a goal; build it with "
                             "q_goal=None and give one goal")
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError("goal position must be 3 finite numbers [m]")
        R = None
        if rotation is not None:
            R = np.asarray(rotation, dtype=float)
            if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or \
                    np.linalg.det(R) < 0:
                raise ValueError("goal rotation must be a 3x3 rotation matrix")
        f = self.frame(frame)
        q_guess = self._inverse_kinematics(f, p, R, self.q_start) if q_guess is None else \
            _joint_positions(q_guess, self.n, "q_guess")
        self._goal_pose = {"frame": frame, "position": p, "rotation": R, "q_guess": q_guess}
        self.q_goal = q_guess  # for the guesses and the scaling; the goal q stays free
        self.subject_to(f.position == ca.DM(p), at="end", name="goal_position")
        if R is not None:  # R_goal^T R = I, by its skew part (3 rows; exact near the goal)
            E = ca.mtimes(ca.DM(R).T, f.rotation)
            self.subject_to(ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
                            == 0, at="end", name="goal_rotation")

    def inverse_kinematics(self, frame: str, position, rotation=None, q0=None) -> np.ndarray:
        """Joint positions that put a frame at a pose: Levenberg-Marquardt on the position error
        and the skew part of ``R^T R(q)``, kept in the joint range.

        Parameters
        ----------
        frame : str
            The frame.
        position : array_like, shape (3,)
            Its origin [m], base frame.
        rotation : array_like, shape (3, 3), optional
            Its axes (else free).
        q0 : array_like, shape (n,), optional
            Where the iteration starts (default q_start).

        Returns
        -------
        numpy.ndarray
            Shape (n,).

        Raises
        ------
        ValueError
            Naming the frame if no solution is found from q0 (residual above 1e-9).
        """
        f = self.frame(frame)
        p = np.asarray(position, dtype=float).reshape(3)
        R = None if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        x0 = self.q_start if q0 is None else _joint_positions(q0, self.n, "q0")
        return self._inverse_kinematics(f, p, R, x0)

    def _inverse_kinematics(self, frame: Frame, p: np.ndarray, R, x0) -> np.ndarray:
        q = self.point.q
        g = frame.position - ca.DM(p)
        if R is not None:
            E = ca.mtimes(ca.DM(R).T, frame.rotation)
            g = ca.vertcat(g, E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])
        residual = ca.Function("ik", [q], [g, ca.jacobian(g, q)])
        lo, hi = self.limits["q"]
        x = np.clip(np.array(x0, dtype=float), lo, hi)
        r = np.asarray(residual(x)[0]).reshape(-1)
        damping = 1e-3
        for _ in range(500):  # Levenberg-Marquardt: a step is taken only if it lowers |r|
            if np.linalg.norm(r) < 1e-12:
                break
            J = np.asarray(residual(x)[1])
            step = np.linalg.solve(J.T @ J + damping * np.eye(self.n), -J.T @ r)
            trial = np.clip(x + step, lo, hi)
            r_trial = np.asarray(residual(trial)[0]).reshape(-1)
            if np.linalg.norm(r_trial) < np.linalg.norm(r):
                x, r, damping = trial, r_trial, max(damping / 3, 1e-12)
            else:
                damping *= 4
                if damping > 1e8:
                    break
        err = float(np.linalg.norm(np.asarray(residual(x)[0])))
        if R is not None:
            R_q = np.asarray(ca.Function("R", [q], [frame.rotation])(x))
            err = max(err, float(np.linalg.norm(R_q - R)))
        if err > 1e-9:
            raise ValueError(f"inverse kinematics: no joint positions within the range put "
                             f"frame '{frame.name}' at the pose from the start point (residual "
                             f"{err:.3g}); start from other joint positions (q0, q_guess)")
        return x

    def integral(self, expr) -> dict:
        """The term ``int_0^T expr dt``, for :meth:`minimize` (composite Simpson rule over the
        points of every interval).

        Parameters
        ----------
        expr : casadi.SX
            A scalar expression of the stage point's signals.

        Returns
        -------
        dict
            The term, to pass to :meth:`minimize`.

        Raises
        ------
        ValueError
            If ``expr`` is not a scalar SX of this problem's signals.
        """
        e = self._scalar_term(expr, "integral")
        return {"integral": e}

    def at_end(self, expr) -> dict:
        """The term ``expr(T)``, a scalar expression of the state at T, for :meth:`minimize`
        (e.g. ``ca.sumsqr(hand.velocity)`` at the end of a throw).

        Parameters
        ----------
        expr : casadi.SX
            A scalar expression of the stage point's signals that does not depend on the
            fourth derivative of q (the state at T: q, dq, ddq, d3q and what follows from
            them, e.g. tau, dtau, theta, dtheta, frames).

        Returns
        -------
        dict
            The term, to pass to :meth:`minimize`.

        Raises
        ------
        ValueError
            If ``expr`` is not a scalar SX of this problem's signals, or depends on d4q.
        """
        e = self._scalar_term(expr, "at_end")
        if ca.depends_on(e, self.point.d4q):
            raise ValueError("at_end: the expression depends on d4q (jumps at T); use the state "
                             "at T: q, dq, ddq, d3q and what follows from them")
        return {"end": e}

    def minimize(self, term, weight: float = 1.0) -> None:
        """Add ``weight`` times a term to the objective.

        Parameters
        ----------
        term : {"time", "energy", "jerk"} or dict
            A built-in term (as ``objective=``), :meth:`integral` ``(expr)`` or
            :meth:`at_end` ``(expr)``.
        weight : float
            Its weight, finite and >= 0.

        Raises
        ------
        ValueError
            For an unknown term, a weight that is not finite and >= 0, or time with a fixed T.
        """
        weight = float(weight)
        if not np.isfinite(weight) or weight < 0:
            raise ValueError(f"minimize: the weight must be finite and >= 0, got {weight}")
        if isinstance(term, str):
            if term not in OBJECTIVES:
                raise ValueError(f"minimize: unknown term {term!r}; use {OBJECTIVES} or "
                                 "problem.integral(expr)")
            if term == "time" and self.T_fixed is not None:
                raise ValueError("minimize('time'): the problem has a fixed T")
            if weight > 0:
                self.weights[term] = self.weights.get(term, 0.0) + weight
        elif isinstance(term, dict) and "integral" in term:
            if weight > 0:
                self._integrals.append((weight, term["integral"]))
        elif isinstance(term, dict) and "end" in term:
            if weight > 0:
                self._end_terms.append((weight, term["end"]))
        else:
            raise ValueError(f"minimize: unknown term {term!r}; use {OBJECTIVES} or "
                             "problem.integral(expr)")
        self._changed()

    def _changed(self) -> None:
        """A term was added: the NLP and the coarse-grid problems are built anew."""
        self._solver, self._coarse = None, {}

    def _scalar_term(self, expr, name: str) -> ca.SX:
        """``expr`` if it is a scalar SX of this problem's signals (the terms of the objective)."""
        if not isinstance(expr, ca.SX) or expr.numel() != 1:
            raise ValueError(f"{name} needs a scalar casadi.SX expression of the problem's "
                             f"signals, got {type(expr).__name__} of shape "
                             f"{getattr(expr, 'shape', ())}")
        self._check_symbols(expr, name)
        return expr

    def _check_symbols(self, expr: ca.SX, name: str) -> None:
        ours = {v.name() for v in ca.symvar(self.point.symbols)}
        try:
            ca.Function("check", [self.point.symbols], [expr])
        except RuntimeError:
            other = sorted({v.name() for v in ca.symvar(expr)} - ours) or "another problem's"
            raise ValueError(f"'{name}' depends on symbols that are not this problem's signals "
                             f"({other}); build it from problem.q, problem.frame(...), ...") \
                from None
        if expr.shape[1] != 1 or expr.shape[0] == 0:
            raise ValueError(f"'{name}' must be a non-empty column, got shape {expr.shape}")

    def _fraction(self, at, name: str):
        if at is None:
            return None
        if isinstance(at, str):
            if at not in ("start", "end"):
                raise ValueError(f"'{name}': at must be 'start', 'end' or a fraction in [0, 1], "
                                 f"got {at!r}")
            return 0.0 if at == "start" else 1.0
        s = float(at)
        if not 0.0 <= s <= 1.0:
            raise ValueError(f"'{name}': at = {s} is outside the motion (a fraction of the "
                             "duration in [0, 1])")
        return s

    def _node(self, s: float) -> int:
        return int(round(s * self.N))

    def _goal_fixed(self) -> bool:
        return self.q_goal is not None and self._goal_pose is None and \
            not self._goal_free.any() and not self._n_design

    def _check_fixed_nodes(self, term: dict) -> None:
        """A constraint the fixed start (or fixed goal) state already violates is an error."""
        if ca.depends_on(term["expr"], self.point.free_at_fixed_state):
            return  # depends on the fourth derivative or the stiffness: not fixed at a node
        fixed = [("start", self.q_start, self.start_derivatives, 0.0)]
        if self._goal_fixed():
            fixed.append(("goal", self.q_goal, self.goal_derivatives, 1.0))
        f = ca.Function("c", [self.point.symbols], [term["expr"]])
        for label, q, d, s in fixed:
            if term["at"] is not None and term["at"] != s:
                continue
            v = np.concatenate([q, *d, np.zeros(self.n + self._n_design)])
            value = np.asarray(f(v)).reshape(-1)
            excess = limit_tools.violation(value, term["lower"], term["upper"])
            if excess > 1e-9 * (1 + np.max(np.abs(value))):
                raise InfeasibleLimits(f"constraint '{term['name']}' is violated by the {label} "
                                       f"state (by {excess:.6g})", {term["name"]: excess})

    # --- data ---------------------------------------------------------------------------------

    def _set_design(self, design, stiffness_bounds, stiffness_groups) -> None:
        """The design variables: ``self.design`` (names), the stiffness groups as the (n, n_g)
        0/1 matrix ``self._G`` with ``K = K_fixed + G K_g`` (``K_fixed``: the stiffness of
        the joints in no group, 0 elsewhere), ``self.stiffness_bounds`` ((n_g,), (n_g,)) and
        ``self._n_design = n_g`` (0 without design)."""
        names = (design,) if isinstance(design, str) else tuple(design or ())
        for name in names:
            if name not in DESIGN:
                raise ValueError(f"unknown design variable {name!r}; choose from {DESIGN}")
        if len(set(names)) != len(names):
            raise ValueError(f"design lists a name twice: {names}")
        self.design = names
        n, joint_names = self.n, self.robot.joint_names
        self._G, self._K_fixed, self.stiffness_bounds, self._n_design = None, None, None, 0
        if "stiffness" not in names:
            if stiffness_bounds is not None or stiffness_groups is not None:
                raise ValueError("stiffness_bounds and stiffness_groups need "
                                 "design=('stiffness',)")
            return
        if stiffness_groups is None:
            groups = [[j] for j in range(n)]
        else:
            groups, seen = [], set()
            for g, group in enumerate(stiffness_groups):
                members = [group] if isinstance(group, (str, int, np.integer)) else list(group)
                if not members:
                    raise ValueError(f"stiffness_groups[{g}] is empty")
                idx = []
                for j in members:
                    if isinstance(j, str):
                        if j not in joint_names:
                            raise ValueError(f"stiffness_groups[{g}]: no joint '{j}' in robot "
                                             f"'{self.robot.name}' (joints {joint_names})")
                        j = joint_names.index(j)
                    elif isinstance(j, bool) or int(j) != j or not 0 <= j < n:
                        raise ValueError(f"stiffness_groups[{g}]: joint index {j!r} not in "
                                         f"0..{n - 1}")
                    if int(j) in seen:
                        raise ValueError(f"stiffness_groups: joint '{joint_names[int(j)]}' "
                                         "is in two groups")
                    seen.add(int(j))
                    idx.append(int(j))
                groups.append(idx)
        n_g = len(groups)
        if stiffness_bounds is None or len(stiffness_bounds) != 2:
            raise ValueError("design=('stiffness',) needs stiffness_bounds=(lower, upper) "
                             "[Nm/rad], scalars or one value per group")
        lo, hi = (joint_vector(b, n_g, f"stiffness_bounds {side} (one per group)", "positive")
                  for b, side in zip(stiffness_bounds, ("lower", "upper")))
        if np.any(lo >= hi):
            g = int(np.argmax(lo >= hi))
            raise ValueError(f"stiffness_bounds of group {g} (joints "
                             f"{[joint_names[j] for j in groups[g]]}): lower {lo[g]} is not "
                             f"below upper {hi[g]} (a fixed stiffness belongs in sea)")
        G = np.zeros((n, n_g))
        for g, idx in enumerate(groups):
            G[idx, g] = 1.0
        self._G, self._n_design = G, n_g
        self._K_fixed = np.where(G.any(axis=1), 0.0, self.sea.stiffness)
        self.stiffness_bounds = (lo, hi)
        self.stiffness_groups = groups

    def _stiffness_start(self) -> np.ndarray:
        """Initial value (and scale) of the designed stiffnesses: per group the mean stiffness
        of ``sea`` over its joints, clipped into the bounds."""
        mean = self._G.T @ self.sea.stiffness / self._G.sum(axis=0)
        return np.clip(mean, *self.stiffness_bounds)

    def _derivatives(self, value, name: str, allow_free: bool = False) -> np.ndarray:
        """(dq, ddq, d3q) as a (3, n) array; with ``allow_free`` an entry None leaves that
        derivative free (NaN here)."""
        if value is None:
            return np.zeros((3, self.n))
        if len(value) != 3:
            raise ValueError(f"{name} must be (dq, ddq, d3q), got {len(value)} entries")
        out = np.full((3, self.n), np.nan)
        for i, v in enumerate(value):
            if v is None and allow_free:
                continue
            out[i] = joint_vector(v, self.n, f"{name}[{i}]")
        return out

    def _guess_limits(self, guess_limits):
        if guess_limits is not None:
            if len(guess_limits) != 3:
                raise ValueError("guess_limits must be (velocity, acceleration, jerk)")
            return tuple(joint_vector(v, self.n, f"guess_limits[{i}]", "positive")
                         for i, v in enumerate(guess_limits))
        if "dq" not in self.limits:
            raise ValueError("the ruckig guess needs a velocity limit: give velocity_limit or "
                             "guess_limits")
        v = self.limits["dq"][1]
        a = self.limits["ddq"][1] if "ddq" in self.limits else 4.0 * v
        j = self.limits["d3q"][1] if "d3q" in self.limits else 25.0 * a
        return v, a, j

    def _check_data(self):
        """Reject data no trajectory can satisfy, before building anything."""
        names = self.robot.joint_names
        lo, hi = self.limits["q"]
        for label, q in (("q_start", self.q_start), ("q_goal", self.q_goal)):
            if q is None:  # a Cartesian goal: the joint goal is free
                continue
            bad = (q < lo) | (q > hi)
            if np.any(bad):
                j = int(np.argmax(bad))
                raise InfeasibleLimits(
                    f"{label} is outside the joint limits at joint '{names[j]}': "
                    f"{q[j]:.6g} not in [{lo[j]:.6g}, {hi[j]:.6g}]",
                    {"q": float(max(lo[j] - q[j], q[j] - hi[j]))})
        for label, d in (("start_derivatives", self.start_derivatives),
                         ("goal_derivatives", self.goal_derivatives)):
            for i, key in enumerate(("dq", "ddq", "d3q")):
                if key in self.limits:
                    excess = np.abs(d[i]) - self.limits[key][1]
                    if np.any(excess > 0):
                        j = int(np.argmax(excess))
                        raise InfeasibleLimits(f"{label}: {key} of joint '{names[j]}' exceeds its "
                                               f"limit by {excess[j]:.6g}", {key: float(excess[j])})
        # At the ends the spring holds the link: with the boundary state and q'''' = 0 the
        # spring torque, motor velocity (and, at rest, the holding motor torque) are fixed.
        for label, q, d in (("q_start", self.q_start, self.start_derivatives),
                            ("q_goal", self.q_goal, self.goal_derivatives)):
            if q is None or np.isnan(d).any():  # a free goal: the state at T is not fixed
                continue
            values = self._point_values(q, d)
            rest = not np.any(d)
            keys = ("dtheta", "spring_torque", "deflection")
            if self._n_design:
                # K free: at rest u, tau and theta' (0) do not depend on K, and the deflection
                # tau / K is smallest at the upper bounds; otherwise the solver decides
                if not rest:
                    continue
                K_hi = self._K_fixed + self._G @ self.stiffness_bounds[1]
                values["deflection"] = values["spring_torque"] / K_hi
            for key in keys + (("u",) if rest else ()):
                if key in self.limits:
                    excess = np.abs(values[key]) - self.limits[key][1]
                    if np.any(excess > 0):
                        j = int(np.argmax(excess))
                        raise InfeasibleLimits(
                            f"at {label} the {key} of joint '{names[j]}' is {values[key][j]:.6g}, "
                            f"beyond its limit {self.limits[key][1][j]:.6g}",
                            {key: float(excess[j])})

    def _point_values(self, q, d, d4q=None) -> dict:
        d4q = np.zeros(self.n) if d4q is None else d4q
        args = [q, d[0], d[1], d[2], d4q]
        out = self._point(*args)
        names = self._point.name_out()
        values = {name: np.asarray(v).reshape(-1) for name, v in zip(names, out, strict=True)}
        values.update(zip(FLAT_INPUTS, args, strict=True))
        return constraint_values(values, self.sea)

    # --- the NLP ------------------------------------------------------------------------------

    def _sample_points(self) -> tuple[list, np.ndarray]:
        """The sigma_j in [0, 1) of every interval where all motor-side rows are imposed
        (sigma = 1 adds u alone), and the composite-Simpson weights of the energy over all of
        them, sigma = 1 included (they sum to 1)."""
        m = self.inner_points
        if ("energy" in self.weights or self._integrals) and m % 2 == 0:
            m += 1  # Simpson's rule needs an even number of sub-intervals: add the midpoint
        c = np.ones(m + 2)
        c[1:-1:2], c[2:-1:2] = 4.0, 2.0
        return [j / (m + 1) for j in range(m + 1)], c / (3.0 * (m + 1))

    def _stage_functions(self) -> dict:
        """Everything about one stage k < N of this description (:func:`ocp.stages.stage_functions`)."""
        return stages.stage_functions(
            self.n, self.N, self._D, self.limits, self.weights, self.T_fixed, self._n_design,
            self._sample_points(), self._user_rows(), self._point_function,
            bool(self._integrals), bool(self._goal_free.any() or self._goal_pose is not None),
            self._goal_free)

    def _point_function(self, names, energy: bool, physical: bool = False) -> ca.Function:
        """y = (z = (q, p1, p2, p3), w, T) -> (rows, e): the motor-side rows ``names`` stacked,
        each divided by its limit, and ``e = T |u|^2`` (the energy integrand times T; 0 when
        the energy is not in the objective). ``physical``: the same of the physical inputs
        v = (q, q', q'', q''', q''''), with ``e = |u|^2``. With the stiffness designed, the
        n_g group stiffnesses K_g [Nm/rad] follow (in y or v), and ``K = K_fixed + G K_g``."""
        n, nd = self.n, self._n_design
        if physical:
            y = ca.SX.sym("v", 5 * n + nd)
            args, T = [y[i * n:(i + 1) * n] for i in range(5)], 1
            K_g = y[5 * n:]
        else:
            y = ca.SX.sym("y", 5 * n + 1 + nd)
            z, w, T = y[:4 * n], y[4 * n:5 * n], y[5 * n]
            args = [z[:n]] + [z[i * n:(i + 1) * n] / T ** i for i in range(1, 4)] + [w / T ** 4]
            K_g = y[5 * n + 1:]
        K = ca.DM(self._K_fixed) + ca.mtimes(ca.DM(self._G), K_g) if nd else None
        flat = flat_map_expressions(self.robot, self.sea, *args, inverse_dynamics=self._id,
                                    stiffness=K)
        values = constraint_values({**dict(zip(FLAT_INPUTS, args, strict=True)), **flat}, self.sea,
                                   stiffness=K)
        rows = [values[name] / ca.DM(self.limits[name][1]) for name in names]
        # the user's rows and integrands: expressions of the stage point's symbols
        own = ca.vertcat(*args, K_g)
        user = self._user_rows()
        if user["n"]:
            rows.append(ca.substitute(user["expr"], self.point.symbols, own))
        e = ca.SX(0)
        if energy:
            w_u = self.weights.get("energy", 0.0) if self._integrals else 1.0
            e = w_u * ca.sumsqr(values["u"]) if w_u else ca.SX(0)
            for weight, f in self._integrals:
                e = e + weight * ca.substitute(f, self.point.symbols, own)
            e = T * e
        return ca.Function("ocp_point_physical" if physical else "ocp_point", [y],
                           [ca.vertcat(*rows) if rows else ca.SX(0, 1), e], ["y"], ["rows", "e"],
                           {"cse": True})

    def _user_rows(self) -> dict:
        """The user's constraints as rows of the point function: ``expr`` (the path
        constraints, then the point constraints, each divided by its largest finite bound
        magnitude, or 1), their scaled ``lower``/``upper``, ``path`` and ``at`` (node ->
        indices), ``varying`` (depends on the fourth derivative or the designed K: not fixed
        at a node with a fixed state) and ``scale``."""
        exprs, lo, hi, path, at, varying, scales = [], [], [], [], {}, [], []
        i = 0
        for term in self._path + self._at:
            bounds = np.abs(np.stack([term["lower"], term["upper"]]))
            bounds[~np.isfinite(bounds)] = 0.0
            scale = np.max(bounds, axis=0)
            scale[scale == 0] = 1.0
            m = term["expr"].shape[0]
            exprs.append(term["expr"] / ca.DM(scale))
            lo.append(term["lower"] / scale)
            hi.append(term["upper"] / scale)
            scales.append(scale)
            varying += [bool(ca.depends_on(term["expr"][r], self.point.free_at_fixed_state))
                        for r in range(m)]
            idx = list(range(i, i + m))
            if term["at"] is None:
                path += idx
            else:
                at.setdefault(self._node(term["at"]), []).extend(idx)
            i += m
        return {"n": i, "expr": ca.vertcat(*exprs) if exprs else ca.SX(0, 1),
                "lower": np.concatenate(lo) if lo else np.zeros(0),
                "upper": np.concatenate(hi) if hi else np.zeros(0),
                "path": path, "at": at, "varying": varying,
                "scale": np.concatenate(scales) if scales else np.zeros(0)}

    def _boundary_functions(self, nx: int) -> tuple[ca.Function, ca.Function]:
        """Rows ``x_0 - start`` and ``x_N - goal`` (:func:`ocp.nlp.boundary_functions`)."""
        return nlp.boundary_functions(nx, self.n, self._D, self.T_fixed, self.q_start,
                                      self.start_derivatives, self.q_goal, self.goal_derivatives,
                                      self._goal_free, self._goal_pose is None)

    def _end_term(self, xN):
        """The weighted end terms of :meth:`at_end` at the last node (0 without)."""
        if not self._end_terms:
            return 0
        n, D, nd = self.n, self._D, self._n_design
        x = ca.SX.sym("x", xN.shape[0])
        z = D[:4 * n] * x[:4 * n]
        T = D[4 * n] * x[4 * n] if self.T_fixed is None else ca.DM(self.T_fixed)
        kd = 4 * n + int(self.T_fixed is None)
        state = [z[:n]] + [z[r * n:(r + 1) * n] / T ** r for r in range(1, 4)]
        own = ca.densify(ca.vertcat(*state, ca.SX.zeros(n, 1), D[kd:kd + nd] * x[kd:kd + nd]))
        e = sum(w * ca.substitute(f, self.point.symbols, own) for w, f in self._end_terms)
        return ca.Function("ocp_end", [x], [e])(xN)


    def _time_term(self, x0):
        if "time" not in self.weights or self.T_fixed is not None:
            return 0
        return self.weights["time"] * self._D[4 * self.n] * x0[4 * self.n]

    def _build(self):
        """Variables, constraints, objective and derivatives of the NLP, built once: the
        stage functions of this description, the NLP of :mod:`ocp.nlp`, the solver of
        :mod:`ocp.backends`."""
        t0 = time.perf_counter()
        if self.q_goal is None:
            raise ValueError("q_goal=None needs a Cartesian goal: call problem.goal(frame, "
                             "position) before solving")
        N = self.N
        self._D = self._scale()  # from the description, on this grid
        fns = self._stage_functions()
        nx, nu = fns["nx"], fns["nu"]
        start, goal = self._boundary_functions(nx)
        # bounds of g, which rows are equalities (for fatrop), per stage row -> index in g
        self._lbg, self._ubg, equality, self._g_index = nlp.row_layout(
            fns, N, start.size1_out(0), goal.size1_out(0))
        self._fns, self._warm, self._accurate = fns, None, None
        # simple bounds: q at the inner nodes, T
        self._lbx, self._ubx = self._variable_bounds(nx, nu)

        opts = dict(self.solver_options)
        structured = opts.pop("structured_derivatives", True)
        scale = objective_scale(opts.pop("objective_scale", 1.0))
        if self.solver == "fatrop":
            opts.update(structure_detection="auto", equality=equality.tolist())
        end_term = self._end_term if self._end_terms else None
        self.compiled = False
        self._point_rows = fns["point"]  # the refinement's check (_tighten): compiled below
        if not structured:
            eval_map = fns["eval_sx"].map(N)
        else:
            functions, self.compiled = backends.point_functions(
                fns["point"], fns["physical"], fns["point_pattern"], fns["point_derivatives"],
                self.compile, self.cache_dir)
            self._point_rows = functions[0]
            stage = dict(zip(("eval", "jac", "hess"), fns["stage_functions"](*functions)))
            maps = {name: (f.map(N, "thread", self.threads) if self.threads > 1 else f.map(N))
                    for name, f in stage.items()}
            eval_map = maps["eval"]
        if scale == AUTO:
            scale = self._barrier_scale(eval_map, start, goal, end_term, opts)
        self._objective_scale = scale
        if self.solver == "fatrop" and "fatrop.tol" not in opts:
            opts["fatrop.tol"] = RELATIVE_TOLERANCE * scale
        if not structured:
            V = ca.SX.sym("V", N * (nx + nu) + nx)
            f, g = nlp.stage_nlp(V, eval_map, fns, start, goal, N, self._time_term,
                                 end_term, self._objective_scale)
            problem = {"x": V, "f": f, "g": g}
            derivatives = None
        else:
            problem, derivatives = nlp.structured_nlp(
                maps, fns, start, goal, N, self._time_term, end_term, self._objective_scale,
                lagrangian_gradient=self.solver == "fatrop")
        self._equality = equality

        def with_derivatives(derivatives) -> dict:
            if derivatives is None:
                return dict(opts)
            return {**opts, **backends.derivative_options(self.solver, derivatives)}

        self._solver = backends.nlp_solver(self.solver, problem, with_derivatives(derivatives))
        # the re-solves' dual warm start (nlp.row_scaled) scales the rows of their solver only:
        # the first solve has no multipliers to start at, and the scale costs it time per call
        self._row_scaled = self.solver in backends.ROW_SCALED
        if self._row_scaled:
            problem, derivatives = nlp.row_scaled(problem, derivatives)
        self._nlp_args = (problem, with_derivatives(derivatives))
        self.build_seconds = time.perf_counter() - t0

    def _barrier_scale(self, eval_map, start, goal, end_term, opts: dict) -> float:
        """The objective scale of ``"objective_scale": "auto"`` (:func:`ocp.objective_scale.
        barrier_scale`): from the number of inequality rows and bounded variables, the
        solver's initial barrier parameter and the objective at the ruckig guess."""
        fns, N = self._fns, self.N
        V = ca.MX.sym("V", N * (fns["nx"] + fns["nu"]) + fns["nx"])
        f, _ = nlp.stage_nlp(V, eval_map, fns, start, goal, N, self._time_term, end_term, 1.0)
        x0 = np.clip(self._initial_point(self.ruckig_guess()), self._lbx, self._ubx)
        objective = float(ca.Function("reference_objective", [V], [f])(x0))
        inequalities = int(np.sum(self._lbg < self._ubg)
                           + np.sum((self._lbx < self._ubx) & (np.isfinite(self._lbx)
                                                               | np.isfinite(self._ubx))))
        mu_init = float(opts.get(f"{self.solver}.mu_init", MU_INIT[self.solver]))
        return barrier_scale(inequalities, mu_init, objective)

    def _variable_bounds(self, nx: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
        n, N = self.n, self.N
        D = self._D
        lo_x, hi_x = np.full((N + 1, nx), -np.inf), np.full((N + 1, nx), np.inf)
        lo_x[1:N, :n], hi_x[1:N, :n] = self.limits["q"]  # q has scale 1
        if self._goal_pose is not None:  # the goal q is free in the joint range
            lo_x[N, :n], hi_x[N, :n] = self.limits["q"]
        for via in self._via_q:
            k = self._node(via["at"])
            if k == 0 or (k == N and self._goal_pose is None):
                raise ValueError(f"via-point '{via['name']}' is at the start or the goal, "
                                 "which q_start / q_goal fix already")
            lo_x[k, :n] = hi_x[k, :n] = via["q"]
        if self.T_fixed is None:
            if self.T_bounds is not None:
                lo, hi = self.T_bounds
            else:  # from the kinematic minimum time, whatever the guess
                T_ruckig = self.ruckig_guess().T
                lo, hi = 0.5 * T_ruckig, 20.0 * T_ruckig
            lo_x[:, 4 * n], hi_x[:, 4 * n] = lo / D[4 * n], hi / D[4 * n]
        if self._n_design:  # every stage's copy of K_g
            kd = 4 * n + int(self.T_fixed is None)
            lo_x[:, kd:nx] = self.stiffness_bounds[0] / D[kd:nx]
            hi_x[:, kd:nx] = self.stiffness_bounds[1] / D[kd:nx]
        lo_u, hi_u = np.full((N, nu), -np.inf), np.full((N, nu), np.inf)
        return (np.r_[np.hstack([lo_x[:N], lo_u]).reshape(-1), lo_x[N]],
                np.r_[np.hstack([hi_x[:N], hi_u]).reshape(-1), hi_x[N]])


    # --- solving ------------------------------------------------------------------------------

    def build(self) -> Problem:
        """Build the solver now, as the first :meth:`solve` would: the derivatives compiled
        (or loaded from the cache, :mod:`ocp.compiled`).

        The compile waits on the compiler's processes, so problems built in threads compile
        side by side.

        Returns
        -------
        Problem
            This problem, built.
        """
        if self._solver is None:
            self._build()
        return self

    def ruckig_guess(self, minimum_duration: float | None = None) -> Guess:
        """The ruckig trajectory between the boundary states, sampled on this grid.

        Under the ``guess_limits`` (module :mod:`ocp.guess`); free goal derivatives are taken
        as zero.

        Parameters
        ----------
        minimum_duration : float, optional
            Stretches the trajectory to at least this long [s]; ignored when the problem has a
            fixed T, to which the duration is stretched.

        Returns
        -------
        Guess
            On the N intervals of the problem.

        Raises
        ------
        ValueError
            If the fixed T is shorter than the fastest motion under the kinematic limits, or
            ruckig fails (:func:`ocp.ruckig_guess`).
        """
        d0, d1 = self.start_derivatives, np.nan_to_num(self.goal_derivatives)
        v, a, j = self.guess_limits
        if self.T_fixed is not None:
            minimum_duration = self.T_fixed
        guess = ruckig_guess((self.q_start, d0[0], d0[1]), (self.q_goal, d1[0], d1[1]), self.N,
                             v, a, j, minimum_duration)
        if self.T_fixed is not None and abs(guess.T - self.T_fixed) > 1e-9 * self.T_fixed:
            raise ValueError(f"the fixed duration T = {self.T_fixed} s is shorter than the "
                             f"fastest motion under the kinematic limits ({guess.T:.6g} s)")
        return guess

    def on_grid(self, N: int) -> Problem:
        """The same problem (arguments and terms) on another grid, built from its arguments.

        Parameters
        ----------
        N : int
            Intervals of the grid.

        Returns
        -------
        Problem
            Of the same class; it shares the model's functions (inverse dynamics, stage point),
            nothing else.
        """

        other = object.__new__(type(self))
        Problem._init(other, {**self._arguments, "N": int(N)}, shared=(self._id, self.point))
        other.weights = dict(self.weights)
        other._path, other._at = list(self._path), list(self._at)
        other._integrals, other._via_q = list(self._integrals), list(self._via_q)
        other._end_terms = list(self._end_terms)
        other._goal_pose = self._goal_pose
        if self._goal_pose is not None:
            other.q_goal = self._goal_pose["q_guess"]
        return other

    def coarse_guess(self, N: int | None = None) -> Guess:
        """The plan of this problem on a coarser grid, sampled on this grid.

        The same problem with ``N`` intervals is solved from its default guess; its plan
        (exact polynomials between its nodes) gives the state at this grid's nodes and, on
        each interval, the fourth derivative of the coarse interval holding its midpoint.
        When this N is a multiple of the coarse one, the guess satisfies the chain exactly and
        the kinematic limits (the Bernstein coefficients of a sub-interval lie in the hull of
        the interval's); the motor-side rows hold at the coarse points. The coarse solve is
        cheap (a fifth of the intervals) and leaves the fine solver the last iterations
        (benchmark in docs/elastic-joint-planning.md). Designed stiffnesses start from their
        initial value, not from the coarse plan's.

        Parameters
        ----------
        N : int, optional
            Intervals of the coarse grid, ``2 <= N <= self.N``; default
            ``max(2, round(self.N / COARSE_FACTOR))``.

        Returns
        -------
        Guess
            On this problem's grid with ``source = "coarse"``, or the linear guess (after a
            warning naming the coarse solver's status) if the coarse problem does not solve.
            Its ``solve_seconds`` is the time of the coarse solve and the sampling [s].

        Raises
        ------
        ValueError
            If ``N`` is not an integer in ``[2, self.N]``.
        """
        if N is None:
            N = max(2, round(self.N / COARSE_FACTOR))
        if int(N) != N or not 2 <= N <= self.N:
            raise ValueError(f"the coarse grid needs 2 <= N <= {self.N} intervals, got {N}")
        coarse = self._coarse.get(int(N))
        if coarse is None:  # the same problem on the coarse grid, built once
            coarse = self.on_grid(int(N))
            coarse._build()
            self._coarse[int(N)] = coarse
        t0 = time.perf_counter()
        try:
            plan = coarse.solve(refine=False)
        except OCPFailed as err:
            warnings.warn(f"the coarse grid (N = {N}) did not solve ({err.status}); starting "
                          "from the linear guess", stacklevel=2)
            guess = self.linear_guess()
            guess.solve_seconds = time.perf_counter() - t0
            return guess
        t = np.linspace(0.0, plan.T, self.N + 1)
        nodes = plan.evaluate(t)
        d4q = plan.evaluate(0.5 * (t[:-1] + t[1:]))["d4q"]
        x = np.stack([nodes[name] for name in ("q", "dq", "ddq", "d3q")], axis=1)
        return Guess(QuarticTrajectory.on_grid(plan.T, x, d4q), "coarse",
                     solve_seconds=time.perf_counter() - t0)

    def linear_guess(self, T: float | None = None) -> Guess:
        """Straight line from ``q_start`` to ``q_goal``, at rest at both ends (:func:`ocp.linear_guess`).

        Parameters
        ----------
        T : float, optional
            Duration [s]; defaults to the fixed T or the shortest at which the line keeps the
            ``guess_limits`` (velocity, acceleration, jerk) of every joint
            (:func:`ocp.guess.line_duration`).

        Returns
        -------
        Guess
            On the N intervals of the problem.
        """
        if T is None:
            T = self.T_fixed if self.T_fixed is not None else line_duration(
                self.q_start, self.q_goal, self.guess_limits)
        return linear_guess(self.q_start, self.q_goal, self.N, T)

    def solve(self, guess: str | Guess | None = None, refine: bool = True) -> Solution:
        """Solve the problem from an initial guess.

        The solver is built on the first call (``build_seconds``, ``compiled``).

        Parameters
        ----------
        guess : {"linear", "ruckig", "coarse"} or Guess
            The initial guess: :meth:`linear_guess`, :meth:`ruckig_guess`,
            :meth:`coarse_guess` (the plan of a coarser grid; its solve time is counted in the
            solution's ``solve_seconds``) or a :class:`Guess` on the problem's grid (N
            intervals, n joints). Default :data:`DEFAULT_GUESS` of the solver: the faster
            one on the SEA-bound task in ``benchmarks/ocp.py``.
        refine : bool
            Keep the nonlinear path constraints (motor-side limits, the user's) on the
            continuous motion: after the solve, check them on a grid :data:`REFINE_GRID`
            times finer and, where one is exceeded, tighten it at that interval's points and
            re-solve warm (:meth:`_tighten`), until none is (at most :data:`MAX_REFINEMENTS`
            re-solves; ``Solution.refinements`` says how many). fatrop's re-solves stop at a
            looser dual tolerance (:data:`ocp.backends.REFINE_TOLERANCE`): since the
            refinement only tightens, the first solve's objective bounds the refined optimum
            from below, and where the refined objective lies more than :data:`REFINE_GAP`
            above it one accurate re-solve follows. The kinematic limits hold on the whole
            motion by construction (Bernstein bounds).

        Returns
        -------
        Solution
            The plan, verified at the nodes.

        Raises
        ------
        OCPFailed
            With the solver's status and the worst constraint violations at the last iterate
            (the iterate as ``err.solution``), if the solver does not report success or if the
            returned plan violates a constraint at a node (by more than
            :data:`NODE_TOLERANCE` of the limit).
        ValueError
            If ``guess`` is an unknown string or a :class:`Guess` of another N or n.
        TypeError
            If ``guess`` is neither a string nor a :class:`Guess`.
        """
        if self.q_goal is None:
            raise ValueError("q_goal=None needs a Cartesian goal: call problem.goal(frame, "
                             "position) before solving")
        if guess is None:
            guess = DEFAULT_GUESS[self.solver]
        if isinstance(guess, str):
            if guess == "ruckig":
                guess = self.ruckig_guess()
            elif guess == "linear":
                guess = self.linear_guess()
            elif guess == "coarse":
                guess = self.coarse_guess()
            else:
                raise ValueError(f"guess must be one of {GUESSES} or an ocp.Guess, got {guess!r}")
        if not isinstance(guess, Guess):
            raise TypeError(f"guess must be one of {GUESSES} or an ocp.Guess, got {type(guess)}")
        if guess.N != self.N or guess.trajectory.n != self.n:
            raise ValueError(f"guess has N = {guess.N}, n = {guess.trajectory.n}; the problem has "
                             f"N = {self.N}, n = {self.n}")
        if self._solver is None:
            self._build()
        x0 = np.clip(self._initial_point(guess), self._lbx, self._ubx)  # a guess may touch them
        t0 = time.perf_counter()
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        iterations = 0

        def run(solver, start, multipliers=None):
            """One solve from ``start`` (a previous result's multipliers too, if given: for
            fatrop's re-solves through the rows' scale, :func:`ocp.nlp.row_scaled`)."""
            nonlocal iterations
            scaled = self._row_scaled and solver is not self._solver
            warm, c = {}, np.ones(lbg.size)
            if multipliers is not None and scaled:
                warm["p"] = nlp.warm_row_scale(multipliers["lam_g"], self._equality,
                                               backends.WARM_MULTIPLIER_FLOOR)
                c = np.exp(warm["p"])
            elif multipliers is not None:
                warm = {"lam_g0": multipliers["lam_g"], "lam_x0": multipliers["lam_x"]}
            result = solver(x0=start, lbx=self._lbx, ubx=self._ubx, lbg=c * lbg, ubg=c * ubg,
                            **warm)
            if scaled:  # the multipliers and rows of the unscaled NLP
                result = {**result, "lam_g": ca.DM(c) * result["lam_g"],
                          "g": result["g"] / ca.DM(c)}
            stats = solver.stats()
            iterations += int(stats.get("iter_count", 0))
            return result, stats

        def plan(result, stats) -> Solution:
            return self._solution(np.asarray(result["x"]).reshape(-1), stats,
                                  time.perf_counter() - t0 + guess.solve_seconds,
                                  float(result["f"]) / self._objective_scale)

        if refine:
            self._start_warm_solver()
        result, stats = run(self._solver, x0)
        solution = plan(result, stats)
        self._check_nodes(solution)
        self.refinements = 0
        first_objective, accurate = solution.objective, True
        while refine and self.refinements < MAX_REFINEMENTS:
            if self._tighten(solution, lbg, ubg):
                solver, accurate_next = self._warm_solver(), self.solver != "fatrop"
            elif accurate or _gap(solution.objective, first_objective) <= REFINE_GAP:
                break
            else:  # the early-stopped re-solves left too much of the objective: once accurately
                solver, accurate_next = self._accurate_resolver(), True
            self.refinements += 1
            previous = result
            result, stats = run(solver, previous["x"], previous)
            accurate = accurate_next
            if not stats.get("success", False):  # a warm start can mislead: once more, cold
                result, stats = run(self._solver, previous["x"])
                accurate = True
                if not stats.get("success", False):
                    worst = solution.verify(REFINE_GRID, relative=True)
                    name = max(worst, key=worst.get)
                    err = OCPFailed(
                        f"the plan exceeds '{name}' between the points by {worst[name]:.2e} of "
                        "its bound, and the re-solve with that limit tightened there failed: "
                        "use a finer grid (N) or more inner_points, or solve(refine=False) for "
                        "the plan that holds at the points only", self._status(stats),
                        {name: worst[name]}, iterations)
                    err.solution = solution
                    raise err
            solution = plan(result, stats)
            if not accurate and self._node_violation(solution) > NODE_TOLERANCE:
                # the early stop left a row outside its bound at a node: finish accurately
                result, stats = run(self._accurate_resolver(), result["x"], result)
                accurate = True
                solution = plan(result, stats)
            self._check_nodes(solution)
        solution.iterations = iterations
        solution.refinements = self.refinements
        return solution

    def _status(self, stats: dict) -> str:
        return backends.solver_status(self.solver, stats)

    def _check_nodes(self, solution: Solution) -> None:
        """Raise OCPFailed unless the solver succeeded and the plan keeps every constraint at
        the nodes (within :data:`NODE_TOLERANCE` of the limit)."""
        worst = solution.verify(samples=1)
        if not solution.success:
            hint = FATROP_HINT if self.solver == "fatrop" else ""
            err = OCPFailed(f"{self.solver} did not find a solution{hint}", solution.status,
                            worst, solution.iterations)
            err.solution = solution
            raise err
        if self._node_violation(solution, worst) > NODE_TOLERANCE:
            err = OCPFailed(f"{self.solver} reported success but the plan violates a constraint "
                            "at a node", solution.status, worst, solution.iterations)
            err.solution = solution
            raise err

    def _node_violation(self, solution: Solution, worst: dict | None = None) -> float:
        """The plan's worst violation at the nodes in units of each limit (``worst``: its
        ``verify(samples=1)`` if computed already)."""
        worst = solution.verify(samples=1) if worst is None else worst
        return max((v / self._limit_scale(k) for k, v in worst.items()), default=0.0)

    def _tighten(self, solution: Solution, lbg: np.ndarray, ubg: np.ndarray) -> bool:
        """Adaptive refinement of the nonlinear path constraints (motor-side and user): on a
        grid :data:`REFINE_GRID` times finer, where a row of interval k leaves its bound by more
        than :data:`REFINE_TRIGGER` (in units of the bound), move that row's bounds at the
        points of interval k (its stage's, and the next stage's first) inwards by
        :data:`REFINE_FACTOR` times the overshoot measured between the points (at least by the
        excess). Returns whether any bound moved.

        The points between which the motion overshoots its sampled values are where the
        limit binds; tightening them by the measured overshoot keeps the continuous motion
        within the limit after the warm re-solve (the overshoot changes little). The plan's
        rows on the fine grid come from here, the bounds move in :func:`ocp.nlp.tighten`.
        """
        fns = self._fns
        n_p, J = fns["n_point_rows"], fns["n_points"]
        if n_p == 0 or J == 0:
            return False
        R, N, T = REFINE_GRID, self.N, solution.T
        fine = solution.motion_on_intervals(R)
        m = fine["t"].size
        # the point function's y = (q, p1, p2, p3, w, T, K_g), p_r = T^r d^r q / dt^r: the
        # compiled rows of the solver (not an independent evaluation: verify() is that)
        y = [fine[name] * T ** r for r, name in enumerate(FLAT_INPUTS)] + [np.full((m, 1), T)]
        if self._n_design:
            y.append(np.tile(solution.design["stiffness"], (m, 1)))
        rows = np.asarray(self._point_rows.map(m)(np.hstack(y).T)[0]).T.reshape(N, R + 1, n_p)
        return nlp.tighten(rows, fns, self._g_index, lbg, ubg, R, REFINE_TRIGGER, REFINE_FACTOR)

    def _accurate_resolver(self):
        """The solver of an accurate re-solve from a previous solution and its multipliers:
        for fatrop the re-solves' NLP (its rows scaled, :func:`ocp.nlp.row_scaled`) at the
        first solve's tolerance, built at its first use; else the first solve's solver."""
        if not self._row_scaled:
            return self._solver
        if self._accurate is None:
            self._accurate = backends.nlp_solver(self.solver, *self._nlp_args)
        return self._accurate

    def _warm_solver(self):
        """The solver of the re-solves: the same NLP, started from the previous solution and
        its multipliers; fatrop's stops at a looser dual tolerance
        (:func:`ocp.backends.nlp_solver`, :data:`ocp.backends.REFINE_TOLERANCE`). Built here,
        or taken from the thread of :meth:`_start_warm_solver` (its error raised here)."""
        if isinstance(self._warm, Future):  # failed: None, built again at the next call
            future, self._warm = self._warm, None
            self._warm = future.result()
        if self._warm is None:
            self._warm = self._build_warm_solver()
        return self._warm

    def _build_warm_solver(self):
        return backends.nlp_solver(self.solver, *self._nlp_args, warm=True,
                                   objective_scale=self._objective_scale)

    def _start_warm_solver(self) -> None:
        """Build the re-solves' solver in a thread while the first solve runs, if the problem
        has rows that the refinement may tighten and it is not built yet. CasADi releases
        the GIL in both, and the construction (``casadi.nlpsol``, O(N^2) in CasADi's fatrop
        interface) then costs the first solve little of its time instead of adding to it
        (``benchmarks/results/cold_start.md``, the warm run's solve)."""
        if self._warm is not None or not self._fns["n_point_rows"] or not self._fns["n_points"]:
            return
        pool = ThreadPoolExecutor(1, thread_name_prefix="ocp-warm-solver")
        self._warm = pool.submit(self._build_warm_solver)
        pool.shutdown(wait=False)  # the thread ends with the construction

    def _limit_scale(self, name: str) -> float:
        for term in self._path + self._at:
            if term["name"] == name:
                b = np.abs(np.concatenate([term["lower"], term["upper"]]))
                b = b[np.isfinite(b) & (b > 0)]
                return float(np.max(b)) if b.size else 1.0
        return limit_tools.family_scale(name, self.limits)

    def _scale(self) -> np.ndarray:
        """Scale of the variables of one stage ``(q, p1, p2, p3, [T], w)``, so that the solver
        sees O(1) numbers: 1 for positions, the largest |p_r| (r = 1..3) and |w| of the ruckig
        trajectory per derivative order, and its duration for T. Without it w ~ 1e4 for the
        Panda, and IPOPT's Hessian regularisation swamps its curvature (slow crawling towards
        the optimum)."""
        n = self.n
        g = self.ruckig_guess()
        powers = g.T ** np.arange(5)
        order = [max(1.0, float(np.max(np.abs(g.trajectory.nodes[:, r]))) * powers[r]) if r else 1.0
                 for r in range(4)]
        order.append(max(1.0, float(np.max(np.abs(g.trajectory.d4q))) * powers[4]))
        T = [g.T] if self.T_fixed is None else []
        K = self._stiffness_start() if self._n_design else []
        return np.concatenate([np.repeat(order[:4], n), T, K, np.full(n, order[4])])

    def _initial_point(self, guess: Guess) -> np.ndarray:
        """The guess as the solver's (scaled, stage-ordered) variables (:func:`ocp.nlp.initial_point`)."""
        K_start = self._stiffness_start() if self._n_design else None
        return nlp.initial_point(guess.trajectory.nodes, guess.trajectory.d4q, guess.T, self._D, self.T_fixed,
                                 K_start)

    def _solution(self, V: np.ndarray, stats: dict, solve_time: float, objective: float):
        n, N = self.n, self.N
        D = self._D
        kd = 4 * n + (1 if self.T_fixed is None else 0)
        nx = kd + self._n_design
        XU = V[:N * (nx + n)].reshape(N, nx + n) * D[None, :]
        X = np.vstack([XU[:, :nx], V[N * (nx + n):] * D[None, :nx]])
        T = float(X[0, 4 * n]) if self.T_fixed is None else self.T_fixed
        nodes = X[:, :4 * n].reshape(N + 1, 4, n) / (T ** np.arange(4))[None, :, None]
        success = bool(stats.get("success", False))
        status = self._status(stats)
        sea, point, design = self.sea, self._point, {}
        if self._n_design:  # the plan's springs: K_g of stage 0 (all copies are equal)
            K_g = X[0, kd:nx]
            sea = replace(self.sea, stiffness=self._K_fixed + self._G @ K_g)
            point = flat_maps(self.robot, sea, self._id)
            design = {"stiffness": K_g, "stiffness_groups": self.stiffness_groups}
        return Solution(
            robot=self.robot, sea=sea, limits=self.limits,
            trajectory=QuarticTrajectory.on_grid(T, nodes, XU[:, nx:] / T ** 4), status=status,
            success=success,
            objective=objective, iterations=int(stats.get("iter_count", -1)),
            solve_seconds=solve_time, point_function=point, payload=self.payload, design=design,
            constraints=self._solution_constraints(X[0, kd:nx] if self._n_design else None),
        )

    def _solution_constraints(self, K_g) -> list:
        """The user's constraints for :meth:`Solution.verify`: name, the function of one point
        ``(q, dq, ddq, d3q, d4q) -> values`` (the designed K folded in), bounds, and the time
        of a point constraint as a node index (None: a path constraint)."""
        p = self.point
        motion = ca.vertcat(p.q, p.dq, p.ddq, p.d3q, p.d4q)
        out = []
        for term in self._path + self._at:
            expr = term["expr"]
            if K_g is not None:
                expr = ca.substitute(expr, p.stiffness_groups, ca.DM(K_g))
            out.append({"name": term["name"], "lower": term["lower"], "upper": term["upper"],
                        "function": ca.Function("user_constraint", [motion], [expr]),
                        "node": None if term["at"] is None else self._node(term["at"])})
        return out

class PointToPoint(Problem):
    """The motion from ``q_start`` to ``q_goal`` in joint space: a :class:`Problem` preset.

    Parameters
    ----------
    robot, sea, q_start, q_goal, N
        As :class:`Problem`, with ``q_goal`` required.
    options
        The other arguments of :class:`Problem`.

    Raises
    ------
    ValueError
        As :class:`Problem`, and for ``q_goal=None``.
    TypeError
        For an argument :class:`Problem` does not take.
    """


    def __init__(self, robot: pc.RobotModel, sea: SEAParameters, q_start, q_goal, N: int = 50,
                 **options):
        if q_goal is None:
            raise ValueError("PointToPoint needs q_goal; for a Cartesian goal use ocp.Problem "
                             "with problem.goal(frame, position)")
        unknown = set(options) - set(inspect.signature(Problem.__init__).parameters)
        if unknown:
            raise TypeError(f"PointToPoint got unexpected arguments {sorted(unknown)}")
        super().__init__(robot, sea, q_start, q_goal, N, **options)
