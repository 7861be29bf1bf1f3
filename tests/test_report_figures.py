"""Report figures and section text as a reader sees them: tick labels read back from the drawn
Text objects, legend colours per limit family, section titles, the payload sweep's wording and the
twin animation's frames."""

import re
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

REPORT = Path(__file__).resolve().parents[1] / "cauto_opt" / "report"


def _figures_drawn(monkeypatch):
    figs = []
    real_close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (figs.append(fig), real_close(fig)))
    return figs


def _tick_texts(fig):
    fig.canvas.draw()
    out = []
    for ax in fig.get_axes():
        for axis in (ax.xaxis, ax.yaxis):
            out += [t.get_text() for t in axis.get_majorticklabels() + axis.get_minorticklabels()]
    return [t for t in out if t]


# ------------------------------------------------------------------- log-axis tick labels


def test_mathtext_log_labels_become_unicode():
    """Matplotlib's own log formatter output (its mathtext strings, the reference) as plain text."""
    from cauto_opt.report.text import mathtext_to_unicode

    assert mathtext_to_unicode(r"$\mathdefault{10^{1}}$") == "10¹"
    assert mathtext_to_unicode(r"$\mathdefault{10^{-3}}$") == "10⁻³"
    assert mathtext_to_unicode(r"$\mathdefault{2\times10^{-1}}$") == "2×10⁻¹"
    assert mathtext_to_unicode("a$b") == "a$b"  # not a mathtext label: as typed


def test_shaped_figure_log_ticks_are_plain_text_with_mathtext_off(monkeypatch, tmp_path):
    """With mathtext off (user names shown as typed) the residual-sway axis still reads 10⁻², 10⁰ ...:
    the tick labels read back from the drawn figure hold no '$' and no 'mathdefault', and the decades
    are those of the data (1e-3 .. 10 mm)."""
    from cauto_opt.report.text import plain_matplotlib_text
    from cauto_opt.report.twin_sections import _plot_shaped

    t = np.linspace(0.0, 2.0, 50)
    series = {k: {"sway_time_s": t, "sway_mm": np.logspace(1, -3, 50) * f, "time_s": t, "min_tension_N": np.full(50, 3.0)}
              for k, f in (("none", 1.0), ("auto", 0.1))}  # fmt: skip
    sh = {"shaper": {"kind": "zvd"}, "series": series, "rows": {"none": {"stop_s": 0.5}, "auto": {"stop_s": 0.6}}, "tension_min_N": 0.5}
    with matplotlib.rc_context():
        plain_matplotlib_text()
        figs = _figures_drawn(monkeypatch)
        _plot_shaped(sh, tmp_path)
        labels = _tick_texts(figs[0])
    assert labels and not [s for s in labels if "$" in s or "mathdefault" in s], labels
    sway_ticks = [t.get_text() for t in figs[0].axes[0].get_yticklabels() if t.get_text()]
    assert "10⁻²" in sway_ticks and "10⁰" in sway_ticks, sway_ticks


def test_save_figure_makes_any_log_axis_plain(tmp_path):
    """A log axis drawn by any report figure (and a log colour bar) is saved with plain labels."""
    from matplotlib.colors import LogNorm

    from cauto_opt.report.figures import save_figure
    from cauto_opt.report.text import UnicodeLogFormatter, plain_matplotlib_text

    with matplotlib.rc_context():
        plain_matplotlib_text()
        fig, ax = plt.subplots()
        mesh = ax.pcolormesh(np.logspace(0, 3, 16).reshape(4, 4), norm=LogNorm())
        cb = fig.colorbar(mesh)
        ax.set_xscale("log")
        ax.set_title("design a$\\frac{$b")  # a user name: shown as typed
        save_figure(fig, tmp_path, "x")
        labels = _tick_texts(fig)
        assert isinstance(cb.ax.yaxis.get_major_formatter(), UnicodeLogFormatter)
        assert ax.get_title() == "design a$\\frac{$b"
    assert not [s for s in labels if "$" in s or "mathdefault" in s], labels
    assert "10²" in labels


# ------------------------------------------------------------------- section text


_ISSUE = re.compile(r"issue\s*-?\s*\d+", re.IGNORECASE)


def test_report_text_names_no_issue_numbers():
    """No report module writes an internal issue number into the report (its source, every string)."""
    for path in REPORT.glob("*.py"):
        if path.name in ("measure.py", "readme.py"):  # the README's generator, not the report
            continue
        hits = _ISSUE.findall(path.read_text(encoding="utf-8"))
        assert not hits, (path.name, hits)


def test_section_titles_without_issue_numbers():
    from cauto_opt.report.twin_sections import _calibration_html, _shaped_html

    shaped = _shaped_html({"default_command": "cauto-opt trajectory", "design": "d", "default_error": "x"}, [], lambda c, p: "")
    cal = _calibration_html({"calibrated": False}, [], lambda c, p: "")
    assert "<h2>Shaped trajectories in the twin</h2>" in shaped
    assert "<h2>Calibrated design against the assumed one</h2>" in cal
    assert not _ISSUE.search(shaped + cal)
