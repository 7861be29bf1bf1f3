"""Figure of the stored experiment trajectory: path in the bending plane with the workspace border,
bending angle and direction against time, servo angles against time; the plan shown solid and,
where stored, the unshaped plan beside it dashed."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cauto_opt.report.figures import save_figure  # noqa: E402
from cauto_opt.study.artifacts import ExperimentTrajectory, PlannedTrajectory  # noqa: E402

__all__ = ["plot_trajectory"]


def _label(plan: PlannedTrajectory, fallback: str) -> str:
    return f"{fallback} (shaping {plan.shaping}, {plan.pretension_N:.4g} N)" if plan.shaping is not None else fallback


def plot_trajectory(traj: ExperimentTrajectory | Mapping[str, Any], directory: Path) -> Path:
    """Draw the stored trajectory (see :func:`cauto_opt.study.trajectory_extra.experiment_trajectory`)."""
    traj = ExperimentTrajectory.coerce(traj)
    shown = "unshaped" if traj.default_error else ("default" if traj.command is not None else "trajectory")
    plans = [(traj, _label(traj, shown), "-")]
    if traj.unshaped is not None:
        plans.append((traj.unshaped, _label(traj.unshaped, "unshaped"), "--"))
    fig = plt.figure(figsize=(11.0, 4.8))
    ax = fig.add_subplot(1, 3, 1)
    if traj.border is not None:
        ax.plot(np.degrees(traj.border.ux_rad), np.degrees(traj.border.uy_rad), "k-", lw=1.2, label="workspace border")
    ax2 = fig.add_subplot(1, 3, 2)
    ax3 = fig.add_subplot(1, 3, 3)
    for k, (plan, label, ls) in enumerate(plans):
        s = plan.samples
        if s is None:
            continue
        t = np.asarray(s.time_s)
        lw, alpha = (0.9, 1.0) if k == 0 else (0.8, 0.7)
        ax.plot(np.degrees(s.ux_rad), np.degrees(s.uy_rad), ls, color="tab:blue" if k == 0 else "tab:red", lw=lw, alpha=alpha, label=label)
        ax2.plot(t, np.degrees(s.theta_rad), ls, color="tab:blue", lw=lw, alpha=alpha, label="θ" + ("" if k == 0 else f", {label}"))
        ax2.plot(t, np.degrees(s.phi_rad) / 10.0, ls, color="tab:orange", lw=lw, alpha=alpha, label="φ / 10" + ("" if k == 0 else f", {label}"))
        servo = np.degrees(np.asarray(s.servo_angles_rad))
        for i in range(servo.shape[1]):
            ax3.plot(t, servo[:, i], ls, color=f"C{i}", lw=lw, alpha=alpha, label=f"servo {i + 1}" if k == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("θ cos φ [deg]")
    ax.set_ylabel("θ sin φ [deg]")
    ax.legend(fontsize=6, loc="upper right")
    ax.set_title("bending plane (cf. paper Fig. 10)")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("θ, φ / 10 [deg]")
    ax2.legend(fontsize=6)
    ax2.grid(alpha=0.3)
    ax2.set_title("bending angle and direction (cf. Fig. 9)")
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("servo angle [deg]")
    ax3.legend(fontsize=7)
    ax3.grid(alpha=0.3)
    ax3.set_title("servo commands" + (" (dashed: unshaped)" if len(plans) > 1 else ""))
    fig.tight_layout()
    return save_figure(fig, directory, "experiment_trajectory")
