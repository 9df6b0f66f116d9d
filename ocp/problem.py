"""Point-to-point optimal control of a robot with series elastic actuators, solved by IPOPT.

The link positions q are flat outputs of Spong's elastic-joint model (see :mod:`ocp.sea`), so
the OCP is posed on q alone: the state is ``x = (q, q', q'', q''')`` per joint, the control is
q'''' held constant on each of N equal intervals of the horizon [0, T], and the chain of four
integrators is discretised exactly (:mod:`ocp.integrator_chain`). Motor angle, velocity and
torque follow from the flat maps ``theta = q + K^-1 tau``, ``theta' = q' + K^-1 tau'``,
``u = B theta'' + D theta' + tau``, with tau, tau', tau'' from ``pc.inverse_dynamics(order=2)``.

Time is normalised, ``s = t / T`` in [0, 1], and the decision variables are the derivatives
with respect to s, ``p_i = T^i d^i q / dt^i`` and ``w = T^4 q''''``. Then the discretised chain
is a set of *linear* equalities with constant coefficients and T (a decision variable for
minimum time) enters only the path constraints. IPOPT sees every variable divided by a scale
per derivative order (:meth:`PointToPoint._scale`).

Path constraints, each normalised by its limit so that every row is O(1):

* joint position, velocity, acceleration and jerk limits on the whole of every interval: the
  polynomial d^r q / dt^r lies in the convex hull of its Bernstein coefficients, which are
  linear in (p, w) (:func:`bernstein_inner`); bounding them is sufficient;
* motor velocity |theta'| and spring torque |tau| or deflection |theta - q| = |tau| / K at
  every node and at ``inner_points`` equally spaced points inside every interval;
* the motor torque u depends on q'''', which jumps at the nodes, so |u| <= u_max is imposed
  at both ends of every interval (t_k^+ and t_{k+1}^-) and at the inner points.

The motor-side rows are the expensive part (the flat map, i.e. inverse dynamics of order 2, at
2N + 1 points or more). Their exact Jacobian and Hessian are assembled from the derivatives of
one point (:meth:`PointToPoint._structured`).

Objectives (a weighted sum; ``objective="time"`` means ``{"time": 1}``):

* ``time``: T;
* ``energy``: the motor energy proxy ``int_0^T u^T u dt`` (composite Simpson rule on every
  interval over the points where u is constrained; an even ``inner_points`` gets one more point
  so that the interval midpoint is one of them);
* ``jerk``: ``int_0^T q'''^T q''' dt``, exact (q''' is linear on each interval).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from math import comb, factorial

import casadi as ca
import numpy as np

import pga_casadi as pc

from .errors import InfeasibleLimits, OCPFailed
from .guess import Guess, linear_guess, ruckig_guess
from .integrator_chain import transition
from .sea import FLAT_INPUTS, SEAParameters, _per_joint, flat_map_expressions
from .solution import Solution, flat_point_function

OBJECTIVES = ("time", "energy", "jerk")
KINEMATIC = ("q", "dq", "ddq", "d3q")  # limits on q^(r), r = 0..3: polynomials in t
MOTOR_SIDE = ("u", "dtheta", "spring_torque", "deflection")  # through the flat maps

# IPOPT defaults: exact Hessian, tight tolerances (rows are normalised, so 1e-9 is 1e-9 of a
# limit), quiet. Any key can be overridden through ``solver_options``.
DEFAULT_SOLVER_OPTIONS = {
    "expand": True,
    "print_time": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.hessian_approximation": "exact",
    "ipopt.tol": 1e-8,
    "ipopt.constr_viol_tol": 1e-9,
    "ipopt.max_iter": 1000,
    "ipopt.mu_strategy": "adaptive",
}

# A node violation above this (in units of the limit) after "success" is a solver failure.
NODE_TOLERANCE = 1e-6


def _vector(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    arr = arr.reshape(-1) if arr.ndim == 1 else arr
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} entries (one per joint), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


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
        ``T_bounds`` (default: 0.5x to 20x the duration of the ruckig guess).
    position_limits
        ``(lower, upper)``; default the robot's (URDF) limits. Infinite entries mean no limit.
    velocity_limit, acceleration_limit, jerk_limit
        Symmetric bounds on q', q'', q'''; ``velocity_limit`` defaults to the robot's, the
        others to no limit. ``"none"``/``None`` disables.
    start_derivatives, goal_derivatives
        ``(q', q'', q''')`` at the ends; default rest. Rest (q' = q'' = q''' = 0) means the
        link is still and, since theta' = q' + K^-1 (M q''' + ...) = 0, so is the motor:
        the elastic robot is in its static equilibrium theta = q + K^-1 g(q).
    inner_points
        Extra points inside each interval where the motor-side constraints (u, theta',
        spring) are imposed too. The kinematic limits need none: they are imposed on the
        Bernstein coefficients of the polynomial, which bound it on the whole interval.
    guess_limits
        ``(velocity, acceleration, jerk)`` limits for the ruckig guess where the problem has
        none (default: 4 x velocity limit per second for the acceleration, 25 x acceleration
        per second for the jerk).
    solver_options
        Options of ``casadi.nlpsol('ipopt')``, merged over :data:`DEFAULT_SOLVER_OPTIONS`.
        One extra key: ``"structured_derivatives"`` (default True) assembles the exact
        Jacobian and Hessian from the derivatives of one sample point (CasADi SX, mapped over
        the grid); False lets CasADi differentiate the whole expanded NLP, which gives the
        same numbers but builds far slower for a 7-joint arm (45 s instead of 7 s at N = 30).
    inverse_dynamics
        A prebuilt ``pc.inverse_dynamics(robot, order=2)`` to share between problems.

    Solving: :meth:`solve` returns a :class:`Solution` or raises :class:`OCPFailed`.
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
        solver_options: Mapping | None = None,
        inverse_dynamics: ca.Function | None = None,
    ):
        if not isinstance(sea, SEAParameters):
            raise TypeError(f"sea must be an ocp.SEAParameters, got {type(sea).__name__}")
        n = robot.n
        if sea.n != n:
            raise ValueError(f"SEAParameters are for {sea.n} joints, robot '{robot.name}' has {n}")
        if int(N) != N or N < 2:
            raise ValueError(f"N must be an integer >= 2, got {N}")
        if int(inner_points) != inner_points or inner_points < 0:
            raise ValueError(f"inner_points must be an integer >= 0, got {inner_points}")
        self.robot, self.sea, self.n, self.N = robot, sea, n, int(N)
        self.inner_points = int(inner_points)
        self.q_start = _vector(q_start, n, "q_start")
        self.q_goal = _vector(q_goal, n, "q_goal")
        self.weights = _objective_weights(objective)
        self.start_derivatives = self._derivatives(start_derivatives, "start_derivatives")
        self.goal_derivatives = self._derivatives(goal_derivatives, "goal_derivatives")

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
        self.solver_options = {**DEFAULT_SOLVER_OPTIONS, **dict(solver_options or {})}
        self._id = inverse_dynamics if inverse_dynamics is not None else pc.inverse_dynamics(
            robot, order=2)
        self._point = flat_point_function(robot, sea, self._id)
        self._check_data()
        self._solver = None

    # --- data ---------------------------------------------------------------------------------

    def _derivatives(self, value, name: str) -> np.ndarray:
        if value is None:
            return np.zeros((3, self.n))
        if len(value) != 3:
            raise ValueError(f"{name} must be (dq, ddq, d3q), got {len(value)} entries")
        return np.array([_vector(v, self.n, f"{name}[{i}]") for i, v in enumerate(value)])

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
            bound = _per_joint(value, n, f"{name} limit", positive=True)
            limits[name] = (-bound, bound)
        return limits

    def _guess_limits(self, guess_limits):
        if guess_limits is not None:
            if len(guess_limits) != 3:
                raise ValueError("guess_limits must be (velocity, acceleration, jerk)")
            return tuple(_per_joint(v, self.n, f"guess_limits[{i}]", positive=True)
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
            values = self._point_values(q, d)
            rest = not np.any(d)
            for key in ("dtheta", "spring_torque", "deflection") + (("u",) if rest else ()):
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

    def _build(self):
        """Variables, constraints, objective and derivatives of the NLP, built once."""
        t0 = time.perf_counter()
        n, N, m = self.n, self.N, self.inner_points
        In = np.eye(n)
        nz, nw = 4 * n * (N + 1), n * N
        nx = nz + nw + (1 if self.T_fixed is None else 0)
        xs = ca.SX.sym("x", nx)  # IPOPT's variables: the ones below divided by _scale()
        xu = ca.DM(self._scale()) * xs
        Z = ca.reshape(xu[:nz], 4 * n, N + 1)  # columns (q, p1, p2, p3) at the nodes
        W = ca.reshape(xu[nz:nz + nw], n, N)  # w = T^4 q'''' per interval
        T = xu[-1] if self.T_fixed is None else ca.DM(self.T_fixed)

        # --- the light part: linear chain, boundary states, kinematic limits, time, jerk ---
        # Exact chain in normalised time: every interval has length 1/N.
        Phi, Gamma = transition(1.0 / N)
        A, Bw = np.kron(Phi, In), np.kron(Gamma[:, None], In)
        dynamics = Z[:, 1:] - (ca.mtimes(A, Z[:, :N]) + ca.mtimes(Bw, W))

        def scaled(d):  # physical boundary derivatives (dq, ddq, d3q) -> p1, p2, p3
            return ca.vertcat(*[T ** (i + 1) * ca.DM(d[i]) for i in range(3)])

        start = Z[:, 0] - ca.vertcat(ca.DM(self.q_start), scaled(self.start_derivatives))
        goal = Z[:, N] - ca.vertcat(ca.DM(self.q_goal), scaled(self.goal_derivatives))
        zeros = np.zeros(4 * n * (N + 2))
        g, lbg, ubg = [ca.vec(dynamics), start, goal], [zeros], [zeros]

        # Kinematic limits: the polynomial on each interval lies in the convex hull of its
        # Bernstein coefficients, so bounding them bounds q, q', q'' everywhere.
        Y = ca.vertcat(Z[:, :N], W)  # (p0..p3, w) at the start of every interval
        for r, name in enumerate(KINEMATIC):
            if name not in self.limits:
                continue
            lo, hi = self.limits[name]
            scale = np.ones(n) if r == 0 else np.asarray(hi)  # rows in units of the limit
            lo_r, hi_r = (lo, hi) if r == 0 else (-np.ones(n), np.ones(n))
            if r > 0:  # node positions are simple bounds on the variables (below)
                g.append(ca.vec(Z[r * n:(r + 1) * n, :] / (T ** r * ca.DM(scale))))
                lbg.append(np.tile(lo_r, N + 1))
                ubg.append(np.tile(hi_r, N + 1))
            inner = bernstein_inner(r, N)
            if inner.shape[0]:
                coeff = ca.mtimes(np.kron(inner, In), Y) / (T ** r)
                g.append(ca.vec(coeff / ca.DM(np.tile(scale, inner.shape[0]))))
                lbg.append(np.tile(lo_r, inner.shape[0] * N))
                ubg.append(np.tile(hi_r, inner.shape[0] * N))
        f_light = 0
        if "time" in self.weights:
            f_light += self.weights["time"] * T
        if "jerk" in self.weights:
            a, b, h = Z[3 * n:, :N] / T ** 3, W / T ** 4, T / N
            integral = ca.sum1(ca.sum2(a * a + a * b * h + b * b * h * h / 3))  # exact
            f_light += self.weights["jerk"] * h * integral
        g_light = ca.vertcat(*g)

        # --- the heavy part: motor-side limits through the flat maps, at sample points ---
        # sigma_j in [0, 1) carry every row; sigma = 1 (the left limit at the next node) only
        # u, which jumps with q''''; the last column is node N (rows of the goal).
        names = [name for name in MOTOR_SIDE if name in self.limits]
        energy = "energy" in self.weights
        if energy and m % 2 == 0:
            m += 1  # Simpson's rule needs an even number of sub-intervals: add the midpoint
        sigmas = [j / (m + 1) for j in range(m + 1)]
        heavy = bool(names) or energy
        if heavy:
            columns_z, columns_w = [], []
            for s in sigmas + [1.0]:
                P, G = transition(s / N)
                columns_z.append(ca.mtimes(np.kron(P, In), Z[:, :N])
                                 + ca.mtimes(np.kron(G[:, None], In), W))
                columns_w.append(W)
            columns_z.append(Z[:, N])
            columns_w.append(W[:, N - 1])
            n_pts = len(columns_z) * N - (N - 1)
            Ys = ca.vertcat(ca.hcat(columns_z), ca.hcat(columns_w), ca.repmat(T, 1, n_pts))
            point = self._scaled_point_function(names)
            n_r = n * len(names)
            # rows of vec(R) (R = n_r x n_pts) that are constraints, and their bounds
            select = []
            for j in range(n_pts):
                sigma_one = len(sigmas) * N <= j < n_pts - 1
                for i, name in enumerate(names):
                    if name == "u" or not sigma_one:
                        select.extend(range(j * n_r + i * n, j * n_r + (i + 1) * n))
            Sel = ca.DM(ca.Sparsity.triplet(len(select), n_r * n_pts, list(range(len(select))),
                                            select), 1.0)
            lbg.append(-np.ones(len(select)))
            ubg.append(np.ones(len(select)))
            # energy = (w / N) sum_j c_j T |u_j|^2: composite Simpson per interval
            c = np.ones(m + 2)
            c[1:-1:2], c[2:-1:2] = 4.0, 2.0
            c /= 3.0 * (m + 1)
            cE = np.r_[np.repeat(c, N), 0.0] * (self.weights.get("energy", 0.0) / N)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)

        lo_q, hi_q = self.limits["q"]
        free = np.full(3 * n, np.inf)
        self._lbx_parts = [np.tile(np.concatenate([lo_q, -free]), N + 1), np.full(nw, -np.inf)]
        self._ubx_parts = [np.tile(np.concatenate([hi_q, free]), N + 1), np.full(nw, np.inf)]
        opts = dict(self.solver_options)
        structured = opts.pop("structured_derivatives", True)
        if not heavy:
            nlp = {"x": xs, "f": f_light, "g": g_light}
        elif not structured:
            # CasADi differentiates the whole expanded graph (slow to build for big robots)
            R, E = point.map(n_pts)(Ys)
            nlp = {"x": xs, "f": f_light + ca.dot(ca.DM(cE), E.T),
                   "g": ca.vertcat(g_light, ca.mtimes(Sel, ca.vec(R)))}
        else:
            nlp, extra = self._structured(xs, f_light, g_light, Ys, point, Sel, cE, n_pts)
            opts.update(extra)
            opts["expand"] = False  # everything below the map is SX already
        self._solver = ca.nlpsol("point_to_point", "ipopt", nlp, opts)
        self.build_time_s = time.perf_counter() - t0

    def _structured(self, xs, f_light, g_light, Ys, point, Sel, cE, n_pts):
        """The NLP with hand-assembled derivatives of the heavy part.

        Every sample point j sees ``y_j = S_j x + y0_j`` (linear in x: the exact chain). With
        ``r(y)`` the rows of one point, the constraint Jacobian is ``Sel blockdiag(dr/dy) S``
        and the Lagrangian Hessian ``S^T blockdiag(H_j) S`` with H_j the Hessian of
        ``lam_j^T r + mu_j e`` in the 5n + 1 inputs of one point: CasADi differentiates one
        point symbolically (small SX) and the map evaluates it on the grid, instead of
        differentiating the expanded graph of all points at once.
        """
        nx, ny = xs.shape[0], Ys.shape[0]
        vecY = ca.vec(Ys)
        S_fun = ca.Function("S", [xs], [ca.jacobian(vecY, xs), vecY])
        S, y0 = S_fun(np.zeros(nx))
        S, y0 = ca.DM(S), ca.DM(y0)  # exact: vec(Ys) is affine in x
        y, lam, mu = ca.SX.sym("y", ny), ca.SX.sym("lam", point.size1_out(0)), ca.SX.sym("mu")
        r, e = point(y)
        jac_pt = ca.Function("ocp_point_jac", [y], [ca.jacobian(r, y)], {"cse": True})
        hess_pt = ca.Function("ocp_point_hess", [y, lam, mu],
                              [ca.hessian(ca.dot(lam, r) + mu * e, y)[0]], {"cse": True})
        n_light = g_light.shape[0]

        x, p = ca.MX.sym("x", nx), ca.MX.sym("p", 0)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_light + Sel.shape[0])
        Yx = ca.reshape(ca.mtimes(S, x) + y0, ny, n_pts)
        R, E = point.map(n_pts)(Yx)
        light = ca.Function("ocp_light", [xs], [f_light, g_light])
        fl, gl = light(x)
        f = fl + ca.dot(ca.DM(cE), E.T)
        g = ca.vertcat(gl, ca.mtimes(Sel, ca.vec(R)))

        def blockdiag(M):
            return ca.diagcat(*ca.horzsplit(M, list(range(0, ny * n_pts + 1, ny))))

        jl = ca.Function("ocp_light_jac", [xs], [ca.jacobian(g_light, xs)])
        Jh = ca.mtimes(Sel, ca.mtimes(blockdiag(jac_pt.map(n_pts)(Yx)), S))
        jac_g = ca.Function("nlp_jac_g", [x, p], [g, ca.vertcat(jl(x), Jh)],
                            ["x", "p"], ["g", "jac_g_x"])

        lam_sx, lamf_sx = ca.SX.sym("lam", n_light), ca.SX.sym("lam_f")
        hl = ca.Function("ocp_light_hess", [xs, lamf_sx, lam_sx],
                         [ca.hessian(lamf_sx * f_light + ca.dot(lam_sx, g_light), xs)[0]])
        Lam = ca.reshape(ca.mtimes(Sel.T, lam_g[n_light:]), point.size1_out(0), n_pts)
        Mu = lam_f * ca.DM(cE).T
        Hh = blockdiag(hess_pt.map(n_pts)(Yx, Lam, Mu))
        H = hl(x, lam_f, lam_g[:n_light]) + ca.mtimes(S.T, ca.mtimes(Hh, S))
        hess = ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(H)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        return {"x": x, "f": f, "g": g}, {"jac_g": jac_g, "hess_lag": hess}

    def _scaled_point_function(self, names) -> ca.Function:
        """y = (z = (q, p1, p2, p3), w, T) -> (rows, e): the motor-side rows ``names`` stacked,
        each divided by its limit, and ``e = T |u|^2`` (the energy integrand times T)."""
        n = self.n
        y = ca.SX.sym("y", 5 * n + 1)
        z, w, T = y[:4 * n], y[4 * n:5 * n], y[5 * n]
        args = [z[:n]] + [z[i * n:(i + 1) * n] / T ** i for i in range(1, 4)] + [w / T ** 4]
        flat = flat_map_expressions(self.robot, self.sea, *args, inverse_dynamics=self._id)
        values = constraint_values({**dict(zip(FLAT_INPUTS, args, strict=True)), **flat}, self.sea)
        rows = ca.vertcat(*[values[name] / ca.DM(self.limits[name][1]) for name in names])
        return ca.Function("ocp_point", [y], [rows, T * ca.sumsqr(values["u"])], ["y"],
                           ["rows", "e"], {"cse": True})

    # --- solving ------------------------------------------------------------------------------

    def ruckig_guess(self, minimum_duration: float | None = None) -> Guess:
        """The ruckig trajectory between the boundary states, sampled on this grid (its
        duration stretched to the fixed T, if one is given)."""
        d0, d1 = self.start_derivatives, self.goal_derivatives
        v, a, j = self.guess_limits
        if self.T_fixed is not None:
            minimum_duration = self.T_fixed
        guess = ruckig_guess((self.q_start, d0[0], d0[1]), (self.q_goal, d1[0], d1[1]), self.N,
                             v, a, j, minimum_duration)
        if self.T_fixed is not None and abs(guess.T - self.T_fixed) > 1e-9 * self.T_fixed:
            raise ValueError(f"the fixed duration T = {self.T_fixed} s is shorter than the "
                             f"fastest motion under the kinematic limits ({guess.T:.6g} s)")
        return guess

    def linear_guess(self, T: float | None = None) -> Guess:
        """Straight line at constant velocity; T defaults to the fixed T or the time the
        slowest joint needs at its velocity limit."""
        if T is None:
            if self.T_fixed is not None:
                T = self.T_fixed
            else:
                T = float(np.max(np.abs(self.q_goal - self.q_start) / self.guess_limits[0]))
                T = max(T, 1e-2)
        return linear_guess(self.q_start, self.q_goal, self.N, T)

    def solve(self, guess: str | Guess = "ruckig") -> Solution:
        """Solve with IPOPT from ``guess`` (``"ruckig"``, ``"linear"`` or a :class:`Guess`).

        Returns a :class:`Solution`; raises :class:`OCPFailed` (with IPOPT's status and the
        worst constraint violations at the last iterate) if IPOPT does not report success
        or if the returned plan violates a constraint at a node.
        """
        if isinstance(guess, str):
            if guess == "ruckig":
                guess = self.ruckig_guess()
            elif guess == "linear":
                guess = self.linear_guess()
            else:
                raise ValueError(f"guess must be 'ruckig', 'linear' or an ocp.Guess, got {guess!r}")
        if not isinstance(guess, Guess):
            raise TypeError(f"guess must be 'ruckig', 'linear' or an ocp.Guess, got {type(guess)}")
        if guess.N != self.N or guess.x.shape[2] != self.n:
            raise ValueError(f"guess has N = {guess.N}, n = {guess.x.shape[2]}; the problem has "
                             f"N = {self.N}, n = {self.n}")
        if self._solver is None:
            self._build()
        x0, lbx, ubx = self._initial_point(guess)
        D = self._scale()
        t0 = time.perf_counter()
        result = self._solver(x0=x0 / D, lbx=lbx / D, ubx=ubx / D, lbg=self._lbg, ubg=self._ubg)
        solve_time = time.perf_counter() - t0
        stats = self._solver.stats()
        solution = self._solution(D * np.asarray(result["x"]).reshape(-1), stats, solve_time,
                                  float(result["f"]))
        worst = solution.verify(refine=1)
        if not stats["success"]:
            err = OCPFailed("IPOPT did not find a solution", stats["return_status"], worst,
                            stats.get("iter_count"))
            err.solution = solution
            raise err
        scaled_worst = {k: v / self._limit_scale(k) for k, v in worst.items()}
        if max(scaled_worst.values(), default=0.0) > NODE_TOLERANCE:
            err = OCPFailed("IPOPT reported success but the plan violates a constraint at a node",
                            stats["return_status"], worst, stats.get("iter_count"))
            err.solution = solution
            raise err
        return solution

    def _limit_scale(self, name: str) -> float:
        if name in self.limits and name != "q":
            return float(np.max(self.limits[name][1]))
        return 1.0

    def _scale(self) -> np.ndarray:
        """Scale of every variable, so that IPOPT sees O(1) numbers: 1 for positions, the
        largest |p_r| (r = 1..3) and |w| of the ruckig trajectory per derivative order, and
        its duration for T. Without it w ~ 1e4 for the Panda, and IPOPT's Hessian
        regularisation swamps its curvature (slow crawling towards the optimum)."""
        if getattr(self, "_scale_cache", None) is None:
            n, N = self.n, self.N
            g = self.ruckig_guess()
            powers = g.T ** np.arange(5)
            order = [max(1.0, float(np.max(np.abs(g.x[:, r]))) * powers[r]) if r else 1.0
                     for r in range(4)]
            order.append(max(1.0, float(np.max(np.abs(g.d4q))) * powers[4]))
            parts = [np.tile(np.repeat(order[:4], n), N + 1), np.full(n * N, order[4])]
            if self.T_fixed is None:
                parts.append([g.T])
            self._scale_cache = np.concatenate(parts)
        return self._scale_cache

    def _initial_point(self, guess: Guess):
        n, N = self.n, self.N
        T = guess.T if self.T_fixed is None else self.T_fixed
        powers = T ** np.arange(4)
        Z = (guess.x * powers[None, :, None]).reshape(N + 1, 4 * n).T  # columns (q, p1, p2, p3)
        W = guess.d4q.T * T ** 4
        parts = [Z.T.reshape(-1), W.T.reshape(-1)]
        lbx, ubx = list(self._lbx_parts), list(self._ubx_parts)
        if self.T_fixed is None:
            if self.T_bounds is not None:
                lo, hi = self.T_bounds
            else:  # from the kinematic minimum time, whatever the guess
                T_ruckig = self.ruckig_guess().T
                lo, hi = 0.5 * T_ruckig, 20.0 * T_ruckig
            parts.append([T])
            lbx.append([lo])
            ubx.append([hi])
        # Clip the guess into the simple bounds (a linear guess may touch them).
        x0 = np.concatenate(parts)
        lbx, ubx = np.concatenate(lbx), np.concatenate(ubx)
        return np.clip(x0, lbx, ubx), lbx, ubx

    def _solution(self, x: np.ndarray, stats: dict, solve_time: float, objective: float):
        n, N = self.n, self.N
        Z = x[: 4 * n * (N + 1)].reshape(N + 1, 4 * n)  # row k = (q, p1, p2, p3) at node k
        W = x[4 * n * (N + 1): 4 * n * (N + 1) + n * N].reshape(N, n)
        T = float(x[-1]) if self.T_fixed is None else self.T_fixed
        nodes = Z.reshape(N + 1, 4, n) / (T ** np.arange(4))[None, :, None]
        return Solution(
            robot=self.robot, sea=self.sea, limits=self.limits, T=T, nodes=nodes,
            d4q=W / T ** 4, status=stats["return_status"], success=bool(stats["success"]),
            objective=objective, iterations=int(stats.get("iter_count", -1)),
            solve_time_s=solve_time, point_function=self._point,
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


def constraint_values(values: Mapping, sea: SEAParameters) -> dict:
    """The constrained quantities from the flat outputs: ``q, dq, ddq, d3q, u, dtheta``,
    ``spring_torque = tau`` and ``deflection = theta - q = tau / K`` (works on numpy arrays of
    shape (..., n) and on casadi column vectors)."""
    tau = values["tau"]
    if isinstance(tau, np.ndarray):
        deflection = tau / sea.stiffness
    else:
        deflection = tau / ca.DM(sea.stiffness)
    return {"q": values["q"], "dq": values["dq"], "ddq": values["ddq"], "d3q": values["d3q"],
            "u": values["u"], "dtheta": values["dtheta"], "spring_torque": tau,
            "deflection": deflection}
