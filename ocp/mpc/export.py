"""C export of the tracking MPC: one self-contained C99 file, and its ctypes loader.

The conversion, the QP data, the update, the inner-loop torque, the fallback and the residual
are CasADi Functions; one generated C file holds them with the dual active-set QP solver
(``c/dualqp.c``) and a small hand-written driver (``c/driver.c``) that checks the inputs, calls
them in order and falls back to a safe torque. No heap, no mutable global state (all work
memory is in the caller's ``<name>_memory``), linked only with libm.
"""

from __future__ import annotations

import ctypes
import os
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from pga_casadi.codegen import LIBRARY_FLAGS, compile_c, renamed, silence_unused_parameters
from pga_casadi.parameters import check_physical
from pga_casadi.payload import Payload

from .dualqp import CFLAGS
from .formulation import TrackingMPC
from .status import MPCStatus

C_SOURCES = Path(__file__).with_name("c")
#: ``double (*clock)(void*)`` of ``<name>_set_clock``
CLOCK = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p)


def _c_array(values) -> str:
    def one(v: float) -> str:
        if np.isposinf(v):
            return "INFINITY"
        if np.isneginf(v):
            return "-INFINITY"
        return repr(float(v))
    return ", ".join(one(v) for v in np.asarray(values, dtype=float).reshape(-1))




def _payload_template(text: str, payload_input: bool) -> str:
    """The C templates' payload parts: a line starting with ``@IF_PAYLOAD@`` is kept (without
    the marker) only with ``payload_input``; a line ending in ``@PAYLOAD_ARG<k>@`` is followed,
    with the same indentation, by ``m->arg[k] = m->payload;`` (the payload as argument k of the
    generated function called next) only with ``payload_input``. Without it the C is that of
    a controller without payload, byte for byte."""
    if payload_input:
        text = re.sub(r"^@IF_PAYLOAD@", "", text, flags=re.M)
        return re.sub(r"^([ \t]*)(.*)@PAYLOAD_ARG(\d+)@$", r"\1\2\n\1m->arg[\3] = m->payload;",
                      text, flags=re.M)
    text = re.sub(r"^@IF_PAYLOAD@.*\n", "", text, flags=re.M)
    return re.sub(r"@PAYLOAD_ARG\d+@$", "", text, flags=re.M)


def dualqp_work_sizes(n_var: int, n_con: int) -> tuple[int, int]:
    """Work memory the C QP solver ``ocp/mpc/c/dualqp.c`` needs for a QP of the given size.

    The sizes of its ``dualqp_work_size`` and ``dualqp_iwork_size``; the exported ``init``
    checks that they agree.

    Parameters
    ----------
    n_var : int
        Number of QP variables.
    n_con : int
        Number of QP rows (two-sided constraints).

    Returns
    -------
    n_double : int
        Doubles of work memory, ``2 n_var^2 + 5 n_var + 2 + 3 n_con``.
    n_int : int
        Ints of work memory, ``n_var + 1 + n_con``.
    """
    return 2 * n_var**2 + 5 * n_var + 2 + 3 * n_con, n_var + 1 + n_con


@dataclass(frozen=True)
class MPCExport:
    """What :func:`export_mpc` wrote.

    Parameters
    ----------
    name : str
        The prefix of the files and of every C symbol.
    directory : pathlib.Path
        The output directory.
    source, header : pathlib.Path
        ``<name>.c`` and ``<name>.h``.
    codegen_seconds : float
        Time to generate the C [s].
    """

    name: str
    directory: Path
    source: Path
    header: Path
    codegen_seconds: float


def export_mpc(mpc: TrackingMPC, directory: str | os.PathLike, name: str = "mpc") -> MPCExport:
    """Write the controller as ``<directory>/<name>.c`` and ``<name>.h``: plain C99, no heap.

    The code is linked only with libm; the header documents the API (``<name>_init``,
    ``<name>_step``, ``<name>_torque``, ``<name>_estimate_state``, ``<name>_dimensions``,
    ``<name>_status``, ``<name>_qp_iterations``, and with ``MPCOptions(payload_input=True)``
    ``<name>_set_payload``: the payload's 10 inertial parameters, kept in the memory and passed
    to every generated function with the dynamics).
    The C file holds the generated CasADi Functions (state estimator, state conversion,
    condensed QP data, update, torque, fallback; the inverse dynamics they need is inlined in
    them), the
    dual active-set QP solver ``ocp/mpc/c/dualqp.c`` with the constant inverse Hessian factor,
    and the driver ``ocp/mpc/c/driver.c``. All work memory is in the fixed-size
    ``<name>_memory``.

    Parameters
    ----------
    mpc : TrackingMPC
        The controller to export.
    directory : str or os.PathLike
        Output directory (created if missing); existing files of the same names are
        overwritten.
    name : str
        Prefix of the files and of every C symbol; a C identifier.

    Returns
    -------
    MPCExport
        The two files (``source``, ``header``) and the time it took.

    Raises
    ------
    TypeError
        If ``mpc`` is not a :class:`TrackingMPC`.
    ValueError
        If ``name`` is not an ASCII C identifier.
    """
    if not isinstance(mpc, TrackingMPC):
        raise TypeError(f"mpc must be an ocp.mpc.TrackingMPC, got {type(mpc).__name__}")
    if not (name.isidentifier() and name.isascii()):
        raise ValueError(f"name must be a C identifier, got {name!r}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    functions = [renamed(f, f"{name}_{f.name()}") for f in
                 (mpc.flat_state, mpc.qp_data, mpc.update, mpc.fallback, mpc.torque,
                  *mpc.estimator.functions)]
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    code = cg.dump()
    sizes = {k: max(getattr(f, k)() for f in functions)
             for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    at = mpc.qp_data.sparsity_out("at")
    qp_w, qp_iw = dualqp_work_sizes(mpc.n_var, mpc.n_con)
    subs = {
        "@NAME@": name, "@UNAME@": name.upper(), "@GUARD@": f"{name.upper()}_H",
        "@ROBOT@": mpc.robot.name, "@NJ@": str(mpc.n), "@NH@": str(mpc.horizon),
        "@DT@": repr(float(mpc.dt)), "@NVAR@": str(mpc.n_var), "@NCON@": str(mpc.n_con),
        "@NNZA@": str(at.nnz()),
        "@SZARG@": str(sizes["sz_arg"]), "@SZRES@": str(sizes["sz_res"]),
        "@SZIW@": str(max(sizes["sz_iw"], 1)), "@SZW@": str(max(sizes["sz_w"], 1)),
        "@QPSZW@": str(qp_w), "@QPSZIW@": str(qp_iw),
        "@QPMAXITER@": str(int(mpc.options.qp_max_iter)),
        "@QPTOL@": repr(float(mpc.options.qp_tol)),
        "@J0@": _c_array(mpc.hessian_inverse_factor.T),  # column-major
        "@ATCOLIND@": ", ".join(map(str, at.colind())),
        "@ATROW@": ", ".join(map(str, at.row())),
        "@ROWSLACK@": ", ".join(map(str, mpc.row_slack.tolist())),
        "@ROWSHIFT@": ", ".join(map(str, mpc.row_shift.tolist())),
        "@QPWARM@": str(int(bool(mpc.options.qp_warm_start))),
        "@STEPTIMEBUDGET@": ("INFINITY" if mpc.options.step_budget_seconds is None
                             else repr(float(mpc.options.step_budget_seconds))),
        "@ENVLIMIT@": _c_array(mpc.options.envelope_limit or (0.0, 0.0)),
        "@ENVALPHA@": repr(min(1.0, mpc.inner_period / mpc.options.envelope_time_constant)),
        "@QLO@": _c_array(mpc.q_lower), "@QHI@": _c_array(mpc.q_upper),
        "@UMAX@": _c_array(mpc.u_max), "@HIN@": repr(float(mpc.inner_period)),
        "@NSUB@": str(mpc.substeps), "@DELAY@": str(mpc.delay),
        "@PAYLOADFRAME@": (f'the frame "{mpc.payload_frame}"' if mpc.payload_frame else
                           f"the body frame of the last link (joint {mpc.robot.joint_names[-1]})"),
    }

    def fill(text: str) -> str:
        text = _payload_template(text, mpc.payload_input)
        for key, value in subs.items():
            text = text.replace(key, value)
        return text

    header = fill((C_SOURCES / "mpc.h.in").read_text())
    driver = fill((C_SOURCES / "driver.c").read_text())
    source = (
        f"/* {name}.c: embedded tracking MPC generated by ocp.mpc.export_mpc (pga-casadi).\n"
        f" * CasADi {ca.__version__} generated functions followed by the driver; see {name}.h. */\n"
        f'#include "{name}.h"\n'
        f"#define CODEGEN_PREFIX {name}_\n"
        f"{silence_unused_parameters(code)}\n"
        "#define DUALQP_API static\n"
        f"{(C_SOURCES / 'dualqp.c').read_text()}\n{driver}"
    )
    c_path, h_path = directory / f"{name}.c", directory / f"{name}.h"
    c_path.write_text(source)
    h_path.write_text(header)
    return MPCExport(name, directory, c_path, h_path, time.perf_counter() - t0)


def compile_mpc(c_path: str | os.PathLike, output: str | os.PathLike | None = None,
                compiler: str | None = None, extra_flags: Sequence[str] = ()) -> Path:
    """Compile an exported controller into a shared library.

    The command is ``cc -std=c99 -Wall -Wextra -Werror -O2 [extra_flags] -fPIC -shared -o
    output c_path -lm`` (:func:`pga_casadi.codegen.compile_c`).

    Parameters
    ----------
    c_path : str or os.PathLike
        The C file written by :func:`export_mpc` (its header next to it).
    output : str or os.PathLike, optional
        The library to write; default the C file's name with ``.so``.
    compiler : str, optional
        The compiler command (may carry flags, e.g. ``"gcc -m64"``); default ``$CC``, else
        ``cc``.
    extra_flags : sequence of str
        Flags added after the warning and optimisation flags (e.g. ``("-march=native",)``).

    Returns
    -------
    pathlib.Path
        The shared library.

    Raises
    ------
    pga_casadi.codegen.CompilerError
        With the command and the compiler's output if the compiler is missing or fails.
    """
    c_path = Path(c_path)
    output = Path(output) if output is not None else c_path.with_suffix(".so")
    compile_c([c_path], output, flags=(*CFLAGS, *extra_flags, *LIBRARY_FLAGS), compiler=compiler)
    return output


class CompiledMPC:
    """The exported C controller loaded with ``ctypes``: the contract of :class:`MPCController`.

    ``step(measurement, q_ref) -> (u, status)`` and ``torque(measurement, t) -> u`` as
    :meth:`MPCController.step` and :meth:`MPCController.torque`, on the C code; the
    controller's memory (``<name>_memory``, ``memory_bytes`` bytes) is a buffer owned by this
    object and initialised on construction (:meth:`reset`). The sizes (joints ``n``,
    ``horizon``, calls per sample ``substeps``, input ``delay``) are read from the library
    (``<name>_dimensions``), the sample time ``dt`` (``<name>_sample_time``). :meth:`build`
    exports, compiles and loads in one call.

    Parameters
    ----------
    library : str or os.PathLike
        The shared library (:func:`compile_mpc`).
    name : str
        The prefix it was exported with (:func:`export_mpc`).

    Raises
    ------
    OSError
        If the library cannot be loaded.
    AttributeError
        If it lacks a ``<name>_...`` symbol (another ``name``).
    RuntimeError
        If ``<name>_init`` fails (:meth:`reset`).
    """

    def __init__(self, library: str | os.PathLike, name: str):
        self.lib = ctypes.CDLL(str(library))
        self.name = name
        dbl, cint = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
        dims = getattr(self.lib, f"{name}_dimensions")
        dims.argtypes = [cint]
        dims.restype = None
        out = (ctypes.c_int * 4)()
        dims(out)
        self.n, self.horizon, self.substeps, self.delay = (int(v) for v in out)
        sample_time = getattr(self.lib, f"{name}_sample_time")
        sample_time.restype = ctypes.c_double
        self.dt = float(sample_time())
        self._step = getattr(self.lib, f"{name}_step")
        self._step.argtypes = [ctypes.c_void_p, dbl, dbl, dbl]
        self._step.restype = ctypes.c_int
        self._torque = getattr(self.lib, f"{name}_torque")
        self._torque.argtypes = [ctypes.c_void_p, dbl, ctypes.c_double, dbl]
        self._torque.restype = None
        self._iters = getattr(self.lib, f"{name}_qp_iterations")
        self._iters.argtypes = [ctypes.c_void_p]
        self._iters.restype = ctypes.c_int
        self._qp_flag = getattr(self.lib, f"{name}_qp_flag")
        self._qp_flag.argtypes = [ctypes.c_void_p]
        self._qp_flag.restype = ctypes.c_int
        self._set_clock = getattr(self.lib, f"{name}_set_clock")
        self._set_clock.argtypes = [ctypes.c_void_p, CLOCK, ctypes.c_void_p]
        self._set_clock.restype = None
        self._clock = CLOCK()  # NULL: no time budget
        size_fn = getattr(self.lib, f"{name}_memory_size")
        size_fn.restype = ctypes.c_ulong
        self.memory_bytes = int(size_fn())
        self._mem = ctypes.create_string_buffer(self.memory_bytes)
        self._init = getattr(self.lib, f"{name}_init")
        self._init.argtypes = [ctypes.c_void_p]
        self._init.restype = ctypes.c_int
        # exported with MPCOptions(payload_input=True): the library has <name>_set_payload
        self.payload_input = hasattr(self.lib, f"{name}_set_payload")
        if self.payload_input:
            self._set_payload = getattr(self.lib, f"{name}_set_payload")
            self._set_payload.argtypes = [ctypes.c_void_p, dbl]
            self._set_payload.restype = ctypes.c_int
        self.reset()

    @classmethod
    def build(cls, mpc: TrackingMPC, directory: str | os.PathLike | None = None,
              name: str = "mpc") -> CompiledMPC:
        """Export ``mpc``, compile it and load it.

        Parameters
        ----------
        mpc : TrackingMPC
            The controller to export (:func:`export_mpc`).
        directory : str or os.PathLike, optional
            Where the C files and the library go; default a new temporary directory (not
            removed).
        name : str
            Prefix of the files and C symbols.

        Returns
        -------
        CompiledMPC
            The loaded controller, initialised.

        Raises
        ------
        pga_casadi.codegen.CompilerError
            If the compiler is missing or fails.
        """
        if directory is None:
            directory = tempfile.mkdtemp(prefix="mpc_")
        directory = Path(directory)
        return cls(compile_mpc(export_mpc(mpc, directory, name).source), name)

    def reset(self) -> None:
        """Initialise the controller's memory (``<name>_init``).

        Raises
        ------
        RuntimeError
            if ``<name>_init`` fails (its work memory is smaller than the QP solver needs).
        """
        flag = self._init(self._mem)
        if flag != 0:
            raise RuntimeError(f"{self.name}_init failed with {flag}: the controller's QP work "
                               "memory is smaller than dualqp needs (library and export disagree)")
        self._set_clock(self._mem, self._clock, None)  # init cleared it
        self.qp_iterations = 0
        self.qp_flag = 0

    def set_clock(self, clock: Callable[[], float] | None) -> None:
        """The clock of the step's time budget (``MPCOptions.step_budget_seconds``),
        ``<name>_set_clock``.

        Parameters
        ----------
        clock : callable or None
            ``clock() -> float``, seconds on a monotonic time base (e.g.
            ``time.perf_counter``), called by the C solver before every QP iteration; None
            removes it (no time budget). It stays set across :meth:`reset`.
        """
        self._clock = CLOCK(lambda _: float(clock())) if clock is not None else CLOCK()
        self._set_clock(self._mem, self._clock, None)

    def set_payload(self, payload) -> None:
        """The payload the C model uses from the next call on (``<name>_set_payload``), as
        :meth:`MPCController.set_payload`; :meth:`reset` sets it back to 0.

        Parameters
        ----------
        payload : pga_casadi.Payload or (10,) array_like
            The payload, on the ``MPCOptions.payload_frame`` the library was exported with, or
            its inertial parameters there [kg, kg m, kg m^2 about the frame origin]
            (:meth:`pga_casadi.Payload.parameters`).

        Raises
        ------
        ValueError
            If the library was exported without ``payload_input``, or ``payload`` is not 10
            finite numbers of a physical body (:func:`pga_casadi.parameters.check_physical`,
            checked here: the C setter checks only finiteness and the mass's sign).
        """
        if not self.payload_input:
            raise ValueError(f"{self.name} was exported without a payload input: build the MPC "
                             "with MPCOptions(payload_input=True)")
        if isinstance(payload, Payload):  # its frame must be the one the library was made for
            payload = payload.parameters()
        pi = np.ascontiguousarray(check_physical(payload, "payload"), dtype=float)
        flag = self._set_payload(self._mem, pi.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        if flag != 0:
            raise ValueError(f"{self.name}_set_payload rejected the payload {pi} (flag {flag})")

    @property
    def estimate(self) -> np.ndarray:
        """The last state estimate predicted over the input delay, as
        :attr:`MPCController.estimate`.

        Returns
        -------
        (7n,) array
            ``(q, dq, theta, dtheta, d_l, d_m, kappa)``; NaN before the first finite
            measurement.
        """
        return self._read_array("estimate_state", 7 * self.n)

    @property
    def monitor(self) -> np.ndarray:
        """The innovation monitor, as :attr:`MPCController.monitor` (``<name>_innovation_monitor``).

        Returns
        -------
        (2n,) array
            Per joint the moving mean of the link encoder's, then the motor encoder's, squared
            innovation over its predicted variance.
        """
        return self._read_array("innovation_monitor", 2 * self.n)

    def _read_array(self, function: str, size: int) -> np.ndarray:
        """The ``size`` values that ``<name>_<function>(mem, out)`` writes."""
        out = np.zeros(size)
        f = getattr(self.lib, f"{self.name}_{function}")
        f.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)]
        f.restype = None
        f(self._mem, out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        return out

    def _measurement(self, measurement) -> np.ndarray:
        y = np.ascontiguousarray(measurement, dtype=float).reshape(-1)
        if y.shape != (2 * self.n,):
            raise ValueError(f"measurement must have 2n = {2 * self.n} entries [q, theta], "
                             f"got {y.shape}")
        return y

    def torque(self, measurement, t: float) -> np.ndarray:
        """The C inner-loop torque ``t`` seconds after the last :meth:`step`.

        The same estimator period, torque and fallbacks as :meth:`MPCController.torque`,
        computed by ``<name>_torque``.

        Parameters
        ----------
        measurement : (2n,) array_like
            The encoders ``[q, theta]`` [rad].
        t : float
            Time since the last :meth:`step` [s], a whole number of inner periods in (0, dt).

        Returns
        -------
        (n,) array
            Motor torque [Nm], within ``|u| <= u_max``.

        Raises
        ------
        ValueError
            If ``measurement`` has not 2n entries.
        """
        y = self._measurement(measurement)
        u = np.zeros(self.n)
        dbl = ctypes.POINTER(ctypes.c_double)
        self._torque(self._mem, y.ctypes.data_as(dbl), float(t), u.ctypes.data_as(dbl))
        return u

    def step(self, measurement, q_ref):
        """One C control step (``<name>_step``), as :meth:`MPCController.step`.

        Parameters
        ----------
        measurement : (2n,) array_like
            The encoders ``[q, theta]`` [rad].
        q_ref : (horizon + 1, n) array
            The reference window [rad] at the times the torque acts, ``t + delay h``, ...

        Returns
        -------
        u : (n,) array
            Motor torque [Nm], finite and within ``|u| <= u_max``.
        status : MPCStatus
            What the step did; ``qp_iterations`` holds the C solver's iteration count and
            ``qp_flag`` its return flag (0 optimal, 2 iteration budget, 4 time budget, ...).

        Raises
        ------
        ValueError
            If ``measurement`` has not 2n entries or ``q_ref`` has not the shape
            (horizon + 1, n).
        """
        y = self._measurement(measurement)
        r = np.ascontiguousarray(q_ref, dtype=float)
        if r.shape != (self.horizon + 1, self.n):
            raise ValueError(f"q_ref must have shape ({self.horizon + 1}, {self.n}), got {r.shape}")
        u = np.zeros(self.n)
        dbl = ctypes.POINTER(ctypes.c_double)
        status = self._step(self._mem, y.ctypes.data_as(dbl), r.ctypes.data_as(dbl),
                            u.ctypes.data_as(dbl))
        self.qp_iterations = int(self._iters(self._mem))
        self.qp_flag = int(self._qp_flag(self._mem))
        return u, MPCStatus(status)
