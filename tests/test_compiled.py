"""The compile step of ocp.compiled: the library built in pieces computes what CasADi's virtual
machine computes, reports what it compiled, and is loaded, not rebuilt, the second time; the
quick first build is replaced by the background build at the full flags, which is started
again when killed and leaves its output when it fails."""

from __future__ import annotations

import logging
import os
import re
import signal
import subprocess
import time
import types
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from compile_race import build_twice_at_once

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


# --- the quick first build and the background build at the full flags ------------------------

def _wait_for(path, seconds=120.0):
    deadline = time.monotonic() + seconds
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    return path.exists()


def _wait_until_idle(library, seconds=120.0):
    """Until no process holds the background lock of ``library``."""
    deadline = time.monotonic() + seconds
    while ocp.compiled._background_state(library) == "running" and time.monotonic() < deadline:
        time.sleep(0.1)


def _counted():
    calls = []

    def build():
        calls.append(1)
        return _functions()

    return build, calls


def _check_values(functions):
    reference = dict(zip(NAMES, _functions()))
    x = np.array([0.3, -1.2, 2.0])
    for name in NAMES:
        np.testing.assert_allclose(np.asarray(functions[name](x)), np.asarray(reference[name](x)),
                                   rtol=1e-13, atol=1e-13)


@pytest.fixture
def quick(monkeypatch):
    """The quick first build on (the suite turns it off, tests/conftest.py)."""
    monkeypatch.setenv(ocp.compiled.ENV_QUICK, "1")


@pytest.fixture
def wrapper(tmp_path):
    """A compiler command that runs cc, but at the full flags first waits while the file
    ``slow`` exists and fails while the file ``broken`` exists (the compiler is part of the
    library's name, so the test changes its behaviour through these files, not through its
    command)."""
    script = tmp_path / "cc-wrapper"
    script.write_text(f"""#!/bin/sh
case " $* " in *" {ocp.compiled.DEFAULT_FLAGS[0]} "*)
  while [ -e {tmp_path}/slow ]; do sleep 0.1; done
  if [ -e {tmp_path}/broken ]; then echo "wrapper: full flags refused" >&2; exit 3; fi;;
esac
exec cc "$@"
""")
    script.chmod(0o755)
    return str(script)


def test_quick_build_first_then_the_full_build_in_the_background(tmp_path, quick, capsys):
    build, calls = _counted()
    first = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", tmp_path / "cache")
    assert first.compiled and first.flags == ocp.compiled.QUICK_FLAGS
    _check_values(first.functions)  # the quick library computes the same
    report = capsys.readouterr().err
    full = " ".join(ocp.compiled.DEFAULT_FLAGS)
    assert "-O0" in report and f"the {full} build runs in the background" in report
    library = first.path.with_name(first.path.name.replace(".quick", "")[1:])
    assert library.name.startswith("pieces_") and _wait_for(library)
    _wait_until_idle(library)
    again = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", tmp_path / "cache")
    assert again.path == library and again.flags == ocp.compiled.DEFAULT_FLAGS
    assert not again.compiled and calls == [1]  # built once, not rebuilt on the swap
    _check_values(again.functions)
    left = sorted(p.name for p in (tmp_path / "cache").iterdir() if not p.name.endswith(".lock"))
    assert left == [library.name]  # the quick library and the staging directory are gone


def test_a_killed_background_build_is_started_again(tmp_path, quick, wrapper, caplog):
    (tmp_path / "slow").touch()
    build, calls = _counted()
    cache = tmp_path / "cache"
    first = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache, compiler=wrapper)
    library = cache / first.path.name.replace(".quick", "")[1:]
    assert ocp.compiled._background_state(library) == "running"
    group = int(re.search(r"process group (\d+)", first.report).group(1))
    os.killpg(group, signal.SIGKILL)  # the background build and its compilers
    deadline = time.monotonic() + 30
    while ocp.compiled._background_state(library) == "running" and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ocp.compiled._background_state(library) == "idle" and not library.exists()

    (tmp_path / "slow").unlink()
    with caplog.at_level(logging.INFO, logger="ocp.compiled"):
        second = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache,
                                                compiler=wrapper)
    assert second.path == first.path and second.flags == ocp.compiled.QUICK_FLAGS
    assert calls == [1, 1] and "in the background" in caplog.text  # started again
    _check_values(second.functions)
    assert _wait_for(library)
    _wait_until_idle(library)
    third = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache, compiler=wrapper)
    assert third.path == library and calls == [1, 1]
    _check_values(third.functions)
    assert not list(cache.glob(".*.build*"))  # the killed build's staging directory is gone


def test_the_background_build_is_written_while_the_quick_build_compiles(tmp_path, quick,
                                                                         monkeypatch):
    """The background build's C files are written while the quick build's compilers run, a
    piece that both keep in locals generated once; the full library computes the same."""
    generated = []
    c_code = ocp.compiled._c_code

    def counted(f, work_array):
        generated.append((f.name(), work_array))
        return c_code(f, work_array)

    monkeypatch.setattr(ocp.compiled, "_c_code", counted)
    cache = tmp_path / "cache"
    first = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", cache,
                                           work_array=("piece_jac",))
    assert first.flags == ocp.compiled.QUICK_FLAGS
    assert sorted(generated) == sorted(
        [(name, False) for name in NAMES] + [("piece_jac", True)])
    # the background build's own piece (in the work array) after the quick build's pieces
    assert generated[-1] == ("piece_jac", True)
    library = cache / first.path.name.replace(".quick", "")[1:]
    assert _wait_for(library)
    _wait_until_idle(library)
    _check_values(ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", cache,
                                                 work_array=("piece_jac",)).functions)


def _group_members(group: int) -> list:
    """The process ids of process group ``group`` (from /proc/<pid>/stat)."""
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        if int(fields[2]) == group:
            members.append(int(stat.parent.name))
    return members


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux's /proc")
def test_the_background_build_runs_at_the_lowest_priority_of_its_session(tmp_path, quick,
                                                                         wrapper):
    """nice 19, and where the kernel shares the CPU by session (autogroup) the build's
    session at 19 too: it has a session of its own, so nice alone would give it as much CPU
    as the process that solves meanwhile."""
    (tmp_path / "slow").touch()  # the full build's compiler waits: it stays running
    build, _ = _counted()
    cache = tmp_path / "cache"
    first = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache, compiler=wrapper)
    library = cache / first.path.name.replace(".quick", "")[1:]
    group = int(re.search(r"process group (\d+)", first.report).group(1))
    try:
        deadline = time.monotonic() + 30
        members = []
        while not members and time.monotonic() < deadline:
            members = _group_members(group)
            time.sleep(0.05)
        assert members, "no process of the background build found"
        for pid in members:
            assert os.getpriority(os.PRIO_PROCESS, pid) == 19
            autogroup = Path(f"/proc/{pid}/autogroup")
            if autogroup.exists():
                assert autogroup.read_text().split()[-1] == "19", autogroup.read_text()
    finally:
        (tmp_path / "slow").unlink()
        _wait_until_idle(library)


def test_a_failed_background_build_leaves_its_output_and_the_quick_library(tmp_path, quick,
                                                                           wrapper, caplog):
    (tmp_path / "broken").touch()
    build, calls = _counted()
    cache = tmp_path / "cache"
    first = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache, compiler=wrapper)
    library = cache / first.path.name.replace(".quick", "")[1:]
    failed = ocp.compiled._failed_file(library)
    assert _wait_for(failed)
    _wait_until_idle(library)
    assert "wrapper: full flags refused" in failed.read_text() and not library.exists()
    with caplog.at_level(logging.WARNING, logger="ocp.compiled"):
        second = ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache,
                                                compiler=wrapper)
    assert second.path == first.path and calls == [1]  # no retry at every load
    assert "failed earlier" in caplog.text and str(failed) in caplog.text
    _check_values(second.functions)
    failed.unlink()  # deleting the failure file tries again
    (tmp_path / "broken").unlink()
    ocp.compiled.compile_functions(build, NAMES, "key", "pieces", cache, compiler=wrapper)
    assert calls == [1, 1] and _wait_for(library)
    _wait_until_idle(library)


def test_no_compiler_with_the_quick_build_falls_back_to_the_virtual_machine(tmp_path, quick):
    with pytest.warns(ocp.compiled.CompileWarning, match="no-such-cc"):
        result = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path,
                                                compiler="no-such-cc")
    assert result.path is None and not result.compiled
    _check_values(result.functions)
    assert not [p for p in tmp_path.iterdir() if not p.name.endswith(".lock")]  # nothing started


def test_quick_build_off_builds_the_full_library_at_once(tmp_path, monkeypatch):
    monkeypatch.setenv(ocp.compiled.ENV_QUICK, "0")
    result = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path)
    assert result.compiled and result.flags == ocp.compiled.DEFAULT_FLAGS
    assert result.path.name.startswith("pieces_") and "background" not in result.report


def test_a_background_build_that_cannot_start_leaves_the_quick_library_in_use(tmp_path, quick,
                                                                              monkeypatch):
    def refused(*args, **kwargs):
        raise OSError("no processes left")

    # the background process refused; the compilers of the quick build still run
    monkeypatch.setattr(ocp.compiled, "subprocess",
                        types.SimpleNamespace(Popen=refused, DEVNULL=subprocess.DEVNULL))
    result = ocp.compiled.compile_functions(_functions, NAMES, "key", "pieces", tmp_path)
    assert result.compiled and result.flags == ocp.compiled.QUICK_FLAGS
    assert "could not be started (no processes left)" in result.report
    _check_values(result.functions)
    assert not list(tmp_path.glob(".*.build*"))  # its staging directory is gone


def test_processes_that_start_together_build_once_with_the_quick_build(tmp_path):
    """Two processes on a cold cache: one compiles the quick library and starts one background
    build, the other waits and loads the quick library; in the end the cache holds the one
    library at the full flags."""
    runs, cache = build_twice_at_once(tmp_path, quick=True)
    assert [code for code, _, _ in runs] == [0, 0], runs
    assert sorted(out[:2] for _, out, _ in runs) == [["False", "-O0"], ["True", "-O0"]]
    for _, out, _ in runs:
        assert float(out[2]) == pytest.approx(np.sin(2.0) * 0.5, rel=1e-12)
    logs = "".join(err for _, _, err in runs)
    full = " ".join(ocp.compiled.DEFAULT_FLAGS)
    assert logs.count("compiling locked\n") == 1 and logs.count(f"at {full} in the background") == 1
    assert "waiting for another process's build" in logs
    assert _wait_for_glob(cache)  # the background build's library, once
    library = next(cache.glob("locked_*.so"))
    _wait_until_idle(library)
    assert [p.name for p in cache.glob("*.so")] == [library.name]
    assert not list(cache.glob(".*.quick.so")) and not list(cache.glob(".*.build*"))


def _wait_for_glob(cache, seconds=120.0):
    deadline = time.monotonic() + seconds
    while not list(cache.glob("locked_*.so")) and time.monotonic() < deadline:
        time.sleep(0.1)
    return len(list(cache.glob("locked_*.so"))) == 1
