"""The import graph, read from the sources (imports inside functions included): dependencies
point one way (benchmarks, examples, tests -> ocp -> pga_casadi), benchmarks and tests do not
import each other, and no package has an import cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, as dotted names (relative imports resolved)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{alias.name}" for alias in node.names)
    return out


def _graph(top: str) -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in (ROOT / top).rglob("*.py")}
    return {m: {i for i in _imports(p) if i in modules and i != m} for m, p in modules.items()}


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


@pytest.mark.parametrize("top", ["pga_casadi", "ocp"])
def test_no_import_cycle(top):
    graph = _graph(top)
    # a package imports its submodules and they import each other through it: not a cycle of
    # code; drop the package -> submodule edges
    graph = {m: {d for d in deps if not d.startswith(m + ".")} for m, deps in graph.items()}
    graph = {m: {d for d in deps if d in graph and not m.startswith(d + ".")} for m, deps in graph.items()}
    assert _cycle(graph) is None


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
    # ``from . import x`` names the package too; it is x that is imported
    graph = {m: deps - {"ocp"} for m, deps in _graph("ocp").items()}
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
    assert not {m for m in reached if m == "ocp.mpc" or m.startswith(("ocp.mpc.", "ocp.franka"))}
    with tempfile.TemporaryDirectory() as cwd:
        subprocess.run([sys.executable, "-c", "import ocp.panda"], cwd=cwd, check=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert list(Path(cwd).iterdir()) == []
