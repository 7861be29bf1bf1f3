"""Plot of a sampled trajectory: theta, phi, servo angles, velocities, accelerations, jerks vs time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cauto_opt.analysis.trajectory.results import SampledTrajectory

__all__ = ["PLOT_SUFFIXES", "plot_trajectory", "trajectory_figure"]

#: File types of :func:`plot_trajectory` (by extension).
PLOT_SUFFIXES = (".png", ".svg")

_FIG_SIZE_IN = (9.0, 11.0)
_DPI = 110


def plot_trajectory(tr: SampledTrajectory, path: str | Path, title: str = "") -> Path:
    """Save the six-panel figure of :func:`trajectory_figure` (PNG or SVG by extension,
    :data:`PLOT_SUFFIXES`); returns the path."""
    fig = trajectory_figure(tr, title)
    out = Path(path)
    fig.savefig(out, dpi=_DPI)
    return out


def trajectory_figure(tr: SampledTrajectory, title: str = "") -> Figure:
    """Six panels over time: theta, phi, servo angles, velocities, accelerations and jerks, with the
    design's limits dashed. Nothing is written; the figure is not registered with pyplot (show it
    in a notebook by displaying it, save it with ``fig.savefig``)."""
    d = tr.space.design
    t = tr.time_s
    jerk = np.vstack([np.diff(tr.servo_accelerations_rad_s2, axis=0) * tr.rate_hz, np.full((1, d.n_tendons), np.nan)])
    panels = [
        ("theta [deg]", np.degrees(tr.theta_rad)[:, None], d.bending_angle_max_deg),
        ("phi [deg]", np.degrees(tr.phi_rad)[:, None], None),
        ("servo angle [deg]", np.degrees(tr.servo_angles_rad), None),
        ("servo velocity [rad/s]", tr.servo_velocities_rad_s, d.servo_max_velocity_rad_s),
        ("servo acceleration [rad/s^2]", tr.servo_accelerations_rad_s2, d.servo_max_acceleration_rad_s2),
        ("servo jerk [rad/s^3]", jerk, d.servo_max_jerk_rad_s3),
    ]
    fig = Figure(figsize=_FIG_SIZE_IN)
    axes = fig.subplots(len(panels), 1, sharex=True)
    for ax, (label, y, lim) in zip(axes, panels, strict=True):
        for i in range(y.shape[1]):
            ax.plot(t, y[:, i], lw=1.0, label=f"servo{i + 1}" if y.shape[1] > 1 else None)
        if lim is not None:
            ax.axhline(lim, color="k", ls="--", lw=0.8)
            if label.startswith("servo"):
                ax.axhline(-lim, color="k", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[2].legend(loc="upper right", fontsize="small", ncol=4)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig
