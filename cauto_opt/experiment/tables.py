"""Table 3 of the paper beside the recording, the model and the twin: Markdown, CSV and JSON files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from cauto_opt.experiment.analysis import ExperimentResult, Table3Row

__all__ = ["row_cells", "table3_markdown", "write_outputs", "write_table3_csv"]

_COLUMNS = ("quantity", "unit", "paper", "recording", "model", "twin", "recording_minus_model", "recording_minus_twin")


def _cell(x: float | None) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.4g}"


def row_cells(r: Table3Row) -> list[str]:
    """Table 3's cells of one row as text ("" where a value is not available)."""
    return [r.quantity, r.unit, r.paper_text, _cell(r.recording), _cell(r.model), _cell(r.twin),
            _cell(r.recording_minus_model), _cell(r.recording_minus_twin)]  # fmt: skip


def table3_markdown(res: ExperimentResult) -> str:
    """Table 3 (and the acceleration-window sensitivity) as Markdown."""
    head = ["quantity", "unit", "paper", "recording", "model (quasi-static)", "twin", "recording - model", "recording - twin"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c or "—" for c in row_cells(r)) + " |" for r in res.table]
    lines += ["", f"Recording: `{res.source}`, {res.samples} samples at {res.sample_rate_hz:.4g} Hz (clock: {res.clock})"
              + (f", {res.lost_samples} samples lost (counter gaps)" if res.lost_samples else "") + f"; predictions with design `{res.design_name}`.",
              f"Angular accelerations: {res.filter_text}.",
              "Model: the project's statics of each recorded command (no dynamics, no electrical power). "
              "Twin: MuJoCo replay of the recorded commands."]  # fmt: skip
    kinds = [f"{s.label}: {s.power_kind}" for s in (res.recording, res.twin) if s is not None and s.power_kind]
    if kinds:
        lines.append("Power: " + "; ".join(kinds) + ". The paper reports a peak below 15 W.")
    if res.sensitivity:
        lines += ["", "Largest accelerations of the recording by derivative window:", "",
                  "| window [ms] | samples | alpha_theta [rad/s^2] | alpha_z [rad/s^2] |", "|---|---|---|---|"]  # fmt: skip
        lines += [f"| {w * 1e3:.4g} | {k} | {a:.4g} | {z:.4g} |" for w, k, a, z in res.sensitivity]
    if res.notes:
        lines += ["", *[f"Note: {n}." for n in res.notes]]
    return "\n".join(lines) + "\n"


def write_table3_csv(res: ExperimentResult, path: str | Path) -> Path:
    p = Path(path)
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["key", *_COLUMNS])
        for r in res.table:
            w.writerow([r.key, *row_cells(r)])
    return p


def write_outputs(res: ExperimentResult, out: str | Path, figures: bool = True) -> dict[str, Any]:
    """Write ``table3.md``, ``table3.csv``, ``experiment.json`` and (``figures``) the five PNGs into ``out``.

    Returns the file paths: ``{"table_md", "table_csv", "summary_json", "figures": {stem: path}}``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "table3.md"
    md.write_text(table3_markdown(res), encoding="utf-8")
    csv_path = write_table3_csv(res, out / "table3.csv")
    figs: dict[str, Path] = {}
    if figures:
        from cauto_opt.experiment.figures import draw_figures

        figs = draw_figures(res, out)
    summary = {**res.summary(), "files": {"table_md": md.name, "table_csv": csv_path.name, "figures": {k: v.name for k, v in figs.items()}}}
    js = out / "experiment.json"
    js.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return {"table_md": md, "table_csv": csv_path, "summary_json": js, "figures": figs}
