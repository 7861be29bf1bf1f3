"""Uncertain design parameters: the worst case over a box, and where the optimum goes within it.

A study's ``[uncertainty]`` table (:class:`~cauto_opt.study.schema.Uncertainty`) names a box of
uncertain scalar design parameters around the base design's values, e.g. the backbone's axial and
bending stiffness +-20 %. Three things are made of it:

Worst case (``robust = "worst_case"``)
    Each design of the method (and the baseline) is evaluated at the nominal and at every one of
    the ``2^k`` corners of the box (:func:`worst_case_result`); its stored metrics keep the nominal
    values under the metrics' own names and add, for every metric an objective or constraint names,
    the smallest and largest value over those points (``box_min:METRIC``, ``box_max:METRIC``) and
    the value at each point as the profile ``box_points:METRIC`` (nominal first, then the corners in
    :meth:`~cauto_opt.study.schema.Uncertainty.corners` order). The method ranks by the worst of
    them (:func:`~cauto_opt.study.methods.objective_value`, :func:`~cauto_opt.study.methods.violation`).
    The corners are the exact worst case of a metric that is monotone in each parameter over the
    box, and an approximation otherwise (a worst case inside the box is missed).

Sensitivity (``sensitivity = true``, the default)
    Every design is also evaluated with each parameter alone at its low and at its high value
    (perturbed tasks of :func:`~cauto_opt.study.methods.tasks_for`); :func:`sensitivity_table`
    re-runs the method's selection (the nominal one: feasible by every constraint, best first
    objective, ties by the next) on each of those sets, from the stored evaluations alone.

Box of the chosen designs and the binding limits at the optimum
    :func:`uncertainty_artifact` evaluates the best design, the baseline and (with the worst case)
    the nominal optimum at every corner, and analyses the best design's border pose where its
    wrench-feasible bending angle is smallest: the tendon-length window of the backbone compression
    there, the compression and axial load of the equilibrium and the limits that bind, so a
    knife-edge optimum (both stroke limits binding at once) is visible.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cauto_opt.study.artifacts import (
    BorderCase,
    BorderLimits,
    BoxPoint,
    DesignBox,
    UncertainParameter,
    UncertaintyBox,
    from_json,
    to_json,
)
from cauto_opt.study.evaluate import DesignResult, Evaluation, Status, TaskKind, evaluate_design
from cauto_opt.study.methods import StudyResults, analyse, objective_value, scores, violation
from cauto_opt.study.schema import Study, box_max_key, box_min_key

__all__ = [
    "BOX_POINTS_PREFIX",
    "UNCERTAINTY_ARTIFACT",
    "border_limits",
    "box_point_labels",
    "sensitivity_table",
    "uncertainty_artifact",
    "worst_case_result",
    "worst_case_view",
]

#: Profile-name prefix of a metric's values at the nominal and every corner (worst-case studies).
BOX_POINTS_PREFIX = "box_points:"
#: Artifact name of :func:`uncertainty_artifact`.
UNCERTAINTY_ARTIFACT = UncertaintyBox.NAME


def box_point_labels(study: Study) -> list[str]:
    """``"nominal"``, then each corner as ``"field low, field high, ..."`` (corner order)."""
    u = study.uncertainty
    if u is None:
        return []
    out = ["nominal"]
    for j in range(1 << len(u.parameters)):
        out.append(", ".join(f"{p.field} {'high' if (j >> i) & 1 else 'low'}" for i, p in enumerate(u.parameters)))
    return out


def worst_case_result(study: Study, values: Mapping[str, Any], nominal: DesignResult) -> DesignResult:
    """``nominal`` (the design ``values`` at the nominal parameters) with its worst case over the box.

    The design is evaluated at every corner; a corner where the design is invalid or an analysis
    fails makes the design so (its worst case does not exist), with the corner named.
    """
    u = study.uncertainty
    if u is None or nominal.status is not Status.OK:
        return nominal
    labels = box_point_labels(study)
    points = [dict(nominal.metrics)]
    for j, corner in enumerate(u.corners(study.base)):
        r = evaluate_design(study, {**dict(values), **corner})
        if r.status is not Status.OK:
            return DesignResult(r.status, nominal.metrics, nominal.profiles,
                                f"at uncertainty corner {j + 1} ({labels[j + 1]}): {r.message}")  # fmt: skip
        points.append(dict(r.metrics))
    metrics = dict(nominal.metrics)
    profiles = dict(nominal.profiles)
    for m in study.metrics_needed:
        vals = [float(p[m.value]) for p in points]
        metrics[box_min_key(m)] = min(vals)
        metrics[box_max_key(m)] = max(vals)
        profiles[BOX_POINTS_PREFIX + m.value] = vals
    return DesignResult(Status.OK, metrics, profiles, nominal.message)


def worst_case_view(study: Study, res: StudyResults) -> StudyResults:
    """``res`` with each objective's metric replaced by the worst case the study ranks by (for
    figures that plot objectives by name); ``res`` itself for a study without the worst case."""
    if not study.worst_case:
        return res

    def view(ev: Evaluation | None) -> Evaluation | None:
        if ev is None:
            return None
        metrics = dict(ev.result.metrics)
        for o in study.objectives:
            v = objective_value(study, ev, o)
            if math.isnan(v):
                metrics.pop(o.metric.value, None)
            else:
                metrics[o.metric.value] = v
        r = ev.result
        return Evaluation(ev.task, ev.values, DesignResult(r.status, metrics, r.profiles, r.message), ev.elapsed_s, ev.worker)

    evs = {e.task.key: view(e) for e in res.evaluations}

    def same(ev: Evaluation | None) -> Evaluation | None:
        return None if ev is None else evs[ev.task.key]

    return StudyResults(tuple(evs.values()), same(res.baseline), res.feasible, res.violations, same(res.best),  # type: ignore[arg-type]
                        tuple(same(e) for e in res.pareto), res.perturbed)  # type: ignore[misc]  # fmt: skip


def _variables_of(study: Study, values: Mapping[str, Any]) -> tuple[Any, ...]:
    return tuple(values.get(v.field) for v in study.variables)


def _objectives(study: Study, ev: Evaluation | None) -> dict[str, float | None]:
    if ev is None:
        return {}
    out: dict[str, float | None] = {}
    for o in study.objectives:
        v = objective_value(study, ev, o, worst_case=False)
        out[o.metric.value] = None if math.isnan(v) else v
    return out


def _design_at(study: Study, ev: Evaluation | None) -> dict[str, Any] | None:
    """A design's nominal objectives and feasibility in one scenario (None where not evaluated)."""
    if ev is None:
        return None
    viol = violation(study, ev, worst_case=False)
    return {"key": ev.task.key, "values": {v.field: ev.values.get(v.field) for v in study.variables},
            "status": ev.result.status.value, "feasible": viol == 0.0, "violation": viol if math.isfinite(viol) else None,
            "objectives": _objectives(study, ev), "message": ev.result.message}  # fmt: skip


def _select(study: Study, evs: Sequence[Evaluation], sample_designs: set[tuple[Any, ...]]) -> Evaluation | None:
    """The method's (nominal) selection among ``evs`` whose designs are samples, in task order."""
    cands = [e for e in sorted(evs, key=lambda e: e.task.index)
             if _variables_of(study, e.values) in sample_designs and violation(study, e, worst_case=False) == 0.0]  # fmt: skip
    return max(cands, key=lambda e: scores(study, e, worst_case=False), default=None)


def sensitivity_table(study: Study, res: StudyResults) -> list[dict[str, Any]]:
    """Where the method's optimum goes with each uncertain parameter at its low and high value.

    One row for the nominal parameters, then one per parameter and side: the parameter and its
    value, the optimum of the method's selection in that scenario (``optimum``: its key, variable
    values, nominal objectives), and the study's best design, the baseline and (with the worst case)
    the nominal optimum in the same scenario (objectives and feasibility). Computed from the stored
    evaluations only; empty for a study without a box or its sensitivity tasks.
    """
    u = study.uncertainty
    if u is None or not u.sensitivity:
        return []
    samples = {_variables_of(study, e.values) for e in res.evaluations if e.task.kind is TaskKind.SAMPLE}
    nominal = analyse(study, res.evaluations, worst_case=False)
    roles = {"best": res.best, "baseline": res.baseline}
    if study.worst_case:
        roles["nominal_optimum"] = nominal.best
    rows = [{"parameter": None, "side": "nominal", "value": None, "optimum": _design_at(study, nominal.best),
             **{r: _design_at(study, ev) for r, ev in roles.items()}}]  # fmt: skip
    for i, side, x in u.one_at_a_time(study.base):
        fld = u.parameters[i].field
        evs = [e for e in res.perturbed if fld in e.values and e.values[fld] == x]
        by_design = {_variables_of(study, e.values): e for e in evs}
        row: dict[str, Any] = {"parameter": fld, "side": side, "value": x,
                               "optimum": _design_at(study, _select(study, evs, samples))}  # fmt: skip
        for r, ev in roles.items():
            row[r] = None if ev is None else _design_at(study, by_design.get(_variables_of(study, ev.values)))
        rows.append(row)
    return rows


def border_limits(study: Study, ev: Evaluation) -> dict[str, Any] | None:
    """What binds where a design's wrench-feasible bending angle is smallest (None without it).

    At the direction of the smallest stored wrench-feasible angle and that angle (the border pose),
    per load case: the equilibrium's backbone compression ``dl`` and torsion, its axial load
    ``-k_c dl``, the sum of the tensions, the tension margin and the limits that set it; and the
    window of compressions ``dl`` that keeps every tendon within its length limits at that pose
    (from the model's tendon lengths at two compressions: exact for lengths linear in ``dl``, as in
    the single-arc model). A window of zero width is a knife edge: both stroke limits bind at once,
    and the pose is held only at exactly that compression.
    """
    p = ev.result.profiles
    if ev.result.status is not Status.OK or "wrench_theta_rad" not in p or not study.load_cases:
        return None
    from cauto_opt.analysis.workspace import uniform_forward_kinematics
    from cauto_opt.analysis.wrench import wrench_feasibility
    from cauto_opt.study.wrench_metrics import wrench_load_case

    theta = np.asarray(p["wrench_theta_rad"], float)
    phi = np.asarray(p.get("wrench_phi_rad", []), float)
    n = min(theta.size, phi.size)
    if n == 0:
        return None
    k = int(np.argmin(theta[:n]))
    th, ph = float(theta[k]), float(phi[k])
    design = study.base.replace(**dict(ev.values))
    cases = []
    for lc in study.load_cases:
        r = wrench_feasibility(design, th, ph, wrench_load_case(lc))
        dl, dphi = float(r.bending_coordinates[2]), float(r.bending_coordinates[3])
        l0 = uniform_forward_kinematics(design, np.array([th, ph, 0.0, dphi]))[1]
        step = 1e-3
        slope = (uniform_forward_kinematics(design, np.array([th, ph, -step, dphi]))[1] - l0) / -step
        lo, hi = -math.inf, math.inf
        for li, si in zip(l0, slope, strict=True):
            a, b = (design.tendon_length_min_m - li) / si, (design.tendon_length_max_m - li) / si
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        cases.append(BorderCase(
            load_case=lc.name, feasible=r.feasible, tension_margin_N=r.tension_margin_N,
            binding=tuple(r.binding), active=tuple(r.active), dl_mm=1e3 * dl, dphi_deg=math.degrees(dphi),
            axial_load_N=-design.axial_stiffness_N_per_m * dl, tension_sum_N=float(np.nansum(r.tensions_N)),
            tensions_N=tuple(r.tensions_N), tendon_lengths_mm=tuple(1e3 * x for x in r.tendon_lengths_m),
            dl_window_mm=(1e3 * lo, 1e3 * hi), dl_window_width_mm=1e3 * (hi - lo),
        ))  # fmt: skip
    worst = min(cases, key=lambda c: c.tension_margin_N)
    stops = p.get("wrench_binding")
    return to_json(BorderLimits(
        key=ev.task.key, values={v.field: ev.values.get(v.field) for v in study.variables},
        theta_deg=math.degrees(th), phi_deg=math.degrees(ph),
        bending_limit_deg=float(design.bending_angle_max_deg),
        binding_beyond=str(stops[k]) if stops is not None and k < len(stops) else None,
        tendon_length_limits_mm=(1e3 * design.tendon_length_min_m, 1e3 * design.tendon_length_max_m),
        backbone_length_mm=1e3 * design.backbone_length_m,
        axial_stiffness_N_per_m=design.axial_stiffness_N_per_m,
        load_cases=tuple(cases), worst_load_case=worst.load_case,
    ))  # fmt: skip


def _box_of(study: Study, ev: Evaluation) -> DesignBox:
    """The design ``ev`` at the nominal (stored) and at every corner of the box (evaluated here)."""
    needed = [m.value for m in study.metrics_needed]
    points = [BoxPoint(label="nominal", status=ev.result.status.value, message=ev.result.message,
                       metrics={m: ev.result.metrics.get(m) for m in needed})]  # fmt: skip
    labels = box_point_labels(study)
    for j, corner in enumerate(study.uncertainty.corners(study.base)):  # type: ignore[union-attr]
        r = evaluate_design(study, {**dict(ev.values), **corner})
        points.append(BoxPoint(label=labels[j + 1], parameters=corner, status=r.status.value, message=r.message,
                               metrics={m: r.metrics.get(m) for m in needed}))  # fmt: skip
    return DesignBox(key=ev.task.key, values={v.field: ev.values.get(v.field) for v in study.variables}, points=tuple(points))


def uncertainty_artifact(study: Study, res: StudyResults, have: Mapping[str, Any]) -> dict[str, Any]:
    """The box of the best design, the baseline and (worst case) the nominal optimum, and the
    binding limits at the best design's border (:func:`border_limits`), as the artifact
    :data:`UNCERTAINTY_ARTIFACT`; empty when the stored one is of the same designs or the study
    has no box."""
    if study.uncertainty is None:
        return {}
    roles = {"best": res.best, "baseline": res.baseline}
    if study.worst_case:
        roles["nominal_optimum"] = analyse(study, res.evaluations, worst_case=False).best
    keys = {r: (None if ev is None else ev.task.key) for r, ev in roles.items()}
    stored = UncertaintyBox.stored(have)
    if stored is not None and stored.keys == keys:
        return {}
    boxes: dict[str, DesignBox] = {}
    for r, ev in roles.items():
        if ev is None or ev.result.status is not Status.OK:
            continue
        same = next((boxes[q] for q, e in roles.items() if q in boxes and e is not None and e.task.key == ev.task.key), None)
        boxes[r] = same if same is not None else _box_of(study, ev)
    u = study.uncertainty
    params = tuple(UncertainParameter(field=p.field, nominal=float(getattr(study.base, p.field)), low=p.bounds(study.base)[0],
                                      high=p.bounds(study.base)[1], relative=p.relative) for p in u.parameters)  # fmt: skip
    border = {r: border_limits(study, ev) for r, ev in (("best", res.best), ("baseline", res.baseline)) if ev is not None}
    art = UncertaintyBox(keys=keys, parameters=params, robust=u.robust.value, box=boxes,
                         border={r: from_json(BorderLimits, b) for r, b in border.items() if b is not None})  # fmt: skip
    return {UNCERTAINTY_ARTIFACT: art.to_json()}
