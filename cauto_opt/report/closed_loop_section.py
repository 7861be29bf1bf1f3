"""Report section of the ``closed_loop`` extra: closed against open loop on the experiment path.

Drawn from the stored :class:`~cauto_opt.study.artifacts.ClosedLoopComparison` and the per-case
series the extra wrote (``closed_loop/series.npz`` of the results directory); nothing is simulated
here. Whether a case met the goals is computed here from the stored figures and the stored goals
(:func:`verdicts`), never typed.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.study.artifacts import ClosedLoopCase, ClosedLoopComparison, ClosedLoopRun

__all__ = ["SECTION_ID", "Verdict", "closed_loop_figures", "closed_loop_html", "hardest_case", "verdicts"]

SECTION_ID = "closed-loop"
TITLE = "Closed against open loop on the experiment path"
#: Shown where a value does not apply (no payload step) or is not available.
EMPTY_CELL = "\u2014"
#: Tilt errors below this are drawn at it (log axis) [deg].
_ERROR_FLOOR_DEG = 1e-3


def _e(x: object) -> str:
    return html.escape(str(x))


@dataclass(frozen=True)
class Verdict:
    """The goals of one run: held tilt, step rejection (None: no step), no slack tendon and no limit
    violated (tension range, bending relative to the base, servo range and speed, the link)."""

    steady: bool
    step: bool | None
    taut: bool
    limits: bool

    @property
    def goals_met(self) -> bool:
        return self.steady and self.taut and self.limits and self.step is not False

    def failed(self) -> list[str]:
        out = []
        if not self.steady:
            out.append("held tilt")
        if self.step is False:
            out.append("step rejection")
        if not self.taut:
            out.append("no slack")
        if not self.limits:
            out.append("limits")
        return out


def _verdict(run: ClosedLoopRun, case: ClosedLoopCase, goals: dict[str, float]) -> Verdict:
    step = None
    if case.step_time_s is not None:
        step = run.recovery_s is not None and run.recovery_s <= goals["step_s"] + 1e-9
    return Verdict(steady=run.steady_error_max_deg <= goals["tilt_deg"], step=step, taut=run.min_tension_N > 0.0,
                   limits=not run.limit_violations)  # fmt: skip


def verdicts(art: ClosedLoopComparison) -> dict[str, dict[str, Verdict]]:
    """Case name -> {"closed": Verdict, "open": Verdict}, from the stored figures and goals."""
    return {c.name: {"closed": _verdict(c.closed_loop, c, art.goals), "open": _verdict(c.open_loop, c, art.goals)} for c in art.cases}


def hardest_case(art: ClosedLoopComparison) -> ClosedLoopCase | None:
    """The case whose closed loop comes nearest a tension limit (the smallest of its minimum tension
    above ``tension_min_N`` and its maximum below ``tension_max_N``)."""
    g = art.goals

    def margin(c: ClosedLoopCase) -> float:
        r = c.closed_loop
        return min(r.min_tension_N - g["tension_min_N"], g["tension_max_N"] - r.max_tension_N)

    return min(art.cases, key=margin) if art.cases else None


# ---------------------------------------------------------------------------------------- figures


def _series(art: ClosedLoopComparison, directory: Path) -> dict[str, np.ndarray] | None:
    path = Path(directory) / art.series
    if not path.is_file():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


#: Shade of the offset calibration's routine.
_ROUTINE = "#d9d2f0"


def _offset(case: ClosedLoopCase) -> float:
    """How much later than the schedule the case's run is after its still phase (the routine) [s]."""
    return float(case.sensor.get("calibration_s") or 0.0)


def _schedule_view(t: np.ndarray, off: float, still_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The run's times on the schedule's clock without the routine (which ran after the still
    phase): (times, which samples are kept)."""
    if not off:
        return t, np.ones(t.shape, bool)
    keep = (t < still_s - 1e-9) | (t >= still_s + off - 1e-9)
    return np.where(t[keep] < still_s, t[keep], t[keep] - off), keep


def _marks(ax: Any, art: ClosedLoopComparison, case: ClosedLoopCase, off: float = 0.0) -> None:
    """Still phase, steady window, step, sensor loss; ``off``: on the run's clock, the routine shaded."""
    tl = art.timeline
    ax.axvspan(0.0, tl["still_s"], color="0.85", lw=0)
    if off:
        ax.axvspan(tl["still_s"], tl["still_s"] + off, color=_ROUTINE, lw=0)
    ax.axvspan(tl["steady_from_s"] + off, tl["steady_to_s"] + off, color="#cfe8cf", lw=0)
    if case.step_time_s is not None:
        ax.axvline(case.step_time_s + off, color="tab:red", lw=1.0, ls=":")
    if case.sensor_loss_s is not None:
        ax.axvspan(case.sensor_loss_s[0] + off, case.sensor_loss_s[1] + off, color="#f4c7c3", lw=0)


def _plot_errors(art: ClosedLoopComparison, s: dict[str, np.ndarray], fig_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cauto_opt.report.figures import save_figure

    cases = list(art.cases)
    ncols = 2 if len(cases) > 1 else 1
    nrows = math.ceil((len(cases) + 1) / ncols) if len(cases) > 1 else 1
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.2 * ncols, 2.3 * nrows + 0.4), sharex=True, sharey=True, squeeze=False)
    v = verdicts(art)
    goal = art.goals["tilt_deg"]
    for ax, c in zip(axes.flat, cases, strict=False):
        _marks(ax, art, c)
        for side, colour, label in (("open", "tab:orange", "open loop"), ("closed", "tab:blue", "closed loop")):
            t = s.get(f"{c.name}__{side}__t")
            if t is None:
                continue
            t, keep = _schedule_view(t, _offset(c), art.timeline["still_s"])
            err = np.maximum(s[f"{c.name}__{side}__tilt_error_deg"][keep], _ERROR_FLOOR_DEG)
            ax.plot(t, err, color=colour, lw=1.1, label=label)
        ax.axhline(goal, color="k", ls="--", lw=0.9)
        ax.set_yscale("log")
        ok = v[c.name]["closed"]
        verdict = "closed loop meets the goals" if ok.goals_met else "closed loop misses: " + ", ".join(ok.failed())
        if _offset(c):
            verdict += f" (its {_offset(c):.1f} s routine left out)"
        ax.set_title(f"{c.label}: {verdict}", fontsize=9.5, loc="left")
        ax.grid(True, which="major", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("tilt error [deg]")
    for ax in axes[-1, :]:
        ax.set_xlabel("time [s]")
    from matplotlib.ticker import LogLocator, NullLocator

    ax0 = axes.flat[0]
    ax0.set_ylim(_ERROR_FLOOR_DEG, None)
    ax0.yaxis.set_major_locator(LogLocator(base=10.0, numticks=8))  # decades only: a log axis' minor ticks cost seconds
    ax0.yaxis.set_minor_locator(NullLocator())
    spare = list(axes.flat)[len(cases):]
    handles = [plt.Line2D([], [], color="tab:orange", lw=1.5), plt.Line2D([], [], color="tab:blue", lw=1.5),
               plt.Line2D([], [], color="k", ls="--", lw=0.9), plt.Rectangle((0, 0), 1, 1, color="0.85"),
               plt.Rectangle((0, 0), 1, 1, color="#cfe8cf"), plt.Line2D([], [], color="tab:red", ls=":", lw=1.0),
               plt.Rectangle((0, 0), 1, 1, color="#f4c7c3")]  # fmt: skip
    labels = ["open loop", "closed loop", f"goal {goal:g} deg", "still phase (loop starting)", "steady window",
              "payload step", "IMU samples lost"]  # fmt: skip
    if spare:
        for ax in spare:
            ax.axis("off")
        spare[0].legend(handles, labels, loc="center", fontsize=9, frameon=False)
    else:
        fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8.5, frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout()
    return save_figure(fig, fig_dir, "closed_loop_tilt_error")


def _plot_tensions(art: ClosedLoopComparison, case: ClosedLoopCase, s: dict[str, np.ndarray], fig_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cauto_opt.report.figures import save_figure

    g = art.goals
    fig, axes = plt.subplots(1, 2, figsize=(12.4, 3.6), sharey=True)
    top = max(float(np.max(s[f"{case.name}__{side}__tension_N"])) for side in ("closed", "open"))
    for ax, side in zip(axes, ("closed", "open"), strict=True):
        t, tens = s[f"{case.name}__{side}__t"], s[f"{case.name}__{side}__tension_N"]
        _marks(ax, art, case, _offset(case))
        for i in range(tens.shape[1]):
            ax.plot(t, tens[:, i], lw=1.0, label=f"tendon {i + 1}")
        ax.axhline(0.0, color="k", lw=1.3, label="slack (0 N)")
        ax.axhline(g["tension_min_N"], color="k", ls="--", lw=0.9, label=f"tension_min_N {g['tension_min_N']:g} N")
        if g["tension_max_N"] <= 1.3 * top:
            ax.axhline(g["tension_max_N"], color="k", ls="-.", lw=0.9, label=f"tension_max_N {g['tension_max_N']:g} N")
        else:
            ax.plot([], [], " ", label=f"tension_max_N {g['tension_max_N']:g} N: above the plot")
        run = case.closed_loop if side == "closed" else case.open_loop
        ax.set_title(f"{side} loop: {run.min_tension_N:.2f} .. {run.max_tension_N:.2f} N", fontsize=10, loc="left")
        ax.set_xlabel("time [s]" + (" (the run's clock, the routine included)" if _offset(case) else ""))
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("tendon tension [N]")
    axes[0].set_ylim(-1.0, max(1.15 * top, 2.0) if g["tension_max_N"] > 1.3 * top else 1.05 * g["tension_max_N"])
    import matplotlib.patches as mpatches

    handles, labels = axes[1].get_legend_handles_labels()
    handles += [mpatches.Patch(color="0.85"), mpatches.Patch(color="#cfe8cf")]
    labels += ["still phase", "steady window"]
    if _offset(case):
        handles.append(mpatches.Patch(color=_ROUTINE))
        labels.append("offset calibration routine")
    axes[1].legend(handles, labels, fontsize=8, loc="upper right", ncol=2)
    fig.tight_layout()
    return save_figure(fig, fig_dir, "closed_loop_tensions")


def closed_loop_figures(art: ClosedLoopComparison, directory: Path, fig_dir: Path) -> list[tuple[str, Path]]:
    """Draw the section's figures from the stored series (``directory``: the results directory) into
    ``fig_dir``: (caption, PNG) pairs; none when the series file is gone."""
    s = _series(art, directory)
    if s is None or not art.cases:
        return []
    figs = [("Tilt error against the reference in force, open and closed loop, per case (log scale; "
             f"the goal {art.goals['tilt_deg']:g} deg dashed; errors below {_ERROR_FLOOR_DEG:g} deg drawn at it)", _plot_errors(art, s, fig_dir))]  # fmt: skip
    hard = hardest_case(art)
    if hard is not None and f"{hard.name}__closed__tension_N" in s:
        figs.append((f"Tendon tensions of the hardest case ({hard.label}: nearest a tension limit closed loop) with the limits",
                     _plot_tensions(art, hard, s, fig_dir)))  # fmt: skip
    return figs


# ---------------------------------------------------------------------------------------- HTML


def _f(v: float | None, fmt: str) -> str:
    return EMPTY_CELL if v is None or not math.isfinite(v) else format(v, fmt)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], cls: str, text_cols: int = 2) -> str:
    """A table; the first two columns and the last ``text_cols - 2`` are text (left-aligned)."""

    def left(i: int, n: int) -> bool:
        return i < 2 or i >= n - (text_cols - 2)

    th = "".join(f'<th class="{"l" if left(i, len(header)) else ""}">{_e(h)}</th>' for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if left(i, len(r)) else ""}">{_e(c)}</td>' for i, c in enumerate(r))
                   + "</tr>" for r in rows)  # fmt: skip
    return f'<table class="{cls}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>'


#: The case tables' headers (the test reads their cells by these names).
HEADER = ("case", "loop", "held tilt error, max [deg]", "on the rim, mean [deg]", "after the path, max [deg]",
          "within the goal after the path [s]", "after the step, max [deg]", "within the goal after the step [s]", "goals")  # fmt: skip
LIMITS_HEADER = ("case", "loop", "min tension [N]", "max tension [N]", "residual sway [mm]", "limits violated")


def _when(v: float | None) -> str:
    return "not within it" if v is None else _f(v, ".2f")


def _label(case: ClosedLoopCase, side: str) -> str:
    return case.label + (f" (the run of {case.open_shared_with})" if side == "open" and case.open_shared_with else "")


def _row(case: ClosedLoopCase, side: str, v: Verdict) -> list[str]:
    r = case.closed_loop if side == "closed" else case.open_loop
    if case.step_time_s is None:
        after = back = EMPTY_CELL
    else:
        after, back = _f(r.max_error_after_step_deg, ".3f"), _when(r.recovery_s)
    goals = "met" if v.goals_met else "missed: " + ", ".join(v.failed())
    return [_label(case, side), side, _f(r.steady_error_max_deg, ".3f"), _f(r.rim_error_mean_deg, ".3f"),
            _f(r.max_error_after_path_deg, ".3f"), _when(r.settle_after_path_s), after, back, goals]  # fmt: skip


def _limits_row(case: ClosedLoopCase, side: str) -> list[str]:
    r = case.closed_loop if side == "closed" else case.open_loop
    return [_label(case, side), side, _f(r.min_tension_N, ".2f"), _f(r.max_tension_N, ".2f"), _f(r.residual_sway_mm, ".2f"),
            "; ".join(r.limit_violations) or "none"]  # fmt: skip


def _controller_rows(art: ClosedLoopComparison) -> list[list[str]]:
    st = art.controller.get("settings") or {}
    m = art.controller.get("margins") or {}

    def num(d: dict[str, Any], k: str, fmt: str, scale: float = 1.0) -> str:
        v = d.get(k)
        return EMPTY_CELL if not isinstance(v, (int, float)) else format(scale * v, fmt)

    return [
        ["integral gain K_i [1/s]", num(st, "ki_per_s", ".3g")],
        ["proportional gain K_p", num(st, "kp", ".3g")],
        ["fusion gain [1/s]", num(st, "fusion_gain_per_s", ".3g")],
        ["integrator holds above [deg/s]", num(st, "integrate_max_rate_rad_s", ".3g", 180.0 / math.pi)],
        ["tuned for: mode [Hz], damping ratio, latency [ms]",
         f"{num(st, 'mode_hz', '.3g')}, {num(st, 'damping_ratio', '.3g')}, {num(st, 'latency_s', '.3g', 1e3)}"],
        ["gain margin", num(m, "gain_margin", ".3g")],
        ["phase margin [deg]", num(m, "phase_margin_deg", ".3g")],
        ["crossover [Hz]", num(m, "crossover_Hz", ".3g")],
        ["delay margin [ms]", num(m, "delay_margin_s", ".3g", 1e3)],
        ["pretension [N]", f"{art.pretension.get('pretension_N', float('nan')):.3g} ({art.pretension.get('pretension_choice', '')})"],
    ]  # fmt: skip


def _goals_text(art: ClosedLoopComparison, v: dict[str, dict[str, Verdict]]) -> list[str]:
    g, tl = art.goals, art.timeline
    out = [f"The goals of the loop: the held tilt within {g['tilt_deg']:g} deg of the reference (the largest error over the "
           f"last {tl['steady_to_s'] - tl['steady_from_s']:g} s of the final hold at the centre), a payload step rejected "
           f"within {g['step_s']:g} s (the error back within {g['tilt_deg']:g} deg and staying there), no slack tendon "
           f"(every tension above 0 N) and no limit violated (tensions up to {g['tension_max_N']:g} N, the bending limit "
           f"relative to the base, the servo range and speed; the planner keeps the tensions above {g['tension_min_N']:g} N "
           "on the host's model). The limits a run left are listed with it."]  # fmt: skip
    names = [c.name for c in art.cases]
    closed_ok = [c.label for c in art.cases if v[c.name]["closed"].goals_met]
    open_ok = [c.label for c in art.cases if v[c.name]["open"].goals_met]
    missed = [f"{c.label} ({', '.join(v[c.name]['closed'].failed())})" for c in art.cases if not v[c.name]["closed"].goals_met]
    out.append(f"Closed loop meets every goal in {len(closed_ok)} of {len(names)} cases"
               + (f"; it misses in {'; '.join(missed)}" if missed else "")
               + f". Open loop meets them in {len(open_ok)}" + (f" ({', '.join(open_ok)})" if open_ok else "") + ".")  # fmt: skip
    rim = [(c.closed_loop.rim_error_mean_deg, c.open_loop.rim_error_mean_deg) for c in art.cases
           if c.closed_loop.rim_error_mean_deg is not None and c.open_loop.rim_error_mean_deg is not None]
    if rim:
        rate = (art.controller.get("settings") or {}).get("integrate_max_rate_rad_s")
        why = "" if not isinstance(rate, (int, float)) else \
            f" (the integrator holds while the reference moves faster than {math.degrees(rate):.3g} deg/s)"
        out.append(f"While the stick goes round the rim the error is the motion's: closed loop {min(a for a, _ in rim):.2f} .. "
                   f"{max(a for a, _ in rim):.2f} deg on average, open loop {min(b for _, b in rim):.2f} .. {max(b for _, b in rim):.2f} "
                   f"deg{why}; the goals are for held poses.")  # fmt: skip
    level = [c.label for c in art.cases if v[c.name]["open"].steady and not c.plant.get("base_roll_deg")]
    if level:
        out.append(f"Open loop holds the straight pose within the goal on a level base ({', '.join(level)}): at the centre the "
                   "payload and the stiffness do not tilt the top; the path's held pose is the centre.")  # fmt: skip
    worse = [c.label for c in art.cases if None not in (c.closed_loop.max_error_after_path_deg, c.open_loop.max_error_after_path_deg)
             and c.closed_loop.max_error_after_path_deg > c.open_loop.max_error_after_path_deg + art.goals["tilt_deg"]]  # fmt: skip
    if worse:
        out.append(f"After the path the closed loop's error is larger than the open loop's by more than the goal in {len(worse)} "
                   f"case{'s' if len(worse) != 1 else ''} ({', '.join(worse)}): once the reference stops the closed loop "
                   "moves the top off it before it settles within the goal (the times in the table, the per-case figure).")  # fmt: skip
    for c in art.cases:
        vc = v[c.name]["closed"]
        r = c.closed_loop
        bits = [f"held tilt {r.steady_error_max_deg:.3f} deg ({'within' if vc.steady else 'outside'} the goal; open loop "
                f"{c.open_loop.steady_error_max_deg:.3f} deg)"]  # fmt: skip
        o = c.open_loop
        bits.append(f"after the path at most {_f(r.max_error_after_path_deg, '.3f')} deg, within the goal "
                    + ("never before the step or the end" if r.settle_after_path_s is None else f"from {r.settle_after_path_s:.2f} s after the reference stopped")
                    + f" (open loop {_f(o.max_error_after_path_deg, '.3f')} deg, "
                    + ("never" if o.settle_after_path_s is None else f"{o.settle_after_path_s:.2f} s") + ")")  # fmt: skip
        if vc.step is not None:
            back = "not back within the goal" if r.recovery_s is None else f"back within the goal {r.recovery_s:.2f} s after it"
            size = "" if o.error_before_step_deg is None or o.max_error_after_step_deg is None else \
                f"; the step moved the open loop's tilt by {o.max_error_after_step_deg - o.error_before_step_deg:.3f} deg"
            bits.append(f"after the +{c.step_kg:g} kg step at {c.step_time_s:g} s at most {r.max_error_after_step_deg:.3f} deg, "
                        f"{back} ({'within' if vc.step else 'outside'} the goal{size})")  # fmt: skip
        bits.append(f"tensions {r.min_tension_N:.2f} .. {r.max_tension_N:.2f} N ({'taut' if vc.taut else 'a tendon went slack'})")
        if r.limit_violations:
            bits.append("limits violated: " + "; ".join(r.limit_violations))
        if c.fallback:
            fb = c.fallback
            bits.append(f"the IMU's samples dropped {fb['window_s'][0]:.2f} .. {fb['window_s'][1]:.2f} s: {fb['cycles_lost']} cycles in "
                        f"fallback (open loop, correction held), "
                        + ("closed again" if fb.get("closed_again") else "not closed again")
                        + f", the correction moved at most {_f(fb.get('correction_step_max_deg'), '.3f')} deg per cycle meanwhile")  # fmt: skip
        out.append(f"{c.label}, closed loop: " + "; ".join(bits) + ".")
    return out


def _offset_text(art: ClosedLoopComparison) -> str:
    """What the cases say about the accelerometer's zero-g offset (the loop holds an offset as tilt)."""
    biased = [c for c in art.cases if c.sensor.get("bias_scale")]
    if not biased:
        return ("The accelerometer's zero-g offset is not among these cases: the sensors are seeded without it (the loop holds "
                "an offset b as a tilt of atan(|b_xy|/g); it must be calibrated away for the loop to hold 0.2 deg).")
    b = biased[0].sensor.get("offset_m_s2") or [math.nan] * 3
    tilt = math.degrees(math.atan2(math.hypot(b[0], b[1]), 9.80665))
    out = (f"The offset cases give the seeded sensor its drawn zero-g offset (x, y {b[0]:+.3f}, {b[1]:+.3f} m/s^2: read as "
           f"a tilt of atan(|b_xy|/g) = {tilt:.3f} deg that the loop cannot see).")
    for c in biased:
        cal = c.sensor.get("calibration")
        if not cal:
            continue
        est = cal.get("estimate")
        if est:
            e, sd = est["offset_m_s2"], est["sd_m_s2"]
            out += (f" In the case \u201c{c.label}\u201d the stream's start-up routine (the torso bent four ways and back, open loop, "
                    f"{c.sensor.get('calibration_s', math.nan):.1f} s long after the still phase, open and closed loop alike; the "
                    f"tilt figure leaves it out and shows the schedule's times) estimated x {e[0]:+.4f} +- {sd[0]:.4f}, y {e[1]:+.4f} +- "
                    f"{sd[1]:.4f} m/s^2, which the loop subtracts.")  # fmt: skip
        cmin = (c.sensor.get("calibration_min_tension_N") or {}).get("closed")
        amin = (c.sensor.get("min_tension_after_calibration_N") or {}).get("closed")
        if cmin is not None and amin is not None:
            out += (f" The smallest tension during the routine {cmin:.2f} N" + (" (a tendon went slack in it)" if cmin <= 0 else "")
                    + f", after it {amin:.2f} N (closed loop).")  # fmt: skip
        else:
            out += f" In the case \u201c{c.label}\u201d the start-up routine gave no estimate ({cal.get('error')})."
    return out


def closed_loop_html(art: ClosedLoopComparison, figures: Sequence[tuple[str, Path]], figure: Callable[[str, Path], str]) -> str:
    """The section: what ran, the goals and each case's verdict (computed), the case table (open and
    closed loop), the controller's settings and margins, the figures (``figure(caption, png)`` embeds
    one) and the series file."""
    v = verdicts(art)
    tl = art.timeline
    parts = [f'<h2 id="{SECTION_ID}">{_e(TITLE)}</h2>',
             f"<p>The tilt controller closed and open loop on the same commands: {_e(art.path)}; the first command held "
             f"{tl['still_s']:g} s (the loop's still phase), the path until {tl['path_end_s']:g} s, then the centre held to "
             f"{tl['duration_s']:g} s. Ran on {_e(art.board)}, sensor seed {art.seed}, {art.rate_hz:g} Hz, in lockstep on "
             "simulated time. The plant is the twin of the disturbed design; the host plans and feeds forward with the "
             "nominal design.</p>",
             f"<p>{_e(_offset_text(art))}</p>"]  # fmt: skip
    parts += [f"<p>{_e(p)}</p>" for p in _goals_text(art, v)]
    parts.append("<p>The tilt error against the reference in force, per case and loop (the held tilt: over the steady "
                 "window at the end; on the rim: while the stick goes round it; after the path: from the reference's stop "
                 "to the step or the end):</p>")
    rows = [_row(c, side, v[c.name][side]) for c in art.cases for side in ("closed", "open")]
    parts.append(_table(HEADER, rows, "closed-loop-cases", text_cols=3))
    parts.append("<p>Tensions, residual sway in the second after the reference stops, and the limits:</p>")
    parts.append(_table(LIMITS_HEADER, [_limits_row(c, side) for c in art.cases for side in ("closed", "open")],
                        "closed-loop-limits", text_cols=3))  # fmt: skip
    parts.append("<p>The controller (the stream's tuning rule at the host's first bending mode) and the linear loop's margins:</p>")
    parts.append(_table(["setting", "value"], _controller_rows(art), "closed-loop-controller", text_cols=2))
    parts += [figure(c, p) for c, p in figures if Path(p).is_file()]
    if not figures:
        parts.append(f"<p><em>Series not found: {_e(art.series)}; run the study again to remake the figures.</em></p>")
    parts.append(f'<p>Files: <a href="{_e(art.series)}">per-case series (npz)</a>.</p>')
    return "\n".join(parts)
