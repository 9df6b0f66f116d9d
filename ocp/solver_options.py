"""Solver options checked by the solver plugin itself, before a long build or a cluster run.

CasADi checks its own options (``print_time``, ``expand``, ...) when an ``nlpsol`` is built,
IPOPT checks its ``ipopt.*`` options when CasADi hands them over (also at construction), and
fatrop reads its ``fatrop.*`` options only when it solves. :func:`check_solver_options`
therefore builds a one-variable NLP, ``min x^2 s.t. -1 <= x <= 1``, with the options and
solves it once (milliseconds; the plugins' console output is silenced). Whatever the plugin
refuses is a :class:`SolverOptionError` naming the solver and the option: when the plugin's
message does not name it (a type mismatch), each option is tried alone to find it.
"""

from __future__ import annotations

import os
import re
import sys
import threading
from collections.abc import Mapping

import casadi as ca

__all__ = ["check_solver_options", "SolverOptionError"]

# IPOPT return statuses that mean "an option is wrong", not "this NLP is hard"
_INVALID_STATUS = ("Invalid_Option",)
_REDIRECT = threading.Lock()
_TYPES = {"int": "an integer", "double": "a number", "string": "a string", "bool": "a boolean",
          "int_vector": "a list of integers", "double_vector": "a list of numbers",
          "dict": "a table (dict)"}  # the file descriptors 1 and 2 are per process


class SolverOptionError(ValueError):
    """An option that the solver plugin refuses; ``solver``, ``key`` (None when only the
    combination is refused) and ``value`` name it."""

    def __init__(self, solver: str, key: str | None, value, message: str):
        self.solver, self.key, self.value = solver, key, value
        where = f"option {key!r} = {value!r}" if key is not None else "the options together"
        super().__init__(f"{solver}: {where}: {message}")


class _Silenced:
    """Point file descriptors 1 and 2 to /dev/null (the plugins print from C)."""

    def __enter__(self):
        _REDIRECT.acquire()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (AttributeError, ValueError):  # pragma: no cover - closed streams
                pass
        self._saved = [os.dup(1), os.dup(2)]
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)
        return self

    def __exit__(self, *exc):
        for fd, saved in zip((1, 2), self._saved):
            os.dup2(saved, fd)
            os.close(saved)
        _REDIRECT.release()
        return False


def _message(exc: Exception) -> str:
    """The plugin's own words: the last line of CasADi's error chain, without its file path."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    useful = [re.sub(r"^\.\.\./\S+:\d+:\s*", "", ln) for ln in lines]
    useful = [ln for ln in useful if not ln.startswith(("Error calling", "Error in Function"))]
    if not useful:
        return " ".join(lines)
    # CasADi's "Unknown option" message continues with suggestions: keep the first of them
    first = useful[0]
    if first.startswith("Unknown option"):
        names = re.findall(r'> "([^"]+)"', str(exc))
        return f"{first} (did you mean {names[0]!r}?)" if names else first
    text = " ".join(useful[-2:]) if "type mismatch" in useful[-1] else useful[-1]
    m = re.search(r'Assertion "is_(\w+)\(\)" failed', text)
    if m:
        return f"type mismatch: the solver expects {_TYPES.get(m.group(1), m.group(1))}"
    return text


def _try(solver: str, options: dict) -> str | None:
    """None if the plugin accepts ``options`` on the one-variable NLP, else its message."""
    x = ca.SX.sym("x")
    nlp = {"x": x, "f": x**2, "g": x}
    opts = dict(options)
    if solver == "fatrop":
        # fatrop's structure detection needs to know which rows are equalities
        opts.setdefault("structure_detection", "none")
    with _Silenced():
        try:
            function = ca.nlpsol("check_solver_options", solver, nlp, opts)
            function(x0=0.5, lbg=-1, ubg=1)
        except RuntimeError as exc:
            return _message(exc)
    status = str(function.stats().get("return_status", ""))
    if any(s in status for s in _INVALID_STATUS):
        return f"the solver returned {status}"
    return None


def _unknown_key(solver: str, message: str, options: Mapping) -> str | None:
    """The key an 'unknown option' message names, as spelled in ``options``."""
    patterns = (r"No such IPOPT option: (\S+)", r"Fatrop option not supported: (\S+)",
                r"Unknown option: (\S+)")
    for pattern in patterns:
        m = re.search(pattern, message)
        if m:
            name = m.group(1).strip("'\".,")
            for key in options:
                if key == name or key.split(".", 1)[-1] == name:
                    return key
    return None


def check_solver_options(solver: str, options: Mapping) -> None:
    """Raise :class:`SolverOptionError` if ``casadi.nlpsol(solver)`` refuses ``options``.

    The solver plugin is asked (module docstring): an unknown key (``"ipopt.max_itr"``,
    ``"fatrop.max_itr"``, a CasADi option), a value of the wrong type or an invalid setting
    (``"ipopt.mu_strategy" = "bogus"``) is refused, with the key and value named. Takes a
    few milliseconds.

    Parameters
    ----------
    solver : str
        The ``nlpsol`` plugin, e.g. ``"ipopt"`` or ``"fatrop"``.
    options : Mapping
        The options exactly as they would be passed to ``casadi.nlpsol``.

    Raises
    ------
    SolverOptionError
        A ``ValueError`` naming the solver, the offending key and its value.
    """
    if not isinstance(solver, str) or not ca.has_nlpsol(solver):
        raise SolverOptionError(str(solver), None, None, "no such nlpsol plugin in this CasADi")
    if not isinstance(options, Mapping):
        raise SolverOptionError(solver, None, options,
                                f"options must be a mapping, got {type(options).__name__}")
    options = dict(options)
    for key in options:
        if not isinstance(key, str):
            raise SolverOptionError(solver, key, options[key], "option names are strings")
    message = _try(solver, options)
    if message is None:
        return
    key = _unknown_key(solver, message, options)
    if key is None:  # not named by the plugin: the first option refused on its own
        for candidate in options:
            alone = _try(solver, {candidate: options[candidate]})
            if alone is not None:
                key, message = candidate, alone
                break
    raise SolverOptionError(solver, key, options.get(key), message)
