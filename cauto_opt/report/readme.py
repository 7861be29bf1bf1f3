"""The README's measured figures, rendered from the measured files (never typed in).

README.md marks every passage that quotes a measurement::

    <!-- begin generated: NAME -->
    ...text rendered by RENDERERS[NAME] from docs/measured/*.json...
    <!-- end generated -->

:func:`render_readme` replaces the text between the markers by the rendering of the committed
files (``bench.json``, written by ``cauto-opt bench --json --out``; ``figures.json``, written by
``cauto-opt docs measure``, :mod:`cauto_opt.report.measure`). Regenerating after a change is one
command, ``cauto-opt docs measure && cauto-opt bench --json --out docs/measured/bench.json &&
cauto-opt docs render``; ``cauto-opt docs render --check`` (and ``tests/test_readme_generated.py``)
fails when the README differs from the rendering, so the README cannot drift from its files.
Outside the blocks the README carries no measurement: :func:`dated_prose` finds what looks like
one (a date, a clock time, a duration in minutes and seconds, "measured on/at ...").

Every renderer reads only the files; where its measurement is missing it says which command
makes it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cauto_opt.errors import InputError
from cauto_opt.report.measure import BENCH_FILE, FIGURES_FILE, MEASURED_DIR, read_json

__all__ = ["BLOCK", "RENDERERS", "Measured", "dated_prose", "load_measured", "readme_problems", "render_readme"]

#: A generated block: its indentation (inside a list item), its name and its text.
BLOCK = re.compile(r"(?m)^([ \t]*)<!-- begin generated: ([a-z0-9_]+) -->\n(.*?)^\1<!-- end generated -->", re.S)
#: What a measurement typed into prose looks like (outside the generated blocks).
DATED_PROSE = (
    re.compile(r"\b20\d\d-\d\d-\d\d\b"),  # a date
    re.compile(r"\b\d{1,2}:\d\d\s*UTC\b|\bUTC\b"),  # a clock time
    re.compile(r"\b\d+\s*min\s+\d+(?:\.\d+)?\s*s\b"),  # "5 min 25 s"
    re.compile(r"\bmeasured (?:on|at|in) (?:the )?(?:development|idle|shared|\d)", re.I),
    re.compile(r"\b(?:idle|loaded|shared) (?:2-core )?machine\b", re.I),
)


@dataclass(frozen=True)
class Measured:
    """The measured files: ``figures`` (``cauto-opt docs measure``) and ``bench`` (``cauto-opt bench --out``)."""

    figures: Mapping[str, Any]
    bench: Mapping[str, Any]


def load_measured(directory: str | Path = MEASURED_DIR) -> Measured:
    """Read ``figures.json`` and ``bench.json`` of ``directory`` (missing files read as empty)."""
    d = Path(directory)
    return Measured(figures=read_json(d / FIGURES_FILE), bench=read_json(d / BENCH_FILE))


class _Missing(Exception):
    """A renderer's measurement is not in the files."""

    def __init__(self, command: str) -> None:
        self.command = command


# ------------------------------------------------------------------------------------ formatting


def _g(x: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (no exponent below 1e6; '-' when missing)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    x = float(x)
    if x == 0.0:
        return "0"
    mag = math.floor(math.log10(abs(x)))
    if mag >= 6 or mag < -4:
        return f"{x:.{digits - 1}e}"
    decimals = max(0, digits - 1 - mag)
    text = f"{x:,.{decimals}f}"
    return text


def _f(x: Any, decimals: int) -> str:
    return "-" if x is None else f"{float(x):.{decimals}f}"


def _pct(x: Any, digits: int = 2) -> str:
    return "-" if x is None else _g(100.0 * float(x), digits) + " %"


def _list(xs: Any, digits: int = 3, sep: str = ", ") -> str:
    return sep.join(_g(x, digits) for x in xs)


def _date(meta: Mapping[str, Any]) -> str:
    return str(meta.get("started_utc", "?")).replace("T", " ").replace("+00:00", " UTC")


def _machine(meta: Mapping[str, Any]) -> str:
    m = meta.get("machine", {})
    load = meta.get("load_average_start")
    text = f"{m.get('cpus_usable', '?')} usable CPUs ({m.get('cpu', '?')})"
    if load:
        text += f", load average {load[0]:g} at the start"
    return text


def _provenance(entry: Mapping[str, Any], what: str = "") -> str:
    meta = entry.get("meta", {})
    commit = str(meta.get("git_commit", "?"))
    short = commit[:10] + (" with uncommitted changes" if "uncommitted" in commit else "")
    note = f"; {meta['note']}" if meta.get("note") else ""
    return (f"*{what}Measured by `{meta.get('command', '?')}` on {_date(meta)}, commit {short}, "
            f"{_machine(meta)}{note}.*")  # fmt: skip


def _entry(m: Measured, name: str) -> Mapping[str, Any]:
    e = m.figures.get(name)
    if not e:
        raise _Missing(f"cauto-opt docs measure --only {name}")
    return e


def _duration(s: Any) -> str:
    s = float(s)
    return f"{_g(s, 3)} s" if s < 120 else f"{_g(s / 60.0, 2)} min"


# ------------------------------------------------------------------------------------ studies


def _metric_text(metric: str, value: Any) -> str:
    from cauto_opt.report.labels import metric_label, metric_value_text

    try:
        return f"{metric_label(metric)} {metric_value_text(metric, value)}"
    except (KeyError, ValueError):
        return f"{metric} {_g(value, 4)}"


def _value_text(metric: str, value: Any) -> str:
    from cauto_opt.report.labels import metric_value_text

    try:
        return metric_value_text(metric, value)
    except (KeyError, ValueError):
        return _g(value, 4)


def _values_text(values: Mapping[str, Any] | None) -> str:
    from cauto_opt.report.labels import values_text

    return values_text(values or {}) or "no variables"


def _study_metrics(st: Mapping[str, Any]) -> list[str]:
    names = [o["metric"] for o in st.get("objectives") or []] + [c["metric"] for c in st.get("constraints") or []]
    return list(dict.fromkeys(names))


def _evaluation_text(st: Mapping[str, Any], ev: Mapping[str, Any] | None, metrics: list[str]) -> str:
    if not ev:
        return "none"
    got = ev.get("metrics") or {}
    parts = [_metric_text(k, got[k]) for k in metrics if got.get(k) is not None]
    return f"{_values_text(ev.get('values'))}: " + "; ".join(parts)


def _study_paragraph(name: str, e: Mapping[str, Any], extra_metrics: tuple[str, ...] = ()) -> str:
    st = e["study"]
    metrics = _study_metrics(st) + [k for k in extra_metrics if k not in _study_metrics(st)]
    n = st.get("n_evaluations")
    cpu = st.get("evaluation_cpu_s_total")
    return (f"`{name}` ({st.get('method')}, {n} designs including the baseline; {_duration(e['wall_s'])} wall for the "
            f"whole `{e['command']}`, {_duration(cpu)} of design evaluations on {st.get('executor')}): best "
            f"{_evaluation_text(st, st.get('best'), metrics)}. Baseline {_evaluation_text(st, st.get('baseline'), metrics)}.")  # fmt: skip


def r_main_job_figures(m: Measured) -> str:
    e = _entry(m, "main_job")
    ws = e["tendon_range"]["workspace"]
    lo, hi = ws["tendon_length_range_mm"]
    p_lo, p_hi = e["tendon_range"]["paper_tendon_range_mm"]
    th = ws["theta_max_deg"]
    return (f"Figures the study reproduces from the paper (checked by the tests): tendon length range\n"
            f"{_f(lo, 2)}–{_f(hi, 2)} mm over θ ∈ [0, {_g(th)}°] (Table 2 prints [{p_lo:.1f}; {p_hi:.1f}]), endpoint "
            f"{_f(ws['reach_radius_mm'], 2)} mm from the\naxis and {_f(min(ws['height_range_mm']), 2)} mm high at θ = {_g(th)}°. "
            f"The whole main job took {_duration(e['wall_s'])} wall\n({_duration(e['study']['evaluation_cpu_s_total'])} of design "
            f"evaluations, the rest the report's extras).\n{_provenance(e)}\n")  # fmt: skip


def r_design_studies(m: Measured) -> str:
    parts = []
    for name in ("radius_sweep", "optimise_radius_lengths"):
        try:
            e = _entry(m, name)
        except _Missing as miss:
            parts.append(f"`{name}`: *not measured yet: `{miss.command}`.*")
            continue
        parts.append(_study_paragraph(name, e, ("theta_all_directions_rad", "wrench_theta_all_directions_rad")) + "\n" + _provenance(e))
    return "\n\n".join(parts) + "\n"


def r_twin_sway(m: Measured) -> str:
    e = _entry(m, "twin_sway")
    st = e["study"]
    per = (st.get("evaluation_cpu_s_total") or 0.0) / max(1, st.get("n_evaluations") or 1)
    return (_study_paragraph("twin_sway", e) + f" One design's evaluation, its twin replay included, took {_g(per, 2)} s on average.\n"
            + _provenance(e) + "\n")  # fmt: skip


# ------------------------------------------------------------------------------------ wrench


def r_wrench_approximation(m: Measured) -> str:
    e = _entry(m, "wrench_approximation")
    cases = e["cases"]
    loads = "; ".join(f"{c['payload_kg']:g} kg with box {c['wrench_box']}" for c in cases)
    lo = min(c["margin_error_min_N"] for c in cases)
    hi = max(c["margin_error_max_N"] for c in cases)
    med = [c["margin_error_median_abs_N"] for c in cases]
    flips = ", ".join(str(c["flipped"]) for c in cases)
    to_inf = sum(c["flipped_to_infeasible"] for c in cases)
    total = sum(c["flipped"] for c in cases)
    caps = [c["capacity_margin_error_max_Nm"] for c in cases if c.get("capacity_margin_error_max_Nm") is not None]
    which = ("every one \"infeasible\" where exact is feasible" if to_inf == total
             else f"{to_inf} of them \"infeasible\" where exact is feasible")  # fmt: skip
    return (f"Measured error against exact, on the preset's full map grid ({cases[0]['poses']} poses, the `map` default grid) "
            f"for {len(cases)} load cases ({loads}): the approximate tension margin is off by {_g(lo, 4)} N to "
            f"{_g(hi, 3)} N (median |error| {_g(min(med), 2)}–{_g(max(med), 2)} N), it flipped {flips} verdicts, {which}"
            + (f", and the capacity margin is off by at most {_g(max(caps), 2)} N m" if caps else "") + ".\n"
            + _provenance(e) + "\n")  # fmt: skip


def _bench_results(m: Measured) -> Mapping[str, Any]:
    res = m.bench.get("results")
    if not res:
        raise _Missing("cauto-opt bench --json --out docs/measured/bench.json")
    return res


def _bench_provenance(m: Measured) -> str:
    meta = m.bench.get("meta", {})
    return _provenance({"meta": meta}, "Bench: ")


def r_wrench_speed(m: Measured) -> str:
    r = _bench_results(m).get("feas_map_exact")
    if r is None:
        raise _Missing("cauto-opt bench --json --out docs/measured/bench.json (feas_map_exact)")
    return (f"**Speed.** The exact default map, {r['n']:,} poses × every box vertex: {_g(r['ours_us'] * r['n'] / 1e6)} s per load "
            f"case in the bench (`feas_map_exact`, {_g(r['ours_us'])} µs per pose), {_g(r['speedup'])}× {r['baseline']}.\n"
            f"{_bench_provenance(m)}\n")  # fmt: skip


# ------------------------------------------------------------------------------------ trajectories


def r_trajectory_alpha(m: Measured) -> str:
    main, ex = _entry(m, "main_job"), _entry(m, "experiment")
    et = main["experiment_trajectory"]
    key = "max_bending_angular_acceleration_rad_s2"
    return (f"The paper's Table 3 reports α_θ = {et['summary'].get('paper_table3_alpha_theta_rad_s2', 35.75):g} rad/s². "
            f"{_f(ex['servo_bound_rad_s2'], 2)} rad/s² is our *bound*, set by the *assumed* servo acceleration\nlimit "
            f"(servo acceleration × spool radius / tendon radius); the experiment plans stay below it: "
            f"{_f(et['summary'][key], 2)} rad/s²\nwith the default ZVD shaper (`{et['command']}`) and "
            f"{_f(et['unshaped']['summary'][key], 2)} rad/s² unshaped at the same pretension (`{et['unshaped']['command']}`; "
            f"`--report-json`, field `{key}`). It is a\nconsistency check of the assumptions, not a reproduction of the measurement.\n"
            f"{_provenance(main, 'Plans of the main job: ')} {_provenance(ex, 'Bound: ')}\n")  # fmt: skip


def r_experiment_loop(m: Measured) -> str:
    ex = _entry(m, "experiment")
    st, df = ex["static"], ex["default"]
    return (f"The experiment loop is the largest circle inside the statically achievable workspace (for the preset at the "
            f"static default pretension of {_g(ex['static_default_pretension_N'])} N: {_f(st['radial_limit_deg']['0'], 2)}° "
            f"toward the tendons, {_f(st['radial_limit_deg']['45'], 2)}° between them; at the {_g(df['summary']['tension_forecast']['pretension_N'], 4)} N "
            f"that `trajectory` chooses for the shaped experiment: {_f(df['radial_limit_deg']['0'], 2)}° and "
            f"{_f(df['radial_limit_deg']['45'], 2)}°), run at a fraction of its radius; a higher pretension compresses the "
            f"backbone more and shrinks it (see \"Shaped trajectories\").\n{_provenance(ex)}\n")  # fmt: skip


def r_pretension_cost(m: Measured) -> str:
    ex = _entry(m, "experiment")
    df, st = ex["default"], ex["static"]
    fc = df["summary"]["tension_forecast"]
    tried = " → ".join(_g(p, 4) for p in fc.get("tried_pretensions_N", []))
    text = ""
    try:
        sh = _entry(m, "shaped_twin")
        pres = [r["pretension_N"] for r in sh["rows"] if "pretension_N" in r and not r["plan"].startswith("experiment")]
        if pres:
            text += f"the point-to-point moves of the table above need {_g(min(pres), 3)}–{_g(max(pres), 3)} N; "
    except _Missing:
        pass
    fv = ex["forecast_vs_twin_N"]
    return (f"For the preset: {text}the shaped experiment needs {_g(fc['pretension_N'], 4)} N (tried {tried} N; "
            f"forecast swing {_g(fc['forecast_swing_N'], 3)} N). What that costs, measured against the static default "
            f"{_g(ex['static_default_pretension_N'])} N (`{st['command']}`, then the default): the largest bending angle of the plan goes from "
            f"{_f(st['summary']['max_bending_angle_deg'], 2)}° to {_f(df['summary']['max_bending_angle_deg'], 2)}°; the "
            f"twin's peak tension from {_f(st['twin']['peak_tension_N'], 2)} N to {_f(df['twin']['peak_tension_N'], 2)} N "
            f"(limit {_g(fc.get('tension_max_N'))} N) and the fraction of the moving time with a slack tendon from "
            f"{_pct(st['twin']['slack_fraction_moving'], 2)} to {_pct(df['twin']['slack_fraction_moving'], 2)}; the plan is {_g(df['summary']['duration_s'])} s instead of "
            f"{_g(st['summary']['duration_s'])} s; `{df['command']}` took {_g(df['wall_s'])} s instead of "
            f"{_g(st['wall_s'])} s wall ({_g(df['cpu_s'])} s instead of {_g(st['cpu_s'])} s CPU). Against the twin, the "
            f"nominal forecast of the default plan is off by {_g(fv['rms'], 2)} N RMS (largest {_g(fv['max'], 2)} N) on a "
            f"{_g(1e3 * fv['step_s'])} ms grid.{_refused(ex)}\n{_provenance(ex)}\n")  # fmt: skip


def _refused(ex: Mapping[str, Any]) -> str:
    u = ex.get("unshaped_per_plan")
    if not u:
        return ""
    if u["exit"] == 0:
        return f" `{u['command']}` plans with {_g(u['summary']['tension_forecast']['pretension_N'], 4)} N."
    return f" `{u['command']}` (the pretension chosen per plan) exits {u['exit']}: {u['message'].split('error: ', 1)[-1]}."


def r_shaper(m: Measured) -> str:
    e = _entry(m, "main_job")
    sh = e["shaped_trajectories"]["shaper"]
    shift = sh["design_frequency_Hz"] / sh["mode_Hz"] - 1.0
    return (f"For the preset's default experiment plan (the main job's report) the shaper is {sh['kind']} at the model's "
            f"mode of {_g(sh['mode_Hz'])} Hz; rounding its period to the sample grid designs it for "
            f"{_g(sh['design_frequency_Hz'])} Hz ({shift * 100:+.2g} %), and it adds {_g(sh['duration_s'], 2)} s "
            f"(one damped mode period: {_g(sh['mode_period_s'], 3)} s).\n{_provenance(e)}\n")  # fmt: skip


def r_stream_cycle(m: Measured) -> str:
    res = _bench_results(m)
    r = res.get("trajectory_shaped_stream_cycle")
    if r is None:
        raise _Missing("cauto-opt bench --json --out docs/measured/bench.json (trajectory_shaped_stream_cycle)")
    return (f"The bench's `trajectory_shaped_stream_cycle` (per cycle of the 100 Hz loop, against the 100 µs budget): "
            f"{r['baseline']}.\n{_bench_provenance(m)}\n")  # fmt: skip


def r_shaped_table(m: Measured) -> str:
    e = _entry(m, "shaped_twin")
    lines = ["| plan | pretension [N] | stop [s] none → auto | sway [mm] none → auto | min tension moving [N] none → auto |",
             "|---|---|---|---|---|"]  # fmt: skip
    notes = []
    for r in e["rows"]:
        if "error" in r:
            lines.append(f"| {r['plan']} | - | - | - | default plan refused: {r['error']} |")
            continue
        n, a = r["none"], r["auto"]

        def tmin(x: Mapping[str, Any]) -> str:
            s = _g(x["min_tension_moving_N"], 3)
            return f"{s} (slack {_pct(x['slack_fraction_moving'], 2)} of steps)" if x["slack_fraction_moving"] > 0 else s

        lines.append(f"| {r['plan']} | {_g(r['pretension_N'], 4)} | {_f(n['stop_s'], 2)} → {_f(a['stop_s'], 2)} | "
                     f"{_g(n['sway_mm'], 3)} → {_g(a['sway_mm'], 2)} | {tmin(n)} → {tmin(a)} |")  # fmt: skip
    exp = next((r for r in e["rows"] if r["plan"].startswith("experiment") and "corners" in r), None)
    if exp is not None:
        cs = exp["corners"]
        corner = " / ".join(f"×{c['stiffness_scale']:g} ×{c['damping_scale']:g}" for c in cs)
        notes.append(f"With the twin's stiffness and damping scaled ({corner}) and the plan and shaper kept at their nominal "
                     f"design, the shaped experiment sways {' / '.join(_g(c['auto']['sway_mm'], 2) for c in cs)} mm against "
                     f"{' / '.join(_g(c['none']['sway_mm'], 2) for c in cs)} mm unshaped; its smallest tension while moving is "
                     f"{' / '.join(_g(c['auto']['min_tension_moving_N'], 3) for c in cs)} N.")  # fmt: skip
    moves = [(r["plan"], c) for r in e["rows"] if "corners" in r and not r["plan"].startswith("experiment") for c in r["corners"]]
    if moves:
        worst = min(moves, key=lambda pc: pc[1]["auto"]["min_tension_moving_N"])
        slack = sum(1 for _, c in moves if c["auto"]["slack_fraction_moving"] > 0)
        notes.append(f"Over the {len(moves)} corner replays of the six moves, {slack} had a slack tendon while moving; the "
                     f"smallest tension was {_g(worst[1]['auto']['min_tension_moving_N'], 3)} N ({worst[0]} at "
                     f"×{worst[1]['stiffness_scale']:g} ×{worst[1]['damping_scale']:g}).")  # fmt: skip
    return "\n".join(lines) + "\n\n" + " ".join(notes) + "\n" + _provenance(e) + "\n"


# ------------------------------------------------------------------------------------ twin


def _twin_replay_text(s: Mapping[str, Any], pr: Mapping[str, Any]) -> str:
    last = (s.get("stops") or [{}])[-1]
    slack = s.get("slack_fraction_moving", s.get("slack_fraction"))
    slack_what = "while moving" if "slack_fraction_moving" in s else "of the whole run"
    return (f"tracking error of {{S}} {_g(s['tracking_error_mm']['max'], 2)} mm max, {_g(s['tracking_error_mm']['rms'], 2)} mm RMS "
            f"against the plan (the twin's own statics is {_g(s['model_offset_mm']['max'], 2)} mm from the plan at most); "
            f"residual sway {_g(pr['sway_mm'], 2)} mm just after the final stop, {_g(pr['sway_after_0p5s_mm'], 2)} mm from "
            f"0.5 s after it, at {_g(last.get('frequency_Hz'), 2)} Hz; tendons slack {_list([100 * x for x in slack], 2, ' %, ')} % "
            f"of the time {slack_what}; peak tensions {_list(s['tension_peak_N'], 3)} N (limit {_g(s['tension_limit_N'])} N); "
            f"estimated servo power peak {_g(s['servo_power_peak_W'], 2)} W")  # fmt: skip


def r_twin_measured(m: Measured) -> str:
    bullets = []
    try:
        ts = _entry(m, "twin_statics")
        t8, t16 = ts["tendon_only"]
        wm, oop = ts["with_mass"], ts["out_of_plane"]
        bullets.append(
            f"Tendon loads only (tensions {t8['args'].split()[1]} N, no gravity): the twin differs from the `vertebrae` model "
            f"by {_g(t8['models']['vertebrae']['tip_error_mm'], 2)} mm and from the constant-curvature model by "
            f"{_g(t8['models']['constant_curvature']['tip_error_mm'], 2)} mm at N = {t8['vertebrae']} and "
            f"{_g(t16['models']['constant_curvature']['tip_error_mm'], 2)} mm at N = {t16['vertebrae']}. With the carried "
            f"mass and disk weights ({wm['args'].split()[1]} N) the twin is {_g(wm['models']['vertebrae']['tip_error_mm'], 2)} mm "
            f"from the `vertebrae` model and {_g(wm['models']['constant_curvature']['tip_error_mm'], 3)} mm from the single "
            f"arc. Out of the tendon planes ({oop['args'].split()[1]} N, no gravity) it is "
            f"{_g(oop['models']['vertebrae']['tip_error_mm'], 2)} mm from the `vertebrae` model (`cauto-opt twin statics ... --json`, "
            f"`models`).")  # fmt: skip

        def bend(ms: list[Mapping[str, Any]]) -> str:
            b = [x for x in ms if "bending" in x["kind"]][:2]
            tor = next((x for x in ms if "torsion" in x["kind"]), None)
            text = " / ".join(_g(x["frequency_Hz"], 3) for x in b) + f" Hz ({', '.join(x['kind'] for x in b)}) at " + \
                " / ".join(_pct(x["damping_ratio"], 2) for x in b) + " damping, " + \
                " / ".join(str(x["nodes"]) for x in b) + " sign changes of the joint bending along the chain"
            return text + (f", torsion {_g(tor['frequency_Hz'], 2)} Hz" if tor else "")

        bullets.append(f"Modes (`cauto-opt twin modes`): with slack tendons the first bending modes are "
                       f"{bend(ts['modes_slack']['modes'])}; servo-held straight at {_g(ts['modes_servo_held']['tensions_N'][0], 3)} N "
                       f"per tendon (the default) {bend(ts['modes_servo_held']['modes'])}. " + _provenance(ts))  # fmt: skip
    except _Missing as miss:
        bullets.append(f"*Twin statics and modes not measured yet: `{miss.command}`.*")
    main = _entry(m, "main_job")
    tw = main.get("twin")
    if tw:
        s, pr = tw["summary"], tw["plan_replay"]
        text = (f"Replay of `{tw['command']}` (the main job's report; {_g(s['command_duration_s'])} s of commands, pretension "
                f"{_g(tw['pretension_N'], 4)} N): {_twin_replay_text(s, pr)}.")  # fmt: skip
        if tw.get("unshaped"):
            u = tw["unshaped"]
            text += f" Unshaped at the same pretension (`{u['command']}`): {_twin_replay_text(u['summary'], u['plan_replay'])}."
        bullets.append(text)
        em = tw.get("error_maps")
        if em:
            sm, g = em["summary"], em["grid"]
            rows = []
            for p in sm["payloads"]:
                for model, v in p["models"].items():
                    if v:
                        rows.append(f"{model} at {p['payload_kg']:g} kg: {_g(v['tip_error_max_mm'], 2)} mm max "
                                    f"(RMS {_g(v['tip_error_rms_mm'], 2)} mm), {_g(v['orientation_error_max_deg'], 2)}°")  # fmt: skip
            bullets.append(f"Error maps (`twin errors` default grid: θ every {g['theta_step_deg']:g}° up to the bending limit, φ every "
                           f"{g['phi_step_deg']:g}°, payloads {', '.join(f'{p:g}' for p in g['payloads_kg'])} kg): "
                           f"{sm['held_points']} of {sm['points']} points are held; tip and orientation error against the "
                           f"twin: " + "; ".join(rows) + ".")  # fmt: skip
    bullets.append(_provenance(main, "Replay and error maps: the main job's. "))
    try:
        res = _bench_results(m)
        b = [f"`{k}` {_g(r['ours_us'])} µs per simulated 1 ms step ({_g(r['speedup'])}× {'real time' if 'realtime' in k or 'experiment' in k else 'the baseline'})"
             for k, r in res.items() if k.startswith("twin_")]  # fmt: skip
        if b:
            bullets.append("Speed (bench, N = 8): " + "; ".join(b) + ". " + _bench_provenance(m))
    except _Missing:
        pass
    return "\n".join(f"* {b}" for b in bullets) + "\n"


# ------------------------------------------------------------------------------------ models


def r_preset_stands_up(m: Measured) -> str:
    e = _entry(m, "models")
    v = e["slack_upright_relative_stiffness"]["values"]
    return (f"The upright torso with slack tendons keeps a relative stiffness of {_f(v['constant_curvature'], 2)} (constant "
            f"curvature) and {_f(v['vertebrae:8'], 2)} (8 vertebrae), disks' weight included (`{e['slack_upright_relative_stiffness']['command']}`, "
            f"`relative_stiffness`: the smallest generalised eigenvalue of the equilibrium's stiffness against the bare "
            f"backbone's; a test requires ≥ 0.5).\n{_provenance(e)}\n")  # fmt: skip


def _rel(a: float, b: float) -> str:
    return _pct(abs(a - b) / abs(b), 2) if b else "-"


def r_backbone_models(m: Measured) -> str:
    e = _entry(m, "models")
    main = _entry(m, "main_job")
    ch, arc = e["chain_study"], main["study"]
    cb, ab = ch["study"]["baseline"]["metrics"], arc["baseline"]["metrics"]
    comp = []
    for k in ("tension_limit_needed_N", "peak_tension_N", "wrench_theta_all_directions_rad", "workspace_area_m2"):
        if cb.get(k) is not None and ab.get(k) is not None:
            word = "more" if cb[k] > ab[k] else "less"
            comp.append(f"{_metric_text(k, cb[k])} against {_value_text(k, ab[k])} on the arc ({_rel(cb[k], ab[k])} {word})")
    diffs = e["tendon_moments_only"]["differences"]
    ns = sorted(int(k) for k in diffs)
    d = [diffs[str(n)]["distance_mm"] for n in ns]
    slope = (math.log(d[-1]) - math.log(d[0])) / (math.log(ns[-1]) - math.log(ns[0])) if len(d) > 1 and min(d) > 0 else float("nan")
    wm = e["with_mass"]
    jb = wm["chain_joint_bending_deg"]
    return (f"On the 8-disk chain (`{ch['command']}`) the main job's {ch['study']['n_evaluations']} designs took "
            f"{_duration(ch['study']['evaluation_cpu_s_total'])} of evaluations against {_duration(arc['evaluation_cpu_s_total'])} on "
            f"the arc; for the prototype under the study's loads the chain's baseline has " + "; ".join(comp) + ".\n\n"
            f"Under tendon moments alone (5, 0.5, 0.5, 0.5 N, no gravity) the chain's tip differs from the arc's by "
            f"{_list(d, 2, ', ')} mm at N = {', '.join(map(str, ns))} (slope {_g(slope, 2)} in log–log). With the carried mass "
            f"and disk weights and tensions (3, 0.5, 1.5, 0.5 N) the 8-disk chain's tip is {_g(wm['difference']['distance_mm'], 3)} mm "
            f"from the arc's and {_g(wm['difference']['orientation_deg'], 2)}° apart in orientation; its joints bend "
            f"{_g(jb[0], 3)}° at the base and {_g(jb[-1], 3)}° at the top (`{wm['command']}`).\n{_provenance(e)}\n")  # fmt: skip


# ------------------------------------------------------------------------------------ firmware, start-up, bench


def r_firmware(m: Measured) -> str:
    e = _entry(m, "firmware")
    if "skipped" in e:
        return f"*Firmware size not measured: {e['skipped']}.*\n"
    b = e["build"]
    return (f"The firmware (`{e['command']}`, protocol of `cauto_opt/drive/protocol.py`): flash {b['flash_bytes']} bytes "
            f"({_pct(b['flash_fraction_with_bootloader'], 3)} of what the Uno bootloader leaves), static RAM {b['ram_bytes']} "
            f"bytes ({_pct(b['ram_fraction'], 3)} of 2048).\n{_provenance(e)}\n")  # fmt: skip


def r_startup(m: Measured) -> str:
    e = _entry(m, "startup")
    parts = ", ".join(f"`cauto-opt {k}` {_g(v, 2)} s" for k, v in e["median_wall_s"].items())
    return (f"Start-up (whole process, median of {e['runs']} runs, bytecode and compile caches warm): {parts} wall (heavy "
            f"packages — cvxpy, clarabel, mujoco, matplotlib, importlib.metadata — are imported where they are used).\n"
            f"{_provenance(e)}\n")  # fmt: skip


#: What one item of a benchmark is, by name prefix.
_ITEMS = (("model_vertebrae_fk", "configuration"), ("model_fk", "configuration"), ("model_", "equilibrium"), ("ik_", "target"),
          ("trajectory_", "control cycle"), ("twin_", "simulated 1 ms step"), ("feas_", "pose"), ("study_optuna", "search to the grid's optimum"), ("study_", "design"))  # fmt: skip


def _item(name: str) -> str:
    return next((what for prefix, what in _ITEMS if name.startswith(prefix)), "item")


def r_performance(m: Measured) -> str:
    res = _bench_results(m)
    meta = m.bench.get("meta", {})
    lines = ["| benchmark | one item | items n | ours [µs per item] | baseline [µs per item] | speed-up [×] | ours, all n items [s] | agree |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in res.items():
        lines.append(f"| `{name}` | {_item(name)} | {r['n']:,} | {_g(r['ours_us'], 4)} | {_g(r['baseline_us'], 4)} | "
                     f"{_g(r['speedup'], 3)} | {_g(r['ours_us'] * r['n'] / 1e6, 3)} | {r['agree']} |")  # fmt: skip
    details = "\n".join(f"* `{name}`: {r['baseline']}" for name, r in res.items())
    quick = " (`--quick` sizes)" if m.bench.get("quick") else ""
    return (f"One run of the whole bench{quick}, {_duration(meta.get('wall_s', math.nan))} wall.\n{_bench_provenance(m)}\n\n"
            + "\n".join(lines) + "\n\n<details><summary>What each baseline is, and the bench's own notes</summary>\n\n"
            + details + "\n\n</details>\n")  # fmt: skip


#: Speed targets the project set itself, checked against the bench: (entry, what, quantity(result) in unit, limit, unit, sense).
TARGETS: tuple[tuple[str, str, Callable[[Mapping[str, Any]], float], float, str, str], ...] = (
    ("feas_map_exact", "5,000 poses of the exact map per load case", lambda r: r["ours_us"] * 5000 / 1e6, 2.0, "s", "max"),
    ("study_1000_designs_x_3000_poses", "1,001 designs × 3,000 poses, exact verdicts, wall",
     lambda r: r["ours_us"] * r["n"] / 1e6, 60.0, "s", "max"),
    ("twin_replay_realtime", "twin replay of a short move (N = 8), real-time factor", lambda r: r["speedup"], 20.0, "×", "min"),
    ("twin_replay_experiment", "twin replay of the experiment path, real-time factor", lambda r: r["speedup"], 20.0, "×", "min"),
)  # fmt: skip


def r_targets(m: Measured) -> str:
    res = _bench_results(m)
    items = []
    for name, what, qty, limit, unit, sense in TARGETS:
        r = res.get(name)
        if r is None:
            items.append(f"{what}: target {'≤' if sense == 'max' else '≥'} {limit:g} {unit}; not in this bench run")
            continue
        v = qty(r)
        met = v <= limit if sense == "max" else v >= limit
        items.append(f"{what} (`{name}`): {_g(v)} {unit} against the target {'≤' if sense == 'max' else '≥'} {limit:g} "
                     f"{unit}: {'met' if met else 'NOT met'}")  # fmt: skip
    return "Speed targets, in this bench run:\n\n" + "\n".join(f"* {i}" for i in items) + "\n"


#: Every generated block of README.md, by name.
RENDERERS: dict[str, Callable[[Measured], str]] = {
    "main_job_figures": r_main_job_figures,
    "design_studies": r_design_studies,
    "twin_sway": r_twin_sway,
    "wrench_approximation": r_wrench_approximation,
    "wrench_speed": r_wrench_speed,
    "trajectory_alpha": r_trajectory_alpha,
    "experiment_loop": r_experiment_loop,
    "twin_measured": r_twin_measured,
    "firmware": r_firmware,
    "shaper": r_shaper,
    "stream_cycle": r_stream_cycle,
    "shaped_table": r_shaped_table,
    "pretension_cost": r_pretension_cost,
    "preset_stands_up": r_preset_stands_up,
    "backbone_models": r_backbone_models,
    "performance": r_performance,
    "targets": r_targets,
    "startup": r_startup,
}


def render_block(name: str, measured: Measured) -> str:
    """The text of block ``name`` (ends with a newline)."""
    if name not in RENDERERS:
        raise InputError("generated block", name, "one of " + ", ".join(RENDERERS))
    try:
        text = RENDERERS[name](measured)
    except _Missing as miss:
        text = f"*Not measured yet: `{miss.command}`.*\n"
    return text if text.endswith("\n") else text + "\n"


def _indented(text: str, indent: str) -> str:
    return "".join(indent + line if line.strip() else line for line in text.splitlines(keepends=True))


def render_readme(text: str, measured: Measured) -> str:
    """``text`` with every generated block rendered from ``measured`` (indented as its markers)."""
    def sub(mt: re.Match[str]) -> str:
        ind, name = mt[1], mt[2]
        return f"{ind}<!-- begin generated: {name} -->\n{_indented(render_block(name, measured), ind)}{ind}<!-- end generated -->"

    return BLOCK.sub(sub, text)


def dated_prose(text: str) -> list[str]:
    """Lines outside the generated blocks that look like a typed-in measurement (see :data:`DATED_PROSE`)."""
    outside = BLOCK.sub("", text)
    return [line for line in outside.splitlines() if any(p.search(line) for p in DATED_PROSE)]


def readme_problems(text: str, measured: Measured) -> list[str]:
    """What is wrong with a README: blocks that differ from their rendering, dated prose outside them."""
    problems = []
    for mt in BLOCK.finditer(text):
        if mt[3] != _indented(render_block(mt[2], measured), mt[1]):
            problems.append(f"generated block {mt[2]!r} differs from its rendering (run: cauto-opt docs render)")
    problems += [f"measurement outside the generated blocks: {line.strip()[:100]}" for line in dated_prose(text)]
    opened = text.count("<!-- begin generated:")
    if opened != len(BLOCK.findall(text)):
        problems.append("a '<!-- begin generated: NAME -->' marker without its '<!-- end generated -->'")
    return problems
