"""Report extra ``calibration``: a calibrated baseline against the assumed design.

A design is *calibrated* when its ``sources`` label keys ``calibrated ...`` (as ``cauto-opt
calibrate`` writes them: ``calibrated from LOG.csv (± SE)``). The study's baseline is the calibrated
design (``cauto-opt study run FILE --design calibrated.json``, or a ``[base]`` with such sources).
The assumed design is the study file's own ``[base]`` when the calibrated design replaced it, else
the preset the calibrated design was fitted from (its name less ``-calibrated``).

Stored: the changed keys (assumed value, calibrated value, the standard error quoted in the
sources), and for both designs the tension-feasible border per direction under the study's load
cases (:func:`cauto_opt.study.wrench_metrics.wrench_workspace` on the study's pose grid) with the
geometric border. Without a calibrated baseline only a note is stored.
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

import numpy as np

from cauto_opt.study.artifacts import (
    CalibratedKey,
    CalibrationBorder,
    CalibrationBorders,
    CalibrationComparison,
    CalibrationRow,
)

__all__ = ["assumed_design", "calibrated_keys", "calibration_comparison", "standard_error_text"]

_SE = re.compile(r"\(±\s*([^)]+)\)")


def calibrated_keys(design: Any) -> dict[str, str]:
    """Design keys whose source is labelled ``calibrated`` (key -> source text)."""
    return {k: str(v) for k, v in dict(design.sources).items() if str(v).lower().startswith("calibrated")}


def standard_error_text(source: str) -> str:
    """The ``± SE`` of a calibrated key's source text (all of them for a vector key), or ``-``."""
    found = _SE.findall(source)
    return "; ".join(f.strip() for f in found) if found else "-"


def _values(design: Any) -> dict[str, Any]:
    from cauto_opt.model.design import design_to_dict

    d = design_to_dict(design)
    return {k: v for k, v in d.items() if k not in ("name", "sources")}


def assumed_design(study: Any) -> Any:
    """The design the calibration started from (see the module docstring), or None if unknown."""
    from cauto_opt.model.design import PRESETS, design_from_dict

    cal = study.base
    try:
        base = design_from_dict(tomllib.loads(study.source_text)["base"], source="study file [base]")
    except Exception:  # noqa: BLE001 - a study built in code may have no parseable text
        base = None
    if base is not None and _values(base) != _values(cal):
        return base
    prior = PRESETS.get(cal.name.removesuffix("-calibrated"))
    if prior is not None and _values(prior) != _values(cal):
        return prior
    return None


def _border(design: Any, study: Any) -> CalibrationBorder | None:
    from cauto_opt.study.metrics import Provider, provider_available

    if not study.load_cases or not provider_available(Provider.WRENCH):
        return None
    from cauto_opt.study.wrench_metrics import wrench_workspace

    ws = wrench_workspace(design, study.load_cases, study.evaluation.n_theta, study.evaluation.n_phi)
    m = ws.map
    return CalibrationBorder(
        phi_rad=np.asarray(m.phi_rad, float).ravel().tolist(),
        theta_feasible_per_direction_rad=np.asarray(ws.theta_feasible_per_direction_rad, float).tolist(),
        geometric_theta_max_rad=np.asarray(m.geometric_theta_max_rad, float).ravel().tolist(),
        feasible_fraction=float(ws.feasible_fraction),
        theta_max_all_directions_rad=float(ws.theta_max_all_directions_rad),
        peak_tension_N=float(np.nanmax(np.where(np.asarray(m.feasible), np.asarray(m.tension_max_N, float), np.nan)))
        if np.any(m.feasible) else None,
    )  # fmt: skip


def _fmt_value(v: Any) -> Any:
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, list):
        return [_fmt_value(x) for x in v]
    return v


def calibration_comparison(study: Any) -> dict[str, Any]:
    """The ``calibration`` extra of ``study`` (JSON-ready, the stored
    :class:`~cauto_opt.study.artifacts.CalibrationComparison`; see the module docstring)."""
    cal = study.base
    keys = calibrated_keys(cal)
    if not keys:
        return CalibrationComparison(calibrated=False, note="No calibrated design is involved: the baseline's sources label no key "
                                     "'calibrated' (run the study with --design calibrated.json from cauto-opt calibrate).").to_json()  # fmt: skip
    assumed = assumed_design(study)
    if assumed is None:
        return CalibrationComparison(
            calibrated=True, design=cal.name, keys=tuple(CalibratedKey(key=k, source=s) for k, s in keys.items()),
            note="The assumed design is unknown (neither the study file's [base] nor a preset "
            f"named {cal.name.removesuffix('-calibrated')!r} differs from the calibrated design).",
        ).to_json()  # fmt: skip
    va, vc = _values(assumed), _values(cal)
    rows = []
    for k in vc:
        if k in keys or va.get(k) != vc[k]:
            src = keys.get(k, str(dict(cal.sources).get(k, "")))
            rows.append(CalibrationRow(key=k, assumed=_fmt_value(va.get(k)), calibrated=_fmt_value(vc[k]),
                                       standard_error=standard_error_text(src) if k in keys else "-",
                                       labelled_calibrated=k in keys, source=src))  # fmt: skip
    return CalibrationComparison(
        calibrated=True,
        design=cal.name,
        assumed_design=assumed.name,
        rows=tuple(rows),
        border=CalibrationBorders(assumed=_border(assumed, study), calibrated=_border(cal, study)),
        load_cases=tuple(lc.name for lc in study.load_cases),
    ).to_json()
