"""Tests of the NLP's building blocks (:mod:`ocp.nlp`): the Bernstein rows and the placement of
the banded derivatives.

References: the polynomial of the exact chain evaluated with numpy and its Bernstein
coefficients by interpolation in the Bernstein basis; CasADi's evaluation of the placement's
own expression.
"""

from __future__ import annotations

from math import comb

import casadi as ca
import numpy as np
import pytest

from ocp.integrator_chain import transition
from ocp.nlp import bernstein_coefficients, placement


def _chain(N: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (p0..p3 of one joint, normalised time, N + 1 of them) and the w of every interval
    of the exact chain from a random start and random w."""
    rng = np.random.default_rng(seed)
    w = rng.normal(size=N)
    Phi, Gamma = transition(1.0 / N)
    p = [rng.normal(size=4)]
    for k in range(N):
        p.append(Phi @ p[-1] + Gamma * w[k])
    return np.array(p), w


def _bernstein_by_interpolation(poly: np.polynomial.Polynomial, d: int) -> np.ndarray:
    """The Bernstein coefficients of ``poly`` (degree <= d on [0, 1]) from its values at d + 1
    points: the basis matrix solved, not the conversion formula."""
    s = np.linspace(0.0, 1.0, d + 1)
    basis = np.array([[comb(d, j) * x ** j * (1 - x) ** (d - j) for j in range(d + 1)] for x in s])
    return np.linalg.solve(basis, poly(s))


@pytest.mark.parametrize("r", [0, 1, 2, 3])
def test_bernstein_coefficients_are_those_of_the_interval_polynomial(r):
    N = 9
    p, w = _chain(N, seed=r)
    d = 4 - r
    for k in range(N):
        y = np.r_[p[k], w[k]]
        # p_r(sigma) on interval k, sigma in [0, 1]: sum_i p_{r+i} (sigma / N)^i / i!
        a = [y[r + i] / (N ** i * np.prod(np.arange(1, i + 1))) for i in range(d + 1)]
        expected = _bernstein_by_interpolation(np.polynomial.Polynomial(a), d)
        np.testing.assert_allclose(bernstein_coefficients(r, N) @ y, expected, atol=1e-11)


@pytest.mark.parametrize("r", [0, 1, 2])
def test_an_inner_node_is_the_mean_of_the_inner_coefficients_next_to_it(r):
    """What leaves the node rows of q, q', q'' out: on the exact chain q^(r+1) is continuous,
    so at every inner node the value (the chain's state) is the mean of the inner Bernstein
    coefficients next to it, b_{d-1} of the interval before and b_1 of the one after: bounding
    those bounds the node."""
    N = 11
    p, w = _chain(N, seed=10 + r)
    B = bernstein_coefficients(r, N)
    d = 4 - r
    for k in range(1, N):
        before, after = B @ np.r_[p[k - 1], w[k - 1]], B @ np.r_[p[k], w[k]]
        assert p[k, r] == pytest.approx(0.5 * (before[d - 1] + after[1]), abs=1e-12)
    # q''' (d = 1) has no inner coefficient: its nodes need rows of their own
    assert bernstein_coefficients(3, N).shape[0] == 2


def test_placement_is_the_expression_as_one_gather():
    rng = np.random.default_rng(0)
    J = ca.MX.sym("J", ca.Sparsity.lower(4))
    b = ca.MX.sym("b", 3)
    sel = ca.DM(ca.Sparsity.triplet(2, 4, [0, 1], [3, 1]), 1.0)
    expr = ca.diagcat(ca.mtimes(sel, J), ca.vertcat(b.T, ca.DM([[2.0, 0.0, -1.5]])))
    expr = expr + ca.DM(ca.Sparsity.triplet(4, 7, [0], [6]), 7.0)  # a constant off the blocks
    x, y = ca.MX.sym("x", J.sparsity()), ca.MX.sym("y", 3)  # the values: other expressions
    values = [ca.sin(x), 3 * y]
    placed = ca.Function("placed", [x, y], [placement(expr, [J, b], values)])
    direct = ca.Function("direct", [x, y], [ca.substitute([expr], [J, b], values)[0]])
    xv, yv = ca.DM(J.sparsity(), rng.normal(size=J.nnz())), rng.normal(size=3)
    assert placed.sparsity_out(0) == direct.sparsity_out(0)
    np.testing.assert_array_equal(placed(xv, yv).full(), direct(xv, yv).full())
    assert placed.n_nodes() < direct.n_nodes()


def test_placement_refuses_an_entry_that_combines_inputs():
    a, b = ca.MX.sym("a", 2), ca.MX.sym("b", 2)
    with pytest.raises(ValueError, match="not one nonzero"):
        placement(a + b, [a, b], [a, b])
