"""Post-sampling checks of a trajectory: servo limits by finite differences, workspace, statics.

Every planned or streamed trajectory passes through :func:`check_trajectory` after sampling; the
checks do not trust the planner. Divided differences of the sampled servo angles are, by the
mean-value theorem (integral form for the third difference of a C^2 function with bounded jerk),
values of the velocity, acceleration and jerk at intermediate instants, so a difference quotient
above a limit proves a violation, independently of how the samples were produced.
"""

from __future__ import annotations

import math

import numpy as np

from cauto_opt.analysis.ik.problem import BENDING_LIMIT_TOL_RAD
from cauto_opt.analysis.trajectory.closed_loop import ClosedLoopCheck, ClosedLoopStatus, closed_loop_check
from cauto_opt.analysis.trajectory.model_maps import jacobians
from cauto_opt.analysis.trajectory.results import SampledTrajectory, TensionCheck, TrajectoryChecks, TrajectoryStatus
from cauto_opt.analysis.wrench import LoadCase, wrench_feasibility_batch
from cauto_opt.model.servo import held_tendon_compliance_m_per_N, servo_angle_limits_rad
from cauto_opt.model.statics import batch_forward_kinematics

__all__ = ["JERK_DEADBAND_FRACTION", "REL_TOL", "check_trajectory", "jerk_sign_reversals_per_s"]

#: Relative tolerance on the kinematic limits (floating-point noise of the difference quotients).
REL_TOL = 1e-6
#: Absolute tolerance on positions: tendon lengths [m] and bending angle [rad].
_ABS_TOL_M = 1e-9
_ABS_TOL_RAD = BENDING_LIMIT_TOL_RAD  # shared with the planner and the inverse statics
#: Jerk samples below this fraction of the servo jerk limit count as zero when counting reversals.
JERK_DEADBAND_FRACTION = 0.01


def _planned_tendon_lengths(tr: SampledTrajectory) -> np.ndarray:
    """Geometric tendon lengths of the plan [m], shape (N, n).

    Rigid tendons: the commanded lengths (the inverse statics' lengths). Elastic tendons: the servos
    command the length minus the stretch ``c F`` (tendon, spool and servo loop,
    :func:`~cauto_opt.model.servo.held_tendon_compliance_m_per_N`), so the commanded lengths are not the geometric
    ones; the design's model at the planned coordinates (uniform shape, loaded elongation) gives
    them here, and the closed-loop check verifies the lengths of the actual equilibria.
    """
    if held_tendon_compliance_m_per_N(tr.space.design) == 0.0:
        return tr.tendon_lengths_m
    _, lengths = batch_forward_kinematics(tr.space.bound, tr.space.coordinates(tr.position))
    return lengths


def _max_abs(a: np.ndarray, n: int) -> np.ndarray:
    return np.max(np.abs(a), axis=0) if a.shape[0] else np.zeros(n)


def _angular_acceleration(tr: SampledTrajectory) -> float:
    """Largest |d omega / dt| of {S} [rad/s^2]: omega = J_omega(b) db/dt from the model's Jacobian."""
    if tr.time_s.size < 2:
        return 0.0
    bm = tr.space.bound
    jac, _ = jacobians(bm, tr.space.coordinates(tr.position))  # (N, 6, nq)
    bending = bm.layout.bending
    omega = np.einsum("kij,kj->ki", jac[:, 3:, bending], tr.velocity)
    return float(np.max(np.linalg.norm(np.diff(omega, axis=0), axis=1)) * tr.rate_hz)


def jerk_sign_reversals_per_s(tr: SampledTrajectory, deadband_fraction: float = JERK_DEADBAND_FRACTION) -> np.ndarray:
    """Smoothness: sign reversals per second of each servo's jerk (difference quotient of the
    sampled acceleration), ignoring values below ``deadband_fraction`` of the jerk limit.

    A bang-bang chain of short time-optimal segments reverses the jerk several times per segment;
    a smooth path reverses it about twice per oscillation of the servo angle.

    Returns
    -------
    ndarray, shape (n,)
        Reversals per second [1/s] (zero for fewer than three samples).
    """
    acc = tr.servo_accelerations_rad_s2
    n = acc.shape[1]
    if acc.shape[0] < 3:
        return np.zeros(n)
    jerk = np.diff(acc, axis=0) * tr.rate_hz
    dead = deadband_fraction * tr.space.design.servo_max_jerk_rad_s3
    out = np.empty(n)
    for i in range(n):
        sg = np.sign(jerk[:, i][np.abs(jerk[:, i]) > dead])
        out[i] = np.count_nonzero(sg[1:] != sg[:-1]) / (tr.duration_s if tr.duration_s > 0 else 1.0)
    return out


def _tension_check(tr: SampledTrajectory) -> tuple[TensionCheck, str]:
    """Quasi-static tension feasibility at every sampled pose (:mod:`cauto_opt.analysis.wrench`,
    the planning space's payload, no external wrench; inertial loads neglected)."""
    payload = float(tr.space.commands.load.mass_kg)
    res = wrench_feasibility_batch(tr.space.design, tr.theta_rad, tr.phi_rad, LoadCase(payload_kg=payload))
    feasible = np.asarray(res.feasible, dtype=bool)
    if np.all(feasible):
        return TensionCheck.FEASIBLE, f"{int(feasible.size)} sampled poses quasi-statically feasible at {payload:g} kg"
    bad = int(np.argmin(feasible))
    return (
        TensionCheck.INFEASIBLE,
        f"{int(np.sum(~feasible))} of {feasible.size} sampled poses infeasible; first at t = {tr.time_s[bad]:.3f} s "
        f"(theta = {math.degrees(tr.theta_rad[bad]):.3f} deg, phi = {math.degrees(tr.phi_rad[bad]):.3f} deg)",
    )


def check_trajectory(tr: SampledTrajectory, check_tensions: bool = True) -> TrajectoryChecks:
    """Check a sampled trajectory against the design's servo, tendon and bending limits.

    Parameters
    ----------
    tr : SampledTrajectory
    check_tensions : bool
        Also run the statics checks: tension feasibility (:mod:`cauto_opt.analysis.wrench`) and the
        closed loop of the commanded servo angles
        (:func:`~cauto_opt.analysis.trajectory.closed_loop.closed_loop_check`).

    Returns
    -------
    TrajectoryChecks
    """
    space = tr.space
    d = space.design
    n = d.n_tendons
    h = 1.0 / tr.rate_hz
    ang = tr.servo_angles_rad
    fd = [_max_abs(np.diff(ang, k, axis=0) / h**k, n) for k in (1, 2, 3)]
    acc = tr.servo_accelerations_rad_s2
    maxima = [
        _max_abs(tr.servo_velocities_rad_s, n),
        _max_abs(acc, n),
        _max_abs(np.diff(acc, axis=0) / h, n),
    ]
    limits = (d.servo_max_velocity_rad_s, d.servo_max_acceleration_rad_s2, d.servo_max_jerk_rad_s3)
    names = ("velocity", "acceleration", "jerk")
    units = ("rad/s", "rad/s^2", "rad/s^3")
    violations: list[str] = []
    finite = bool(np.all(np.isfinite(tr.position)) and np.all(np.isfinite(tr.velocity)) and np.all(np.isfinite(tr.acceleration)))
    if not finite:
        violations.append("non-finite samples (NaN or infinity)")
    cmd_ok = np.all(np.isfinite(ang), axis=-1)
    if not np.all(cmd_ok):
        k = int(np.argmin(cmd_ok))
        violations.append(
            f"commanded servo angles undefined at {int(np.sum(~cmd_ok))} samples (inverse statics failed); first at "
            f"t = {tr.time_s[k]:.3f} s (theta = {math.degrees(tr.theta_rad[k]):.4f} deg, phi = {math.degrees(tr.phi_rad[k]):.2f} deg)"
        )
        finite = False
    for name, unit, lim, fdk, mk in zip(names, units, limits, fd, maxima, strict=True):
        for i in range(n):
            worst = max(fdk[i], mk[i])
            if not worst <= lim * (1.0 + REL_TOL):
                violations.append(f"servo{i + 1} {name} {worst:.6g} {unit} > limit {lim:.6g} {unit}")
    lengths = _planned_tendon_lengths(tr)
    lmin, lmax = float(np.min(lengths)), float(np.max(lengths))
    if lmin < d.tendon_length_min_m - _ABS_TOL_M or lmax > d.tendon_length_max_m + _ABS_TOL_M:
        violations.append(
            f"tendon length range [{1e3 * lmin:.4f}, {1e3 * lmax:.4f}] mm outside "
            f"[{1e3 * d.tendon_length_min_m:.4f}, {1e3 * d.tendon_length_max_m:.4f}] mm"
        )
    theta_max = float(np.max(tr.theta_rad)) if tr.time_s.size else 0.0
    if theta_max > d.bending_angle_max_rad + _ABS_TOL_RAD:
        violations.append(f"bending angle {math.degrees(theta_max):.6g} deg > {d.bending_angle_max_deg:.6g} deg")
    smin, smax = servo_angle_limits_rad(d)
    amin, amax = (float(np.nanmin(ang)), float(np.nanmax(ang))) if np.any(cmd_ok) else (math.nan, math.nan)
    if amin < smin - _ABS_TOL_RAD or amax > smax + _ABS_TOL_RAD:
        violations.append(f"servo angles [{math.degrees(amin):.4f}, {math.degrees(amax):.4f}] deg outside the servo range")
    if check_tensions and finite:
        tension, note = _tension_check(tr)
        loop = closed_loop_check(tr)
    else:
        tension, note = TensionCheck.NOT_AVAILABLE, "not requested"
        loop = ClosedLoopCheck(ClosedLoopStatus.NOT_RUN)
    if tension is TensionCheck.INFEASIBLE:
        violations.append(f"tension infeasible: {note}")
    violations.extend(loop.violations)
    return TrajectoryChecks(
        status=TrajectoryStatus.OK if not violations else TrajectoryStatus.LIMITS_VIOLATED,
        violations=tuple(violations),
        max_servo_velocity_rad_s=maxima[0],
        max_servo_acceleration_rad_s2=maxima[1],
        max_servo_jerk_rad_s3=maxima[2],
        fd_servo_velocity_rad_s=fd[0],
        fd_servo_acceleration_rad_s2=fd[1],
        fd_servo_jerk_rad_s3=fd[2],
        max_bending_angle_deg=math.degrees(theta_max),
        tendon_length_range_m=(lmin, lmax),
        servo_angle_range_deg=(math.degrees(amin), math.degrees(amax)),
        max_bending_angular_acceleration_rad_s2=_angular_acceleration(tr) if finite else float("nan"),
        tension=tension,
        tension_note=note,
        jerk_sign_reversals_per_s=jerk_sign_reversals_per_s(tr) if finite else np.full(n, np.nan),
        closed_loop=loop,
    )
