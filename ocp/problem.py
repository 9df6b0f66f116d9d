"""Point-to-point optimal control of a robot with series elastic actuators (IPOPT or fatrop).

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
(:meth:`PointToPoint._scale`).

**Stage order.** The variables are ordered stage by stage, ``(x_0, u_0, x_1, u_1, ..., x_N)``
with ``x_k = (q, p1, p2, p3, T)`` at node k (T copied from stage to stage by
``T_{k+1} = T_k``) and ``u_k = w`` on interval k, and the constraints likewise: the gap
``x_{k+1} - F(x_k, u_k)`` of stage k first, then its path constraints. Every path constraint
of stage k depends on (x_k, u_k) only, so the KKT matrix is banded and fatrop's Riccati
recursion applies (``solver="fatrop"``).

Path constraints, each normalised by its limit so that every row is O(1):

* joint position, velocity, acceleration and jerk limits on the whole of every interval: the
  polynomial d^r q / dt^r lies in the convex hull of its Bernstein coefficients, which are
  linear in (p, w) (:func:`bernstein_inner`); bounding them is sufficient. The first and the
  last coefficient are node values: they are rows (simple bounds for q) at the inner nodes
  only, since the boundary conditions fix the nodes 0 and N;
* motor velocity |theta'| and spring torque |tau| or deflection |theta - q| = |tau| / K at
  the inner nodes and at ``inner_points`` equally spaced points inside every interval (at
  the nodes 0 and N they are constants of the boundary state, checked before solving);
* the motor torque u depends on q'''', which jumps at the nodes, so |u| <= u_max is imposed
  at both ends of every interval (t_k^+ and t_{k+1}^-) and at the inner points.

The motor-side rows are the expensive part (the flat map, i.e. inverse dynamics of order 2, at
2N points or more). Their exact Jacobian and Hessian are assembled stage by stage from the
derivatives of one sample point (:meth:`PointToPoint._stage_functions`), compiled to C once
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

import copy
import os
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from math import comb, factorial

import casadi as ca
import numpy as np

import pga_casadi as pc
from pga_casadi import parameters as inertial
from pga_casadi.validation import joint_vector

from .compiled import compile_functions
from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, linear_guess, ruckig_guess
from .integrator_chain import transition
from .objective_scale import objective_scale
from .sea import FLAT_INPUTS, SEAParameters, check_sea, constraint_values, flat_map_expressions, flat_maps
from .solution import Solution

OBJECTIVES = ("time", "energy", "jerk")
KINEMATIC = ("q", "dq", "ddq", "d3q")  # limits on q^(r), r = 0..3: polynomials in t
MOTOR_SIDE = ("u", "dtheta", "spring_torque", "deflection")  # through the flat maps
SOLVERS = ("ipopt", "fatrop")
DESIGN = ("stiffness",)  # SEA constants that can be decision variables
GUESSES = ("linear", "ruckig", "coarse")
# the guess of solve() without one, per solver: fatrop's monotone barrier needs a start that
# meets the boundary states (from the linear guess it begins with a restoration phase)
DEFAULT_GUESS = {"ipopt": "linear", "fatrop": "ruckig"}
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
        # MUMPS with the AMD ordering instead of its automatic choice: on the SEA-bound Panda
        # task (N = 100) 48 instead of 67 iterations and 0.64x the solve time, alternating in
        # one run (benchmarks/results/sea_levers.md)
        "ipopt.mumps_pivot_order": 0,
    },
    "fatrop": {
        "print_time": False,
        "fatrop.print_level": 0,
        # fatrop's barrier is monotone: the objective times 1000 keeps its first barrier
        # problems near the optimum where thousands of rows are inequalities (ocp.objective_
        # scale; the SEA-bound Panda task converges instead of stopping at max_iter), and its
        # dual tolerance 1e-6 is then 1e-9 of the objective
        "objective_scale": 1000.0,
        "fatrop.tol": 1e-6,
        "fatrop.max_iter": 1000,
        # A small initial barrier parameter and slacks pushed little off their bounds keep a
        # good guess good (guess="coarse": 16 instead of 28 iterations on the Panda at N = 100)
        # and cost nothing from a cold start (26 instead of 34): benchmarks/ocp.py.
        "fatrop.mu_init": 1e-4,
        "fatrop.bound_push": 1e-6,
        "fatrop.bound_frac": 1e-6,
    },
}

# A node violation above this (in units of the limit) after "success" is a solver failure.
NODE_TOLERANCE = 1e-6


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


def _payload(robot: pc.RobotModel, payload, frame: str | None) -> tuple:
    """The payload as ``(pi, frame)``: its 10 inertial parameters in ``frame``
    (:mod:`pga_casadi.parameters`), or ``(None, None)`` without a payload.

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The robot carrying it.
    payload : None, (10,) array_like or (mass, offset)
        Pinocchio's dynamic parameters ``[m, m c, I about the frame origin]`` (kg, kg m,
        kg m^2), or a point mass ``mass`` [kg] at ``offset`` ((3,) [m]) in ``frame``.
    frame : str, optional
        A frame of the robot's Pinocchio model or a joint name; default the body frame of
        the last link (:func:`pga_casadi.parameters.payload_attachment`).

    Raises
    ------
    ValueError
        A payload of another form, a negative mass or an unphysical inertia, an unknown frame.
    """
    if payload is None:
        if frame is not None:
            raise ValueError("payload_frame needs a payload")
        return None, None
    if isinstance(payload, (tuple, list)) and len(payload) == 2:
        mass, offset = payload
        pi = inertial.payload_parameters(float(mass), offset)
    else:
        pi = inertial.check_physical(payload, "payload")
    inertial.payload_attachment(robot, frame)  # an unknown frame raises here
    return pi, frame


class PointToPoint:
    """Motion of ``robot`` with elastic joints ``sea`` from ``q_start`` to ``q_goal``.

    Parameters
    ----------
    robot, sea
        The robot (a :class:`pga_casadi.RobotModel`) and its actuators (:class:`SEAParameters`,
        with the motor-side limits ``torque_limit``, ``motor_velocity_limit`` and
        ``spring_torque_limit`` or ``deflection_limit``).
    q_start, q_goal
        Link positions at t = 0 and t = T (n-vectors).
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
        multiplies the NLP objective (:mod:`ocp.objective_scale`; default 1000 with fatrop,
        1 with IPOPT); the plan's ``objective`` is unscaled.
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
        A rigid payload planned for: its 10 inertial parameters in ``payload_frame``
        (Pinocchio's order, :func:`pga_casadi.parameters.payload_parameters`), or
        ``(mass [kg], offset (3,) [m])`` for a point mass. Its constants fold into the
        inverse dynamics (one compiled library per payload). ``Solution.payload`` records it.
    payload_frame
        A frame of the robot's Pinocchio model or a joint name; default the last link's body
        frame.

    Solving: :meth:`solve` returns a :class:`Solution` or raises :class:`OCPFailed`.
    After the first solve, ``build_time_s`` is the time spent building the solver and
    ``compiled`` tells whether the compiler ran (False: loaded from the cache, or fallback).

    Raises
    ------
    ValueError
        For bad arguments, naming the argument (or the joint): ``N < 2``, a negative
        ``inner_points``, an unknown ``solver`` or objective, a non-positive ``T``, bad
        ``T_bounds``, limits of the wrong shape or sign, ``threads < 1``, no velocity limit
        for the ruckig guess, an unknown design name, stiffness bounds not positive or not
        increasing, a joint in two stiffness groups, a payload with negative mass or of
        another size than 10, an unknown payload frame, both ``payload`` and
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
        q_goal,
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
        payload=None,
        payload_frame: str | None = None,
    ):
        check_sea(robot, sea)
        n = robot.n
        if int(N) != N or N < 2:
            raise ValueError(f"N must be an integer >= 2, got {N}")
        if int(inner_points) != inner_points or inner_points < 0:
            raise ValueError(f"inner_points must be an integer >= 0, got {inner_points}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.robot, self.sea, self.n, self.N = robot, sea, n, int(N)
        self.inner_points = int(inner_points)
        self.q_start = joint_vector(q_start, n, "q_start")
        self.q_goal = joint_vector(q_goal, n, "q_goal")
        self.weights = _objective_weights(objective)
        self.start_derivatives = self._derivatives(start_derivatives, "start_derivatives")
        self.goal_derivatives = self._derivatives(goal_derivatives, "goal_derivatives",
                                                  allow_free=True)
        self._goal_free = np.isnan(self.goal_derivatives[:, 0])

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

        self.limits = self._collect_limits(position_limits, velocity_limit, acceleration_limit,
                                           jerk_limit)
        self.guess_limits = self._guess_limits(guess_limits)
        self.solver = solver
        self.solver_options = {**DEFAULT_SOLVER_OPTIONS[solver], **dict(solver_options or {})}
        self.compile, self.cache_dir = bool(compile), cache_dir
        self.threads = int(threads) if threads is not None else (os.cpu_count() or 1)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.payload, self.payload_frame = _payload(robot, payload, payload_frame)
        if self.payload is not None and inverse_dynamics is not None:
            raise ValueError("give either payload or inverse_dynamics: the payload folds into "
                             "the inverse dynamics the problem builds")
        self._set_design(design, stiffness_bounds, stiffness_groups)
        if inverse_dynamics is None:
            model = robot if self.payload is None else inertial.with_payload(
                robot, self.payload, self.payload_frame)
            inverse_dynamics = pc.inverse_dynamics(model, order=2)
        self._id = inverse_dynamics
        self._point = flat_maps(robot, sea, self._id)
        self._check_data()
        self._solver = None
        self._coarse = {}  # the coarse-grid problems of coarse_guess, by N
        self.build_time_s, self.compiled = float("nan"), False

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

    def _collect_limits(self, position_limits, velocity_limit, acceleration_limit, jerk_limit):
        """Every limit as name -> (lower, upper) per joint (physical units)."""
        n, robot, sea = self.n, self.robot, self.sea
        limits = {}
        if position_limits is None:
            lo = robot.lower if robot.lower is not None else np.full(n, -np.inf)
            hi = robot.upper if robot.upper is not None else np.full(n, np.inf)
        else:
            if len(position_limits) != 2:
                raise ValueError("position_limits must be (lower, upper)")
            lo, hi = (np.asarray(v, dtype=float).reshape(-1) for v in position_limits)
            for name, v in (("lower", lo), ("upper", hi)):
                if v.shape != (n,):
                    raise ValueError(f"position_limits {name} must have {n} entries, got {v.shape}")
        lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        if np.any(lo >= hi):
            j = int(np.argmax(lo >= hi))
            raise ValueError(f"joint '{robot.joint_names[j]}': position lower limit {lo[j]} is not "
                             f"below the upper limit {hi[j]}")
        limits["q"] = (lo, hi)
        if isinstance(velocity_limit, str) and velocity_limit == "robot":
            velocity_limit = robot.velocity_limit
        for name, value in (("dq", velocity_limit), ("ddq", acceleration_limit),
                            ("d3q", jerk_limit), ("u", sea.torque_limit),
                            ("dtheta", sea.motor_velocity_limit),
                            ("spring_torque", sea.spring_torque_limit),
                            ("deflection", sea.deflection_limit)):
            if value is None or (isinstance(value, str) and value == "none"):
                continue
            bound = joint_vector(value, n, f"{name} limit", "positive")
            limits[name] = (-bound, bound)
        return limits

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
            if np.isnan(d).any():  # a free derivative: the state at T is not fixed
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
        if "energy" in self.weights and m % 2 == 0:
            m += 1  # Simpson's rule needs an even number of sub-intervals: add the midpoint
        c = np.ones(m + 2)
        c[1:-1:2], c[2:-1:2] = 4.0, 2.0
        return [j / (m + 1) for j in range(m + 1)], c / (3.0 * (m + 1))

    def _stage_functions(self) -> dict:
        """Everything about one stage k < N, in the scaled variables ``v = (x_k, u_k)``.

        Returns a dict with the gap matrix ``A`` (``x_{k+1} = A v``, exact chain), the row
        bounds, ``select``: the rows kept at stage 0, at the stages in between and at the last
        one (module docstring), and the Functions ``eval`` (v -> rows, e), ``jac`` (v -> rows, e,
        d rows / dv, de/dv) and ``hess`` (v, lam, sigma -> Hessian of lam^T rows + sigma e),
        with e the stage's share of the jerk and energy terms of the objective.

        The sample points of the interval see ``y_j = S_j v + c_j`` (affine: the exact chain),
        so with r(y) the rows of one point the stage Jacobian is ``dr/dy(y_j) S_j`` and the
        Hessian ``sum_j S_j^T H(y_j) S_j``: CasADi differentiates one point symbolically and
        the stage functions call those derivatives, instead of differentiating every point's
        expanded graph.
        """
        n, N, lim = self.n, self.N, self.limits
        has_T, nd = self.T_fixed is None, self._n_design
        nz, nx, nu = 4 * n, 4 * n + int(has_T) + nd, n
        kd = nz + int(has_T)  # the designed stiffnesses K_g: x[kd:nx], copied like T
        D = self._scale()
        In = np.eye(n)
        v = ca.SX.sym("v", nx + nu)
        z, w = D[:nz] * v[:nz], D[nx:] * v[nx:]
        T = D[nz] * v[nz] if has_T else ca.DM(self.T_fixed)

        # the gap x_{k+1} = A v (exact chain in normalised time; T_{k+1} = T_k)
        Phi, Gamma = transition(1.0 / N)
        A = np.zeros((nx, nx + nu))
        A[:nz, :nz] = np.kron(Phi, In) * D[None, :nz] / D[:nz, None]
        A[:nz, nx:] = np.kron(Gamma[:, None], In) * D[None, nx:] / D[:nz, None]
        if has_T:
            A[nz, nz] = 1.0
        A[kd:nx, kd:nx] = np.eye(nd)

        # kinematic rows: node values (inner nodes) and inner Bernstein coefficients
        rows, lo, hi, node_rows = [], [], [], []
        Y = ca.vertcat(z, w)
        size = 0
        for r, name in enumerate(KINEMATIC):
            if name not in lim:
                continue
            if r == 0:
                joints = np.flatnonzero(np.isfinite(lim[name][0]) | np.isfinite(lim[name][1]))
                scale, b_lo, b_hi = np.ones(n), lim[name][0], lim[name][1]
            else:
                joints, scale = np.arange(n), lim[name][1]
                b_lo, b_hi = -np.ones(n), np.ones(n)
                rows.append(z[r * n:(r + 1) * n] / (T ** r * ca.DM(scale)))
                node_rows.extend(range(size, size + n))
                lo.append(b_lo)
                hi.append(b_hi)
                size += n
            for row in bernstein_inner(r, N):
                coeff = ca.mtimes(np.kron(row[None, :], In), Y) / (T ** r * ca.DM(scale))
                rows.append(coeff[joints.tolist()])
                lo.append(b_lo[joints])
                hi.append(b_hi[joints])
                size += joints.size
        r_kin = ca.vertcat(*rows) if rows else ca.SX(0, 1)
        e_kin = ca.SX(0)
        if "jerk" in self.weights:
            a, b, h = z[3 * n:] / T ** 3, w / T ** 4, T / N
            e_kin = self.weights["jerk"] * h * ca.sum1(a * a + a * b * h + b * b * h * h / 3)
        n_kin = r_kin.shape[0]
        lam_k, sigma = ca.SX.sym("lam", n_kin), ca.SX.sym("sigma")
        kin = ca.Function("ocp_kinematic", [v], [r_kin, e_kin])
        kin_jac = ca.Function("ocp_kinematic_jac", [v], [r_kin, e_kin, ca.jacobian(r_kin, v),
                                                          ca.gradient(e_kin, v)])
        H_kin, g_kin = ca.hessian(ca.dot(lam_k, r_kin) + sigma * e_kin, v)
        kin_hess = ca.Function("ocp_kinematic_hess", [v, lam_k, sigma], [H_kin, g_kin])

        # motor-side rows at the sample points: one point's function and its derivatives
        names = [name for name in MOTOR_SIDE if name in lim]
        energy = self.weights.get("energy", 0.0)
        sigmas, simpson = self._sample_points()
        use_points = bool(names) or energy > 0
        points = sigmas + [1.0] if use_points else []
        S, c = [], []
        for s in points:
            P, G = transition(s / N)
            Sj = np.zeros((5 * n + 1 + nd, nx + nu))
            Sj[:nz, :nz] = np.kron(P, In) * D[None, :nz]
            Sj[:nz, nx:] = np.kron(G[:, None], In) * D[None, nx:]
            Sj[nz:nz + n, nx:] = np.diag(D[nx:])
            Sj[5 * n + 1:, kd:nx] = np.diag(D[kd:nx])
            cj = np.zeros(5 * n + 1 + nd)
            if has_T:
                Sj[5 * n, nz] = D[nz]
            else:
                cj[5 * n] = self.T_fixed
            S.append(ca.sparsify(ca.DM(Sj)))
            c.append(ca.DM(cj))
        point = self._point_function(names, energy > 0)
        n_p = point.size1_out(0)
        n_u = n if "u" in names else 0  # u comes first in MOTOR_SIDE
        for _ in points:
            lo.append(-np.ones(n_p))
            hi.append(np.ones(n_p))
        # Rows kept per stage. At sigma = 1 only u (the others are those of sigma = 0 of the
        # next stage), except at the last stage if the goal leaves a derivative free; at
        # stage 0 not the node rows and at sigma = 0 only u (constants of the start state).
        every = list(range(n_kin + len(sigmas) * n_p))
        end_u = list(range(n_kin + len(sigmas) * n_p, n_kin + len(sigmas) * n_p + n_u))
        end_all = list(range(n_kin + len(sigmas) * n_p, n_kin + len(points) * n_p))
        # With K free the motor-side rows at the nodes 0 and N depend on K: all are kept.
        node = set(node_rows) | (set() if nd else set(range(n_kin + n_u, n_kin + n_p)))
        middle = every + end_u if use_points else every
        last_all = self._goal_free.any() or nd
        last = every + (end_all if last_all else end_u) if use_points else every
        select = [[i for i in middle if i not in node], middle, last]
        weights = [energy * cj / N for cj in simpson]

        def rows(vm, point, point_jac=None):
            """The rows of a stage (and their Jacobian, given ``point_jac``)."""
            with_jac = point_jac is not None
            out = (kin_jac if with_jac else kin)(vm)
            r_parts, j_parts = [out[0]], [out[2]] if with_jac else None
            for Sj, cj in zip(S, c):
                res = (point_jac if with_jac else point)(ca.mtimes(Sj, vm) + cj)
                r_parts.append(res[0])
                if with_jac:
                    j_parts.append(ca.mtimes(res[1], Sj))
            return (ca.vertcat(*r_parts), ca.vertcat(*j_parts)) if with_jac else ca.vertcat(*r_parts)

        def objective(vm):
            e = kin(vm)[1]
            for j, (Sj, cj) in enumerate(zip(S, c)) if energy > 0 else ():
                e = e + weights[j] * point(ca.mtimes(Sj, vm) + cj)[1]
            return e

        def point_derivatives() -> list:
            """The point function, its Jacobian and its Lagrangian Hessian (what is compiled:
            it depends on the robot, the actuators and the limits, not on the grid).

            CasADi differentiates in the physical inputs v = (q, q', q'', q''', q''''), and
            the chain rule carries the derivatives to y = (q, p1, p2, p3, w, T) with
            v_r = p_r / T^r (p_4 = w): ``J_y = J_v D``, ``H_y = D^T H_v D + sum_i g_i
            d^2 v_i / dy^2`` (+ the terms of the explicit T in e = T |u|^2), D = dv/dy.
            Differentiating through T instead costs 1.2x the instructions (Panda).
            """
            physical = self._point_function(names, energy > 0, physical=True)
            vs, Ts = ca.SX.sym("v", 5 * n + nd), ca.SX.sym("T")  # (q, ..., q, K_g), T
            lam_p, mu = ca.SX.sym("lam", n_p), ca.SX.sym("mu")
            R, E = physical(vs)
            Hv, gv = ca.hessian(ca.dot(lam_p, R) + mu * Ts * E, vs)
            gE = ca.gradient(E, vs)
            inner = ca.Function("inner", [vs, Ts, lam_p, mu],
                                [R, E, ca.jacobian(R, vs), Hv, gv, gE])
            y = ca.SX.sym("y", 5 * n + 1 + nd)
            T = y[5 * n]
            blocks = [y[r * n:(r + 1) * n] for r in range(5)]  # p0..p3, w
            v = ca.vertcat(*[blocks[r] / T ** r for r in range(5)], y[5 * n + 1:])
            R, E, Jv, Hv, gv, gE = inner(v, T, lam_p, mu)
            scale = ca.vertcat(*[ca.repmat(T ** -r, n, 1) for r in range(5)])
            dT = ca.vertcat(*[-r * blocks[r] / T ** (r + 1) for r in range(5)])  # dv/dT
            # K_g passes through: D = d(v, K_g) / d(p, w, T, K_g)
            D = ca.blockcat([[ca.diag(scale), dT, ca.SX(5 * n, nd)],
                             [ca.SX(nd, 5 * n + 1), ca.SX.eye(nd)]])
            # sum_i g_i d2 v_i / dy2: only the (p_i, T) and (T, T) entries are nonzero
            TT = sum(r * (r + 1) * ca.dot(gv[r * n:(r + 1) * n], blocks[r]) / T ** (r + 2)
                     for r in range(5))
            pT = ca.vertcat(*[-r * gv[r * n:(r + 1) * n] / T ** (r + 1) for r in range(5)],
                            TT, ca.SX(nd, 1))  # column T of the second-order term
            eT = ca.DM.zeros(5 * n + 1 + nd, 1)
            eT[5 * n] = 1.0  # T's place in y
            second = ca.mtimes(pT, eT.T) + ca.mtimes(eT, pT.T) - TT * ca.mtimes(eT, eT.T)
            H = ca.mtimes([D.T, Hv, D]) + second
            if energy > 0:  # mu T E(v): the explicit T times v
                cross = ca.mtimes(D.T, mu * gE)
                H = H + ca.mtimes(cross, eT.T) + ca.mtimes(eT, cross.T)
            # the Lagrangian's gradient in y comes with the Hessian (forward over reverse
            # computes it anyway): fatrop needs it, and without it that would cost a Jacobian
            g = ca.mtimes(D.T, gv) + (mu * E * eT if energy > 0 else 0)
            jac = ca.Function("ocp_point_jac", [y], [R, ca.mtimes(Jv, D)], {"cse": True})
            hess = ca.Function("ocp_point_hess", [y, lam_p, mu], [H, g], {"cse": True})
            return [point, jac, hess]

        def stage_functions(point, point_jac, point_hess) -> list:
            """rows, (rows, Jacobian) and Lagrangian Hessian of a stage from the point's."""
            vm = ca.MX.sym("v", nx + nu)
            evaluate = ca.Function("ocp_stage", [vm], [rows(vm, point)], ["v"], ["rows"])
            jac = ca.Function("ocp_stage_jac", [vm], list(rows(vm, point, point_jac)), ["v"],
                              ["rows", "jac_rows"])
            lam, sig = ca.MX.sym("lam", n_r), ca.MX.sym("sigma")
            H, G = kin_hess(vm, lam[:n_kin], sig)
            for j, (Sj, cj) in enumerate(zip(S, c)):
                lam_j = lam[n_kin + j * n_p:n_kin + (j + 1) * n_p]
                Hj, gj = point_hess(ca.mtimes(Sj, vm) + cj, lam_j, sig * weights[j])
                H = H + ca.mtimes(Sj.T, ca.mtimes(Hj, Sj))
                G = G + ca.mtimes(Sj.T, gj)
            hess = ca.Function("ocp_stage_hess", [vm, lam, sig], [H, G], ["v", "lam", "sigma"],
                               ["hess", "grad"])
            return [evaluate, jac, hess]

        # the stage in plain SX (every point inlined): the rows of the tests' reference NLP,
        # and the objective, which CasADi differentiates (it is cheap: 0 for minimum time)
        rows_sx = rows(v, point)
        n_r = rows_sx.shape[0]
        return {"A": A, "lbg": np.concatenate(lo) if lo else np.zeros(0),
                "ubg": np.concatenate(hi) if hi else np.zeros(0), "select": select,
                "point": point, "point_derivatives": point_derivatives,
                "stage_functions": stage_functions,
                "eval_sx": ca.Function("ocp_stage_sx", [v], [rows_sx]),
                "objective": ca.Function("ocp_stage_objective", [v], [objective(v)]),
                "nx": nx, "nu": nu, "n_rows": n_r}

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
        e = T * ca.sumsqr(values["u"]) if energy else ca.SX(0)
        return ca.Function("ocp_point_physical" if physical else "ocp_point", [y],
                           [ca.vertcat(*rows) if rows else ca.SX(0, 1), e], ["y"], ["rows", "e"],
                           {"cse": True})

    def _boundary_functions(self, nx: int) -> tuple[ca.Function, ca.Function]:
        """Rows ``x_0 - start`` and ``x_N - goal`` (scaled; zero when satisfied). With T free
        the boundary p_i = T^i d^i q / dt^i depend on T."""
        n, D = self.n, self._scale()
        x = ca.SX.sym("x", nx)
        z = D[:4 * n] * x[:4 * n]
        T = D[4 * n] * x[4 * n] if self.T_fixed is None else ca.DM(self.T_fixed)

        def rows(q, d, free):
            out = [z[:n] - ca.DM(q)]
            out += [(z[(i + 1) * n:(i + 2) * n] - T ** (i + 1) * ca.DM(d[i])) / D[(i + 1) * n]
                    for i in range(3) if not free[i]]
            return ca.vertcat(*out)

        return (ca.Function("ocp_start", [x], [rows(self.q_start, self.start_derivatives,
                                                    np.zeros(3, bool))]),
                ca.Function("ocp_goal", [x], [rows(self.q_goal, self.goal_derivatives,
                                                   self._goal_free)]))

    def _nlp(self, V, stage_eval, fns, start, goal):
        """Objective and constraints (stage order, module docstring) for the variables V;
        ``stage_eval`` maps the stage rows over the N stages."""
        N, nx, nu = self.N, fns["nx"], fns["nu"]
        ns = nx + nu
        XU = ca.reshape(V[:N * ns], ns, N)
        X, xN = XU[:nx, :], V[N * ns:]
        gap = ca.horzcat(X[:, 1:], xN) - ca.mtimes(ca.sparsify(ca.DM(fns["A"])), XU)
        R = stage_eval(XU)
        E = fns["objective"].map(N)(XU)
        parts = []
        for k in range(N):
            parts += [gap[:, k]] + ([start(X[:, 0])] if k == 0 else [])
            parts.append(R[self._selection(fns, k), k])
        g = ca.vertcat(*parts, goal(xN))
        return self._objective_scale * (self._time_term(X[:, 0]) + ca.sum2(E)), g

    def _selection(self, fns, k: int) -> list:
        """Indices of the stage rows kept at stage k (``_stage_functions``)."""
        first, middle, last = fns["select"]
        return first if k == 0 else last if k == self.N - 1 else middle

    def _time_term(self, x0):
        if "time" not in self.weights or self.T_fixed is not None:
            return 0
        return self.weights["time"] * self._scale()[4 * self.n] * x0[4 * self.n]

    def _build(self):
        """Variables, constraints, objective and derivatives of the NLP, built once."""
        t0 = time.perf_counter()
        N = self.N
        fns = self._stage_functions()
        nx, nu = fns["nx"], fns["nu"]
        ns = nx + nu
        start, goal = self._boundary_functions(nx)
        n_start, n_goal = start.size1_out(0), goal.size1_out(0)
        # bounds of g and which rows are equalities (for fatrop), in the order of _nlp
        lb, ub, lo, hi, eq = fns["lbg"], fns["ubg"], [], [], []
        for k in range(N):
            sel = self._selection(fns, k)
            n_eq = nx + (n_start if k == 0 else 0)
            lo += [np.zeros(n_eq), lb[sel]]
            hi += [np.zeros(n_eq), ub[sel]]
            eq += [np.ones(n_eq, bool), np.zeros(len(sel), bool)]
        self._lbg = np.concatenate([*lo, np.zeros(n_goal)])
        self._ubg = np.concatenate([*hi, np.zeros(n_goal)])
        equality = np.concatenate([*eq, np.ones(n_goal, bool)])
        # simple bounds: q at the inner nodes, T
        self._lbx, self._ubx = self._variable_bounds(nx, nu)

        opts = dict(self.solver_options)
        structured = opts.pop("structured_derivatives", True)
        self._objective_scale = objective_scale(opts.pop("objective_scale", 1.0))
        if self.solver == "fatrop":
            opts.update(structure_detection="auto", equality=equality.tolist())
        self.compiled = False
        if not structured:
            V = ca.SX.sym("V", N * ns + nx)
            f, g = self._nlp(V, fns["eval_sx"].map(N), fns, start, goal)
            nlp = {"x": V, "f": f, "g": g}
        else:
            names = ("ocp_point", "ocp_point_jac", "ocp_point_hess")
            if self.compile:
                # the library's name: a hash of the point function's code (robot, actuators,
                # limits, objective terms), whatever the grid
                generator = ca.CodeGenerator("key.c")
                generator.add(fns["point"])
                result = compile_functions(fns["point_derivatives"], names, generator.dump(),
                                           "ocp_point", self.cache_dir)
                self.compiled = result.compiled
                functions = [result.functions[name] for name in names]
            else:
                functions = fns["point_derivatives"]()
            stage = dict(zip(("eval", "jac", "hess"), fns["stage_functions"](*functions)))
            maps = {name: (f.map(N, "thread", self.threads) if self.threads > 1 else f.map(N))
                    for name, f in stage.items()}
            nlp, extra = self._structured(maps, fns, start, goal)
            opts.update(extra)
        self._solver = ca.nlpsol("point_to_point", self.solver, nlp, opts)
        self.build_time_s = time.perf_counter() - t0

    def _variable_bounds(self, nx: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
        n, N = self.n, self.N
        D = self._scale()
        lo_x, hi_x = np.full((N + 1, nx), -np.inf), np.full((N + 1, nx), np.inf)
        lo_x[1:N, :n], hi_x[1:N, :n] = self.limits["q"]  # q has scale 1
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

    def _structured(self, maps, fns, start, goal):
        """The NLP with hand-assembled derivatives: the stage functions (mapped over the N
        stages) give the blocks, placed by stage (the Jacobian is block bidiagonal, the
        Hessian block diagonal)."""
        N, nx, nu, n_r = self.N, fns["nx"], fns["nu"], fns["n_rows"]
        ns = nx + nu
        V = ca.MX.sym("x", N * ns + nx)
        p = ca.MX.sym("p", 0)
        XU = ca.reshape(V[:N * ns], ns, N)
        X, xN = XU[:nx, :], V[N * ns:]
        f, g = self._nlp(V, maps["eval"], fns, start, goal)

        _, J = maps["jac"](XU)
        grad = ca.densify(ca.gradient(f, V))  # dense: the solvers copy a dense gradient
        grad_f = ca.Function("nlp_grad_f", [V, p], [f, grad], ["x", "p"], ["f", "grad_f_x"])

        A = -ca.sparsify(ca.DM(fns["A"]))

        def selector(k):
            sel = self._selection(fns, k)
            return ca.DM(ca.Sparsity.triplet(len(sel), n_r, list(range(len(sel))), sel), 1.0)

        Sel = [selector(k) for k in range(N)]
        blocks = ca.horzsplit(J, list(range(0, N * ns + 1, ns)))
        n_start = start.size1_out(0)

        def jacobian(fun):
            xs = ca.SX.sym("x", fun.size1_in(0))
            return ca.Function(f"{fun.name()}_jac", [xs], [ca.jacobian(fun(xs), xs)])

        start_jac, goal_jac = jacobian(start), jacobian(goal)

        def block_diagonal(stage_rows):
            """The diagonal blocks of the Jacobian: per stage its gap, (stage 0) its start
            rows, then ``stage_rows[k]``; the goal rows last."""
            diag = [ca.vertcat(A, ca.horzcat(start_jac(X[:, 0]), ca.MX(n_start, nu)),
                               stage_rows[0])]
            diag += [ca.vertcat(A, stage_rows[k]) for k in range(1, N)]
            return diag + [goal_jac(xN)]

        diag = block_diagonal([ca.mtimes(Sel[k], blocks[k]) for k in range(N)])
        Jg = ca.diagcat(*diag)
        # the +I of x_{k+1} in the gap of stage k; offsets of the stages' rows
        row0 = np.cumsum([0] + [block.shape[0] for block in diag[:-1]])
        rows = [int(r) + i for r in row0[:N] for i in range(nx)]
        cols = [(k + 1) * ns + i for k in range(N) for i in range(nx)]
        shift = ca.DM(ca.Sparsity.triplet(Jg.shape[0], Jg.shape[1], rows, cols), 1.0)
        jac_g = ca.Function("nlp_jac_g", [V, p], [g, Jg + shift], ["x", "p"], ["g", "jac_g_x"])

        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        Lam = []
        for k in range(N):  # the multipliers of stage k's rows, in the layout of the stage
            o = int(row0[k]) + nx + (n_start if k == 0 else 0)
            Lam.append(ca.mtimes(Sel[k].T, lam_g[o:o + Sel[k].shape[0]]))
        Lam = ca.horzcat(*Lam)
        lam_start = lam_g[nx:nx + n_start]
        lam_goal = lam_g[g.shape[0] - goal.size1_out(0):]
        sigma = self._objective_scale * lam_f  # the stages' objective terms are scaled too
        H_stages, G_stages = maps["hess"](XU, Lam, ca.repmat(sigma, 1, N))
        Hs = ca.horzsplit(H_stages, list(range(0, N * ns + 1, ns)))

        def boundary_hess(fun, x, lam):
            xs, ls = ca.SX.sym("x", fun.size1_in(0)), ca.SX.sym("l", fun.size1_out(0))
            h = ca.hessian(ca.dot(ls, fun(xs)), xs)[0]
            return ca.Function(f"{fun.name()}_hess", [xs, ls], [h])(x, lam)

        Hs[0] = Hs[0] + ca.diagcat(boundary_hess(start, X[:, 0], lam_start), ca.MX(nu, nu))
        H = ca.diagcat(*Hs, boundary_hess(goal, xN, lam_goal))
        hess = ca.Function("nlp_hess_l", [V, p, lam_f, lam_g], [ca.triu(H)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        extra = {"calc_lam_p": False}
        if self.solver == "ipopt":
            extra.update(grad_f=grad_f, jac_g=jac_g, hess_lag=hess, no_nlp_grad=True)
        else:
            # fatrop's interface has no options for derivatives, but takes the functions it
            # would generate from the cache, by name and signature: the gradient alone, the
            # Lagrangian's gradient with the full (symmetric) Hessian, and nlp_grad for the
            # multipliers at the end
            # the Lagrangian's gradient: the stages' rows and objective terms from the stage
            # Hessian function (which computes it anyway), the linear gaps and the boundary
            # rows from their Jacobian, the time term
            rest = ca.diagcat(*block_diagonal([ca.MX(Sel[k].shape[0], ns) for k in range(N)]))
            time_term = self._objective_scale * self._time_term(X[:, 0])
            grad_time = ca.gradient(time_term, V) if isinstance(time_term, ca.MX) else 0
            grad_lag = (lam_f * grad_time + ca.vertcat(ca.vec(G_stages), ca.MX(nx, 1))
                        + ca.mtimes((rest + shift).T, lam_g))
            extra["cache"] = {
                "nlp_grad_f": ca.Function("nlp_grad_f", [V, p], [grad]),
                "nlp_jac_g": jac_g,
                "nlp_hess_l": ca.Function("nlp_hess_l", [V, p, lam_f, lam_g], [grad_lag, H]),
                "nlp_grad": ca.Function("nlp_grad", [V, p, lam_f, lam_g],
                                        [f, g, grad_lag, ca.MX(0, 1)]),
            }
        return {"x": V, "f": f, "g": g}, extra

    # --- solving ------------------------------------------------------------------------------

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
            Its ``solve_time_s`` is the time of the coarse solve and the sampling [s].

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
            coarse = copy.copy(self)
            coarse.N, coarse._solver, coarse._coarse = int(N), None, {}
            coarse._build()
            self._coarse[int(N)] = coarse
        t0 = time.perf_counter()
        try:
            plan = coarse.solve()
        except OCPFailed as err:
            warnings.warn(f"the coarse grid (N = {N}) did not solve ({err.status}); starting "
                          "from the linear guess", stacklevel=2)
            guess = self.linear_guess()
            guess.solve_time_s = time.perf_counter() - t0
            return guess
        t = np.linspace(0.0, plan.T, self.N + 1)
        nodes = plan.evaluate(t)
        d4q = plan.evaluate(0.5 * (t[:-1] + t[1:]))["d4q"]
        x = np.stack([nodes[name] for name in ("q", "dq", "ddq", "d3q")], axis=1)
        return Guess(plan.T, x, d4q, "coarse", solve_time_s=time.perf_counter() - t0)

    def linear_guess(self, T: float | None = None) -> Guess:
        """Straight line from ``q_start`` to ``q_goal`` at constant velocity (:func:`ocp.linear_guess`).

        Parameters
        ----------
        T : float, optional
            Duration [s]; defaults to the fixed T or the time the slowest joint needs at its
            velocity limit, ``max_j |q_goal - q_start|_j / v_j`` (at least 0.01 s).

        Returns
        -------
        Guess
            On the N intervals of the problem.
        """
        if T is None:
            if self.T_fixed is not None:
                T = self.T_fixed
            else:
                T = float(np.max(np.abs(self.q_goal - self.q_start) / self.guess_limits[0]))
                T = max(T, 1e-2)
        return linear_guess(self.q_start, self.q_goal, self.N, T)

    def solve(self, guess: str | Guess | None = None) -> Solution:
        """Solve the problem from an initial guess.

        The solver is built on the first call (``build_time_s``, ``compiled``).

        Parameters
        ----------
        guess : {"linear", "ruckig", "coarse"} or Guess
            The initial guess: :meth:`linear_guess`, :meth:`ruckig_guess`,
            :meth:`coarse_guess` (the plan of a coarser grid; its solve time is counted in the
            solution's ``solve_time_s``) or a :class:`Guess` on the problem's grid (N
            intervals, n joints). Default :data:`DEFAULT_GUESS` of the solver: the faster
            one on the SEA-bound task in ``benchmarks/ocp.py``.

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
        if guess.N != self.N or guess.x.shape[2] != self.n:
            raise ValueError(f"guess has N = {guess.N}, n = {guess.x.shape[2]}; the problem has "
                             f"N = {self.N}, n = {self.n}")
        if self._solver is None:
            self._build()
        x0 = np.clip(self._initial_point(guess), self._lbx, self._ubx)  # a guess may touch them
        t0 = time.perf_counter()
        result = self._solver(x0=x0, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg,
                              ubg=self._ubg)
        solve_time = time.perf_counter() - t0 + guess.solve_time_s
        stats = self._solver.stats()
        solution = self._solution(np.asarray(result["x"]).reshape(-1), stats, solve_time,
                                  float(result["f"]) / self._objective_scale)
        worst = solution.verify(refine=1)
        if not solution.success:
            err = OCPFailed(f"{self.solver} did not find a solution", solution.status, worst,
                            solution.iterations)
            err.solution = solution
            raise err
        scaled_worst = {k: v / self._limit_scale(k) for k, v in worst.items()}
        if max(scaled_worst.values(), default=0.0) > NODE_TOLERANCE:
            err = OCPFailed(f"{self.solver} reported success but the plan violates a constraint "
                            "at a node", solution.status, worst, solution.iterations)
            err.solution = solution
            raise err
        return solution

    def _limit_scale(self, name: str) -> float:
        if name in self.limits and name != "q":
            return float(np.max(self.limits[name][1]))
        return 1.0

    def _scale(self) -> np.ndarray:
        """Scale of the variables of one stage ``(q, p1, p2, p3, [T], w)``, so that the solver
        sees O(1) numbers: 1 for positions, the largest |p_r| (r = 1..3) and |w| of the ruckig
        trajectory per derivative order, and its duration for T. Without it w ~ 1e4 for the
        Panda, and IPOPT's Hessian regularisation swamps its curvature (slow crawling towards
        the optimum)."""
        if getattr(self, "_scale_cache", None) is None:
            n = self.n
            g = self.ruckig_guess()
            powers = g.T ** np.arange(5)
            order = [max(1.0, float(np.max(np.abs(g.x[:, r]))) * powers[r]) if r else 1.0
                     for r in range(4)]
            order.append(max(1.0, float(np.max(np.abs(g.d4q))) * powers[4]))
            T = [g.T] if self.T_fixed is None else []
            K = self._stiffness_start() if self._n_design else []
            self._scale_cache = np.concatenate([np.repeat(order[:4], n), T, K,
                                                np.full(n, order[4])])
        return self._scale_cache

    def _initial_point(self, guess: Guess) -> np.ndarray:
        """The guess as the solver's (scaled, stage-ordered) variables."""
        n, N = self.n, self.N
        D = self._scale()
        T = guess.T if self.T_fixed is None else self.T_fixed
        Z = (guess.x * (T ** np.arange(4))[None, :, None]).reshape(N + 1, 4 * n)
        Tcol = np.full((N + 1, 1), T) if self.T_fixed is None else np.zeros((N + 1, 0))
        Kcol = np.tile(self._stiffness_start(), (N + 1, 1)) if self._n_design else \
            np.zeros((N + 1, 0))
        X = np.hstack([Z, Tcol, Kcol]) / D[None, :4 * n + Tcol.shape[1] + Kcol.shape[1]]
        U = guess.d4q * T ** 4 / D[None, X.shape[1]:]
        return np.r_[np.hstack([X[:N], U]).reshape(-1), X[N]]

    def _solution(self, V: np.ndarray, stats: dict, solve_time: float, objective: float):
        n, N = self.n, self.N
        D = self._scale()
        kd = 4 * n + (1 if self.T_fixed is None else 0)
        nx = kd + self._n_design
        XU = V[:N * (nx + n)].reshape(N, nx + n) * D[None, :]
        X = np.vstack([XU[:, :nx], V[N * (nx + n):] * D[None, :nx]])
        T = float(X[0, 4 * n]) if self.T_fixed is None else self.T_fixed
        nodes = X[:, :4 * n].reshape(N + 1, 4, n) / (T ** np.arange(4))[None, :, None]
        success = bool(stats.get("success", False))
        status = stats.get("return_status", "unknown")
        if self.solver == "fatrop":  # an integer code, 0 on success
            status = "Solve_Succeeded" if success else f"fatrop_error_{status}"
        sea, point, design = self.sea, self._point, {}
        if self._n_design:  # the plan's springs: K_g of stage 0 (all copies are equal)
            K_g = X[0, kd:nx]
            sea = replace(self.sea, stiffness=self._K_fixed + self._G @ K_g)
            point = flat_maps(self.robot, sea, self._id)
            design = {"stiffness": K_g, "stiffness_groups": self.stiffness_groups}
        payload = None if self.payload is None else {"parameters": self.payload,
                                                     "frame": self.payload_frame}
        return Solution(
            robot=self.robot, sea=sea, limits=self.limits, T=T, nodes=nodes,
            d4q=XU[:, nx:] / T ** 4, status=status, success=success,
            objective=objective, iterations=int(stats.get("iter_count", -1)),
            solve_time_s=solve_time, point_function=point, payload=payload, design=design,
        )

def bernstein_inner(r: int, N: int) -> np.ndarray:
    """Matrix mapping ``(p0, p1, p2, p3, w)`` at the start of an interval (normalised time,
    interval length 1/N) to the inner Bernstein coefficients of ``p_r`` on that interval.

    On the interval, ``p_r(sigma) = sum_i a_i sigma^i`` with ``a_i = p_{r+i} / (N^i i!)``
    (``p_4 = w``), a polynomial of degree d = 4 - r in sigma in [0, 1]. Its Bernstein
    coefficients are ``b_j = sum_{i<=j} C(j, i) / C(d, i) a_i``; b_0 and b_d are the values at
    the ends (the nodes); the d - 1 inner ones are returned (shape (d - 1, 5)). The polynomial
    lies in the convex hull of all d + 1 of them.
    """
    d = 4 - r
    E = np.zeros((d + 1, 5))
    for i in range(d + 1):
        E[i, r + i] = 1.0 / (N ** i * factorial(i))
    Bmat = np.array([[comb(j, i) / comb(d, i) if i <= j else 0.0 for i in range(d + 1)]
                     for j in range(d + 1)])
    return (Bmat @ E)[1:d]
