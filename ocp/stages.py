"""One stage of the transcription: its gap, its path rows and their derivatives.

:func:`stage_functions` turns a problem description (the limits, the objective's weights, the
user's rows and the point function of :class:`ocp.problem.Problem`) into what one stage k < N
of the stage-ordered NLP needs: the exact gap of the integrator chain, the kinematic rows on
the Bernstein coefficients (:func:`ocp.nlp.bernstein_coefficients`), the rows kept per stage,
and the stage functions assembled from the derivatives of one sample point
(:func:`ocp.transcription.point_derivatives`). :mod:`ocp.nlp` places them stage by stage.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from . import transcription
from .integrator_chain import transition
from .limits import KINEMATIC, MOTOR_SIDE
from .nlp import bernstein_coefficients

#: True adds the node rows of q', q'' that the inner Bernstein coefficients imply (dependent
#: rows, the same feasible set; ``benchmarks.sea_levers`` compares the two layouts)
REDUNDANT_NODE_ROWS = False
#: False leaves the motor torque rows at the inner points out, the other motor-side rows stay
#: (``benchmarks.sea_levers`` measures it: the refinement then needs many more re-solves)
INNER_U_ROWS = True


def stage_functions(n: int, N: int, D: np.ndarray, limits: dict, objective_weights: dict,
                    T_fixed: float | None, n_design: int, sample_points: tuple, user_rows: dict,
                    point_function: Callable, has_integrals: bool,
                    goal_free: bool, free_goal_derivatives=(False, False, False)) -> dict:
    """Everything about one stage k < N, in the scaled variables ``v = (x_k, u_k)``.

    Returns a dict with the gap matrix ``A`` (``x_{k+1} = A v``, exact chain), the row
    bounds, ``select``: the rows kept at stage 0, at the stages in between and at the last
    one (module docstring of :mod:`ocp.problem`), and the Functions ``eval`` (v -> rows, e),
    ``jac`` (v -> rows, e, d rows / dv, de/dv) and ``hess`` (v, lam, sigma -> Hessian of
    lam^T rows + sigma e), with e the stage's share of the jerk and energy terms of the objective.

    The sample points of the interval see ``y_j = S_j v + c_j`` (affine: the exact chain),
    so with r(y) the rows of one point the stage Jacobian is ``dr/dy(y_j) S_j`` and the
    Hessian ``sum_j S_j^T H(y_j) S_j``: CasADi differentiates one point symbolically and
    the stage functions call those derivatives, instead of differentiating every point's
    expanded graph.

    Parameters
    ----------
    n, N
        Joints and intervals.
    D
        The scale of the variables of one stage (``Problem._scale``).
    limits
        The limits of :mod:`ocp.limits` (name -> (lower, upper)).
    objective_weights
        The objective's weights (name -> weight).
    T_fixed
        The fixed duration, or None with T a variable.
    n_design
        The number of designed stiffnesses K_g (0 without).
    sample_points
        The sigma_j of the inner points and the Simpson weights (``Problem._sample_points``).
    user_rows
        The user's constraints as rows of the point function (``Problem._user_rows``).
    point_function
        ``point_function(names, energy, physical=False)``: the point function of the
        description (``Problem._point_function``).
    has_integrals
        Whether the objective has user integrals.
    goal_free
        Whether the last node's state is not fixed (free goal derivatives, a Cartesian goal).
    free_goal_derivatives
        Which of q', q'', q''' are free at the goal (their last node values are rows then).

    Returns
    -------
    dict
        The stage description consumed by :mod:`ocp.nlp` and ``Problem.solve``.
    """
    lim = limits
    has_T, nd = T_fixed is None, n_design
    nz, nx, nu = 4 * n, 4 * n + int(has_T) + nd, n
    kd = nz + int(has_T)  # the designed stiffnesses K_g: x[kd:nx], copied like T
    In = np.eye(n)
    v = ca.SX.sym("v", nx + nu)
    z, w = D[:nz] * v[:nz], D[nx:] * v[nx:]
    T = D[nz] * v[nz] if has_T else ca.DM(T_fixed)

    # the gap x_{k+1} = A v (exact chain in normalised time; T_{k+1} = T_k)
    Phi, Gamma = transition(1.0 / N)
    A = np.zeros((nx, nx + nu))
    A[:nz, :nz] = np.kron(Phi, In) * D[None, :nz] / D[:nz, None]
    A[:nz, nx:] = np.kron(Gamma[:, None], In) * D[None, nx:] / D[:nz, None]
    if has_T:
        A[nz, nz] = 1.0
    A[kd:nx, kd:nx] = np.eye(nd)

    # kinematic rows: the inner Bernstein coefficients of q^(r) on the interval, and node
    # values only where no inner coefficients imply them. For r <= 2, q^(r+1) is continuous
    # (the chain), so at an inner node k the value is the mean of the inner coefficients next
    # to it, b_0^k = (b_{d-1}^{k-1} + b_1^k) / 2 (equal intervals, equal degree d = 4 - r):
    # bounding those bounds the node, and a row of its own would only be a dependent row where
    # a limit is active on an arc. The linear q''' (d = 1) has no inner coefficient: its inner
    # nodes are rows. The last node's values (the coefficients b_d of the last stage) are rows
    # where the goal leaves them free; otherwise they are constants, checked before solving.
    rows, lo, hi, node_rows, end_rows = [], [], [], [], []
    Y = ca.vertcat(z, w)
    for r, name in enumerate(KINEMATIC):
        if name not in lim:
            continue
        if r == 0:  # q at the nodes: simple bounds of the variables
            joints = np.flatnonzero(np.isfinite(lim[name][0]) | np.isfinite(lim[name][1]))
            scale, b_lo, b_hi = np.ones(n), lim[name][0], lim[name][1]
        else:
            joints, scale = np.arange(n), lim[name][1]
            b_lo, b_hi = -np.ones(n), np.ones(n)
        coefficients = bernstein_coefficients(r, N)
        d = 4 - r
        for j, row in enumerate(coefficients):
            node = j == 0 and r > 0 and (d < 2 or REDUNDANT_NODE_ROWS)
            end = j == d and r > 0 and bool(free_goal_derivatives[r - 1])
            if 0 < j < d or node or end:
                first = sum(len(b) for b in lo)
                (node_rows if node else end_rows if end else []).extend(
                    range(first, first + joints.size))
                coeff = ca.mtimes(np.kron(row[None, :], In), Y) / (T ** r * ca.DM(scale))
                rows.append(coeff[joints.tolist()])
                lo.append(b_lo[joints])
                hi.append(b_hi[joints])
    r_kin = ca.vertcat(*rows) if rows else ca.SX(0, 1)
    e_kin = ca.SX(0)
    if "jerk" in objective_weights:
        a, b, h = z[3 * n:] / T ** 3, w / T ** 4, T / N
        e_kin = objective_weights["jerk"] * h * ca.sum1(a * a + a * b * h + b * b * h * h / 3)
    n_kin = r_kin.shape[0]
    lam_k, sigma = ca.SX.sym("lam", n_kin), ca.SX.sym("sigma")
    kin = ca.Function("ocp_kinematic", [v], [r_kin, e_kin])
    kin_jac = ca.Function("ocp_kinematic_jac", [v], [r_kin, e_kin, ca.jacobian(r_kin, v),
                                                      ca.gradient(e_kin, v)])
    H_kin, g_kin = ca.hessian(ca.dot(lam_k, r_kin) + sigma * e_kin, v)
    kin_hess = ca.Function("ocp_kinematic_hess", [v, lam_k, sigma], [H_kin, g_kin])

    # motor-side and user rows at the sample points: one point's function and its
    # derivatives; the point's rows are [motor-side (names), user path rows, user point rows]
    names = [name for name in MOTOR_SIDE if name in lim]
    energy = objective_weights.get("energy", 0.0)
    sigmas, simpson = sample_points
    user = user_rows
    use_points = bool(names) or energy > 0 or user["n"] > 0 or has_integrals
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
            cj[5 * n] = T_fixed
        S.append(ca.sparsify(ca.DM(Sj)))
        c.append(ca.DM(cj))
    has_e = energy > 0 or has_integrals
    point = point_function(names, has_e)
    n_p = point.size1_out(0)
    n_m = n_p - user["n"]
    n_u = n if "u" in names else 0  # u comes first in MOTOR_SIDE
    for _ in points:
        lo.append(np.concatenate([-np.ones(n_m), user["lower"]]))
        hi.append(np.concatenate([np.ones(n_m), user["upper"]]))
    # Rows kept per stage. At sigma = 1 only u and the user rows that depend on q''''
    # (the others are those of sigma = 0 of the next stage), except at the last stage if
    # the goal state is not fixed; at stage 0 not the node rows, and at sigma = 0 only
    # what depends on q'''' (the rest are constants of the start state, checked before
    # solving). With K free the motor-side rows at the nodes 0 and N depend on K.
    J = len(sigmas)  # the point sigma = 1
    path = [n_m + i for i in user["path"]]
    path_varying = [n_m + i for i in user["path"] if user["varying"][i]]
    motor_start = list(range(n_m)) if nd else list(range(n_u))
    last_all = bool(goal_free or nd)

    def block(j, idx):
        return [n_kin + j * n_p + i for i in idx]

    def at_node(k, varying_only):
        return [n_m + i for i in user["at"].get(k, []) if user["varying"][i] or not varying_only]

    def kinematic(k):
        """The kinematic rows kept at stage k: not the start node's, the end node's only at
        the last stage."""
        return [i for i in range(n_kin) if not (k == 0 and i in node_rows)
                and (i not in end_rows or k == N - 1)]

    select = []
    for k in range(N):
        kept = kinematic(k)
        if use_points:
            for j in range(J):
                if k == 0 and j == 0:
                    kept += block(0, motor_start + path_varying + at_node(0, True))
                else:
                    motor = range(n_u if j > 0 and not INNER_U_ROWS else 0, n_m)
                    kept += block(j, list(motor) + path + (at_node(k, False) if j == 0
                                                           else []))
            if k < N - 1:
                kept += block(J, list(range(n_u)) + path_varying)
            else:
                kept += block(J, (list(range(n_m)) if last_all else list(range(n_u)))
                              + (path if last_all else path_varying)
                              + at_node(N, not last_all))
        select.append(kept)
    if not use_points:
        select = [kinematic(k) for k in range(N)]
    outer = energy if not has_integrals else 1.0  # integrals: weights inside e
    weights = [outer * cj / N for cj in simpson]

    def rows(vm, point):
        """The rows of a stage."""
        return ca.vertcat(kin(vm)[0], *[point(ca.mtimes(Sj, vm) + cj)[0]
                                        for Sj, cj in zip(S, c)])

    def objective(vm):
        e = kin(vm)[1]
        for j, (Sj, cj) in enumerate(zip(S, c)) if has_e else ():
            e = e + weights[j] * point(ca.mtimes(Sj, vm) + cj)[1]
        return e

    physical = point_function(names, has_e, physical=True)
    # the map of the stage's variables to each point, y = S_j x + c_j: its nonzeros lie in
    # the pattern of the inner points (the node's is diagonal), whatever the grid
    pattern = ca.Sparsity(5 * n + 1 + nd, nx + nu)
    for Sj in S:
        pattern = pattern + Sj.sparsity()
    S_nz = [ca.DM(ca.project(Sj, pattern)).nonzeros() for Sj in S]
    point_derivatives = transcription.point_builder(point, physical, n, nd, has_e, pattern)

    def at_points(f, *columns):
        """``f`` at the stage's points: ``columns[i][j]`` is input i at point j. ``f`` takes
        as many points per call as its first input has columns (the compiled derivatives
        evaluate several at once, :func:`ocp.backends.point_functions`); the last call's
        empty places get the first point of the call, and their outputs are dropped.
        Returns per output the list of its values at the points."""
        lanes = f.size2_in(0)
        values = [[] for _ in range(f.n_out())]
        for first in range(0, len(S), lanes):
            group = range(first, min(first + lanes, len(S)))
            inputs = [ca.horzcat(*[col[j] for j in group],
                                 *[col[first]] * (lanes - len(group))) for col in columns]
            for i, out in enumerate(f(*inputs)):
                values[i] += ca.horzsplit(out, out.size2() // lanes)[:len(group)]
        return values

    jac_y = point.jac_sparsity(0, 0)
    hess_y = ca.Sparsity.dense(point.size1_in(0), point.size1_in(0))

    def jac_pattern(Sj):
        """The pattern of J_y S_j (J_y's from the point function)."""
        return ca.mtimes(ca.DM(jac_y, 1.0), ca.DM(Sj.sparsity(), 1.0)).sparsity()

    def hess_pattern(Sj):
        """The pattern of S_j^T H_y S_j (H_y taken dense)."""
        St = ca.DM(Sj.sparsity(), 1.0)
        return ca.mtimes([St.T, ca.DM(hess_y, 1.0), St]).sparsity()

    def stage_functions(point, point_jac, point_hess) -> list:
        """rows, (rows, Jacobian) and Lagrangian Hessian of a stage from the point's
        (``point_jac`` and ``point_hess`` in the stage's variables,
        :func:`ocp.transcription.point_derivatives`; they may take several points per call:
        their map)."""
        vm = ca.MX.sym("v", nx + nu)
        x, maps = [vm] * len(S), [ca.DM(nz) for nz in S_nz]
        evaluate = ca.Function("ocp_stage", [vm], [rows(vm, point)], ["v"], ["rows"])
        r_kin, _, j_kin, _ = kin_jac(vm)
        R, J = at_points(point_jac, x, maps, c)
        # the compiled products have the pattern of all points' maps; each point's own is
        # smaller (the node's map is diagonal): its structural zeros leave the NLP's pattern
        J = [ca.project(Jj, jac_pattern(Sj)) for Jj, Sj in zip(J, S)]
        jac = ca.Function("ocp_stage_jac", [vm], [ca.vertcat(r_kin, *R), ca.vertcat(j_kin, *J)],
                          ["v"], ["rows", "jac_rows"])
        lam, sig = ca.MX.sym("lam", n_r), ca.MX.sym("sigma")
        H, G = kin_hess(vm, lam[:n_kin], sig)
        lam_points = [lam[n_kin + j * n_p:n_kin + (j + 1) * n_p] for j in range(len(S))]
        Hs, gs = at_points(point_hess, x, maps, c, lam_points, [sig * w for w in weights])
        Hs = [ca.project(Hj, hess_pattern(Sj)) for Hj, Sj in zip(Hs, S)]
        hess = ca.Function("ocp_stage_hess", [vm, lam, sig], [H + sum(Hs), G + sum(gs)],
                           ["v", "lam", "sigma"], ["hess", "grad"])
        return [evaluate, jac, hess]

    # the stage in plain SX (every point inlined): the rows of the tests' reference NLP,
    # and the objective, which CasADi differentiates (it is cheap: 0 for minimum time)
    rows_sx = rows(v, point)
    n_r = rows_sx.shape[0]
    return {"n_kin": n_kin, "n_point_rows": n_p if use_points else 0,
            "path_rows": list(range(n_m)) + path if use_points else [],
            "n_points": J if use_points else 0,
            "point_lower": np.concatenate([-np.ones(n_m), user["lower"]]) if use_points else None,
            "point_upper": np.concatenate([np.ones(n_m), user["upper"]]) if use_points else None,
            "A": A, "lbg": np.concatenate(lo) if lo else np.zeros(0),
            "ubg": np.concatenate(hi) if hi else np.zeros(0), "select": select,
            "point": point, "physical": physical, "point_derivatives": point_derivatives,
            "point_pattern": pattern,
            "stage_functions": stage_functions,
            "eval_sx": ca.Function("ocp_stage_sx", [v], [rows_sx]),
            "objective": ca.Function("ocp_stage_objective", [v], [objective(v)]),
            "nx": nx, "nu": nu, "n_rows": n_r}
