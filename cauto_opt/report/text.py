"""Text given to matplotlib: user strings (design, study and load-case names) shown as typed.

Matplotlib parses ``$...$`` as mathtext, so a design named ``a$\\frac{$b`` breaks a title, and with
it a whole figure or report. :func:`plain_matplotlib_text` turns mathtext off for the process (no
figure of the package uses it; symbols are Unicode, e.g. θ and φ); :func:`mpl_text` escapes a string
for a process that keeps mathtext on.

Matplotlib's own tick labels of log axes are mathtext (``$\\mathdefault{10^{1}}$``), which the
process-wide switch would print literally: :class:`UnicodeLogFormatter` writes them as plain
Unicode (``10¹``, ``2×10⁻³``), and :func:`plain_tick_labels` puts it on every log axis of a figure
(:func:`cauto_opt.report.figures.save_figure` does so before saving).
"""

from __future__ import annotations

import re
from typing import Any

from matplotlib.ticker import LogFormatterMathtext, LogFormatterSciNotation

__all__ = ["UnicodeLogFormatter", "mathtext_to_unicode", "mpl_text", "plain_matplotlib_text", "plain_tick_labels"]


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


_SUPERSCRIPT = str.maketrans("0123456789-+.", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁺·")
_POWER = re.compile(r"\^\{([^}]*)\}")


def mathtext_to_unicode(label: str) -> str:
    """A tick label of matplotlib's log formatters as plain text: ``$\\mathdefault{10^{-3}}$`` ->
    ``10⁻³``, ``$\\mathdefault{2\\times10^{1}}$`` -> ``2×10¹``, ``$\\mathdefault{0.1}$`` -> ``0.1``."""
    s = label.strip()
    if not (s.startswith("$") and s.endswith("$")):
        return label
    s = s[1:-1]
    m = re.fullmatch(r"\\mathdefault\{(.*)\}", s)
    if m:
        s = m.group(1)
    s = s.replace(r"\times", "×").replace("-", "−")
    s = _POWER.sub(lambda g: g.group(1).replace("−", "-").translate(_SUPERSCRIPT), s)
    return s.replace("\\", "")


class UnicodeLogFormatter(LogFormatterSciNotation):
    """Log-axis tick labels as plain Unicode text (``10¹``): readable with mathtext off."""

    def __call__(self, x: float, pos: int | None = None) -> str:
        return mathtext_to_unicode(super().__call__(x, pos))


def plain_tick_labels(fig: Any) -> None:
    """Replace matplotlib's mathtext log formatters on every axis of ``fig`` (colour bars included)
    by :class:`UnicodeLogFormatter`, keeping their base and which ticks they label."""
    for ax in fig.get_axes():
        for axis in (ax.xaxis, ax.yaxis):
            for get, put in ((axis.get_major_formatter, axis.set_major_formatter), (axis.get_minor_formatter, axis.set_minor_formatter)):
                f = get()
                if isinstance(f, LogFormatterMathtext) and not isinstance(f, UnicodeLogFormatter):
                    g = UnicodeLogFormatter(base=f._base, labelOnlyBase=f.labelOnlyBase, minor_thresholds=f.minor_thresholds,
                                            linthresh=f._linthresh)  # fmt: skip
                    put(g)
