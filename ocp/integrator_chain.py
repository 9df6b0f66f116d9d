"""The 4th-order integrator chain q'''' = v with v piecewise constant, discretised exactly.

With the state ``x = (q, q', q'', q''')`` and v constant over a step of length h,

    x_i(h) = sum_{j >= i} x_j h^(j-i) / (j-i)!  +  v h^(4-i) / (4-i)!      (i = 0..3)

that is ``x(h) = Phi(h) x(0) + Gamma(h) v`` with ``Phi`` upper triangular (Taylor coefficients)
and ``Gamma_i = h^(4-i)/(4-i)!``. There is no integration error: between grid nodes the state is
exactly this polynomial, which :class:`ocp.Solution` evaluates and ``Solution.verify`` samples.
"""

from __future__ import annotations

from math import factorial

import numpy as np

ORDER = 4  # q'''' is the control; the state holds q, q', q'', q'''


def propagate_blocks(x: list, v, h) -> list:
    """The same step on the derivative blocks ``x = [q, q', q'', q''']`` (any type with + * **,
    e.g. CasADi symbols, so that a symbolic h gives the state inside a step):
    ``x_i(h) = sum_{j >= i} x_j h^(j-i) / (j-i)! + v h^(4-i) / (4-i)!``."""
    return [sum(x[j] * (h ** (j - i) / factorial(j - i)) for j in range(i, ORDER))
            + v * (h ** (ORDER - i) / factorial(ORDER - i)) for i in range(ORDER)]


def transition(h) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma)`` of one step of length ``h`` (scalar or array of shape S).

    Returns ``Phi`` of shape S + (4, 4) and ``Gamma`` of shape S + (4,).
    """
    h = np.asarray(h, dtype=float)
    Phi = np.zeros(h.shape + (ORDER, ORDER))
    Gamma = np.zeros(h.shape + (ORDER,))
    for i in range(ORDER):
        for j in range(i, ORDER):
            Phi[..., i, j] = h ** (j - i) / factorial(j - i)
        Gamma[..., i] = h ** (ORDER - i) / factorial(ORDER - i)
    return Phi, Gamma


def propagate(x: np.ndarray, v: np.ndarray, h) -> np.ndarray:
    """State after a time ``h`` from ``x`` (shape S + (4, n)) under constant ``v`` (S + (n,)).

    ``h`` has shape S (or broadcasts to it); the result has shape S + (4, n).
    """
    Phi, Gamma = transition(h)
    return np.einsum("...ij,...jn->...in", Phi, x) + Gamma[..., :, None] * v[..., None, :]
