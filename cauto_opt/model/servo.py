"""Servo model: tendon length <-> servo angle <-> PWM pulse width.

A servo of spool radius ``rho`` winds ``rho`` metres of tendon per radian. Servo i is at its zero
offset ``z_i`` when tendon i has the neutral length ``ell``; with direction ``s_i = +1`` increasing the
servo angle shortens (winds) the tendon::

    angle_i = z_i + s_i (ell - l_i) / rho            [rad internally, deg in the design file]

The PWM pulse is linear over the servo range: ``pulse = pulse_min + angle / range (pulse_max -
pulse_min)``, quantised to the controller's resolution.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cauto_opt.model.design import Design

__all__ = [
    "commanded_lengths_from_tensions",
    "held_tendon_compliance_m_per_N",
    "pulse_us_per_rad",
    "pulse_widths_from_servo_angles",
    "servo_angle_limits_rad",
    "servo_angles_from_pulse_widths",
    "servo_angles_from_tendon_lengths",
    "tendon_lengths_from_servo_angles",
]


def _offsets_and_directions(design: Design) -> tuple[np.ndarray, np.ndarray]:
    return np.deg2rad(np.asarray(design.servo_zero_offsets_deg, float)), np.asarray(design.servo_directions, float)


def servo_angles_from_tendon_lengths(design: Design, lengths: Any) -> np.ndarray:
    """Servo angles that give tendon lengths ``lengths``.

    Parameters
    ----------
    lengths : array_like, shape (..., n)
        Tendon lengths [m].

    Returns
    -------
    angles : ndarray, shape (..., n)
        Servo angles [rad] (within [0, servo range] when the design is consistent).
    """
    z, s = _offsets_and_directions(design)
    return z + s * (design.backbone_length_m - np.asarray(lengths, float)) / design.spool_radius_m


def tendon_lengths_from_servo_angles(design: Design, angles: Any) -> np.ndarray:
    """Inverse of :func:`servo_angles_from_tendon_lengths`: angles [rad] (..., n) -> lengths [m] (..., n)."""
    z, s = _offsets_and_directions(design)
    return design.backbone_length_m - (np.asarray(angles, float) - z) * s * design.spool_radius_m


def servo_angle_limits_rad(design: Design) -> tuple[float, float]:
    """Servo angle range [rad]: ``(0, servo_range)``."""
    return 0.0, float(np.deg2rad(design.servo_range_deg))


def pulse_us_per_rad(design: Design) -> float:
    """Slope of the PWM map [microseconds per radian of servo angle]."""
    return (design.servo_pulse_max_us - design.servo_pulse_min_us) / float(np.deg2rad(design.servo_range_deg))


def pulse_widths_from_servo_angles(design: Design, angles: Any, quantise: bool = True) -> np.ndarray:
    """PWM pulse widths [microseconds] for servo angles [rad], shape (..., n) -> (..., n).

    With ``quantise`` the pulse is rounded to ``servo_pulse_resolution_us``. Values outside the
    servo range map outside [pulse_min, pulse_max]; callers must check limits before sending.
    """
    pulse = design.servo_pulse_min_us + np.asarray(angles, float) * pulse_us_per_rad(design)
    if quantise:
        q = design.servo_pulse_resolution_us
        pulse = np.round(pulse / q) * q
    return pulse


def servo_angles_from_pulse_widths(design: Design, pulses: Any) -> np.ndarray:
    """Inverse of :func:`pulse_widths_from_servo_angles` (without quantisation): us -> rad."""
    return (np.asarray(pulses, float) - design.servo_pulse_min_us) / pulse_us_per_rad(design)


def held_tendon_compliance_m_per_N(design: Design) -> float:
    """Compliance of a servo-held tendon [m/N]: tendon and spool ``1 / k_s`` in series with the servo
    loop ``r_spool^2 / k_servo``; 0 when both are rigid (``inf``)."""
    c = 0.0
    if not math.isinf(design.tendon_stiffness_N_per_m):
        c += 1.0 / design.tendon_stiffness_N_per_m
    if not math.isinf(design.servo_stiffness_Nm_per_rad):
        c += design.spool_radius_m**2 / design.servo_stiffness_Nm_per_rad
    return c


def commanded_lengths_from_tensions(design: Design, lengths: Any, tensions: Any) -> np.ndarray:
    """Lengths the servos must command so that elastic tendons reach ``lengths`` under ``tensions``.

    A servo-held tendon stretches by ``c F`` under tension F (``c`` from
    :func:`held_tendon_compliance_m_per_N`: tendon, spool and servo loop in series), so the servo
    winds it to ``l - c F``; rigid tendons and servos command ``l``.

    Parameters
    ----------
    lengths : array_like, shape (..., n)
        Geometric tendon lengths at the pose [m].
    tensions : array_like, shape (..., n)
        Tendon tensions [N].

    Returns
    -------
    ndarray, shape (..., n)
        [m].
    """
    lengths = np.asarray(lengths, dtype=float)
    return lengths - held_tendon_compliance_m_per_N(design) * np.asarray(tensions, dtype=float)
