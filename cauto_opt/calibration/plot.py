"""Residual plot of a calibration: per hold, IMU residual (and tension residual) before and after."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_residuals(result, path: str | Path) -> Path:
    """Write the plot (PNG or SVG); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    prob = result.problem
    rows = 2 if prob.use_tensions else 1
    fig, axes = plt.subplots(rows, 1, figsize=(9, 3.2 * rows), squeeze=False)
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
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
