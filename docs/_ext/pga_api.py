"""Sphinx extension: the API reference pages from ``__all__``, and the checks that keep the site whole.

At ``builder-inited`` it

1. writes ``api/index.rst`` and one page per package of :data:`pga_docstrings.PACKAGES` and per
   module listed in an ``__all__`` (into ``docs/api/``, generated, not committed). Each public
   name is documented once, at the deepest package whose ``__all__`` lists it (``ocp.mpc``
   before ``ocp``); a package's table links every name of its ``__all__`` to that entry;
2. warns for every docstring problem of :func:`pga_docstrings.problems` (missing docstring,
   not NumPy style, undocumented parameter or return);
3. warns for every example without a gallery page that shows its source and recorded output
   (``docs/gallery/<name>.md``, ``docs/gallery/output/<name>.txt``), and every
   ``docs/figures/*.png`` no page shows.

With ``sphinx -W`` each warning fails the build.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path

from sphinx.util import logging

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pga_docstrings  # noqa: E402

logger = logging.getLogger(__name__)

DOCS = Path(__file__).resolve().parents[1]
REPO = DOCS.parent


def _summary(obj) -> str:
    """First paragraph of the docstring of ``obj``, on one line (modules, classes, functions)."""
    doc = (inspect.getdoc(obj) or "").strip()
    return " ".join(doc.split("\n\n")[0].split()) if doc else ""


def _home(rows) -> dict[int, str]:
    """For each public object, the package where it is documented: the deepest one listing it."""
    home: dict[int, str] = {}
    for pkg, _, obj in rows:
        if inspect.ismodule(obj):
            continue
        if id(obj) not in home or pkg.count(".") > home[id(obj)].count("."):
            home[id(obj)] = pkg
    return home


def _role(obj) -> str:
    if inspect.ismodule(obj):
        return "mod"
    if inspect.isclass(obj):
        return "exc" if issubclass(obj, BaseException) else "class"
    if callable(obj):
        return "func"
    return "data"


def _title(text: str) -> str:
    text = f"``{text}``"
    return f"{text}\n{'=' * len(text)}\n"


def _constant(pkg: str, attr: str, obj) -> str:
    """A ``py:data`` entry for a constant, with the ``#:`` doc comment of its defining module."""
    doc = pga_docstrings.constant_doc(pkg, attr)
    body = "\n".join("   " + line for line in doc.splitlines())
    return f".. py:data:: {attr}\n   :module: {pkg}\n   :value: {obj!r}\n\n{body}\n"


def _package_page(pkg: str, rows, home) -> str:
    module = importlib.import_module(pkg)
    names = [(attr, obj) for p, attr, obj in rows if p == pkg]
    out = [_title(pkg), f".. automodule:: {pkg}\n   :no-members:\n"]
    out.append(".. list-table::\n   :header-rows: 1\n   :widths: 35 65\n\n   * - name\n     - summary")
    for attr, obj in names:
        target = obj.__name__ if inspect.ismodule(obj) else f"{home[id(obj)]}.{attr}"
        summary = _summary(obj) if (inspect.ismodule(obj) or callable(obj)) else ""
        if not summary and not callable(obj):
            summary = f"constant, ``{obj!r}``"
        out.append(f"   * - :py:{_role(obj)}:`{attr} <{target}>`\n     - {summary}")
    out.append("")
    modules = [obj for _, obj in names if inspect.ismodule(obj)]
    if modules:
        out.append("Modules\n-------\n\n.. toctree::\n   :maxdepth: 1\n")
        out += [f"   {m.__name__}" for m in modules]
        out.append("")
    own = [(a, o) for a, o in names if not inspect.ismodule(o) and home[id(o)] == pkg]
    sections = (
        ("Classes", lambda o: inspect.isclass(o) and not issubclass(o, BaseException)),
        ("Exceptions", lambda o: inspect.isclass(o) and issubclass(o, BaseException)),
        ("Functions", lambda o: not inspect.isclass(o) and callable(o)),
        ("Constants", lambda o: not callable(o)),
    )
    for title, keep in sections:
        entries = [(a, o) for a, o in own if keep(o)]
        if not entries:
            continue
        out.append(f"{title}\n{'-' * len(title)}\n")
        for attr, obj in entries:
            if inspect.isclass(obj):
                extra = "   :show-inheritance:\n" if issubclass(obj, BaseException) else ""
                out.append(f".. autoclass:: {pkg}.{attr}\n   :members:\n{extra}")
            elif callable(obj):
                out.append(f".. autofunction:: {pkg}.{attr}\n")
            else:
                out.append(_constant(pkg, attr, obj))
    del module
    return "\n".join(out) + "\n"


def _module_page(module, documented_elsewhere: list[str]) -> str:
    out = [_title(module.__name__), f".. automodule:: {module.__name__}\n   :members:"]
    if documented_elsewhere:
        out.append(f"   :exclude-members: {', '.join(sorted(n for n, _ in documented_elsewhere))}")
    out.append("")
    if documented_elsewhere:
        links = ", ".join(f":py:{_role(o)}:`{t}`" for _, (o, t) in sorted(documented_elsewhere))
        out.append(f"Also defined here and documented at the package level: {links}.\n")
    return "\n".join(out) + "\n"


def pages() -> dict[str, str]:
    """The API reference: {file name under docs/api/: reStructuredText}."""
    rows = pga_docstrings.api()
    home = _home(rows)
    files = {"index.rst": "API reference\n=============\n\n"
             "Every public name of the packages: the names of their ``__all__``, with the docstrings "
             "they carry (NumPy style: parameters, returns, raises, units and shapes).\n\n"
             ".. toctree::\n   :maxdepth: 2\n\n" + "".join(f"   {p}\n" for p in pga_docstrings.PACKAGES)}
    for pkg in pga_docstrings.PACKAGES:
        files[f"{pkg}.rst"] = _package_page(pkg, rows, home)
    top = {id(o): f"{home[id(o)]}.{a}" for _, a, o in rows if not inspect.ismodule(o)}
    for _, _, obj in rows:
        if inspect.ismodule(obj):
            elsewhere = [(n, (v, top[id(v)])) for n, v in pga_docstrings._module_members(obj) if id(v) in top]
            files[f"{obj.__name__}.rst"] = _module_page(obj, elsewhere)
    return files


def _write_pages(app) -> None:
    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    files = pages()
    for name, text in files.items():
        path = out / name
        if not path.exists() or path.read_text() != text:  # unchanged pages stay unchanged for Sphinx
            path.write_text(text)
    for stale in out.glob("*.rst"):
        if stale.name not in files:
            stale.unlink()


def _check_docstrings(app) -> None:
    # a fault another change is fixing may be named in conf.py's pga_expected_docstring_faults:
    # it is then reported as information, and the entry itself is a warning once the fault is gone
    expected = set(app.config.pga_expected_docstring_faults)
    seen = set()
    for name, what in pga_docstrings.problems():
        if name in expected:
            seen.add(name)
            logger.info("docstring of %s (expected, see pga_expected_docstring_faults): %s", name, what)
        else:
            logger.warning("docstring of %s: %s", name, what, type="pga", subtype="docstring")
    for name in sorted(expected - seen):
        logger.warning("pga_expected_docstring_faults names %s, whose docstring is now right: remove it",
                       name, type="pga", subtype="docstring")


def _check_gallery(app) -> None:
    """Every example has a gallery page showing its source and its recorded output; every
    committed figure is shown on some page."""
    src = Path(app.srcdir)
    for example in sorted((REPO / "examples").glob("*.py")) + [REPO / "examples" / "c" / "main.c"]:
        name = example.stem if example.suffix == ".py" else example.parent.name
        page = src / "gallery" / f"{name}.md"
        text = page.read_text() if page.exists() else ""
        rel = example.relative_to(REPO).as_posix()
        if f"../../{rel}" not in text:
            logger.warning("the gallery has no page gallery/%s.md showing the source %s", name, rel,
                           type="pga", subtype="gallery")
        if f"output/{name}.txt" not in text or not (src / "gallery" / "output" / f"{name}.txt").exists():
            logger.warning("gallery/%s.md does not show the recorded output gallery/output/%s.txt "
                           "(python docs/gallery/run_examples.py %s)", name, name, name,
                           type="pga", subtype="gallery")
    shown = "\n".join(p.read_text() for p in src.rglob("*.md") if "_ext" not in p.parts)
    for figure in sorted((src / "figures").glob("*.png")):
        if f"figures/{figure.name}" not in shown:
            logger.warning("no page shows figures/%s", figure.name, type="pga", subtype="gallery")


def _builder_inited(app) -> None:
    _write_pages(app)
    _check_docstrings(app)
    _check_gallery(app)


def setup(app):
    """Register the page generation and the checks (Sphinx extension entry point)."""
    app.add_config_value("pga_expected_docstring_faults", [], "env")
    app.connect("builder-inited", _builder_inited)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
