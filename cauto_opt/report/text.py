"""Text given to matplotlib: user strings (design, study and load-case names) shown as typed.

Matplotlib parses ``$...$`` as mathtext, so a design named ``a$\\frac{$b`` breaks a title, and with
it a whole figure or report. :func:`plain_matplotlib_text` turns mathtext off for the process (no
figure of the package uses it; symbols are Unicode, e.g. θ and φ); :func:`mpl_text` escapes a string
for a process that keeps mathtext on. The CLI and the report call the first before plotting.
"""

from __future__ import annotations

from typing import Any

__all__ = ["mpl_text", "plain_matplotlib_text"]


def plain_matplotlib_text() -> None:
    """Show every matplotlib string as typed from now on (``text.parse_math = False``)."""
    import matplotlib

    matplotlib.rcParams["text.parse_math"] = False


def mpl_text(text: Any) -> str:
    """``text`` safe for a matplotlib title, label or legend: ``$`` escaped when mathtext is on."""
    import matplotlib

    s = str(text)
    if not matplotlib.rcParams.get("text.parse_math", True):
        return s
    return s.replace("$", r"\$")
