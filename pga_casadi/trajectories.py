"""Joint trajectories with exact time derivatives of any order, to feed the inverse dynamics.

Both return ``[q, q', ..., q^(count-1)]`` at one time ``t`` (each an n-vector), the argument list
of :func:`pga_casadi.inverse_dynamics` (``count = order + 3``):

* :func:`cosine_motion`: ``q_i(t) = A_i cos(w_i t)``; by default Müller's test motion of the
  Panda that the paper's validation uses (:data:`PAPER_AMPLITUDE`, :data:`PAPER_OMEGA`; source
  and caveats in ``docs/reference/paper-test-data.md``);
* :func:`polynomial_motion`: ``q(t) = sum_k c_k t^k / k!``, whose derivatives are polynomials
  again (``q^(m)(0) = c_m``), so every derivative order is generic and none is zero.
"""

from __future__ import annotations

from math import factorial

import numpy as np

#: Amplitudes A_i (rad) of the paper's test motion q_i = A_i cos(w_i t) of the Panda's 7 joints
#: (Gaz et al. 2019, eq. 31 and Table I; Müller 2021; the paper's Sect. 4.1).
PAPER_AMPLITUDE = np.array([-1.2944, 0.7175, -0.5691, 0.5849, 1.6216, -0.9188, 0.4218])
#: Angular frequencies w_i (rad/s) of the same motion.
PAPER_OMEGA = np.array([1.7074, 3.0800, 2.1085, 3.5904, 1.4183, 2.2856, 5.9275])


def cosine_motion(t: float, count: int, amplitude=PAPER_AMPLITUDE, omega=PAPER_OMEGA) -> list:
    """``[q, q', ..., q^(count-1)]`` of ``q_i = A_i cos(w_i t)`` at time ``t`` (s), closed form:
    ``q_i^(k) = A_i w_i^k cos(w_i t + k pi / 2)``.

    Parameters
    ----------
    t : float
        Time (s).
    count : int
        Number of derivatives returned, q included (``order + 3`` for inverse dynamics of
        ``order``).
    amplitude, omega : array_like, shape (n,)
        A_i (rad or m) and w_i (rad/s); default the paper's test motion of the Panda.

    Returns
    -------
    list of ndarray
        ``count`` arrays of shape (n,): ``q, q', ..., q^(count-1)`` at ``t``.
    """
    amplitude, omega = np.asarray(amplitude, dtype=float), np.asarray(omega, dtype=float)
    return [amplitude * omega**k * np.cos(omega * t + k * np.pi / 2) for k in range(count)]


def polynomial_motion(coefficients, t: float, count: int) -> list:
    """``[q, q', ..., q^(count-1)]`` of ``q(t) = sum_k c_k t^k / k!`` at time ``t`` (s).

    Parameters
    ----------
    coefficients : array_like, shape (K, n)
        ``c_k``, the k-th derivative of q at t = 0 (rad/s^k or m/s^k).
    t : float
        Time (s).
    count : int
        Number of derivatives returned, q included; those beyond K - 1 are zero.

    Returns
    -------
    list of ndarray
        ``count`` arrays of shape (n,): ``q^(m)(t) = sum_{k >= m} c_k t^(k-m) / (k-m)!`` for
        ``m = 0, ..., count - 1``.
    """
    c = np.asarray(coefficients, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"coefficients must have shape (K, n), got {c.shape}")
    return [sum((c[k] * t ** (k - m) / factorial(k - m) for k in range(m, len(c))),
                np.zeros(c.shape[1])) for m in range(count)]
