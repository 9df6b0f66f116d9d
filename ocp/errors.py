"""Exceptions of the trajectory optimisation: failure is loud, never a plan that breaks a limit."""

from __future__ import annotations

from collections.abc import Mapping


class OCPFailed(RuntimeError):
    """The optimal control problem has no acceptable solution.

    ``status`` is the solver's return status (e.g. IPOPT's ``"Infeasible_Problem_Detected"``),
    or ``"infeasible_limits"`` when the data are rejected before solving; ``violations`` maps
    each constraint name to its worst violation (in the constraint's own unit) at the last
    iterate, where one exists; ``iterations`` is the number of solver iterations.
    """

    def __init__(self, message: str, status: str = "unknown",
                 violations: Mapping[str, float] | None = None,
                 iterations: int | None = None):
        self.status = status
        self.violations = dict(violations or {})
        self.iterations = iterations
        worst = ""
        if self.violations:
            name = max(self.violations, key=self.violations.get)
            worst = f"; worst violation {self.violations[name]:.3g} on '{name}'"
        super().__init__(f"{message} (status: {status}{worst})")


class InfeasibleLimits(OCPFailed, ValueError):
    """The problem data contradict the limits before any solving (a goal outside the joint
    limits, a static holding torque above the motor torque limit, ...).

    Both an :class:`OCPFailed` and a ``ValueError``: it is bad input *and* a failed problem.
    """

    def __init__(self, message: str, violations: Mapping[str, float] | None = None):
        super().__init__(message, status="infeasible_limits", violations=violations)
