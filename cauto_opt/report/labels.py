"""Display names and units of the report, from one place.

Study metrics are named and scaled by :data:`cauto_opt.study.metrics.METRICS` (``MetricInfo.label``,
``display_scale``, ``display_unit``): a metric stored as ``theta_all_directions_rad`` is shown as
"largest bending angle in every direction (geometric)" in deg, never under its SI key next to a
different unit. Other keys (design fields, the stored extras' summaries) carry their unit as a
name suffix (``carried_mass_kg``, ``max_servo_velocity_rad_s``); :func:`key_label` splits it off
and writes the unit as a unit, so the value shown is the stored value in the unit shown.
"""

from __future__ import annotations

import math
import re
from typing import Any

from cauto_opt.study.metrics import METRICS, Metric

__all__ = ["key_heading", "key_label", "metric_heading", "metric_label", "metric_unit", "metric_value_text", "symbols", "value_text", "values_text"]

#: Unit suffixes of keys, longest first (suffix -> unit as written).
_SUFFIXES = (
    ("_rad_s_s2_s3", "rad/s, rad/s², rad/s³"),
    ("_Nm_per_rad", "N m/rad"),
    ("_N_per_m", "N/m"),
    ("_kg_m2", "kg m²"),
    ("_us", "µs"),
    ("_rad_s2", "rad/s²"),
    ("_rad_s3", "rad/s³"),
    ("_rad_s", "rad/s"),
    ("_rad2", "rad²"),
    ("_per_s", "1/s"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_mm2", "mm²"),
    ("_mm", "mm"),
    ("_um", "µm"),
    ("_m2", "m²"),
    ("_kg", "kg"),
    ("_hz", "Hz"),
    ("_Hz", "Hz"),
    ("_Nm", "N m"),
    ("_N", "N"),
    ("_W", "W"),
    ("_s", "s"),
    ("_m", "m"),
)
#: Names of keys that the generic rule reads badly (key without its unit suffix -> name).
_NAMES = {
    "paper_table3_alpha_theta": "α_θ bound (paper Table 3)",
    "max_bending_angular_acceleration": "largest bending angular acceleration α_θ",
}
_SYMBOLS = ((r"\btheta\b", "θ"), (r"\bphi\b", "φ"), (r"\balpha\b", "α"))
_UNITS = {"mm^2": "mm²", "deg^2": "deg²", "-": ""}


def symbols(text: str) -> str:
    """``theta``, ``phi`` and ``alpha`` as the symbols θ, φ, α (whole words only)."""
    for pattern, sym in _SYMBOLS:
        text = re.sub(pattern, sym, text)
    return text


def key_label(key: str) -> tuple[str, str]:
    """A unit-suffixed key as (readable name, unit); unit ``""`` when the key has none.

    ``"carried_mass_kg"`` -> ``("carried mass", "kg")``; ``"max_servo_jerk_rad_s3"`` ->
    ``("max servo jerk", "rad/s³")``; ``"samples"`` -> ``("samples", "")``.
    """
    key = str(key)
    for suffix, unit in _SUFFIXES:
        if key.endswith(suffix) and len(key) > len(suffix):
            stem = key[: -len(suffix)]
            return _NAMES.get(stem) or symbols(stem.replace("_", " ")), unit
    return _NAMES.get(key) or symbols(key.replace("_", " ")), ""


def key_heading(key: str) -> str:
    """A unit-suffixed key as a heading or axis label: ``"carried mass [kg]"`` (no brackets without a unit)."""
    name, unit = key_label(key)
    return f"{name} [{unit}]" if unit else name


def metric_label(metric: Metric | str) -> str:
    """The metric's display label (:attr:`MetricInfo.label`)."""
    return METRICS[Metric(metric)].label


def metric_unit(metric: Metric | str) -> str:
    """The metric's display unit, ``""`` for a dimensionless one (``-`` in :data:`METRICS`)."""
    u = METRICS[Metric(metric)].display_unit
    return _UNITS.get(u, u)


def metric_heading(metric: Metric | str) -> str:
    """``label [unit]``, or the label alone for a dimensionless metric."""
    unit = metric_unit(metric)
    return f"{metric_label(metric)} [{unit}]" if unit else metric_label(metric)


def metric_value_text(metric: Metric | str, si_value: Any, digits: int = 4) -> str:
    """The SI value in display units with its unit, e.g. ``"14.23 deg"``; ``"-"`` when missing."""
    if si_value is None:
        return "-"
    v = METRICS[Metric(metric)].display(float(si_value))
    unit = metric_unit(metric)
    text = f"{v:.{digits}g}" if math.isfinite(v) else str(v)
    return f"{text} {unit}" if unit else text


def value_text(key: str, value: Any) -> str:
    """A design value with its name and unit, e.g. ``"carried mass 0.5 kg"`` (text values as given)."""
    name, unit = key_label(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{name} {value}"
    return f"{name} {value:.4g}{' ' + unit if unit else ''}"


def values_text(values: Any) -> str:
    """Every ``key: value`` of a mapping as :func:`value_text`, comma-separated."""
    return ", ".join(value_text(k, v) for k, v in dict(values).items())
