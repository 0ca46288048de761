"""Sphinx configuration of masndo's documentation site.

Build it from the repository's root (the README's command)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Warnings are errors: a broken reference, a docstring numpydoc cannot
parse or a gallery example that fails stops the build.
"""

import os
import sys
from pathlib import Path

import masndo

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE / "_ext"))

import api_pages  # noqa: E402  (docs/_ext)
import measured  # noqa: E402

project = "masndo"
author = "the masndo developers"
copyright = "2026, the masndo developers"
release = masndo.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
    "error_table",
    "scenario_keys_table",
    "measured",
    "api_pages",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "gallery/*.ipynb", "gallery/*.py.md5",
                    "gallery/*.codeobj.json", "gallery/*.zip"]
templates_path = ["_templates"]
default_role = "py:obj"

# MyST: $...$ and $$...$$ math, labelled equations, ::: fences
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence",
                          "deflist", "substitution"]
# the measured figures the pages quote, {{ name }}, from the recorded runs
# of docs/measured/ (docs/_ext/measured.py)
myst_substitutions = measured.figures(measured.load("bench"))
myst_heading_anchors = 3

# API reference: one page per public name, the members of each module's
# __all__ (masndo's top level imports its names lazily; autosummary reads
# them through the module's __getattr__)
autosummary_generate = True
autosummary_ignore_module_all = False
autosummary_imported_members = True
# a class page documents its own members and those it inherits from
# masndo's internal bases (docs/_templates/autosummary/class.rst)
autosummary_context = {
    "internal_inherited": api_pages.internal_inherited(api_pages.public_names())}
autodoc_default_options = {"members": False}
autodoc_typehints = "none"          # numpydoc's sections give the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

# the gallery: examples/ run at build time, their figures embedded
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "gallery",
    "filename_pattern": r".*\.py$",
    "ignore_pattern": r"(__init__|_helpers)\.py$",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
    "plot_gallery": "True",
}
os.environ.setdefault("MPLBACKEND", "agg")

html_theme = "pydata_sphinx_theme"
html_title = f"masndo {release}"
html_static_path = []
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_show_sourcelink = False

# the API reference's pages, written from each public module's __all__
# (docs/_ext/api_pages.py) before autosummary reads them
api_pages.write(HERE / "api")
