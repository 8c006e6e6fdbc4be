"""Sphinx configuration of the sb3-dex documentation site.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (``pip install '.[docs]'``). The markdown pages of
``docs/`` are the site's Guide, Algorithms, Tasks and Benchmark sections (through myst-parser); the API section is
generated from the docstrings.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from sphinx.application import Sphinx

ROOT = Path(__file__).resolve().parent.parent
# a source checkout documents itself, installed or not
sys.path[:0] = [str(ROOT), str(ROOT / "envs")]

from sb3_dex.version import __version__  # noqa: E402

project = "sb3-dex"
author = "sb3-dex contributors"
copyright = "sb3-dex contributors"
release = __version__
version = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinx.ext.intersphinx",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "images"]

myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
# the docstrings follow SB3: Sphinx field lists (":param x:"); napoleon reads Google style too
napoleon_google_docstring = True
napoleon_numpy_docstring = False

intersphinx_mapping: dict[str, tuple[str, str | None]] = {}

try:
    import sphinx_rtd_theme  # noqa: F401

    html_theme = "sphinx_rtd_theme"
except ImportError:
    html_theme = "alabaster"
html_title = f"sb3-dex {__version__}"


def _copy_images(app: Sphinx, exception: Exception | None) -> None:
    """The markdown pages show pictures with raw ``<img>`` tags, which Sphinx does not collect: copy the folder."""
    if exception is None and app.builder.format == "html":
        shutil.copytree(Path(app.srcdir) / "images", Path(app.outdir) / "images", dirs_exist_ok=True)


def setup(app: Sphinx) -> None:
    app.connect("build-finished", _copy_images)
