"""The self-contained HTML report: figures embedded as base64 PNG, no external resources.

Links to the PNG/SVG/CSV files next to the report are relative (``figures/...``, ``tables/...``); the
report itself opens offline without them.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cauto_opt.study.evaluate import Evaluation
from cauto_opt.study.methods import StudyResults
from cauto_opt.study.metrics import METRICS, Metric
from cauto_opt.study.schema import Study

__all__ = ["render_html"]

_MAX_PARETO_ROWS = 50
_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .6em 0; font-size: .92em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #555; }
pre { background: #f7f7f7; padding: .8em; overflow-x: auto; font-size: .85em; }
.note { color: #555; font-size: .9em; }
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return str(v)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], left_cols: int = 1) -> str:
    th = "".join(f'<th class="{"l" if i < left_cols else ""}">{_e(h)}</th>' for i, h in enumerate(header))
    body = []
    for r in rows:
        body.append("<tr>" + "".join(f'<td class="{"l" if i < left_cols else ""}">{_e(_fmt(c))}</td>' for i, c in enumerate(r)) + "</tr>")
    return f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _metric_cell(ev: Evaluation | None, metric: Metric) -> Any:
    if ev is None or metric.value not in ev.result.metrics:
        return "-"
    return METRICS[metric].display(float(ev.result.metrics[metric.value]))


def _best_vs_baseline(study: Study, res: StudyResults) -> str:
    rows: list[list[Any]] = []
    for v in study.variables:
        rows.append([v.field, "as named", res.baseline.values.get(v.field, "-") if res.baseline else "-",
                     res.best.values.get(v.field, "-") if res.best else "-"])  # fmt: skip
    shown = list(dict.fromkeys([o.metric for o in study.objectives] + [c.metric for c in study.constraints] + list(Metric)))
    for m in shown:
        if (res.baseline and m.value in res.baseline.result.metrics) or (res.best and m.value in res.best.result.metrics):
            rows.append([m.value, METRICS[m].display_unit, _metric_cell(res.baseline, m), _metric_cell(res.best, m)])
    return _table(["quantity", "unit", "baseline (prototype)", "best"], rows, left_cols=2)


def _figure(caption: str, png: Path, directory: Path) -> str:
    data = base64.b64encode(png.read_bytes()).decode("ascii")
    rel_png = png.relative_to(directory).as_posix()
    rel_svg = png.with_suffix(".svg").relative_to(directory).as_posix()
    return (
        f'<figure><img alt="{_e(caption)}" src="data:image/png;base64,{data}">'
        f'<figcaption>{_e(caption)} (files: <a href="{_e(rel_png)}">PNG</a>, <a href="{_e(rel_svg)}">SVG</a>)</figcaption></figure>'
    )


def _constraints_text(study: Study) -> str:
    if not study.constraints:
        return "none"
    parts = []
    for c in study.constraints:
        lo = "" if c.min is None else f"{c.min:g} <= "
        hi = "" if c.max is None else f" <= {c.max:g}"
        parts.append(f"{lo}{c.metric.value}{hi}")
    return "; ".join(parts)


def _pareto_table(study: Study, res: StudyResults) -> str:
    if len(study.objectives) < 2 or not res.pareto:
        return ""
    header = [v.field for v in study.variables] + [f"{o.metric.value} [{METRICS[o.metric].display_unit}]" for o in study.objectives]
    rows = [
        [e.values.get(v.field, "-") for v in study.variables] + [_metric_cell(e, o.metric) for o in study.objectives]
        for e in res.pareto[:_MAX_PARETO_ROWS]
    ]
    note = f'<p class="note">{len(res.pareto)} non-dominated designs'
    note += f", first {_MAX_PARETO_ROWS} shown" if len(res.pareto) > _MAX_PARETO_ROWS else ""
    return "<h2>Pareto front</h2>" + note + ".</p>" + _table(header, rows, left_cols=0)


def _extras_html(artifacts: Mapping[str, Any], section_figures: Mapping[str, Sequence[tuple[str, Path]]], directory: Path) -> str:
    from cauto_opt.report.extra_figures import extras_html
    from cauto_opt.report.twin_sections import sections_html

    return extras_html(artifacts) + "\n" + sections_html(artifacts, section_figures, lambda c, p: _figure(c, p, directory))


def render_html(
    study: Study,
    res: StudyResults,
    summary: Mapping[str, Any],
    figures: Sequence[tuple[str, Path]],
    tables: Sequence[Path],
    artifacts: Mapping[str, Any],
    directory: Path,
    section_figures: Mapping[str, Sequence[tuple[str, Path]]] | None = None,
) -> str:
    """The report as one HTML string (``section_figures``: figures shown inside the extras' sections)."""
    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_e(study.title)}</title>",
             f"<style>{_CSS}</style></head><body>", f"<h1>{_e(study.title)}</h1>"]  # fmt: skip
    if study.description:
        parts.append(f"<p>{_e(study.description)}</p>")
    parts.append(
        _table(
            ["item", "value"],
            [
                ["study", study.name],
                ["method", study.method.value],
                ["objectives", "; ".join(f"{o.sense.value} {o.metric.value}" for o in study.objectives)],
                ["constraints", _constraints_text(study)],
                ["load cases", "; ".join(lc.name for lc in study.load_cases) or "none"],
                ["designs evaluated", summary["n_evaluations"]],
                ["feasible", summary["n_feasible"]],
                ["pose grid per design (theta x phi)", f"{study.evaluation.n_theta} x {study.evaluation.n_phi}"],
            ],
            left_cols=2,
        )
    )
    parts.append("<h2>Best design against the baseline</h2>")
    if res.best is None:
        parts.append('<p class="note">No evaluated design satisfies every constraint.</p>')
    parts.append(_best_vs_baseline(study, res))
    gains = summary.get("gain_over_baseline") or {}
    for name, g in gains.items():
        rel = "" if g.get("relative") is None else f" ({100 * g['relative']:+.1f} %)"
        info = METRICS[Metric(name)]
        parts.append(
            f'<p>{_e(name)}: baseline {info.display(g["baseline"]):.4g} {_e(info.display_unit)}, best '
            f'{info.display(g["best"]):.4g} {_e(info.display_unit)}{_e(rel)}.</p>'
        )
    parts.append("<h2>Figures</h2>")
    parts.extend(_figure(c, p, directory) for c, p in figures)
    parts.append(_pareto_table(study, res))
    parts.append(_extras_html(artifacts, section_figures or {}, directory))
    parts.append("<h2>Tables</h2><ul>")
    parts.extend(f'<li><a href="{_e(p.relative_to(directory).as_posix())}">{_e(p.name)}</a></li>' for p in tables)
    parts.append('<li><a href="summary.json">summary.json</a></li></ul>')
    parts.append("<h2>Study definition</h2><pre>" + _e(study.source_text) + "</pre>")
    prov = summary["provenance"]
    parts.append("<h2>Provenance</h2>")
    prov_rows = [["git commit", prov["git_commit"]], ["study file SHA-256", prov["study_file_sha256"]],
                 ["python", prov["python"]], ["platform", prov["platform"]],
                 ["evaluation CPU time (sum over designs)", f"{prov['evaluation_cpu_s_total']:.2f} s"],
                 ["report built (UTC)", prov["report_built_utc"]]]  # fmt: skip
    prov_rows += [[f"package {k}", v] for k, v in prov["packages"].items()]
    parts.append(_table(["item", "value"], prov_rows, left_cols=2))
    run_rows = [
        [r["started_utc"], r["executor"], r["n_tasks"], r["n_stored_before"], r["n_computed"],
         "killed / interrupted" if not r["completed"] else f"{r['wall_s']:.2f} s"]  # fmt: skip
        for r in prov["runs"]
    ]
    parts.append(_table(["run started (UTC)", "executor", "tasks", "stored before", "computed", "wall time"], run_rows, left_cols=2))
    parts.append("</body></html>")
    return "\n".join(p for p in parts if p)
