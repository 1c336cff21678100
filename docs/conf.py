"""Sphinx configuration of the torch-lpmppi documentation.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html`` (the ``docs`` extra).
The tutorials are the repository's notebooks, copied into ``tutorials/`` at build time and executed
by myst-nb with a cache (``docs/_build/.jupyter_cache``): a rebuild re-executes only a changed
notebook.
"""

import os
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

import torch_lpmppi  # noqa: E402

project = "torch-lpmppi"
author = "The torch-lpmppi authors"
copyright = "the torch-lpmppi authors, MIT license"
release = version = torch_lpmppi.__version__

extensions = [
    "myst_nb",  # Markdown pages (myst-parser) and executed notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx.ext.mathjax",
]
source_suffix = {  # .rst first: autosummary writes its stub pages with the first suffix
    ".rst": "restructuredtext",
    ".md": "myst-nb",
    ".ipynb": "myst-nb",
}
root_doc = "index"
# A results folder's own report files (README.md, <study>.md) are data of its generated page
exclude_patterns = [
    "_build",
    "results/notes",
    "**/README.md",
    "results/*/gym.md",
    "results/*/smoothness.md",
    "results/*/overhead.md",
    "results/*/racing.md",
    "results/quadruped/*/quadruped.md",
    "results/quadruped_paper/*/quadruped.md",
    "**.ipynb_checkpoints",
    "tutorials/.gitignore",
]

# Markdown
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# API reference: autosummary pages from the docstrings; numpydoc renders their sections
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": True, "inherited-members": False, "show-inheritance": True}
autodoc_typehints = "none"  # numpydoc's Parameters section states the types and shapes
numpydoc_show_class_members = False  # autosummary lists the members
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Notebooks: executed once, cached; the small settings keep a cold build within minutes on 2 cores
nb_execution_mode = os.environ.get("LPMPPI_DOCS_EXECUTE", "cache")
nb_execution_cache_path = str(DOCS / "_build" / ".jupyter_cache")
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
for key, value in {
    "LPMPPI_NB_STEPS": "100",
    "LPMPPI_NB_SAMPLES": "64",
    "LPMPPI_NB_DURATION": "5.0",
    "LPMPPI_NB_SEEDS": "6",
    "LPMPPI_NB_MAX_STEPS": "300",
    "OMP_NUM_THREADS": "1",
}.items():
    os.environ.setdefault(key, value)
os.environ.pop("PYTHONPATH", None)  # the notebooks find the checkout themselves
os.environ.pop("MPLBACKEND", None)  # the kernel's inline backend puts the plots into the pages

# HTML
html_theme = "furo"
html_title = "torch-lpmppi"
html_static_path = []
suppress_warnings = ["myst.xref_missing"] if os.environ.get("LPMPPI_DOCS_LAX") else []


def _copy_notebooks(app):
    """The repository's notebooks become the tutorials (copied: ``notebooks/`` stays the source)."""
    out = DOCS / "tutorials"
    out.mkdir(exist_ok=True)
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        dst = out / nb.name
        if not dst.exists() or dst.read_bytes() != nb.read_bytes():
            shutil.copyfile(nb, dst)


def setup(app):
    app.connect("builder-inited", _copy_notebooks)
