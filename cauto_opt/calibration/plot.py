"""Residual plot of a calibration: per hold, IMU residual (and tension residual) before and after."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_residuals", "residuals_figure"]


def plot_residuals(result, path: str | Path) -> Path:
    """Write the plot of :func:`residuals_figure` (PNG or SVG); returns the path."""
    from cauto_opt.report.text import plain_tick_labels

    p = Path(path)
    fig = residuals_figure(result)
    plain_tick_labels(fig)  # log ticks as 10⁻¹, not mathtext (design names stay as typed)
    fig.savefig(p, dpi=110)
    return p


def residuals_figure(result):
    """The residual per hold (IMU, and tensions when the problem uses them) before and after the
    calibration, as a matplotlib Figure (nothing written; not registered with pyplot).

    Parameters
    ----------
    result : CalibrationResult
        What :func:`cauto_opt.calibration.calibrate` returns.
    """
    from matplotlib.figure import Figure

    prob = result.problem
    rows = 2 if prob.use_tensions else 1
    fig = Figure(figsize=(9, 3.2 * rows))
    axes = fig.subplots(rows, 1, squeeze=False)
    h = np.arange(prob.n_holds)
    for e, lab, mk in ((result.residual_before, "prior design", "o"), (result.residual_after, "calibrated", "s")):
        axes[0, 0].semilogy(h, np.degrees(np.linalg.norm(e[:3], axis=0)) + 1e-6, mk, ms=4, label=lab)
        if prob.use_tensions:
            axes[1, 0].semilogy(h, np.sqrt(np.mean(e[3:] ** 2, axis=0)) + 1e-6, mk, ms=4, label=lab)
    axes[0, 0].set_ylabel("IMU residual [deg]")
    axes[0, 0].legend(loc="upper right")
    before, after = result.report["residual_rms_before"], result.report["residual_rms_after"]
    axes[0, 0].set_title(f"Calibration residuals per hold: IMU RMS {before['imu_deg']:.3g} -> {after['imu_deg']:.3g} deg")
    if prob.use_tensions:
        axes[1, 0].set_ylabel("tension residual RMS [N]")
        axes[1, 0].set_title(f"tensions RMS {before['tension_N']:.3g} -> {after['tension_N']:.3g} N")
    axes[-1, 0].set_xlabel("hold")
    fig.tight_layout()
    return fig
