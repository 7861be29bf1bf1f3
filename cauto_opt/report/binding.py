"""Which limit stops each direction: polar figure and table of the baseline and the best design.

Drawn from the stored per-direction profiles of the wrench metrics
(:mod:`cauto_opt.study.wrench_metrics`: ``wrench_phi_rad``, ``wrench_theta_rad``,
``wrench_binding``), nothing is recomputed. The limit named for a direction is the analysis' own:
``bending limit`` where the feasible run from the straight pose reaches the design's bending
limit, else the limits that set the tension margin at the first infeasible angle (worst load case
there), e.g. "tension min, tendons 3, 4 + tendon length min, tendon 1".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cauto_opt.analysis.wrench.plots import (  # noqa: E402
    BindingRun,
    binding_label,
    binding_legend_handles,
    binding_styles,
    binding_summary,
    draw_binding_polar,
    load_case_text,
)
from cauto_opt.report.figures import save_figure  # noqa: E402
from cauto_opt.report.labels import values_text  # noqa: E402
from cauto_opt.report.text import mpl_text  # noqa: E402
from cauto_opt.study.evaluate import Evaluation, Status  # noqa: E402
from cauto_opt.study.methods import StudyResults  # noqa: E402
from cauto_opt.study.schema import Study  # noqa: E402

__all__ = ["DesignBinding", "binding_csv_rows", "binding_data", "binding_html", "plot_binding"]

_FULL_TURN = 2.0 * math.pi


@dataclass(frozen=True)
class DesignBinding:
    """Binding limits of one design, per direction.

    Attributes
    ----------
    role : str
        ``"baseline"`` or ``"best"`` (or both, joined, when they are one design).
    values : dict
        The design's variable values.
    phi_rad, theta_rad : ndarray, shape (n,)
        Directions over a full turn (open) and the wrench-feasible bending angle there [rad].
    binding : tuple of str, shape (n,)
        Raw labels of the analysis.
    geometric_theta_rad : ndarray, shape (n,)
        Geometric-workspace boundary at ``dl = 0`` on ``phi_rad`` [rad].
    bending_limit_rad : float
    runs : list of BindingRun
        The directions grouped by limit, most directions first.
    """

    role: str
    values: dict[str, object]
    phi_rad: np.ndarray
    theta_rad: np.ndarray
    binding: tuple[str, ...]
    geometric_theta_rad: np.ndarray
    bending_limit_rad: float
    runs: list[BindingRun]


def _one(study: Study, ev: Evaluation, role: str) -> DesignBinding | None:
    p = ev.result.profiles
    if ev.result.status is not Status.OK or "wrench_binding" not in p:
        return None
    phi = np.asarray(p["wrench_phi_rad"], float)
    theta = np.asarray(p["wrench_theta_rad"], float)
    binding = tuple(str(b) for b in p["wrench_binding"])
    n = min(phi.size, theta.size, len(binding))
    if n >= 2 and math.isclose(phi[n - 1], _FULL_TURN):  # closed curve: drop the repeated first direction
        n -= 1
    phi, theta, binding = phi[:n], theta[:n], binding[:n]
    gphi = np.asarray(p.get("phi_rad", []), float)
    gth = np.asarray(p.get("theta_max_rad", []), float)
    design = study.base.replace(**dict(ev.values))
    geo = np.interp(phi, gphi, gth, period=_FULL_TURN) if gphi.size and gphi.size == gth.size else np.full(n, np.nan)
    return DesignBinding(role, dict(ev.values), phi, theta, binding, geo, float(design.bending_angle_max_rad),
                         binding_summary(phi, theta, binding))  # fmt: skip


def binding_data(study: Study, res: StudyResults) -> list[DesignBinding]:
    """Binding limits of the baseline and the best design (one entry when they are the same design;
    none for a study without wrench metrics)."""
    chosen: list[tuple[str, Evaluation]] = []
    from cauto_opt.report.figures import role_name

    for role, ev in (("baseline", res.baseline), (role_name(study, "best"), res.best)):
        if ev is None:
            continue
        same = next((i for i, (_, e) in enumerate(chosen) if e.task.key == ev.task.key), None)
        if same is not None:
            chosen[same] = (chosen[same][0] + " = " + role, ev)
        else:
            chosen.append((role, ev))
    out = [_one(study, ev, role) for role, ev in chosen]
    return [d for d in out if d is not None]


def plot_binding(study: Study, data: Sequence[DesignBinding], directory: Path) -> Path:
    """Polar plot of the binding limit per direction, one panel per design; returns the PNG path."""
    readable = [binding_label(b) for d in data for b in d.binding]
    styles = binding_styles(readable)
    n = len(data)
    fig = plt.figure(figsize=(5.6 * n, 6.2), layout="constrained")
    for i, d in enumerate(data):
        ax = fig.add_subplot(1, n, i + 1, projection="polar")
        draw_binding_polar(ax, d.phi_rad, d.theta_rad, d.binding, styles, bending_limit_rad=d.bending_limit_rad,
                           geometric_theta_rad=d.geometric_theta_rad)  # fmt: skip
        ax.set_title(mpl_text(f"{d.role} ({values_text(d.values)})"), fontsize=9)
    loads = load_case_text([lc.name for lc in study.load_cases])
    fig.suptitle(mpl_text(f"Which limit stops each direction; {loads}\n"
                          "(radius: wrench-feasible bending angle θ [deg]; angle: direction φ)"), fontsize=9)  # fmt: skip
    fig.legend(handles=binding_legend_handles(styles, readable), loc="outside lower center", ncol=2, fontsize=7)
    return save_figure(fig, directory, "binding_limits")


def binding_csv_rows(data: Sequence[DesignBinding]) -> list[list[object]]:
    """Rows ``design, phi_deg, theta_feasible_deg, binding (analysis label), binding (readable)``."""
    rows: list[list[object]] = []
    for d in data:
        for ph, th, b in zip(d.phi_rad, d.theta_rad, d.binding, strict=True):
            rows.append([d.role, round(math.degrees(float(ph)), 6), math.degrees(float(th)), b, binding_label(b)])
    return rows


#: Largest number of direction ranges listed per limit (the rest counted).
_MAX_RANGES = 6


def _deg(x: float) -> str:
    d = math.degrees(x)
    return f"{d:.0f}" if abs(d - round(d)) < 0.05 else f"{d:.1f}"


def _ranges_text(run: BindingRun) -> str:
    parts = [f"{_deg(a)}" if a == b else f"{_deg(a)}–{_deg(b)}" for a, b in run.phi_ranges_rad[:_MAX_RANGES]]
    more = len(run.phi_ranges_rad) - _MAX_RANGES
    return ", ".join(parts) + (f" (+{more} more ranges)" if more > 0 else "")


def binding_html(study: Study, data: Sequence[DesignBinding], figure: str, servo_note: str = "") -> str:
    """The binding-limit section: explanation, the embedded ``figure`` (HTML) and one table per design."""
    import html as _html

    def e(x: object) -> str:
        return _html.escape(str(x))

    if not data:
        return ""
    loads = load_case_text([lc.name for lc in study.load_cases])
    parts = ["<h2>Which limit stops each direction (binding limits)</h2>",
             '<p class="note">Per bending direction φ, the wrench-feasible run from the straight pose ends at the '
             "bending angle θ shown, and the limit named there is what stops it: the design's bending limit, or the "
             "tendon limits (tension max / min of tendon i, tendon length max / min of tendon i at the equilibrium "
             "compression) that set the tension margin just beyond the border, for the load case with the smallest "
             f"margin there ({e(loads)}). Drawn from the stored study results.{(' ' + e(servo_note)) if servo_note else ''}</p>",
             figure]  # fmt: skip
    for d in data:
        rows = [[r.label, f"{r.n_directions} of {d.phi_rad.size}", _ranges_text(r),
                 f"{math.degrees(r.theta_min_rad):.2f}" if math.isclose(r.theta_min_rad, r.theta_max_rad)
                 else f"{math.degrees(r.theta_min_rad):.2f} .. {math.degrees(r.theta_max_rad):.2f}"]
                for r in d.runs]  # fmt: skip
        head = "".join(f'<th class="{"l" if i == 0 else ""}">{e(h)}</th>' for i, h in
                       enumerate(["limit that stops the direction", "directions", "φ ranges [deg]", "wrench-feasible θ there [deg]"]))  # fmt: skip
        body = "".join("<tr>" + "".join(f'<td class="{"l" if i in (0, 2) else ""}">{e(c)}</td>' for i, c in enumerate(r)) + "</tr>"
                       for r in rows)  # fmt: skip
        parts.append(f"<h3>{e(d.role)} ({e(values_text(d.values))})</h3>")
        parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
    return "\n".join(parts)
