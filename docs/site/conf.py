"""Sphinx configuration of the cauto_opt API reference (built offline: ``make docs``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parents[1]))  # the source tree, also when the package is not installed
os.environ.setdefault("MPLBACKEND", "Agg")

project = "cauto_opt"
author = "cauto_opt authors"
try:
    from importlib.metadata import version as _version

    release = _version("cauto-opt")
except Exception:  # a source tree that is not installed
    release = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "cli_reference",
]

exclude_patterns = ["_build"]
# option names such as --csv stay as typed (no en dashes)
smartquotes = False
html_theme = "alabaster"
html_static_path: list[str] = []
html_title = f"cauto_opt {release}"
templates_path: list[str] = []

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
autodoc_class_signature = "separated"
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False
# Shapes in numpy-style type fields, e.g. "ndarray, shape (nq,)", are turned into cross-references;
# "nq" matches attributes of two classes (BackboneModel.nq, CoordinateLayout.nq), which is harmless:
# an ambiguous reference is not an error in a shape.
suppress_warnings = ["ref.python"]

#: Docstrings in modules this site may not edit yet that still make docutils warn, as
#: (object, reason). Each is left out of the reference until its docstring is fixed
#: (see ``_skip_listed`` below).
SKIP_OBJECTS: dict[str, str] = {}


def _skip_listed(app, what, name, obj, skip, options):  # noqa: ANN001, ANN202
    qualname = f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', name)}"
    if qualname in SKIP_OBJECTS or name in SKIP_OBJECTS:
        return True
    return None


def _exports_rst() -> str:
    """A table of the names ``cauto_opt`` exports, each linked to where it is documented."""
    import cauto_opt

    rows = []
    for name in sorted(cauto_opt._EXPORTS):
        module = cauto_opt._EXPORTS[name]
        obj = getattr(cauto_opt, name)
        role = "class" if isinstance(obj, type) else "func" if callable(obj) else "data"
        summary = ((getattr(obj, "__doc__", None) or "").strip().splitlines() or [""])[0] if role != "data" else ""
        rows.append((f":py:{role}:`{name} <{module}.{name}>`", f"``{module}``", summary.replace("|", "\\|")))
    lines = [".. list-table::", "   :header-rows: 1", "   :widths: 25 30 45", "",
             "   * - name", "     - defined in", "     - summary"]
    for a, b, c in rows:
        lines += [f"   * - {a}", f"     - {b}", f"     - {c}"]
    return "\n".join(lines) + "\n"


def _source_read(app, docname, source):  # noqa: ANN001, ANN202
    marker = ".. cauto-opt-exports-here"
    if docname == "api/toplevel" and marker in source[0]:
        source[0] = source[0].replace(marker, _exports_rst())


def setup(app):  # noqa: ANN001, ANN201
    app.connect("autodoc-skip-member", _skip_listed)
    app.connect("source-read", _source_read)
