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
    assert report.startswith(f"compiled {result.path.name}") and report == result.report + "\n"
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
