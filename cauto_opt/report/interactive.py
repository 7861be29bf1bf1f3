"""Interactive views of the study report (plotly), drawn from the stored results and artifacts only.

Each ``*_figure`` function turns stored data into a :class:`plotly.graph_objects.Figure` (None where
the data is not stored); :func:`interactive_html` returns the report's HTML snippet of each view
(a ``<div>`` with the figure's JSON and the call that draws it) and :func:`plotly_script` the one
``<script>`` with the plotly.js library bundled in the plotly package, so the report opens offline:
no CDN, no network. The library is about 4.8 MB; the report includes it once, whatever the number of
views, and only when there is a view to show.

Views
-----
``workspace``
    The reachable positions of the top {S} (mm) as a surface to rotate: the baseline from the stored
    surface of the ``tendon_range`` extra, the best design (if another one) from the geometric
    border per direction stored with its evaluation (``phi_rad``, ``theta_max_rad``) and the
    constant-curvature kinematics of that design on the same grid (a fraction of the border angle
    per direction, as :func:`cauto_opt.analysis.workspace.geometric_workspace`).
``wrench maps``
    The stored tension-feasibility maps (``wrench_map_baseline``, ``wrench_map_best``): one polar
    chart per design (radius θ, angle φ), each cell coloured by its capacity margin; the hover shows
    both margins, the tension extremes and what stops the cell's direction (the binding limit of
    the evaluation's ``wrench_binding`` profile; a map that stores per-pose labels as ``binding``
    shows the pose's own). The maps are combined over the load cases (the worst one at each pose).
``twin chain``
    The twin replay's vertebra chain in 3D with a time slider and a play button, from the
    decimated disk positions the ``twin`` extra stores as ``chain`` (stores made before it simply
    have no view).
``pareto``
    Every evaluated design in the plane of the first two objectives, the Pareto front marked; the
    hover names every design variable with its unit, the objective values and the status.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cauto_opt.report.labels import key_label, metric_heading, metric_label, metric_unit
from cauto_opt.study.artifacts import TendonRange, TwinReplay, WrenchMapArtifact
from cauto_opt.study.evaluate import Evaluation, Status, TaskKind
from cauto_opt.study.methods import StudyResults
from cauto_opt.study.metrics import METRICS
from cauto_opt.study.schema import Study

__all__ = [
    "ANCHORS",
    "InteractiveView",
    "anchored_html",
    "chain_figure",
    "figure_json",
    "interactive_html",
    "interactive_views",
    "pareto_figure",
    "plotly_script",
    "view_html",
    "workspace_figure",
    "wrench_map_figure",
]

_FULL_TURN = 2.0 * math.pi
#: The div ids of the views start with this.
DIV_PREFIX = "cauto-view-"


class InteractiveView:
    """One view: a key (``workspace``, ``wrench_baseline``, ``wrench_best``, ``twin_chain``, ``pareto``),
    the one-line note shown with it and its figure."""

    def __init__(self, key: str, note: str, figure: Any) -> None:
        self.key = key
        self.note = note
        self.figure = figure

    def __repr__(self) -> str:
        return f"InteractiveView({self.key!r})"


# --------------------------------------------------------------------------- library and HTML


def plotly_script() -> str:
    """The one ``<script>`` element with the plotly.js library bundled in the plotly package (inline:
    the page needs no network)."""
    from plotly.offline import get_plotlyjs

    return '<script type="text/javascript">' + get_plotlyjs() + "</script>"


def view_html(view: InteractiveView, open_: bool = True) -> str:
    """A ``<details>`` block with the view's note and its figure's ``<div>`` (the figure's JSON and
    the call that draws it; needs :func:`plotly_script` earlier in the page)."""
    import plotly.io as pio

    div = pio.to_html(view.figure, include_plotlyjs=False, full_html=False, div_id=DIV_PREFIX + view.key,
                      config={"responsive": True, "displaylogo": False}, auto_play=False)  # fmt: skip
    return (f'<details class="interactive"{" open" if open_ else ""}><summary>Interactive: {html.escape(view.note)}</summary>'
            f"{div}</details>")  # fmt: skip


def interactive_views(study: Study, res: StudyResults, artifacts: Mapping[str, Any]) -> list[InteractiveView]:
    """Every view the stored data allows, in report order (workspace, wrench maps, twin chain, Pareto)."""
    from cauto_opt.report.figures import is_load_sweep, role_name

    views = []
    fig = workspace_figure(study, res, artifacts)
    if fig is not None:
        views.append(InteractiveView("workspace", "drag to rotate the reachable positions of the top disk {S} [mm]; "
                                     "hover for the bending angle θ and direction φ", fig))  # fmt: skip
    evs = {e.task.key: e for e in res.evaluations}
    maps = WrenchMapArtifact.by_role(artifacts)
    for label, art in maps.items():
        role = role_name(study, label)
        if label == "best" and "baseline" in maps and maps["baseline"].key == art.key:
            continue  # one design in both roles: one map
        if label == "baseline" and "best" in maps and maps["best"].key == art.key:
            role += " = " + role_name(study, "best")
        fig = wrench_map_figure(study, art, evs.get(art.key or ""), role)
        views.append(InteractiveView(f"wrench_{label}", f"tension-feasibility map of the {role}: hover a cell "
                                     "for its margins and the limit that stops its direction", fig))  # fmt: skip
    fig = chain_figure(artifacts.get(TwinReplay.NAME))  # the chain alone is read (chain_figure)
    if fig is not None:
        views.append(InteractiveView("twin_chain", "the twin replay's vertebra chain in 3D: play, or drag the time slider; "
                                     "drag the scene to rotate", fig))  # fmt: skip
    if len(study.objectives) >= 2 and not is_load_sweep(study):
        fig = pareto_figure(study, res)
        if fig is not None:
            views.append(InteractiveView("pareto", "every evaluated design in the plane of the first two objectives; hover "
                                         "a point for its design variables, objective values and status", fig))  # fmt: skip
    return views


#: The static figure (file name in the report's figures directory) each view is shown above.
ANCHORS = {"workspace": "baseline_workspace.png", "wrench_baseline": "wrench_maps.png", "wrench_best": "wrench_maps.png",
           "twin_chain": "twin_replay.png", "pareto": "pareto.png"}  # fmt: skip


def anchored_html(snippets: Mapping[str, str], figures_dir: str = "figures") -> dict[str, str]:
    """The views' snippets (:func:`interactive_html`) keyed by the static figure each goes above
    (``figures_dir/NAME.png``, :data:`ANCHORS`; views of one figure joined in order)."""
    out: dict[str, str] = {}
    for key, snippet in snippets.items():
        anchor = f"{figures_dir}/{ANCHORS.get(key, key)}"
        out[anchor] = out.get(anchor, "") + snippet
    return out


def interactive_html(study: Study, res: StudyResults, artifacts: Mapping[str, Any]) -> dict[str, str]:
    """HTML snippet of each view (key -> ``<details>`` block, :func:`view_html`), in report order.

    The snippets need the library once in the page (:func:`plotly_script`); an empty dict when no
    view can be drawn from the stored data.
    """
    return {v.key: view_html(v) for v in interactive_views(study, res, artifacts)}


# --------------------------------------------------------------------------- helpers


def _go() -> Any:
    import plotly.graph_objects as go

    return go


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{f:.{digits}g}" if math.isfinite(f) else "-"


def _value_line(key: str, value: Any) -> str:
    name, unit = key_label(key)
    text = _num(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)
    return f"{name}: {text}{' ' + unit if unit else ''}"


def _open_curve(phi: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop the repeated first direction of a closed curve over a full turn."""
    n = min(phi.size, theta.size)
    phi, theta = phi[:n], theta[:n]
    if n >= 2 and math.isclose(phi[-1] - phi[0], _FULL_TURN, abs_tol=1e-9):
        return phi[:-1], theta[:-1]
    return phi, theta


# --------------------------------------------------------------------------- workspace


def border_surface_mm(design: Any, phi_rad: Sequence[float], theta_max_rad: Sequence[float], n_theta: int = 21) -> np.ndarray:
    """Positions of {S} [mm], shape (n_theta, n_phi, 3), of the poses ``theta = f * theta_max(phi)``,
    ``f`` from 0 to 1 (the grid of :func:`cauto_opt.analysis.workspace.geometric_workspace`), by the
    design's uniform forward kinematics."""
    from cauto_opt.analysis.workspace import uniform_forward_kinematics

    phi = np.asarray(phi_rad, float)
    theta = np.linspace(0.0, 1.0, int(n_theta))[:, None] * np.asarray(theta_max_rad, float)[None, :]
    zeros = np.zeros(theta.shape)
    q = np.stack([theta, np.broadcast_to(phi, theta.shape), zeros, zeros], -1)
    return 1e3 * uniform_forward_kinematics(design, q)[0][..., :3, 3]


def _surface_trace(pos_mm: np.ndarray, theta_rad: np.ndarray, phi_rad: np.ndarray, name: str, colorscale: str,
                   show_scale: bool) -> Any:  # fmt: skip
    go = _go()
    th = np.degrees(np.broadcast_to(theta_rad, pos_mm.shape[:2]))
    ph = np.degrees(np.broadcast_to(phi_rad, pos_mm.shape[:2]))
    return go.Surface(
        x=pos_mm[..., 0], y=pos_mm[..., 1], z=pos_mm[..., 2], surfacecolor=pos_mm[..., 2], colorscale=colorscale,
        name=name, showscale=show_scale, opacity=0.85, showlegend=True,
        colorbar={"title": {"text": f"height z ({name}) [mm]"}, "len": 0.5, "y": 0.75 if show_scale else 0.25},
        customdata=np.stack([th, ph], -1),
        hovertemplate=(f"{name}<br>x %{{x:.1f}} mm, y %{{y:.1f}} mm, z %{{z:.1f}} mm"
                       "<br>θ %{customdata[0]:.2f} deg, φ %{customdata[1]:.1f} deg<extra></extra>"),
    )  # fmt: skip


def workspace_figure(study: Study, res: StudyResults, artifacts: Mapping[str, Any]) -> Any:
    """The reachable positions of {S} [mm] as surfaces: the baseline's stored surface (``tendon_range``
    extra) and the best design's when it is another design (its stored border, see the module
    docstring). None when neither is stored."""
    from cauto_opt.report.figures import role_name

    go = _go()
    traces = []
    from cauto_opt.study.extras import workspace_from_dict

    tr = TendonRange.stored(artifacts)
    surface = workspace_from_dict(tr.surface) if tr is not None and tr.surface is not None else None
    base_key = res.baseline.task.key if res.baseline is not None else None
    if surface is not None:
        traces.append(_surface_trace(1e3 * surface.positions, surface.theta, surface.phi,
                                     f"baseline ({tr.design if tr is not None else study.base.name})", "Oranges", True))  # fmt: skip
    best = res.best
    if best is not None and best.task.key != base_key and best.result.status is Status.OK:
        p = best.result.profiles
        phi, theta = np.asarray(p.get("phi_rad", []), float), np.asarray(p.get("theta_max_rad", []), float)
        if phi.size >= 2 and phi.size == theta.size:
            design = study.base.replace(**dict(best.values))
            n_theta = surface.theta.shape[0] if surface is not None else 21
            pos = border_surface_mm(design, phi, theta, n_theta)
            frac = np.linspace(0.0, 1.0, n_theta)[:, None]
            traces.append(_surface_trace(pos, frac * theta[None, :], phi, role_name(study, "best"), "Blues", not traces))
    if not traces:
        return None
    fig = go.Figure(traces)
    fig.update_layout(
        title="Reachable positions of the top disk {S} [mm] (drag to rotate)", height=560, margin={"l": 0, "r": 0, "t": 40, "b": 0},
        scene={"xaxis_title": "x [mm]", "yaxis_title": "y [mm]", "zaxis_title": "z [mm] (axis stretched)", "aspectmode": "manual",
               "aspectratio": {"x": 1.0, "y": 1.0, "z": 0.45}, "camera": {"eye": {"x": 1.5, "y": 1.5, "z": 1.1}}},
        legend={"x": 0.0, "y": 1.0},
    )  # fmt: skip
    return fig


# --------------------------------------------------------------------------- wrench maps


def _direction_binding(ev: Evaluation | None, phi_rad: np.ndarray) -> tuple[list[str], np.ndarray]:
    """What stops each direction of ``phi_rad`` (readable label) and the wrench-feasible θ there
    [rad], from the evaluation's ``wrench_binding`` profile (nearest stored direction; "-" and NaN
    without one)."""
    from cauto_opt.analysis.wrench.labels import binding_label

    n = phi_rad.size
    if ev is None or "wrench_binding" not in ev.result.profiles:
        return ["-"] * n, np.full(n, np.nan)
    p = ev.result.profiles
    bphi, bth = _open_curve(np.asarray(p["wrench_phi_rad"], float), np.asarray(p["wrench_theta_rad"], float))
    labels = [str(b) for b in p["wrench_binding"]][: bphi.size]
    if not labels:
        return ["-"] * n, np.full(n, np.nan)
    gap = np.abs((phi_rad[:, None] - bphi[None, : len(labels)] + math.pi) % _FULL_TURN - math.pi)
    k = np.argmin(gap, axis=1)
    return [binding_label(labels[i]) for i in k], bth[k]


def wrench_map_figure(study: Study, art: WrenchMapArtifact | Mapping[str, Any], ev: Evaluation | None, role: str) -> Any:
    """One stored tension-feasibility map (a ``wrench_map_*`` artifact) as a polar chart: a cell per
    grid pose (radius θ [deg], angle φ [deg]) coloured by its capacity margin [N m], cells beyond the
    bending limit grey; the hover shows feasibility, capacity and tension margin, tension extremes
    and the binding limit (module docstring). ``ev``: the map's design evaluation (its binding
    profile), ``role``: what the report calls the design."""
    from cauto_opt.analysis.wrench.labels import binding_label
    from cauto_opt.analysis.wrench.plots import load_case_text
    from cauto_opt.report.labels import values_text

    go = _go()
    art = WrenchMapArtifact.coerce(art)
    m = art.workspace.map
    theta = np.asarray(m.theta_rad, float)
    phi = np.asarray(m.phi_rad, float)
    shape = (theta.size, phi.size)

    def arr(values: list[Any]) -> np.ndarray:
        return np.asarray(values, dtype=float).reshape(shape)

    cap, ten_m, tmax, tmin = arr(m.capacity_margin), arr(m.tension_margin_N), arr(m.tension_max_N), arr(m.tension_min_N)
    inside = np.asarray(m.in_workspace, bool).reshape(shape)
    feasible = np.asarray(m.feasible, bool).reshape(shape)
    dir_label, dir_theta = _direction_binding(ev, phi)
    pose_binding = np.asarray(m.binding, dtype=object).reshape(shape) if m.binding is not None else None
    # cells: from halfway to the previous grid angle to halfway to the next one
    th_deg = np.degrees(theta)
    edges = np.concatenate([[0.0], 0.5 * (th_deg[1:] + th_deg[:-1]), [th_deg[-1] + 0.5 * (th_deg[-1] - th_deg[-2]) if th_deg.size > 1 else 1.0]])
    dphi = math.degrees(_FULL_TURN / phi.size)
    ii, jj = np.meshgrid(np.arange(theta.size), np.arange(phi.size), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    custom = []
    for i, j in zip(ii, jj, strict=True):
        pose = "" if pose_binding is None else binding_label(str(pose_binding[i, j]))
        custom.append([
            math.degrees(theta[i]), math.degrees(phi[j]),
            "beyond the bending limit" if not inside[i, j] else ("feasible" if feasible[i, j] else "infeasible"),
            _num(cap[i, j]), _num(ten_m[i, j]), _num(tmin[i, j]), _num(tmax[i, j]),
            dir_label[j], _num(math.degrees(dir_theta[j]) if math.isfinite(dir_theta[j]) else None),
            pose or "-",
        ])  # fmt: skip
    flat_cap = cap.ravel()
    ok = inside.ravel() & np.isfinite(flat_cap)
    lim = float(np.max(np.abs(flat_cap[ok]))) if ok.any() else 1.0
    lim = lim if lim > 0 else 1.0
    hover = ("θ %{customdata[0]:.2f} deg, φ %{customdata[1]:.1f} deg: %{customdata[2]}"
             "<br>capacity margin %{customdata[3]} N m, tension margin %{customdata[4]} N"
             "<br>tensions %{customdata[5]} .. %{customdata[6]} N"
             "<br>binding limit of this direction: %{customdata[7]} (stops it at θ %{customdata[8]} deg)")  # fmt: skip
    if pose_binding is not None:
        hover += "<br>binding at this pose: %{customdata[9]}"
    hover += "<extra></extra>"
    width = edges[1:] - edges[:-1]
    traces = []
    for sel, name in ((np.flatnonzero(ok), "grid poses"), (np.flatnonzero(~ok), "beyond the bending limit (or no margin)")):
        if not sel.size:
            continue
        if name == "grid poses":
            marker = {"color": flat_cap[sel].tolist(), "colorscale": "RdBu", "cmin": -lim, "cmax": lim,
                      "colorbar": {"title": {"text": "capacity margin [N m]"}}}  # fmt: skip
        else:
            marker = {"color": "#dddddd"}
        marker["line"] = {"width": 0.3, "color": "white"}
        traces.append(go.Barpolar(r=width[ii[sel]].tolist(), base=edges[:-1][ii[sel]].tolist(), theta=np.degrees(phi)[jj[sel]].tolist(),
                                  width=dphi, marker=marker, customdata=[custom[k] for k in sel], hovertemplate=hover, name=name,
                                  showlegend=name != "grid poses"))  # fmt: skip
    if np.isfinite(dir_theta).any():
        closed = np.concatenate([np.arange(phi.size), [0]])
        traces.append(go.Scatterpolar(r=np.degrees(dir_theta[closed]).tolist(), theta=np.degrees(phi[closed]).tolist(), mode="lines",
                                      line={"color": "black", "width": 2}, name="wrench-feasible border",
                                      hoverinfo="skip"))  # fmt: skip
    fig = go.Figure(traces)
    loads = load_case_text([lc.name for lc in study.load_cases])
    fig.update_layout(
        title={"text": html.escape(f"Tension-feasibility map of the {role} ({values_text(art.values)})") + "<br>"
                       + html.escape(f"{loads}; radius θ [deg], angle φ [deg]"), "font": {"size": 13}},
        height=560, margin={"l": 30, "r": 30, "t": 80, "b": 30}, legend={"x": 0.0, "y": -0.05, "orientation": "h"},
        polar={"radialaxis": {"title": {"text": "θ [deg]"}, "range": [0, float(edges[-1])]},
               "angularaxis": {"direction": "counterclockwise", "rotation": 0}},
    )  # fmt: skip
    return fig


# --------------------------------------------------------------------------- twin chain


def chain_figure(twin: TwinReplay | Mapping[str, Any] | None) -> Any:
    """The stored twin replay's chain (:class:`~cauto_opt.study.artifacts.ChainFrames`: ``time_s``
    (F,), ``disks_mm`` (F, N+1, 3), disk 0 the base) as a 3D animation: one frame per stored instant,
    a slider over time and play / pause buttons; the path of the top disk {S} drawn faintly behind.
    None without a stored chain. ``twin``: the artifact, or its stored JSON."""
    if isinstance(twin, Mapping):  # as stored: the chain alone is read
        design, chain = str(twin.get("design", "the baseline")), TwinReplay.chain_of(twin)
    else:
        design, chain = ("", None) if twin is None else (twin.design, twin.chain)
    if chain is None:
        return None
    t = np.asarray(chain.time_s, float)
    pos = np.asarray(chain.disks_mm, float)
    if t.size < 1 or pos.ndim != 3 or pos.shape[0] != t.size:
        return None
    go = _go()
    labels = ["base"] + [f"disk {k}" for k in range(1, pos.shape[1])]

    def disks(k: int) -> Any:
        return go.Scatter3d(x=pos[k, :, 0], y=pos[k, :, 1], z=pos[k, :, 2], mode="lines+markers", name="vertebra chain",
                            line={"color": "#1f4e79", "width": 6}, marker={"size": 4, "color": "#1f4e79"}, text=labels,
                            hovertemplate="%{text}: x %{x:.1f}, y %{y:.1f}, z %{z:.1f} mm<extra></extra>")  # fmt: skip

    path = go.Scatter3d(x=pos[:, -1, 0], y=pos[:, -1, 1], z=pos[:, -1, 2], mode="lines", name="path of {S}",
                        line={"color": "#e07b39", "width": 2}, hoverinfo="skip")  # fmt: skip
    frames = [go.Frame(data=[disks(k)], traces=[0], name=f"{t[k]:.2f}") for k in range(t.size)]
    lo, hi = pos.reshape(-1, 3).min(axis=0), pos.reshape(-1, 3).max(axis=0)
    # a horizontal extent of at least 0.7 of the height: the chain is not drawn stretched sideways
    half = max(0.55 * float(np.max(hi[:2] - lo[:2])) + 5.0, 0.35 * float(hi[2] - min(0.0, lo[2])))
    mid = 0.5 * (lo + hi)
    ranges = [[mid[0] - half, mid[0] + half], [mid[1] - half, mid[1] + half], [min(0.0, lo[2]) - 2.0, hi[2] + 5.0]]
    span = [r[1] - r[0] for r in ranges]
    steps = [{"method": "animate", "label": f.name, "args": [[f.name], {"mode": "immediate", "frame": {"duration": 0, "redraw": True},
                                                                       "transition": {"duration": 0}}]}
             for f in frames]  # fmt: skip
    dt_ms = 1e3 * float(np.median(np.diff(t))) if t.size > 1 else 100.0
    fig = go.Figure(data=[disks(0), path], frames=frames)
    fig.update_layout(
        title=f"Twin replay of {html.escape(design)}: the vertebra chain over time "
              f"({t.size} stored instants, {t[-1] - t[0]:.2f} s)",
        height=620, margin={"l": 0, "r": 0, "t": 40, "b": 0},
        scene={"xaxis": {"range": ranges[0], "title": "x [mm]"}, "yaxis": {"range": ranges[1], "title": "y [mm]"},
               "zaxis": {"range": ranges[2], "title": "z [mm]"}, "aspectmode": "manual",
               "aspectratio": {"x": 1.0, "y": span[1] / span[0], "z": span[2] / span[0]},
               "camera": {"eye": {"x": 1.3, "y": 1.3, "z": 0.9}, "center": {"x": 0.0, "y": 0.0, "z": 0.0}}},
        updatemenus=[{"type": "buttons", "showactive": False, "x": 0.02, "y": 0.02, "xanchor": "left", "yanchor": "bottom",
                      "buttons": [{"label": "Play", "method": "animate",
                                   "args": [None, {"frame": {"duration": max(dt_ms, 20.0), "redraw": True}, "fromcurrent": True,
                                                   "transition": {"duration": 0}}]},
                                  {"label": "Pause", "method": "animate",
                                   "args": [[None], {"mode": "immediate", "frame": {"duration": 0, "redraw": False}}]}]}],
        sliders=[{"active": 0, "steps": steps, "x": 0.15, "len": 0.85, "y": 0.0, "currentvalue": {"prefix": "t = ", "suffix": " s", "font": {"color": "#222222"}},
                  "font": {"color": "rgba(0,0,0,0)"}, "ticklen": 0, "minorticklen": 0}],  # one label per frame: only the current one shown
    )  # fmt: skip
    return fig


# --------------------------------------------------------------------------- Pareto


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "<br>".join(html.escape(x) for x in textwrap.wrap(text, width)) or html.escape(text)


def _display(metric: Any, ev: Evaluation) -> float:
    return float(METRICS[metric].display(float(ev.result.metrics.get(metric.value, math.nan))))


def pareto_figure(study: Study, res: StudyResults) -> Any:
    """Every evaluated design with both first objectives (display units): feasible, violating a
    constraint, the Pareto front (joined in order of the first), the baseline; the hover of each
    point lists every design variable with its unit, every objective and the status. None without
    two objectives or without a design that has both."""
    if len(study.objectives) < 2:
        return None
    go = _go()
    m1, m2 = study.objectives[0].metric, study.objectives[1].metric
    front = {e.task.key for e in res.pareto}
    groups: dict[str, list[Evaluation]] = {"feasible": [], "violates a constraint": [], "Pareto front": [], "baseline": []}
    status: dict[str, str] = {}
    for e, f in zip(res.evaluations, res.feasible, strict=True):
        if e.result.status is not Status.OK:
            continue
        if not (math.isfinite(_display(m1, e)) and math.isfinite(_display(m2, e))):
            continue
        if e.task.kind is TaskKind.BASELINE:
            g = "baseline"
        elif e.task.key in front:
            g = "Pareto front"
        else:
            g = "feasible" if f else "violates a constraint"
        groups[g].append(e)
        status[e.task.key] = ("ok, " + ("on the Pareto front" if e.task.key in front else "feasible" if f else "violates a constraint")
                              + (" (baseline)" if g == "baseline" else ""))  # fmt: skip
    if not any(groups.values()):
        return None

    def hover(e: Evaluation) -> str:
        lines = [_value_line(v.field, e.values.get(v.field, "-")) for v in study.variables]
        for o in study.objectives:
            unit = metric_unit(o.metric)
            lines.append(f"{metric_label(o.metric)}: {_num(_display(o.metric, e))}{' ' + unit if unit else ''} ({o.sense.value})")
        lines.append(f"status: {status[e.task.key]}")
        if e.result.message:
            lines.append(f"message: {e.result.message}")
        return "<br>".join(html.escape(x) for x in lines)

    styles = {
        "feasible": {"mode": "markers", "marker": {"size": 7, "color": "#888888"}},
        "violates a constraint": {"mode": "markers", "marker": {"size": 7, "color": "white", "line": {"color": "#888888", "width": 1}}},
        "Pareto front": {"mode": "lines+markers", "marker": {"size": 9, "color": "#d62728"}, "line": {"color": "#d62728"}},
        "baseline": {"mode": "markers", "marker": {"size": 16, "symbol": "star", "color": "#ff7f0e", "line": {"color": "black", "width": 1}}},
    }
    traces = []
    for g, evs in groups.items():
        if not evs:
            continue
        if g == "Pareto front":
            evs = sorted(evs, key=lambda e: _display(m1, e))
        traces.append(go.Scatter(x=[_display(m1, e) for e in evs], y=[_display(m2, e) for e in evs], name=g,
                                 text=[hover(e) for e in evs], hovertemplate="%{text}<extra></extra>", **styles[g]))  # fmt: skip
    fig = go.Figure(traces)
    fig.update_layout(
        title=f"Designs in the plane of the first two objectives ({study.objectives[0].sense.value} / {study.objectives[1].sense.value})",
        xaxis_title=_wrap(metric_heading(m1), 90), yaxis_title=_wrap(metric_heading(m2), 50), height=520, hovermode="closest",
        margin={"l": 80, "r": 20, "t": 50, "b": 60},
    )  # fmt: skip
    return fig


def figure_json(fig: Any) -> dict[str, Any]:
    """The figure as the JSON plotly.js draws (for tests and tools)."""
    return json.loads(fig.to_json())
