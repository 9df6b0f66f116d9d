"""Export the inverse dynamics as plain C: source, documented header, README and a shared library.

:func:`export_c` writes, for a robot (or any CasADi Function), ``<name>.c`` and ``<name>.h`` with
CasADi's code generator, a ``README.md`` saying how to call and link them and, unless told not
to, builds ``lib<name>.so`` with the system C compiler. With ``jacobians=True`` the same files
also hold ``<name>_jac``, which returns the outputs and the dense Jacobian of every output with
respect to every input, what an SQP-based MPC needs at each iterate.

What the generated code guarantees (checked on every export by :func:`check_plain_c`, and by
the tests with the compiler, valgrind and two threads):

* C99, compiles with ``cc -std=c99 -Wall -Wextra -Werror``;
* no dynamic allocation: the expression graph is an SX graph (MX Functions are expanded), which
  CasADi emits as straight-line code on local variables; the work arrays it declares (the
  ``<name>_SZ_*`` macros) are provided by the caller;
* no global mutable state: the only file-scope data are ``static const`` sparsity patterns, and
  ``<name>_checkout``/``<name>_release`` are no-ops, so any number of threads may call
  ``<name>(arg, res, iw, w, 0)`` at once, each with its own ``arg``, ``res``, ``iw``, ``w``.

CasADi's entry points take arguments they do not use (``iw``, ``w``, ``mem``), which
``-Wextra`` reports; :func:`silence_unused_parameters` adds a ``(void)`` cast of each at the end
of the body (portable C99, unlike a GCC diagnostic pragma).

Helpers for any CasADi-generated C, used by this exporter, the benchmarks and the MPC export:
:func:`renamed` (a Function under another C name), :func:`silence_unused_parameters`,
:func:`check_plain_c` and the one compiler driver :func:`compile_c` (its command line:
:func:`compiler_command`).
"""

from __future__ import annotations

import keyword
import os
import re
import shlex
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from .dynamics import MAX_ORDER, inverse_dynamics, inverse_dynamics_expressions
from .kinematics import INPUT_NAMES, derivative_names
from .model import RobotModel
from .parameters import INPUT_DESCRIPTIONS, parse_parameters
from .regressor import regressor as build_regressor
from .validation import check_order

#: Flags of the shared library build, after the optimisation level (default ``-O3``).
LIBRARY_FLAGS = ("-fPIC", "-shared")
#: Optimisation levels :func:`export_c` accepts. GCC's register allocation grows faster than
#: linearly with the length of the straight-line function, so large graphs (a 30-joint chain
#: at order 2, or the Jacobians) compile in seconds at ``-O0`` but in minutes at ``-O3``;
#: ``docs/export-to-c.md`` has the measured trade-off.
OPTIMIZATION_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os", "-Og")

# C keywords (C99) and names the generated file defines itself: a function may not take them.
_C_RESERVED = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch", "typedef",
    "union", "unsigned", "void", "volatile", "while", "_Bool", "_Complex", "_Imaginary", "main",
    "casadi_real", "casadi_int",
}


class CompilerError(RuntimeError):
    """The C compiler failed or was not found; the message holds the command and its output.

    Parameters
    ----------
    message : str
        What failed, with the command and the compiler's output.
    command : sequence of str
        The command line that was run (kept as ``command``).
    output : str
        The compiler's standard output and error (kept as ``output``).
    returncode : int, optional
        Its exit status, None if it could not be started (kept as ``returncode``).
    """

    def __init__(self, message: str, command: Sequence[str], output: str = "", returncode=None):
        super().__init__(message)
        self.command = list(command)
        self.output = output
        self.returncode = returncode


class UnsafeCodeError(RuntimeError):
    """Generated C breaks a promise of :mod:`pga_casadi.codegen` (allocation or mutable state)."""


@dataclass(frozen=True)
class WorkSizes:
    """Lengths of the work arrays a generated function needs (``<fn>_SZ_ARG`` ... macros).

    A size 0 array may be passed as a null pointer.

    Parameters
    ----------
    sz_arg : int
        Length of ``arg``, an array of ``const casadi_real*``.
    sz_res : int
        Length of ``res``, an array of ``casadi_real*``.
    sz_iw : int
        Length of ``iw``, an array of ``casadi_int``.
    sz_w : int
        Length of ``w``, an array of ``casadi_real``.
    """

    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int


@dataclass
class ExportResult:
    """What :func:`export_c` wrote: paths, work-array sizes per C function, and timings.

    Parameters
    ----------
    name : str
        Name of the C function (and of the files).
    directory : pathlib.Path
        The output directory.
    source, header, readme : pathlib.Path
        ``<name>.c``, ``<name>.h`` and ``README.md``.
    library : pathlib.Path or None
        ``lib<name>.so``, None when not compiled.
    sizes : dict
        C function name -> :class:`WorkSizes`.
    codegen_seconds : float
        Time to generate the C, s.
    compile_seconds : float, optional
        Time to compile the library, s (None when not compiled).
    compile_command : list of str, optional
        The compiler command line.
    functions : list of casadi.Function
        The Functions that were generated.
    """

    name: str
    directory: Path
    source: Path
    header: Path
    readme: Path
    library: Path | None
    sizes: dict  # C function name -> WorkSizes
    codegen_seconds: float
    compile_seconds: float | None = None
    compile_command: list | None = None
    functions: list = field(default_factory=list)  # the casadi.Functions that were generated

    @property
    def work(self) -> WorkSizes:
        """Work-array sizes of the main function ``<name>``."""
        return self.sizes[self.name]


# --- building the Functions ---------------------------------------------------------------


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise ValueError(
            f"name must be a C identifier (a letter, then letters, digits, '_'), got {name!r}"
        )
    if name in _C_RESERVED or keyword.iskeyword(name):
        raise ValueError(f"name {name!r} is reserved in C or in the generated code; choose another")
    return name


def _calls_only_sx(fun: ca.Function) -> bool:
    """An MX Function whose every call is to an SX Function (``inverse_dynamics(split=True)``):
    its C is plain code too, one C function per called Function plus the caller's work array."""
    if not fun.is_a("MXFunction"):
        return False
    called = fun.find_functions()
    return bool(called) and all(f.is_a("SXFunction") and _plain_sx(f) for f in called)


def _plain_sx(fun: ca.Function) -> bool:
    return not any(fun.instruction_id(k) == ca.OP_CALL for k in range(fun.n_instructions()))


def _symbolic(fun: ca.Function, split: bool = False) -> tuple:
    """Inputs and outputs of ``fun`` as SX expressions (MX Functions are expanded), or, with
    ``split``, as MX if ``fun`` only calls SX Functions (see :func:`_calls_only_sx`)."""
    if split:
        if not _calls_only_sx(fun):
            raise ValueError(
                f"split=True needs an MX Function that only calls SX Functions (such as "
                f"inverse_dynamics(robot, split=True)); '{fun.name()}' is not one"
            )
        inputs = fun.mx_in()
        outputs = [ca.densify(y) for y in fun.call(inputs)]
        return inputs, outputs, fun.name_in(), fun.name_out()
    if not fun.is_a("SXFunction"):
        try:
            fun = fun.expand()
        except RuntimeError as exc:
            raise ValueError(
                f"Function '{fun.name()}' cannot be expanded to an SX graph (it calls solvers, "
                "externals or other non-expandable nodes); its C code would need CasADi's "
                f"runtime memory, which export_c does not allow: {exc}"
            ) from exc
    if not _plain_sx(fun):
        # SX graphs may embed calls to other Functions (solvers, externals): not plain code
        raise ValueError(
            f"Function '{fun.name()}' cannot be expanded to a plain SX graph: it calls other "
            "Functions (solvers or externals), whose C code would need CasADi's runtime memory"
        )
    if fun.has_free():
        raise ValueError(f"Function '{fun.name()}' has free variables {fun.get_free()}")
    inputs = fun.sx_in()
    for i, x in enumerate(inputs):
        if not x.is_dense():
            raise ValueError(
                f"input '{fun.name_in(i)}' of '{fun.name()}' is sparse; use dense inputs"
            )
    outputs = [ca.densify(y) for y in fun.call(inputs)]
    return inputs, outputs, fun.name_in(), fun.name_out()


def _functions(name: str, inputs, outputs, names_in, names_out, jacobians: bool) -> list:
    """``<name>`` and, with ``jacobians``, ``<name>_jac`` = (outputs, d output_o / d input_i for
    every o, i), each after ``casadi.cse``."""
    funs = [ca.Function(name, inputs, ca.cse(outputs), names_in, names_out)]
    if jacobians:
        jacs, jac_names = [], []
        for y, y_name in zip(outputs, names_out, strict=True):
            for x, x_name in zip(inputs, names_in, strict=True):
                jacs.append(ca.densify(ca.jacobian(y, x)))
                jac_names.append(f"jac_{y_name}_{x_name}")
        funs.append(
            ca.Function(
                f"{name}_jac", inputs, ca.cse(outputs + jacs), names_in, names_out + jac_names
            )
        )
    return funs


# --- documentation ------------------------------------------------------------------------


def _units(robot: RobotModel | None, kind: str, order: int) -> str:
    """Unit of the ``order``-th time derivative of q (``kind="q"``) or tau (``kind="tau"``)."""
    per_s = "" if order == 0 else ("/s" if order == 1 else f"/s^{order}")
    base = {"q": ("rad", "m"), "tau": ("N m", "N")}[kind]
    if robot is None:
        return f"{base[0]}{per_s} (revolute) or {base[1]}{per_s} (prismatic), SI"
    kinds = set(robot.joint_types)
    if kinds == {"revolute"}:
        return f"{base[0]}{per_s}"
    if kinds == {"prismatic"}:
        return f"{base[1]}{per_s}"
    return f"{base[0]}{per_s} for revolute joints, {base[1]}{per_s} for prismatic joints"


def _derivative_order(arg_name: str, names: Sequence[str]) -> int | None:
    return names.index(arg_name) if arg_name in names else None


def _describe_argument(fun: ca.Function, i: int, is_input: bool, robot) -> str:
    name = fun.name_in(i) if is_input else fun.name_out(i)
    sp = fun.sparsity_in(i) if is_input else fun.sparsity_out(i)
    shape = f"{sp.size1()}" if sp.size2() == 1 else f"{sp.size1()} x {sp.size2()}, column-major"
    where = f"arg[{i}]" if is_input else f"res[{i}]"
    pairs = {f"jac_{fun.name_out(o)}_{x}": (fun.name_out(o), x)
             for o in range(fun.n_out()) for x in fun.name_in()}
    q_names = INPUT_NAMES
    tau_names = derivative_names("tau", 10)
    if not is_input and name in pairs:
        y, x = pairs[name]
        return (
            f" *   {where:8s} {name:16s} {shape:24s} d {y} / d {x}: entry [i + rows*j] is "
            f"d {y}_i / d {x}_j (unit of {y}_i per unit of {x}_j)"
        )
    if is_input and name in INPUT_DESCRIPTIONS:
        return f" *   {where:8s} {name:16s} {shape:24s} {INPUT_DESCRIPTIONS[name]}"
    if not is_input and name in derivative_names("Y", 10):
        order = derivative_names("Y", 10).index(name)
        return (f" *   {where:8s} {name:16s} {shape:24s} regressor, time derivative of order {order}: "
                f"d^{order}tau/dt^{order} = {name} * [pi; payload]")
    order = _derivative_order(name, q_names if is_input else tau_names)
    if order is None:
        return f" *   {where:8s} {name:16s} {shape:24s} unit not known to the exporter"
    what = "q" if is_input else "tau"
    label = f"time derivative of order {order} of {what}" if order else what
    unit = _units(robot, what, order)
    return f" *   {where:8s} {name:16s} {shape:24s} {label} [{unit}]"


def _header_comment(funs: list, sizes: dict, robot: RobotModel | None, name: str) -> str:
    lines = [
        "/*",
        f" * {name}.h: generated by pga_casadi.codegen.export_c (CasADi {ca.__version__}).",
        " *",
    ]
    if robot is not None:
        lines += [
            f" * {'Regressor of the inverse dynamics' if 'Y' in funs[0].name_out() else 'Inverse dynamics'}"
            f" of robot '{robot.name}', n = {robot.n} joints, gravity",
            f" * {robot.gravity.tolist()} m/s^2 in the base frame. Vector entry i is joint i:",
        ]
        for i, (jn, jt) in enumerate(zip(robot.joint_names, robot.joint_types, strict=True)):
            lines.append(f" *   [{i}] {jn} ({jt})")
        lines.append(" *")
    for fun in funs:
        fn, sz = fun.name(), sizes[fun.name()]
        lines += [
            f" * int {fn}(const casadi_real** arg, casadi_real** res, casadi_int* iw,",
            f" *     {' ' * len(fn)}casadi_real* w, int mem);   returns 0 on success",
            " *   inputs (arg[k] points to the array, caller-owned, read only):",
        ]
        lines += [_describe_argument(fun, i, True, robot) for i in range(fun.n_in())]
        lines.append(" *   outputs (res[k] points to caller-owned storage; null res[k]: skipped):")
        lines += [_describe_argument(fun, i, False, robot) for i in range(fun.n_out())]
        lines += [
            f" *   work arrays: arg[{fn}_SZ_ARG = {sz.sz_arg}], res[{fn}_SZ_RES = {sz.sz_res}], "
            f"iw[{fn}_SZ_IW = {sz.sz_iw}], w[{fn}_SZ_W = {sz.sz_w}]",
            " *   (a size 0 array may be a null pointer). mem: pass 0.",
            " *",
        ]
    main = funs[0]
    n_in, n_out = main.n_in(), main.n_out()
    lines += [
        " * Thread safety and memory: no dynamic allocation, no global mutable state. Each",
        " * thread passes its own arg, res, iw, w; mem = 0 (the _checkout/_release pair is a",
        " * no-op here). Example:",
        " *",
        f" *   const casadi_real* arg[{name}_SZ_ARG] = {{{', '.join(main.name_in()[:n_in])}}};",
        f" *   casadi_real* res[{name}_SZ_RES] = {{{', '.join(main.name_out()[:n_out])}}};",
        f" *   casadi_int iw[{name}_SZ_IW + 1];   (+ 1: C has no arrays of length 0)",
        f" *   casadi_real w[{name}_SZ_W + 1];",
        f" *   if ({name}(arg, res, iw, w, 0) != 0) {{ handle the error }}",
        " */",
        "",
    ]
    return "\n".join(lines)


def _readme(result_name: str, funs: list, sizes: dict, robot, library: str | None) -> str:
    main = funs[0]
    call = ", ".join(main.name_in())
    outs = ", ".join(main.name_out())
    robot_line = (
        f"Robot `{robot.name}`, n = {robot.n} joints ({', '.join(robot.joint_names)}).\n\n"
        if robot is not None
        else ""
    )
    jac = (
        f"- `{result_name}_jac` (same inputs): the outputs of `{result_name}`, then the dense "
        "Jacobian of every output with respect to every input, `jac_<out>_<in>`, column-major "
        "(entry `[i + n*j]` = d out_i / d in_j).\n"
        if len(funs) > 1
        else ""
    )
    sizes_table = "\n".join(
        f"| `{fn}` | {s.sz_arg} | {s.sz_res} | {s.sz_iw} | {s.sz_w} |" for fn, s in sizes.items()
    )
    lib = library or f"lib{result_name}.so"
    return f"""# `{result_name}`: generated C code of the inverse dynamics

Generated by `pga_casadi.codegen.export_c` (CasADi {ca.__version__}). {robot_line}Files:
`{result_name}.c` (C99, no dynamic allocation, no global mutable state), `{result_name}.h`
(the signature, each argument with its length and unit, the work-array sizes), and
`{lib}` if it was compiled.

Functions:

- `{result_name}({call}) -> ({outs})`: all arrays of doubles (`casadi_real`), n entries, joint
  order as in the header.
{jac}
## Call

```c
#include "{result_name}.h"

const casadi_real* arg[{result_name}_SZ_ARG] = {{{call}}};   /* your input arrays */
casadi_real* res[{result_name}_SZ_RES] = {{{outs}}};         /* your output arrays */
casadi_int iw[{result_name}_SZ_IW + 1];                 /* + 1: no arrays of length 0 in C */
casadi_real w[{result_name}_SZ_W + 1];
int status = {result_name}(arg, res, iw, w, 0);         /* 0 on success */
```

Each thread uses its own `arg`, `res`, `iw`, `w`; `mem` is 0 (no CasADi memory objects).

| function | SZ_ARG | SZ_RES | SZ_IW | SZ_W |
|---|---|---|---|---|
{sizes_table}

## Link

Compile the source into your program (`-lm` for `sin`, `cos`):

```bash
cc -std=c99 -O2 -I. main.c {result_name}.c -lm -o main
```

or link the shared library:

```bash
cc -std=c99 -O3 -fPIC -shared {result_name}.c -lm -o lib{result_name}.so
cc -std=c99 -O2 -I. main.c -L. -l{result_name} -Wl,-rpath,'$ORIGIN' -lm -o main
```

From Python: `casadi.external("{result_name}", "./lib{result_name}.so")`.
"""


# --- checking and compiling ---------------------------------------------------------------

# A function definition opening at column 0 (CasADi indents everything inside a body).
_FUNC_DEF = re.compile(
    r"^(?P<head>[A-Za-z_][\w\s\*]*?\b\w+)\((?P<params>[^()]*)\)\s*\{"
)


def renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under the name ``name`` (its C symbol when generated), same inputs and outputs.

    An SX Function stays an SX Function (its graph is copied, not wrapped); any other is
    wrapped as an MX Function calling ``f``.

    Parameters
    ----------
    f : casadi.Function
        Any Function.
    name : str
        The new name (a C identifier).

    Returns
    -------
    casadi.Function
        The same map under ``name``.
    """
    args = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    return ca.Function(name, args, f.call(args), f.name_in(), f.name_out())


def silence_unused_parameters(source: str) -> str:
    """Add ``(void)p;`` for each parameter a function body never mentions, as its last
    statement (before a final ``return``), so that CasADi's entry points, which take but do not
    use ``iw``, ``w`` or ``mem``, compile under ``-Wextra -Werror``.

    Parameters
    ----------
    source : str
        C source as CasADi's ``CodeGenerator`` writes it: function definitions open at column 0
        with the parameter list on the same line and close with ``}`` at column 0.

    Returns
    -------
    str
        The same source with the casts added (portable C99; nothing else changes).
    """
    lines = source.splitlines()
    out, i = [], 0
    while i < len(lines):
        line = lines[i]
        match = _FUNC_DEF.match(line)
        if not match or line.rstrip().endswith("}"):
            out.append(line)
            i += 1
            continue
        end = i + 1
        while end < len(lines) and lines[end].rstrip() != "}":  # bodies close at column 0
            end += 1
        body = lines[i + 1 : end]
        params = [p for p in match.group("params").split(",") if p.strip() not in ("", "void")]
        names = [re.findall(r"\w+", p)[-1] for p in params]
        unused = [p for p in names if not any(re.search(rf"\b{p}\b", b) for b in body)]
        if unused:
            at = len(body) - (1 if body and body[-1].strip().startswith("return") else 0)
            body.insert(at, "  " + " ".join(f"(void){p};" for p in unused))
        out += [line, *body]
        i = end
    return "\n".join(out) + "\n"


def check_plain_c(source: str) -> None:
    """Refuse generated C that allocates memory or holds mutable state.

    Rejected: calls to ``malloc``/``calloc``/``realloc``/``free``, CasADi memory objects
    (``casadi_mem``, ``_alloc_mem``), ``static`` variables that are not ``const`` (at file
    scope or in a function), and non-``static`` variables defined at file scope.

    Parameters
    ----------
    source : str
        The C source text.

    Raises
    ------
    UnsafeCodeError
        Listing every offending line.
    """
    problems = []
    for number, line in enumerate(source.splitlines(), start=1):
        code = line.split("//")[0]
        if re.search(r"\b(malloc|calloc|realloc|free)\s*\(", code):
            problems.append((number, "dynamic allocation"))
        if re.search(r"casadi_mem|_alloc_mem\b", code):
            problems.append((number, "CasADi memory object"))
        stripped = code.strip()
        # a definition or declaration; its parameter list may continue on the next lines
        is_function = bool(re.match(r"(static\s+)?[\w\s\*]+?\b\w+\s*\((?!\s*\*)[^;=]*(\)\s*(\{|;)|,?$)",
                                    stripped))
        if re.match(r"static\s", stripped) and not re.match(r"static\s+const\s", stripped):
            if not is_function:
                problems.append((number, "mutable static variable"))
        elif (
            code[:1].isalpha()
            and stripped.endswith(";")
            and not is_function
            and not re.match(r"(static\s+const|typedef|extern)\s", stripped)
        ):
            problems.append((number, "mutable global variable"))
    checkout = re.search(r"_checkout\(void\)\s*\{\s*return 0;\s*\}", source)
    if "_checkout(void)" in source and not checkout:
        problems.append((0, "_checkout does more than return 0 (memory pool)"))
    if problems:
        listing = "; ".join(f"line {n}: {what}" for n, what in problems[:5])
        raise UnsafeCodeError(f"generated C breaks the export guarantees: {listing}")


def default_compiler() -> str:
    """The C compiler command: ``$CC`` if set (it may hold flags, e.g. ``"gcc -m64"``), else ``cc``.

    Returns
    -------
    str
        The command, to be split with :func:`shlex.split`.
    """
    return os.environ.get("CC", "cc")


def compiler_command(
    sources: Sequence[str | Path],
    output: str | Path,
    flags: Sequence[str] = ("-O3", *LIBRARY_FLAGS),
    compiler: str | None = None,
    libraries: Sequence[str] = ("-lm",),
) -> list[str]:
    """The command line ``compiler flags -o output sources libraries`` that :func:`compile_c`
    runs (for a caller that runs it elsewhere, e.g. in a background process).

    Parameters
    ----------
    sources, output, flags, compiler, libraries
        As :func:`compile_c`.

    Returns
    -------
    list of str
        The command.

    Raises
    ------
    CompilerError
        If the compiler command is empty or malformed (``CC=""``, an unbalanced quote).
    """
    origin = "compiler" if compiler is not None else "$CC"
    compiler = default_compiler() if compiler is None else compiler
    try:
        words = shlex.split(compiler)
    except ValueError as exc:
        raise CompilerError(f"C compiler command {origin}={compiler!r} is malformed: {exc}",
                            [compiler]) from exc
    if not words:
        raise CompilerError(
            f"C compiler command {origin}={compiler!r} is empty; name a compiler such as cc",
            [compiler],
        )
    return [*words, *flags, "-o", str(output), *map(str, sources), *libraries]


def compile_c(
    sources: Sequence[str | Path],
    output: str | Path,
    flags: Sequence[str] = ("-O3", *LIBRARY_FLAGS),
    compiler: str | None = None,
    libraries: Sequence[str] = ("-lm",),
    cwd: str | Path | None = None,
) -> tuple[list[str], float]:
    """Run ``compiler flags -o output sources libraries``: the one C compiler driver.

    Parameters
    ----------
    sources : sequence of paths
        C files (or objects) to compile or link.
    output : path
        The file to write (``-o``): a shared library with the default flags, an object with
        ``flags=("-O3", "-c")``, an executable with ``flags=("-O2",)``.
    flags : sequence of str
        Flags before ``-o`` (default ``-O3 -fPIC -shared``, :data:`LIBRARY_FLAGS`).
    compiler : str, optional
        The compiler command, split like a shell word list, so it may carry flags
        (``"gcc -m64"``); default :func:`default_compiler` (``$CC`` or ``cc``).
    libraries : sequence of str
        Arguments after the sources (default ``-lm``).
    cwd : path, optional
        Directory to run the compiler in (relative paths are relative to it).

    Returns
    -------
    (command, seconds) : (list of str, float)
        The command that ran and its wall-clock time.

    Raises
    ------
    CompilerError
        with the command (and the compiler's output) if the compiler command is empty or
        malformed (``CC=""``, an unbalanced quote), not found, not executable, or fails.
    """
    command = compiler_command(sources, output, flags, compiler, libraries)
    start = time.perf_counter()
    try:
        proc = subprocess.run(command, capture_output=True, text=True, cwd=cwd)
    except OSError as exc:
        raise CompilerError(
            f"C compiler not found or not runnable: {shlex.join(command)}: {exc}", command
        ) from exc
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        output_text = (proc.stdout + proc.stderr).strip()
        raise CompilerError(
            f"C compiler failed (exit status {proc.returncode}): {shlex.join(command)}\n"
            f"{output_text}",
            command,
            output_text,
            proc.returncode,
        )
    return command, seconds


def _work_sizes(header: str, fn: str) -> WorkSizes:
    values = {}
    for key in ("ARG", "RES", "IW", "W"):
        match = re.search(rf"#define {re.escape(fn)}_SZ_{key} (\d+)", header)
        if match is None:
            raise UnsafeCodeError(f"generated header does not define {fn}_SZ_{key}")
        values[key] = int(match.group(1))
    return WorkSizes(values["ARG"], values["RES"], values["IW"], values["W"])


def _parameterised(robot, order, selection, payload_frame, regressor, formulation) -> ca.Function:
    if not regressor:
        return inverse_dynamics(robot, order, formulation=formulation, cse=False,
                                parameters=selection, payload_frame=payload_frame)
    if set(selection) - {"payload"}:
        raise ValueError(f"the regressor takes only the 'payload' parameter, got {selection}")
    return build_regressor(robot, order, payload="payload" in selection,
                           payload_frame=payload_frame, cse=False)


# --- the exporter ---------------------------------------------------------------------------


def export_c(
    robot_or_function: RobotModel | ca.Function,
    directory: str | Path,
    name: str = "inverse_dynamics",
    order: int | None = None,
    jacobians: bool = False,
    compile: bool = True,
    formulation: str = "local",
    compiler: str | None = None,
    optimization: str = "-O3",
    split: bool = False,
    parameters=None,
    payload_frame: str | None = None,
    regressor: bool = False,
) -> ExportResult:
    """Write ``<name>.c``, ``<name>.h``, ``README.md`` in ``directory``; build ``lib<name>.so``.

    The C is plain C99: no allocation, no global state, thread-safe (:func:`check_plain_c`).

    Parameters
    ----------
    robot_or_function : RobotModel or casadi.Function
        A robot, whose inverse dynamics of the given ``order`` is exported, or a Function (MX
        Functions are expanded to SX; ``order`` must then be left unset).
    directory : str or pathlib.Path
        Output directory, created if missing.
    name : str
        Name of the C function and of the files.
    order : int, optional
        Derivative order for a RobotModel (default 2: ``(q, dq, ddq, d3q, d4q) -> (tau, dtau,
        ddtau)``).
    jacobians : bool
        Add ``<name>_jac`` returning the outputs and ``d out_o / d in_i`` for every output o and
        input i (dense, column-major).
    compile : bool
        Build the shared library; False only writes the sources.
    formulation : str
        ``"local"`` or ``"paper"``, as :func:`pga_casadi.inverse_dynamics`.
    compiler : str, optional
        Compiler command; default :func:`default_compiler`.
    optimization : str
        One of :data:`OPTIMIZATION_LEVELS`; the library is built with ``<optimization> -fPIC
        -shared`` (``-O3`` by default; ``-O0`` compiles large graphs much faster, see
        ``docs/export-to-c.md``).
    split : bool
        For a RobotModel, export :func:`pga_casadi.inverse_dynamics` with ``split=True``: one
        small C function per link and pass, called from the top one through the work array
        ``w``, so that long chains compile in seconds at ``-O3``. For a Function, keep an MX
        Function that calls only SX Functions as it is instead of expanding it.
    parameters : str or sequence of str, optional
        For a RobotModel (e.g. ``"inertia,payload"``): the inertial parameters, a payload on
        ``payload_frame``, gravity or armature become run-time inputs of the C function, after
        the motion inputs (see :func:`pga_casadi.inverse_dynamics`), so a controller can change
        them without regenerating code.
    payload_frame : str, optional
        Frame of the payload, as :func:`pga_casadi.inverse_dynamics`.
    regressor : bool
        Export :func:`pga_casadi.regressor` instead (outputs ``Y, dY, ...``; ``parameters`` may
        then only be ``"payload"``, which adds the payload's 10 columns).

    Returns
    -------
    ExportResult
        The paths written, the work-array sizes and the timings.

    Raises
    ------
    ValueError
        An unknown optimization level, ``order`` given with a Function, ``split`` combined with
        ``parameters`` or ``regressor``, or a bad argument of the inverse dynamics.
    TypeError
        If ``robot_or_function`` is neither a RobotModel nor a casadi.Function.
    CompilerError
        If the compiler fails or is not found, with the command and its output.
    UnsafeCodeError
        If the generated C allocates or holds mutable state.
    """
    name = _check_name(name)
    if optimization not in OPTIMIZATION_LEVELS:
        raise ValueError(f"optimization must be one of {OPTIMIZATION_LEVELS}, got {optimization!r}")
    start = time.perf_counter()
    robot = None
    if isinstance(robot_or_function, RobotModel):
        robot = robot_or_function
        order = check_order(2 if order is None else order, MAX_ORDER)
        selection = parse_parameters(parameters)
        if regressor or selection or payload_frame is not None:
            if split:
                raise ValueError("split=True cannot be combined with parameters or regressor")
            fun = _parameterised(robot, order, selection, payload_frame, regressor, formulation)
            inputs, outputs, names_in, names_out = _symbolic(fun)
        elif split:
            fun = inverse_dynamics(robot, order, formulation=formulation, split=True)
            inputs, outputs, names_in, names_out = _symbolic(fun, split=True)
        else:
            qd = [ca.SX.sym(INPUT_NAMES[j], robot.n) for j in range(order + 3)]
            outputs = inverse_dynamics_expressions(robot, qd, order, formulation)
            names_in, names_out = INPUT_NAMES[: order + 3], derivative_names("tau", order + 1)
            inputs = qd
    elif isinstance(robot_or_function, ca.Function):
        if order is not None:
            raise ValueError(
                "order applies to a RobotModel; a casadi.Function already fixes its order"
            )
        inputs, outputs, names_in, names_out = _symbolic(robot_or_function, split)
    else:
        raise TypeError(
            "robot_or_function must be a pga_casadi.RobotModel or a casadi.Function, got "
            f"{type(robot_or_function).__name__}"
        )
    funs = _functions(name, inputs, outputs, names_in, names_out, jacobians)

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    generator = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for fun in funs:
        generator.add(fun)
    generator.generate(str(out) + os.sep)
    source_path, header_path = out / f"{name}.c", out / f"{name}.h"
    source = silence_unused_parameters(source_path.read_text())
    check_plain_c(source)
    source_path.write_text(source)
    header = header_path.read_text()
    sizes = {fun.name(): _work_sizes(header, fun.name()) for fun in funs}
    comment = _header_comment(funs, sizes, robot, name)
    if comment.count("*/") != 1:  # a stray "*/" would end the comment early
        raise UnsafeCodeError("header comment is not a single C comment (a name holds '*/'?)")
    header_path.write_text(comment + header)
    library = out / f"lib{name}.so"
    readme_path = out / "README.md"
    readme_path.write_text(_readme(name, funs, sizes, robot, library.name if compile else None))
    codegen_seconds = time.perf_counter() - start

    result = ExportResult(
        name, out, source_path, header_path, readme_path, None, sizes, codegen_seconds,
        functions=funs,
    )
    if compile:
        command, seconds = compile_c(
            [source_path], library, flags=(optimization, *LIBRARY_FLAGS), compiler=compiler
        )
        result.library, result.compile_seconds, result.compile_command = library, seconds, command
    return result
