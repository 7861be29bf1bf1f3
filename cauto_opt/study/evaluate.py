"""Evaluation of one design of a study: build it from the variable values, compute its metrics.

A design that the design validator refuses (e.g. a backbone length outside the tendon length range)
is recorded as :attr:`Status.INVALID` with the validator's message, not raised: it is a point of the
design space where the design does not exist, and the study goes on.
"""

from __future__ import annotations

import enum
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angle_limits_rad, servo_angles_from_tendon_lengths
from cauto_opt.study.metrics import METRICS, PROVIDER_MODULES, Metric, Provider, provider_available

__all__ = [
    "NLP_OBJECTIVE_PROFILE",
    "DesignResult",
    "Evaluation",
    "Status",
    "Task",
    "TaskKind",
    "evaluate_design",
    "geometric_metrics",
]


#: Profile key under which a gradient task stores the NLP's own objective value.
NLP_OBJECTIVE_PROFILE = "nlp_objective"


class Status(enum.Enum):
    """Outcome of one design evaluation."""

    OK = "ok"
    INVALID = "invalid"  # the design validator refused the combination of values
    FAILED = "failed"  # an analysis failed (message stored)


class TaskKind(enum.Enum):
    """What a stored task is."""

    BASELINE = "baseline"  # the study's base design
    SAMPLE = "sample"  # a design of the grid / sample set
    START = "start"  # a start point of the gradient method; its design is the local optimum
    PERTURBED = "perturbed"  # a design of the grid (or the baseline) with one uncertain parameter at its low or high value


@dataclass(frozen=True)
class Task:
    """One unit of work: evaluate (or optimise from) the variable values ``inputs``.

    Attributes
    ----------
    key : str
        Stable identifier (the storage primary key), derived from kind and inputs.
    index : int
        Position in the study's task list (for ordering only).
    kind : TaskKind
    inputs : dict
        Variable values (design keys and their units).
    """

    key: str
    index: int
    kind: TaskKind
    inputs: Mapping[str, float]


@dataclass(frozen=True)
class DesignResult:
    """Metrics of one design.

    Attributes
    ----------
    status : Status
    metrics : dict
        Metric value -> float (SI).
    profiles : dict
        Named per-direction curves for the report maps (``phi_rad``, ``theta_max_rad``,
        ``wrench_theta_rad``...), lists of float.
    message : str
        Why the design is invalid or failed; empty when OK.
    """

    status: Status
    metrics: Mapping[str, float] = field(default_factory=dict)
    profiles: Mapping[str, list[float]] = field(default_factory=dict)
    message: str = ""


@dataclass(frozen=True)
class Evaluation:
    """A finished task, as stored.

    Attributes
    ----------
    task : Task
    values : dict
        Variable values of the evaluated design (the inputs, or the optimum for a start point).
    result : DesignResult
    elapsed_s : float
        Wall time of the task [s].
    worker : str
        Which process computed it (``host:pid``).
    """

    task: Task
    values: Mapping[str, float]
    result: DesignResult
    elapsed_s: float
    worker: str


def _servo_metrics(design: Design, theta: np.ndarray, phi: np.ndarray) -> dict[str, float]:
    from cauto_opt.analysis.workspace import uniform_forward_kinematics

    q = np.stack([theta, np.broadcast_to(phi, theta.shape), np.zeros(theta.shape), np.zeros(theta.shape)], -1)
    lengths = uniform_forward_kinematics(design, q)[1]
    angles = servo_angles_from_tendon_lengths(design, lengths).reshape(-1, design.n_tendons)
    lo, hi = servo_angle_limits_rad(design)
    used = float(np.max(np.max(angles, axis=0) - np.min(angles, axis=0)))
    excess = max(0.0, float(np.max(angles)) - hi, lo - float(np.min(angles)))
    return {
        Metric.SERVO_STROKE_USE.value: used / (hi - lo),
        Metric.SERVO_RANGE_EXCESS.value: excess,
    }


def geometric_metrics(design: Design, n_theta: int, n_phi: int) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Geometric workspace metrics (:mod:`cauto_opt.analysis.workspace`) plus the servo stroke.

    Parameters
    ----------
    design : Design
    n_theta, n_phi : int
        Pose grid: bending angles from 0 to the limit per direction, directions over [0, 2 pi).

    Returns
    -------
    metrics : dict
        Metric value -> float (SI).
    profiles : dict
        ``phi_rad`` (n_phi + 1,) and ``theta_max_rad`` (n_phi + 1,), closed curve.
    """
    from cauto_opt.analysis.workspace import geometric_workspace

    ws = geometric_workspace(design, n_theta=n_theta, n_phi=n_phi + 1)
    lengths = ws.tendon_length_range_m
    metrics = {
        Metric.THETA_ALL_DIRECTIONS.value: float(np.min(ws.theta_max)),
        Metric.THETA_MAX.value: float(np.max(ws.theta_max)),
        Metric.WORKSPACE_AREA.value: ws.surface_area_m2,
        Metric.REACH_RADIUS.value: ws.reach_radius_m,
        Metric.TENDON_STROKE.value: lengths[1] - lengths[0],
    }
    metrics.update(_servo_metrics(design, ws.theta, ws.phi))
    profiles = {"phi_rad": ws.phi.tolist(), "theta_max_rad": ws.theta_max.tolist()}
    return metrics, profiles


def _providers_needed(metrics: tuple[Metric, ...]) -> set[Provider]:
    return {METRICS[m].provider for m in metrics}


def evaluate_design(study: Any, values: Mapping[str, float], timings: dict[str, float] | None = None) -> DesignResult:
    """Build the design ``study.base`` with ``values`` and compute its metrics.

    Geometric metrics are always computed (the report maps need them); wrench metrics when an
    objective or constraint needs them and the wrench package is installed; twin metrics
    (:mod:`cauto_opt.study.twin_metrics`, MuJoCo) likewise, with the study's ``[twin]`` excitation.

    Parameters
    ----------
    study : Study
    values : dict
        Design key -> value (units of the key).
    timings : dict, optional
        If given, filled with the CPU time [s] of this process spent on each part of the
        evaluation: ``geometric`` (workspace and servo metrics), ``wrench``, ``twin`` (those
        computed) and ``total`` (the whole call), for profiling a study's cost per design.

    Returns
    -------
    DesignResult
        ``INVALID`` if the validator refuses the design, ``FAILED`` if an analysis raised.
    """
    clock = time.process_time
    t_start = clock()
    parts: dict[str, float] = {}
    try:
        return _evaluate(study, values, parts, clock)
    finally:
        if timings is not None:
            timings.update(parts)
            timings["total"] = clock() - t_start


def _evaluate(study: Any, values: Mapping[str, float], parts: dict[str, float], clock: Any) -> DesignResult:
    """:func:`evaluate_design`, adding the CPU time [s] of each computed part to ``parts``."""
    try:
        design = study.base.replace(**dict(values))
    except InputError as e:
        return DesignResult(status=Status.INVALID, message=str(e))
    ev = study.evaluation
    needed = _providers_needed(study.metrics_needed)
    missing = sorted(p.value for p in needed if not provider_available(p))
    if missing:  # checked on the client too; a worker without the package must not store a design without its metrics
        return DesignResult(status=Status.FAILED, message=f"{', '.join(missing)} metrics unavailable on worker {_worker_name()} "
                            f"(module {', '.join(PROVIDER_MODULES[Provider(m)] for m in missing)} cannot be imported)")  # fmt: skip
    try:
        t0 = clock()
        metrics, profiles = geometric_metrics(design, ev.n_theta, ev.n_phi)
        parts["geometric"] = clock() - t0
        if Provider.WRENCH in needed:
            from cauto_opt.study.wrench_metrics import TENSION_LIMIT_METRICS, wrench_metrics

            t0 = clock()
            with_peak = any(m in TENSION_LIMIT_METRICS for m in study.metrics_needed)
            wm, wp = wrench_metrics(design, study.load_cases, ev.n_theta, ev.n_phi, with_peak=with_peak)
            metrics.update(wm)
            profiles.update(wp)
            parts["wrench"] = clock() - t0
        if Provider.TWIN in needed:
            from cauto_opt.study.twin_metrics import twin_metrics

            t0 = clock()
            metrics.update(twin_metrics(design, study.twin, study.metrics_needed))
            parts["twin"] = clock() - t0
    except (InputError, ArithmeticError, np.linalg.LinAlgError, RuntimeError) as e:
        return DesignResult(status=Status.FAILED, message=f"{type(e).__name__}: {e}")
    bad = [k for k, v in metrics.items() if not math.isfinite(v)]
    if bad:
        return DesignResult(status=Status.FAILED, metrics=metrics, profiles=profiles, message=f"non-finite metric {bad[0]}")
    return DesignResult(status=Status.OK, metrics=metrics, profiles=profiles)


def _worker_name() -> str:
    return f"{os.uname().nodename}:{os.getpid()}"
