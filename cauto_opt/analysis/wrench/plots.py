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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap, TwoSlopeNorm  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from cauto_opt.analysis.wrench.labels import binding_label  # noqa: E402
from cauto_opt.analysis.wrench.maps import WrenchWorkspace  # noqa: E402
from cauto_opt.errors import InputError  # noqa: E402

__all__ = [
    "BindingRun",
    "MapQuantity",
    "binding_label",
    "binding_legend_handles",
    "binding_styles",
    "binding_summary",
    "draw_binding_polar",
    "load_case_text",
    "plot_binding_limits",
    "plot_wrench_maps",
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


def plot_wrench_maps(ws: WrenchWorkspace, directory: str | Path, title: str = "") -> list[Path]:
    """Draw every :class:`MapQuantity` as a polar heat map; write ``wrench_<quantity>.png`` and ``.svg``.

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
    m = ws.map
    th_deg = np.degrees(m.theta_rad)
    r_edges = _edges(th_deg, low=0.0)
    p_edges = _edges(m.phi_rad)
    phi_closed = np.concatenate([m.phi_rad, m.phi_rad[:1] + 2.0 * np.pi])
    geo = np.degrees(np.concatenate([m.geometric_theta_max_rad, m.geometric_theta_max_rad[:1]]))
    feas = np.degrees(np.concatenate([ws.theta_feasible_per_direction_rad, ws.theta_feasible_per_direction_rad[:1]]))
    loads = load_case_text([lc.name for lc in m.load_cases])
    paths: list[Path] = []
    for q in MapQuantity:
        label, cmap = _LABELS[q]
        fig = plt.figure(figsize=(6.4, 5.8))
        ax = fig.add_subplot(projection="polar")
        vals = _values(ws, q)
        kw: dict[str, Any] = {}
        ticks = None
        finite = vals[np.isfinite(vals)]
        if q is MapQuantity.FEASIBLE:  # yes/no: two colours and a legend, no continuous scale
            cmap = ListedColormap(list(_YES_NO_COLOURS))
            kw = {"norm": BoundaryNorm([-0.5, 0.5, 1.5], 2)}
        elif q is MapQuantity.CAPACITY_MARGIN and finite.size and finite.min() < 0.0 < finite.max():
            kw = {"norm": TwoSlopeNorm(vcenter=0.0, vmin=float(finite.min()), vmax=float(finite.max()))}
            ticks = _signed_ticks(float(finite.min()), float(finite.max()))
            cmap = _DIVERGING
        mesh = ax.pcolormesh(p_edges, r_edges, vals, cmap=cmap, shading="flat", rasterized=True, **kw)
        ax.plot(phi_closed, geo, "k-", lw=1.8, label="geometric-workspace boundary")
        on_red = q is MapQuantity.FEASIBLE or cmap == _DIVERGING  # a red dashed line would vanish there
        ax.plot(phi_closed, feas, "--", color="k" if on_red else _FEASIBLE_COLOUR, lw=1.8, label="wrench-feasible boundary")
        ax.set_rmax(_RADIUS_PAD * float(max(r_edges[-1], np.max(geo))))
        ax.set_title(f"{title}{label}\n{loads}\n{_POLAR_AXES}", fontsize=8)
        handles, _ = ax.get_legend_handles_labels()
        if q is MapQuantity.FEASIBLE:
            handles += [Patch(color=_YES_NO_COLOURS[1], label="feasible (every load case held)"),
                        Patch(color=_YES_NO_COLOURS[0], label="not feasible (some load case not held)")]  # fmt: skip
        else:
            cb = fig.colorbar(mesh, ax=ax, shrink=0.8, label=label)
            if ticks is not None:
                cb.set_ticks(ticks)
        ax.legend(handles=handles, loc="lower left", bbox_to_anchor=(-0.15, -0.2), fontsize=7)
        for ext in _FORMATS:
            p = out / f"wrench_{q.value}{ext}"
            fig.savefig(p, dpi=_DPI, bbox_inches="tight")
            paths.append(p)
        plt.close(fig)
    return paths


# ------------------------------------------------------------------------------ binding limits

#: Marker of a label by the kind of its first limit.
#: Index of grey in tab10 (kept for the bending limit).
_GREY = 7
_MARKERS = {"bending limit": "o", "tension max": "^", "tension min": "v", "tendon length max": "s", "tendon length min": "D"}


def _marker(label: str) -> str:
    first = label.split(" + ")[0].split(",")[0]
    return _MARKERS.get(first, "X")


def binding_styles(labels: Sequence[str]) -> dict[str, tuple[Any, str]]:
    """A colour and a marker for each readable label (most frequent first; the same labels get the
    same styles in every figure drawn with one call's result)."""
    counts: dict[str, int] = {}
    for lab in labels:
        counts[lab] = counts.get(lab, 0) + 1
    order = sorted(counts, key=lambda k: (k != "bending limit", -counts[k], k))
    palette = [c for i, c in enumerate(plt.get_cmap("tab10").colors) if i != _GREY] + list(plt.get_cmap("Dark2").colors)
    styles: dict[str, tuple[Any, str]] = {}
    i = 0
    for lab in order:
        if lab == "bending limit":
            styles[lab] = ("0.45", _marker(lab))
            continue
        styles[lab] = (palette[i % len(palette)], _marker(lab))
        i += 1
    return styles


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
            ax.scatter(phi[sel], th[sel], s=22, color=colour, marker=marker, edgecolor="k", linewidth=0.3, zorder=3)
    rmax = max([float(np.nanmax(th)) if th.size else 1.0]
               + ([math.degrees(bending_limit_rad)] if bending_limit_rad is not None else []))  # fmt: skip
    ax.set_rmax(_RADIUS_PAD * rmax)
    ax.tick_params(labelsize=7)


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
    for lab, (colour, marker) in styles.items():
        if lab in shown:
            out.append(Line2D([], [], ls="", marker=marker, color=colour, markeredgecolor="k", markeredgewidth=0.3,
                              label=f"stops at: {lab}"))  # fmt: skip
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
        The files written (empty without binding data).
    """
    if not ws.binding_per_direction:
        return []
    out = Path(directory)
    m = ws.map
    readable = [binding_label(b) for b in ws.binding_per_direction]
    styles = binding_styles(readable)
    fig = plt.figure(figsize=(6.6, 6.6))
    ax = fig.add_subplot(projection="polar")
    draw_binding_polar(ax, m.phi_rad, ws.theta_feasible_per_direction_rad, ws.binding_per_direction, styles,
                       bending_limit_rad=float(m.theta_rad[-1]), geometric_theta_rad=m.geometric_theta_max_rad)  # fmt: skip
    loads = load_case_text([lc.name for lc in m.load_cases])
    ax.set_title(f"{title}binding limit per direction\n{loads}\n{_POLAR_AXES}", fontsize=8)
    fig.legend(handles=binding_legend_handles(styles, readable), loc="lower center", fontsize=7, ncol=2,
               bbox_to_anchor=(0.5, -0.02 - 0.018 * math.ceil(len(styles) / 2)))  # fmt: skip
    paths = []
    for ext in _FORMATS:
        p = out / f"wrench_binding{ext}"
        fig.savefig(p, dpi=_DPI, bbox_inches="tight")
        paths.append(p)
    plt.close(fig)
    return paths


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
