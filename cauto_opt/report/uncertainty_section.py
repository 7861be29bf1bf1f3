"""Report section of a study's uncertainty box: where the optimum goes, the chosen designs over the
box, and the limits that bind at the optimum's border (from the stored results only).

The numbers come from :mod:`cauto_opt.study.uncertainty`: :func:`~cauto_opt.study.uncertainty.sensitivity_table`
(the method's selection re-run with each parameter at its low and high value, one at a time, on
the stored perturbed evaluations) and the stored artifact of
:func:`~cauto_opt.study.uncertainty.uncertainty_artifact` (the best design, the baseline and, with
the worst case, the nominal optimum at every corner of the box; the binding limits at the border).
:func:`uncertainty_summary` gathers them for ``summary.json``; the table, figure and text are drawn
from that summary.
"""

from __future__ import annotations

import html
import math
import textwrap
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from cauto_opt.report.labels import key_label, metric_heading, metric_label, metric_value_text, values_text
from cauto_opt.study.artifacts import UncertaintyBox, to_json
from cauto_opt.study.methods import StudyResults
from cauto_opt.study.schema import Sense, Study
from cauto_opt.study.uncertainty import sensitivity_table

__all__ = ["CORNERS_NOTE", "plot_uncertainty", "uncertainty_html", "uncertainty_summary"]

#: How far the corners of the box stand for its worst case (shown with every worst-case value).
CORNERS_NOTE = ("The worst case is taken over the nominal and the 2^k corners of the box: exact for a metric that is "
                "monotone in each uncertain parameter over the box, an approximation otherwise (a worst case inside "
                "the box is missed).")  # fmt: skip
_ROLES = ("best", "baseline", "nominal_optimum")
_ROLE_TEXT = {"best": "best design", "baseline": "baseline", "nominal_optimum": "nominal optimum"}


def _e(x: Any) -> str:
    return html.escape(str(x))


def _point_verdict(study: Study, point: Mapping[str, Any]) -> dict[str, Any]:
    """A box point's objectives and constraint verdict from its stored metrics."""
    metrics = point.get("metrics") or {}
    ok = point.get("status") == "ok"
    viol = 0.0 if ok else math.inf
    for c in study.constraints:
        v = metrics.get(c.metric.value)
        viol = max(viol, c.violation(math.nan if v is None else float(v)))
    objectives = {o.metric.value: metrics.get(o.metric.value) if ok else None for o in study.objectives}
    return {**point, "feasible": viol == 0.0, "violation": viol if math.isfinite(viol) else None, "objectives": objectives}


def _worst(study: Study, points: list[dict[str, Any]]) -> dict[str, Any]:
    """Worst value of each objective over the box points (None where a point has none) and whether
    every point satisfies every constraint."""
    worst: dict[str, float | None] = {}
    for o in study.objectives:
        vals = [p["objectives"].get(o.metric.value) for p in points]
        if any(v is None for v in vals) or not vals:
            worst[o.metric.value] = None
        else:
            worst[o.metric.value] = min(vals) if o.sense is Sense.MAXIMIZE else max(vals)
    return {"objectives": worst, "feasible_everywhere": all(p["feasible"] for p in points)}


def uncertainty_summary(study: Study, res: StudyResults, artifacts: Mapping[str, Any]) -> dict[str, Any] | None:
    """What the report shows of the box (JSON-ready; None for a study without ``[uncertainty]``)."""
    u = study.uncertainty
    if u is None:
        return None
    art = UncertaintyBox.stored(artifacts)
    current = {"best": None if res.best is None else res.best.task.key,
               "baseline": None if res.baseline is None else res.baseline.task.key}  # fmt: skip
    fresh = art is not None and all(art.keys.get(r) == k for r, k in current.items())
    box = {}
    for role, b in art.box.items() if art is not None and fresh else ():
        points = [_point_verdict(study, to_json(p)) for p in b.points]
        box[role] = {"key": b.key, "values": b.values, "points": points, "worst": _worst(study, points)}
    n_corners = 1 << len(u.parameters)
    return {
        "parameters": [{"field": p.field, "nominal": float(getattr(study.base, p.field)), "low": p.bounds(study.base)[0],
                        "high": p.bounds(study.base)[1], "relative": p.relative} for p in u.parameters],  # fmt: skip
        "robust": u.robust.value,
        "corners": n_corners,
        "corners_note": CORNERS_NOTE,
        "evaluations_per_design": (1 + n_corners if study.worst_case else 1) + (2 * len(u.parameters) if u.sensitivity else 0),
        "n_perturbed_evaluations": len(res.perturbed),
        "objectives": [{"metric": o.metric.value, "sense": o.sense.value} for o in study.objectives],
        "sensitivity": sensitivity_table(study, res),
        "box": box,
        "border": to_json(art.border) if art is not None and fresh else {},
        "artifact_current": fresh,
    }


def _scenario_text(row: Mapping[str, Any]) -> str:
    if row["parameter"] is None:
        return "nominal"
    name, unit = key_label(row["parameter"])
    return f"{name} {row['side']} ({row['value']:.6g}{' ' + unit if unit else ''})"


def _point_label(summary: Mapping[str, Any], label: str) -> str:
    """A box point's label with readable parameter names (``axial stiffness low, bending stiffness high``)."""
    for p in summary["parameters"]:
        label = label.replace(p["field"], key_label(p["field"])[0])
    return label


def _obj_text(study: Study, d: Mapping[str, Any] | None, metric: str, with_verdict: bool = False) -> str:
    if d is None:
        return "not evaluated"
    text = metric_value_text(metric, d["objectives"].get(metric))
    if with_verdict and not d.get("feasible", True):
        text += " (violates a constraint)"
    return text


def _sensitivity_rows(study: Study, summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    first = study.objectives[0].metric.value
    roles = [r for r in _ROLES if any(r in row for row in summary["sensitivity"])]
    header = ["parameters", "optimum of the method's selection"] + [f"optimum: {metric_heading(o.metric)}" for o in study.objectives]
    header += [f"{_ROLE_TEXT[r]}: {metric_heading(first)}" for r in roles]
    rows = []
    for row in summary["sensitivity"]:
        opt = row["optimum"]
        cells = [_scenario_text(row), "no design satisfies every constraint" if opt is None else values_text(opt["values"])]
        cells += [_obj_text(study, opt, o.metric.value) for o in study.objectives]
        cells += [_obj_text(study, row.get(r), first, with_verdict=True) for r in roles]
        rows.append(cells)
    return header, rows


def _box_rows(study: Study, summary: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    first = study.objectives[0].metric.value
    roles = [r for r in _ROLES if r in summary["box"]]
    if not roles:
        return [], []
    header = ["point of the box"] + [f"{_ROLE_TEXT[r]} ({values_text(summary['box'][r]['values'])}): {metric_heading(first)}"
                                     for r in roles]  # fmt: skip
    n = len(summary["box"][roles[0]]["points"])
    rows = []
    for i in range(n):
        label = _point_label(summary, summary["box"][roles[0]]["points"][i]["label"])
        rows.append([label] + [_obj_text(study, summary["box"][r]["points"][i], first, with_verdict=True) for r in roles])
    worst = ["worst over the box"]
    for r in roles:
        w = summary["box"][r]["worst"]
        worst.append(metric_value_text(first, w["objectives"].get(first))
                     + ("" if w["feasible_everywhere"] else " (violates a constraint somewhere)"))  # fmt: skip
    rows.append(worst)
    return header, rows


def _table(header: list[str], rows: list[list[str]]) -> str:
    th = "".join(f'<th class="l">{_e(h)}</th>' for h in header)
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i < 2 else ""}">{_e(c)}</td>' for i, c in enumerate(r)) + "</tr>"
                   for r in rows)  # fmt: skip
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _both_stroke_limits(labels: list[str]) -> bool:
    return any(b.startswith("tendon_length_max") for b in labels) and any(b.startswith("tendon_length_min") for b in labels)


def _border_html(border: Mapping[str, Any]) -> str:
    from cauto_opt.analysis.wrench.plots import binding_label

    parts = []
    for role in ("best", "baseline"):
        b = border.get(role)
        if b is None:
            continue
        rows = []
        for c in b["load_cases"]:
            lo, hi = c["dl_window_mm"]
            rows.append([c["load_case"], binding_label("+".join(c["binding"])) if c["binding"] else "none", f"{c['tension_margin_N']:.3g}",
                         f"{lo:.3f} .. {hi:.3f} ({c['dl_window_width_mm']:.3f})", f"{c['dl_mm']:.3f}",
                         f"{c['axial_load_N']:.1f}", f"{c['tension_sum_N']:.1f}"])  # fmt: skip
        worst = next(c for c in b["load_cases"] if c["load_case"] == b["worst_load_case"])
        beyond = binding_label(b["binding_beyond"]) if b.get("binding_beyond") else "-"
        text = (f"{_ROLE_TEXT[role]} ({values_text(b['values'])}): its smallest wrench-feasible bending angle, "
                f"{b['theta_deg']:.2f}° toward φ = {b['phi_deg']:.1f}° (bending limit {b['bending_limit_deg']:g}°), "
                f"is where {beyond} stops it.")  # fmt: skip
        if _both_stroke_limits(worst["binding"]) or _both_stroke_limits(str(b.get("binding_beyond") or "").split("+")):
            lo, hi = worst["dl_window_mm"]
            text += (f" Both stroke limits bind at once (knife edge): at this pose every tendon stays within "
                     f"{b['tendon_length_limits_mm'][0]:g}–{b['tendon_length_limits_mm'][1]:g} mm only for a backbone "
                     f"compression Δℓ in {lo:.3f} .. {hi:.3f} mm, and the equilibrium sits at Δℓ = {worst['dl_mm']:.3f} mm, "
                     f"an axial load of {worst['axial_load_N']:.1f} N (k_c = {b['axial_stiffness_N_per_m']:g} N/m times "
                     f"|Δℓ|; {worst['load_case']}). Beyond this angle no compression keeps every tendon within its limits "
                     "(the window closes), so the tendon-length limits cap it at any compression; it is reached only "
                     "while the tensions compress the backbone by that Δℓ.")  # fmt: skip
        parts.append(f"<p>{_e(text)}</p>")
        parts.append(_table(["load case", "limits that set the tension margin there", "tension margin [N]",
                             "Δℓ window that keeps every tendon length within its limits [mm] (width)",
                             "equilibrium Δℓ [mm]", "axial load −k_c Δℓ [N]", "sum of tensions [N]"], rows))  # fmt: skip
    return "\n".join(parts)


def uncertainty_html(study: Study, summary: Mapping[str, Any] | None, figure: Callable[[], str] | None = None) -> str:
    """The section: the box, the optimum per scenario, the chosen designs over the box, the figure
    (``figure()`` returns its HTML) and the binding limits at the border."""
    if not summary:
        return ""
    params = "; ".join(
        f"{key_label(p['field'])[0]} {p['low']:.6g} .. {p['high']:.6g}{' ' + key_label(p['field'])[1] if key_label(p['field'])[1] else ''} "
        f"(nominal {p['nominal']:.6g}" + (f", ±{100 * p['relative']:g} %)" if p["relative"] is not None else ")")
        for p in summary["parameters"]
    )  # fmt: skip
    first = study.objectives[0]
    if summary["robust"] == "worst_case":
        mode = ("The study optimises the worst case over the box (robust = \"worst_case\"): each design is evaluated "
                f"at the nominal and at the {summary['corners']} corners, and the best design has the "
                f"{'largest' if first.sense is Sense.MAXIMIZE else 'smallest'} worst-case {metric_label(first.metric)} "
                "among the designs that satisfy every constraint at every one of those points.")  # fmt: skip
    else:
        mode = ("The study optimises the nominal values (robust = \"nominal\"); the box shows how far the optimum "
                "rests on the assumed values.")  # fmt: skip
    parts = ["<h2>Uncertain parameters: how the optimum moves</h2>",
             f"<p>Uncertainty box: {_e(params)}. {_e(mode)} {_e(summary['corners_note'])}</p>"]  # fmt: skip
    if summary["sensitivity"]:
        parts.append('<p class="note">The method\'s selection (every constraint satisfied, best '
                     f"{_e(metric_label(first.metric))}, ties by the next objectives) re-run with one parameter at a time "
                     "at its low or high value, every design re-evaluated there; beside it, the chosen designs in the "
                     "same setting (nominal values, no worst case).</p>")  # fmt: skip
        parts.append(_table(*_sensitivity_rows(study, summary)))
    header, rows = _box_rows(study, summary)
    if rows:
        parts.append(f'<p class="note">The chosen designs at every corner of the box ({_e(metric_label(first.metric))}).</p>')
        parts.append(_table(header, rows))
    if figure is not None:
        parts.append(figure())
    if summary["border"]:
        parts.append("<h3>Binding limits at the optimum's border</h3>")
        parts.append(_border_html(summary["border"]))
    return "\n".join(parts)


def plot_uncertainty(study: Study, summary: Mapping[str, Any], directory: Path) -> Path | None:
    """The first objective per scenario (optimum, best design, baseline) and over the box's corners
    (the chosen designs); None when there is nothing to draw."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cauto_opt.report.figures import save_figure
    from cauto_opt.report.text import mpl_text
    from cauto_opt.study.metrics import METRICS, Metric

    first = study.objectives[0].metric.value
    info = METRICS[Metric(first)]
    rows = summary["sensitivity"]
    roles_box = [r for r in _ROLES if r in summary["box"]]
    if not rows and not roles_box:
        return None

    def y(d: Mapping[str, Any] | None) -> float:
        v = None if d is None else d["objectives"].get(first)
        return math.nan if v is None else info.display(float(v))

    panels = int(bool(rows)) + int(bool(roles_box))
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.2), squeeze=False)
    ax_i = 0
    colors = {"best": "tab:red", "baseline": "tab:orange", "nominal_optimum": "tab:purple"}
    if rows:
        ax = axes[0][ax_i]
        ax_i += 1
        x = range(len(rows))
        ax.plot(x, [y(r["optimum"]) for r in rows], "s-", color="tab:blue", label="optimum of the selection there")
        for r in _ROLES:
            if any(r in row for row in rows):
                pts = [row.get(r) for row in rows]
                ax.plot(x, [y(p) for p in pts], "o--", color=colors[r], label=_ROLE_TEXT[r])
                bad = [i for i, p in enumerate(pts) if p is not None and not p.get("feasible", True)]
                ax.scatter(bad, [y(pts[i]) for i in bad], marker="x", s=80, color="k", zorder=6,
                           label="violates a constraint" if r == "best" else None)  # fmt: skip
        ax.set_xticks(list(x), [mpl_text(_scenario_text(r).replace(" (", "\n(")) for r in rows], fontsize=7, rotation=30, ha="right")
        ax.set_title("One parameter at a time", fontsize=9)
        ax.set_ylabel(mpl_text(textwrap.fill(metric_heading(first), 40)), fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if roles_box:
        ax = axes[0][ax_i]
        pts0 = summary["box"][roles_box[0]]["points"]
        x = range(len(pts0))
        for r in roles_box:
            pts = summary["box"][r]["points"]
            ax.plot(x, [y(p) for p in pts], "o-", color=colors[r], label=mpl_text(f"{_ROLE_TEXT[r]} ({values_text(summary['box'][r]['values'])})"))
        ax.set_xticks(list(x), [mpl_text(_point_label(summary, p["label"]).replace(", ", "\n")) for p in pts0], fontsize=6,
                      rotation=30, ha="right")  # fmt: skip
        ax.set_title("Corners of the box", fontsize=9)
        ax.set_ylabel(mpl_text(textwrap.fill(metric_heading(first), 40)), fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(mpl_text(f"How the {metric_label(first)} moves with the uncertain parameters"), fontsize=9)
    fig.tight_layout()
    return save_figure(fig, directory, "uncertainty")
