"""Report section of the ``experiment_recording`` extra: the paper's experiment from a recording.

Drawn from the stored :class:`~cauto_opt.study.artifacts.ExperimentRecording` and the PNGs the
extra wrote (``experiment/`` of the results directory); nothing is simulated or drawn here.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path

from cauto_opt.study.artifacts import ExperimentRecording

__all__ = ["EMPTY_CELL", "experiment_figures", "experiment_html"]

#: Shown for a Table 3 cell that is not available (stored as "").
EMPTY_CELL = "\u2014"


def _e(x: object) -> str:
    return html.escape(str(x))


def experiment_figures(art: ExperimentRecording, directory: Path) -> list[tuple[str, Path]]:
    """(caption, PNG path) of the section's figures, in the paper's order (paths under ``directory``)."""
    return [(f.caption, Path(directory) / f.file) for f in art.figures]


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    th = "".join(f'<th class="{"l" if i == 0 else ""}">{_e(h)}</th>' for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i == 0 else ""}">{_e(c) if c != "" else EMPTY_CELL}</td>'
                                    for i, c in enumerate(r)) + "</tr>" for r in rows)  # fmt: skip
    return f'<table class="experiment-table3"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>'


def _figure(caption: str, png: Path, rel: str) -> str:
    if not png.is_file():
        return f"<p><em>Figure not found: {_e(rel)} ({_e(caption)}); run the study again to remake it.</em></p>"
    data = base64.b64encode(png.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{_e(caption)}" src="data:image/png;base64,{data}">'
            f'<figcaption>{_e(caption)} (file: <a href="{_e(rel)}">PNG</a>)</figcaption></figure>')  # fmt: skip


def experiment_html(art: ExperimentRecording, figures: Sequence[tuple[str, Path]]) -> str:
    """The section: its title, the board that ran, the paragraphs (escaped), Table 3 ("" shown as an
    em dash), the figures with their captions, and the files written."""
    parts = [f'<h2 id="experiment-recording">{_e(art.title)}</h2>', f"<p>{_e(art.board)}</p>"]
    parts += [f"<p>{_e(p)}</p>" for p in art.paragraphs]
    parts.append("<p>Table 3 of the paper beside the recording, the model and the twin:</p>")
    parts.append(_table(art.table_header, art.table_rows))
    parts += [_figure(c, p, f.file) for (c, p), f in zip(figures, art.figures, strict=False)]
    files = ", ".join(f'<a href="{_e(v)}">{_e(k)}</a>' for k, v in art.files.items())
    if files:
        parts.append(f"<p>Files: {files}.</p>")
    return "\n".join(parts)
