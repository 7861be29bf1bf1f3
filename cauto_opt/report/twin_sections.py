"""Report sections of the twin extras (digital twin, shaped trajectories) and the calibration extra.

Everything is drawn from the stored artifacts (:mod:`cauto_opt.study.twin_extra`,
:mod:`cauto_opt.study.calibration_extra`); nothing is simulated here.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cauto_opt.analysis.wrench.plots import tidy_polar_axis  # noqa: E402
from cauto_opt.report.figures import save_figure  # noqa: E402
from cauto_opt.report.text import UnicodeLogFormatter, mpl_text  # noqa: E402
from cauto_opt.study.artifacts import (  # noqa: E402
    CalibrationComparison,
    ExperimentRecording,
    PlanReplayRow,
    ReplaySummary,
    ShapedTrajectories,
    TwinReplay,
    from_json,
)
from cauto_opt.study.schema import Extra  # noqa: E402

__all__ = ["SECTIONS", "section_figure_steps", "section_figures", "sections_html"]

SECTIONS = (Extra.TWIN.value, Extra.EXPERIMENT_RECORDING.value, Extra.SHAPED_TRAJECTORIES.value, Extra.CALIBRATION.value)
Figures = list[tuple[str, Path]]


def _e(x: Any) -> str:
    return html.escape(str(x))


def _num(v: Any, fmt: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, float)):
        return format(v, fmt) if math.isfinite(v) else str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_num(x, fmt) for x in v) + "]"
    return str(v)


def _table(header: list[str], rows: list[list[Any]]) -> str:
    th = "".join(f'<th class="{"l" if i == 0 else ""}">{_e(h)}</th>' for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i == 0 else ""}">{_e(c)}</td>' for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


# ---------------------------------------------------------------------------------------- figures


def _plot_twin_replay(tw: TwinReplay, fig_dir: Path) -> Path:
    s = tw.samples
    t = np.asarray(s.time_s)
    fig, axes = plt.subplots(3, 1, figsize=(10.0, 8.0), sharex=True)
    ax = axes[0]
    for plan, twin, c, col in ((s.plan_ux_rad, s.twin_ux_rad, "cos", "tab:blue"), (s.plan_uy_rad, s.twin_uy_rad, "sin", "tab:orange")):
        ax.plot(t, np.degrees(plan), "--", color=col, lw=1.0, label=f"planned θ{c}φ")
        ax.plot(t, np.degrees(twin), "-", color=col, lw=0.9, alpha=0.85, label=f"twin θ{c}φ")
    ax.set_ylabel("bending vector [deg]")
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    ax.grid(alpha=0.3)
    ax.set_title("Experiment path in the MuJoCo twin: planned (dashed) vs simulated (IMU orientation of {S})", fontsize=10)
    ax = axes[1]
    ten = np.asarray(s.tensions_N)
    for i in range(ten.shape[1]):
        ax.plot(t, ten[:, i], lw=0.8, label=f"tendon {i + 1}")
    ax.axhline(tw.tension_min_N, color="k", ls=":", lw=0.8, label="tension_min")
    ax.axhline(tw.tension_max_N, color="r", ls=":", lw=0.8, label="tension_max")
    ax.set_ylabel("twin tension [N]")
    ax.legend(fontsize=7, ncol=6, loc="upper right")
    ax.grid(alpha=0.3)
    ax = axes[2]
    ax.plot(t, s.distance_from_plan_mm, lw=0.9, label="{S} from the planned pose")
    after = t >= tw.plan_replay.stop_s
    ax.plot(t[after], np.asarray(s.distance_from_final_equilibrium_mm)[after], lw=0.9, color="tab:red",
            label="sway: {S} from the twin's equilibrium under the final command")  # fmt: skip
    for st in tw.summary.stops:
        ax.axvline(st.start_s, color="0.6", lw=0.7, ls="--")
    ax.set_ylabel("distance [mm]")
    ax.set_xlabel("time [s] (dashed: stops)")
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, fig_dir, "twin_replay")


def _plot_shaped(sh: ShapedTrajectories | Mapping[str, Any], fig_dir: Path) -> Path:
    sh = ShapedTrajectories.coerce(sh)
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.0))
    labels = {"none": "unshaped (--shaping none, same pretension)", "auto": f"shaped ({sh.shaper.kind if sh.shaper else '-'}, the default)"}
    for k, color in (("none", "tab:red"), ("auto", "tab:blue")):
        se, row = (sh.series or {})[k], (sh.rows or {})[k]
        t = np.asarray(se.sway_time_s) - row.stop_s
        axes[0].plot(t, np.maximum(se.sway_mm, 1e-3), color=color, lw=1.0, label=labels[k])
        axes[1].plot(se.time_s, se.min_tension_N, color=color, lw=0.8, label=labels[k])
    axes[0].set_xlabel("time after the final stop [s]")
    axes[0].set_ylabel("distance of {S} from the final equilibrium [mm]")
    axes[0].set_yscale("log")
    axes[0].yaxis.set_major_formatter(UnicodeLogFormatter())  # plain text: mathtext is off for user names
    axes[0].axvline(0.0, color="0.6", lw=0.7, ls="--")
    axes[0].set_title("residual sway (log scale; dashed: the commands stop)", fontsize=10)
    if sh.tension_min_N is not None:
        axes[1].axhline(sh.tension_min_N, color="k", ls=":", lw=0.8, label="tension_min")
    axes[1].set_xlabel("time [s]")
    axes[1].set_ylabel("smallest twin tension [N]")
    axes[1].set_title("smallest tendon tension", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Experiment path replayed in the twin: shaped vs unshaped", fontsize=11)
    fig.tight_layout()
    return save_figure(fig, fig_dir, "shaped_vs_unshaped")


def _plot_calibration_border(cal: CalibrationComparison, fig_dir: Path) -> Path | None:
    borders = cal.border
    if borders is None or borders.assumed is None or borders.calibrated is None:
        return None
    fig = plt.figure(figsize=(6.2, 5.6))
    ax = fig.add_subplot(1, 1, 1, projection="polar")
    geo = borders.assumed
    phi = np.asarray(geo.phi_rad)
    close = np.r_[np.arange(phi.size), 0]
    ax.plot(phi[close], np.degrees(np.asarray(geo.geometric_theta_max_rad))[close], color="0.5", lw=1.0, label="geometric border (assumed)")
    for k, b, name, color, ls in (("assumed", borders.assumed, cal.assumed_design, "tab:red", "--"),
                                  ("calibrated", borders.calibrated, cal.design, "tab:blue", "-")):  # fmt: skip
        ph = np.asarray(b.phi_rad)
        th = np.degrees(np.asarray(b.theta_feasible_per_direction_rad, float))
        c = np.r_[np.arange(ph.size), 0]
        ax.plot(ph[c], th[c], color=color, ls=ls, lw=1.4, label=f"tension-feasible, {k} ({mpl_text(str(name))})")
    ax.set_title("Wrench-feasible border: assumed vs calibrated design\n(radius: bending angle θ [deg], angle: direction φ)", fontsize=9)
    tidy_polar_axis(ax)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(-0.1, -0.18))
    fig.tight_layout()
    return save_figure(fig, fig_dir, "calibration_border")


def _twin_figures(tw: TwinReplay, fig_dir: Path) -> Figures:
    figs: Figures = [("Experiment path replayed in the MuJoCo twin: planned vs simulated bending, twin tensions, "
                      "distance from the plan and residual sway", _plot_twin_replay(tw, fig_dir))]  # fmt: skip
    if tw.error_maps is not None:
        from cauto_opt.study.twin_extra import error_map_from_dict
        from cauto_opt.twin.error_maps import plot_error_map

        sub = fig_dir / "twin_errors"
        sub.mkdir(parents=True, exist_ok=True)
        paths = plot_error_map(error_map_from_dict(tw.error_maps.map), sub)
        for stem, what in (("tip_error", "tip position"), ("orientation_error", "orientation")):
            png = next((p for p in paths if p.name == f"{stem}.png"), None)
            if png is not None:
                figs.append((f"Error map: {what} error of the project models against the twin (cauto-opt twin errors grid)", png))
    anim = tw.animation
    if anim is not None and anim.rendered and anim.gif_base64:
        fig_dir.mkdir(parents=True, exist_ok=True)
        (fig_dir / "twin_replay.gif").write_bytes(base64.b64decode(anim.gif_base64))
    return figs


def section_figure_steps(artifacts: Mapping[str, Any], fig_dir: Path) -> list[tuple[str, Callable[[], tuple[str, Figures]]]]:
    """The sections' figures as separate steps (name, draw); each draw returns (section, figures)."""
    steps: list[tuple[str, Callable[[], tuple[str, Figures]]]] = []
    tw = TwinReplay.stored(artifacts)
    if tw is not None:
        steps.append(("twin", lambda: (Extra.TWIN.value, _twin_figures(tw, fig_dir))))
    ex = ExperimentRecording.stored(artifacts)
    if ex is not None:  # drawn by the extra (experiment/ of the results directory): only located here
        from cauto_opt.report.experiment_section import experiment_figures

        steps.append(("experiment recording", lambda: (Extra.EXPERIMENT_RECORDING.value,
                                                       [f for f in experiment_figures(ex, fig_dir.parent) if f[1].is_file()])))  # fmt: skip
    sh = ShapedTrajectories.stored(artifacts)
    if sh is not None and sh.series is not None:
        steps.append(("shaped trajectories", lambda: (Extra.SHAPED_TRAJECTORIES.value, [(
            "Shaped vs unshaped experiment path in the twin: residual sway after the final stop, smallest tendon tension",
            _plot_shaped(sh, fig_dir))])))  # fmt: skip
    cal = CalibrationComparison.stored(artifacts)
    if cal is not None and cal.rows is not None:
        def _cal() -> tuple[str, Figures]:
            png = _plot_calibration_border(cal, fig_dir)
            return Extra.CALIBRATION.value, [] if png is None else [("Wrench-feasible border of the assumed and the calibrated design", png)]

        steps.append(("calibration", _cal))
    return steps


def section_figures(artifacts: Mapping[str, Any], fig_dir: Path) -> dict[str, Figures]:
    """Figures of the sections, drawn from the stored artifacts: section -> (caption, PNG path) pairs."""
    return dict(draw() for _, draw in section_figure_steps(artifacts, fig_dir))


# ---------------------------------------------------------------------------------------- HTML


def _slack_rows(s: ReplaySummary | Mapping[str, Any]) -> list[list[str]]:
    """Slack fractions of the replay summary, the move and the settling apart (a summary stored
    before they were split has only the whole-run figure, shown as such)."""
    s = s if isinstance(s, ReplaySummary) else from_json(ReplaySummary, s)
    if s.slack_fraction_moving is None:
        return [["slack fraction per tendon over the whole run, settling included (tension < tension_min)", _num(s.slack_fraction, ".3f")]]
    return [
        [f"slack fraction per tendon while moving (start to the end of the planned motion, {_num(s.move_end_s)} s; tension < tension_min)",
         _num(s.slack_fraction_moving, ".3f")],
        ["slack fraction per tendon while settling (after the end of the motion)", _num(s.slack_fraction_settling, ".3f")],
    ]  # fmt: skip


def _replay_rows(s: ReplaySummary, pr: PlanReplayRow) -> list[list[str]]:
    """Rows (quantity, value) of one stored replay: its summary ``s`` and its plan-replay row ``pr``."""
    last = s.stops[-1] if s.stops else None
    track, offset = s.tracking_error_mm or {}, s.model_offset_mm or {}
    rows = [
        ["command duration [s]", _num(s.command_duration_s)],
        ["tracking error of {S} against the quasi-static plan, max / RMS [mm]", f"{_num(track.get('max'))} / {_num(track.get('rms'))}"],
        ["of which the twin's own statics vs the plan (model offset), max [mm]", _num(offset.get("max"))],
        ["residual sway after the final stop / from 0.5 s after it [mm]", f"{_num(pr.sway_mm)} / {_num(pr.sway_after_0p5s_mm)}"],
        ["sway frequency after the final stop [Hz]", _num(last.frequency_Hz if last is not None else None)],
        *_slack_rows(s),
        ["peak tension per tendon [N] (limit)", f"{_num(s.tension_peak_N)} ({_num(s.tension_limit_N)})"],
        ["estimated servo power, peak / mean [W]", f"{_num(s.servo_power_peak_W)} / {_num(s.servo_power_mean_W)}"],
        ["MuJoCo stepping wall time [s] (simulated s per wall s; without the summary's statics)", f"{_num(s.wall_s)} ({_num(s.realtime_factor)}x)"],
    ]
    return rows


def _twin_html(tw: TwinReplay | Mapping[str, Any], figs: Figures, figure: Callable[[str, Path], str]) -> str:
    tw = TwinReplay.coerce(tw)
    if tw.command is not None:
        which = "the command's default" if not tw.default_error else "the default fails: " + _e(tw.default_error)
        shown = (f'The experiment plan of <code>{_e(tw.command)}</code> ({which}; pretension {_num(tw.pretension_N, ".4g")} N; '
                 f'design {_e(tw.design)}), ')
        if tw.unshaped is not None:
            shown += f'and beside it the unshaped plan <code>{_e(tw.unshaped.command)}</code>, '
    else:  # stored by an earlier version
        shown = f'The experiment plan of the section above (design {_e(tw.design)}), '
    parts = ["<h2>Digital twin: the experiment path in MuJoCo</h2>",
             f'<p class="note">{shown}replayed in the '
             f'MuJoCo twin (N = {tw.vertebrae} vertebrae, 1 ms steps, servo slew, pulse-width quantised commands, '
             f'{tw.settle_s:g} s settle after the last command).</p>']  # fmt: skip
    rows = _replay_rows(tw.summary, tw.plan_replay)
    header = ["replay", "value"]
    if tw.unshaped is not None:
        header = ["replay", "default (shaped)", "unshaped, same pretension"]
        rows = [[q, v, vu] for (q, v), (_, vu) in zip(rows, _replay_rows(tw.unshaped.summary, tw.unshaped.plan_replay), strict=True)]
    parts.append(_table(header, rows))
    parts.extend(figure(c, p) for c, p in figs[:1])
    modes = tw.modes
    if modes:
        parts.append(f'<h3>First modes of the twin</h3><p class="note">At the {_e(modes.pose)}; '
                     f'{modes.overdamped} over-damped eigenvalues not listed.</p>')  # fmt: skip
        parts.append(_table(["mode", "kind", "natural frequency [Hz]", "damped frequency [Hz]", "damping ratio", "sign changes along the chain"],
                            [[i + 1, m.kind, _num(m.frequency_Hz, ".4g"), _num(m.damped_frequency_Hz, ".4g"),
                              _num(m.damping_ratio), m.nodes] for i, m in enumerate(modes.modes)]))  # fmt: skip
    em = tw.error_maps
    if em:
        sm, g = em.summary, em.grid
        parts.append(f'<h3>Error maps: project models against the twin</h3><p class="note">Grid of <code>cauto-opt twin errors</code>: '
                     f'θ every {g.theta_step_deg:g} deg up to the bending limit, φ every {g.phi_step_deg:g} deg, payloads '
                     f'{", ".join(f"{p:g}" for p in g.payloads_kg)} kg; {sm.held_points} of {sm.points} points held by the '
                     'tendons (inverse statics); twin and models solved with the same tensions.</p>')  # fmt: skip
        rows = []
        for p in sm.payloads:
            for model, v in p.models.items():
                if v is None:
                    rows.append([f"{p.payload_kg:g}", model, "-", "-", "-", "-"])
                    continue
                at = v.tip_error_max_at_deg
                rows.append([f"{p.payload_kg:g}", model, _num(v.tip_error_max_mm), _num(v.tip_error_rms_mm),
                             f"θ {at.get('theta', math.nan):g}, φ {at.get('phi', math.nan):g}", _num(v.orientation_error_max_deg)])  # fmt: skip
        parts.append(_table(["payload [kg]", "model", "tip error max [mm]", "tip error RMS [mm]", "largest at [deg]", "orientation error max [deg]"], rows))
        parts.extend(figure(c, p) for c, p in figs[1:])
    anim = tw.animation
    parts.append("<h3>Animation of the replay</h3>")
    if anim and anim.rendered and anim.gif_base64:
        parts.append(f'<figure><img alt="twin replay animation" src="data:image/gif;base64,{anim.gif_base64}">'
                     f'<figcaption>Twin replay of the experiment path, {anim.frames} frames at {_num(anim.fps, "g")} frames per '
                     f'simulated second ({_e(anim.note)}; file: <a href="figures/twin_replay.gif">GIF</a>)</figcaption></figure>')  # fmt: skip
    elif anim:
        parts.append(f'<p class="note">{_e(anim.note if anim.note is not None else "not rendered on this machine")}</p>')
    else:
        parts.append('<p class="note">Animation not rendered (not requested).</p>')
    return "\n".join(parts)


def _shaped_html(sh: ShapedTrajectories | Mapping[str, Any], figs: Figures, figure: Callable[[str, Path], str]) -> str:
    sh = ShapedTrajectories.coerce(sh)
    shp = sh.shaper
    if shp is None or sh.rows is None:  # the default (shaped) plan failed for this design
        return ("<h2>Shaped trajectories in the twin</h2>"
                f'<p class="note"><code>{_e(sh.default_command)}</code> fails for design {_e(sh.design)}: '
                f'{_e(sh.default_error)}</p>')  # fmt: skip
    cmds = sh.commands
    parts = ["<h2>Shaped trajectories in the twin</h2>",
             f'<p class="note">The experiment path planned without shaping and with <code>--shaping auto</code> '
             f'({_e(shp.kind)}: model mode {shp.mode_Hz:.3g} Hz, designed for {shp.design_frequency_Hz:.3g} Hz, '
             f'damping ratio {shp.damping_ratio:.3g}, adds {shp.duration_s:.3g} s; one damped mode period '
             f'{shp.mode_period_s:.3g} s), both replayed in the twin. '
             + (f'Both at the pretension <code>cauto-opt trajectory</code> chooses for the shaped plan by default '
                f'(tension forecast while moving): {sh.pretension_N:.3g} N, against the static default of '
                f'{_num(sh.default_pretension_N)} N (what <code>stream</code> plans with). ' if sh.pretension_N is not None else "")
             + (f'Shaped: <code>{_e(cmds["auto"])}</code> (the default); unshaped: <code>{_e(cmds["none"])}</code>. ' if cmds else "")
             + 'Sway: largest distance of {S} from the twin\'s equilibrium under the final command after the commands stop.</p>']  # fmt: skip
    n, a = sh.rows["none"], sh.rows["auto"]
    ratio = a.sway_mm / n.sway_mm if n.sway_mm else None
    ok = sh.plans_ok or {}
    rows = [
        ["duration until the commands stop [s]", _num(n.stop_s), _num(a.stop_s), f"{a.stop_s - n.stop_s:+.3g} s"],
        ["residual sway after the stop [mm]", _num(n.sway_mm), _num(a.sway_mm), "-" if ratio is None else f"{100 * ratio:.2g} % of unshaped"],
        ["residual sway from 0.5 s after the stop [mm]", _num(n.sway_after_0p5s_mm), _num(a.sway_after_0p5s_mm), ""],
        ["smallest tension while moving [N]", _num(n.min_tension_moving_N), _num(a.min_tension_moving_N), f"tension_min {_num(sh.tension_min_N, 'g')} N"],
        ["slack fraction while moving (some tendon < tension_min)", _num(n.slack_fraction_moving, ".3f"), _num(a.slack_fraction_moving, ".3f"), ""],
        ["peak tension [N]", _num(n.peak_tension_N), _num(a.peak_tension_N), ""],
        ["plan checks passed", ok.get("none"), ok.get("auto"), ""],
    ]
    parts.append(_table(["quantity", "unshaped (none)", "shaped (auto)", "note"], rows))
    parts.extend(figure(c, p) for c, p in figs)
    return "\n".join(parts)


def _calibration_html(cal: CalibrationComparison | Mapping[str, Any], figs: Figures, figure: Callable[[str, Path], str]) -> str:
    cal = CalibrationComparison.coerce(cal)
    parts = ["<h2>Calibrated design against the assumed one</h2>"]
    if not cal.calibrated or cal.rows is None:
        parts.append(f'<p class="note">{_e(cal.note if cal.note is not None else "No calibrated design is involved.")}</p>')
        return "\n".join(parts)
    parts.append(f'<p class="note">Baseline {_e(cal.design)} (keys labelled <code>calibrated</code> in its sources) against the '
                 f'assumed design {_e(cal.assumed_design)}. Standard errors as quoted in the sources.</p>')  # fmt: skip
    rows = [[r.key, _num(r.assumed, ".6g"), _num(r.calibrated, ".6g"), r.standard_error,
             "calibrated" if r.labelled_calibrated else "changed, not labelled calibrated"] for r in cal.rows]  # fmt: skip
    parts.append(_table(["design key", "assumed", "calibrated", "± SE (sources)", "status"], rows))
    b = cal.border
    if b is not None and b.assumed is not None and b.calibrated is not None:
        ba, bc = b.assumed, b.calibrated
        parts.append(_table(["wrench feasibility (study load cases: " + "; ".join(cal.load_cases or ()) + ")", "assumed", "calibrated"], [
            ["feasible fraction of the workspace", _num(ba.feasible_fraction), _num(bc.feasible_fraction)],
            ["bending angle feasible in every direction [deg]", _num(math.degrees(ba.theta_max_all_directions_rad)),
             _num(math.degrees(bc.theta_max_all_directions_rad))],
            ["peak tension over the feasible poses [N]", _num(ba.peak_tension_N), _num(bc.peak_tension_N)],
        ]))  # fmt: skip
    else:
        parts.append('<p class="note">No wrench-feasibility comparison (the study has no load cases).</p>')
    parts.extend(figure(c, p) for c, p in figs)
    return "\n".join(parts)


def _located(ex: ExperimentRecording, found: Figures) -> Figures:
    """The experiment section's figures in stored order: where the report found them, else the stored
    path (shown as missing)."""
    where = {c: p for c, p in found}
    return [(f.caption, where.get(f.caption, Path(f.file))) for f in ex.figures]


def sections_html(artifacts: Mapping[str, Any], figures: Mapping[str, Figures], figure: Callable[[str, Path], str]) -> str:
    """HTML of the sections present in ``artifacts``; ``figure(caption, png)`` embeds one figure."""
    parts = []
    if (tw := TwinReplay.stored(artifacts)) is not None:
        parts.append(_twin_html(tw, figures.get(Extra.TWIN.value, []), figure))
    if (ex := ExperimentRecording.stored(artifacts)) is not None:
        from cauto_opt.report.experiment_section import experiment_html

        parts.append(experiment_html(ex, _located(ex, figures.get(Extra.EXPERIMENT_RECORDING.value, []))))
    if (sh := ShapedTrajectories.stored(artifacts)) is not None:
        parts.append(_shaped_html(sh, figures.get(Extra.SHAPED_TRAJECTORIES.value, []), figure))
    if (cal := CalibrationComparison.stored(artifacts)) is not None:
        parts.append(_calibration_html(cal, figures.get(Extra.CALIBRATION.value, []), figure))
    return "\n".join(parts)
