"""Time CasADi Functions as generated C: ``casadi.CodeGenerator``, ``cc -O3``, a C loop.

The generated functions are compiled in their own translation unit (no inlining into the loop),
the loop perturbs one input entry per call (nothing can be hoisted) and keeps a checksum of an
output. For each function the harness reports ns per call of each of ``repeats`` runs of
``calls`` calls, and its outputs at the unperturbed inputs, which :func:`time_functions` checks
against CasADi's own evaluation before any number is returned.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from pga_casadi.codegen import compile_c, default_compiler, renamed

BUILD = Path(__file__).resolve().parent / "build"
CFLAGS = ["-O3"]


def _run(cmd: Sequence[str], **kw) -> subprocess.CompletedProcess:
    out = subprocess.run(list(cmd), capture_output=True, text=True, **kw)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr[-4000:]}")
    return out


def compiler_version() -> str:
    return _run([*shlex.split(default_compiler()), "--version"]).stdout.splitlines()[0]


def _harness(names: Sequence[str], funcs: Sequence[ca.Function], inputs: Sequence) -> str:
    lines = [
        '#include <stdio.h>', '#include <stdlib.h>', '#include <time.h>', '#include "gen.h"',
        "static double now_ns(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);",
        "  return 1e9 * (double)t.tv_sec + (double)t.tv_nsec; }",
        "int main(int argc, char **argv) {",
        "  long calls = atol(argv[1]); int repeats = atoi(argv[2]); double sink = 0;",
        '  printf("{");',
    ]
    for k, (name, f, x) in enumerate(zip(names, funcs, inputs, strict=True)):
        lines.append("  {")
        for i, xi in enumerate(x):
            vals = ", ".join(repr(float(v)) for v in np.asarray(xi, dtype=float).ravel())
            lines.append(f"    static casadi_real in{i}[] = {{{vals}}};")
        for i in range(f.n_out()):
            lines.append(f"    static casadi_real out{i}[{max(f.nnz_out(i), 1)}];")
        lines.append(f"    const casadi_real *arg[{max(f.sz_arg(), 1)}] = {{0}};")
        lines.append(f"    casadi_real *res[{max(f.sz_res(), 1)}] = {{0}};")
        lines.append(f"    static casadi_int iw[{max(f.sz_iw(), 1)}];")
        lines.append(f"    static casadi_real w[{max(f.sz_w(), 1)}];")
        lines += [f"    arg[{i}] = in{i};" for i in range(f.n_in())]
        lines += [f"    res[{i}] = out{i};" for i in range(f.n_out())]
        lines.append(f"    {name}(arg, res, iw, w, 0);")
        comma = ", " if k else ""
        lines.append(f'    printf("{comma}\\"{name}\\": {{\\"outputs\\": [");')
        for i in range(f.n_out()):
            sep = ", " if i else ""
            lines.append(f'    printf("{sep}[");')
            lines.append(f"    for (int j = 0; j < {f.nnz_out(i)}; ++j) "
                         f'printf("%s%.17g", j ? ", " : "", out{i}[j]);')
            lines.append('    printf("]");')
        lines.append('    printf("], \\"ns_per_call\\": [");')
        n0 = max(f.nnz_in(0), 1)
        lines += [
            "    double base = in0[0];",
            "    for (int r = 0; r < repeats; ++r) {",
            "      double t0 = now_ns();",
            "      for (long c = 0; c < calls; ++c) {",
            f"        in0[c % {n0}] += 1e-12 * (double)((c & 3) - 1.5);",
            f"        {name}(arg, res, iw, w, 0);",
            "        sink += out0[0];",
            "      }",
            "      double t1 = now_ns();",
            '      printf("%s%.6g", r ? ", " : "", (t1 - t0) / (double)calls);',
            "    }",
            "    in0[0] = base;",
            '    printf("]}");',
            "  }",
        ]
    lines += ['  printf(", \\"sink\\": %g}\\n", sink);', "  return 0;", "}"]
    return "\n".join(lines) + "\n"


def executed_instructions(cmd: Sequence[str], cwd=None, stdin: str | None = None) -> int:
    """Machine instructions executed by ``cmd`` (valgrind's cachegrind ``I refs``)."""
    out = subprocess.run(["valgrind", "--tool=cachegrind", "--cache-sim=no",
                          "--cachegrind-out-file=/dev/null", *cmd], cwd=cwd, input=stdin,
                         capture_output=True, text=True)
    match = re.search(r"I\s+refs:\s+([\d,]+)", out.stderr)
    if out.returncode != 0 or match is None:
        raise RuntimeError(
            f"valgrind {' '.join(cmd)} failed ({out.returncode}): {out.stderr[-2000:]}"
        )
    return int(match.group(1).replace(",", ""))


def instructions_per_call(make_cmd: Callable[[int], Sequence[str]], calls: int = 1000,
                          cwd=None, stdin: str | None = None) -> float:
    """Executed machine instructions per call, load-independent: the difference of two runs
    of ``make_cmd(calls)`` and ``make_cmd(2 calls)`` (start-up and parsing cancel)."""
    lo = executed_instructions(make_cmd(calls), cwd, stdin)
    hi = executed_instructions(make_cmd(2 * calls), cwd, stdin)
    return (hi - lo) / calls


class Program:
    """A compiled timing program of one Function: ``run(calls, repeats)`` -> ns per call each."""

    def __init__(self, folder: Path, cname: str):
        self.folder, self.cname = folder, cname

    def instructions_per_call(self, calls: int = 1000) -> float:
        """x86 instructions executed per call (valgrind), see :func:`instructions_per_call`."""
        return instructions_per_call(lambda c: ["./bench", str(c), "1"], calls, self.folder)

    def run(self, calls: int, repeats: int = 1) -> dict:
        out = _run(["./bench", str(calls), str(repeats)], cwd=self.folder).stdout
        return json.loads(out)[self.cname]


def build(name: str, f: ca.Function, inputs: Sequence, tag: str, rtol: float = 1e-9,
          directory: Path = BUILD) -> Program:
    """Generate, compile (``cc -O3``, own translation unit) and check one Function's program,
    in ``directory/tag/f_<name>``.

    Raises :class:`pga_casadi.codegen.CompilerError` if the compiler fails, ``RuntimeError`` if
    the compiled C disagrees with CasADi's evaluation at ``inputs``.
    """
    cname = "f_" + "_".join("".join(ch if ch.isalnum() else " " for ch in name).split())
    folder = Path(directory) / tag / cname
    folder.mkdir(parents=True, exist_ok=True)
    g = renamed(f, cname)
    gen = ca.CodeGenerator("gen.c", {"with_header": True})
    gen.add(g)
    gen.generate(str(folder) + os.sep)
    (folder / "main.c").write_text(_harness([cname], [g], [inputs]))
    compile_c(["gen.c"], "gen.o", flags=(*CFLAGS, "-c"), libraries=(), cwd=folder)
    compile_c(["main.c"], "main.o", flags=(*CFLAGS, "-c"), libraries=(), cwd=folder)
    compile_c(["main.o", "gen.o"], "bench", flags=(), cwd=folder)
    program = Program(folder, cname)
    got = program.run(1, 1)["outputs"]
    expected = [np.array(v, dtype=float).ravel() for v in _as_tuple(f(*inputs))]
    for a, b in zip(got, expected, strict=True):
        err = np.max(np.abs(np.array(a) - b), initial=0.0)
        if err > rtol * max(1.0, np.max(np.abs(b), initial=0.0)):
            raise RuntimeError(f"generated C of '{name}' disagrees with CasADi by {err:.3g}")
    return program


def round_robin(runners: Mapping[str, Callable[[], float | dict]], repeats: int) -> dict:
    """Run each timing callable once per round, ``repeats`` rounds, methods interleaved, so
    that a change of load on a shared machine hits every method alike. A callable returns one
    ns-per-call value or a dict of several (a program timing several methods)."""
    times: dict = {}
    for _ in range(repeats):
        for name, run in runners.items():
            value = run()
            for key, v in (value.items() if isinstance(value, dict) else [(name, value)]):
                times.setdefault(key, []).append(v)
    return times


def time_functions(
    functions: Mapping[str, ca.Function],
    inputs: Mapping[str, Sequence],
    calls: int | Mapping[str, int] = 100_000,
    repeats: int = 5,
    tag: str = "bench",
    directory: Path = BUILD,
) -> dict:
    """ns per call (one value per repeat) of each Function as generated C compiled ``-O3``,
    repeats interleaved across functions. Returns ``{name: [ns, ...]}``."""
    programs = {name: build(name, f, inputs[name], tag, directory=directory) for name, f in functions.items()}
    counts = {name: calls if isinstance(calls, int) else calls[name] for name in programs}
    runners = {name: (lambda p=p, c=counts[name]: p.run(c, 1)["ns_per_call"][0])
               for name, p in programs.items()}
    return round_robin(runners, repeats)


def _as_tuple(x):
    return x if isinstance(x, tuple) else (x,)
