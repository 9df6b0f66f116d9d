"""Sphinx extension: search results with snippets when the site is opened from the file system.

Sphinx's search page shows, under each result, a snippet of the page around the search words; it
fetches the page to cut it from, and a browser refuses ``fetch`` of a ``file://`` URL. At
``build-finished`` this extension writes ``_static/pga_search_text.js``: the text of the main
content of every page, and a ``fetch`` that answers requests for those pages from it (every
other request goes to the browser's ``fetch``). Only the search page loads it.
"""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

SCRIPT = "pga_search_text.js"
_SKIP = {"script", "style"}
_BLOCK = {"p", "div", "li", "h1", "h2", "h3", "h4", "h5", "h6", "td", "th", "dt", "dd", "section",
          "pre", "tr", "table", "figcaption", "blockquote", "article"}


class _MainText(HTMLParser):
    """The text inside the element with ``role="main"``, without scripts and header links."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.depth = 0  # > 0 inside the main element
        self.skip = 0  # > 0 inside an element whose text is not content
        self.parts: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag in ("br", "img", "hr", "meta", "link", "input", "wbr"):
            return
        attrs = dict(attrs)
        if tag in _BLOCK:
            self.parts.append(" ")
        if self.depth:
            self.depth += 1
            if self.skip or tag in _SKIP or "headerlink" in (attrs.get("class") or ""):
                self.skip += 1
        elif attrs.get("role") == "main":
            self.depth = 1

    def handle_endtag(self, tag):
        if tag in ("br", "img", "hr", "meta", "link", "input", "wbr") or not self.depth:
            return
        if tag in _BLOCK:
            self.parts.append(" ")
        self.depth -= 1
        if self.skip:
            self.skip -= 1

    def handle_data(self, data):
        if self.depth and not self.skip:
            self.parts.append(data)


def page_text(html: str) -> str:
    """The words of the main content of a built page, on one line."""
    parser = _MainText()
    parser.feed(html)
    return " ".join("".join(parser.parts).split())


_JS = """// Written by docs/_ext/pga_search.py: page texts for the snippets of search results.
window.PGA_PAGE_TEXT = %s;
(() => {
  const browserFetch = window.fetch ? window.fetch.bind(window) : null;
  window.fetch = (resource, options) => {
    const url = String(resource);
    const root = document.documentElement.dataset.content_root || "";
    const page = (url.startsWith(root) ? url.slice(root.length) : url).split("#")[0];
    const text = window.PGA_PAGE_TEXT[page];
    if (text !== undefined) {
      const main = document.createElement("div");
      main.setAttribute("role", "main");
      main.textContent = text;
      return Promise.resolve(new Response(main.outerHTML, {headers: {"Content-Type": "text/html"}}));
    }
    return browserFetch(resource, options);
  };
})();
"""


def _page_context(app, pagename, templatename, context, doctree):
    if pagename == "search":
        app.add_js_file(SCRIPT)


def _build_finished(app, exception):
    if exception is not None or app.builder.format != "html":
        return
    out = Path(app.outdir)
    texts = {}
    for page in sorted(out.rglob("*.html")):
        rel = page.relative_to(out).as_posix()
        if rel.startswith("_") or rel in ("search.html", "genindex.html", "py-modindex.html"):
            continue
        texts[rel] = page_text(page.read_text(encoding="utf-8"))
    static = out / "_static"
    static.mkdir(exist_ok=True)
    (static / SCRIPT).write_text(_JS % json.dumps(texts, ensure_ascii=False), encoding="utf-8")


def setup(app):
    """Register the page texts (Sphinx extension entry point)."""
    app.connect("html-page-context", _page_context)
    app.connect("build-finished", _build_finished)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
