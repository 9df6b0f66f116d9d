"""C export: the generated code gives the numbers of independent references, compiles as strict
C99, allocates nothing, holds no global state (two threads at once), and fails loudly.

References: Pinocchio (``rnea``, ``computeRNEADerivatives``), CasADi AD of the independent RNEA
baseline, and the symbolic Function the code was generated from (for the export's fidelity).
The Panda at order 2 is exported and compiled once per session (a few seconds).
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import pga_casadi as pc
from pga_casadi.baselines.rnea import ad_inverse_dynamics
from pga_casadi.codegen import (
    CompilerError,
    UnsafeCodeError,
    check_plain_c,
    compile_c,
    export_c,
    renamed,
    silence_unused_parameters,
)
from pga_casadi.testing.chains import random_chain
from pga_casadi.trajectories import PAPER_AMPLITUDE, PAPER_OMEGA

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
NAME = "panda_inverse_dynamics"



def _run(command, **kwargs):
    proc = subprocess.run(command, capture_output=True, text=True, **kwargs)
    shown = " ".join(map(str, command))
    assert proc.returncode == 0, f"{shown} failed:\n{proc.stdout}{proc.stderr}"
    return proc


@pytest.fixture(scope="session")
def panda():
    return pc.RobotModel.from_example_robot_data("panda")


@pytest.fixture(scope="session")
def panda_export(panda, tmp_path_factory):
    """The Panda's order-2 inverse dynamics, generated and compiled (-O3) once."""
    return export_c(panda, tmp_path_factory.mktemp("panda"), name=NAME, order=2)


@pytest.fixture(scope="session")
def example_binaries(panda_export, tmp_path_factory):
    """examples/c/main.c and threads.c built with cc against the generated code."""
    out = tmp_path_factory.mktemp("example")
    inc = f"-I{panda_export.directory}"
    main, threads = out / "main", out / "threads"
    _run(["cc", *STRICT, inc, EXAMPLE / "main.c", panda_export.source, "-lm", "-o", main])
    _run(["cc", *STRICT, "-pthread", inc, EXAMPLE / "threads.c", panda_export.source, "-lm",
          "-o", threads])
    return main, threads


def _states(n, count, seed=0):
    rng = np.random.default_rng(seed)
    return [[rng.uniform(-1.5, 1.5, n) * 2.0**-k for k in range(5)] for _ in range(count)]


# --- the compiled library -----------------------------------------------------------------


def test_external_library_matches_symbolic_function(panda, panda_export):
    ext = ca.external(NAME, str(panda_export.library))
    f = pc.inverse_dynamics(panda, order=2)
    for x in _states(panda.n, 5):
        for got, want in zip(ext(*x), f(*x), strict=True):
            got, want = np.array(got).ravel(), np.array(want).ravel()
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())


def test_external_library_matches_pinocchio(panda, panda_export):
    ext = ca.external(NAME, str(panda_export.library))
    model = panda.pinocchio_model
    data = model.createData()
    q, dq, ddq, d3q, d4q = _states(panda.n, 1, seed=3)[0]
    tau, dtau, _ = (np.array(v).ravel() for v in ext(q, dq, ddq, d3q, d4q))
    qp = panda.pinocchio_configuration(q)
    np.testing.assert_allclose(tau, pin.rnea(model, data, qp, dq, ddq), atol=1e-10)
    dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(model, data, qp, dq, ddq)
    np.testing.assert_allclose(dtau, dtau_dq @ dq + dtau_dv @ ddq + M @ d3q, atol=1e-9)


def test_work_sizes_are_those_the_library_reports(panda_export):
    lib = ctypes.CDLL(str(panda_export.library))
    sizes = [ctypes.c_longlong() for _ in range(4)]
    work = getattr(lib, f"{NAME}_work")
    assert work(*(ctypes.byref(s) for s in sizes)) == 0
    w = panda_export.work
    assert [s.value for s in sizes] == [w.sz_arg, w.sz_res, w.sz_iw, w.sz_w]
    assert lib[f"{NAME}_n_in"]() == 5 and lib[f"{NAME}_n_out"]() == 3


def test_generated_source_is_plain_c(panda_export):
    source = panda_export.source.read_text()
    check_plain_c(source)  # no allocation, no mutable static/global data
    assert "malloc" not in source
    # the only file-scope data are constant; every non-const 'static' is a function
    for line in source.splitlines():
        if line.startswith("static ") and not line.startswith("static const "):
            assert "(" in line, line


@pytest.mark.parametrize(
    "planted, problem",
    [
        ("static casadi_real counter = 0;", "mutable static variable"),
        ("casadi_real scratch[8];", "mutable global variable"),
        ("  casadi_real* p = (casadi_real*)malloc(8);", "dynamic allocation"),
        ("  static int calls; calls++;", "mutable static variable"),
    ],
)
def test_check_plain_c_rejects_state_and_allocation(panda_export, planted, problem):
    source = panda_export.source.read_text()
    source = source.replace("#include <math.h>", "#include <math.h>\n" + planted)
    with pytest.raises(UnsafeCodeError, match=problem):
        check_plain_c(source)


def test_header_documents_signature_arguments_and_work_sizes(panda, panda_export):
    header = panda_export.header.read_text()
    comment = header[: header.index("*/")]
    assert f"int {NAME}(const casadi_real** arg, casadi_real** res, casadi_int* iw," in comment
    for k, (arg, unit) in enumerate(
        [("q", "rad"), ("dq", "rad/s"), ("ddq", "rad/s^2"), ("d3q", "rad/s^3"), ("d4q", "rad/s^4")]
    ):
        assert re.search(rf"arg\[{k}\]\s+{arg}\s+7\s.*\[{re.escape(unit)}\]", comment), arg
    for k, (out, unit) in enumerate([("tau", "N m"), ("dtau", "N m/s"), ("ddtau", "N m/s^2")]):
        assert re.search(rf"res\[{k}\]\s+{out}\s+7\s.*\[{re.escape(unit)}\]", comment), out
    for joint in panda.joint_names:
        assert joint in comment
    w = panda_export.work
    assert f"iw[{NAME}_SZ_IW = {w.sz_iw}]" in comment and f"w[{NAME}_SZ_W = {w.sz_w}]" in comment
    assert f"#define {NAME}_SZ_W {w.sz_w}" in header
    readme = panda_export.readme.read_text()
    assert f"#include \"{NAME}.h\"" in readme and f"-l{NAME}" in readme and "-lm" in readme


# --- jacobians, other inputs ----------------------------------------------------------------


@pytest.mark.parametrize("split", [False, True])
def test_jacobians_match_ad_of_independent_rnea(tmp_path, split):
    """With ``split=True`` the Jacobians are generated from the per-link functions (their
    derivative functions stay separate C functions), which keeps -O3 builds short."""
    model = random_chain(3, seed=4)
    robot = pc.RobotModel.from_pinocchio(model)
    result = export_c(robot, tmp_path, name="chain", order=1, jacobians=True, split=split)
    _run(["cc", *STRICT, "-c", result.source, "-o", tmp_path / "chain.o"])
    jac = ca.external("chain_jac", str(result.library))
    ref = ad_inverse_dynamics(model, order=1)  # (q, dq, ddq, d3q) -> (tau, dtau)
    xs = [ca.SX.sym(ref.name_in(i), robot.n) for i in range(ref.n_in())]
    ys = ref(*xs)
    blocks = [ca.jacobian(y, x) for y in ys for x in xs]
    ref_jac = ca.Function("ref_jac", xs, list(ys) + blocks)
    assert jac.n_out() == 2 + 2 * 4 and jac.name_out(2) == "jac_tau_q"
    for x in _states(robot.n, 2, seed=5):
        x = x[:4]
        for got, want in zip(jac(*x), ref_jac(*x), strict=True):
            np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-9)


def test_mx_function_is_expanded_and_exported(panda, tmp_path):
    f = pc.inverse_dynamics(panda, order=0)
    mx = f.wrap()  # an MX Function calling f
    assert not mx.is_a("SXFunction")
    result = export_c(mx, tmp_path, name="id0", compile=True, optimization="-O1")
    ext = ca.external("id0", str(result.library))
    x = _states(panda.n, 1)[0][:3]
    np.testing.assert_allclose(np.array(ext(*x)), np.array(f(*x)), rtol=1e-13, atol=1e-12)


def test_no_compile_writes_sources_only(panda, tmp_path):
    result = export_c(panda, tmp_path, name="src_only", order=0, compile=False)
    assert result.library is None and result.compile_seconds is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md", "src_only.c", "src_only.h"]


# --- errors ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["1abc", "with-dash", "int", "main", ""])
def test_bad_name_is_rejected(panda, tmp_path, name):
    with pytest.raises(ValueError, match="name"):
        export_c(panda, tmp_path, name=name, order=0, compile=False)


def test_bad_arguments_are_rejected(panda, tmp_path):
    with pytest.raises(ValueError, match="order"):
        export_c(panda, tmp_path, order=-1, compile=False)
    with pytest.raises(ValueError, match="order applies to a RobotModel"):
        export_c(pc.inverse_dynamics(panda, 0), tmp_path, order=0, compile=False)
    with pytest.raises(TypeError, match="RobotModel or a casadi.Function"):
        export_c("panda", tmp_path, compile=False)
    with pytest.raises(ValueError, match="optimization"):
        export_c(panda, tmp_path, order=0, optimization="-O9")


def test_non_expandable_function_is_rejected(tmp_path):
    x = ca.MX.sym("x")
    solver = ca.rootfinder("solver", "newton", ca.Function("g", [x], [x**3 - 2]))
    f = ca.Function("f", [x], [solver(x)])
    with pytest.raises(ValueError, match="cannot be expanded"):
        export_c(f, tmp_path, name="f", compile=False)


def test_failing_compiler_raises_with_command_and_output(panda, tmp_path):
    fake = tmp_path / "fakecc"
    fake.write_text("#!/bin/sh\necho 'fakecc: fatal error: out of luck' >&2\nexit 3\n")
    fake.chmod(0o755)
    with pytest.raises(CompilerError) as info:
        export_c(panda, tmp_path / "out", name="id0", order=0, compiler=str(fake))
    message = str(info.value)
    assert "exit status 3" in message and "out of luck" in message
    assert str(fake) in message and "-fPIC -shared" in message and "id0.c" in message
    with pytest.raises(CompilerError, match="not found"):
        export_c(panda, tmp_path / "out", name="id0", order=0, compiler="no-such-cc-4711")


# --- the C example ------------------------------------------------------------------------


def _parse(stdout: str) -> dict:
    values = {}
    for line in stdout.splitlines():
        label, *numbers = line.split()
        values[label] = np.array([float(v) for v in numbers])
    return values


def test_c_example_prints_the_python_values(panda, example_binaries):
    main, _ = example_binaries
    out = _parse(_run([main, "0.7"]).stdout)
    t, A, W = 0.7, PAPER_AMPLITUDE, PAPER_OMEGA  # the motion examples/c/main.c hard-codes
    c, s = np.cos(W * t), np.sin(W * t)
    state = [A * c, -A * W * s, -A * W**2 * c, A * W**3 * s, A * W**4 * c]
    for label, value in zip(["q", "dq", "ddq", "d3q", "d4q"], state, strict=True):
        np.testing.assert_allclose(out[label], value, rtol=1e-14, atol=1e-14)
    f = pc.inverse_dynamics(panda, order=2)
    for label, want in zip(["tau", "dtau", "ddtau"], f(*state), strict=True):
        want = np.array(want).ravel()
        np.testing.assert_allclose(out[label], want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    model = panda.pinocchio_model
    tau_pin = pin.rnea(model, model.createData(), panda.pinocchio_configuration(state[0]),
                       state[1], state[2])
    np.testing.assert_allclose(out["tau"], tau_pin, atol=1e-10)


def test_c_example_is_clean_under_valgrind_memcheck(example_binaries, valgrind):
    main, _ = example_binaries
    proc = subprocess.run(
        [valgrind, "--tool=memcheck", "--error-exitcode=1", "--leak-check=full",
         "--errors-for-leak-kinds=all", main],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert "ERROR SUMMARY: 0 errors" in proc.stderr


def test_threads_calling_at_once_get_identical_results(example_binaries):
    _, threads = example_binaries
    assert _run([threads, "4", "20000"]).stdout.startswith("ok 4 threads")


def test_threads_have_no_data_race_under_helgrind(example_binaries, valgrind):
    _, threads = example_binaries
    proc = subprocess.run(
        [valgrind, "--tool=helgrind", "--error-exitcode=1", threads, "2", "50"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert "ERROR SUMMARY: 0 errors" in proc.stderr


def test_split_export_matches_pinocchio_and_compiles_as_strict_c99(tmp_path):
    """split=True: one C function per link and pass, same numbers as Pinocchio."""
    model = random_chain(6, seed=9, prismatic_every=3)
    robot = pc.RobotModel.from_pinocchio(model)
    result = export_c(robot, tmp_path, name="chain_split", order=1, split=True, optimization="-O1")
    source = result.source.read_text()
    assert "forward_6" in source and "backward_1" in source  # the per-link functions
    assert result.work.sz_w > 0  # values between the links live in the caller's work array
    _run(["cc", *STRICT, "-c", result.source, "-o", tmp_path / "chain_split.o"])
    ext = ca.external("chain_split", str(result.library))
    data = model.createData()
    for x in _states(robot.n, 3, seed=2):
        tau, dtau = (np.array(v).ravel() for v in ext(*x[:4]))
        np.testing.assert_allclose(tau, pin.rnea(model, data, *x[:3]), atol=1e-10)
        dq_, dv_, M = pin.computeRNEADerivatives(model, data, *x[:3])
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(dtau, dq_ @ x[1] + dv_ @ x[2] + M @ x[3], atol=1e-10)
    with pytest.raises(ValueError, match="split=True needs an MX Function"):
        export_c(pc.inverse_dynamics(robot, order=0), tmp_path / "x", name="x", split=True)


@pytest.mark.parametrize("cc, message", [
    ("", r"\$CC='' is empty"), ("   ", r"\$CC='   ' is empty"),
    ("no-such-cc-4711 -O2", "not found or not runnable: no-such-cc-4711 -O2"),
    ("cc '-O2", r"\$CC=\"cc '-O2\" is malformed"),
])
def test_bad_cc_environment_is_a_compiler_error(tmp_path, monkeypatch, cc, message):
    source = tmp_path / "f.c"
    source.write_text("double f(double x) { return 2 * x; }\n")
    monkeypatch.setenv("CC", cc)
    with pytest.raises(CompilerError, match=message):
        compile_c([source], tmp_path / "libf.so")


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_cc_with_flags_is_split_into_words(tmp_path, monkeypatch):
    source = tmp_path / "f.c"
    source.write_text("double f(double x) { return 2 * x; }\n")
    monkeypatch.setenv("CC", "cc -std=c99 -Wall")
    command, _ = compile_c([source], tmp_path / "libf.so")
    assert command[:3] == ["cc", "-std=c99", "-Wall"] and (tmp_path / "libf.so").exists()


def test_silence_unused_parameters_makes_casadi_c_pass_wextra(tmp_path):
    x = ca.SX.sym("x", 2)
    f = renamed(ca.Function("f", [x], [ca.sin(x)], ["x"], ["y"]), "twice_named")
    assert f.name() == "twice_named" and f.is_a("SXFunction") and f.name_in() == ["x"]
    generator = ca.CodeGenerator("g.c")
    generator.add(f)
    raw = generator.dump()
    fixed = silence_unused_parameters(raw)
    assert "(void)iw;" in fixed and "(void)iw;" not in raw
    for text, ok in ((raw, False), (fixed, True)):
        path = tmp_path / "g.c"
        path.write_text(text)
        if ok:
            compile_c([path], tmp_path / "g.o", flags=(*STRICT, "-c"), libraries=())
        else:
            with pytest.raises(CompilerError, match="unused parameter"):
                compile_c([path], tmp_path / "g.o", flags=(*STRICT, "-c"), libraries=())
