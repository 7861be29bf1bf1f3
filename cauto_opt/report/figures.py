"""Figures of a study report, drawn from stored results only (headless Agg backend).

Every function writes one figure as PNG and SVG (same stem) and returns the PNG path.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cauto_opt.analysis.wrench.plots import tidy_polar_axis  # noqa: E402
from cauto_opt.report.labels import key_heading, metric_label, metric_unit  # noqa: E402
from cauto_opt.study.evaluate import Evaluation, Status, TaskKind  # noqa: E402
from cauto_opt.study.methods import StudyResults  # noqa: E402
from cauto_opt.study.metrics import METRICS, Metric  # noqa: E402
from cauto_opt.study.schema import Study, Variable  # noqa: E402

__all__ = [
    "FIGURE_SUFFIXES",
    "LOAD_FIELDS",
    "best_phrase",
    "is_load_sweep",
    "plot_grid_heatmap",
    "plot_pareto",
    "plot_sensitivity",
    "plot_sweep",
    "plot_workspace_maps",
    "role_name",
    "sweep_curve",
    "sweep_metrics",
    "save_figure",
]

#: Every figure is written in these formats.
FIGURE_SUFFIXES = (".png", ".svg")
_DPI = 120
_BASELINE_STYLE = {"marker": "*", "s": 180, "color": "tab:orange", "edgecolor": "k", "zorder": 5, "label": "baseline"}
_BEST_STYLE = {"marker": "o", "s": 90, "facecolor": "none", "edgecolor": "tab:red", "linewidth": 2.0, "zorder": 6, "label": "best"}
_GRID_VARIABLES = 2
#: Characters per line of a wrapped axis label.
_LABEL_WIDTH = 34


def _load_fields() -> frozenset[str]:
    import dataclasses

    from cauto_opt.model.design import DESIGN_PARTS

    return frozenset(f.name for f in dataclasses.fields(DESIGN_PARTS["payload"]))


#: Design keys that are loads or operating conditions (what the torso carries), not design choices.
LOAD_FIELDS = _load_fields()


def is_load_sweep(study: Study) -> bool:
    """True when every variable of ``study`` is a load or operating condition (:data:`LOAD_FIELDS`:
    the carried mass, its centre of mass and inertia): the study sweeps what the torso must bear,
    and no point of it is a "best design"."""
    return bool(study.variables) and all(v.field.split("[")[0] in LOAD_FIELDS for v in study.variables)


def sweep_curve(study: Study) -> bool:
    """A load sweep of one numeric variable: drawn as curves of its metrics (:func:`plot_sweep`)."""
    return is_load_sweep(study) and len(study.variables) == 1 and not study.variables[0].categorical


def role_name(study: Study, role: str) -> str:
    """What the report calls a chosen design: ``"baseline"`` or ``"best"``; in a load sweep
    (:func:`is_load_sweep`) the point the objectives rank first is not a design choice and is
    called ``"first-ranked sweep point"``."""
    if role == "best" and is_load_sweep(study):
        return "first-ranked sweep point"
    return role


def best_phrase(study: Study) -> str:
    """``"best design"``, or in a load sweep ``"first-ranked sweep point"`` (:func:`role_name`)."""
    return role_name(study, "best") if is_load_sweep(study) else "best design"


def save_figure(fig: Any, directory: Path, stem: str) -> Path:
    """Save ``fig`` as ``directory/stem.png`` and ``.svg``; close it; return the PNG path.

    Log-axis tick labels are written as plain Unicode (``10¹``), readable with mathtext off."""
    from cauto_opt.report.text import plain_tick_labels

    plain_tick_labels(fig)
    directory.mkdir(parents=True, exist_ok=True)
    for suffix in FIGURE_SUFFIXES:
        fig.savefig(directory / f"{stem}{suffix}", dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return directory / f"{stem}.png"


def _metric_values(evs: Sequence[Evaluation], metric: Metric) -> np.ndarray:
    info = METRICS[metric]
    return np.array([info.display(float(e.result.metrics.get(metric.value, math.nan))) for e in evs])


def _axis_label(metric: Metric) -> str:
    """Display label and unit of the metric (:data:`METRICS`), wrapped for an axis."""
    unit = metric_unit(metric)
    return textwrap.fill(metric_label(metric) + (f" [{unit}]" if unit else ""), _LABEL_WIDTH)


def _axis_value(var: Variable, value: Any) -> float:
    """Where a variable's value sits on its axis: the value (numbers), or a text choice's position in the list."""
    if var.categorical and isinstance(var.choices[0], str):
        return float(var.choices.index(value)) if value in var.choices else math.nan
    return float(value)


def _choice_ticks(ax: Any, var: Variable, axis: str = "x") -> None:
    """Label a text choice variable's axis with its choices (no-op for numbers)."""
    if var.categorical and isinstance(var.choices[0], str):
        getattr(ax, f"set_{axis}ticks")(range(len(var.choices)), [str(c) for c in var.choices], fontsize=8)


def plot_sensitivity(study: Study, res: StudyResults, directory: Path) -> Path:
    """First objective against each variable: feasible designs filled, infeasible hollow."""
    metric = study.objectives[0].metric
    evs = [e for e in res.evaluations if e.result.status is Status.OK]
    feas = np.array([f for e, f in zip(res.evaluations, res.feasible, strict=True) if e.result.status is Status.OK], bool)
    y = _metric_values(evs, metric)
    nvar = len(study.variables)
    fig, axes = plt.subplots(1, nvar, figsize=(max(4.2 * nvar, 5.0), 3.8), squeeze=False)
    for ax, var in zip(axes[0], study.variables, strict=True):
        x = np.array([_axis_value(var, e.values.get(var.field, math.nan)) for e in evs])
        if feas.any():
            ax.scatter(x[feas], y[feas], s=18, color="tab:blue", label="feasible")
        if (~feas).any():
            ax.scatter(x[~feas], y[~feas], s=18, facecolor="none", edgecolor="tab:gray", label="violates a constraint")
        if res.baseline is not None and res.baseline.result.status is Status.OK:
            ax.scatter([_axis_value(var, res.baseline.values[var.field])], _metric_values([res.baseline], metric), **_BASELINE_STYLE)
        if res.best is not None and not is_load_sweep(study):
            ax.scatter([_axis_value(var, res.best.values[var.field])], _metric_values([res.best], metric), **_BEST_STYLE)
        _choice_ticks(ax, var)
        ax.set_xlabel(key_heading(var.field))
        ax.set_ylabel(_axis_label(metric))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(textwrap.fill(f"Sensitivity of the {METRICS[metric].label} to each design variable", 12 * nvar + 36), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, directory, "sensitivity")


def sweep_metrics(study: Study) -> list[Metric]:
    """The metrics a load sweep shows against its variable: objectives, then constraints."""
    return list(dict.fromkeys([o.metric for o in study.objectives] + [c.metric for c in study.constraints]))


def plot_sweep(study: Study, res: StudyResults, directory: Path) -> Path | None:
    """A load sweep of one numeric variable: each objective and constraint metric against the swept
    load (sweep points joined in order; hollow where a constraint is violated; the baseline as a
    star), no "best" marked. None for any other study."""
    if not sweep_curve(study):
        return None
    var = study.variables[0]
    metrics = sweep_metrics(study)
    rows = [(e, f) for e, f in zip(res.evaluations, res.feasible, strict=True)
            if e.result.status is Status.OK and e.task.kind is not TaskKind.BASELINE and var.field in e.values]  # fmt: skip
    rows.sort(key=lambda t: float(t[0].values[var.field]))
    if not rows:
        return None
    x = np.array([float(e.values[var.field]) for e, _ in rows])
    feas = np.array([f for _, f in rows], bool)
    fig, axes = plt.subplots(1, len(metrics), figsize=(max(4.4 * len(metrics), 5.0), 3.8), squeeze=False)
    for ax, m in zip(axes[0], metrics, strict=True):
        y = _metric_values([e for e, _ in rows], m)
        ax.plot(x, y, "-", color="tab:blue", lw=1.0)
        if feas.any():
            ax.scatter(x[feas], y[feas], s=20, color="tab:blue", zorder=3, label="sweep point")
        if (~feas).any():
            ax.scatter(x[~feas], y[~feas], s=20, facecolor="white", edgecolor="tab:blue", zorder=3, label="violates a constraint")
        if res.baseline is not None and res.baseline.result.status is Status.OK and var.field in res.baseline.values:
            ax.scatter([float(res.baseline.values[var.field])], _metric_values([res.baseline], m), **_BASELINE_STYLE)
        ax.set_xlabel(key_heading(var.field))
        ax.set_ylabel(_axis_label(m))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(f"The study's metrics against the swept {key_heading(var.field)} (a load, not a design choice)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, directory, "sweep")


def plot_pareto(study: Study, res: StudyResults, directory: Path) -> Path:
    """The first two objectives of every feasible design, with the Pareto front."""
    m1, m2 = study.objectives[0].metric, study.objectives[1].metric
    feas = [e for e, f in zip(res.evaluations, res.feasible, strict=True) if f and e.task.kind is not TaskKind.BASELINE]
    fig, ax = plt.subplots(figsize=(6.0, 4.5))
    if feas:
        ax.scatter(_metric_values(feas, m1), _metric_values(feas, m2), s=16, color="tab:gray", label="feasible designs")
    if res.pareto:
        front = sorted(res.pareto, key=lambda e: float(e.result.metrics[m1.value]))
        ax.plot(_metric_values(front, m1), _metric_values(front, m2), "o-", color="tab:red", label="Pareto front")
    if res.baseline is not None and res.baseline.result.status is Status.OK:
        ax.scatter(_metric_values([res.baseline], m1), _metric_values([res.baseline], m2), **_BASELINE_STYLE)
    ax.set_xlabel(_axis_label(m1))
    ax.set_ylabel(_axis_label(m2))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Pareto front ({study.objectives[0].sense.value} / {study.objectives[1].sense.value})")
    fig.tight_layout()
    return save_figure(fig, directory, "pareto")


def plot_workspace_maps(res: StudyResults, directory: Path, study: Study | None = None) -> Path:
    """Polar map of the largest bending angle per direction: baseline and best design.

    Geometric limit (tendon lengths, bending limit) solid; the wrench-feasible limit dashed when the
    study computed it. The report draws it only for studies without the binding limits per
    direction (:mod:`cauto_opt.report.binding`), which show the same border and why it is there.
    """
    fig = plt.figure(figsize=(6.0, 5.5))
    ax = fig.add_subplot(projection="polar")
    best = "best" if study is None else role_name(study, "best")
    for ev, label, color in ((res.baseline, "baseline", "tab:orange"), (res.best, best, "tab:red")):
        if ev is None or ev.result.status is not Status.OK:
            continue
        prof = ev.result.profiles
        phi = np.asarray(prof.get("phi_rad", []), float)
        if phi.size:
            ax.plot(phi, np.degrees(np.asarray(prof["theta_max_rad"], float)), "-", color=color, label=f"{label}: geometric")
        if "wrench_theta_rad" in prof:
            wphi = np.asarray(prof.get("wrench_phi_rad", phi), float)
            ax.plot(wphi, np.degrees(np.asarray(prof["wrench_theta_rad"], float)), "--", color=color, label=f"{label}: wrench-feasible")
    ax.set_title("Largest bending angle θ per direction [deg] (angle: direction φ)")
    tidy_polar_axis(ax, labelsize=8)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(-0.15, -0.15))
    fig.tight_layout()
    return save_figure(fig, directory, "workspace_map")


def plot_grid_heatmap(study: Study, res: StudyResults, directory: Path) -> Path | None:
    """First objective over a two-variable grid (grid and Pareto methods); None otherwise (the
    gradient method and Optuna's sampler do not evaluate a grid: their designs lie anywhere)."""
    if len(study.variables) != _GRID_VARIABLES or study.method.value in ("gradient", "optuna"):
        return None
    va, vb = study.variables
    xa = np.array([_axis_value(va, x) for x in va.grid()])
    xb = np.array([_axis_value(vb, x) for x in vb.grid()])
    metric = study.objectives[0].metric
    z = np.full((xb.size, xa.size), np.nan)
    mask = np.zeros_like(z, dtype=bool)
    for e, f in zip(res.evaluations, res.feasible, strict=True):
        if e.task.kind is not TaskKind.SAMPLE or e.result.status is not Status.OK:
            continue
        ia = int(np.argmin(np.abs(xa - _axis_value(va, e.values[va.field]))))
        ib = int(np.argmin(np.abs(xb - _axis_value(vb, e.values[vb.field]))))
        z[ib, ia] = METRICS[metric].display(float(e.result.metrics[metric.value]))
        mask[ib, ia] = f
    fig, ax = plt.subplots(figsize=(6.0, 4.6))
    mesh = ax.pcolormesh(xa, xb, z, shading="nearest", cmap="viridis")
    ib, ia = np.nonzero(~mask & np.isfinite(z))
    ax.scatter(xa[ia], xb[ib], marker="x", color="w", s=14, label="violates a constraint")
    if res.best is not None and not is_load_sweep(study):
        ax.scatter([_axis_value(va, res.best.values[va.field])], [_axis_value(vb, res.best.values[vb.field])], **_BEST_STYLE)
    fig.colorbar(mesh, ax=ax, label=_axis_label(metric))
    _choice_ticks(ax, va, "x")
    _choice_ticks(ax, vb, "y")
    ax.set_xlabel(key_heading(va.field))
    ax.set_ylabel(key_heading(vb.field))
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{METRICS[metric].label} over the design grid", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, directory, "grid_heatmap")

