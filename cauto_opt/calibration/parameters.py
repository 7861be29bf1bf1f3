"""The calibration parameters: how each maps to the design, its scaling, prior spread and bounds.

Every parameter is fitted in a scaled unknown ``d``: positive quantities (stiffnesses, spool radius,
carried mass) as ``value = prior * exp(d)`` (``d`` is a relative change), angles as ``value = prior
+ d`` degrees, the height of the carried mass as ``prior + d`` centimetres. ``prior_sd`` (units of
``d``) is the spread the prior design is assumed to have; it regularises the first, exploratory
fit and is the yardstick of the identifiability test (a parameter counts as determined when the
data alone pin it to a fraction of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.model.design import Design

__all__ = ["CalibrationParameter", "ParameterSet", "parameter_set"]


@dataclass(frozen=True)
class CalibrationParameter:
    """One unknown.

    Attributes
    ----------
    name : str
        Design key (``servo_zero_offsets_deg[2]``, ``carried_com_m[3]``) or ``imu_mount_roll_deg`` etc.
    kind : str
        ``"log"`` (value = prior exp(d)) or ``"lin"`` (value = prior + d unit).
    prior : float
        Prior value (SI, degrees for ``*_deg``).
    unit : float
        Physical size of d = 1 for ``lin`` (e.g. 1 deg, 0.01 m).
    prior_sd : float
        Prior spread in units of d.
    lower, upper : float
        Bounds on d.
    in_design : bool
        Whether the value goes into the design file (the IMU mounting does not).
    """

    name: str
    kind: str
    prior: float
    unit: float
    prior_sd: float
    lower: float
    upper: float
    in_design: bool = True

    def value(self, d: Any) -> Any:
        """Physical value of scaled unknown ``d`` (numpy or CasADi)."""
        if self.kind == "log":
            return self.prior * (ca.exp(d) if isinstance(d, (ca.SX, ca.MX)) else np.exp(d))
        return self.prior + d * self.unit

    def standard_error(self, d: float, se_d: float) -> float:
        """Standard error of the physical value (delta method)."""
        return float(self.value(d) * se_d) if self.kind == "log" else float(se_d * self.unit)


@dataclass(frozen=True)
class ParameterSet:
    """All candidate unknowns, in order."""

    parameters: tuple[CalibrationParameter, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def __len__(self) -> int:
        return len(self.parameters)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def values(self, d: Any) -> dict[str, Any]:
        """Name -> physical value for the scaled vector ``d`` (numpy or CasADi)."""
        return {p.name: p.value(d[k]) for k, p in enumerate(self.parameters)}

    @property
    def prior_sd(self) -> np.ndarray:
        return np.array([p.prior_sd for p in self.parameters])

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])


_LOG_BOUND = math.log(20.0)


def parameter_set(design: Design) -> ParameterSet:
    """The candidate unknowns of a design: k_b, k_t, k_c, tendon stiffness, zero offsets, spool radius,
    IMU mounting roll/pitch/yaw, carried mass and its height. A tendon stiffness of ``inf`` (rigid) is
    not a candidate (nothing to scale)."""
    ps = [
        CalibrationParameter("bending_stiffness_Nm_per_rad", "log", design.bending_stiffness_Nm_per_rad, 1.0, 1.0, -_LOG_BOUND, _LOG_BOUND),
        CalibrationParameter("torsional_stiffness_Nm_per_rad", "log", design.torsional_stiffness_Nm_per_rad, 1.0, 1.0, -_LOG_BOUND, _LOG_BOUND),
        CalibrationParameter("axial_stiffness_N_per_m", "log", design.axial_stiffness_N_per_m, 1.0, 1.0, -_LOG_BOUND, _LOG_BOUND),
    ]
    if math.isfinite(design.tendon_stiffness_N_per_m):
        ps.append(CalibrationParameter("tendon_stiffness_N_per_m", "log", design.tendon_stiffness_N_per_m, 1.0, 1.0, -_LOG_BOUND, _LOG_BOUND))
    for i, z in enumerate(design.servo_zero_offsets_deg):
        lo, hi = max(-30.0, -z), min(30.0, design.servo_range_deg - z)
        ps.append(CalibrationParameter(f"servo_zero_offsets_deg[{i + 1}]", "lin", z, 1.0, 10.0, lo, hi))
    ps.append(CalibrationParameter("spool_radius_m", "log", design.spool_radius_m, 1.0, 0.3, -math.log(3.0), math.log(3.0)))
    for ax in ("roll", "pitch", "yaw"):
        ps.append(CalibrationParameter(f"imu_mount_{ax}_deg", "lin", 0.0, 1.0, 10.0, -30.0, 30.0, in_design=False))
    if design.carried_mass_kg > 0:
        ps.append(CalibrationParameter("carried_mass_kg", "log", design.carried_mass_kg, 1.0, 0.5, -math.log(10.0), math.log(10.0)))
        ps.append(CalibrationParameter("carried_com_m[3]", "lin", design.carried_com_m[2], 0.01, 5.0, -20.0, 20.0))
    return ParameterSet(tuple(ps))
