"""C code of a CasADi function that evaluates several points at once, one per vector lane.

The planner evaluates the point derivatives (:mod:`ocp.transcription`) at every sample point
of every stage, the same straight-line code on different data. GCC's and Clang's vector
extensions (``__attribute__((vector_size))``) run one copy of CasADi's generated code on
``lanes`` points at once: with ``casadi_real`` a vector of ``lanes`` doubles, every ``+``,
``-``, ``*``, ``/`` of the code is one vector instruction, each lane computing exactly what
the scalar code computes for its point. The transcendental functions run lane by lane.

:func:`batched_c_code` writes the C file of ``f``'s map over ``lanes`` points: a function
named like ``f``, with the signature of ``f.map(lanes)`` (each input and output of ``f``
repeated ``lanes`` times side by side), which CasADi loads with ``casadi.external``. Its
entry point moves the points into the lanes and back, in CasADi's work array.
:func:`vector_target` picks the lanes and the compiler flags for this CPU, and
:func:`supported` says whether a function's operations all have a vector form.
"""

from __future__ import annotations

import platform
import re
from pathlib import Path

import casadi as ca

#: the C math functions that the vector code evaluates lane by lane
LANE_FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "asin", "acos", "atan", "sinh",
                  "cosh", "tanh")
#: the operations of CasADi's SX whose generated C works on vector types: arithmetic and
#: :data:`LANE_FUNCTIONS`. Their derivatives stay within the set (comparisons, ``fabs``,
#: ``fmin``/``fmax``, ``if_else``, ``pow`` and ``atan2`` do not).
VECTOR_OPERATIONS = frozenset(getattr(ca, f"OP_{name.upper()}") for name in (
    "assign", "input", "output", "const", "add", "sub", "mul", "div", "neg", "sq", "twice",
    "inv", *LANE_FUNCTIONS))
#: the vector type of the generated code
VECTOR_TYPE = "ocp_vreal"


def vector_target(cpuinfo: str | Path = "/proc/cpuinfo") -> tuple[int, tuple[str, ...]]:
    """The lanes and the compiler flags of the vector code on this CPU.

    An x86-64 CPU with AVX (``avx`` among the flags of ``cpuinfo``, which Linux lists only
    where the kernel enables it) computes 4 doubles per instruction with ``-mavx``. Elsewhere
    2 lanes, the width of the vector units every x86-64 (SSE2) and AArch64 (NEON) CPU has,
    without flags. The flags are part of the cache key (:mod:`ocp.compiled`), so a cache
    shared between CPUs keeps one library per kind.

    Returns
    -------
    (lanes, flags)
    """
    if platform.machine().lower() in ("x86_64", "amd64"):
        try:
            text = Path(cpuinfo).read_text()
        except OSError:
            text = ""
        flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                      if line.startswith("flags")), [])
        if "avx" in flags:
            return 4, ("-mavx",)
    return 2, ()


def supported(f: ca.Function) -> bool:
    """Whether ``f`` is an SX function whose every operation has a vector form
    (:data:`VECTOR_OPERATIONS`)."""
    if not f.is_a("SXFunction"):
        return False
    return all(f.instruction_id(k) in VECTOR_OPERATIONS for k in range(f.n_instructions()))


def _lane_helpers(lanes: int) -> str:
    """The vector type and the math functions applied lane by lane."""
    def lane_wise(name):
        values = ", ".join(f"{name}(x[{i}])" for i in range(lanes))
        return (f"static inline {VECTOR_TYPE} {VECTOR_TYPE}_{name}({VECTOR_TYPE} x) "
                f"{{ return ({VECTOR_TYPE}){{{values}}}; }}")

    return "\n".join([
        "#include <math.h>",
        "#include <stdint.h>",
        f"typedef double {VECTOR_TYPE} __attribute__((vector_size({8 * lanes})));",
        f"#define casadi_real {VECTOR_TYPE}",
        *[lane_wise(name) for name in LANE_FUNCTIONS], ""])


def _kernel(f: ca.Function, work_array: bool) -> tuple[str, int, int]:
    """CasADi's C code of ``f`` up to its computing function ``casadi_f0``, rewritten for
    ``casadi_real`` a vector type (defined before it, so the generator's default is
    skipped); and the sizes of its work arrays."""
    generator = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False,
                                                    "avoid_stack": work_array})
    generator.add(f)
    code = generator.dump()
    sz_w, sz_iw = (int(re.search(rf"\*{size} = (\d+);", code).group(1)) for size in ("sz_w", "sz_iw"))
    # the scalar entry points follow casadi_f0: this file writes its own
    code = code[:code.index(f"CASADI_SYMBOL_EXPORT int {f.name()}(")]
    code = re.sub(r"CASADI_SYMBOL_EXPORT void \w+_casadi_version\(.*?\n\}\n", "", code, flags=re.S)
    code = re.sub(r"CASADI_SYMBOL_EXPORT int \w+_casadi_(int|real)_size\(void\).*\n", "", code)
    # every input is passed (the entry point fills absent ones with zeros)
    code = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", code)
    # a constant assigned to a vector: every lane gets it
    code = re.sub(r"=(-?(?:[0-9][0-9.e+-]*|casadi_inf|casadi_nan));",
                  rf"=(({VECTOR_TYPE}){{0}})+\1;", code)
    code = re.sub(r"\b(%s)\(" % "|".join(LANE_FUNCTIONS), rf"{VECTOR_TYPE}_\1(", code)
    return code, sz_w, sz_iw


def _compressed(sp: ca.Sparsity) -> str:
    return ", ".join(str(int(i)) for i in sp.compress())


def batched_c_code(f: ca.Function, lanes: int, work_array: bool = False) -> str:
    """The C file of ``f`` evaluated at ``lanes`` points at once (one per vector lane).

    The function it defines is named like ``f`` and has the signature of ``f.map(lanes)``:
    input i is ``lanes`` copies of ``f``'s input i side by side (point l in the columns
    ``l * size2 ... (l + 1) * size2 - 1``), and so is every output. An absent input (a null
    pointer) is zero, an absent output is not written. The points move into the lanes and
    back through CasADi's work array, so the function keeps no state and threads may call it
    at once (``casadi.Function.map(..., "thread")``).

    Parameters
    ----------
    f
        An SX function whose operations all have a vector form (:func:`supported`).
    lanes
        The points per call: the vector width (:func:`vector_target`).
    work_array
        The intermediate values in the work array instead of local variables (CasADi's
        ``avoid_stack``; :func:`ocp.compiled.compile_in_pieces`).

    Raises
    ------
    ValueError
        If ``f`` has an operation without a vector form, or ``lanes < 1``.
    """
    if lanes < 1:
        raise ValueError(f"lanes must be >= 1, got {lanes}")
    if not supported(f):
        raise ValueError(f"{f.name()} has operations without a vector form (only "
                         "arithmetic and the functions of ocp.vector_code.LANE_FUNCTIONS)")
    name, batch = f.name(), f.map(lanes)
    kernel, sz_w, sz_iw = _kernel(f, work_array)
    nnz_in = [f.nnz_in(i) for i in range(f.n_in())]
    nnz_out = [f.nnz_out(i) for i in range(f.n_out())]
    # the work array, in vectors: inputs, outputs, the kernel's own; one more for alignment
    offsets, total = [], 0
    for n in nnz_in + nnz_out:
        offsets.append(total)
        total += n
    vectors = total + sz_w + 1
    v = VECTOR_TYPE
    def patterns(kind, sparsities):
        """The batched function's sparsity patterns, in CasADi's compressed form."""
        width = max(len(sp.compress()) for sp in sparsities)
        return [f"static const casadi_int {name}_batch_{kind}_s[{len(sparsities)}][{width}] = {{",
                *[f"  {{{_compressed(sp)}}}," for sp in sparsities], "};"]

    lines = [
        *patterns("in", [batch.sparsity_in(i) for i in range(f.n_in())]),
        *patterns("out", [batch.sparsity_out(i) for i in range(f.n_out())]),
        "",
        f"CASADI_SYMBOL_EXPORT int {name}(const double** arg, double** res, casadi_int* iw, "
        "double* w, int mem) {",
        f"  {v}* vw = ({v}*) (((uintptr_t) w + sizeof({v}) - 1) & ~(uintptr_t) (sizeof({v}) - 1));",
        f"  const {v}* varg[{f.n_in()}];",
        f"  {v}* vres[{f.n_out()}];",
        "  casadi_int k, l;",
    ]
    for i, n in enumerate(nnz_in):
        lines += [f"  varg[{i}] = vw + {offsets[i]};",
                  f"  for (k = 0; k < {n}; ++k) for (l = 0; l < {lanes}; ++l)",
                  f"    vw[{offsets[i]} + k][l] = arg[{i}] ? arg[{i}][l * {n} + k] : 0;"]
    for i in range(len(nnz_out)):
        lines.append(f"  vres[{i}] = vw + {offsets[len(nnz_in) + i]};")
    lines.append(f"  casadi_f0(varg, vres, iw, vw + {total}, mem);")
    for i, n in enumerate(nnz_out):
        o = offsets[len(nnz_in) + i]
        lines += [f"  if (res[{i}]) for (l = 0; l < {lanes}; ++l) for (k = 0; k < {n}; ++k)",
                  f"    res[{i}][l * {n} + k] = vw[{o} + k][l];"]
    lines += ["  return 0;", "}", ""]

    def switch(fn, kind, values):
        cases = "".join(f"    case {i}: return {value};\n" for i, value in enumerate(values))
        return (f"CASADI_SYMBOL_EXPORT {kind} {name}_{fn}(casadi_int i) {{\n  switch (i) {{\n"
                f"{cases}    default: return 0;\n  }}\n}}\n")

    lines += [
        f"CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return {f.n_in()}; }}",
        f"CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return {f.n_out()}; }}",
        switch("name_in", "const char*", [f'"{f.name_in(i)}"' for i in range(f.n_in())]),
        switch("name_out", "const char*", [f'"{f.name_out(i)}"' for i in range(f.n_out())]),
        switch("sparsity_in", "const casadi_int*",
               [f"{name}_batch_in_s[{i}]" for i in range(f.n_in())]),
        switch("sparsity_out", "const casadi_int*",
               [f"{name}_batch_out_s[{i}]" for i in range(f.n_out())]),
        f"CASADI_SYMBOL_EXPORT int {name}_work(casadi_int* sz_arg, casadi_int* sz_res, "
        "casadi_int* sz_iw, casadi_int* sz_w) {",
        f"  if (sz_arg) *sz_arg = {f.n_in()};",
        f"  if (sz_res) *sz_res = {f.n_out()};",
        f"  if (sz_iw) *sz_iw = {sz_iw};",
        f"  if (sz_w) *sz_w = {vectors * lanes};",
        "  return 0;", "}",
        f"CASADI_SYMBOL_EXPORT int {name}_casadi_int_size(void) {{ return (int) sizeof(casadi_int); }}",
        f"CASADI_SYMBOL_EXPORT int {name}_casadi_real_size(void) {{ return (int) sizeof(double); }}",
        ""]
    return _lane_helpers(lanes) + kernel + "\n".join(lines)


class Batched:
    """``function`` at ``lanes`` points at once, as :mod:`ocp.compiled` compiles it: its C code
    is :func:`batched_c_code`; where nothing is compiled it stands for ``function.map(lanes)``,
    which has the same signature and values.

    Parameters
    ----------
    function
        An SX function whose operations all have a vector form (:func:`supported`).
    lanes
        The points per call.
    """

    def __init__(self, function: ca.Function, lanes: int):
        self.function, self.lanes = function, int(lanes)

    def name(self) -> str:
        return self.function.name()

    def n_instructions(self) -> int:
        return self.function.n_instructions()

    def c_code(self, work_array: bool = False) -> str:
        return batched_c_code(self.function, self.lanes, work_array)

    def mapped(self) -> ca.Function:
        """The CasADi function the compiled code computes: ``function.map(lanes)``."""
        return self.function.map(self.lanes)
