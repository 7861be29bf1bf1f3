"""Report sections of the study extras (tendon range of the baseline, experiment trajectory)."""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from cauto_opt.report.labels import key_label, values_text
from cauto_opt.report.text import mpl_text
from cauto_opt.study.artifacts import ExperimentTrajectory, TendonRange, WrenchMapArtifact
from cauto_opt.study.methods import StudyResults
from cauto_opt.study.schema import Study

__all__ = ["extra_figures", "extras_html"]


def _e(x: Any) -> str:
    return html.escape(str(x))


#: A list of records longer than this is shortened in a table cell to its first :data:`_LIST_SHOWN`.
_LIST_ITEMS, _LIST_SHOWN = 6, 3


def _short(x: Any) -> str:
    """A nested value with 4 significant digits (no 17-digit floats, no raw dict reprs); keys of
    nested tables as names with their unit after the value (``max pose error: 5.4e-14 deg``)."""
    if x is None:
        return "none"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, Mapping):
        parts = []
        for k, v in x.items():
            name, unit = key_label(str(k))
            parts.append(f"{name}: {_short(v)}{' ' + unit if unit else ''}")
        return "; ".join(parts) or "none"
    if isinstance(x, (list, tuple)):
        if len(x) > _LIST_ITEMS and any(isinstance(v, Mapping) for v in x):  # e.g. every waypoint: the first ones
            return "[" + "; ".join(_short(v) for v in x[:_LIST_SHOWN]) + f"; … ({len(x)} in all; the command with --json lists every one)]"
        return "[" + ", ".join(_short(v) for v in x) + "]" if x else "none"
    return str(x)


def _cell(c: Any) -> str:
    if isinstance(c, float):
        return f"{c:.2f}"
    return _short(c)


def _rows_html(header: list[str], rows: list[list[Any]]) -> str:
    th = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(_cell(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _tendon_range_html(tr: TendonRange) -> str:
    ws = tr.workspace
    lo, hi = ws.tendon_length_range_mm or (math.nan, math.nan)
    h_lo, h_hi = ws.height_range_mm or (math.nan, math.nan)
    plo, phi = tr.paper_tendon_range_mm
    parts = [
        "<h2>Workspace and tendon range of the baseline (paper section 3.1)</h2>",
        _rows_html(
            ["quantity", "model", "paper"],
            [
                ["largest bending angle [deg]", ws.theta_max_deg, "15 (Table 2, inferred: garbled cell)"],
                ["bending angle in every direction [deg]", ws.theta_max_all_directions_deg, "-"],
                ["tendon length range [mm]", f"{lo:.2f} .. {hi:.2f}", f"{plo:.1f} .. {phi:.1f} ({tr.paper_source})"],
                ["reach radius [mm]", ws.reach_radius_mm, "-"],
                ["height range [mm]", f"{h_lo:.2f} .. {h_hi:.2f}", "-"],
                ["workspace surface area [mm²]", ws.surface_area_mm2, "-"],
            ],
        ),
        _rows_html(
            ["tendon", "length min [mm]", "length max [mm]", "servo min [deg]", "servo max [deg]"],
            [[t.tendon, t.length_min_mm, t.length_max_mm, t.servo_min_deg, t.servo_max_deg] for t in tr.per_tendon],
        ),
    ]
    return "\n".join(parts)


def extras_html(artifacts: Mapping[str, Any]) -> str:
    """HTML sections of the stored extras (empty string if none)."""
    parts = []
    tr = TendonRange.stored(artifacts)
    if tr is not None:
        parts.append(_tendon_range_html(tr))
    traj = ExperimentTrajectory.stored(artifacts)
    if traj is not None:
        parts.append(_trajectory_html(traj))
    return "\n".join(parts)


def _trajectory_html(traj: ExperimentTrajectory) -> str:
    """The stored experiment plans: the command's default and, labelled, the unshaped one beside it."""
    parts = ["<h2>Experiment trajectory (paper section 3.2)</h2>"]
    plans = traj.plans
    if traj.command is None:  # stored by an earlier version: one plan, options not recorded
        header = ["quantity", "unit", "value"]
    else:
        if traj.default_error:
            parts.append(f'<p class="note">The command\'s default, <code>{_e(traj.default_command)}</code>, fails for '
                         f'this design: {_e(traj.default_error)}. Shown instead: <code>{_e(traj.command)}</code>.</p>')  # fmt: skip
        else:
            parts.append(f'<p class="note">First column: what <code>{_e(traj.command)}</code> plans by default '
                         f'(shaping {_e(traj.shaping)}, pretension chosen per plan: {traj.pretension_N:.4g} N), the plan '
                         'the twin sections replay. Second column: the same path unshaped at the same pretension, '
                         'so the two differ by the shaping alone.</p>')  # fmt: skip
        header = ["quantity", "unit"] + [f"{'default' if i == 0 and not traj.default_error else 'unshaped'}: {p.command}"
                                         for i, p in enumerate(plans)]  # fmt: skip
    keys = list(dict.fromkeys(k for p in plans for k in p.summary))
    rows = []
    for k in keys:
        name, unit = key_label(k)
        rows.append([name, unit or "-", *(p.summary.get(k, "-") for p in plans)])
    parts.append(_rows_html(header, rows))
    return "\n".join(parts)


Figures = list[tuple[str, Path]]


def extra_figure_steps(study: Study, res: StudyResults, artifacts: Mapping[str, Any], fig_dir: Path) -> list[tuple[str, Callable[[], Figures]]]:
    """The extras' figures as separate steps (name, draw): each draw returns (caption, PNG path) pairs."""
    steps: list[tuple[str, Callable[[], Figures]]] = []
    tr = TendonRange.stored(artifacts)
    if tr is not None and tr.surface is not None:
        steps.append(("workspace (Fig. 5)", lambda: _workspace_figure(tr, fig_dir)))
    maps = WrenchMapArtifact.by_role(artifacts)
    if maps:
        steps.append(("wrench maps", lambda: _wrench_map_figures(study, maps, fig_dir)))
    traj = ExperimentTrajectory.stored(artifacts)
    if traj is not None and traj.samples is not None:
        from cauto_opt.report.trajectory_figure import plot_trajectory

        what = f"{traj.command} (solid)" if traj.command is not None else "as stored"
        if traj.unshaped is not None:
            what += f" and {traj.unshaped.command} (dashed)"
        steps.append(("experiment trajectory",
                      lambda: [(f"Experiment trajectory of the baseline (paper section 3.2): {what}", plot_trajectory(traj, fig_dir))]))  # fmt: skip
    return steps


def extra_figures(study: Study, res: StudyResults, artifacts: Mapping[str, Any], fig_dir: Path) -> Figures:
    """Figures of the extras, drawn from stored data: (caption, PNG path) pairs."""
    return [f for _, draw in extra_figure_steps(study, res, artifacts, fig_dir) for f in draw()]


def _workspace_figure(tr: TendonRange, fig_dir: Path) -> Figures:
    from cauto_opt.analysis.workspace_plot import plot_workspace
    from cauto_opt.study.extras import workspace_from_dict

    ws = workspace_from_dict(tr.surface or {})
    fig_dir.mkdir(parents=True, exist_ok=True)
    png = fig_dir / "baseline_workspace.png"
    for path in (png, png.with_suffix(".svg")):
        plot_workspace(ws, path, title=f"Workspace of the baseline ({mpl_text(tr.design)}), cf. paper Fig. 5")
    return [("Workspace of the baseline endpoint (paper Fig. 5)", png)]


#: Which of the analysis' map quantities the HTML report embeds (all are written as files).
_EMBEDDED_MAPS = ("capacity_margin", "tension_max")


def _wrench_map_figures(study: Study, maps: Mapping[str, WrenchMapArtifact], fig_dir: Path) -> Figures:
    """The analysis' polar tension-feasibility maps of the baseline and the best design: every map
    of each design as files (``wrench_<label>/``), and one embedded figure of small multiples (one
    row per embedded quantity, one column per design, a shared colour bar per row, and the
    difference of the two designs), since the maps of two designs are often near identical."""
    from cauto_opt.analysis.wrench.plots import (
        MapQuantity,
        load_case_text,
        plot_wrench_map_comparison,
        plot_wrench_maps,
    )
    from cauto_opt.report.figures import role_name
    from cauto_opt.study.extras import wrench_workspace_from_dict

    panels = []
    seen: dict[str, int] = {}
    for label, art in maps.items():
        ws = wrench_workspace_from_dict(art.workspace, study)
        values = values_text(art.values)
        name = role_name(study, label)
        sub = fig_dir / f"wrench_{label}"
        sub.mkdir(parents=True, exist_ok=True)
        plot_wrench_maps(ws, sub, title=mpl_text(f"{name} ({values}): "))
        key = art.key
        if key is not None and key in seen:  # the same design in both roles: one column
            i = seen[key]
            panels[i] = (panels[i][0].replace("\n", f" = {name}\n", 1), panels[i][1])
            continue
        seen[str(key)] = len(panels)
        panels.append((mpl_text(f"{name}\n({values})"), ws))
    quantities = [MapQuantity(q) for q in _EMBEDDED_MAPS]
    png = plot_wrench_map_comparison(panels, quantities, fig_dir / "wrench_maps.png", title="Tension-feasibility maps; ")[0]
    loads = load_case_text([lc.name for lc in study.load_cases])
    what = " and ".join(q.replace("_", " ") for q in _EMBEDDED_MAPS)
    designs = "; ".join(t.replace("\n", " ") for t, _ in panels)
    diff = ", and their difference" if len(panels) == 2 else ""
    return [(f"Tension-feasibility maps ({what}) of {designs}, one shared colour scale per row{diff}; {loads} "
             "(every map of each design is in figures/wrench_baseline/ and figures/wrench_best/)", png)]  # fmt: skip
