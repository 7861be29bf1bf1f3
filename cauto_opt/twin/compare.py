"""The twin's statics against the project's backbone models (same design, same load)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.registry import model_names
from cauto_opt.model.statics import Load, forward_statics
from cauto_opt.twin.engine import rotation_angle_between
from cauto_opt.twin.statics import TwinStatics

__all__ = ["MODEL_NAMES", "compare_with_models", "project_load"]

#: Backbone models of the project compared with the twin.
MODEL_NAMES = model_names()


def project_load(design: Design, payload_kg: float | None, gravity_m_s2: Any, wrench: Any) -> Load:
    """The project's :class:`Load` equal to a twin's payload, gravity and wrench."""
    mass = design.carried_mass_kg if payload_kg is None else float(payload_kg)
    w = (0.0,) * 6 if wrench is None else tuple(float(x) for x in np.asarray(wrench, float).reshape(6))
    load = Load.from_design(design, payload_kg=mass, wrench=w)
    if gravity_m_s2 is not None:
        load = Load(mass_kg=load.mass_kg, com_m=load.com_m, gravity_m_s2=tuple(float(x) for x in gravity_m_s2), wrench=w)
    return load


def compare_with_models(
    design: Design, twin_result: TwinStatics, load: Load, models: tuple[str, ...] = MODEL_NAMES
) -> dict[str, dict[str, Any]]:
    """Tip position and orientation of each project model under the twin's tensions, and the error against the twin.

    Each model gets the tendon tensions of the twin's equilibrium (the given ones, or the servo
    tensions of a servo-held equilibrium) and the same load, through
    :func:`cauto_opt.model.statics.forward_statics`: this compares the backbone mechanics, not the
    servo models.

    Returns
    -------
    dict
        model name -> ``position_mm``, ``tip_error_mm`` (distance to the twin's {S}),
        ``orientation_error_deg`` (angle of the relative rotation), ``converged``, ``stable``; or
        ``error`` (text) if the model is not available in this build.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in models:
        try:
            res = forward_statics(design.replace(backbone_model=name), np.asarray(twin_result.tensions, float), load)
        except (InputError, ImportError, NotImplementedError) as e:  # a model this build lacks is reported, not fatal
            out[name] = {"error": f"{type(e).__name__}: {e}"}
            continue
        transform = np.asarray(res.transform)
        out[name] = {
            "position_mm": 1e3 * transform[:3, 3],
            "tip_error_mm": float(1e3 * np.linalg.norm(transform[:3, 3] - twin_result.position)),
            "orientation_error_deg": float(np.degrees(rotation_angle_between(transform, twin_result.transform))),
            "converged": bool(res.converged),
            "stable": bool(res.stable),
        }
    return out
