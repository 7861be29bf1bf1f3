"""Figure 5 of the paper: the workspace surface in 3D and from the top (headless, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cauto_opt.analysis.workspace import Workspace  # noqa: E402
from cauto_opt.errors import InputError  # noqa: E402

__all__ = ["FIGURE_FORMATS", "plot_workspace"]

#: File extensions the figures can be written as.
FIGURE_FORMATS = (".png", ".svg")
_DPI = 150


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
    """
    p = check_figure_path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    mm = 1e3 * ws.positions
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot_surface(mm[..., 0], mm[..., 1], mm[..., 2], cmap="viridis", linewidth=0, antialiased=True, alpha=0.9)
    ax.set_xlabel("x0 [mm]")
    ax.set_ylabel("y0 [mm]")
    ax.set_zlabel("z0 [mm]")
    ax.set_title("3D view")
    ax2 = fig.add_subplot(1, 2, 2)
    cs = ax2.contourf(mm[..., 0], mm[..., 1], mm[..., 2], levels=20, cmap="viridis")
    ax2.plot(mm[-1, :, 0], mm[-1, :, 1], "k-", lw=1.5, label="workspace border")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x0 [mm]")
    ax2.set_ylabel("y0 [mm]")
    ax2.set_title(f"top view (theta max {np.degrees(ws.theta_max.max()):.2f} deg)")
    ax2.legend(loc="upper right", fontsize=8)
    fig.colorbar(cs, ax=ax2, label="z0 [mm]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(p, dpi=_DPI)
    plt.close(fig)
    return p
