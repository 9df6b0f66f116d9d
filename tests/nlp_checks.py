"""Checks of the planner's NLP shared by the OCP tests."""

from __future__ import annotations

import numpy as np

#: objectives and boundary data of the derivative checks: a free-T problem with every
#: objective term, and a fixed-T problem with a goal acceleration left free
DERIVATIVE_CASES = {
    "free T": dict(objective={"time": 1.0, "energy": 0.3, "jerk": 1e-4}),
    "fixed T": dict(objective={"energy": 1.0, "jerk": 1e-3}, T=1.1,
                    goal_derivatives=([0.5, 0.0], None, [0.0, 0.0])),
}


def _close(u, v) -> None:
    u, v = np.asarray(u), np.asarray(v)
    assert np.count_nonzero(v) > 0
    np.testing.assert_allclose(u, v, atol=1e-12 * (1 + np.abs(v).max()))


def assert_stage_derivatives_equal_ad(make_problem) -> None:
    """The hand-assembled derivatives of the stage-ordered NLP (per-point derivatives,
    compiled, placed stage by stage) equal CasADi's AD of the whole expanded NLP, at a
    perturbed guess, to 1e-12 relative: for IPOPT the constraint Jacobian, the (upper
    triangle of the) Lagrangian Hessian and the objective gradient; for fatrop the functions
    it is given instead, those of the first solve and those of the re-solves, whose rows are
    scaled (:func:`ocp.nlp.row_scaled`, a random scale): the rows and their Jacobian, the
    Lagrangian's gradient ``lam_f grad f + J^T (s lam)`` with the full Hessian, and the
    objective gradient.

    Parameters
    ----------
    make_problem : callable
        ``make_problem(solver, solver_options) -> ocp.Problem`` (with any user terms); called for IPOPT with
        ``{"structured_derivatives": True}`` and ``False`` (the reference), and for fatrop
        with ``{"structured_derivatives": True}``.
    """
    solvers = []
    for structured in (True, False):
        problem = make_problem("ipopt", {"structured_derivatives": structured})
        problem._build()
        solvers.append(problem._solver)
    structured, reference = solvers
    x0 = np.clip(problem._initial_point(problem.linear_guess()), problem._lbx, problem._ubx)
    rng = np.random.default_rng(0)
    x = x0 + 0.05 * rng.normal(size=x0.size)
    lam = rng.normal(size=reference.get_function("nlp_jac_g").size1_out(0))
    lam_f = 0.8
    for name, args in (("nlp_jac_g", [x, []]), ("nlp_hess_l", [x, [], lam_f, lam]),
                       ("nlp_grad_f", [x, []])):
        a, b = (s.get_function(name)(*args) for s in (structured, reference))
        a, b = (v if isinstance(v, (list, tuple)) else [v] for v in (a, b))
        for u, v in zip(a, b, strict=True):
            _close(u.full(), v.full())

    # fatrop's re-solves get their rows scaled by exp(p) (ocp.nlp.row_scaled): row i times
    # s_i, its multiplier lam_i standing for s_i lam_i of the reference's row; the first
    # solve's solver has the rows as they are (s = 1, no p)
    fatrop = make_problem("fatrop", {"structured_derivatives": True})
    fatrop._build()
    c = fatrop._objective_scale  # fatrop's NLP objective is c times IPOPT's (the reference)
    g, J = (v.full() for v in reference.get_function("nlp_jac_g")(x, []))
    grad = c * reference.get_function("nlp_grad_f")(x, [])[1].full().reshape(-1)
    scaled = 0.5 * rng.normal(size=lam.size)
    for solver, p in ((fatrop._solver, []), (fatrop._warm_solver(), scaled)):
        s = np.exp(p) if len(p) else np.ones(lam.size)
        H = reference.get_function("nlp_hess_l")(x, [], c * lam_f, s * lam).full()
        H = H + np.triu(H, 1).T
        gs, Js = solver.get_function("nlp_jac_g")(x, p)
        _close(gs.full().reshape(-1), s * g.reshape(-1))
        _close(Js.full(), s[:, None] * J)
        grad_lag, hess = solver.get_function("nlp_hess_l")(x, p, lam_f, lam)
        _close(grad_lag.full().reshape(-1), lam_f * grad + J.T @ (s * lam))
        _close(hess.full(), H)
        _close(solver.get_function("nlp_grad_f")(x, p).full().reshape(-1), grad)
        out = solver.get_function("nlp_grad")(x, p, lam_f, lam)
        _close(out[1].full().reshape(-1), s * g.reshape(-1))
        _close(out[2].full().reshape(-1), lam_f * grad + J.T @ (s * lam))
