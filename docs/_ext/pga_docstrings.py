"""The public API of pga_casadi and ocp, and a check that each of its names has a NumPy docstring.

The public names are those of ``__all__`` of the packages in :data:`PACKAGES`; a module listed in
an ``__all__`` contributes its own public functions and classes (defined in it, no leading
underscore), and a class its public methods and properties. :func:`problems` lists, for each
such object, what its docstring lacks:

* a docstring at all (a dataclass's generated ``Name(field, ...)`` counts as none);
* Google-style section headers (``Args:``, ``Returns:``), the other style;
* a ``Parameters`` section (NumPy underlined header) naming every parameter of the signature
  (a class: of its constructor), when it has any;
* no name in ``Parameters`` that is not a parameter (prose at the entries' indentation, such
  as ``Solving: ...``, is rendered as parameters named after its words);
* a ``Returns`` (or ``Yields``) section, when the function's body returns a value.

The documentation build (``docs/conf.py``) turns each problem into a warning, so
``python -m sphinx -W`` fails on it; ``python docs/_ext/pga_docstrings.py`` prints them.
"""

from __future__ import annotations

import ast
import dataclasses
import enum
import importlib
import inspect
import re
import sys
import textwrap
from pathlib import Path

PACKAGES = ("pga_casadi", "ocp", "ocp.mpc")

_GOOGLE = re.compile(r"^\s*(Args|Arguments|Returns|Raises|Yields|Attributes|Parameters):\s*$", re.M)


def _section(doc: str, title: str) -> str | None:
    """The body of the NumPy section ``title`` of ``doc`` (None if absent)."""
    m = re.search(rf"^[ \t]*{title}[ \t]*\n[ \t]*-{{3,}}[ \t]*\n", doc, re.M)
    if not m:
        return None
    rest = doc[m.end():]
    nxt = re.search(r"^[ \t]*\S[^\n]*\n[ \t]*-{3,}[ \t]*$", rest, re.M)
    return rest[: nxt.start()] if nxt else rest


def _documented_names(body: str) -> set[str]:
    """Parameter names of a NumPy section body: ``name : type`` / ``a, b : type`` / ``name``."""
    names: set[str] = set()
    for line in body.splitlines():
        if not line.strip() or line[: len(line) - len(line.lstrip())] != body_indent(body):
            continue
        head = line.split(" : ")[0].strip().rstrip(":")
        for part in head.split(","):
            names.add(part.strip().lstrip("*"))
    return names


def body_indent(body: str) -> str:
    """The indentation of the first non-blank line of ``body`` (that of the entries)."""
    for line in body.splitlines():
        if line.strip():
            return line[: len(line) - len(line.lstrip())]
    return ""


def _parameters(func) -> list[str]:
    """Names of the parameters of ``func`` a docstring must describe (not self, cls)."""
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]


def _returns_value(func) -> bool:
    """True if ``func``'s own body has a ``return <value>`` (nested functions aside)."""
    try:
        source = textwrap.dedent(inspect.getsource(func))
        tree = ast.parse(source)
    except (OSError, TypeError, SyntaxError):
        return False
    fdef = tree.body[0]
    if not isinstance(fdef, (ast.FunctionDef, ast.AsyncFunctionDef)):
        return False

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            if isinstance(child, ast.Return) and child.value is not None:
                if not (isinstance(child.value, ast.Constant) and child.value.value is None):
                    return True
            if isinstance(child, (ast.Yield, ast.YieldFrom)):
                return True
            if walk(child):
                return True
        return False

    return walk(fdef)


def _own_doc(obj) -> str:
    """The docstring written for ``obj`` itself ('' if none, or a dataclass's generated one)."""
    doc = obj.__doc__ if not isinstance(obj, property) else obj.fget.__doc__
    if not doc or not doc.strip():
        return ""
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj) and doc.startswith(obj.__name__ + "("):
        return ""
    return inspect.cleandoc(doc)


def _check_extra(name: str, documented: set[str], params: list[str], out: list[tuple[str, str]]) -> None:
    """Flag names the 'Parameters' section describes that are not parameters: a paragraph of
    prose at the entries' indentation (``Solving: ...``) is read as parameters by the renderer."""
    extra = sorted(d for d in documented if d and d not in params)
    if extra:
        shown = ", ".join(repr(d if len(d) <= 30 else d[:27] + "...") for d in extra)
        out.append((name, f"'Parameters' describes names that are not parameters: {shown}"))


def _check_function(name: str, func, doc: str, out: list[tuple[str, str]]) -> None:
    if not doc:
        out.append((name, "no docstring"))
        return
    if _GOOGLE.search(doc):
        out.append((name, "Google-style section header (use NumPy: 'Parameters' underlined with '---')"))
    params = _parameters(func)
    if params:
        body = _section(doc, "Parameters")
        if body is None:
            out.append((name, f"no 'Parameters' section (parameters: {', '.join(params)})"))
        else:
            documented = _documented_names(body)
            missing = [p for p in params if p not in documented]
            if missing:
                out.append((name, f"'Parameters' does not describe: {', '.join(missing)}"))
            _check_extra(name, documented, params, out)
    if _returns_value(func) and _section(doc, "Returns") is None and _section(doc, "Yields") is None:
        out.append((name, "returns a value but has no 'Returns' section"))


def _check_class(name: str, cls, out: list[tuple[str, str]]) -> None:
    doc = _own_doc(cls)
    if not doc:
        out.append((name, "no docstring"))
    else:
        if _GOOGLE.search(doc):
            out.append((name, "Google-style section header (use NumPy: 'Parameters' underlined with '---')"))
        init_params: list[str] = []
        if issubclass(cls, enum.Enum):
            pass
        elif dataclasses.is_dataclass(cls):
            init_params = [f.name for f in dataclasses.fields(cls) if f.init]
        elif "__init__" in cls.__dict__:
            init_params = _parameters(cls.__dict__["__init__"])
        if init_params:
            body = (_section(doc, "Parameters") or "") + "\n" + (_section(doc, "Attributes") or "")
            if not body.strip():
                out.append((name, f"no 'Parameters' section for the constructor ({', '.join(init_params)})"))
            else:
                documented = _documented_names(_section(doc, "Parameters") or "") | _documented_names(
                    _section(doc, "Attributes") or "")
                missing = [p for p in init_params if p not in documented]
                if missing:
                    out.append((name, f"'Parameters' does not describe: {', '.join(missing)}"))
                _check_extra(name, _documented_names(_section(doc, "Parameters") or ""), init_params, out)
    if issubclass(cls, enum.Enum):
        return
    for attr, value in cls.__dict__.items():
        if attr.startswith("_"):
            continue
        qual = f"{name}.{attr}"
        if isinstance(value, property):
            if not _own_doc(value):
                out.append((qual, "no docstring"))
        elif isinstance(value, (staticmethod, classmethod)):
            _check_function(qual, value.__func__, _own_doc(value.__func__), out)
        elif inspect.isfunction(value):
            _check_function(qual, value, _own_doc(value), out)


def _module_members(module) -> list[tuple[str, object]]:
    """Public functions and classes defined in ``module`` itself, in source order."""
    members = []
    for attr, value in vars(module).items():
        if attr.startswith("_"):
            continue
        if (inspect.isfunction(value) or inspect.isclass(value)) and value.__module__ == module.__name__:
            members.append((attr, value))
    return members


def _data_doc(module, attr: str) -> str:
    """The ``#:`` comment or the string after ``attr = ...`` in ``module``'s source."""
    from sphinx.pycode import ModuleAnalyzer

    try:
        docs = ModuleAnalyzer.for_module(module.__name__).find_attr_docs()
    except Exception:  # noqa: BLE001 - no source: no attribute docs
        return ""
    return "\n".join(docs.get(("", attr), [])).strip()


def api() -> list[tuple[str, str, object]]:
    """The public names: (package, name, object) for each name of each package's ``__all__``."""
    rows = []
    for pkg in PACKAGES:
        module = importlib.import_module(pkg)
        for attr in module.__all__:
            rows.append((pkg, attr, getattr(module, attr)))
    return rows


def constant_doc(pkg: str, attr: str) -> str:
    """The doc comment of the constant ``attr`` exported by ``pkg``, from the module assigning it."""
    for name in sorted(m for m in list(sys.modules) if m == pkg or m.startswith(pkg + ".")):
        doc = _data_doc(sys.modules[name], attr)
        if doc:
            return doc
    return ""


def _where(obj) -> str:
    """``module.qualname`` of the definition of ``obj``: the file its owner edits."""
    return f"{obj.__module__}.{obj.__qualname__}"


def problems() -> list[tuple[str, str]]:
    """Every docstring problem of the public API: (where it is defined, what is wrong), sorted."""
    out: list[tuple[str, str]] = []
    seen: set[int] = set()
    for pkg, attr, obj in api():
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if inspect.ismodule(obj):
            if not (obj.__doc__ or "").strip():
                out.append((obj.__name__, "no module docstring"))
            for _, value in _module_members(obj):
                if id(value) in seen:
                    continue
                seen.add(id(value))
                if inspect.isclass(value):
                    _check_class(_where(value), value, out)
                else:
                    _check_function(_where(value), value, _own_doc(value), out)
        elif inspect.isclass(obj):
            _check_class(_where(obj), obj, out)
        elif callable(obj):
            _check_function(_where(obj), obj, _own_doc(obj), out)
        elif not constant_doc(pkg, attr):
            out.append((f"{pkg}.{attr}", "constant without a '#:' doc comment where it is assigned"))
    return sorted(set(out))


def main() -> int:
    """Print every docstring problem; exit status 1 if there is any."""
    found = problems()
    for name, what in found:
        print(f"{name}: {what}")
    print(f"{len(found)} docstring problem(s)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    sys.exit(main())
