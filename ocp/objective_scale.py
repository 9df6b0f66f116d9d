"""The factor the planner multiplies its NLP objective by, for a solver with a monotone barrier.

An interior-point solver replaces the m inequality rows by ``-mu sum log(s_i)``; on the central
path the objective exceeds its optimum by up to ``m mu`` (the duality gap of a linear program).
The SEA-bound Panda task at N = 100 has m = 9079 rows and a minimum-time objective of 0.59 (T
in its scale): fatrop's barrier parameter starts at 1e-4, so ``m mu`` = 0.9 outweighs the
objective, the first barrier problem's solution lies 18 % above the optimal T, and the
monotone decrease of mu then takes a step too long for Newton's method (restoration, and a
regularised crawl). IPOPT's adaptive barrier does not need the factor. Scaling the objective
by ``c`` weighs the barrier ``c`` times less at the same mu.

The default, ``"auto"``, takes ``c`` from the problem (:func:`barrier_scale`): the barrier's
weight at the start, ``m mu_init``, is :data:`BARRIER_SHARE` of the objective at the reference
guess. The solver's dual tolerance is then ``c`` times :data:`RELATIVE_TOLERANCE`
(benchmarks/results/sea_levers.md).
"""

from __future__ import annotations

import math

__all__ = ["objective_scale", "barrier_scale", "AUTO", "BARRIER_SHARE", "RELATIVE_TOLERANCE"]

#: the value of ``solver_options["objective_scale"]`` that asks for :func:`barrier_scale`
AUTO = "auto"
#: the barrier's weight at the start, ``m mu_init``, over the scaled objective
BARRIER_SHARE = 1e-3
#: fatrop's tolerance over the objective scale: the dual tolerance in units of the objective
RELATIVE_TOLERANCE = 1e-9


def objective_scale(value) -> float | str:
    """The option ``"objective_scale"`` of :class:`ocp.PointToPoint`'s ``solver_options``, checked.

    Parameters
    ----------
    value : float or "auto"
        The factor c > 0 the NLP objective is multiplied by (the plan's reported objective is
        divided by it again), or ``"auto"``: :func:`barrier_scale` of the problem.

    Returns
    -------
    float or "auto"

    Raises
    ------
    ValueError
        If ``value`` is neither ``"auto"`` nor a finite positive number.
    """
    if isinstance(value, str) and value == AUTO:
        return AUTO
    try:
        c = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"objective_scale must be a positive number or {AUTO!r}, "
                         f"got {value!r}") from None
    if not math.isfinite(c) or c <= 0:
        raise ValueError(f"objective_scale must be a positive number or {AUTO!r}, got {value!r}")
    return c


def barrier_scale(inequalities: int, mu_init: float, objective: float) -> float:
    """The objective scale c at which the barrier's weight at the start is a small share of
    the objective: ``c = inequalities mu_init / (BARRIER_SHARE |objective|)``, at least 1.

    Parameters
    ----------
    inequalities : int
        The number m of inequality rows and bounded variables of the NLP.
    mu_init : float
        The solver's initial barrier parameter.
    objective : float
        The (unscaled) objective at the reference guess; a zero one gives c = 1.

    Returns
    -------
    float
    """
    if not objective or not math.isfinite(objective):
        return 1.0
    return max(1.0, inequalities * mu_init / (BARRIER_SHARE * abs(objective)))
