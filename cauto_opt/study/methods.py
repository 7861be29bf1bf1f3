"""The methods' task lists (what to compute) and the analysis of their results (which design is best).

Every method starts with the baseline design, so each report can compare against it:

- ``grid``: the Cartesian product of the variables' grids; best = best first objective among the
  designs that satisfy every constraint (ties broken by the next objectives).
- ``pareto``: the same samples; the result is the set of feasible designs that no other feasible
  design dominates in all objectives.
- ``gradient``: start points (the baseline plus a Halton sequence over the bounds); each task runs a
  CasADi NLP from its start (:mod:`cauto_opt.study.gradient`) and stores the local optimum.
- ``optuna``: the baseline here; the samples are the trials an Optuna sampler asks for while the
  study runs (:mod:`cauto_opt.study.optuna_method`), stored as samples like the grid's, so the
  best design and the Pareto front are chosen from them as for ``grid`` and ``pareto``.

A study with an ``[uncertainty]`` box ranks by the worst case over it with ``robust =
"worst_case"`` (:func:`objective_value`, :func:`violation`), and, with ``sensitivity`` (the
default), adds one *perturbed* task per design and single-parameter change (each uncertain
parameter at its low and at its high value), after the method's own tasks; they are kept apart
from the method's results (:attr:`StudyResults.perturbed`) and feed the report's sensitivity
section (:mod:`cauto_opt.study.uncertainty`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import qmc

from cauto_opt.study.evaluate import Evaluation, Status, Task, TaskKind
from cauto_opt.study.schema import Method, Sense, Study, box_max_key, box_min_key

__all__ = ["StudyResults", "analyse", "objective_value", "pareto_mask", "perturbed_tasks", "scores", "task_key", "tasks_for",
           "violation"]  # fmt: skip


def task_key(kind: TaskKind, inputs: dict[str, Any]) -> str:
    """Stable key of a task: hash of its kind and its inputs (numbers by ``repr`` of the float, text as is)."""
    text = json.dumps([kind.value, sorted((k, v if isinstance(v, str) else repr(float(v))) for k, v in inputs.items())])
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def _clip_to_bounds(study: Study, values: dict[str, float]) -> dict[str, float]:
    return {v.field: min(max(values[v.field], v.lower), v.upper) for v in study.variables}


def tasks_for(study: Study) -> list[Task]:
    """Every task of the study, baseline first, in a deterministic order (method optuna: the
    baseline and its perturbed tasks; the trials' tasks are made as the sampler asks for them)."""
    base = study.base_values()
    tasks = [Task(task_key(TaskKind.BASELINE, base), 0, TaskKind.BASELINE, base)]
    fields = [v.field for v in study.variables]
    if study.method in (Method.GRID, Method.PARETO):
        for combo in itertools.product(*(v.grid() for v in study.variables)):
            inputs = dict(zip(fields, combo, strict=True))
            tasks.append(Task(task_key(TaskKind.SAMPLE, inputs), len(tasks), TaskKind.SAMPLE, inputs))
    elif study.method is Method.GRADIENT:
        starts = [_clip_to_bounds(study, base)]
        n_more = study.gradient.starts - 1
        if n_more > 0:
            lo = np.array([v.lower for v in study.variables])
            hi = np.array([v.upper for v in study.variables])
            unit = qmc.Halton(d=len(fields), scramble=False).random(n_more + 1)[1:]  # skip the corner 0
            for row in lo + unit * (hi - lo):
                starts.append(dict(zip(fields, (float(x) for x in row), strict=True)))
        for s in starts:
            tasks.append(Task(task_key(TaskKind.START, s), len(tasks), TaskKind.START, s))
    return tasks + perturbed_tasks(study, tasks, len(tasks))


def perturbed_tasks(study: Study, main: Sequence[Task], first_index: int) -> list[Task]:
    """The perturbed tasks of the designs of ``main`` (each uncertain parameter alone at its low and
    its high value), numbered from ``first_index``; none without an uncertainty box or its sensitivity."""
    u = study.uncertainty
    out: list[Task] = []
    if u is None or not u.sensitivity:
        return out
    seen = {t.key for t in main}
    for i, _side, x in u.one_at_a_time(study.base):
        fld = u.parameters[i].field
        for t in main:  # the baseline and every sample (one task where the baseline is a sample too)
            inputs = {**t.inputs, fld: x}
            key = task_key(TaskKind.PERTURBED, inputs)
            if key not in seen:
                seen.add(key)
                out.append(Task(key, first_index + len(out), TaskKind.PERTURBED, inputs))
    return out


def pareto_mask(scores: np.ndarray) -> np.ndarray:
    """Which rows are not dominated (all objectives maximised).

    Parameters
    ----------
    scores : ndarray, shape (m, k)
        Objective scores to maximise.

    Returns
    -------
    mask : ndarray of bool, shape (m,)
        True for rows that no other row dominates (>= in every column, > in one).
    """
    scores = np.asarray(scores, dtype=float)
    m = scores.shape[0]
    mask = np.ones(m, dtype=bool)
    for i in range(m):
        ge = np.all(scores >= scores[i], axis=1)
        gt = np.any(scores > scores[i], axis=1)
        if np.any(ge & gt):
            mask[i] = False
    return mask


@dataclass(frozen=True)
class StudyResults:
    """What the stored evaluations say.

    Attributes
    ----------
    evaluations : tuple of Evaluation
        The stored evaluations of the method's tasks (baseline, samples, start points), in task order.
    baseline : Evaluation or None
    feasible : tuple of bool
        Per evaluation: status OK and every constraint satisfied.
    violations : tuple of float
        Per evaluation: largest constraint violation (0 when feasible, inf when not OK).
    best : Evaluation or None
        Best feasible design (first objective, ties by the next ones).
    pareto : tuple of Evaluation
        Non-dominated feasible designs (all objectives), best first objective first.
    perturbed : tuple of Evaluation
        The stored perturbed evaluations (an uncertain parameter at its low or high value), in task
        order; not candidates.
    """

    evaluations: tuple[Evaluation, ...]
    baseline: Evaluation | None
    feasible: tuple[bool, ...]
    violations: tuple[float, ...]
    best: Evaluation | None
    pareto: tuple[Evaluation, ...]
    perturbed: tuple[Evaluation, ...] = ()


def objective_value(study: Study, ev: Evaluation, objective: Any, worst_case: bool | None = None) -> float:
    """The value of ``objective`` that ranks ``ev`` (NaN when missing): the nominal metric, or with
    ``worst_case`` (default: the study's ``robust = "worst_case"``) its worst over the uncertainty
    box, the smallest value of a maximised objective and the largest of a minimised one."""
    wc = study.worst_case if worst_case is None else worst_case
    key = objective.metric.value
    if wc:
        key = box_min_key(objective.metric) if objective.sense is Sense.MAXIMIZE else box_max_key(objective.metric)
    return float(ev.result.metrics[key]) if key in ev.result.metrics else math.nan


def scores(study: Study, ev: Evaluation, worst_case: bool | None = None) -> tuple[float, ...]:
    """The objectives of an evaluation as values to maximise, in order (nominal, or their worst case
    as :func:`objective_value`); a missing metric ranks last."""
    out = []
    for o in study.objectives:
        v = objective_value(study, ev, o, worst_case)
        out.append(-math.inf if math.isnan(v) else o.score(v))
    return tuple(out)


def violation(study: Study, ev: Evaluation, worst_case: bool | None = None) -> float:
    """Largest constraint violation of ``ev`` (0 when feasible, inf when not OK or a metric is
    missing); with ``worst_case`` (default: the study's) the largest over the uncertainty box, which
    is that of the box's smallest or largest value of the metric (a violation grows away from the
    bounds on either side)."""
    if ev.result.status is not Status.OK:
        return math.inf
    wc = study.worst_case if worst_case is None else worst_case
    m = ev.result.metrics
    viol = []
    for c in study.constraints:
        keys = (box_min_key(c.metric), box_max_key(c.metric)) if wc else (c.metric.value,)
        viol += [c.violation(float(m.get(k, math.nan))) for k in keys]
    return max(viol, default=0.0)


def analyse(study: Study, evaluations: Sequence[Evaluation], worst_case: bool | None = None) -> StudyResults:
    """Feasibility, best design and Pareto front of the stored evaluations (ranked nominal, or by the
    worst case over the uncertainty box: ``worst_case``, default the study's ``robust``); perturbed
    evaluations are set apart."""
    everything = tuple(evaluations)
    evs = tuple(e for e in everything if e.task.kind is not TaskKind.PERTURBED)
    perturbed = tuple(e for e in everything if e.task.kind is TaskKind.PERTURBED)
    violations = tuple(violation(study, e, worst_case) for e in evs)
    feasible = tuple(v == 0.0 for v in violations)
    baseline = next((e for e in evs if e.task.kind is TaskKind.BASELINE), None)
    # The baseline competes only if it is one of the method's designs; for the gradient method the
    # start-point optima are the candidates.
    candidates = [e for e, f in zip(evs, feasible, strict=True) if f and e.task.kind is not TaskKind.BASELINE]
    best = max(candidates, key=lambda e: scores(study, e, worst_case), default=None)
    pareto: tuple[Evaluation, ...] = ()
    if candidates:
        sc = np.array([scores(study, e, worst_case) for e in candidates])
        mask = pareto_mask(sc)
        front = [e for e, keep in zip(candidates, mask, strict=True) if keep]
        pareto = tuple(sorted(front, key=lambda e: scores(study, e, worst_case), reverse=True))
    return StudyResults(evs, baseline, feasible, violations, best, pareto, perturbed)
