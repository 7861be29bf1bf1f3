"""Polar heat maps of the tension-feasibility map (headless, Agg), PNG and SVG.

Each figure shows one quantity over (theta, phi) -- radius = bending angle [deg], polar angle =
bending direction -- with the geometric-workspace boundary (solid) and the wrench-feasible
boundary per direction (dashed).
"""

from __future__ import annotations

import enum
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402

from cauto_opt.analysis.wrench.maps import WrenchWorkspace  # noqa: E402

__all__ = ["MapQuantity", "plot_wrench_maps"]

_DPI = 150
_FORMATS = (".png", ".svg")
#: Room outside the workspace boundary so it stays visible (fraction of the radius).
_RADIUS_PAD = 1.06
_DIVERGING = "RdBu"
_FEASIBLE_COLOUR = "tab:red"


class MapQuantity(enum.Enum):
    """Quantities drawn as heat maps: value is the file stem."""

    FEASIBLE = "feasible"
    CAPACITY_MARGIN = "capacity_margin"
    TENSION_MAX = "tension_max"
    TENSION_MIN = "tension_min"


_LABELS = {
    MapQuantity.FEASIBLE: ("wrench feasible (1) / not (0)", "RdYlGn"),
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


def plot_wrench_maps(ws: WrenchWorkspace, directory: str | Path, title: str = "") -> list[Path]:
    """Draw every :class:`MapQuantity` as a polar heat map; write ``wrench_<quantity>.png`` and ``.svg``.

    Parameters
    ----------
    ws : WrenchWorkspace
    directory : str or Path
        Existing output directory.
    title : str
        Prefix of the figure titles (e.g. the design and load case).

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
    paths: list[Path] = []
    for q in MapQuantity:
        label, cmap = _LABELS[q]
        fig = plt.figure(figsize=(6.4, 5.6))
        ax = fig.add_subplot(projection="polar")
        vals = _values(ws, q)
        kw: dict[str, object] = {"vmin": 0.0, "vmax": 1.0} if q is MapQuantity.FEASIBLE else {}
        finite = vals[np.isfinite(vals)]
        if q is MapQuantity.CAPACITY_MARGIN and finite.size and finite.min() < 0.0 < finite.max():
            kw = {"norm": TwoSlopeNorm(vcenter=0.0, vmin=float(finite.min()), vmax=float(finite.max()))}
            cmap = _DIVERGING
        mesh = ax.pcolormesh(p_edges, r_edges, vals, cmap=cmap, shading="flat", rasterized=True, **kw)
        ax.plot(phi_closed, geo, "k-", lw=1.8, label="geometric-workspace boundary")
        ax.plot(phi_closed, feas, "--", color=_FEASIBLE_COLOUR, lw=1.8, label="wrench-feasible boundary")
        ax.set_rmax(_RADIUS_PAD * float(max(r_edges[-1], np.max(geo))))
        ax.set_title(f"{title}{label}\n(radius: bending angle theta [deg]; angle: direction phi)", fontsize=9)
        fig.colorbar(mesh, ax=ax, shrink=0.8, label=label)
        ax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.15), fontsize=7)
        for ext in _FORMATS:
            p = out / f"wrench_{q.value}{ext}"
            fig.savefig(p, dpi=_DPI, bbox_inches="tight")
            paths.append(p)
        plt.close(fig)
    return paths
