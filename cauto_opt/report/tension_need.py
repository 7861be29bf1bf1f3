"""Report section: the tension limit needed to hold the whole geometric workspace, design by design.

``tension_limit_needed_N`` (:mod:`cauto_opt.study.wrench_metrics`) is the smallest tension limit
F_max with which every pose of the geometric workspace is holdable under every load case; it is not
a tension the tendons reach in any motion. Where it exceeds the design's own ``tension_max_N`` the
design cannot hold the whole workspace: the value is flagged wherever it is shown
(:func:`tension_limit_flag`).

The section lists every evaluated design (the baseline first, then the study's task order, at most
:data:`MAX_ROWS`): its variable values, the need, the design's limit and the flag, and the pose that
sets the need, with whether the tendons must pull the torso into the bend there or hold it back
(the sign of the required bending moment along the bend). When the study varies one numeric design
key and the need is not monotone in it, a paragraph says where it turns and why, from those signs.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import Any

from cauto_opt.report.labels import key_heading, key_label, metric_heading, values_text
from cauto_opt.study.evaluate import Evaluation, Status, TaskKind
from cauto_opt.study.methods import StudyResults
from cauto_opt.study.metrics import Metric, limiting_pose
from cauto_opt.study.schema import Study

__all__ = ["MAX_ROWS", "design_tension_limit", "tension_limit_flag", "tension_need_html", "tension_need_rows"]

#: Most designs listed in the section.
MAX_ROWS = 60
#: Below this bending angle [rad] a limiting pose counts as straight (no bend direction).
_STRAIGHT_RAD = 1e-9
_METRIC = Metric.TENSION_LIMIT_NEEDED


def _e(x: Any) -> str:
    return html.escape(str(x))


def design_tension_limit(study: Study | None, ev: Evaluation) -> float | None:
    """The design's own ``tension_max_N``: stored with its limiting pose, else its variable value or
    the study's base design (None when neither is known)."""
    pose = limiting_pose(ev.result.profiles)
    if pose is not None:
        return pose["tension_max_N"]
    if "tension_max_N" in ev.values:
        return float(ev.values["tension_max_N"])
    return None if study is None else float(study.base.tension_max_N)


def tension_limit_flag(ev: Evaluation | None, metric: Metric, study: Study | None = None) -> str | None:
    """``"exceeds the 50 N limit"`` where ``ev``'s tension limit needed (or the servo torque needed)
    is above the design's ``tension_max_N`` (times the spool radius): the design cannot hold its
    whole workspace. None otherwise, or when the limit is unknown.

    The bisection that computes the need only grows past the design's limit if some pose cannot be
    held with it, so ``need > limit`` is the exact test.
    """
    if ev is None or metric not in (Metric.TENSION_LIMIT_NEEDED, Metric.SERVO_TORQUE_NEEDED):
        return None
    need = ev.result.metrics.get(Metric.TENSION_LIMIT_NEEDED.value)
    limit = design_tension_limit(study, ev)
    if need is None or limit is None or not float(need) > limit:
        return None
    if metric is Metric.SERVO_TORQUE_NEEDED:
        return f"the tension limit needed exceeds the {limit:g} N limit"
    return f"exceeds the {limit:g} N limit"


def _pose_cells(study: Study, ev: Evaluation) -> list[str]:
    pose = limiting_pose(ev.result.profiles)
    if pose is None:
        return ["-", "-", "-"]
    lc = pose["load_case"]
    case = study.load_cases[lc].name if 0 <= lc < len(study.load_cases) else f"load case {lc + 1}"
    theta, phi, m = math.degrees(pose["theta_rad"]), math.degrees(pose["phi_rad"]), pose["moment_along_bend_Nm"]
    if pose["theta_rad"] < _STRAIGHT_RAD:
        return ["θ 0° (straight)", case, f"{m:+.3g} N m (no bend direction at the straight pose)"]
    what = "pull into the bend" if m > 0.0 else "hold back"
    return [f"θ {theta:.3g}°, φ {phi:.3g}°", case, f"{what} ({m:+.3g} N m)"]


def _listed(res: StudyResults) -> list[Evaluation]:
    evs = [e for e in res.evaluations if e.result.status is Status.OK and _METRIC.value in e.result.metrics]
    return sorted(evs, key=lambda e: (e.task.kind is not TaskKind.BASELINE, e.task.index))


def tension_need_rows(study: Study, res: StudyResults) -> list[list[Any]]:
    """The section's table rows (see the module docstring): design, need [N], limit [N], flag, limiting
    pose, load case, what the tendons do there."""
    rows = []
    for e in _listed(res)[:MAX_ROWS]:
        need = float(e.result.metrics[_METRIC.value])
        limit = design_tension_limit(study, e)
        flag = tension_limit_flag(e, _METRIC, study)
        name = ("baseline: " if e.task.kind is TaskKind.BASELINE else "") + (values_text(e.values) or e.task.key)
        rows.append([name, f"{need:.4g}", "-" if limit is None else f"{limit:g}",
                     flag or "holds the whole workspace", *_pose_cells(study, e)])  # fmt: skip
    return rows


def _monotone_text(study: Study, res: StudyResults) -> str:
    """Where the need turns along the one numeric variable, and why (empty if it does not turn)."""
    if len(study.variables) != 1:
        return ""
    key = study.variables[0].field
    evs = [e for e in _listed(res) if e.task.kind is not TaskKind.BASELINE and key in e.values]
    if any(isinstance(e.values[key], (bool, str)) for e in evs):
        return ""
    pts = sorted(((float(e.values[key]), float(e.result.metrics[_METRIC.value]), limiting_pose(e.result.profiles)) for e in evs),
                 key=lambda p: p[0])  # fmt: skip
    if len(pts) < 3:
        return ""
    i_min = min(range(len(pts)), key=lambda i: pts[i][1])
    falls = any(pts[i + 1][1] < pts[i][1] for i in range(len(pts) - 1))
    rises = any(pts[i + 1][1] > pts[i][1] for i in range(len(pts) - 1))
    if not (falls and rises):
        return ""
    name, unit = key_label(key)
    u = f" {unit}" if unit else ""
    x0, xm, x1 = pts[0], pts[i_min], pts[-1]
    text = (f"The tension limit needed is not monotone in the {name}: {x0[1]:.4g} N at {x0[0]:g}{u}, "
            f"{xm[1]:.4g} N at {xm[0]:g}{u} (the least), {x1[1]:.4g} N at {x1[0]:g}{u}.")  # fmt: skip
    signs = [None if p[2] is None else p[2]["moment_along_bend_Nm"] > 0.0 for p in pts]
    before, after = signs[:i_min], signs[i_min + 1 :]  # the least itself may sit on either side of the turn
    if before and after and all(s is True for s in before) and all(s is False for s in after):
        text += (" Up to the least need, at the pose that sets it the tendons pull the torso into the bend against the "
                 "backbone's elastic moment, and the weight, leaning with the torso, helps them: more mass needs less. "
                 "Beyond it the weight overcomes the elasticity and the tendons on the other side must hold the torso "
                 "back: more mass needs more.")  # fmt: skip
        first, last = pts[0][2], pts[-1][2]
        if first is not None and last is not None and (first["theta_rad"], first["phi_rad"]) != (last["theta_rad"], last["phi_rad"]):
            text += (f" The pose that sets it moves from θ {math.degrees(first['theta_rad']):.3g}°, φ {math.degrees(first['phi_rad']):.3g}° "
                     f"to θ {math.degrees(last['theta_rad']):.3g}°, φ {math.degrees(last['phi_rad']):.3g}°.")  # fmt: skip
    else:
        text += " The pose that sets it changes along the sweep (see the last columns)."
    return text


def tension_need_html(study: Study, res: StudyResults) -> str:
    """The section (empty when no evaluated design has ``tension_limit_needed_N``)."""
    evs = _listed(res)
    if not evs:
        return ""
    over = [e for e in evs if tension_limit_flag(e, _METRIC, study)]
    parts = ["<h2>Tension limit needed to hold the whole workspace</h2>",
             '<p class="note">The smallest tension limit F_max with which every pose of the geometric workspace is '
             "holdable under every load case (with the design's F_min; the tendon-length limits are not part of it): the "
             "tension the servos must be able to hold, not a tension reached in a motion. Above the design's own limit "
             "the design cannot hold its whole workspace. At the pose that sets it the tendons supply the bending moment "
             "m: the backbone's elastic restoring moment less the moment of the weights and of any external wrench. "
             "“Pull into the bend” (m along the bend &gt; 0): the tendons on the bend side pull the torso against its "
             "elasticity. “Hold back” (&lt; 0): the weight overcomes the elasticity and the tendons on the other side "
             "hold the torso back.</p>"]  # fmt: skip
    if over:
        parts.append(f"<p><strong>{len(over)} of {len(evs)} designs need more than their tension limit</strong> "
                     "(flagged below): part of their geometric workspace cannot be held.</p>")  # fmt: skip
    turn = _monotone_text(study, res)
    if turn:
        parts.append(f"<p>{_e(turn)}</p>")
    header = ["design", metric_heading(_METRIC), f"design's {key_heading('tension_max_N')}", "against the limit",
              "pose that sets it", "load case", "tendons there (m along the bend)"]  # fmt: skip
    rows = tension_need_rows(study, res)
    parts.append(_table(header, rows))
    if len(evs) > MAX_ROWS:
        parts.append(f'<p class="note">First {MAX_ROWS} of {len(evs)} designs shown; every one is in tables/designs.csv.</p>')
    return "\n".join(parts)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    th = "".join(f'<th class="l">{_e(h)}</th>' if i in (0, 4, 5, 6) else f"<th>{_e(h)}</th>" for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td class="l">{_e(c)}</td>' if i in (0, 3, 4, 5, 6) else f"<td>{_e(c)}</td>"
                                    for i, c in enumerate(r)) + "</tr>" for r in rows)  # fmt: skip
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"
