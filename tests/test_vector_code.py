"""The C code that evaluates several points at once (ocp.vector_code), against CasADi's map."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import ocp.vector_code as vector_code
from pga_casadi.codegen import compile_c


def _function() -> ca.Function:
    """A function with every kind of operation the vector code handles: arithmetic,
    constants, the lane-wise functions, a sparse output and a Hessian (as the planner's)."""
    x, lam = ca.SX.sym("x", 3), ca.SX.sym("lam", 2)
    rows = ca.vertcat(ca.sin(x[0]) * ca.cos(x[1]) / (2.5 + x[2] ** 2),
                      ca.sqrt(1.5 + x[0] ** 2) - ca.exp(x[1] / 3) + ca.atan(x[2]) * ca.tanh(x[0]))
    hess, grad = ca.hessian(ca.dot(lam, rows), x)
    jac = ca.sparsify(ca.jacobian(rows, x))
    return ca.Function("vc_test", [x, lam], [rows, jac, hess, grad], ["x", "lam"],
                       ["rows", "jac", "hess", "grad"], {"cse": True})


def _compiled(f: ca.Function, lanes: int, flags, tmp_path, work_array=False) -> ca.Function:
    source = tmp_path / f"{f.name()}_{lanes}_{work_array}.c"
    source.write_text(vector_code.batched_c_code(f, lanes, work_array))
    library = tmp_path / f"{f.name()}_{lanes}_{work_array}.so"
    compile_c([source], library, flags=("-O1", *flags, "-fPIC", "-shared"))
    return ca.external(f.name(), str(library))


@pytest.mark.parametrize("work_array", [False, True])
@pytest.mark.parametrize("lanes", sorted({1, 2, vector_code.vector_target()[0]}))
def test_batched_code_equals_casadis_map(lanes, work_array, tmp_path):
    """Every output at every lane equals ``f.map(lanes)`` (CasADi's own evaluation) to
    rounding, with the signature of the map, the values in locals or in the work array; an
    output that is not asked for is not written (an MX function that uses one output only)."""
    f = _function()
    flags = vector_code.vector_target()[1] if lanes == vector_code.vector_target()[0] else ()
    batched, mapped = _compiled(f, lanes, flags, tmp_path, work_array), f.map(lanes)
    for i in range(f.n_in()):
        assert batched.sparsity_in(i) == mapped.sparsity_in(i)
    for i in range(f.n_out()):
        assert batched.sparsity_out(i) == mapped.sparsity_out(i)
    rng = np.random.default_rng(lanes)
    x, lam = rng.uniform(-1.0, 1.0, (3, lanes)), rng.normal(size=(2, lanes))
    for got, want in zip(batched(x, lam), mapped(x, lam)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-14, atol=1e-14)
        assert np.count_nonzero(np.asarray(want)) > 0
    xs, ls = ca.MX.sym("x", 3, lanes), ca.MX.sym("lam", 2, lanes)
    hess_only = ca.Function("hess_only", [xs, ls], [batched(xs, ls)[2]])
    np.testing.assert_allclose(np.asarray(hess_only(x, lam)), np.asarray(mapped(x, lam)[2]),
                               rtol=1e-14, atol=1e-14)


def test_batched_code_runs_in_threads(tmp_path):
    """The function keeps no state: mapped over many calls in threads, every point is
    still its own."""
    f = _function()
    lanes, flags = vector_code.vector_target()
    batched = _compiled(f, lanes, flags, tmp_path)
    calls = 40
    rng = np.random.default_rng(0)
    x, lam = rng.uniform(-1.0, 1.0, (3, lanes * calls)), rng.normal(size=(2, lanes * calls))
    got = batched.map(calls, "thread", 4)(x, lam)
    want = f.map(lanes * calls)(x, lam)
    for a, b in zip(got, want):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-14, atol=1e-14)


def test_operations_without_a_vector_form_are_refused():
    """Comparisons, fabs, fmax and if_else have no vector form: ``supported`` says so and
    the code generator refuses them by the function's name; MX functions are not SX."""
    x = ca.SX.sym("x", 2)
    for expr in (ca.fabs(x[0]), ca.fmax(x[0], x[1]), ca.if_else(x[0] > 0, x[1], -x[1]),
                 x[0] ** x[1]):
        f = ca.Function("refused", [x], [expr])
        assert not vector_code.supported(f)
        with pytest.raises(ValueError, match="refused"):
            vector_code.batched_c_code(f, 2)
    assert vector_code.supported(_function())
    xm = ca.MX.sym("x", 2)
    assert not vector_code.supported(ca.Function("mx", [xm], [ca.sin(xm)]))
    with pytest.raises(ValueError, match="lanes"):
        vector_code.batched_c_code(_function(), 0)


def test_vector_target_follows_the_cpu(tmp_path, monkeypatch):
    """4 lanes with -mavx on an x86-64 CPU that lists avx; 2 lanes without flags on one that
    does not, on other machines and without a readable cpuinfo."""
    avx, plain = tmp_path / "avx", tmp_path / "plain"
    avx.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma\n")
    plain.write_text("processor\t: 0\nflags\t\t: fpu sse2 sse4_2\n")
    monkeypatch.setattr(vector_code.platform, "machine", lambda: "x86_64")
    assert vector_code.vector_target(avx) == (4, ("-mavx",))
    assert vector_code.vector_target(plain) == (2, ())
    assert vector_code.vector_target(tmp_path / "missing") == (2, ())
    monkeypatch.setattr(vector_code.platform, "machine", lambda: "aarch64")
    assert vector_code.vector_target(avx) == (2, ())



@pytest.mark.parametrize("compiler", [None, "no-such-cc"])
def test_compile_functions_builds_the_map_of_a_batched_function(compiler, tmp_path):
    """``ocp.compiled.compile_functions`` compiles a ``Batched`` function to the signature
    and values of its map; without a compiler it returns that map itself (with a warning)."""
    import ocp.compiled

    f = _function()
    lanes, flags = vector_code.vector_target()

    def compile_it():
        return ocp.compiled.compile_functions(
            lambda: [vector_code.Batched(f, lanes)], ["vc_test"], f"key {lanes}", "lanes",
            tmp_path, compiler=compiler, flags=("-O1", *flags), quick_flags=None)

    if compiler is None:
        result = compile_it()
        assert result.path is not None
    else:
        with pytest.warns(ocp.compiled.CompileWarning, match="no-such-cc"):
            result = compile_it()
        assert result.path is None
    batched, mapped = result.functions["vc_test"], f.map(lanes)
    assert batched.sparsity_in(0) == mapped.sparsity_in(0)
    rng = np.random.default_rng(3)
    x, lam = rng.uniform(-1.0, 1.0, (3, lanes)), rng.normal(size=(2, lanes))
    for got, want in zip(batched(x, lam), mapped(x, lam)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-14, atol=1e-14)
