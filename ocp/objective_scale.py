"""The factor the planner multiplies its NLP objective by, for a solver with a monotone barrier.

An interior-point solver replaces the m inequality rows by ``-mu sum log(s_i)``; on the central
path the objective exceeds its optimum by about ``m mu`` (the duality gap of a linear program).
The SEA-bound Panda task at N = 100 has m = 9079 rows and a minimum-time objective of 0.59 (T
in its scale): fatrop's barrier parameter starts at 1e-4, so ``m mu`` = 0.9 outweighs the
objective, the first barrier problem's solution lies 18 % above the optimal T, and the
monotone decrease of mu then takes a step too long for Newton's method (restoration, and a
regularised crawl). IPOPT's adaptive barrier does not need the factor. Scaling the objective
by ``c`` weighs the barrier ``c`` times less at the same mu and keeps fatrop's start (the
solver's dual tolerance is then ``c`` times the objective's): benchmarks/results/sea_levers.md.
"""

from __future__ import annotations

import math

__all__ = ["objective_scale"]


def objective_scale(value) -> float:
    """The option ``"objective_scale"`` of :class:`ocp.PointToPoint`'s ``solver_options``.

    Parameters
    ----------
    value : float
        The factor c > 0 the NLP objective is multiplied by (the plan's reported objective is
        divided by it again).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``value`` is not a finite positive number.
    """
    try:
        c = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"objective_scale must be a positive number, got {value!r}") from None
    if not math.isfinite(c) or c <= 0:
        raise ValueError(f"objective_scale must be a positive number, got {value!r}")
    return c
