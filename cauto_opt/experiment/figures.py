"""Figures of the paper's experiment (its Figs. 8-12) from an :class:`~.analysis.ExperimentResult`.

Each figure is a PNG (matplotlib, Agg) named after the paper's figure: ``fig08_bending_xy.png``
(bending about x and y), ``fig09_theta_dphi.png`` (theta and delta-phi over time),
``fig10_workspace_top.png`` (top view of the measured endpoint against the workspace border),
``fig11_accelerations.png`` (alpha_theta and alpha_z), ``fig12_power.png`` (power). The recording is
drawn solid; the model (quasi-static) and the twin, where computed, dashed and dotted.
"""

from __future__ import annotations

from pathlib import Path

from cauto_opt.experiment.analysis import ExperimentResult, ExperimentSeries

__all__ = ["FIGURES", "draw_figures"]

#: Figure stem -> the paper's caption (shortened).
FIGURES: dict[str, str] = {
    "fig08_bending_xy": "Bending about the x and y axes of the base, from the IMU (paper Fig. 8)",
    "fig09_theta_dphi": "Bending angle theta and torsion delta-phi (paper Fig. 9)",
    "fig10_workspace_top": "Top view: the endpoint the IMU orientation means against the workspace border (paper Fig. 10)",
    "fig11_accelerations": "Angular accelerations about the bending axis (alpha_theta) and the backbone axis (alpha_z) (paper Fig. 11)",
    "fig12_power": "Power during the motion (paper Fig. 12)",
}
_DPI = 130
_STYLE = {"recording": dict(color="C0", lw=1.2, ls="-"), "model (quasi-static)": dict(color="C3", lw=1.0, ls="--"),
          "twin": dict(color="C2", lw=1.0, ls=":")}  # fmt: skip


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _sources(res: ExperimentResult) -> list[ExperimentSeries]:
    return [s for s in (res.recording, res.model, res.twin) if s is not None]


def _style(s: ExperimentSeries) -> dict:
    return dict(_STYLE.get(s.label, {}))


def _save(fig, out: Path, stem: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{stem}.png"
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    _plt().close(fig)
    return path


def _legend(ax) -> None:
    """The legend right of the axes (never over the data)."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def _fig08(res: ExperimentResult, out: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, attr, name in ((axes[0], "bend_x_deg", "about x"), (axes[1], "bend_y_deg", "about y")):
        for s in _sources(res):
            ax.plot(s.time_s, getattr(s, attr), label=s.label, **_style(s))
        ax.set_ylabel(f"bending {name} [deg]")
        ax.grid(True, alpha=0.3)
        _legend(ax)
    axes[1].set_xlabel("time [s]")
    fig.suptitle(FIGURES["fig08_bending_xy"], fontsize=10)
    return _save(fig, out, "fig08_bending_xy")


def _fig09(res: ExperimentResult, out: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for s in _sources(res):
        axes[0].plot(s.time_s, s.theta_deg, label=s.label, **_style(s))
        axes[1].plot(s.time_s, s.dphi_deg, label=s.label, **_style(s))
    axes[0].set_ylabel("bending angle theta [deg]")
    axes[1].set_ylabel("torsion delta-phi [deg]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        _legend(ax)
    fig.suptitle(FIGURES["fig09_theta_dphi"], fontsize=10)
    return _save(fig, out, "fig09_theta_dphi")


def _fig10(res: ExperimentResult, out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    b = res.workspace_border_mm
    if b.size:
        ax.plot(b[:, 0], b[:, 1], color="k", lw=1.2, label="workspace border (model)")
    rec = res.recording
    ax.plot(rec.endpoint_mm[:, 0], rec.endpoint_mm[:, 1], ".", ms=2.0, color="C0", alpha=0.6, label="IMU points (recording)")
    if res.twin is not None:
        ax.plot(res.twin.endpoint_mm[:, 0], res.twin.endpoint_mm[:, 1], color="C2", lw=0.9, ls=":", label="twin")
    if res.model is not None:
        ax.plot(res.model.endpoint_mm[:, 0], res.model.endpoint_mm[:, 1], color="C3", lw=0.9, ls="--", label="model (quasi-static)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x0 [mm]")
    ax.set_ylabel("y0 [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8, frameon=False)
    ax.set_title("Top view: the endpoint the IMU orientation means\nagainst the workspace border (paper Fig. 10)", fontsize=10)
    return _save(fig, out, "fig10_workspace_top")


def _fig11(res: ExperimentResult, out: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for s in _sources(res):
        axes[0].plot(s.time_s, s.alpha_theta_rad_s2, label=s.label, **_style(s))
        axes[1].plot(s.time_s, s.alpha_z_rad_s2, label=s.label, **_style(s))
    axes[0].set_ylabel("alpha_theta [rad/s^2]")
    axes[1].set_ylabel("alpha_z [rad/s^2]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        _legend(ax)
    fig.suptitle(FIGURES["fig11_accelerations"], fontsize=10)
    fig.text(0.01, -0.02, f"Filter: {res.filter_text}", fontsize=7, ha="left", va="top", wrap=True)
    return _save(fig, out, "fig11_accelerations")


def _fig12(res: ExperimentResult, out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    drawn = False
    for s in _sources(res):
        if s.power_W is None:
            continue
        ax.plot(s.time_s, s.power_W, label=f"{s.label}: {s.power_kind}", **_style(s))
        drawn = True
    if not drawn:
        ax.text(0.5, 0.5, "no power values in the recording (no current monitor)", transform=ax.transAxes,
                ha="center", va="center", fontsize=10)  # fmt: skip
    else:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, frameon=False)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("power [W]")
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    ax.grid(True, alpha=0.3)
    ax.set_title(FIGURES["fig12_power"], fontsize=10)
    return _save(fig, out, "fig12_power")


def draw_figures(res: ExperimentResult, out: str | Path) -> dict[str, Path]:
    """Draw the five figures into directory ``out``; returns stem -> PNG path."""
    out = Path(out)
    paths = {}
    for stem, fn in (("fig08_bending_xy", _fig08), ("fig09_theta_dphi", _fig09), ("fig10_workspace_top", _fig10),
                     ("fig11_accelerations", _fig11), ("fig12_power", _fig12)):  # fmt: skip
        paths[stem] = fn(res, out)
    return paths
