"""The self-contained HTML report: figures embedded as base64 PNG, no external resources.

Links to the PNG/SVG/CSV files next to the report are relative (``figures/...``, ``tables/...``); the
report itself opens offline without them. Interactive views (:mod:`cauto_opt.report.interactive`) sit
above their static figure, with the plotly.js library inline once in the page.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cauto_opt.report.labels import (
    key_heading,
    key_label,
    metric_heading,
    metric_label,
    metric_unit,
    metric_value_text,
    values_text,
)
from cauto_opt.report.tension_need import tension_limit_flag, tension_need_html
from cauto_opt.study.evaluate import Evaluation, TaskKind
from cauto_opt.study.methods import StudyResults, objective_value, scores
from cauto_opt.study.metrics import METRICS, Metric
from cauto_opt.study.schema import Sense, Study, box_max_key, box_min_key

__all__ = ["figure_html", "render_html"]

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
details.interactive { margin: 1em 0; } details.interactive summary { cursor: pointer; color: #555; font-size: .9em; }
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return str(v)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], left_cols: int = 1, left_last: bool = False) -> str:
    """An HTML table; the first ``left_cols`` columns (and the last with ``left_last``) left-aligned."""
    n = len(header)

    def cls(i: int) -> str:
        return "l" if i < left_cols or (left_last and i == n - 1) else ""

    th = "".join(f'<th class="{cls(i)}">{_e(h)}</th>' for i, h in enumerate(header))
    body = []
    for r in rows:
        body.append("<tr>" + "".join(f'<td class="{cls(i)}">{_e(_fmt(c))}</td>' for i, c in enumerate(r)) + "</tr>")
    return f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _metric_cell(ev: Evaluation | None, metric: Metric) -> Any:
    if ev is None or metric.value not in ev.result.metrics:
        return "-"
    value = METRICS[metric].display(float(ev.result.metrics[metric.value]))
    flag = tension_limit_flag(ev, metric)  # a tension limit needed above the design's own
    return value if flag is None else f"{_fmt(value)} ({flag})"


def _objective_cell(study: Study, ev: Evaluation | None, objective: Any) -> Any:
    """What ranks ``ev`` in ``objective`` (display units): the nominal metric, or its worst case over
    the uncertainty box for a study with ``robust = "worst_case"``."""
    if not study.worst_case:
        return _metric_cell(ev, objective.metric)
    v = math.nan if ev is None else objective_value(study, ev, objective)
    return "-" if math.isnan(v) else METRICS[objective.metric].display(v)


def _objective_heading(study: Study, objective: Any) -> str:
    return metric_heading(objective.metric) + (" (worst case)" if study.worst_case else "")


def _shown_metrics(study: Study) -> list[Metric]:
    return list(dict.fromkeys([o.metric for o in study.objectives] + [c.metric for c in study.constraints] + list(Metric)))


def _best_vs_baseline(study: Study, res: StudyResults) -> str:
    """Design variables and metrics: display label, display unit and value from one place
    (:mod:`cauto_opt.report.labels`); the last column names the SI column of the CSV tables."""
    rows: list[list[Any]] = []
    for v in study.variables:
        name, unit = key_label(v.field)
        rows.append([name, unit or "-", res.baseline.values.get(v.field, "-") if res.baseline else "-",
                     res.best.values.get(v.field, "-") if res.best else "-", v.field])  # fmt: skip
    for m in _shown_metrics(study):
        if (res.baseline and m.value in res.baseline.result.metrics) or (res.best and m.value in res.best.result.metrics):
            rows.append([metric_label(m), metric_unit(m) or "-", _metric_cell(res.baseline, m), _metric_cell(res.best, m), m.value])
    if study.worst_case:  # the worst case over the uncertainty box of the objectives (what the method ranks by)
        for o in study.objectives:
            key = box_min_key(o.metric) if o.sense is Sense.MAXIMIZE else box_max_key(o.metric)
            rows.append([metric_label(o.metric) + ", worst case over the uncertainty box", metric_unit(o.metric) or "-",
                         _objective_cell(study, res.baseline, o), _objective_cell(study, res.best, o), key])  # fmt: skip
    return _table(["quantity", "unit", "baseline (prototype)", "best", "CSV column (SI units)"], rows, left_cols=2)


#: Metric columns of the sweep table (objectives and constraints first); every metric is in the CSV.
_SWEEP_COLUMNS = 6


def _sweep_html(study: Study, res: StudyResults) -> str:
    """A load sweep (every variable a load or operating condition): the metrics at every sweep point,
    in the order of the swept values, with the baseline; no point is called the best design."""
    from cauto_opt.report.figures import sweep_metrics

    names = ", ".join(key_label(v.field)[0] for v in study.variables)
    points = [(e, f) for e, f in zip(res.evaluations, res.feasible, strict=True) if e.task.kind is not TaskKind.BASELINE]

    def order(t: tuple[Evaluation, bool]) -> tuple[Any, ...]:
        return tuple(str(t[0].values.get(v.field)) if v.categorical else float(t[0].values.get(v.field, math.nan)) for v in study.variables)

    points.sort(key=order)
    have = {k for e, _ in points for k in e.result.metrics}
    metrics = list(dict.fromkeys(sweep_metrics(study) + [m for m in _shown_metrics(study) if m.value in have]))[:_SWEEP_COLUMNS]
    header = [key_heading(v.field) for v in study.variables] + [metric_heading(m) for m in metrics] + ["constraints"]
    rows = []
    if res.baseline is not None:
        rows.append([f"{res.baseline.values.get(v.field, '-')} (baseline)" for v in study.variables]
                    + [_metric_cell(res.baseline, m) for m in metrics] + ["-"])  # fmt: skip
    for e, f in points:
        rows.append([e.values.get(v.field, "-") for v in study.variables] + [_metric_cell(e, m) for m in metrics]
                    + ["satisfied" if f else "violated"])  # fmt: skip
    text = (f"This study sweeps {names}: a load or operating condition the torso must bear, not a design choice. "
            "No point of the sweep is picked as an optimum; the table (and the figure of the sweep below) shows the "
            f"study's metrics against it, sweep points in order of {names}, the baseline first. Where the objectives of "
            "the study file rank the points (for the figures of one chosen point, e.g. the binding limits and the maps), "
            "the point they rank first is called the first-ranked sweep point.")  # fmt: skip
    return "\n".join(["<h2>The sweep: metrics against the swept load</h2>", f"<p>{_e(text)}</p>",
                      _table(header, rows, left_cols=len(study.variables), left_last=True)])  # fmt: skip


def _sense_word(sense: Sense) -> str:
    return "largest" if sense is Sense.MAXIMIZE else "smallest"


def _objective_text(o: Any) -> str:
    return f"{'maximise' if o.sense is Sense.MAXIMIZE else 'minimise'} {metric_heading(o.metric)}"


def _values_text(ev: Evaluation) -> str:
    return values_text(ev.values) or ev.task.key


_RANKED_ROWS = 5
#: Metrics that are sums over the cells of the pose grid (exact ties between designs are common).
_CELL_SUMS = (Metric.WRENCH_FEASIBLE_FRACTION, Metric.WRENCH_FEASIBLE_AREA)


def _selection_html(study: Study, res: StudyResults) -> str:
    """How the best design is chosen (from the study file), the ranking of the first candidates and,
    where the first objective ties, which objective decided."""
    objs = study.objectives
    first = objs[0]
    candidates = [e for e, f in zip(res.evaluations, res.feasible, strict=True) if f and e.task.kind is not TaskKind.BASELINE]
    pool = {"gradient": "the local optima found from the start points"}.get(study.method.value, "the sampled designs")
    cons = "every constraint" if study.constraints else "every constraint (the study has none)"
    text = (f"Selection criterion (study file, method {study.method.value}): among {pool} that satisfy {cons}, "
            f"the best design has the {_sense_word(first.sense)} {metric_label(first.metric)}")  # fmt: skip
    if len(objs) > 1:
        text += "; designs equal in it (exactly: no tolerance) are ranked by " + ", then ".join(
            f"the {_sense_word(o.sense)} {metric_label(o.metric)}" for o in objs[1:])
    text += ". The baseline is not a candidate; it is shown for comparison."
    if study.worst_case:
        text += (" Objectives and constraints are taken at their worst over the uncertainty box (the nominal and every "
                 "corner; see the section on the uncertain parameters), and the objective columns below show that worst case.")  # fmt: skip
    if study.method.value == "pareto" or (study.method.value == "optuna" and len(objs) > 1):
        text += " The Pareto front below lists every candidate no other candidate beats in all objectives."
    parts = ["<h2>How the best design is chosen</h2>", f"<p>{_e(text)}</p>"]
    if not candidates:
        return "\n".join(parts)
    ranked = sorted(candidates, key=lambda e: scores(study, e), reverse=True)
    best_sc = scores(study, ranked[0])
    rows = []
    for i, e in enumerate(ranked[:_RANKED_ROWS]):
        sc = scores(study, e)
        if i == 0:
            why = "best"
        else:
            k = next((j for j in range(len(sc)) if sc[j] != best_sc[j]), None)
            if k is None:
                why = "equal in every objective (the first in task order is kept)"
            elif k == 0:
                why = f"worse in the {metric_label(objs[0].metric)}"
            else:
                why = f"ties with the best in the {', '.join(metric_label(o.metric) for o in objs[:k])}; worse in the {metric_label(objs[k].metric)}"
        rows.append([i + 1, _values_text(e)] + [_objective_cell(study, e, o) for o in objs] + [why])
    header = ["rank", "design"] + [_objective_heading(study, o) for o in objs] + ["why not the best" if len(ranked) > 1 else "note"]
    parts.append(f'<p class="note">The first {min(len(ranked), _RANKED_ROWS)} of {len(ranked)} candidates in that order:</p>')
    parts.append(_table(header, rows, left_cols=2, left_last=True))
    ties = [e for e in ranked[1:] if scores(study, e)[0] == best_sc[0]]
    if ties and len(objs) > 1:
        second = objs[1]
        m1, m2 = first.metric, second.metric
        others = "; ".join(f"{_values_text(e)}: {metric_value_text(m2, e.result.metrics.get(m2.value))}" for e in ties)
        best = ranked[0]
        tie = (f"{len(ties) + 1} candidates tie exactly in the {metric_label(m1)} "
               f"({metric_value_text(m1, best.result.metrics.get(m1.value))}); the {_sense_word(second.sense)} "
               f"{metric_label(m2)} decides: {_values_text(best)}: {metric_value_text(m2, best.result.metrics.get(m2.value))} "
               f"against {others}.")  # fmt: skip
        if m1 in _CELL_SUMS:
            tie += (f" The {metric_label(m1)} sums the areas of the feasible cells of the pose grid, so designs with "
                    "the same feasible cells tie exactly.")  # fmt: skip
        parts.append(f"<p>{_e(tie)}</p>")
    return "\n".join(parts)


def figure_html(caption: str, png: Path, directory: Path) -> str:
    """One figure embedded as base64 PNG, with links to its PNG and SVG files."""
    return _figure(caption, png, directory)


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
        info = METRICS[c.metric]
        unit = metric_unit(c.metric)
        u = f" {unit}" if unit else ""
        lo = "" if c.min is None else f"{info.display(c.min):g}{u} <= "
        hi = "" if c.max is None else f" <= {info.display(c.max):g}{u}"
        parts.append(f"{lo}{metric_label(c.metric)}{hi}")
    return "; ".join(parts)


def _load_case_text(lc: Any) -> str:
    """One load case in words: carried mass, base tilt, external wrench."""
    bits = ["the design's carried mass" if lc.payload_kg is None else f"carried mass {lc.payload_kg:g} kg"]
    roll, pitch = (math.degrees(a) for a in lc.base_roll_pitch_rad)
    if roll or pitch:
        bits.append("base " + " and ".join(t for t in (f"rolled {roll:g}°" if roll else "", f"pitched {pitch:g}°" if pitch else "") if t))
    else:
        bits.append("base upright")
    if any(lc.wrench):
        bits.append("fixed wrench (" + ", ".join(f"{w:g}" for w in lc.wrench) + ") N, N m")
    if any(lc.wrench_box):
        bits.append("every wrench in the box ±(" + ", ".join(f"{w:g}" for w in lc.wrench_box) + ") N, N m")
    return f"{lc.name}: " + ", ".join(bits)


def _load_cases_html(study: Study) -> str:
    if not study.load_cases:
        return "none"
    cases = "; ".join(_load_case_text(lc) for lc in study.load_cases)
    if len(study.load_cases) == 1:
        return cases
    return (f"{cases}. Every load case must hold: a pose is wrench feasible only if the tendons hold it under "
            "each of them, and every wrench metric and map is the worst over them")  # fmt: skip


def _pareto_table(study: Study, res: StudyResults) -> str:
    if len(study.objectives) < 2 or not res.pareto:
        return ""
    header = [key_heading(v.field) for v in study.variables] + [_objective_heading(study, o) for o in study.objectives]
    rows = [
        [e.values.get(v.field, "-") for v in study.variables] + [_objective_cell(study, e, o) for o in study.objectives]
        for e in res.pareto[:_MAX_PARETO_ROWS]
    ]
    note = f'<p class="note">{len(res.pareto)} non-dominated designs'
    note += f", first {_MAX_PARETO_ROWS} shown" if len(res.pareto) > _MAX_PARETO_ROWS else ""
    return "<h2>Pareto front</h2>" + note + ".</p>" + _table(header, rows, left_cols=0)


def _extras_html(artifacts: Mapping[str, Any], section_figures: Mapping[str, Sequence[tuple[str, Path]]], directory: Path,
                 figure: Any = None) -> str:  # fmt: skip
    from cauto_opt.report.extra_figures import extras_html
    from cauto_opt.report.twin_sections import sections_html

    return extras_html(artifacts) + "\n" + sections_html(artifacts, section_figures, figure or (lambda c, p: _figure(c, p, directory)))


def _seconds(x: float) -> str:
    """A duration for the provenance: 0.1 s resolution, two significant digits below that."""
    return f"{x:.1f} s" if x >= 0.1 else f"{x:.2g} s"


def _phases_text(split: Any) -> str:
    """A run's wall time split by phase, largest first, nested phases in brackets ("-" if unknown)."""
    from cauto_opt.progress import split_total_s

    if not isinstance(split, dict) or not split:
        return "-"

    def total(v: Any) -> float:
        return split_total_s(v) if isinstance(v, dict) else float(v)

    def text(d: dict) -> str:
        items = sorted(d.items(), key=lambda kv: -total(kv[1]))
        return ", ".join(f"{k} {_seconds(total(v))}" + (f" ({text(v)})" if isinstance(v, dict) and len(v) > 1 else "")
                         for k, v in items)  # fmt: skip

    return text(split) or "-"


def render_html(
    study: Study,
    res: StudyResults,
    summary: Mapping[str, Any],
    figures: Sequence[tuple[str, Path]],
    tables: Sequence[Path],
    artifacts: Mapping[str, Any],
    directory: Path,
    section_figures: Mapping[str, Sequence[tuple[str, Path]]] | None = None,
    binding_html: str = "",
    uncertainty_html: str = "",
    interactive: Mapping[str, str] | None = None,
) -> str:
    """The report as one HTML string (``section_figures``: figures shown inside the extras' sections;
    ``binding_html``: the binding-limit section, figure embedded; ``uncertainty_html``: the section of
    the uncertainty box; ``interactive``: HTML of interactive views keyed by the figure each goes
    above, ``figures/NAME.png``, :func:`cauto_opt.report.interactive.anchored_html`)."""
    views = dict(interactive or {})

    def fig(caption: str, png: Path) -> str:  # the static figure, its interactive view above it
        return views.pop(png.relative_to(directory).as_posix(), "") + _figure(caption, png, directory)

    from cauto_opt.report.interactive import plotly_script

    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_e(study.title)}</title>",
             f"<style>{_CSS}</style>{plotly_script() if views else ''}</head><body>", f"<h1>{_e(study.title)}</h1>"]  # fmt: skip
    if study.description:
        parts.append(f"<p>{_e(study.description)}</p>")
    parts.append(
        _table(
            ["item", "value"],
            [
                ["study", study.name],
                ["method", study.method.value],
                ["objectives", "; ".join(_objective_text(o) for o in study.objectives)],
                ["constraints", _constraints_text(study)],
                ["load cases", _load_cases_html(study)],
                ["designs evaluated", summary["n_evaluations"]],
                ["feasible (satisfy every constraint)", summary["n_feasible"]],
                ["pose grid per design (θ × φ)", f"{study.evaluation.n_theta} × {study.evaluation.n_phi}"],
            ],
            left_cols=2,
        )
    )
    from cauto_opt.report.figures import is_load_sweep

    sweep = is_load_sweep(study)
    if sweep:  # a sweep over what the torso carries: no point of it is a design choice
        parts.append(_sweep_html(study, res))
    else:
        parts.append("<h2>Best design against the baseline</h2>")
        if res.best is None:
            parts.append('<p class="note">No evaluated design satisfies every constraint.</p>')
        parts.append(_best_vs_baseline(study, res))
        gains = summary.get("gain_over_baseline") or {}
        for name, g in gains.items():
            rel = "" if g.get("relative") is None else f" ({100 * g['relative']:+.1f} %)"
            parts.append(f"<p>{_e(metric_label(name))}: baseline {_e(metric_value_text(name, g['baseline']))}, best "
                         f"{_e(metric_value_text(name, g['best']))}{_e(rel)}.</p>")  # fmt: skip
        parts.append(_selection_html(study, res))
    parts.append(tension_need_html(study, res))
    parts.append(binding_html or "")
    parts.append(uncertainty_html or "")
    parts.append("<h2>Figures</h2>")
    parts.extend(fig(c, p) for c, p in figures)
    if not sweep:
        parts.append(_pareto_table(study, res))
    parts.append(_extras_html(artifacts, section_figures or {}, directory, fig))
    if views:  # views whose static figure is not in the report
        parts.append("<h2>Interactive views</h2>" + "".join(views.values()))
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
         "killed / interrupted" if not r["completed"] else f"{r['wall_s']:.2f} s", _phases_text(r.get("phases_s"))]  # fmt: skip
        for r in prov["runs"]
    ]
    parts.append(_table(["run started (UTC)", "executor", "tasks", "stored before", "computed", "wall time", "split by phase"],
                        run_rows, left_cols=2))  # fmt: skip
    parts.append("</body></html>")
    return "\n".join(p for p in parts if p)
