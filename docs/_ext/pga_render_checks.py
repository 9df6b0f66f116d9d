"""Sphinx extension: checks that the site renders what its sources mean.

Each check warns, so ``sphinx -W`` (CI, ``tests/test_docs.py``) fails on what it finds:

* **raw markup in the rendered HTML** (``build-finished``): a backtick, a reST role such as
  ``:class:``, a Markdown ``**`` or a ``$...$`` left in the text of a built page, outside code, math and
  scripts. It is what a docstring role Sphinx could not parse, an unclosed code span or a broken
  emphasis looks like to a reader;
* **emphasis made of a formula** (``build-finished``): italics whose text holds ``≤``, ``=`` or
  ``|``, what Markdown makes of ``θ′_max … δ_max`` (the underscores pair up);
* **list items made from formula lines** (``source-read``): in a Markdown page, a line starting
  with ``+``, ``-`` or ``*`` right after a line of running text (no blank line between) whose
  first word looks like a formula (``+ w_u|u_k|²``): CommonMark lets such a line interrupt the
  paragraph and makes it a list item; the formula belongs in a math span or on the line before.

:func:`raw_markup` and :func:`formula_list_items` are the checks themselves (tested in
``tests/test_docs.py``); documented parameters that are not in the signature are checked with the
docstrings (``pga_docstrings``).
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

from sphinx.util import logging

logger = logging.getLogger(__name__)

# the text of these elements is code, math or machinery, not prose
_SKIP_TAGS = {"code", "pre", "script", "style", "kbd", "samp", "tt", "textarea", "svg", "math"}
_SKIP_CLASSES = {"math", "highlight", "MathJax", "headerlink"}
_VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source",
         "track", "wbr"}
_RAW = re.compile(r"`|:(?:py:)?(?:class|meth|func|mod|attr|exc|data|obj|ref|doc|math|term):"
                  r"|\*\*[A-Za-z][^*]*\*\*"  # a bold pair; **kwargs alone is a signature
                  r"|\$[^\s$][^$]*\$")  # math that was not parsed as math


class _Text(HTMLParser):
    """The prose text of a page: (line, text) outside the elements of ``_SKIP_TAGS``."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack: list[bool] = []  # per open element: does it hide its text?
        self.chunks: list[tuple[int, str]] = []
        self.tags: list[str] = []
        self.em_depth = 0
        self.em_text: list[str] = []  # the text of each <em> of the prose
        self.em_lines: list[int] = []

    def handle_starttag(self, tag, attrs):
        if tag in _VOID:
            return
        classes = set((dict(attrs).get("class") or "").split())
        # a cross-reference's text is a name: a role or backtick in it is raw markup too
        hidden = (tag in _SKIP_TAGS and "xref" not in classes) or bool(classes & _SKIP_CLASSES)
        self.stack.append(hidden or (bool(self.stack) and self.stack[-1]))
        self.tags.append(tag)
        if tag == "em" and not self.stack[-1] and "sig-param" not in classes:
            if not self.em_depth:
                self.em_text.append("")
                self.em_lines.append(self.getpos()[0])
            self.em_depth += 1

    def handle_startendtag(self, tag, attrs):
        pass

    def handle_endtag(self, tag):
        if tag not in _VOID and self.stack:
            self.stack.pop()
            if self.tags.pop() == "em" and self.em_depth:
                self.em_depth -= 1

    def handle_data(self, data):
        if not (self.stack and self.stack[-1]) and data.strip():
            self.chunks.append((self.getpos()[0], data))
            if self.em_depth:
                self.em_text[-1] += data


_FORMULA_EM = re.compile(r"[≤≥=|]")


def raw_markup(html: str) -> list[tuple[int, str]]:
    """(line, text) of each piece of rendered prose of ``html`` holding raw markup, and of each
    emphasis made of a formula (``θ′_max … δ_max``: the underscores became italics)."""
    parser = _Text()
    parser.feed(html)
    found = [(line, " ".join(text.split())[:120]) for line, text in parser.chunks if _RAW.search(text)]
    found += [(line, "emphasis made of a formula: " + " ".join(text.split())[:100])
              for line, text in zip(parser.em_lines, parser.em_text) if _FORMULA_EM.search(text)]
    return found


_ITEM = re.compile(r"^(\s*)([+*-])\s+(\S+)")
_LIST_LINE = re.compile(r"^\s*(?:[+*-]|\d+[.)])\s+")
_FORMULA_WORD = re.compile(r"[_|=^²³⁴≤≥∑Σ∫]")


def formula_list_items(markdown: str) -> list[tuple[int, str]]:
    """(line number, line) of each Markdown line that becomes a list item although it continues a
    formula: a bullet right after a line of running text, whose first word looks like math."""
    found = []
    lines = markdown.splitlines()
    fence = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        if stripped.startswith(("```", "~~~", "$$")):
            mark = stripped[:3] if not stripped.startswith("$$") else "$$"
            if fence is None:
                fence = mark
                if mark == "$$" and len(stripped) > 2 and stripped.rstrip().endswith("$$"):
                    fence = None  # $$ ... $$ on one line
            elif fence == mark:
                fence = None
            continue
        if fence == "$$" and stripped.rstrip().endswith("$$"):
            fence = None
            continue
        if fence or i == 0:
            continue
        m = _ITEM.match(line)
        if not m:
            continue
        before = lines[i - 1]
        if not before.strip() or _LIST_LINE.match(before) or before.lstrip().startswith(("#", "|", ">")):
            continue
        if len(m.group(1)) < len(before) - len(before.lstrip()):
            continue  # an item of an enclosing list after an item's continuation line
        word = m.group(3)
        if m.group(2) == "+" or _FORMULA_WORD.search(word):
            found.append((i + 1, line.strip()))
    return found


def _source_read(app, docname, source):
    path = Path(app.env.doc2path(docname))
    if path.suffix != ".md":
        return
    for line, text in formula_list_items(source[0]):
        logger.warning("a formula line became a list item (join it to the line before, or use "
                       "math): %r", text, location=(docname, line), type="pga", subtype="render")


def _build_finished(app, exception):
    if exception is not None or app.builder.format != "html":
        return
    out = Path(app.outdir)
    # (page, text) of faults another change is fixing: reported as information; an entry whose
    # fault is gone is a warning, so the list cannot outlive its faults
    expected = {tuple(e) for e in app.config.pga_expected_render_faults}
    seen = set()
    for page in sorted(out.rglob("*.html")):
        rel = page.relative_to(out).as_posix()
        if rel.startswith("_modules/"):  # highlighted source code
            continue
        for line, text in raw_markup(page.read_text(encoding="utf-8")):
            known = {e for e in expected if e[0] == rel and e[1] in text}
            if known:
                seen |= known
                logger.info("raw markup in %s, line %d (expected): %r", rel, line, text)
                continue
            logger.warning("raw markup in the rendered page %s, line %d: %r", rel, line, text,
                           type="pga", subtype="render")
    for page, text in sorted(expected - seen):
        logger.warning("pga_expected_render_faults names %r on %s, which is gone: remove it", text, page,
                       type="pga", subtype="render")


def setup(app):
    """Register the checks (Sphinx extension entry point)."""
    app.add_config_value("pga_expected_render_faults", [], "env")
    app.connect("source-read", _source_read)
    app.connect("build-finished", _build_finished)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
