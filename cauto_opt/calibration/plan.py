"""Excitation plan: a servo trajectory with held poses that make the parameters identifiable.

Held poses (bending vectors u): the straight pose, ``directions`` directions at half and at
``radius_fraction`` of the bending limit, each commanded by the inverse statics under the carried
mass at two pretensions (the default and :data:`HIGH_PRETENSION_FACTOR` times it: the pretension
level separates the tendon stiffness from the spool radius), plus one hold per tendon pair with the
antagonist released by ``release_deg`` (a slack tendon changes the gain of the pose against the
command, which separates the backbone from the tendon stiffness without load cells). Between holds
the servos follow a quintic (minimum-jerk) profile in servo angles, timed so that every servo stays
within ``limit_fraction`` of its velocity, acceleration and jerk limits. Each hold lasts the sway's
decay to 1 % (``ln 100 / (zeta omega)`` of the twin's first mode at the straight servo-held pose,
at least :data:`MIN_SETTLE_S`) plus ``window_s`` of quiet samples to average.

The file is the servo CSV of ``cauto-opt trajectory --csv`` (:mod:`cauto_opt.drive.formats`):
``time_s, servoI_deg, servoI_us`` on a uniform grid.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cauto_opt.analysis.ik import BendingTarget, Method, Objective, TargetKind, ik_solver
from cauto_opt.drive.formats import csv_header
from cauto_opt.errors import InputError
from cauto_opt.model.bound import bending_angle_and_direction
from cauto_opt.model.design import Design
from cauto_opt.model.servo import pulse_widths_from_servo_angles, servo_angles_from_pulse_widths
from cauto_opt.model.statics import Load

__all__ = ["ExcitationPlan", "PlanSettings", "excitation_plan", "write_plan_csv"]

HIGH_PRETENSION_FACTOR = 3.0
MIN_SETTLE_S = 0.5
#: Peak velocity, acceleration and jerk of the quintic 10 t^3 - 15 t^4 + 6 t^5 per unit step and duration.
_QUINTIC_PEAKS = (1.875, 5.7735, 60.0)


@dataclass(frozen=True)
class PlanSettings:
    """Options of the plan (see the module docstring)."""

    directions: int = 8
    radius_fraction: float = 0.8
    release_deg: float = 6.0
    rate_hz: float = 50.0
    limit_fraction: float = 0.5
    window_s: float = 1.0
    hold_s: float | None = None
    pretension_N: float | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.directions <= 64:
            raise InputError("--directions", self.directions, "an integer in [1, 64]")
        if not 0.0 < self.radius_fraction <= 1.0:
            raise InputError("--radius-fraction", self.radius_fraction, "a fraction in (0, 1]")
        if not 0.0 < self.limit_fraction <= 1.0:
            raise InputError("--limit-fraction", self.limit_fraction, "a fraction in (0, 1]")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 1000.0):
            raise InputError("--rate", self.rate_hz, "a command rate in [1, 1000] Hz")
        if self.hold_s is not None and not (math.isfinite(self.hold_s) and self.hold_s > 0.2):
            raise InputError("--hold-s", self.hold_s, "a hold > 0.2 s")
        if not (math.isfinite(self.release_deg) and 0.0 <= self.release_deg <= 30.0):
            raise InputError("--release-deg", self.release_deg, "an angle in [0, 30] deg")


@dataclass(frozen=True)
class ExcitationPlan:
    """The planned commands.

    Attributes
    ----------
    time_s : ndarray, shape (K,)
    servo_angles_rad : ndarray, shape (K, n)
        Quantised to the pulse resolution.
    hold_commands_rad : ndarray, shape (H, n)
    hold_s : float
        Duration of each hold [s].
    settle_s : float
        Time from the start of a hold to the start of its quiet window [s].
    first_mode : dict
        Frequency [Hz] and damping ratio of the twin's first mode used for the hold time (or None).
    """

    time_s: np.ndarray
    servo_angles_rad: np.ndarray
    hold_commands_rad: np.ndarray
    hold_s: float
    settle_s: float
    first_mode: dict | None


def _hold_poses(design: Design, s: PlanSettings) -> np.ndarray:
    th = s.radius_fraction * design.bending_angle_max_rad
    phi = np.linspace(0.0, 2 * np.pi, s.directions, endpoint=False) + np.pi / s.directions * 0.5
    pts = [np.zeros((1, 2))]
    for f in (0.5, 1.0):
        pts.append(f * th * np.column_stack([np.cos(phi), np.sin(phi)]))
    return np.concatenate(pts)


def _first_mode(design: Design) -> dict | None:
    try:
        from cauto_opt.twin.modes import twin_modes

        m = twin_modes(design).modes[0]
    except Exception:  # noqa: BLE001 - the twin (MuJoCo) is optional for planning
        return None
    return {"frequency_Hz": m.frequency_Hz, "damping_ratio": m.damping_ratio}


def excitation_plan(design: Design, settings: PlanSettings | None = None) -> ExcitationPlan:
    """Plan the excitation trajectory (see the module docstring)."""
    s = settings or PlanSettings()
    load = Load.from_design(design)
    solver = ik_solver(design, TargetKind.BENDING, Objective.PRETENSION, Method.SQP)
    pre0 = s.pretension_N if s.pretension_N is not None else 4.0 * design.tension_min_N
    u = _hold_poses(design, s)
    targets = [BendingTarget(float(t), float(f)) for t, f in zip(*bending_angle_and_direction(u), strict=True)]
    cmds = []
    for pre in (pre0, min(HIGH_PRETENSION_FACTOR * pre0, 0.5 * design.tension_max_N)):
        r = solver.solve_batch(targets, load, pre)
        ok = np.asarray(r.ok, bool) & np.all(np.isfinite(r.servo_angles_rad), axis=-1)
        cmds.append(np.asarray(r.servo_angles_rad)[ok])
    taut = np.concatenate(cmds)
    lo, hi = 0.0, math.radians(design.servo_range_deg)
    holds = [taut[0]]
    # interleave: low-pretension poses, then high; release holds after the straight pose
    base = taut[0]
    n = design.n_tendons
    rel = math.radians(s.release_deg)
    for i in range(n):
        c = base.copy()
        j = (i + n // 2) % n
        c[i] = c[i] + 0.5 * rel * design.servo_directions[i]
        c[j] = c[j] - rel * design.servo_directions[j]
        holds.append(c)
    holds.extend(taut[1:])
    holds.append(taut[0])
    hold_cmds = np.clip(np.array(holds), lo, hi)
    # quantise to the pulse resolution (what the servos receive)
    hold_cmds = servo_angles_from_pulse_widths(design, pulse_widths_from_servo_angles(design, hold_cmds, quantise=True))
    mode = _first_mode(design)
    if s.hold_s is not None:
        settle = max(0.0, s.hold_s - s.window_s)
        hold = s.hold_s
    else:
        settle = MIN_SETTLE_S
        if mode is not None and mode["damping_ratio"] > 0:
            settle = max(MIN_SETTLE_S, math.log(100.0) / (mode["damping_ratio"] * 2 * math.pi * mode["frequency_Hz"]))
        hold = settle + s.window_s
    dt = 1.0 / s.rate_hz
    vmax = s.limit_fraction * np.array([design.servo_max_velocity_rad_s, design.servo_max_acceleration_rad_s2, design.servo_max_jerk_rad_s3])
    rows_t, rows_a = [], []
    t = 0.0
    cur = hold_cmds[0]
    for k, target in enumerate(hold_cmds):
        if k > 0:
            step = float(np.max(np.abs(target - cur)))
            dur = 0.0
            if step > 0:
                dur = max(_QUINTIC_PEAKS[0] * step / vmax[0], math.sqrt(_QUINTIC_PEAKS[1] * step / vmax[1]),
                          (_QUINTIC_PEAKS[2] * step / vmax[2]) ** (1 / 3))  # fmt: skip
            m = max(1, int(math.ceil(dur / dt)))
            for j in range(1, m + 1):
                tau = j / m
                sh = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
                rows_t.append(t + j * dt)
                rows_a.append(cur + sh * (target - cur))
            t += m * dt
        m = max(1, int(math.ceil(hold / dt)))
        for j in range(1 if k > 0 else 0, m + 1):
            rows_t.append(t + j * dt)
            rows_a.append(target.copy())
        t += m * dt
        cur = target
    ang = np.clip(np.array(rows_a), lo, hi)
    ang = servo_angles_from_pulse_widths(design, pulse_widths_from_servo_angles(design, ang, quantise=True))
    return ExcitationPlan(time_s=np.array(rows_t) - rows_t[0], servo_angles_rad=ang, hold_commands_rad=hold_cmds,
                          hold_s=hold, settle_s=settle, first_mode=mode)  # fmt: skip


def write_plan_csv(path: str | Path, design: Design, plan: ExcitationPlan) -> Path:
    """Write the plan as the servo CSV of ``cauto-opt trajectory --csv``."""
    p = Path(path)
    n = design.n_tendons
    us = pulse_widths_from_servo_angles(design, plan.servo_angles_rad, quantise=True)
    deg = np.degrees(plan.servo_angles_rad)
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(csv_header(n))
        for k in range(plan.time_s.size):
            w.writerow([f"{plan.time_s[k]:.6f}"] + [f"{x:.6f}" for x in deg[k]] + [f"{x:.3f}" for x in us[k]])
    return p
