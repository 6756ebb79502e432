"""Sphinx configuration of the spheral documentation.

Build with ``python -m sphinx -W -b html docs docs/_build`` (the ``docs`` extra installs
what it needs). The example gallery runs every ``examples/*.py`` script and shows the
plots it writes.
"""

import os
import sys
from pathlib import Path

import spheral

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS))

project = "spheral"
author = "the spheral developers"
copyright = "2026, the spheral developers"
version = release = spheral.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "matplotlib.sphinxext.plot_directive",
    "sphinx_gallery.gen_gallery",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.json", "auto_examples/*.md5",
                    "**.ipynb_checkpoints"]
root_doc = "index"
default_role = "py:obj"
nitpicky = False

# -- API reference ------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": True, "inherited-members": False,
                           "show-inheritance": True}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

intersphinx_mapping = {
    "python": ("https://docs.python.org/3", None),
    "numpy": ("https://numpy.org/doc/stable", None),
}
# no network in the test build: the mapping is only used when the inventories can be read
intersphinx_disabled_reftypes = ["*"]
intersphinx_timeout = 2
if os.environ.get("SPHERAL_DOCS_OFFLINE", "1") == "1":
    intersphinx_mapping = {}

# -- gallery ------------------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(DOCS.parent / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/[^_][^/]*\.py$",      # run every example, not only plot_*.py
    "image_scrapers": ("_gallery.written_png_scraper", "matplotlib"),
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    # every build runs every example, also those unchanged since the last build: the
    # gallery is the test that they still run with today's library
    "run_stale_examples": True,
    "only_warn_on_example_error": False,
    "capture_repr": (),
    "within_subsection_order": "FileNameSortKey",
    "reset_modules": ("matplotlib",),
}

# -- plots (the diagrams of the guide) ------------------------------------------------------
plot_include_source = False
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]

# -- HTML ---------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"spheral {release}"
html_static_path = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
}

# -- the API pages, written from the modules' __all__ ---------------------------------------
from _api import write_api_pages

write_api_pages(DOCS / "api")
