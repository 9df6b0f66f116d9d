"""The import graph, read from the sources (imports inside functions included): dependencies
point one way (benchmarks, examples, tests -> ocp -> pga_casadi), benchmarks and tests do not
import each other, fixtures live in tests/ or in a ``testing`` package that says so, and the
tree has no import cycle, not even through imports inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOPS = ("pga_casadi", "ocp", "benchmarks", "tests", "examples")


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(root: Path = ROOT, tops=TOPS) -> dict[str, Path]:
    return {_module_name(p, root): p for top in tops for p in sorted((root / top).rglob("*.py"))}


def _base(name: str, path: Path, node: ast.ImportFrom) -> str:
    """The module a ``from ... import`` names, relative imports resolved."""
    if not node.level:
        return node.module or ""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
    return ".".join(anchor + ([node.module] if node.module else []))


def _reexports(modules: dict[str, Path]) -> dict[tuple[str, str], str]:
    """(package, name) -> the module a package's ``__init__`` takes ``name`` from."""
    out = {}
    for name, path in modules.items():
        if path.name == "__init__.py":
            for node in ast.parse(path.read_text(), str(path)).body:
                if isinstance(node, ast.ImportFrom):
                    base = _base(name, path, node)
                    for alias in node.names:
                        sub = f"{base}.{alias.name}"
                        out[name, alias.asname or alias.name] = sub if sub in modules else base
    return out


def _imports(path: Path, modules: dict[str, Path] | None = None,
             reexports: dict[tuple[str, str], str] | None = None, root: Path = ROOT) -> dict[str, bool]:
    """Every module ``path`` imports -> True when it is imported only inside functions (lazily).

    ``from pkg import name`` counts as an import of ``pkg.name`` when that is a module, else of
    the module ``pkg/__init__.py`` takes ``name`` from, so that a package's re-exports do not
    hide (or invent) an edge. Imports under ``if TYPE_CHECKING:`` are not run and not counted."""
    modules = _modules(root) if modules is None else modules
    reexports = _reexports(modules) if reexports is None else reexports
    name = _module_name(path, root)
    out: dict[str, bool] = {}

    def add(target: str, lazy: bool) -> None:
        if target != name:
            out[target] = out.get(target, True) and lazy

    def walk(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.Import):
                for alias in child.names:
                    add(alias.name, inner)
            elif isinstance(child, ast.ImportFrom):
                base = _base(name, path, child)
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    add(sub if sub in modules else reexports.get((base, alias.name), base), inner)
            walk(child, inner)

    walk(ast.parse(path.read_text(), str(path)), False)
    return out


def _graph_of(root: Path = ROOT, tops=TOPS, lazy: bool = True) -> dict[str, set[str]]:
    """module -> the project modules it imports (with ``lazy``, also those imported in functions)."""
    modules = _modules(root, tops)
    reexports = _reexports(modules)
    graph = {}
    for name, path in modules.items():
        deps = set()
        for target, is_lazy in _imports(path, modules, reexports, root).items():
            while target and target not in modules:  # ``import a.b.c`` of a name in module a.b
                target = target.rpartition(".")[0]
            if target and target != name and (lazy or not is_lazy):
                deps.add(target)
        graph[name] = deps
    return graph


GRAPH = _graph_of()


def _graph(top: str) -> dict[str, set[str]]:
    return {m: {d for d in deps if d.split(".")[0] == top} for m, deps in GRAPH.items()
            if m.split(".")[0] == top}


def _files(top: str):
    return sorted((ROOT / top).rglob("*.py"))


def _top_levels(path: Path) -> set[str]:
    return {i.split(".")[0] for i in _imports(path)}


@pytest.mark.parametrize("top, forbidden", [
    ("pga_casadi", {"ocp", "benchmarks", "tests", "examples"}),
    ("ocp", {"benchmarks", "tests", "examples"}),
    ("benchmarks", {"tests", "examples"}),
    ("examples", {"tests", "benchmarks"}),
])
def test_dependencies_point_one_way(top, forbidden):
    bad = {str(p.relative_to(ROOT)): sorted(_top_levels(p) & forbidden) for p in _files(top)}
    assert {k: v for k, v in bad.items() if v} == {}


def test_tests_import_no_benchmark_but_the_harness_they_test():
    users = [p.name for p in _files("tests") if "benchmarks" in _top_levels(p)]
    assert users == ["test_benchmarks.py"]


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (a list of modules, first = last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


@pytest.mark.parametrize("lazy", [False, True], ids=["module level", "with imports in functions"])
def test_no_import_cycle(lazy):
    """No cycle in the whole tree; an import inside a function that closes a cycle is a cycle
    too (it only moves the failure to the call)."""
    assert _cycle(_graph_of(lazy=lazy)) is None


def test_the_graph_sees_imports_in_functions_and_through_packages(tmp_path):
    """The reader finds a cycle that is closed by an import inside a function and runs through
    a package's re-export (``from pkg import f`` is an import of the module that defines f)."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("from .a import f\nfrom .b import g\n")
    (tmp_path / "pkg" / "a.py").write_text("from . import b\ndef f():\n    return b\n")
    (tmp_path / "pkg" / "b.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import f\n"
        "def g():\n    from pkg import f\n    return f\n")
    assert _graph_of(tmp_path, ["pkg"], lazy=False) == {"pkg": {"pkg.a", "pkg.b"}, "pkg.a": {"pkg.b"},
                                                         "pkg.b": set()}
    assert _graph_of(tmp_path, ["pkg"])["pkg.b"] == {"pkg.a"}
    assert _cycle(_graph_of(tmp_path, ["pkg"])) == ["pkg.a", "pkg.b", "pkg.a"]


def _entry_point_modules() -> set[str]:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    targets = [*project.get("scripts", {}).values()]
    for group in project.get("entry-points", {}).values():
        targets += group.values()
    return {t.split(":")[0] for t in targets}


def test_fixtures_live_in_tests_or_in_a_testing_package():
    """A module of the packages that neither the packages nor the examples import is a fixture
    (or a command): it lives in a ``testing`` package, whose docstring says it is not the
    library's interface; the library never imports a ``testing`` module."""
    product = {m for m in GRAPH if m.split(".")[0] in ("pga_casadi", "ocp", "examples")}
    used = set().union(*(GRAPH[m] for m in product))
    commands = _entry_point_modules()
    unused = {m for m in product - used if m.split(".")[0] != "examples"
              and not (ROOT / m.replace(".", "/") / "__init__.py").exists()}
    assert {m for m in unused - commands if ".testing." not in m} == set()
    for package in ("pga_casadi/testing", "ocp/testing"):
        docstring = ast.get_docstring(ast.parse((ROOT / package / "__init__.py").read_text()))
        assert "not part of the library's interface" in " ".join(docstring.split()), package
    library = {m for m in product if ".testing" not in m + "." and m.split(".")[0] != "examples"}
    assert {m: sorted(d for d in GRAPH[m] if ".testing" in d + ".") for m in library
            if any(".testing" in d + "." for d in GRAPH[m])} == {}


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_core_exports_its_interface_not_its_validators():
    import pga_casadi as pc
    from pga_casadi.validation import check_order, joint_vector  # noqa: F401 (still importable)

    assert not {"check_order", "joint_vector", "validation"} & set(pc.__all__)
    assert not hasattr(pc, "check_order") and not hasattr(pc, "joint_vector")
    assert all(hasattr(pc, name) for name in pc.__all__)



def test_the_planner_exports_its_interface_not_its_validators():
    import ocp
    from ocp.sea import check_sea  # noqa: F401 (still importable)
    from ocp.terms import parse_constraint  # noqa: F401

    assert not {"check_sea", "parse_constraint"} & (set(ocp.__all__) | set(ocp.terms.__all__))
    assert not hasattr(ocp, "check_sea")
    assert all(hasattr(ocp, name) for name in ocp.__all__)

def _reaches(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` imports, directly or through others."""
    seen, todo = set(), [start]
    while todo:
        for d in graph.get(todo.pop(), set()) - seen:
            seen.add(d)
            todo.append(d)
    return seen


def test_the_planners_layers_point_down():
    """Description -> transcription -> solver back-ends: the transcription (``ocp.stages``,
    ``ocp.nlp``, ``ocp.transcription``) and the back-ends (``ocp.backends``) do not import the
    problem description, and the transcription does not import the back-ends."""
    graph = _graph("ocp")
    description = {"ocp.problem", "ocp.terms", "ocp.solution", "ocp.guess"}
    for layer in ("ocp.stages", "ocp.nlp", "ocp.transcription", "ocp.backends"):
        assert not _reaches(graph, layer) & description, layer
    for layer in ("ocp.stages", "ocp.nlp", "ocp.transcription"):
        assert "ocp.backends" not in _reaches(graph, layer), layer
    assert {"ocp.stages", "ocp.nlp", "ocp.backends"} <= graph["ocp.problem"]


def test_reaches_follows_imports_through_modules():
    assert _reaches({"a": {"b"}, "b": {"c"}, "c": set(), "d": {"a"}}, "a") == {"b", "c"}


def test_the_panda_set_up_imports_no_controller_and_writes_nothing():
    """``ocp.panda`` is data and planning tasks: it reaches no MPC module, and importing it in a
    fresh process creates no file in the working directory."""
    import os
    import subprocess
    import sys
    import tempfile

    graph = {m: deps - {"ocp"} for m, deps in _graph("ocp").items()}
    reached = _reaches(graph, "ocp.panda")
    assert "ocp.problem" in reached
    assert not {m for m in reached if m == "ocp.mpc" or m.startswith("ocp.mpc.")}
    with tempfile.TemporaryDirectory() as cwd:
        subprocess.run([sys.executable, "-c", "import ocp.panda"], cwd=cwd, check=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert list(Path(cwd).iterdir()) == []


def _ocp_part(module: str) -> str:
    for part in ("ocp.mpc", "ocp.study", "ocp.testing"):
        if module == part or module.startswith(part + "."):
            return part
    return "ocp core"


def test_the_planners_core_imports_neither_the_controller_nor_the_study():
    """``ocp.mpc`` and ``ocp.study`` are built on the planner's core (the other ``ocp``
    modules), not the other way round, and neither imports the other; the package itself
    exports ``ocp.Study``."""
    edges = {(m, _ocp_part(d)) for m, deps in _graph("ocp").items() for d in deps
             if _ocp_part(m) != _ocp_part(d)}
    up = {(m, part) for m, part in edges if _ocp_part(m) == "ocp core" and part != "ocp core"}
    assert up - {("ocp", "ocp.study")} == set()
    assert {(m, part) for m, part in edges if {_ocp_part(m), part} == {"ocp.mpc", "ocp.study"}} == set()
