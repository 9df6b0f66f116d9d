"""The transcription's compiled core: the derivatives of one point of a stage.

The planner (:mod:`ocp.problem`) imposes the nonlinear path constraints (the motor-side limits
through the flat maps and the user's terms) and the integrands of the objective at sample
points of every interval. :func:`point_derivatives` gives the point function, its Jacobian and
its Lagrangian Hessian in the solver's variables of the point, which are compiled to C once and
cached (:mod:`ocp.compiled`; this module's source is part of the cache key, so editing the
problem description does not invalidate the libraries). The stage functions place them stage by
stage.
"""

from __future__ import annotations

import casadi as ca


def symmetric(A: ca.SX) -> ca.SX:
    """The symmetric matrix of ``A``'s upper triangle: the entries below the diagonal are the
    same expressions as those above (computing them as products of their own would repeat
    the sums in another order, which common-subexpression elimination does not merge)."""
    upper = ca.triu(A)
    return upper + ca.tril(upper.T, False)


def point_builder(point: ca.Function, physical: ca.Function, n: int, nd: int, has_e: bool,
                  pattern: ca.Sparsity):
    """``build()`` for :func:`ocp.compiled.compile_functions`: :func:`point_derivatives` of
    these arguments, called only when the cache misses (this module's source keys the cache)."""
    def build() -> list:
        return point_derivatives(point, physical, n, nd, has_e, pattern)

    return build


def point_derivatives(point: ca.Function, physical: ca.Function, n: int, nd: int,
                      has_e: bool, pattern: ca.Sparsity) -> list:
    """The point function, and its Jacobian and Lagrangian Hessian in a stage's variables
    (what is compiled: it depends on the robot, the actuators, the limits, the user's terms
    and the pattern of the stage's map to a point, not on the grid).

    ``point``: y = (q, p1, p2, p3, w, T, K_g) -> (rows, e); ``physical``: the same of the
    physical inputs v = (q, dq, ddq, d3q, d4q, K_g) -> (rows, E) with e = T E. CasADi
    differentiates in v, and the chain rule carries the derivatives to y with
    v_r = p_r / T^r (p_4 = w): ``J_y = J_v D``, ``H_y = D^T H_v D + sum_i g_i d^2 v_i / dy^2``
    (+ the terms of the explicit T in e = T E), D = dv/dy. Differentiating through T instead
    costs more instructions.

    A stage's variables x reach the point as y = S x + c (:func:`ocp.stages.stage_functions`;
    S and c depend on the grid and the point's place in the interval, the nonzeros of S lie in
    ``pattern``). The derivatives take S (its nonzeros in ``pattern``) and c as inputs and
    return ``J_y S``, ``S^T H_y S`` and ``S^T g_y``: the products are part of the compiled
    code instead of sparse products per point at every evaluation. Returns ``[point, jac,
    hess]`` named ``ocp_point`` (of y), ``ocp_point_jac`` (x, S, c) -> (rows, jac) and
    ``ocp_point_hess`` (x, S, c, lam, sigma) -> (hess, grad).
    """
    n_p = physical.size1_out(0)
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
    H = symmetric(ca.mtimes([D.T, Hv, D])) + second
    if has_e:  # mu T E(v): the explicit T times v
        cross = ca.mtimes(D.T, mu * gE)
        H = H + ca.mtimes(cross, eT.T) + ca.mtimes(eT, cross.T)
    # the Lagrangian's gradient in y comes with the Hessian (forward over reverse
    # computes it anyway): fatrop needs it, and without it that would cost a Jacobian
    g = ca.mtimes(D.T, gv) + (mu * E * eT if has_e else 0)
    x, c = ca.SX.sym("x", pattern.size2()), ca.SX.sym("c", pattern.size1())
    S = ca.SX.sym("S", pattern)
    point_y = ca.Function("point_y", [y, lam_p, mu], [R, ca.mtimes(Jv, D), H, g])
    R, Jy, H, g = point_y(ca.mtimes(S, x) + c, lam_p, mu)
    inputs = [x, S.nz[:], c]
    jac = ca.Function("ocp_point_jac", inputs, [R, ca.mtimes(Jy, S)], ["x", "S", "c"],
                      ["rows", "jac"], {"cse": True})
    hess = ca.Function("ocp_point_hess", [*inputs, lam_p, mu],
                       [symmetric(ca.mtimes([S.T, H, S])), ca.mtimes(S.T, g)],
                       ["x", "S", "c", "lam", "sigma"], ["hess", "grad"], {"cse": True})
    return [point, jac, hess]
