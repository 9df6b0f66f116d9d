"""CasADi functions compiled to C once, cached on disk by a hash of the generated code.

The planner's per-stage functions (flat maps, their Jacobian and Lagrangian Hessian) run
thousands of times per solve; CasADi's SX virtual machine interprets them, C runs them several
times faster. :func:`compile_functions` names the shared library after the SHA-256 of what
the generated code is made of (the C code of the functions that are differentiated, the
constants added to them, the generating module's source, compiler and flags), and builds the
derivatives, generates and compiles them only if the cache does not hold that library yet:
the same robot and problem load in milliseconds the second time, and a changed robot (other
constants in the code) gets a new library.

Cache directory, first that is set: the ``cache_dir`` argument, ``$PGA_CASADI_CACHE``,
``$XDG_CACHE_HOME/pga-casadi``, ``~/.cache/pga-casadi``.

Many processes that start at once on a cold cache (the workers of a study) build each
library once: a call holds an exclusive lock on ``.<name>_<hash of key>.lock`` in the cache
directory while it looks for the library and builds it (``fcntl.flock``, so a killed builder
releases it); the others wait for it and then load the library. The logger ``ocp.compiled``
says when a build starts, when a call waits for another process's build and when either ends
(a study's progress line shows "compiling" meanwhile).

A cache miss is answered in two steps, so that a first run does not wait for the optimiser:
the library is compiled at :data:`QUICK_FLAGS` (-O0, a few seconds for the Panda) and loaded,
and a detached background process (:mod:`ocp.background_build`, at the lowest priority) builds
it at the full flags (-Og) and installs it under its name; every load after that takes the
optimised library, and the quick one is deleted. A killed background build (its lock
``.<library>.background.lock`` is free, the library missing) is started again by the next
load; a failed one leaves the compiler's output in ``.<library>.failed`` and the quick library
stays in use, with a warning at each load (delete the file to try again).
``$PGA_CASADI_QUICK_BUILD=0`` or ``quick_flags=None`` builds at the full flags at once.

Without a working C compiler (``$CC`` missing or failing) the functions are returned as they
are, with a :class:`CompileWarning`: the result is the same, only slower.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from pga_casadi.codegen import LIBRARY_FLAGS, CompilerError, compile_c, compiler_command, default_compiler

from . import background_build
from .vector_code import Batched

__all__ = ["compile_functions", "compile_in_pieces", "build_report", "CompiledFunctions",
           "CompileWarning", "cache_directory", "ENV_CACHE", "ENV_QUICK", "DEFAULT_FLAGS",
           "QUICK_FLAGS"]

try:  # POSIX; elsewhere concurrent builds are not serialised (os.replace keeps them safe)
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

log = logging.getLogger(__name__)

#: environment variable naming the cache directory (after the ``cache_dir`` argument)
ENV_CACHE = "PGA_CASADI_CACHE"
# -Og: the derivatives are long straight-line code. With their values in locals, -Og compiles
# the Panda's point derivatives in half the compiler time of -O1, and they run as fast; -O2
# and -O3 gain little on such code for several times the time
# (benchmarks/results/cold_start.md, benchmarks/results/solve_levers.md)
#: the C compiler's optimisation flags of :func:`compile_functions`
DEFAULT_FLAGS = ("-Og",)
# -O0: the Panda's point derivatives compile in less than half the compiler time of -Og and
# run 1.6x (Jacobian) and 1.8x (Hessian) slower (benchmarks/results/cold_start.md)
#: the flags of the quick first build on a cache miss (module docstring)
QUICK_FLAGS = ("-O0",)
#: environment variable: "0" turns the quick first build off (the library is built at once)
ENV_QUICK = "PGA_CASADI_QUICK_BUILD"
#: the compiler flags of one piece's object (besides the optimisation flags)
OBJECT_FLAGS = ("-fPIC", "-c")


class CompileWarning(UserWarning):
    """No C compiler: the functions run in CasADi's virtual machine (same results, slower)."""


@dataclass
class CompiledFunctions:
    """What :func:`compile_functions` returns: the functions and where they came from.

    Parameters
    ----------
    functions : dict of str to casadi.Function
        The loaded functions, by name.
    path : pathlib.Path or None
        The shared library (None in the fallback).
    compiled : bool
        True if this call ran the compiler (False: loaded from the cache, or the fallback).
    seconds : float
        Time spent generating, compiling and loading [s].
    report : str
        What the compiler built and how long it took (:func:`build_report`; empty when
        nothing was compiled).
    flags : tuple of str
        The optimisation flags of the loaded library (empty in the fallback): the quick
        flags until the background build is in place.
    """

    functions: dict
    path: Path | None
    compiled: bool
    seconds: float
    report: str = ""
    flags: tuple = ()


def cache_directory(cache_dir: str | os.PathLike | None = None) -> Path:
    """The cache directory of the compiled functions.

    The first that is set: ``cache_dir``, ``$PGA_CASADI_CACHE``,
    ``$XDG_CACHE_HOME/pga-casadi``, ``~/.cache/pga-casadi``. Nothing is created.

    Parameters
    ----------
    cache_dir : str or os.PathLike, optional
        Overrides the environment.

    Returns
    -------
    pathlib.Path
        The directory.
    """
    if cache_dir is not None:
        return Path(cache_dir)
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "pga-casadi"


@functools.lru_cache(maxsize=None)
def _module_source(module: str) -> str:
    """The source of the module that builds the functions, read once per process (it is part
    of what the generated code is made of)."""
    return inspect.getsource(sys.modules[module])


def _one_build_at_a_time(compile_functions: Callable) -> Callable:
    """``compile_functions`` under the build lock of its ``(name, key)`` (module docstring),
    with ``build`` logging "compiling" when it is called (only a cache miss calls it)."""
    signature = inspect.signature(compile_functions)

    @functools.wraps(compile_functions)
    def locked(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        arguments = bound.arguments
        build, name = arguments["build"], arguments["name"]

        built = []

        @functools.wraps(build)  # the same __module__: its source is part of the hash
        def logged_build():
            log.info("compiling %s", name)
            built.append(time.perf_counter())
            return build()

        arguments["build"] = logged_build
        if fcntl is None:  # pragma: no cover - Windows
            return compile_functions(*bound.args, **bound.kwargs)
        directory = cache_directory(arguments["cache_dir"])
        digest = hashlib.sha256(arguments["key"].encode()).hexdigest()[:20]
        try:
            directory.mkdir(parents=True, exist_ok=True)
            fd = os.open(directory / f".{name}_{digest}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:  # no writable cache: nothing to share; the build falls back to the VM
            return compile_functions(*bound.args, **bound.kwargs)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                log.info("compiling %s: waiting for another process's build", name)
                built.append(time.perf_counter())
                fcntl.flock(fd, fcntl.LOCK_EX)
            result = compile_functions(*bound.args, **bound.kwargs)
            if built:
                log.info("compiled %s in %.1f s", name, time.perf_counter() - built[0])
            return result
        finally:
            os.close(fd)  # releases the lock

    return locked


@_one_build_at_a_time
def compile_functions(build: Callable[[], Sequence[ca.Function]], names: Sequence[str], key: str,
                      name: str, cache_dir: str | os.PathLike | None = None,
                      compiler: str | None = None,
                      flags: Sequence[str] = DEFAULT_FLAGS,
                      work_array: Sequence[str] = (),
                      quick_flags: Sequence[str] | None = QUICK_FLAGS) -> CompiledFunctions:
    """The C versions of the functions ``build()`` returns, from one shared library
    ``<name>_<hash>.so``.

    Parameters
    ----------
    build
        Returns the CasADi functions (with distinct ``names``; their dependencies are
        generated with them). Called only when the cache does not hold the library yet, or for
        the fallback: building the derivatives is the slow part of a first build. A
        :class:`ocp.vector_code.Batched` function is compiled to run several points at once
        (its map over them; ``key`` must then name the lanes and ``flags`` carry the vector
        flags).
    names
        The names of the functions ``build`` returns, in order.
    key
        Everything the generated code is made of (e.g. the C code of the functions whose
        derivatives ``build`` takes, and the constants it adds): its SHA-256, with the
        compiler, the flags, the CasADi version and the source of the calling module, names
        the library.
    name
        Prefix of the library file.
    cache_dir
        Overrides the cache directory (module docstring).
    compiler, flags
        The C compiler (default ``$CC`` or ``cc``) and its optimisation flags.
    work_array
        Names of functions whose intermediate values are generated into CasADi's work array
        instead of local variables (:func:`compile_in_pieces`).
    quick_flags
        The flags of the quick first build on a cache miss (module docstring): the library
        at ``flags`` is then built by a background process and loaded from the next call on.
        None (or ``$PGA_CASADI_QUICK_BUILD=0``) builds at ``flags`` at once.

    Returns
    -------
    CompiledFunctions
        With the functions of ``build()`` and ``path = None`` if the compiler is missing or
        fails (after a :class:`CompileWarning` naming the command).
    """
    start = time.perf_counter()
    compiler = compiler or default_compiler()
    source = _module_source(build.__module__)
    work_array = sorted(work_array)
    digest = hashlib.sha256("\0".join([key, source, compiler, *flags, ca.__version__,
                                       *(["work array", *work_array] if work_array else [])])
                            .encode())
    directory = cache_directory(cache_dir)
    library = directory / f"{name}_{digest.hexdigest()[:20]}.so"
    quick = library.with_name(f".{library.stem}.quick.so")
    if os.environ.get(ENV_QUICK, "1").strip().lower() in ("0", "no", "false", "off"):
        quick_flags = None
    if fcntl is None or (quick_flags is not None and tuple(quick_flags) == tuple(flags)):
        quick_flags = None  # (no background builds without fcntl's lock)
    if library.exists():
        return _loaded(names, library, flags, False, start)
    if quick_flags is not None and quick.exists():
        state = _background_state(library)
        if state == "idle":  # no build running and none failed: the last one was killed
            try:
                _start_background_build(list(build()), library, quick, compiler, flags, work_array)
                state = "running"
            except (CompilerError, OSError) as exc:
                log.warning("the %s build of %s could not be started: %s", " ".join(flags),
                            library.name, exc)
        if state == "failed":
            log.warning("the %s build of %s failed earlier (%s); loading its %s build", " ".join(flags),
                        library.name, _failed_file(library), " ".join(quick_flags))
        else:
            log.info("loading the %s build of %s: the %s build is running", " ".join(quick_flags),
                     library.name, " ".join(flags))
        return _loaded(names, quick, quick_flags, False, start)

    functions = list(build())
    generated = time.perf_counter() - start
    first_flags = tuple(quick_flags) if quick_flags is not None else tuple(flags)
    target = quick if quick_flags is not None else library
    print(f"compiling {library.name} into {directory} (once per robot and problem): "
          f"{len(functions)} functions, "
          f"{sum(f.n_instructions() for f in functions)} instructions, "
          f"{compiler} {' '.join(first_flags)}", file=sys.stderr, flush=True)
    codes = {}  # the C code of each piece, shared by the quick and the background build
    background = {}  # the background build's staging directory, or why it cannot be

    def prepare_background():
        """The background build's C files, written while the quick build's compilers run
        (the pieces in locals are the same C code in both)."""
        try:
            background["staging"] = _prepare_background_build(
                functions, library, quick, compiler, flags, work_array, codes)
        except (CompilerError, OSError) as exc:
            background["error"] = exc

    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=directory) as tmp:
            output = Path(tmp) / library.name
            # the quick build keeps every value in locals: at -O0 that compiles and runs faster
            pieces, wall = compile_in_pieces(
                functions, output, compiler, first_flags,
                work_array=() if quick_flags is not None else work_array, codes=codes,
                meanwhile=prepare_background if quick_flags is not None else None)
            os.replace(output, target)  # atomic: a concurrent build never sees half a file
        report = build_report(library, generated, pieces, wall, compiler, first_flags)
    except (CompilerError, OSError) as exc:
        if "staging" in background:
            shutil.rmtree(background["staging"], ignore_errors=True)
        warnings.warn(f"could not compile {name} to C ({exc}); using CasADi's virtual "
                      "machine instead (same results, slower)", CompileWarning, stacklevel=2)
        return CompiledFunctions(dict(zip(names, [f.mapped() if isinstance(f, Batched) else f
                                                  for f in functions])), None, False,
                                 time.perf_counter() - start)
    if quick_flags is not None:
        try:
            if "error" in background:
                raise background["error"]
            pid = _launch_background_build(background["staging"], library, flags)
            report += (f"; the {' '.join(flags)} build runs in the background"
                       f"{f' (process group {pid})' if pid else ''} and is loaded from the next build on")
        except (CompilerError, OSError) as exc:  # the quick library is in place: use it
            report += f"; the {' '.join(flags)} build could not be started ({exc})"
    print(report, file=sys.stderr, flush=True)
    return _loaded(names, target, first_flags, True, start, report)


def _loaded(names, library: Path, flags, compiled: bool, start: float, report: str = ""):
    functions = {fn: ca.external(fn, str(library)) for fn in names}
    return CompiledFunctions(functions, library, compiled, time.perf_counter() - start, report,
                             tuple(flags))


# --- the background build of the library at the full flags -----------------------------------

def _failed_file(library: Path) -> Path:
    """Where a failed background build of ``library`` left the compiler's output."""
    return library.with_name(f".{library.stem}.failed")


def _background_lock(library: Path) -> Path:
    return library.with_name(f".{library.stem}.background.lock")


def _background_state(library: Path) -> str:
    """"failed" (its failure file exists), "running" (a process holds its lock) or "idle"."""
    if _failed_file(library).exists():
        return "failed"
    if fcntl is None:  # pragma: no cover - Windows: no background builds
        return "failed"
    fd = os.open(_background_lock(library), os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return "running"
    finally:
        os.close(fd)
    return "idle"


def _start_background_build(functions: Sequence[ca.Function], library: Path, quick: Path,
                            compiler: str, flags: Sequence[str],
                            work_array: Sequence[str]) -> int | None:
    """Write the C files of ``library`` into a staging directory beside it and start
    :mod:`ocp.background_build` on them (:func:`_prepare_background_build`,
    :func:`_launch_background_build`). Returns its process group (None if another process's
    background build holds the lock)."""
    staging = _prepare_background_build(functions, library, quick, compiler, flags, work_array)
    return _launch_background_build(staging, library, flags)


def _prepare_background_build(functions: Sequence[ca.Function], library: Path, quick: Path,
                              compiler: str, flags: Sequence[str], work_array: Sequence[str],
                              codes: dict | None = None) -> Path:
    """The staging directory of the background build of ``library``: its C files, written
    (``codes``: the C code of pieces generated already, by name and layout), and its job.
    Left by a killed build, older staging directories are removed first."""
    if not sys.executable:  # an embedded interpreter: nothing to run the build with
        raise OSError("no Python executable (sys.executable) to run the background build")
    directory = library.parent
    for old in directory.glob(f".{library.stem}.build*"):  # left by a killed build
        shutil.rmtree(old, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{library.stem}.build", dir=directory))
    try:
        compiles, objects = [], []
        for _, c_file, obj in _pieces(functions, staging, work_array, codes):
            compiles.append(compiler_command([c_file], obj, (*flags, *OBJECT_FLAGS), compiler, ()))
            objects.append(obj)
        output = staging / library.name
        job = {"compiles": compiles,
               "link": compiler_command(objects, output, LIBRARY_FLAGS, compiler),
               "output": str(output), "library": str(library), "quick": str(quick),
               "failed": str(_failed_file(library)), "staging": str(staging)}
        (staging / "job.json").write_text(json.dumps(job, indent=1))
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return staging


def _launch_background_build(staging: Path, library: Path, flags: Sequence[str]) -> int | None:
    """Start :mod:`ocp.background_build` on the job in ``staging``, detached (its own
    session, so that the end of this process or a Ctrl-C does not stop it), holding the
    background lock; ``flags``: the job's compiler flags, for the log. Returns its process
    group (None, and ``staging`` removed, if another process's background build holds the
    lock)."""
    fd = os.open(_background_lock(library), os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        script = Path(background_build.__file__)  # run as a script, not imported there
        process = subprocess.Popen([sys.executable, "-I", str(script), str(staging / "job.json")],
                                   pass_fds=(fd,), stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        process.wait()  # it returns as soon as it has forked the build (ocp.background_build)
    except BlockingIOError:  # one is running already (the quick library was removed meanwhile)
        shutil.rmtree(staging, ignore_errors=True)
        return None
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        os.close(fd)  # the child keeps the lock until it ends
    log.info("building %s at %s in the background (process group %d)", library.name,
             " ".join(flags), process.pid)
    return process.pid


# --- the compile step: what is generated and how it is compiled -------------------------------

def compile_in_pieces(functions: Sequence[ca.Function], output: Path, compiler: str,
                      flags: Sequence[str] = DEFAULT_FLAGS, workers: int | None = None,
                      work_array: Sequence[str] = (), codes: dict | None = None,
                      meanwhile: Callable[[], None] | None = None,
                      ) -> tuple[list[tuple[str, int, float]], float]:
    """Compile ``functions`` into the shared library ``output``: one C file per function
    (each with its own dependencies), compiled to objects by parallel compiler processes,
    largest first, then linked.

    The derivatives of a planner are a few long straight-line functions (the Panda's
    Lagrangian Hessian has 1e5 instructions, its Jacobian half that): the compiler's time
    grows with the size of each, so one process per function takes the wall time of the
    largest instead of the sum. Most of that time is register allocation over CasADi's local
    variables; for the functions named in ``work_array`` CasADi writes its intermediate
    values to the work array instead (its ``avoid_stack`` option), which the compiler
    handles as memory. Which way compiles faster depends on the function and the flags, and
    is measured (at -O1 the Panda's Jacobian takes 1.8x less compiler time in the work array,
    its Hessian 2.5x more; at -Og both compile fastest in locals:
    ``benchmarks/results/cold_start.md``).

    Parameters
    ----------
    functions
        The CasADi functions (distinct names).
    output
        The library to write; the C files and objects go next to it.
    compiler, flags
        The C compiler command and its optimisation flags.
    workers
        Parallel compiler processes (default: the number of CPUs, at most one per function).
    work_array
        Names of the functions generated with their intermediate values in the work array.
    codes
        The C code of the pieces by ``(name, in the work array)``: used where present, filled
        in with what is generated here.
    meanwhile
        Called once all pieces but the largest have compiled, while the largest compiles on
        (the quick build writes the background build's C files then).

    Returns
    -------
    (pieces, wall)
        ``(name, instructions, seconds)`` per function in the order compiled, and the wall
        time of compiling and linking [s].

    Raises
    ------
    CompilerError
        If a compile or the link fails (with the command).
    """
    start = time.perf_counter()

    def compile_one(f, c_file, obj):
        _, seconds = compile_c([c_file], obj, flags=(*flags, *OBJECT_FLAGS), compiler=compiler,
                               libraries=())
        return f.name(), f.n_instructions(), seconds

    jobs, objects = [], []
    workers = max(1, min(len(functions), workers or os.cpu_count() or 1))
    with ThreadPoolExecutor(workers) as pool:  # each thread waits on one compiler process
        for f, c_file, obj in _pieces(functions, output.parent, work_array, codes):
            jobs.append(pool.submit(compile_one, f, c_file, obj))  # while the next C is written
            objects.append(obj)
        if meanwhile is not None:
            for job in jobs[1:]:  # the largest piece compiles longest: the others leave a core
                job.result()
            meanwhile()
        pieces = [job.result() for job in jobs]
    compile_c(objects, output, flags=LIBRARY_FLAGS, compiler=compiler)
    return pieces, time.perf_counter() - start


def _pieces(functions: Sequence[ca.Function], directory: Path, work_array: Sequence[str],
            codes: dict | None = None):
    """The pieces of a library, largest first: ``(f, C file, object)``, each C file written
    into ``directory`` before it is yielded (:func:`compile_in_pieces`, the background
    build). ``codes``: the C code by ``(name, in the work array)``, taken from there where
    generated already and added to it otherwise (the quick and the full build share it)."""
    codes = {} if codes is None else codes
    for f in sorted(functions, key=lambda f: -f.n_instructions()):
        c_file, obj = directory / f"{f.name()}.c", directory / f"{f.name()}.o"
        layout = (f.name(), f.name() in work_array)
        if layout not in codes:
            codes[layout] = _c_code(f, layout[1])
        c_file.write_text(codes[layout])
        yield f, c_file, obj


def _c_code(f: ca.Function, work_array: bool) -> str:
    """The C file of one piece: ``f`` and its dependencies, its values in locals or, with
    ``work_array``, in CasADi's work array."""
    if isinstance(f, Batched):
        return f.c_code(work_array)
    generator = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False, "avoid_stack": work_array})
    generator.add(f)
    return generator.dump()


def build_report(library: Path, generated: float, pieces: Sequence[tuple[str, int, float]],
                 wall: float, compiler: str, flags: Sequence[str]) -> str:
    """One line: the library compiled, the time generating the functions took, and per
    function its instructions and compile seconds.

    Parameters
    ----------
    library
        The shared library built.
    generated
        Seconds spent building the functions (their derivatives) before the compile.
    pieces, wall
        What :func:`compile_in_pieces` returns.
    compiler, flags
        The compiler command and its optimisation flags.

    Returns
    -------
    str
        ``"compiled <library> in <wall> s (...)"``.
    """
    parts = ", ".join(f"{name} ({instructions} instructions) {seconds:.1f} s"
                      for name, instructions, seconds in pieces)
    return (f"compiled {library.name} in {wall:.1f} s ({compiler} {' '.join(flags)}, "
            f"{len(pieces)} pieces in parallel: {parts}); generating the functions took "
            f"{generated:.1f} s")
