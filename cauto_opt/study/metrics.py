"""The metrics a study can optimise or constrain, with their units and which analysis provides them.

Metric values are SI (the name ends in the unit); reports display them in mm and deg via
:attr:`MetricInfo.display_scale`. The set is pluggable: each metric names a *provider* (geometric
workspace, wrench feasibility, the MuJoCo twin); a provider whose analysis package (or a package it
needs, e.g. ``mujoco`` for the twin) is not installed makes its metrics unavailable, and a study that
names one is refused with a clear error. A provider's metrics are computed only for a study that
names one of them (the geometric ones always: the report maps need them).

A renamed metric keeps its former name as an alias (:data:`METRIC_ALIASES`): ``Metric(old)`` is
the metric it became, study files naming it still load (with a note, :func:`metric_alias_note`),
and stored results keyed by it are read under the new name (:func:`canonical_metrics`).
"""

from __future__ import annotations

import enum
import importlib.util
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cauto_opt.errors import InputError

__all__ = [
    "LIMITING_POSE_PROFILE",
    "METRICS",
    "METRIC_ALIASES",
    "PROVIDER_MODULES",
    "PROVIDER_REQUIRES",
    "Metric",
    "MetricInfo",
    "Provider",
    "canonical_metric_name",
    "canonical_metrics",
    "check_metric_available",
    "limiting_pose",
    "metric_alias_note",
    "provider_available",
]

_DEG_PER_RAD = 180.0 / math.pi
_MM_PER_M = 1e3
_MM2_PER_M2 = 1e6


class Provider(enum.Enum):
    """Which analysis computes a metric."""

    GEOMETRIC = "geometric"  # cauto_opt.analysis.workspace + the servo model
    WRENCH = "wrench"  # cauto_opt.analysis.wrench
    TWIN = "twin"  # cauto_opt.twin (MuJoCo), evaluated by cauto_opt.study.twin_metrics


#: Module that must be importable for each provider.
PROVIDER_MODULES = {
    Provider.GEOMETRIC: "cauto_opt.analysis.workspace",
    Provider.WRENCH: "cauto_opt.analysis.wrench",
    Provider.TWIN: "cauto_opt.twin",
}
#: Further modules a provider needs at run time (besides its own).
PROVIDER_REQUIRES: dict[Provider, tuple[str, ...]] = {Provider.TWIN: ("mujoco",)}


class Metric(enum.Enum):
    """Scalar result of one design evaluation (SI units, in the name)."""

    THETA_ALL_DIRECTIONS = "theta_all_directions_rad"
    THETA_MAX = "theta_max_rad"
    WORKSPACE_AREA = "workspace_area_m2"
    REACH_RADIUS = "reach_radius_m"
    TENDON_STROKE = "tendon_stroke_m"
    SERVO_STROKE_USE = "servo_stroke_use"
    SERVO_RANGE_EXCESS = "servo_range_excess_rad"
    WRENCH_FEASIBLE_FRACTION = "wrench_feasible_fraction"
    WRENCH_THETA_ALL_DIRECTIONS = "wrench_theta_all_directions_rad"
    WRENCH_FEASIBLE_AREA = "wrench_feasible_area_rad2"
    TENSION_LIMIT_NEEDED = "tension_limit_needed_N"
    SERVO_TORQUE_NEEDED = "servo_torque_needed_Nm"
    TWIN_RESIDUAL_SWAY = "twin_residual_sway_m"
    TWIN_SLACK_FRACTION_MOVING = "twin_slack_fraction_moving"
    TWIN_PEAK_TENSION = "twin_peak_tension_N"
    TWIN_TRACKING_ERROR = "twin_tracking_error_m"
    TWIN_MODEL_ERROR = "twin_model_error_m"

    @classmethod
    def _missing_(cls, value: object) -> Metric | None:
        """A former name (:data:`METRIC_ALIASES`) is the metric it became."""
        return METRIC_ALIASES.get(value) if isinstance(value, str) else None


#: Former metric names -> the metric each became. ``peak_tension_N`` was never a peak tension: it is
#: the smallest tension limit with which the whole geometric workspace is holdable (likewise the
#: servo torque); ``twin_slack_fraction`` counted the move only, as its new name says.
METRIC_ALIASES: dict[str, Metric] = {
    "peak_tension_N": Metric.TENSION_LIMIT_NEEDED,
    "peak_servo_torque_Nm": Metric.SERVO_TORQUE_NEEDED,
    "twin_slack_fraction": Metric.TWIN_SLACK_FRACTION_MOVING,
}


def canonical_metric_name(name: str) -> str:
    """The current name of a metric named ``name`` (a former name is replaced; anything else kept)."""
    m = METRIC_ALIASES.get(name)
    return name if m is None else m.value


def canonical_metrics(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` keyed by metric name with former names replaced by the current ones (stored results
    of an earlier version); a value stored under both names keeps the current name's."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        new = canonical_metric_name(k)
        if new == k or new not in values:
            out[new] = v
    return out


def metric_alias_note(name: str, where: str) -> str | None:
    """The note for a study file naming a metric by a former name (None for a current name)."""
    m = METRIC_ALIASES.get(name)
    if m is None:
        return None
    return (f"{where} = {name!r} is a former name, read as {m.value!r} ({METRICS[m].label}); "
            f"write {m.value!r} in the study file")  # fmt: skip


@dataclass(frozen=True)
class MetricInfo:
    """Description of a metric.

    Attributes
    ----------
    label : str
        Human-readable name.
    provider : Provider
    needs_load : bool
        Whether the metric depends on the load cases (worst case over them).
    display_scale : float
        Factor from the SI value to the displayed value.
    display_unit : str
    """

    label: str
    provider: Provider
    needs_load: bool
    display_scale: float
    display_unit: str

    def display(self, value: float) -> float:
        """The value in display units."""
        return value * self.display_scale


METRICS: dict[Metric, MetricInfo] = {
    Metric.THETA_ALL_DIRECTIONS: MetricInfo(
        "largest bending angle in every direction (geometric)", Provider.GEOMETRIC, False, _DEG_PER_RAD, "deg"
    ),
    Metric.THETA_MAX: MetricInfo("largest bending angle (geometric)", Provider.GEOMETRIC, False, _DEG_PER_RAD, "deg"),
    Metric.WORKSPACE_AREA: MetricInfo("workspace surface area (geometric)", Provider.GEOMETRIC, False, _MM2_PER_M2, "mm^2"),
    Metric.REACH_RADIUS: MetricInfo("horizontal reach of the endpoint", Provider.GEOMETRIC, False, _MM_PER_M, "mm"),
    Metric.TENDON_STROKE: MetricInfo("tendon stroke over the workspace", Provider.GEOMETRIC, False, _MM_PER_M, "mm"),
    Metric.SERVO_STROKE_USE: MetricInfo("fraction of the servo range used", Provider.GEOMETRIC, False, 1.0, "-"),
    Metric.SERVO_RANGE_EXCESS: MetricInfo(
        "servo angle needed beyond the servo range", Provider.GEOMETRIC, False, _DEG_PER_RAD, "deg"
    ),
    Metric.WRENCH_FEASIBLE_FRACTION: MetricInfo(
        "wrench-feasible fraction of the workspace (worst load case)", Provider.WRENCH, True, 1.0, "-"
    ),
    Metric.WRENCH_THETA_ALL_DIRECTIONS: MetricInfo(
        "largest wrench-feasible bending angle in every direction", Provider.WRENCH, True, _DEG_PER_RAD, "deg"
    ),
    Metric.WRENCH_FEASIBLE_AREA: MetricInfo(
        "wrench-feasible workspace area (bending plane)", Provider.WRENCH, True, _DEG_PER_RAD**2, "deg^2"
    ),
    Metric.TENSION_LIMIT_NEEDED: MetricInfo(
        "tension limit needed to hold the whole geometric workspace (worst load case)", Provider.WRENCH, True, 1.0, "N"
    ),
    Metric.SERVO_TORQUE_NEEDED: MetricInfo(
        "servo torque needed to hold the whole geometric workspace (worst load case)", Provider.WRENCH, True, 1.0, "N m"
    ),
    # the twin metrics use the study's [twin] excitation and payload, not the load cases
    Metric.TWIN_RESIDUAL_SWAY: MetricInfo("residual sway after the twin move (MuJoCo)", Provider.TWIN, False, _MM_PER_M, "mm"),
    Metric.TWIN_SLACK_FRACTION_MOVING: MetricInfo(
        "fraction of the twin move with a slack tendon, settling excluded (MuJoCo)", Provider.TWIN, False, 1.0, "-"
    ),
    Metric.TWIN_PEAK_TENSION: MetricInfo("peak tendon tension in the twin move (MuJoCo)", Provider.TWIN, False, 1.0, "N"),
    Metric.TWIN_TRACKING_ERROR: MetricInfo(
        "tracking error of the twin move against the plan (MuJoCo)", Provider.TWIN, False, _MM_PER_M, "mm"
    ),
    Metric.TWIN_MODEL_ERROR: MetricInfo(
        "tip error of the backbone model against the twin statics (MuJoCo)", Provider.TWIN, False, _MM_PER_M, "mm"
    ),
}


def _missing_module(provider: Provider) -> str | None:
    """The first module ``provider`` needs that cannot be found, or None."""
    for name in (PROVIDER_MODULES[provider], *PROVIDER_REQUIRES.get(provider, ())):
        try:
            if importlib.util.find_spec(name) is None:
                return name
        except (ModuleNotFoundError, ValueError):
            return name
    return None


def provider_available(provider: Provider) -> bool:
    """Whether the analysis package of ``provider`` (and every module it needs) is installed."""
    return _missing_module(provider) is None


def check_metric_available(metric: Metric, where: str, src: str | None = None) -> None:
    """Raise :class:`InputError` if the analysis providing ``metric`` is not installed."""
    info = METRICS[metric]
    if not provider_available(info.provider):
        available = [m.value for m, i in METRICS.items() if provider_available(i.provider)]
        raise InputError(
            where,
            metric.value,
            f"an available metric ({_missing_module(info.provider)} is not installed): {', '.join(available)}",
            src,
        )


#: Profile of an evaluation holding the pose that sets ``tension_limit_needed_N``
#: (:mod:`cauto_opt.study.wrench_metrics`).
LIMITING_POSE_PROFILE = "tension_limit_needed_pose"


def limiting_pose(profiles: Any) -> dict[str, float] | None:
    """The stored pose that sets ``tension_limit_needed_N`` (:mod:`cauto_opt.study.wrench_metrics`)
    as a mapping, None when not stored: ``theta_rad``, ``phi_rad``, ``load_case`` (0-based index),
    ``moment_along_bend_Nm`` and the design's ``tension_max_N``."""
    p = (profiles or {}).get(LIMITING_POSE_PROFILE)
    if not p or len(p) != 5 or not all(math.isfinite(float(x)) for x in p):
        return None
    return {"theta_rad": float(p[0]), "phi_rad": float(p[1]), "load_case": int(p[2]), "moment_along_bend_Nm": float(p[3]),
            "tension_max_N": float(p[4])}  # fmt: skip
