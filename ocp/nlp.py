"""The transcription's NLP: the stage-ordered constraints and objective of the planner, and
their banded Jacobian and Hessian assembled from the stage functions.

The variables are ``V = (x_0, u_0, ..., x_{N-1}, u_{N-1}, x_N)``; the constraints of stage k
are its gap ``x_{k+1} - A (x_k, u_k)``, (stage 0) the start rows, then its kept path rows; the
goal rows come last (module docstring of :mod:`ocp.problem`). ``fns`` is the stage
description of :func:`ocp.stages.stage_functions`: the gap matrix ``A``, the rows
kept per stage ``select``, the row bounds, the objective per stage and the sizes. Here too:
the boundary rows, the guess in the solver's variables, and the bounds moved by the adaptive
refinement (:func:`tighten`). The functions take everything else they need as arguments; the
solver back-ends that consume the result are in :mod:`ocp.backends`.
"""

from __future__ import annotations

from collections.abc import Callable
from math import comb, factorial

import casadi as ca
import numpy as np


def bernstein_coefficients(r: int, N: int) -> np.ndarray:
    """Matrix mapping ``(p0, p1, p2, p3, w)`` at the start of an interval (normalised time,
    interval length 1/N) to the Bernstein coefficients of ``p_r`` on that interval.

    On the interval, ``p_r(sigma) = sum_i a_i sigma^i`` with ``a_i = p_{r+i} / (N^i i!)``
    (``p_4 = w``), a polynomial of degree d = 4 - r in sigma in [0, 1]. Its Bernstein
    coefficients are ``b_j = sum_{i<=j} C(j, i) / C(d, i) a_i`` (shape (d + 1, 5)); b_0 and
    b_d are the values at the ends (the nodes). The polynomial lies in the convex hull of them.
    """
    d = 4 - r
    E = np.zeros((d + 1, 5))
    for i in range(d + 1):
        E[i, r + i] = 1.0 / (N ** i * factorial(i))
    Bmat = np.array([[comb(j, i) / comb(d, i) if i <= j else 0.0 for i in range(d + 1)]
                     for j in range(d + 1)])
    return Bmat @ E


def bernstein_inner(r: int, N: int) -> np.ndarray:
    """The d - 1 inner rows of :func:`bernstein_coefficients` (shape (d - 1, 5), d = 4 - r)."""
    return bernstein_coefficients(r, N)[1:4 - r]


def row_layout(fns: dict, N: int, n_start: int, n_goal: int) -> tuple:
    """The bounds of g in the order of :func:`stage_nlp`, which of its rows are equalities
    (fatrop wants them), and per stage the map template row -> its index in g.

    Returns ``(lbg, ubg, equality, g_index)``.
    """
    nx, lb, ub = fns["nx"], fns["lbg"], fns["ubg"]
    lo, hi, eq = [], [], []
    g_index, offset = [], 0
    for k in range(N):
        sel = fns["select"][k]
        n_eq = nx + (n_start if k == 0 else 0)
        lo += [np.zeros(n_eq), lb[sel]]
        hi += [np.zeros(n_eq), ub[sel]]
        eq += [np.ones(n_eq, bool), lb[sel] == ub[sel]]
        g_index.append({r: offset + n_eq + i for i, r in enumerate(sel)})
        offset += n_eq + len(sel)
    return (np.concatenate([*lo, np.zeros(n_goal)]), np.concatenate([*hi, np.zeros(n_goal)]),
            np.concatenate([*eq, np.ones(n_goal, bool)]), g_index)


def boundary_functions(nx: int, n: int, D: np.ndarray, T_fixed: float | None, q_start,
                       start_derivatives, q_goal, goal_derivatives, goal_free,
                       goal_q_fixed: bool) -> tuple[ca.Function, ca.Function]:
    """Rows ``x_0 - start`` and ``x_N - goal`` (scaled by ``D``; zero when satisfied). With T
    free (``T_fixed`` None) the boundary p_i = T^i d^i q / dt^i depend on T.

    ``*_derivatives``: the first three derivatives of q at the start and the goal;
    ``goal_free``: which of the three are free at the goal; ``goal_q_fixed``: whether q_goal is
    imposed (not with a Cartesian goal). Returns the Functions ``ocp_start`` and ``ocp_goal``
    of a node's x.
    """
    x = ca.SX.sym("x", nx)
    z = D[:4 * n] * x[:4 * n]
    T = D[4 * n] * x[4 * n] if T_fixed is None else ca.DM(T_fixed)

    def rows(q, d, free, fixed_q=True):
        out = [z[:n] - ca.DM(q)] if fixed_q else []
        out += [(z[(i + 1) * n:(i + 2) * n] - T ** (i + 1) * ca.DM(d[i])) / D[(i + 1) * n]
                for i in range(3) if not free[i]]
        return ca.vertcat(*out)

    return (ca.Function("ocp_start", [x], [rows(q_start, start_derivatives, np.zeros(3, bool))]),
            ca.Function("ocp_goal", [x], [rows(q_goal, goal_derivatives, goal_free, goal_q_fixed)]))


def initial_point(x: np.ndarray, d4q: np.ndarray, T: float, D: np.ndarray, T_fixed: float | None,
                  K_start: np.ndarray | None = None) -> np.ndarray:
    """A guess as the solver's (scaled, stage-ordered) variables V.

    ``x``: (N + 1, 4, n) node states (q and its first three derivatives), ``d4q``: (N, n) the
    fourth derivative per interval, ``T`` its duration (``T_fixed`` replaces it when given),
    ``D`` the scale of one stage's variables, ``K_start``: the designed stiffnesses' start
    (None without).
    """
    N, n = x.shape[0] - 1, x.shape[2]
    T = T if T_fixed is None else T_fixed
    Z = (x * (T ** np.arange(4))[None, :, None]).reshape(N + 1, 4 * n)
    Tcol = np.full((N + 1, 1), T) if T_fixed is None else np.zeros((N + 1, 0))
    Kcol = np.tile(K_start, (N + 1, 1)) if K_start is not None else np.zeros((N + 1, 0))
    X = np.hstack([Z, Tcol, Kcol]) / D[None, :4 * n + Tcol.shape[1] + Kcol.shape[1]]
    U = d4q * T ** 4 / D[None, X.shape[1]:]
    return np.r_[np.hstack([X[:N], U]).reshape(-1), X[N]]


def _terms(time_term: Callable, end_term: Callable | None, x0, xN):
    """The objective's time term at the first node and end term at the last (0 without)."""
    return time_term(x0), (end_term(xN) if end_term is not None else 0)


def stage_nlp(V, stage_eval: ca.Function | ca.MX, fns: dict, start: ca.Function, goal: ca.Function,
              N: int, time_term: Callable, end_term: Callable | None,
              objective_scale: float) -> tuple:
    """Objective and constraints (stage order) for the variables V; ``stage_eval`` maps the
    stage rows over the N stages, ``start``/``goal`` give the boundary rows of x_0 and x_N,
    ``time_term(x_0)`` and ``end_term(x_N)`` the objective's terms outside the stages (the
    latter None without end terms). ``stage_eval`` may also be the stage rows themselves
    (n_rows x N, from the mapped Jacobian function, which computes them too). Returns
    ``(objective_scale * f, g)``."""
    nx, nu = fns["nx"], fns["nu"]
    ns = nx + nu
    XU = ca.reshape(V[:N * ns], ns, N)
    X, xN = XU[:nx, :], V[N * ns:]
    gap = ca.horzcat(X[:, 1:], xN) - ca.mtimes(ca.sparsify(ca.DM(fns["A"])), XU)
    R = stage_eval(XU) if isinstance(stage_eval, ca.Function) else stage_eval
    E = fns["objective"].map(N)(XU)
    parts = []
    for k in range(N):
        parts += [gap[:, k]] + ([start(X[:, 0])] if k == 0 else [])
        parts.append(R[fns["select"][k], k])
    g = ca.vertcat(*parts, goal(xN))
    t_term, e_term = _terms(time_term, end_term, X[:, 0], xN)
    f = t_term + ca.sum2(E) + e_term
    return objective_scale * f, g


def placement(expr: ca.MX, symbols: list, values: list) -> ca.MX:
    """``expr`` with ``values`` for ``symbols``, where every nonzero of ``expr`` is one nonzero
    of the symbols or a constant (a placement: selections, concatenations, sums of disjoint
    patterns), as one gather of those nonzeros instead of a graph of copies.

    The map is read off ``expr`` evaluated at the nonzeros' numbers, and at those numbers
    shifted (a constant does not move). The assembly of the banded Jacobian from the stage
    blocks costs a third of the blocks' own evaluation otherwise (N = 100).
    """
    f = ca.Function("placement", symbols, [expr])
    sizes = [s.nnz() for s in symbols]
    total = int(sum(sizes))
    ids = np.arange(1, total + 1, dtype=float)
    pieces = np.split(ids, np.cumsum(sizes)[:-1])
    at = [ca.DM(s.sparsity(), piece) for s, piece in zip(symbols, pieces, strict=True)]
    a = np.asarray(f(*at).nonzeros())
    shifted = [ca.DM(s.sparsity(), piece + 2.0 * total) for s, piece in zip(symbols, pieces,
                                                                            strict=True)]
    b = np.asarray(f(*shifted).nonzeros())
    moved = a != b
    if not np.all(b[moved] - a[moved] == 2.0 * total):
        raise ValueError("placement: an entry of the expression is not one nonzero of its inputs")
    index = np.where(moved, a - 1.0, total + np.cumsum(~moved) - 1.0).astype(int)
    sources = ca.vertcat(*[v.nz[:] if v.nnz() else ca.MX(0, 1) for v in values],
                         ca.DM(a[~moved]))
    return ca.MX(expr.sparsity(), sources[index.tolist()])


#: None, or the options of ``casadi.convexify`` (e.g. ``{"strategy": "eigen-clip", "margin":
#: 1e-7}``) applied to each stage block of the Lagrangian Hessian, so that fatrop's Riccati
#: recursion sees positive definite blocks (``benchmarks.fatrop_levers`` measures it; the
#: fatrop plugin's own ``convexify_strategy`` option changes nothing)
CONVEXIFY = None


def structured_nlp(maps: dict, fns: dict, start: ca.Function, goal: ca.Function, N: int,
                   time_term: Callable, end_term: Callable | None, objective_scale: float,
                   lagrangian_gradient: bool = False) -> tuple[dict, dict]:
    """The NLP with hand-assembled derivatives: the stage functions (``maps``: ``eval``,
    ``jac``, ``hess`` mapped over the N stages) give the blocks, placed by stage (the Jacobian
    is block bidiagonal, the Hessian block diagonal).

    Returns the NLP ``{"x", "f", "g"}`` and its derivative Functions: ``grad_f``
    (``nlp_grad_f``: f and its gradient), ``jac_g`` (``nlp_jac_g``), ``hess_lag``
    (``nlp_hess_l``: the Lagrangian's Hessian, upper triangle) and, with
    ``lagrangian_gradient``, ``grad`` (the gradient alone), ``grad_lag_hess`` (the
    Lagrangian's gradient with the full Hessian) and ``grad_lag`` (``nlp_grad``).
    """
    nx, nu, n_r = fns["nx"], fns["nu"], fns["n_rows"]
    ns = nx + nu
    V = ca.MX.sym("x", N * ns + nx)
    p = ca.MX.sym("p", 0)
    XU = ca.reshape(V[:N * ns], ns, N)
    X, xN = XU[:nx, :], V[N * ns:]
    f, g = stage_nlp(V, maps["eval"], fns, start, goal, N, time_term, end_term, objective_scale)

    R, J = maps["jac"](XU)
    grad = ca.densify(ca.gradient(f, V))  # dense: the solvers copy a dense gradient
    grad_f = ca.Function("nlp_grad_f", [V, p], [f, grad], ["x", "p"], ["f", "grad_f_x"])

    A = -ca.sparsify(ca.DM(fns["A"]))

    def selector(k):
        sel = fns["select"][k]
        return ca.DM(ca.Sparsity.triplet(len(sel), n_r, list(range(len(sel))), sel), 1.0)

    Sel = [selector(k) for k in range(N)]
    n_start = start.size1_out(0)

    def jacobian(fun):
        xs = ca.SX.sym("x", fun.size1_in(0))
        return ca.Function(f"{fun.name()}_jac", [xs], [ca.jacobian(fun(xs), xs)])

    start_jac, goal_jac = jacobian(start), jacobian(goal)

    def block_diagonal(stage_rows, start_block, goal_block):
        """The diagonal blocks of the Jacobian: per stage its gap, (stage 0) its start
        rows, then ``stage_rows[k]``; the goal rows last."""
        diag = [ca.vertcat(A, ca.horzcat(start_block, ca.MX(n_start, nu)), stage_rows[0])]
        diag += [ca.vertcat(A, stage_rows[k]) for k in range(1, N)]
        return diag + [goal_block]

    # the Jacobian placed from the stages' blocks, written on symbols and applied as one gather
    parts = [ca.MX.sym("J", J.sparsity()), ca.MX.sym("start", start_jac.sparsity_out(0)),
             ca.MX.sym("goal", goal_jac.sparsity_out(0))]
    blocks = ca.horzsplit(parts[0], list(range(0, N * ns + 1, ns)))
    diag = block_diagonal([ca.mtimes(Sel[k], blocks[k]) for k in range(N)], parts[1], parts[2])
    # the +I of x_{k+1} in the gap of stage k; offsets of the stages' rows
    row0 = np.cumsum([0] + [block.shape[0] for block in diag[:-1]])
    rows = [int(r) + i for r in row0[:N] for i in range(nx)]
    cols = [(k + 1) * ns + i for k in range(N) for i in range(nx)]
    shape = (int(row0[-1]) + diag[-1].shape[0], (N + 1) * ns - nu)
    shift = ca.DM(ca.Sparsity.triplet(*shape, rows, cols), 1.0)
    Jg = placement(ca.diagcat(*diag) + shift, parts, [J, start_jac(X[:, 0]), goal_jac(xN)])
    # g from the rows that the Jacobian's stage functions return with it
    _, g_rows = stage_nlp(V, R, fns, start, goal, N, time_term, end_term, objective_scale)
    jac_g = ca.Function("nlp_jac_g", [V, p], [g_rows, Jg], ["x", "p"], ["g", "jac_g_x"])

    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
    lam_sym = ca.MX.sym("lam", g.shape[0])
    Lam = []
    for k in range(N):  # the multipliers of stage k's rows, in the layout of the stage
        o = int(row0[k]) + nx + (n_start if k == 0 else 0)
        Lam.append(ca.mtimes(Sel[k].T, lam_sym[o:o + Sel[k].shape[0]]))
    Lam = placement(ca.horzcat(*Lam), [lam_sym], [lam_g])
    lam_start = lam_g[nx:nx + n_start]
    lam_goal = lam_g[g.shape[0] - goal.size1_out(0):]
    sigma = objective_scale * lam_f  # the stages' objective terms are scaled too
    H_stages, G_stages = maps["hess"](XU, Lam, ca.repmat(sigma, 1, N))
    Hs = ca.horzsplit(H_stages, list(range(0, N * ns + 1, ns)))

    def boundary_hess(fun, x, lam):
        xs, ls = ca.SX.sym("x", fun.size1_in(0)), ca.SX.sym("l", fun.size1_out(0))
        h = ca.hessian(ca.dot(ls, fun(xs)), xs)[0]
        return ca.Function(f"{fun.name()}_hess", [xs, ls], [h])(x, lam)

    Hs[0] = Hs[0] + ca.diagcat(boundary_hess(start, X[:, 0], lam_start), ca.MX(nu, nu))
    H_goal = boundary_hess(goal, xN, lam_goal)
    if end_term is not None:  # the end terms' Hessian, in the last node's block
        xs = ca.SX.sym("x", nx)
        H_end = ca.Function("ocp_end_hess", [xs], [ca.hessian(end_term(xs), xs)[0]])
        H_goal = H_goal + sigma * H_end(xN)
    if CONVEXIFY is not None:
        Hs = [ca.convexify(ca.densify(h), CONVEXIFY) for h in Hs]
        H_goal = ca.convexify(ca.densify(H_goal), CONVEXIFY)
    H = ca.diagcat(*Hs, H_goal)
    hess = ca.Function("nlp_hess_l", [V, p, lam_f, lam_g], [ca.triu(H)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    derivatives = {"grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess}
    if lagrangian_gradient:
        # the Lagrangian's gradient: the stages' rows and objective terms from the stage
        # Hessian function (which computes it anyway), the linear gaps and the boundary
        # rows from their Jacobian, the time term
        rest = ca.diagcat(*block_diagonal([ca.MX(Sel[k].shape[0], ns) for k in range(N)],
                                          start_jac(X[:, 0]), goal_jac(xN)))
        t_term, e_term = _terms(time_term, end_term, X[:, 0], xN)
        outside = objective_scale * (t_term + e_term)
        grad_time = ca.gradient(outside, V) if isinstance(outside, ca.MX) else 0
        grad_lag = (lam_f * grad_time + ca.vertcat(ca.vec(G_stages), ca.MX(nx, 1))
                    + ca.mtimes((rest + shift).T, lam_g))
        derivatives.update(
            grad=ca.Function("nlp_grad_f", [V, p], [grad]),
            grad_lag_hess=ca.Function("nlp_hess_l", [V, p, lam_f, lam_g], [grad_lag, H]),
            grad_lag=ca.Function("nlp_grad", [V, p, lam_f, lam_g], [f, g, grad_lag, ca.MX(0, 1)],
                                 ["x", "p", "lam_f", "lam_g"], ["f", "g", "grad_x", "grad_p"]))
    return {"x": V, "f": f, "g": g}, derivatives


def tighten(rows: np.ndarray, fns: dict, g_index: list, lbg: np.ndarray, ubg: np.ndarray,
            R: int, trigger: float, factor: float) -> bool:
    """Move the bounds of the nonlinear path rows inwards where the motion exceeds them
    between the points (the adaptive refinement of ``Problem.solve``), in place.

    ``rows``: (N, R + 1, n_point_rows) the point rows (scaled) on a grid R times finer than
    the intervals, ``fns`` the stage description, ``g_index`` per stage the map template row
    -> index in g (:func:`row_layout`). Where a path row of interval k leaves its bound by more
    than ``trigger`` (in units of the bound), that row's bounds at the points of interval k
    (its stage's, and the next stage's first) move inwards by ``factor`` times the overshoot
    measured between the points (at least by the excess). Returns whether any bound moved.
    """
    n_p, n_kin, J = fns["n_point_rows"], fns["n_kin"], fns["n_points"]
    N = rows.shape[0]
    lo, hi = fns["point_lower"], fns["point_upper"]
    # the fine samples that are constrained points: sigma_j = j / J and sigma = 1
    sampled = rows[:, [round(j * R / J) for j in range(J)] + [R], :]
    with np.errstate(invalid="ignore"):
        above = np.max(rows, axis=1) - hi[None, :]  # (N, n_p)
        below = lo[None, :] - np.min(rows, axis=1)
        over_hi = np.max(rows, axis=1) - np.max(sampled, axis=1)  # overshoot between points
        over_lo = np.min(sampled, axis=1) - np.min(rows, axis=1)
    moved = False
    path = np.zeros(n_p, bool)
    path[fns["path_rows"]] = True  # not the point constraints (rows at one node only)
    violated = ((above > trigger) | (below > trigger)) & path[None, :]
    for k, r in zip(*np.nonzero(violated)):
        # the rows of interval k: its points, and the next stage's first (its end node)
        targets = [g_index[k].get(n_kin + j * n_p + r) for j in range(J + 1)]
        if k + 1 < N:
            targets.append(g_index[k + 1].get(n_kin + r))
        for g in (g for g in targets if g is not None):
            if above[k, r] > trigger:
                ubg[g] = min(ubg[g] - above[k, r], hi[r] - factor * over_hi[k, r])
            if below[k, r] > trigger:
                lbg[g] = max(lbg[g] + below[k, r], lo[r] + factor * over_lo[k, r])
            if lbg[g] > ubg[g]:  # a band narrower than the overshoot: its middle
                lbg[g] = ubg[g] = 0.5 * (lbg[g] + ubg[g])
            moved = True
    return moved


def row_scaled(problem: dict, derivatives: dict | None) -> tuple[dict, dict | None]:
    """The NLP with every constraint row scaled by a factor of its own: ``g_i -> c_i g_i``
    with ``c = exp(p)``, the NLP's parameter ``p`` (one entry per row; 0, the default, is the
    NLP itself). The bounds scale with the rows (the caller's ``c * lbg``, ``c * ubg``) and
    the multipliers of the scaled rows are ``lam_i / c_i``.

    A positive row scale leaves the solution and the barrier problems of an interior-point
    method as they are (``log(c_i s_i) = log c_i + log s_i``), but not its start: fatrop sets
    every inequality multiplier of the rows it is given to 1, which is ``c_i`` in row i. So
    ``c`` from a previous solution's multipliers (:func:`warm_row_scale`) starts a re-solve at
    them, the dual warm start that fatrop does not offer (``benchmarks/results/solve_levers.md``).

    ``derivatives``: the functions of :func:`structured_nlp` that take ``p`` (all of them),
    returned with the scaled rows, Jacobian and multipliers; None for an NLP that the solver
    differentiates itself.
    """
    V, g = problem["x"], problem["g"]
    n_g = g.shape[0]
    P = (ca.MX if isinstance(V, ca.MX) else ca.SX).sym("p", n_g)
    c = ca.exp(P)
    scaled = {**problem, "p": P, "g": c * g}
    if derivatives is None:
        return scaled, None
    x, p0 = ca.MX.sym("x", V.shape[0]), ca.MX(0, 1)
    p, lam_f, lam_g = ca.MX.sym("p", n_g), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
    c = ca.exp(p)
    out = {}
    for key, fun in derivatives.items():  # by output name: g, jac_g_x, grad_p
        args = [x, p0, lam_f, c * lam_g][:fun.n_in()]
        res = list(fun(*args)) if fun.n_out() > 1 else [fun(*args)]
        names = [fun.name_out(i) for i in range(fun.n_out())]
        for i, name in enumerate(names):  # the rows and their Jacobian: row i times c_i
            if name == "g":
                res[i] = c * res[i]
            elif name == "jac_g_x":
                res[i] = ca.mtimes(ca.diag(c), res[i])
            elif name == "grad_p":  # the gradient in p, not computed (calc_lam_p False)
                res[i] = ca.MX(n_g, 1)
        out[key] = ca.Function(fun.name(), [x, p, lam_f, lam_g][:fun.n_in()], res,
                               fun.name_in(), names)
    return scaled, out


def warm_row_scale(lam_g: np.ndarray, equality: np.ndarray, floor: float) -> np.ndarray:
    """``p`` of :func:`row_scaled` that starts fatrop at the multipliers ``lam_g`` (of the
    unscaled rows): ``log max(|lam_i|, floor)`` for the inequality rows, 0 for the equalities
    (their multipliers fatrop computes itself). ``floor``: the start of the rows that were
    inactive (in the units of the solver's objective)."""
    p = np.log(np.maximum(np.abs(np.asarray(lam_g, float).reshape(-1)), floor))
    p[np.asarray(equality, bool)] = 0.0
    return p
