"""The main job's report section "The paper's experiment from a recording": its data from a recording.

:func:`experiment_section` analyses a recording, writes its figures and tables into a directory and
returns an :class:`ExperimentSection`: everything a report needs to show the section (title,
paragraphs, Table 3 as header + rows of text cells, the figures with captions, the JSON summary)
without importing this package's analysis types.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cauto_opt.experiment.analysis import analyse_recording
from cauto_opt.experiment.figures import FIGURES
from cauto_opt.experiment.signals import DerivativeFilter
from cauto_opt.experiment.tables import row_cells, write_outputs
from cauto_opt.model.design import Design

__all__ = ["TABLE3_HEADER", "ExperimentSection", "experiment_section"]

TABLE3_HEADER = ("quantity", "unit", "paper", "recording", "model (quasi-static)", "twin", "recording − model", "recording − twin")


@dataclass(frozen=True)
class ExperimentSection:
    """A report section's data.

    Attributes
    ----------
    title : str
    paragraphs : tuple of str
        Plain text (no markup), in order.
    table_header : tuple of str
    table_rows : tuple of tuple of str
        Table 3: one row per quantity, cells as text ("" = not available).
    figures : tuple of (Path, str)
        PNG files (in ``directory``) and their captions, in the paper's order.
    files : dict
        ``table_md``, ``table_csv``, ``summary_json`` paths.
    summary : dict
        JSON-ready figures (:meth:`~cauto_opt.experiment.analysis.ExperimentResult.summary`).
    """

    title: str
    paragraphs: tuple[str, ...]
    table_header: tuple[str, ...]
    table_rows: tuple[tuple[str, ...], ...]
    figures: tuple[tuple[Path, str], ...]
    files: dict[str, Path]
    summary: dict[str, Any]


def experiment_section(recording: str | Path, design: Design, directory: str | Path, flt: DerivativeFilter | None = None,
                       twin: bool = True) -> ExperimentSection:  # fmt: skip
    """Analyse ``recording`` with ``design``, write the figures and tables into ``directory``, return the section.

    Raises
    ------
    InputError
        The recording is malformed (names the file, line and field).
    """
    res = analyse_recording(design, recording, flt, twin=twin)
    files = write_outputs(res, directory)
    prov = dict(res.provenance)
    where = ", ".join(f"{k} {prov[k]}" for k in ("port", "firmware", "protocol", "start_utc") if k in prov)
    paragraphs = [
        f"The paper's experiment (its Figs. 8–12 and Table 3) reproduced from the recording {Path(res.source).name}"
        + (f" ({where})" if where else "") + f": {res.samples} samples at {res.sample_rate_hz:.4g} Hz"
        + (f", {res.lost_samples} lost" if res.lost_samples else "") + ".",
        f"Beside the recording: the model (the project's statics of each recorded command, quasi-static) and the twin "
        f"(MuJoCo replay of the same commands), both with design {res.design_name}. Angular accelerations: "
        f"{res.filter_text}; the peaks depend on that window (table in {files['table_md'].name}).",
    ]
    if "orientation" in prov:
        paragraphs.append(f"Orientation: {prov['orientation']}.")
    paragraphs += [f"Note: {n}." for n in res.notes]
    figs = tuple((files["figures"][stem], caption) for stem, caption in FIGURES.items())
    return ExperimentSection(
        title="The paper's experiment from a recording",
        paragraphs=tuple(paragraphs),
        table_header=TABLE3_HEADER,
        table_rows=tuple(tuple(row_cells(r)) for r in res.table),
        figures=figs,
        files={k: v for k, v in files.items() if k != "figures"},
        summary=res.summary(),
    )
