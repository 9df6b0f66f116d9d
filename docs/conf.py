"""Sphinx configuration of the pga-casadi documentation.

Build (warnings are errors; nothing is executed, the gallery shows committed figures and
outputs, recorded by ``python docs/gallery/run_examples.py``):

    python -m sphinx -W --keep-going -b html docs build/docs

then open build/docs/index.html in a browser (no server, no network needed).

The project's extensions (docs/_ext/): ``pga_api`` writes the API pages from ``__all__`` and
checks docstrings and the gallery; ``pga_render_checks`` fails the build on raw markup in the
rendered pages and on formula lines that became list items; ``pga_autolink`` links inline code
that names a documented object; ``pga_search`` gives search results their snippets offline.
"""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))  # the checkout's packages, not an installed copy
sys.path.insert(0, str(DOCS / "_ext"))

import pga_casadi  # noqa: E402

project = "pga-casadi"
author = "the pga-casadi developers"
copyright = "the pga-casadi developers, BSD-3-Clause"
release = pga_casadi.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx_design",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "pga_api",
    "pga_render_checks",
    "pga_autolink",
    "pga_search",
    "sphinx.ext.intersphinx",
]

# Python's own inventory, shipped (docs/_inventories/SOURCE.txt): int, str, pathlib.Path, ... link
# to docs.python.org without network at build time. CasADi, NumPy and Pinocchio publish no
# inventory that can be had offline: their types stay unlinked.
pga_autolink_skip = ["changelog"]  # it names the old names, which no longer exist

intersphinx_mapping = {"python": ("https://docs.python.org/3", "_inventories/python.inv")}

# Known docstring and render faults: each listed one is reported instead of failing the build,
# and the build fails once the fault is gone until its entry is removed (none now).
pga_expected_docstring_faults = []
pga_expected_render_faults = []

# primes (tau', q'') stay primes: no curly quotes; dashes and ellipses are still typeset
smartquotes_action = "De"

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_ext", "_static", "_inventories", "figures"]

# the guides stay plain Markdown (GitHub renders them too): headings get anchors for #links
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath", "colon_fence"]

autodoc_member_order = "bysource"
add_module_names = False  # the page title names the module
python_use_unqualified_type_names = True
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
autodoc_type_aliases = {
    "ArrayLike": "pga_casadi.algebra.ArrayLike",
    "Casadi": "pga_casadi.algebra.Casadi",
}
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_preprocess_types = True

html_theme = "furo"
html_title = f"pga-casadi {release}"
html_static_path = ["_static"]
# MathJax vendored (docs/_static/mathjax/SOURCE.txt): equations typeset without network access
mathjax_path = "mathjax/tex-svg-full.js"
html_css_files = ["pga.css"]
html_show_sourcelink = False
# the site is opened from the file system: no search index needs a server, but keep it small
html_copy_source = False
