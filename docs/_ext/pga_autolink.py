"""Sphinx extension: inline code that names a documented object links to its API entry.

The guides are plain Markdown (GitHub renders them too), so they write ``ocp.PointToPoint``,
``pc.inverse_dynamics(robot, order=2)`` or ``Solution.verify`` as inline code, not as MyST roles.
At ``doctree-resolved`` every inline code span of a page whose text is a Python name (a call's
arguments and a trailing ``()`` aside) is linked to the entry of the object it names, when that
object is documented:

* ``pc.`` is read as ``pga_casadi.`` (the alias the guides use);
* a dotted name is resolved by import, and matched to the entry by identity, so
  ``ocp.sea.flat_maps`` finds the entry ``ocp.flat_maps`` where the package documents it;
* a name without a package (``PointToPoint``, ``algebra.meet_planes``, ``Solution.verify``) is
  tried under ``pga_casadi``, ``ocp`` and ``ocp.mpc``; a bare name that exactly one documented
  module defines (``motor_product``) links to that module's entry (not in the API pages, whose
  docstrings name parameters that may share a name with a function).

A code span that starts with ``pc.``, ``pga_casadi.`` or ``ocp.`` and names nothing that can be
imported is a warning (a renamed or removed name in a guide), so ``sphinx -W`` fails on it;
an internal module the API does not document (``ocp.sea``) stays plain code.
"""

from __future__ import annotations

import importlib
import inspect
import re

from docutils import nodes
from sphinx.util import logging

logger = logging.getLogger(__name__)

PACKAGES = ("pga_casadi", "ocp", "ocp.mpc")
ALIASES = {"pc": "pga_casadi"}
_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)(\(.*\))?$", re.S)
_SKIP_PARENTS = (nodes.reference, nodes.literal_block, nodes.title, nodes.FixedTextElement)


class _Field:
    """A field of a dataclass: it exists and has no entry of its own; it links to its class."""

    def __init__(self, cls):
        self.cls = cls


def _import(path: str):
    """The object a dotted path names (longest importable module prefix, then attributes)."""
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except Exception:  # noqa: BLE001 - not a module: try a shorter prefix
            continue
        for attr in parts[cut:]:
            if inspect.isclass(obj) and attr in getattr(obj, "__dataclass_fields__", {}):
                return _Field(obj)
            try:
                obj = inspect.getattr_static(obj, attr) if inspect.isclass(obj) else getattr(obj, attr)
            except AttributeError:
                return None
        return obj
    return None


def _key(obj):
    """Identity key of objects worth matching by identity (not numbers, strings or None)."""
    if isinstance(obj, _Field):
        return id(obj.cls)
    if isinstance(obj, (staticmethod, classmethod)):
        obj = obj.__func__
    if isinstance(obj, property) or inspect.ismodule(obj) or inspect.isclass(obj) or callable(obj):
        return id(obj)
    return None


class _Index:
    """The documented Python objects: {full name: (docname, anchor)} and {identity: full name}."""

    def __init__(self, env):
        domain = env.get_domain("py")
        self.entries: dict[str, tuple[str, str]] = {}
        for name, entry in domain.objects.items():
            self.entries[name] = (entry.docname, entry.node_id)
        for name, entry in domain.modules.items():
            self.entries.setdefault(name, (entry.docname, entry.node_id))
        self.by_id: dict[int, str] = {}
        for name in sorted(self.entries, key=lambda n: (n.count("."), n)):
            key = _key(_import(name))
            if key is not None:
                self.by_id.setdefault(key, name)
        self._objects: dict[int, object] = {}  # keep resolved objects alive while ids are compared
        # a bare function or class name (``motor_product``) that one documented module defines
        members: dict[str, set[str]] = {}
        for name in self.entries:
            module, _, attr = name.rpartition(".")
            if module in domain.modules:
                members.setdefault(attr, set()).add(name)
        self.unique = {attr: next(iter(names)) for attr, names in members.items() if len(names) == 1}

    def find(self, name: str, unique_members: bool = True) -> str | None:
        """The documented full name that ``name`` (as written in a guide) refers to."""
        head, _, rest = name.partition(".")
        if head in ALIASES:
            name = ALIASES[head] + ("." + rest if rest else "")
        qualified = name.split(".")[0] in PACKAGES
        candidates = [name] if qualified else [f"{p}.{name}" for p in PACKAGES]
        for cand in candidates:
            if cand in self.entries:
                return cand
        for cand in candidates:
            obj = _import(cand)
            key = _key(obj)
            if key is not None and key in self.by_id:
                self._objects[key] = obj
                return self.by_id[key]
        if unique_members and "." not in name and name in self.unique:
            return self.unique[name]
        return None


def written_name(text: str) -> str | None:
    """The Python name an inline code span spells (``f(x)`` and ``f()`` give ``f``), or None."""
    m = _NAME.match(text.strip())
    return m.group(1) if m else None


def _doctree_resolved(app, doctree, docname):
    if docname in app.config.pga_autolink_skip or app.builder.format != "html":
        return
    api = docname.startswith("api/")  # docstrings: parameter names may look like module members
    index = getattr(app, "_pga_autolink_index", None)
    if index is None:
        index = app._pga_autolink_index = _Index(app.env)
    for literal in list(doctree.findall(nodes.literal)):
        if any(isinstance(p, _SKIP_PARENTS) for p in _ancestors(literal)):
            continue
        name = written_name(literal.astext())
        if name is None:
            continue
        target = index.find(name, unique_members=not api)
        if target is None:
            head, _, rest = name.partition(".")
            full = f"{ALIASES.get(head, head)}.{rest}"
            if head in ("pc", "pga_casadi", "ocp") and rest and _import(full) is None:
                logger.warning("inline code %r names nothing that exists (renamed?)",
                               literal.astext(), location=literal, type="pga", subtype="autolink")
            continue
        todoc, anchor = index.entries[target]
        uri = app.builder.get_relative_uri(docname, todoc) + (f"#{anchor}" if anchor else "")
        ref = nodes.reference("", "", internal=True, refuri=uri, reftitle=target)
        literal.parent.replace(literal, ref)
        literal["classes"].append("xref")
        ref += literal


def _ancestors(node):
    node = node.parent
    while node is not None:
        yield node
        node = node.parent


def _env_updated(app, env):
    app._pga_autolink_index = None  # rebuilt on first use, after every read


def setup(app):
    """Register the linking (Sphinx extension entry point)."""
    app.add_config_value("pga_autolink_skip", [], "env")  # pages that name old names on purpose
    app.connect("env-updated", _env_updated)
    app.connect("doctree-resolved", _doctree_resolved)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": False}
