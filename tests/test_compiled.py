"""The compile step of ocp.compiled: the library built in pieces computes what CasADi's virtual
machine computes, reports what it compiled, and is loaded, not rebuilt, the second time."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import ocp.compiled

pytestmark = pytest.mark.filterwarnings("error::ocp.compiled.CompileWarning")


def _functions():
    """Three functions; two call the same sub-function (its code goes into both C files)."""
    x = ca.SX.sym("x", 3)
    shared = ca.Function("shared", [x], [ca.sin(x) * ca.sumsqr(x)])
    y = ca.MX.sym("y", 3)
    value = ca.Function("piece_value", [y], [shared(y) + 1.0])
    jac = ca.Function("piece_jac", [y], [ca.jacobian(shared(y), y)])
    hess = ca.Function("piece_hess", [y], [ca.hessian(ca.sum1(shared(y)), y)[0]])
    return [value, jac, hess]


NAMES = ("piece_value", "piece_jac", "piece_hess")


def test_library_in_pieces_matches_the_virtual_machine(tmp_path, capsys):
    reference = dict(zip(NAMES, _functions()))
    result = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path)
    assert result.compiled and result.path.parent == tmp_path
    x = np.array([0.3, -1.2, 2.0])
    for name in NAMES:
        np.testing.assert_allclose(np.asarray(result.functions[name](x)),
                                   np.asarray(reference[name](x)), rtol=1e-13, atol=1e-13)
    report = capsys.readouterr().err
    # before the compile, what is compiled; after it, how long each piece took
    start, done = report.splitlines()
    total = sum(reference[name].n_instructions() for name in NAMES)
    assert start.startswith(f"compiling {result.path.name} into {tmp_path}")
    assert f"3 functions, {total} instructions" in start
    assert done.startswith(f"compiled {result.path.name}") and done == result.report
    for name in NAMES:  # every piece named with its size and its compile time
        instructions = reference[name].n_instructions()
        assert f"{name} ({instructions} instructions)" in report
    assert not list(tmp_path.glob("tmp*"))  # the C files and objects are gone

    again = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path)
    assert not again.compiled and again.path == result.path and again.report == ""
    assert capsys.readouterr().err == ""


def test_pieces_compile_largest_first_and_a_failure_names_the_command(tmp_path):
    functions = _functions()
    output = tmp_path / "lib.so"
    pieces, wall = ocp.compiled.compile_in_pieces(functions, output, "cc", workers=2)
    sizes = [instructions for _, instructions, _ in pieces]
    assert sizes == sorted(sizes, reverse=True) and output.exists()
    assert wall >= max(seconds for _, _, seconds in pieces)
    with pytest.raises(ocp.compiled.CompilerError, match="no-such-cc"):
        ocp.compiled.compile_in_pieces(functions, tmp_path / "other.so", "no-such-cc")


def test_work_array_variant_computes_the_same_and_has_its_own_library(tmp_path):
    """A function generated with its values in CasADi's work array computes what the virtual
    machine computes; the variant is part of the library's name (another file, not a reuse)."""
    reference = dict(zip(NAMES, _functions()))
    plain = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path)
    work = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path,
                                          work_array=("piece_jac", "piece_hess"))
    assert work.compiled and work.path != plain.path
    x = np.array([0.7, 0.1, -0.4])
    for name in NAMES:
        np.testing.assert_allclose(np.asarray(work.functions[name](x)),
                                   np.asarray(reference[name](x)), rtol=1e-13, atol=1e-13)
    c_files = {}
    for work_array in ((), ("piece_jac",)):
        output = tmp_path / f"lib{len(work_array)}" / "lib.so"
        output.parent.mkdir()
        ocp.compiled.compile_in_pieces(_functions(), output, "cc", work_array=work_array)
        c_files[work_array] = (output.parent / "piece_jac.c").read_text()
    # CasADi's work array w[...] holds the values instead of local variables
    assert "w[" in c_files[("piece_jac",)] and c_files[("piece_jac",)] != c_files[()]
