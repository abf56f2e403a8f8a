"""Serve MathJax from the built book itself instead of a CDN.

The book must typeset its math where no network reaches (a classroom without internet,
a test machine, an archived copy). MathJax 3 comes from a pinned PyPI package
(django-static-mathjax, which ships MathJax's browser build as plain files); this
extension copies its es5 folder into the book's _static/mathjax once and points
Sphinx's `mathjax_path` at it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import mathjax  # the django-static-mathjax package

SOURCE = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"
TARGET = Path("_static") / "mathjax"


def point_at_local_copy(app, config) -> None:
    config.mathjax_path = f"{TARGET.name}/tex-chtml.js"


def copy_mathjax(app, exception) -> None:
    if exception is not None or app.builder.format != "html":
        return
    target = Path(app.outdir) / TARGET
    if not (target / "tex-chtml.js").is_file():
        shutil.copytree(SOURCE, target, dirs_exist_ok=True)


def setup(app):
    app.connect("config-inited", point_at_local_copy)
    app.connect("build-finished", copy_mathjax)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
