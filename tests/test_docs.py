"""The documentation site: it builds without warnings (which include its render checks), its API
reference holds every public name, the guides link them, its equations and search work offline,
its gallery shows every example, and it opens from the file system (every local link and image
resolves to a built file).

The build is the README's ``python -m sphinx -W --keep-going -b html docs build/docs`` (here into a
temporary directory, about 5 s); the examples are not run by it.
"""

from __future__ import annotations

import importlib
import inspect
import posixpath
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("pga_casadi", "ocp", "ocp.mpc")


class _Page(HTMLParser):
    """The ids, link targets and image sources of one HTML page."""

    def __init__(self):
        super().__init__()
        self.ids: set[str] = set()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "id" in attrs:
            self.ids.add(attrs["id"])
        for key in ("href", "src"):
            if attrs.get(key) and tag in ("a", "img", "link", "script"):
                self.links.append(attrs[key])


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """Build the site; return (output directory, {relative html path: _Page}, warnings text)."""
    from sphinx.cmd.build import build_main

    out = tmp_path_factory.mktemp("docs")
    warnings = out / "warnings.txt"
    status = build_main(["-q", "--keep-going", "-w", str(warnings), "-b", "html",
                         str(REPO / "docs"), str(out / "html")])
    assert status == 0, warnings.read_text()
    pages = {}
    for path in (out / "html").rglob("*.html"):
        page = _Page()
        page.feed(path.read_text(encoding="utf-8"))
        pages[path.relative_to(out / "html").as_posix()] = page
    return out / "html", pages, warnings.read_text()


def test_build_has_no_warnings(site):
    """What -W turns into a failure: broken references, missing or non-NumPy docstrings, a figure
    or an example the gallery does not show, a page outside every toctree."""
    _, _, warnings = site
    assert warnings.strip() == "", f"{len(warnings.splitlines())} warning lines:\n{warnings}"


def _public():
    for pkg in PACKAGES:
        module = importlib.import_module(pkg)
        for name in module.__all__:
            yield pkg, name, getattr(module, name)


def _target(pages, page_name, href):
    """(page, fragment) a link of ``page_name`` points to, resolved against the built site."""
    parts = urlsplit(href)
    base = Path(page_name).parent
    path = posixpath.normpath((base / unquote(parts.path)).as_posix()) if parts.path else page_name
    return path, unquote(parts.fragment)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_api_reference_lists_every_public_name(site, pkg):
    """Each name of ``pkg.__all__`` is linked from the package's page to an entry that exists:
    a module page, or an object described under one of the packages that export it."""
    _, pages, _ = site
    page_name = f"api/{pkg}.html"
    assert page_name in pages, sorted(pages)
    links = [_target(pages, page_name, h) for h in pages[page_name].links]
    module = importlib.import_module(pkg)
    missing = []
    for name in module.__all__:
        obj = getattr(module, name)
        if inspect.ismodule(obj):
            wanted = {(f"api/{obj.__name__}.html", "")}
            ok = any(p == f"api/{obj.__name__}.html" for p, _ in links) and \
                f"module-{obj.__name__}" in pages.get(f"api/{obj.__name__}.html", _Page()).ids
        else:
            exporters = [p for p in PACKAGES if name in importlib.import_module(p).__all__
                         and getattr(importlib.import_module(p), name) is obj]
            wanted = {f"{p}.{name}" for p in exporters}
            ok = any(frag in wanted and frag in pages.get(p, _Page()).ids for p, frag in links)
        if not ok:
            missing.append((name, sorted(wanted)))
    assert not missing, f"{pkg}: not linked to a built entry: {missing}"


def test_module_pages_describe_their_functions(site):
    """A module listed in an ``__all__`` has a page describing each public function and class it
    defines (or a link to where its package describes it)."""
    _, pages, _ = site
    ids = set().union(*(p.ids for p in pages.values()))
    missing = []
    for _, _, obj in _public():
        if not inspect.ismodule(obj):
            continue
        for name, value in vars(obj).items():
            if name.startswith("_") or not (inspect.isfunction(value) or inspect.isclass(value)):
                continue
            if value.__module__ != obj.__name__:
                continue
            exported = {f"{p}.{n}" for p, n, o in _public() if o is value}
            if not ({f"{obj.__name__}.{name}"} | exported) & ids:
                missing.append(f"{obj.__name__}.{name}")
    assert not missing


def test_site_opens_from_the_file_system(site):
    """index.html exists and every relative link, image, style sheet and script of every page
    points to a built file (no server, no absolute /paths)."""
    root, pages, _ = site
    assert (root / "index.html").is_file()
    broken = []
    for page_name, page in pages.items():
        for href in page.links:
            parts = urlsplit(href)
            if parts.scheme or href.startswith(("#", "mailto:")):
                continue
            if href.startswith("/"):
                broken.append((page_name, href))
                continue
            path, fragment = _target(pages, page_name, href)
            if not (root / path).exists():
                broken.append((page_name, href))
            elif fragment and path.endswith(".html") and fragment not in pages[path].ids:
                broken.append((page_name, href))
    assert not broken, broken[:20]


def test_every_guide_is_a_page(site):
    """Every Markdown page of docs/ is built (the toctree of index.md reaches it)."""
    _, pages, _ = site
    guides = [p.relative_to(REPO / "docs").with_suffix(".html").as_posix()
              for p in (REPO / "docs").rglob("*.md") if "_ext" not in p.parts]
    assert guides and not [g for g in guides if g not in pages]


def _numpy_ok(robot, order=2):
    """Inverse dynamics.

    Parameters
    ----------
    robot : RobotModel
        The robot.
    order : int
        Highest derivative.

    Returns
    -------
    casadi.Function
        The map.
    """
    return robot, order


def _no_doc(robot):
    return robot


def _google(robot):
    """Inverse dynamics.

    Args:
        robot: the robot.
    """


def _missing_parameter(robot, order):
    """Inverse dynamics.

    Parameters
    ----------
    robot : RobotModel
        The robot.
    """


def _missing_returns(robot):
    """Inverse dynamics.

    Parameters
    ----------
    robot : RobotModel
        The robot.
    """
    return robot


def test_docstring_check_flags_what_it_should():
    """The check the build runs on every public name: it passes a NumPy docstring and flags a
    missing docstring, Google style, an undocumented parameter and an undocumented return."""
    import sys

    sys.path.insert(0, str(REPO / "docs" / "_ext"))
    import pga_docstrings

    def check(func):
        out = []
        pga_docstrings._check_function(func.__name__, func, pga_docstrings._own_doc(func), out)
        return [what for _, what in out]

    assert check(_numpy_ok) == []
    assert check(_no_doc) == ["no docstring"]
    assert any("Google" in w for w in check(_google))
    assert check(_missing_parameter) == ["'Parameters' does not describe: order"]
    assert check(_missing_returns) == ["returns a value but has no 'Returns' section"]


def _extra_parameter(robot):
    """Inverse dynamics.

    Parameters
    ----------
    robot : RobotModel
        The robot.

    Solving: :meth:`solve` returns a value.
    """


def test_docstring_check_flags_names_that_are_not_parameters():
    """Prose at the indentation of the entries of 'Parameters' is rendered as parameters named
    after its words: the check names them."""
    import sys

    sys.path.insert(0, str(REPO / "docs" / "_ext"))
    import pga_docstrings

    out = []
    pga_docstrings._check_function("f", _extra_parameter, pga_docstrings._own_doc(_extra_parameter), out)
    assert len(out) == 1 and "not parameters" in out[0][1] and "Solving" in out[0][1]


def _render_checks():
    import sys

    sys.path.insert(0, str(REPO / "docs" / "_ext"))
    import pga_render_checks

    return pga_render_checks


def test_raw_markup_check_flags_what_it_should():
    """Backticks, reST roles and Markdown bold left in rendered prose (also in the text of a
    cross-reference) are flagged; code, highlighted blocks, math and signatures are not."""
    raw = _render_checks().raw_markup
    flagged = [
        "<p>returns a :class:`Solution`.</p>",
        "<p>the <code class='xref py'>raises :class:`OCPFailed</code>.`)</p>",
        "<p>a `code span` that did not close</p>",
        "<p>**bold** that did not render</p>",
        "<p>|θ′| ≤ θ′<em>max and |τ| ≤ τ</em>max</p>",
        "<p>the map $u = B\\ddot\\theta$ left as text</p>",
    ]
    clean = [
        "<p>plain text, <code>a `backtick` in code</code></p>",
        "<div class='highlight'><pre>x = `y` **z**</pre></div>",
        "<p><span class='math'>\\(a^{**}\\)</span></p>",
        "<dt><em class='sig-param'><span class='o'>**</span>kwargs</em></dt>",
        "<p>a <em>proper</em> <strong>emphasis</strong></p>",
    ]
    assert [bool(raw(h)) for h in flagged] == [True] * len(flagged)
    assert [raw(h) for h in clean] == [[]] * len(clean)


def test_formula_list_item_check_flags_what_it_should():
    """A formula line starting with + or - that CommonMark turns into a list item is flagged; real
    lists, items after a blank line and lines inside code or display math are not."""
    find = _render_checks().formula_list_items
    bad = "* **QP**: the cost\n  `sum w_q|q_k|^2\n  + w_u|u_k/u_max|^2`, with more text\n"
    assert [line for line, _ in find(bad)] == [3]
    assert find("Text:\n\n- `flat_state`: a name\n- another item\n") == []
    assert find("* one item\n  continued here\n* `lo_i = -INF` next item of the same list\n") == []
    assert find("$$\nx = a\n+ b\n$$\n") == []
    assert find("```\nx = a\n+ b\n```\n") == []
    assert find("a sum a\n- b_i + c\n") == [(2, "- b_i + c")]


class _Code(HTMLParser):
    """Inline code of the main content of a page: (text, inside a link?)."""

    def __init__(self):
        super().__init__()
        self.stack: list[str] = []
        self.found: list[tuple[str, bool]] = []
        self._text: list[str] | None = None
        self._linked = False

    def handle_starttag(self, tag, attrs):
        if tag in ("br", "img", "meta", "link", "hr", "input"):
            return
        self.stack.append(tag)
        inside = set(self.stack)  # a heading is its own link (its anchor): its code stays plain
        if tag == "code" and self._text is None and not inside & {"pre", "h1", "h2", "h3", "h4", "h5"}:
            self._text, self._linked = [], "a" in self.stack

    def handle_endtag(self, tag):
        if tag in ("br", "img", "meta", "link", "hr", "input") or not self.stack:
            return
        while self.stack and self.stack.pop() != tag:
            pass
        if tag == "code" and self._text is not None and "code" not in self.stack:
            self.found.append(("".join(self._text), self._linked))
            self._text = None

    def handle_data(self, data):
        if self._text is not None:
            self._text.append(data)


def _public_objects():
    """Every public object: the names of the packages' ``__all__`` and the public attributes of
    the classes among them."""
    objects = {}
    for _, _, obj in _public():
        objects[id(obj)] = obj
        if inspect.isclass(obj):
            for attr, value in vars(obj).items():
                if not attr.startswith("_") and (callable(value) or isinstance(value, property)):
                    objects[id(value)] = value
    return objects


def _resolve(path):
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = inspect.getattr_static(obj, attr) if inspect.isclass(obj) else getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def test_guides_link_every_public_name(site):
    """Inline code in a guide that spells a public name with its package (``ocp.PointToPoint``,
    ``pc.inverse_dynamics(...)``) is a link to its API entry (headings aside: they stay plain)."""
    root, pages, _ = site
    public = _public_objects()
    unlinked = []
    for page_name in pages:
        if page_name.startswith(("api/", "_modules/")) or page_name in ("genindex.html", "search.html",
                                                                        "py-modindex.html", "changelog.html"):
            continue
        parser = _Code()
        parser.feed((root / page_name).read_text(encoding="utf-8"))
        for text, linked in parser.found:
            name = text.strip().split("(")[0]
            head = name.split(".")[0]
            if head not in ("pc", "pga_casadi", "ocp") or "." not in name:
                continue
            obj = _resolve(name.replace("pc.", "pga_casadi.", 1) if head == "pc" else name)
            if obj is not None and id(obj) in public and not linked:
                unlinked.append((page_name, text))
    assert not unlinked, unlinked[:20]
    linked = sum(text.startswith("ocp.PointToPoint") for p in pages if p == "elastic-joint-planning.html"
                 for text, ok in _parsed(root / p) if ok)
    assert linked >= 1  # the guide names the planner, and that name is a link


def _parsed(path):
    parser = _Code()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser.found


def test_math_is_typeset_without_network(site):
    """Pages with equations load MathJax from the site itself (a file that exists), and no page
    loads a script from the network."""
    root, pages, _ = site
    remote = [(p, h) for p, page in pages.items() for h in page.links
              if h.startswith(("http:", "https:", "//")) and h.endswith(".js")]
    assert not remote, remote[:5]
    theory = (root / "theory.html").read_text(encoding="utf-8")
    assert theory.count('class="math') > 20  # the equations are math, not code
    scripts = [h.split("?")[0] for h in pages["theory.html"].links if "mathjax" in h.lower()]
    assert scripts and all((root / h).is_file() for h in scripts), scripts


def test_search_page_has_the_page_texts_for_snippets(site):
    """The search page loads the page texts its snippets are cut from (a browser refuses to fetch
    file:// pages), and they hold the pages' words."""
    root, pages, _ = site
    assert "_static/pga_search_text.js" in pages["search.html"].links
    text = (root / "_static" / "pga_search_text.js").read_text(encoding="utf-8")
    assert '"getting-started.html"' in text and "forward kinematics" in text.lower()


def test_gallery_shows_every_example(site):
    """The gallery has a thumbnail per example linking to its page, and each page shows the
    example's source (highlighted) and its recorded output."""
    root, pages, _ = site
    examples = sorted({p.stem for p in (REPO / "examples").glob("*.py")} | {"c"})
    gallery = (root / "gallery.html").read_text(encoding="utf-8")
    assert gallery.count("sd-card-img-top") == len(examples)
    for name in examples:
        page = f"gallery/{name}.html"
        assert page in pages, page
        assert f"gallery/{name}.html" in pages["gallery.html"].links
        html = (root / page).read_text(encoding="utf-8")
        assert re.search(r'class="[^"]*\bhighlight-(python|c)\b', html), name  # the source, highlighted
        first = (REPO / "docs" / "gallery" / "output" / f"{name}.txt").read_text().splitlines()[0]
        assert first.startswith("$ ") and first[2:].split()[0] in html, name


def _out_default(path):
    """The default of an example's ``--out`` option (None if it has none)."""
    import ast

    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument" and \
                node.args and isinstance(node.args[0], ast.Constant) and node.args[0].value == "--out":
            for kw in node.keywords:
                if kw.arg == "default":
                    return ast.unparse(kw.value)
    return None


@pytest.mark.parametrize("example", [p.name for p in sorted((REPO / "examples").glob("*.py"))])
def test_examples_write_under_results_by_default(example):
    """An example run with its defaults writes under results/, never into docs/ (whose figures
    are the committed copies)."""
    default = _out_default(REPO / "examples" / example)
    if default == "None":  # the study file says where: its output key
        study = (REPO / "examples" / example).with_suffix(".toml").read_text(encoding="utf-8")
        default = next(line for line in study.splitlines() if line.startswith("output"))
    assert default is None or "results/" in default, default
    assert "docs" not in (default or ""), default


def test_every_page_shows_the_version(site):
    """The version of the package is on every page (the sidebar's title)."""
    import pga_casadi

    root, pages, _ = site
    label = f"pga-casadi {pga_casadi.__version__}"
    missing = [p for p in pages
               if not p.startswith("_modules/") and label not in (root / p).read_text(encoding="utf-8")]
    assert not missing, missing[:10]
