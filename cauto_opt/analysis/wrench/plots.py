"""Polar heat maps of the tension-feasibility map and the binding-limit plot (headless, Agg), PNG and SVG.

Each heat map shows one quantity over (θ, φ) -- radius = bending angle θ [deg], polar angle =
bending direction φ -- with the geometric-workspace boundary (solid) and the wrench-feasible
boundary per direction (dashed). The map combines every load case: a pose is feasible only if
every load case is held there, and each quantity is the worst over them; the titles say which.

The binding-limit plot shows, per direction, where the wrench-feasible run from the straight pose
ends and which limit stops it there (:attr:`WrenchWorkspace.binding_per_direction`), one colour and
marker per limit, with readable names (:func:`binding_label`: ``tension_max[1]`` -> "tension max,
tendon 1").
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap, TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from cauto_opt.analysis.wrench.labels import binding_label
from cauto_opt.analysis.wrench.maps import WrenchWorkspace
from cauto_opt.errors import InputError

__all__ = [
    "BindingRun",
    "MapQuantity",
    "binding_family",
    "binding_label",
    "binding_legend_handles",
    "binding_limits_figure",
    "binding_styles",
    "binding_summary",
    "draw_binding_polar",
    "load_case_text",
    "map_difference",
    "plot_binding_limits",
    "plot_wrench_map_comparison",
    "plot_wrench_maps",
    "tidy_polar_axis",
    "wrench_map_comparison_figure",
    "wrench_map_figures",
]

_DPI = 150
_FORMATS = (".png", ".svg")
#: Room outside the workspace boundary so it stays visible (fraction of the radius).
_RADIUS_PAD = 1.06
_DIVERGING = "RdBu"
_FEASIBLE_COLOUR = "tab:red"
#: Colours of the yes/no feasibility map: (not feasible, feasible).
_YES_NO_COLOURS = ("#d95f02", "#1b9e77")
_POLAR_AXES = "(radius: bending angle θ [deg]; angle: direction φ)"


#: Where the radial tick labels of a polar map sit: between the 45 and 90 deg spokes.
_RLABEL_ANGLE_DEG = 67.5
#: Radial ticks are labelled up to this fraction of the radius (clear of the border curves).
_RLABEL_MAX = 0.82


def tidy_polar_axis(ax: Any, labelsize: float = 7, n_ticks: int = 4, angle_deg: float = _RLABEL_ANGLE_DEG) -> None:
    """Readable radial ticks on a polar axis (call after its radius is set): at most ``n_ticks``
    round values, none near the outer border (where the workspace and feasibility borders run),
    labelled between two spokes on a light box so that grid circles and heat maps do not hide them."""
    r0, r1 = ax.get_ylim()
    ticks = MaxNLocator(nbins=n_ticks, steps=[1, 2, 2.5, 5, 10]).tick_values(r0, r1)
    ticks = [float(t) for t in ticks if r0 < t <= r0 + _RLABEL_MAX * (r1 - r0)]
    if ticks:
        ax.set_yticks(ticks)
    ax.set_ylim(r0, r1)
    ax.set_rlabel_position(angle_deg)
    ax.tick_params(labelsize=labelsize)
    for lab in ax.get_yticklabels():
        lab.set_bbox({"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.8})


class MapQuantity(enum.Enum):
    """Quantities drawn as heat maps: value is the file stem."""

    FEASIBLE = "feasible"
    CAPACITY_MARGIN = "capacity_margin"
    TENSION_MAX = "tension_max"
    TENSION_MIN = "tension_min"


_LABELS = {
    MapQuantity.FEASIBLE: ("wrench feasible or not", "RdYlGn"),
    MapQuantity.CAPACITY_MARGIN: ("capacity margin [N m]", "viridis"),
    MapQuantity.TENSION_MAX: ("largest tendon tension [N]", "magma"),
    MapQuantity.TENSION_MIN: ("smallest tendon tension [N]", "cividis"),
}


def _values(ws: WrenchWorkspace, q: MapQuantity) -> np.ndarray:
    m = ws.map
    data = {
        MapQuantity.FEASIBLE: m.feasible.astype(float),
        MapQuantity.CAPACITY_MARGIN: m.capacity_margin,
        MapQuantity.TENSION_MAX: m.tension_max_N,
        MapQuantity.TENSION_MIN: m.tension_min_N,
    }[q]
    data = np.where(m.in_workspace & np.isfinite(data), data, np.nan)
    return data


def _edges(centres: np.ndarray, low: float | None = None) -> np.ndarray:
    step = centres[1] - centres[0] if centres.size > 1 else 1.0
    e = np.concatenate([centres - 0.5 * step, [centres[-1] + 0.5 * step]])
    if low is not None:
        e[0] = max(e[0], low)
    return e


def load_case_text(names: Sequence[str]) -> str:
    """Which load cases a combined map shows, in words (every one must hold)."""
    names = [str(n) for n in names]
    if len(names) == 1:
        return f"load case: {names[0]}"
    every = "both load cases" if len(names) == 2 else f"all {len(names)} load cases"
    return f"{every} must hold (worst over them shown): " + "; ".join(names)


def _signed_ticks(vmin: float, vmax: float) -> np.ndarray:
    """Colourbar ticks of a scale centred on 0: nice ticks on each side, 0 and at least one below it."""
    neg = MaxNLocator(nbins=3).tick_values(vmin, 0.0)
    pos = MaxNLocator(nbins=4).tick_values(0.0, vmax)
    ticks = np.unique(np.concatenate([neg[(neg >= vmin) & (neg <= 0.0)], pos[(pos >= 0.0) & (pos <= vmax)], [0.0]]))
    if not np.any(ticks < 0.0):
        ticks = np.concatenate([[float(f"{vmin:.2g}") if float(f"{vmin:.2g}") >= vmin else vmin], ticks])
    return ticks


@dataclass(frozen=True)
class _MapGeometry:
    """Polar cell edges and the boundary curves of one map (degrees, closed over φ)."""

    r_edges: np.ndarray
    p_edges: np.ndarray
    phi_closed: np.ndarray
    geo: np.ndarray
    feas: np.ndarray

    @staticmethod
    def of(ws: WrenchWorkspace) -> _MapGeometry:
        m = ws.map
        return _MapGeometry(
            r_edges=_edges(np.degrees(m.theta_rad), low=0.0),
            p_edges=_edges(m.phi_rad),
            phi_closed=np.concatenate([m.phi_rad, m.phi_rad[:1] + 2.0 * np.pi]),
            geo=np.degrees(np.concatenate([m.geometric_theta_max_rad, m.geometric_theta_max_rad[:1]])),
            feas=np.degrees(np.concatenate([ws.theta_feasible_per_direction_rad, ws.theta_feasible_per_direction_rad[:1]])),
        )

    @property
    def rmax(self) -> float:
        return _RADIUS_PAD * float(max(self.r_edges[-1], np.nanmax(self.geo)))


def _scale(q: MapQuantity, finite: np.ndarray) -> tuple[Any, dict[str, Any], np.ndarray | None]:
    """Colour map, norm keywords and colour-bar ticks of ``q`` over the values ``finite``."""
    cmap: Any = _LABELS[q][1]
    if q is MapQuantity.FEASIBLE:  # yes/no: two colours and a legend, no continuous scale
        return ListedColormap(list(_YES_NO_COLOURS)), {"norm": BoundaryNorm([-0.5, 0.5, 1.5], 2)}, None
    if q is MapQuantity.CAPACITY_MARGIN and finite.size and finite.min() < 0.0 < finite.max():
        vmin, vmax = float(finite.min()), float(finite.max())
        return _DIVERGING, {"norm": TwoSlopeNorm(vcenter=0.0, vmin=vmin, vmax=vmax)}, _signed_ticks(vmin, vmax)
    if finite.size:
        return cmap, {"vmin": float(finite.min()), "vmax": float(finite.max())}, None
    return cmap, {}, None


def _draw_map(ax: Any, g: _MapGeometry, vals: np.ndarray, cmap: Any, kw: Mapping[str, Any], dark_lines: bool,
              rmax: float | None = None) -> Any:  # fmt: skip
    """One polar heat map with the geometric (solid) and wrench-feasible (dashed) borders."""
    mesh = ax.pcolormesh(g.p_edges, g.r_edges, vals, cmap=cmap, shading="flat", rasterized=True, **kw)
    ax.plot(g.phi_closed, g.geo, "k-", lw=1.8, label="geometric-workspace boundary")
    ax.plot(g.phi_closed, g.feas, "--", color="k" if dark_lines else _FEASIBLE_COLOUR, lw=1.8, label="wrench-feasible boundary")
    ax.set_rmax(g.rmax if rmax is None else rmax)
    tidy_polar_axis(ax)
    return mesh


#: Room between a polar map and its colour bar (fraction of the axes), so the "0°" label stays clear.
_COLORBAR_PAD = 0.12


def _figure(**kw: Any) -> Figure:
    """A figure drawn by Agg that pyplot does not manage (nothing stays open; a notebook displays it)."""
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def _write(fig: Figure, paths: Sequence[Path]) -> None:
    for p in paths:
        fig.savefig(p, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)  # a no-op for a figure pyplot does not manage; callers hooking close see each figure


def plot_wrench_maps(ws: WrenchWorkspace, directory: str | Path, title: str = "") -> list[Path]:
    """Draw every :class:`MapQuantity` as a polar heat map (:func:`wrench_map_figures`); write
    ``wrench_<quantity>.png`` and ``.svg``.

    Parameters
    ----------
    ws : WrenchWorkspace
    directory : str or Path
        Existing output directory.
    title : str
        Prefix of the figure titles (e.g. the design); the load cases are added below it.

    Returns
    -------
    paths : list of Path
        The files written.
    """
    out = Path(directory)
    paths: list[Path] = []
    for q, fig in wrench_map_figures(ws, title).items():
        files = [out / f"wrench_{q.value}{ext}" for ext in _FORMATS]
        _write(fig, files)
        paths += files
    return paths


def wrench_map_figures(ws: WrenchWorkspace, title: str = "") -> dict[MapQuantity, Figure]:
    """One polar heat map per :class:`MapQuantity` (the figures :func:`plot_wrench_maps` writes),
    nothing written.

    Parameters
    ----------
    ws : WrenchWorkspace
    title : str
        Prefix of the figure titles (e.g. the design); the load cases are added below it.

    Returns
    -------
    dict
        :class:`MapQuantity` -> matplotlib Figure (not managed by pyplot: display it, or save it
        with ``fig.savefig``).
    """
    g = _MapGeometry.of(ws)
    loads = load_case_text([lc.name for lc in ws.map.load_cases])
    figures: dict[MapQuantity, Figure] = {}
    for q in MapQuantity:
        label = _LABELS[q][0]
        fig = _figure(figsize=(6.8, 5.8))
        ax = fig.add_subplot(projection="polar")
        vals = _values(ws, q)
        cmap, kw, ticks = _scale(q, vals[np.isfinite(vals)])
        mesh = _draw_map(ax, g, vals, cmap, kw, dark_lines=q is MapQuantity.FEASIBLE or cmap == _DIVERGING)
        ax.set_title(f"{title}{label}\n{loads}\n{_POLAR_AXES}", fontsize=8)
        handles, _ = ax.get_legend_handles_labels()
        if q is MapQuantity.FEASIBLE:
            handles += [Patch(color=_YES_NO_COLOURS[1], label="feasible (every load case held)"),
                        Patch(color=_YES_NO_COLOURS[0], label="not feasible (some load case not held)")]  # fmt: skip
        else:
            cb = fig.colorbar(mesh, ax=ax, shrink=0.8, pad=_COLORBAR_PAD, label=label)
            if ticks is not None:
                cb.set_ticks(ticks)
        ax.legend(handles=handles, loc="lower left", bbox_to_anchor=(-0.15, -0.2), fontsize=7)
        figures[q] = fig
    return figures


#: Largest difference between two maps (fraction of the first map's value range) drawn as "near identical".
NEAR_IDENTICAL = 0.02


def map_difference(a: WrenchWorkspace, b: WrenchWorkspace, q: MapQuantity) -> np.ndarray | None:
    """``q`` of ``b`` minus that of ``a`` per cell (NaN outside either workspace); None when the two
    maps are not on the same pose grid."""
    ma, mb = a.map, b.map
    if ma.theta_rad.shape != mb.theta_rad.shape or ma.phi_rad.shape != mb.phi_rad.shape:
        return None
    if not (np.allclose(ma.theta_rad, mb.theta_rad) and np.allclose(ma.phi_rad, mb.phi_rad)):
        return None
    return _values(b, q) - _values(a, q)


def plot_wrench_map_comparison(panels: Sequence[tuple[str, WrenchWorkspace]], quantities: Sequence[MapQuantity],
                               path: str | Path, title: str = "", difference: bool = True) -> list[Path]:  # fmt: skip
    """Small multiples: one row per quantity, one column per design in ``panels`` (title, map), one
    colour bar per row shared by its designs; with ``difference`` and two designs on one pose grid,
    a last column shows the second minus the first on a scale centred on 0. Writes ``path`` (.png)
    and its .svg; returns both (the figure: :func:`wrench_map_comparison_figure`).
    """
    path = Path(path)
    paths = [path.with_suffix(ext) for ext in _FORMATS]
    _write(wrench_map_comparison_figure(panels, quantities, title, difference), paths)
    return paths


def wrench_map_comparison_figure(panels: Sequence[tuple[str, WrenchWorkspace]], quantities: Sequence[MapQuantity],
                                 title: str = "", difference: bool = True) -> Figure:  # fmt: skip
    """The small multiples of :func:`plot_wrench_map_comparison` as a Figure, nothing written (not
    managed by pyplot: display it, or ``fig.savefig``)."""
    n = len(panels)
    diff = difference and n == 2 and all(map_difference(panels[0][1], panels[1][1], q) is not None for q in quantities)
    cols = n + (1 if diff else 0)
    geos = [_MapGeometry.of(ws) for _, ws in panels]
    rmax = max(g.rmax for g in geos)
    fig = _figure(figsize=(4.0 * cols + 1.6, 4.2 * len(quantities) + 0.9), layout="constrained")
    axes = fig.subplots(len(quantities), cols, subplot_kw={"projection": "polar"}, squeeze=False)
    loads = load_case_text([lc.name for lc in panels[0][1].map.load_cases])
    short = [name.split("\n")[0] for name, _ in panels]
    for r, q in enumerate(quantities):
        label = _LABELS[q][0]
        vals = [_values(ws, q) for _, ws in panels]
        finite = np.concatenate([v[np.isfinite(v)] for v in vals])
        cmap, kw, ticks = _scale(q, finite)
        dark = q is MapQuantity.FEASIBLE or cmap == _DIVERGING
        mesh = None
        for c, ((name, _), g, v) in enumerate(zip(panels, geos, vals, strict=True)):
            ax = axes[r][c]
            mesh = _draw_map(ax, g, v, cmap, kw, dark, rmax=rmax)
            ax.set_title(f"{name}\n{label}", fontsize=8)
        if mesh is not None and q is not MapQuantity.FEASIBLE:
            cb = fig.colorbar(mesh, ax=axes[r][:n], shrink=0.85, pad=0.04, label=label)
            if ticks is not None:
                cb.set_ticks(ticks)
        if diff:
            ax = axes[r][n]
            d = map_difference(panels[0][1], panels[1][1], q)
            span = float(np.nanmax(np.abs(d))) if np.isfinite(d).any() else 0.0
            spread = float(finite.max() - finite.min()) if finite.size else 0.0
            lim = span if span > 0.0 else 1.0
            dmesh = _draw_map(ax, geos[1], d, "PuOr_r", {"vmin": -lim, "vmax": lim}, True, rmax=rmax)
            same = span <= NEAR_IDENTICAL * spread
            ax.set_title(f"difference: {short[1]} − {short[0]}\n"
                         + ("near identical, " if same else "") + f"largest {span:.3g} ({label})", fontsize=8)  # fmt: skip
            fig.colorbar(dmesh, ax=ax, shrink=0.85, pad=0.04, label=f"difference [{label.split('[')[-1]}" if "[" in label else "difference")
    handles, _ = axes[0][0].get_legend_handles_labels()
    fig.legend(handles=handles, loc="outside lower center", ncol=2, fontsize=8)
    fig.suptitle(f"{title}{loads}\n{_POLAR_AXES}", fontsize=9)
    return fig


# ------------------------------------------------------------------------------ binding limits

#: Colour of each family of limits: one limit kind, or a tie of several kinds (joined with " + ").
_FAMILY_COLOURS = {
    "bending limit": "0.55",
    "tension min": "#1f77b4",
    "tension max": "#d62728",
    "tendon length min": "#2ca02c",
    "tendon length max": "#9467bd",
    "tension min + tendon length min": "#ff7f0e",
    "tension min + tendon length max": "#17becf",
    "tension max + tendon length min": "#8c564b",
    "tension max + tendon length max": "#e377c2",
    "tension max + tension min": "#bcbd22",
}
#: Colours of the other ties and unknown labels, in order of appearance.
_SPARE_COLOURS = ("#7f7f00", "#003f5c", "#a05195", "#665191", "#2f4b7c", "#ff6361")
#: Markers of the members of one family (the tendons differ), in order of frequency; hollow after these.
_VARIANT_MARKERS = ("o", "^", "s", "D", "v", "P", "X", "*", "h", "<", ">", "p")


def binding_family(label: str) -> str:
    """The family of a readable binding label: its limit kinds without the tendons, a tie joined
    with ``" + "`` (``"tension min, tendons 1, 4 + tendon length min, tendon 3"`` -> ``"tension min
    + tendon length min"``; ``"bending limit"`` stays)."""
    kinds = [part.split(",")[0].strip() for part in str(label).split(" + ")]
    return " + ".join(dict.fromkeys(kinds))


def binding_styles(labels: Sequence[str]) -> dict[str, tuple[Any, str]]:
    """A colour and a marker for each readable label: one hue per family (:func:`binding_family`:
    the limit kind, or a tie of kinds), and per member of a family (which tendons) its own marker
    and shade of that hue, dark to light; hollow (``marker + "_"``: drawn unfilled) past the list of
    markers. Ordered by family (bending limit
    first, then the families with most directions), members by frequency; the same labels get the
    same styles in every figure drawn with one call's result."""
    counts: dict[str, int] = {}
    for lab in labels:
        counts[lab] = counts.get(lab, 0) + 1
    families: dict[str, list[str]] = {}
    for lab in counts:
        families.setdefault(binding_family(lab), []).append(lab)
    fam_order = sorted(families, key=lambda f: (f != "bending limit", -sum(counts[x] for x in families[f]), f))
    styles: dict[str, tuple[Any, str]] = {}
    spare = 0
    for fam in fam_order:
        colour = _FAMILY_COLOURS.get(fam)
        if colour is None:
            colour = _SPARE_COLOURS[spare % len(_SPARE_COLOURS)]
            spare += 1
        members = sorted(families[fam], key=lambda k: (-counts[k], k))
        for i, lab in enumerate(members):
            marker = _VARIANT_MARKERS[i % len(_VARIANT_MARKERS)]
            styles[lab] = (_shade(colour, i, len(members)), marker if i < len(_VARIANT_MARKERS) else marker + "_")
    return styles


#: Range of the shades of one family: from this much towards black to this much towards white.
_SHADE_DARK, _SHADE_LIGHT = 0.35, 0.45


def _shade(colour: Any, i: int, n: int) -> tuple[float, float, float]:
    """The ``i``-th of ``n`` shades of ``colour`` (same hue, dark to light; the colour itself for one)."""
    from matplotlib.colors import to_rgb

    rgb = np.asarray(to_rgb(colour))
    if n <= 1:
        return tuple(float(c) for c in rgb)
    t = -_SHADE_DARK + (_SHADE_DARK + _SHADE_LIGHT) * i / (n - 1)
    out = rgb * (1.0 + t) if t < 0 else rgb + (1.0 - rgb) * t
    return tuple(float(c) for c in np.clip(out, 0.0, 1.0))


def _marker_kw(colour: Any, marker: str) -> dict[str, Any]:
    """Scatter keywords of a binding style (a trailing ``_`` marks a hollow marker)."""
    if marker.endswith("_"):
        return {"marker": marker[:-1], "facecolor": "white", "edgecolor": colour, "linewidth": 1.2}
    return {"marker": marker, "color": colour, "edgecolor": "k", "linewidth": 0.3}


def draw_binding_polar(
    ax: Any,
    phi_rad: np.ndarray,
    theta_rad: np.ndarray,
    binding: Sequence[str],
    styles: dict[str, tuple[Any, str]],
    bending_limit_rad: float | None = None,
    geometric_theta_rad: np.ndarray | None = None,
) -> None:
    """Draw the binding limit per direction on a polar axis.

    Parameters
    ----------
    ax : matplotlib polar Axes
    phi_rad : ndarray, shape (n,)
        Directions [rad] (open: no repeated 2 pi).
    theta_rad : ndarray, shape (n,)
        Wrench-feasible bending angle per direction [rad].
    binding : sequence of str, shape (n,)
        Raw labels of the analysis (:func:`binding_label` makes them readable).
    styles : dict
        From :func:`binding_styles` over the readable labels.
    bending_limit_rad : float, optional
        Drawn as a dotted circle.
    geometric_theta_rad : ndarray, shape (n,), optional
        Geometric-workspace boundary at ``dl = 0`` per direction (thin solid line).
    """
    phi = np.asarray(phi_rad, float)
    th = np.degrees(np.asarray(theta_rad, float))
    closed = np.r_[np.arange(phi.size), 0]
    phi_c = np.r_[phi, phi[:1] + 2.0 * np.pi][: closed.size] if phi.size else phi
    if bending_limit_rad is not None:
        ring = np.linspace(0.0, 2.0 * np.pi, 361)
        ax.plot(ring, np.full(ring.size, math.degrees(bending_limit_rad)), ":", color="0.3", lw=1.0)
    if geometric_theta_rad is not None and phi.size:
        geo = np.degrees(np.asarray(geometric_theta_rad, float))
        ax.plot(phi_c, geo[closed], "-", color="0.65", lw=1.0)
    if phi.size:
        ax.plot(phi_c, th[closed], "-", color="0.2", lw=0.7)
    labels = np.array([binding_label(b) for b in binding], dtype=object)
    for lab, (colour, marker) in styles.items():
        sel = labels == lab
        if sel.any():
            ax.scatter(phi[sel], th[sel], s=30, zorder=3, **_marker_kw(colour, marker))
    rmax = max([float(np.nanmax(th)) if th.size else 1.0]
               + ([math.degrees(bending_limit_rad)] if bending_limit_rad is not None else []))  # fmt: skip
    ax.set_rmax(_RADIUS_PAD * rmax)
    tidy_polar_axis(ax, labelsize=7)


def binding_legend_handles(styles: dict[str, tuple[Any, str]], present: Sequence[str], bending_limit: bool = True,
                           geometric: bool = True) -> list[Any]:  # fmt: skip
    """Legend entries: one per readable label in ``present`` (in ``styles`` order) plus the reference curves."""
    from matplotlib.lines import Line2D

    shown = set(present)
    out: list[Any] = [Line2D([], [], color="0.2", lw=0.7, label="wrench-feasible border")]
    if bending_limit:
        out.append(Line2D([], [], ls=":", color="0.3", lw=1.0, label="bending limit"))
    if geometric:
        out.append(Line2D([], [], color="0.65", lw=1.0, label="geometric boundary (dl = 0)"))
    members: dict[str, int] = {}
    for lab in styles:
        if lab in shown:
            members[binding_family(lab)] = members.get(binding_family(lab), 0) + 1
    family = None
    for lab, (colour, marker) in styles.items():
        if lab in shown:
            fam = binding_family(lab)
            if fam != family and members[fam] > 1:  # a heading entry per family of several members
                tie = ", binding together" if " + " in fam else ""
                out.append(Patch(facecolor=styles[lab][0], edgecolor="none", label=f"{fam}{tie} (shade and marker: which tendons)"))
            family = fam
            hollow = marker.endswith("_")
            out.append(Line2D([], [], ls="", marker=marker.rstrip("_"), markersize=6, color=colour,
                              markerfacecolor="white" if hollow else colour, markeredgecolor=colour if hollow else "k",
                              markeredgewidth=1.2 if hollow else 0.3, label=f"stops at: {lab}"))  # fmt: skip
    return out


def plot_binding_limits(ws: WrenchWorkspace, directory: str | Path, title: str = "") -> list[Path]:
    """Polar plot of the limit that binds in each direction; writes ``wrench_binding.png`` and ``.svg``.

    Parameters
    ----------
    ws : WrenchWorkspace
        With :attr:`~WrenchWorkspace.binding_per_direction` (an empty one writes nothing).
    directory : str or Path
        Existing output directory.
    title : str
        Prefix of the title (e.g. the design); the load cases are added below it.

    Returns
    -------
    paths : list of Path
        The files written (empty without binding data); the figure: :func:`binding_limits_figure`.
    """
    fig = binding_limits_figure(ws, title)
    if fig is None:
        return []
    paths = [Path(directory) / f"wrench_binding{ext}" for ext in _FORMATS]
    _write(fig, paths)
    return paths


def binding_limits_figure(ws: WrenchWorkspace, title: str = "") -> Figure | None:
    """The binding-limit plot of :func:`plot_binding_limits` as a Figure, nothing written (not
    managed by pyplot); None when ``ws`` has no binding data."""
    if not ws.binding_per_direction:
        return None
    m = ws.map
    readable = [binding_label(b) for b in ws.binding_per_direction]
    styles = binding_styles(readable)
    fig = _figure(figsize=(6.6, 6.6), layout="constrained")
    ax = fig.add_subplot(projection="polar")
    draw_binding_polar(ax, m.phi_rad, ws.theta_feasible_per_direction_rad, ws.binding_per_direction, styles,
                       bending_limit_rad=float(m.theta_rad[-1]), geometric_theta_rad=m.geometric_theta_max_rad)  # fmt: skip
    loads = load_case_text([lc.name for lc in m.load_cases])
    ax.set_title(f"{title}binding limit per direction\n{loads}\n{_POLAR_AXES}", fontsize=8)
    fig.legend(handles=binding_legend_handles(styles, readable), loc="outside lower center", fontsize=7, ncol=2)
    return fig


@dataclass(frozen=True)
class BindingRun:
    """One binding limit over the directions where it stops the feasible run.

    Attributes
    ----------
    label : str
        Readable name (:func:`binding_label`).
    n_directions : int
    phi_ranges_rad : tuple of (float, float)
        Contiguous direction ranges [rad] (first, last direction of each run; a run across φ = 0
        starts at its first direction below 2 pi).
    theta_min_rad, theta_max_rad : float
        Smallest and largest wrench-feasible bending angle over those directions [rad].
    """

    label: str
    n_directions: int
    phi_ranges_rad: tuple[tuple[float, float], ...]
    theta_min_rad: float
    theta_max_rad: float


def binding_summary(phi_rad: np.ndarray, theta_rad: np.ndarray, binding: Sequence[str]) -> list[BindingRun]:
    """Group the directions by binding limit (most directions first).

    Parameters
    ----------
    phi_rad, theta_rad : ndarray, shape (n,)
        Directions (evenly spaced over a full turn, open) and the wrench-feasible bending angle [rad].
    binding : sequence of str, shape (n,)
        Raw labels of the analysis.
    """
    phi = np.asarray(phi_rad, float)
    th = np.asarray(theta_rad, float)
    labels = [binding_label(b) for b in binding]
    n = len(labels)
    if not (phi.size == th.size == n):
        raise InputError("binding", n, f"one label per direction ({phi.size} directions, {th.size} angles)")
    out = []
    for lab in dict.fromkeys(labels):
        idx = [i for i in range(n) if labels[i] == lab]
        runs: list[list[int]] = []
        for i in idx:
            if runs and runs[-1][-1] == i - 1:
                runs[-1].append(i)
            else:
                runs.append([i])
        if len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == n - 1:  # a run across phi = 0
            runs[0] = runs.pop() + runs[0]
        sel = np.array(idx)
        out.append(BindingRun(lab, len(idx), tuple((float(phi[r[0]]), float(phi[r[-1]])) for r in runs),
                              float(np.min(th[sel])), float(np.max(th[sel]))))  # fmt: skip
    return sorted(out, key=lambda r: (-r.n_directions, r.label))
