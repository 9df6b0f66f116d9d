"""The solver back-ends of the planner: IPOPT and fatrop through ``casadi.nlpsol``.

What is solver-specific lives here: the compiled point derivatives the structured NLP is
assembled from (:mod:`ocp.transcription`, cached by :mod:`ocp.compiled`), how each solver is
given the hand-assembled derivatives of :func:`ocp.nlp.structured_nlp` (IPOPT as options,
fatrop through its function cache), the warm solver of the re-solves, and the status a
solver reports, in one spelling.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Sequence
from pathlib import Path

import casadi as ca

from . import vector_code
from .compiled import DEFAULT_FLAGS, QUICK_FLAGS, compile_functions

SOLVERS = ("ipopt", "fatrop")
#: the options of the re-solves, per solver: IPOPT starts at the previous solution and its
#: multipliers with a small barrier parameter; CasADi's fatrop interface passes the primal
#: start only (fatrop sets every bound multiplier to 1 itself: the previous multipliers come
#: through the rows' scale instead, :data:`ROW_SCALED`), and a small initial barrier
#: parameter makes its re-solves longer (benchmarks/results/sea_levers.md), so none; its
#: re-solves stop at a looser dual tolerance (:data:`REFINE_TOLERANCE`)
WARM_OPTIONS = {
    "ipopt": {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
              "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9},
    "fatrop": {},
}
#: fatrop's dual tolerance in the re-solves of the refinement, in units of the objective
#: (the first solve's is ``ocp.objective_scale.RELATIVE_TOLERANCE``): a cold fatrop re-solve
#: from the previous plan climbs to its first barrier problem's solution and back (about 27
#: iterations); stopped here it takes a few (benchmarks/results/ocp_refine.md). The plan is
#: still checked at the nodes and on the fine grid; how far its objective is from the optimum
#: is bounded by the first solve's (``Problem.solve``, ``REFINE_GAP``)
REFINE_TOLERANCE = 1e-3
#: the solvers whose re-solves start at the previous multipliers through the rows' scale
#: (:func:`ocp.nlp.row_scaled`: fatrop sets every inequality multiplier to 1 itself)
ROW_SCALED = ("fatrop",)
#: the start multiplier of the rows that the previous solution leaves inactive (in the units
#: of the solver's objective, :mod:`ocp.objective_scale`): fatrop's re-solves of the
#: SEA-bound Panda task take fewest iterations at about 1e-3 (benchmarks/results/solve_levers.md)
WARM_MULTIPLIER_FLOOR = 1e-3
#: the names of the point function and its derivatives (:func:`ocp.transcription.point_derivatives`)
POINT_FUNCTIONS = ("ocp_point", "ocp_point_jac", "ocp_point_hess")


def point_functions(point: ca.Function, physical: ca.Function, pattern: ca.Sparsity,
                    build: Callable[[], Sequence[ca.Function]], compile: bool,
                    cache_dir: str | Path | None) -> tuple[list, bool]:
    """The point function with its Jacobian and Hessian: from the compiled library (built
    on a cache miss), or the CasADi functions of ``build()`` with ``compile=False``.

    The compiled Jacobian and Hessian evaluate as many points at once as the CPU's vector
    units hold (:func:`ocp.vector_code.vector_target`; their signature is that of their
    ``map``): the solver evaluates them at every sample point in every iteration, and one
    vector instruction does the arithmetic of all lanes. Where their operations have no
    vector form they stay one point per call; the stage functions read the lanes from the
    functions' shapes (:func:`ocp.stages.stage_functions`). The point function itself (the rows,
    evaluated once per iteration and in the refinement's checks) stays one point per call.

    The library is named after the C code of ``point`` and ``physical`` (robot, actuators,
    limits, objective terms), whatever the grid, the ``pattern`` of a stage's map to a point
    (:func:`ocp.transcription.point_derivatives`), the lanes and the source of ``build``'s
    module (:mod:`ocp.transcription`), of the choice of the functions in lanes and of
    :mod:`ocp.vector_code`. Returns the three functions and whether a library was compiled
    now.
    """
    if not compile:
        return list(build()), False
    lanes, vector_flags = vector_code.vector_target()

    @functools.wraps(build)  # its module's source is part of the library's name
    def build_batched() -> list:
        functions = list(build())
        return [f if f.name() == POINT_FUNCTIONS[0] or lanes == 1 or not vector_code.supported(f)
                else vector_code.Batched(f, lanes) for f in functions]

    generator = ca.CodeGenerator("key.c")
    generator.add(point)
    generator.add(physical)
    # which functions run in lanes, and how their code is written, name the library too
    key = "\0".join([generator.dump(), str(pattern.serialize()), f"lanes {lanes}",
                     inspect.getsource(build_batched), inspect.getsource(vector_code)])
    result = compile_functions(build_batched, POINT_FUNCTIONS, key, "ocp_point", cache_dir,
                               flags=(*DEFAULT_FLAGS, *vector_flags),
                               quick_flags=(*QUICK_FLAGS, *vector_flags))
    return [result.functions[name] for name in POINT_FUNCTIONS], result.compiled


def derivative_options(solver: str, derivatives: dict) -> dict:
    """The options that hand the structured NLP's derivatives (:func:`ocp.nlp.structured_nlp`)
    to ``solver``."""
    extra = {"calc_lam_p": False}
    if solver == "ipopt":
        extra.update(grad_f=derivatives["grad_f"], jac_g=derivatives["jac_g"],
                     hess_lag=derivatives["hess_lag"], no_nlp_grad=True)
    else:
        # fatrop's interface has no options for derivatives, but takes the functions it
        # would generate from the cache, by name and signature: the gradient alone, the
        # Lagrangian's gradient with the full (symmetric) Hessian, and nlp_grad for the
        # multipliers at the end
        extra["cache"] = {"nlp_grad_f": derivatives["grad"], "nlp_jac_g": derivatives["jac_g"],
                          "nlp_hess_l": derivatives["grad_lag_hess"],
                          "nlp_grad": derivatives["grad_lag"]}
    return extra


def nlp_solver(solver: str, nlp: dict, options: dict, warm: bool = False,
               objective_scale: float = 1.0) -> ca.Function:
    """``casadi.nlpsol`` of ``nlp`` with ``solver`` and ``options``; ``warm``: the solver of
    the re-solves, started from the previous solution and its multipliers (IPOPT:
    :data:`WARM_OPTIONS`), fatrop stopping at :data:`REFINE_TOLERANCE` of the objective
    (``objective_scale``: the factor the NLP's objective is multiplied by), or at the
    tolerance of ``options`` where that is looser."""
    if warm:
        options = {**options, **WARM_OPTIONS[solver]}
        if solver == "fatrop":
            options["fatrop.tol"] = max(float(options.get("fatrop.tol", 0.0)),
                                        REFINE_TOLERANCE * objective_scale)
        return ca.nlpsol("point_to_point_warm", solver, nlp, options)
    return ca.nlpsol("point_to_point", solver, nlp, options)


def solver_status(solver: str, stats: dict) -> str:
    """The solver's return status; fatrop's integer code as ``Solve_Succeeded`` on success,
    else ``fatrop_error_<code>``."""
    status = stats.get("return_status", "unknown")
    if solver == "fatrop":  # an integer code, 0 on success
        success = bool(stats.get("success", False))
        status = "Solve_Succeeded" if success else f"fatrop_error_{status}"
    return status
