"""Figure 5 of the paper: the workspace surface in 3D and from the top (headless, Agg).

The cap is shallow (its height is a few percent of its width), so a 3-D view with autoscaled axes
shows a tall dome. The 3-D view keeps x and y to scale and stretches z by a round factor that is
printed in its title (1 = everything to scale); the top view is to scale with z as colour.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from cauto_opt.analysis.workspace import Workspace
from cauto_opt.errors import InputError

__all__ = ["FIGURE_FORMATS", "plot_workspace", "workspace_figure", "z_stretch"]

#: File extensions the figures can be written as.
FIGURE_FORMATS = (".png", ".svg")
_DPI = 150
#: Height of the 3-D box the z stretch aims at, as a fraction of its width.
_Z_BOX_FRACTION = 0.3
_ROUND_FACTORS = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)


def z_stretch(width: float, height: float) -> int:
    """Round factor (from 1, 2, 5, 10, ...) by which the 3-D view stretches z so that a cap of
    ``height`` over ``width`` (same unit) is visible: the largest not above the one that makes the
    height ``_Z_BOX_FRACTION`` of the width; 1 when the cap is tall enough as it is."""
    if not (width > 0.0 and height > 0.0):
        return 1
    target = _Z_BOX_FRACTION * width / height
    return max([f for f in _ROUND_FACTORS if f <= target], default=1)


def check_figure_path(path: str | Path, option: str = "--plot") -> Path:
    """Refuse a figure path whose extension is not PNG or SVG."""
    p = Path(path)
    if p.suffix.lower() not in FIGURE_FORMATS:
        raise InputError(option, str(path), "a file name ending in .png or .svg")
    return p


def plot_workspace(ws: Workspace, path: str | Path, title: str = "Workspace of the torso endpoint") -> Path:
    """Draw the workspace surface (3D, mm) and its top view with the border, and save to PNG/SVG.

    Parameters
    ----------
    ws : Workspace
    path : str or Path
        Output file; the extension (.png or .svg) selects the format.
    title : str
        Title above both views.

    Returns
    -------
    Path
        The file written (the figure itself: :func:`workspace_figure`).
    """
    p = check_figure_path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    workspace_figure(ws, title).savefig(p, dpi=_DPI, bbox_inches="tight")
    return p


def workspace_figure(ws: Workspace, title: str = "Workspace of the torso endpoint") -> Figure:
    """The figure of :func:`plot_workspace` (3-D surface and top view with the border), nothing
    written; the figure is not registered with pyplot (display it, or ``fig.savefig``)."""
    mm = 1e3 * ws.positions
    fig = Figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot_surface(mm[..., 0], mm[..., 1], mm[..., 2], cmap="viridis", linewidth=0, antialiased=True, alpha=0.9)
    ax.set_xlabel("x0 [mm]")
    ax.set_ylabel("y0 [mm]")
    ax.set_zlabel("z0 [mm]")
    span = np.ptp(mm.reshape(-1, 3), axis=0)
    stretch = z_stretch(float(max(span[0], span[1])), float(span[2]))
    ax.zaxis.set_major_locator(MaxNLocator(3))
    ax.set_box_aspect((float(span[0]) or 1.0, float(span[1]) or 1.0, float(span[2]) * stretch or 1.0))
    ax.set_title("3D view, to scale" if stretch == 1 else f"3D view: x, y to scale, z stretched {stretch}x\n"
                 f"(the cap is {span[2]:.2g} mm high over {max(span[0], span[1]):.3g} mm)")  # fmt: skip
    ax2 = fig.add_subplot(1, 2, 2)
    cs = ax2.contourf(mm[..., 0], mm[..., 1], mm[..., 2], levels=20, cmap="viridis")
    ax2.plot(mm[-1, :, 0], mm[-1, :, 1], "k-", lw=1.5, label="workspace border")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x0 [mm]")
    ax2.set_ylabel("y0 [mm]")
    ax2.set_title(f"top view, to scale (θ max {np.degrees(ws.theta_max.max()):.2f} deg)")
    ax2.legend(loc="upper right", fontsize=8)
    fig.colorbar(cs, ax=ax2, label="z0 [mm]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig
