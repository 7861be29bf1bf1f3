"""Figure of the stored experiment trajectory: path in the bending plane with the workspace border,
bending angle and direction against time, servo angles against time."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cauto_opt.report.figures import save_figure  # noqa: E402

__all__ = ["plot_trajectory"]


def plot_trajectory(traj: Mapping[str, Any], directory: Path) -> Path:
    """Draw the stored trajectory (see :func:`cauto_opt.study.trajectory_extra.experiment_trajectory`)."""
    s = traj["samples"]
    t = np.asarray(s["time_s"])
    fig = plt.figure(figsize=(11.0, 4.8))
    ax = fig.add_subplot(1, 3, 1)
    b = traj["border"]
    ax.plot(np.degrees(b["ux_rad"]), np.degrees(b["uy_rad"]), "k-", lw=1.2, label="workspace border")
    ax.plot(np.degrees(s["ux_rad"]), np.degrees(s["uy_rad"]), "-", color="tab:blue", lw=0.9, label="trajectory")
    ax.set_aspect("equal")
    ax.set_xlabel("θ cos φ [deg]")
    ax.set_ylabel("θ sin φ [deg]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("bending plane (cf. paper Fig. 10)")
    ax2 = fig.add_subplot(1, 3, 2)
    ax2.plot(t, np.degrees(s["theta_rad"]), label="θ")
    ax2.plot(t, np.degrees(s["phi_rad"]) / 10.0, label="φ / 10")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("θ, φ / 10 [deg]")
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)
    ax2.set_title("bending angle and direction (cf. Fig. 9)")
    ax3 = fig.add_subplot(1, 3, 3)
    servo = np.degrees(np.asarray(s["servo_angles_rad"]))
    for i in range(servo.shape[1]):
        ax3.plot(t, servo[:, i], lw=0.9, label=f"servo {i + 1}")
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("servo angle [deg]")
    ax3.legend(fontsize=7)
    ax3.grid(alpha=0.3)
    ax3.set_title("servo commands")
    fig.tight_layout()
    return save_figure(fig, directory, "experiment_trajectory")
