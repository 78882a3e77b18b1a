"""Sphinx configuration of the bvs_theory documentation.

Build: ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (warnings are errors).

The SymPy proof notebooks are jupytext "percent" scripts in the repository's top-level
``proofs/`` folder. They are copied into ``docs/proofs/_generated/`` (ignored by git) when this
file is read, before Sphinx looks for source files, and executed by myst-nb through jupytext
(``nb_custom_formats``), with results cached between builds (``nb_execution_mode = "cache"``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import bvs_theory

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent

# -- The proof notebooks ----------------------------------------------------------------------
#: Modules of proofs/ that are not proofs: the package marker, the runner, the shared helpers.
PROOF_SKIP = frozenset({"__init__.py", "run_all.py", "common.py"})
PROOF_SOURCES = REPO / "proofs"
PROOF_TARGET = DOCS / "proofs" / "_generated"


def copy_proofs() -> list[str]:
    """Copy ``proofs/*.py`` (but :data:`PROOF_SKIP`) into ``docs/proofs/_generated/``; return the names.

    A file is rewritten only when its content changed, so that myst-nb's cache and Sphinx's
    incremental build see unchanged notebooks as unchanged; a copy whose source is gone is removed.
    """
    PROOF_TARGET.mkdir(parents=True, exist_ok=True)
    names = sorted(p.name for p in PROOF_SOURCES.glob("*.py") if p.name not in PROOF_SKIP)
    for stale in PROOF_TARGET.glob("*.py"):
        if stale.name not in names:
            stale.unlink()
    for name in names:
        source, target = PROOF_SOURCES / name, PROOF_TARGET / name
        if not target.is_file() or target.read_bytes() != source.read_bytes():
            shutil.copyfile(source, target)
    return names


copy_proofs()

# -- Project ------------------------------------------------------------------------------------
project = "bvs_theory"
author = "the bvs_theory developers"
copyright = "2026, the bvs_theory developers"
release = bvs_theory.__version__
version = ".".join(release.split(".")[:2])

# -- Extensions -----------------------------------------------------------------------------------
extensions = [
    "myst_nb",  # MyST Markdown pages and executed notebooks (includes myst_parser)
    "numpydoc",
    "sphinxarg.ext",
    "sphinx_copybutton",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
]

# conf.py is a .py file in the source folder: without this it would be read as a notebook.
exclude_patterns = ["_build", "conf.py", "Thumbs.db", ".DS_Store"]

# -- MyST ----------------------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# -- myst-nb: the proof scripts as executed notebooks --------------------------------------------
nb_custom_formats = {".py": ["jupytext.reads", {"fmt": "py:percent"}]}
nb_execution_mode = "cache"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True

# -- autodoc, autosummary, numpydoc ----------------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
autosummary_generate = False
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False

# -- HTML ------------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"bvs_theory {release}"
html_static_path: list[str] = []
copybutton_prompt_text = r"\$ "
copybutton_prompt_is_regexp = True
