"""Static calibration of a design from logs: the pipeline and its result.

1. Read and validate the logs (:mod:`.log`), find the held poses (:mod:`.holds`).
2. Build the problem over the holds for the design's backbone model (:mod:`.problem`).
3. Exploratory fit with every candidate free and a weak prior (soft-L1 with the robust scale of
   the residuals at the prior, then again with that of the first optimum; a plain least-squares
   start let one knocked hold pull IPOPT far off the prior, so whether it converged hung on
   round-off); identifiability test at that optimum on the data alone
   (:func:`.method.identifiability`): undetermined parameters are fixed at their prior value.
4. Final robust fit of the determined parameters without the prior; standard errors and
   correlations from the Jacobian at the optimum; residual RMS before (prior design) and after.
5. Systematic sensor errors the logs state (a recording's ``# sensor_errors:`` line: accelerometer
   sensitivity per axis, load-cell gain and zero; :class:`~cauto_opt.calibration.problem.NoiseModel`)
   are the same on every sample, so more holds do not average them away: their effect on the
   estimate is added to the covariance as that of consider parameters,
   ``A J_s diag(sd_s^2) J_s^T A^T`` (``A`` the weighted least-squares map of step 4, ``J_s`` the
   residuals' sensitivity to each error, by differences of the measured rotations and tensions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.calibration.advice import UNDETERMINED_HINTS, check_noise
from cauto_opt.calibration.holds import Hold, HoldSettings, find_holds
from cauto_opt.calibration.log import CalibrationLog, read_log
from cauto_opt.calibration.method import (
    CONSIDER_FRACTION,
    FitResult,
    covariance,
    fit,
    identifiability,
    irls_weights,
    robust_scale,
)
from cauto_opt.calibration.problem import CalibrationProblem, NoiseModel, sensor_errors_from_provenance
from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.model.design import Design
from cauto_opt.model.orientation import rotation_from_euler_zyx

__all__ = ["CalibrationError", "CalibrationResult", "calibrate", "calibrate_logs", "expected_errors"]

#: Weight of the prior in the exploratory fit (1 = the prior spreads as Gaussian standard deviations).
EXPLORATORY_PRIOR_WEIGHT = 1.0

class CalibrationError(CautoOptError):
    """The fit failed (the solver did not converge)."""


@dataclass
class CalibrationResult:
    """Outcome of a calibration.

    Attributes
    ----------
    design : Design
        The calibrated design (undetermined parameters at their prior values; sources labelled).
    report : dict
        JSON-ready: parameters (value, SE, prior, determined, why not), correlations, identifiability
        (singular values, rank, dropped), residual RMS before/after, holds, solver status.
    problem : CalibrationProblem
    d : ndarray
        Final scaled parameters.
    residual_before, residual_after : ndarray, shape (ne, H)
        Raw residuals (rad, N) at the prior and the calibrated design.
    """

    design: Design
    report: dict[str, Any]
    problem: CalibrationProblem
    d: np.ndarray
    residual_before: np.ndarray
    residual_after: np.ndarray
    extras: dict[str, Any] = field(default_factory=dict)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _residual_summary(problem: CalibrationProblem, e: np.ndarray) -> dict[str, Any]:
    out = {"imu_deg": _rms(np.degrees(e[:3])), "imu_deg_per_axis": [_rms(np.degrees(e[k])) for k in range(3)]}
    if problem.use_tensions:
        out["tension_N"] = _rms(e[3:])
    return out


#: Step of the measurement differences for the sensor-error sensitivity (relative scale, or N for a zero).
_SENSOR_STEP = 1e-5


def _scaled_tilt(r_row_major: np.ndarray, axis: int, eps: float) -> np.ndarray:
    """A measured rotation (row-major 9) whose tilt the accelerometer would have read with sensitivity
    ``1 + eps`` on ``axis``: up in IMU axes ``u = R^T z`` scaled, roll/pitch from it, yaw kept."""
    r = r_row_major.reshape(3, 3)
    u = r[2, :].copy()
    u[axis] *= 1.0 + eps
    roll, pitch = math.atan2(u[1], u[2]), math.atan2(-u[0], math.hypot(u[1], u[2]))
    return rotation_from_euler_zyx((roll, pitch, math.atan2(r[1, 0], r[0, 0]))).reshape(-1)


def _sensor_error_sensitivity(problem: CalibrationProblem, d: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Whitened residual sensitivity (H*ne, m) to each stated systematic sensor error, their sds (m,) and names."""
    noise, H, ne = problem.noise, problem.n_holds, problem.ne
    e_of = problem.e_expr.map(H)
    dm = np.repeat(np.asarray(d, float)[:, None], H, axis=1)

    def residual(rm: np.ndarray, fm: np.ndarray) -> np.ndarray:
        return np.asarray(e_of(y, dm, rm, fm))[:ne]

    base = residual(problem.r_meas, problem.f_meas)
    cols, sds, names = [], [], []

    def add(e_new: np.ndarray, step: float, sd: float, name: str) -> None:
        cols.append(((e_new - base) / step / problem.sigma).T.ravel())
        sds.append(sd)
        names.append(name)

    for axis, sd in enumerate(noise.acc_scale_sd):
        if sd > 0:
            rm = np.column_stack([_scaled_tilt(problem.r_meas[:, h], axis, _SENSOR_STEP) for h in range(H)])
            add(residual(rm, problem.f_meas), _SENSOR_STEP, sd, f"accelerometer {'xyz'[axis]} sensitivity sd {sd:g}")
    if problem.use_tensions:
        for i in range(problem.f_meas.shape[0]):
            if noise.loadcell_gain_sd > 0:
                fm = problem.f_meas.copy()
                fm[i] *= 1.0 + _SENSOR_STEP
                add(residual(problem.r_meas, fm), _SENSOR_STEP, noise.loadcell_gain_sd, f"load cell {i + 1} gain sd {noise.loadcell_gain_sd:g}")
            if noise.loadcell_zero_sd_N > 0:
                fm = problem.f_meas.copy()
                fm[i] += _SENSOR_STEP
                add(residual(problem.r_meas, fm), _SENSOR_STEP, noise.loadcell_zero_sd_N, f"load cell {i + 1} zero sd {noise.loadcell_zero_sd_N:g} N")
    if not cols:
        return np.zeros((H * ne, 0)), np.zeros(0), []
    return np.column_stack(cols), np.asarray(sds), names


def _stated_sensor_errors(logs: list[CalibrationLog], noise: NoiseModel) -> NoiseModel:
    """``noise`` with the systematic sensor errors the logs state (the largest over the logs), unless it
    states its own."""
    import dataclasses

    if noise.has_systematic:
        return noise
    stated: dict[str, float] = {}
    for lg in logs:
        value = lg.provenance_dict().get("sensor_errors")
        if value is None:
            continue
        for k, v in sensor_errors_from_provenance(value, f"{lg.source}: # sensor_errors").items():
            stated[k] = max(stated.get(k, 0.0), v)
    if not stated:
        return noise
    acc = tuple(stated.get(f"acc_{a}_scale", 0.0) for a in "xyz")
    return dataclasses.replace(noise, acc_scale_sd=acc, loadcell_gain_sd=stated.get("loadcell_gain", 0.0),
                               loadcell_zero_sd_N=stated.get("loadcell_zero_N", 0.0))  # fmt: skip


def calibrate(
    design: Design,
    holds: list[Hold],
    sources: list[str],
    noise: NoiseModel | None = None,
    use_tensions: bool | None = None,
    fix: tuple[str, ...] = (),
) -> CalibrationResult:
    """Fit the design to held poses (see the module docstring).

    Parameters
    ----------
    fix : tuple of str
        Parameter names held at the prior value regardless of the data.

    Raises
    ------
    InputError
        Too few holds, an unknown name in ``fix``, or a noise level that is not > 0.
    CalibrationError
        The solver failed.
    """
    if noise is not None:
        check_noise(noise)
    problem = CalibrationProblem(design, holds, noise, use_tensions)
    ps = problem.pset
    names = ps.names
    for f in fix:
        if f not in names:
            raise InputError("--fix", f, f"one of {', '.join(names)}")
    if problem.n_holds < 3:
        raise InputError("LOG", ", ".join(sources), f"logs with at least 3 held poses (found {problem.n_holds}); hold each pose "
                         "for >= 1 s with the gyro quiet, or flag the samples with a hold column")  # fmt: skip
    P = len(ps)
    candidates = np.array([n not in fix for n in names])
    d0 = np.zeros(P)
    y0 = problem.initial_equilibria()
    before = problem.evaluate(d0, y0)
    # exploratory fits: all candidates free, weak prior
    scale = robust_scale(before["z"], problem.residual_kinds())
    r1 = fit(problem, candidates, d0, y0, scale=scale, prior_weight=EXPLORATORY_PRIOR_WEIGHT, robust=True)
    _check_converged(r1, "exploratory")
    ev1 = problem.evaluate(r1.d, r1.y)
    scale = robust_scale(ev1["z"], problem.residual_kinds())
    r2 = fit(problem, candidates, r1.d, r1.y, scale=scale, prior_weight=EXPLORATORY_PRIOR_WEIGHT, robust=True)
    _check_converged(r2, "exploratory")
    ev2 = problem.evaluate(r2.d, r2.y)
    scale = robust_scale(ev2["z"], problem.residual_kinds())
    w2 = irls_weights(ev2["z"], scale).T.ravel()
    ident = identifiability(ev2["J"], ev2["z"].T.ravel(), w2, names, ps.prior_sd, candidates)
    free = ident.determined
    d_start = np.where(free, r2.d, 0.0)
    y_start = problem.initial_equilibria(d_start) if not np.allclose(d_start, r2.d) else r2.y
    consider_sd = ps.prior_sd
    for _ in range(4):
        r3 = fit(problem, free, d_start, y_start, scale=scale, prior_weight=0.0, robust=True)
        _check_converged(r3, "calibration")
        ev3 = problem.evaluate(r3.d, r3.y)
        scale3 = robust_scale(ev3["z"], problem.residual_kinds())
        z3 = ev3["z"].T.ravel()
        w3 = irls_weights(ev3["z"], scale3).T.ravel()
        consider = candidates & ~free  # held at the prior because the log does not determine them (not --fix)
        cov, phi = covariance(ev3["J"], z3, w3, free, consider, consider_sd)
        se_d = np.full(P, np.nan)
        se_d[free] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        # re-check at the final optimum: no better than the prior, or stopped at a bound
        span = ps.upper - ps.lower
        at_bound = (np.abs(r3.d - ps.lower) < 1e-6 * span) | (np.abs(r3.d - ps.upper) < 1e-6 * span)
        bad = free & ((se_d / consider_sd > CONSIDER_FRACTION) | at_bound)
        if not bad.any():
            break
        for k in np.flatnonzero(bad):
            ident.dropped.append({"name": names[k], "reason": "bound" if at_bound[k] else "consider",
                                  "relative_error": float(se_d[k] / consider_sd[k]), "confounded_with": []})  # fmt: skip
        free = free & ~bad
        d_start = np.where(free, r3.d, 0.0)
        y_start = problem.initial_equilibria(d_start)
    sensor_terms: list[str] = []
    se_random_d = se_d.copy()
    if problem.noise.has_systematic and np.any(free):
        js, sd_s, sensor_terms = _sensor_error_sensitivity(problem, r3.d, r3.y)
        sw = np.sqrt(w3)[:, None]
        jf = ev3["J"][:, free] * sw
        s_map = np.linalg.pinv(jf.T @ jf, rcond=1e-14) @ (jf.T @ (js * sw * sd_s[None, :]))
        cov = cov + s_map @ s_map.T
        se_d[free] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se_random = se_d.copy() if not sensor_terms else se_random_d
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = cov / np.outer(sd, sd)
    dropped = {x["name"]: x for x in ident.dropped}
    params = []
    for k, p in enumerate(ps.parameters):
        entry: dict[str, Any] = {"name": p.name, "prior": p.prior, "determined": bool(free[k])}
        if free[k]:
            entry["value"] = float(p.value(r3.d[k]))
            entry["standard_error"] = p.standard_error(r3.d[k], se_d[k])
            if sensor_terms:
                entry["standard_error_without_sensor_errors"] = p.standard_error(r3.d[k], se_random[k])
        else:
            entry["value"] = None
            entry["standard_error"] = None
            if p.name in fix:
                entry["why_not"] = "fixed by the user (--fix); prior value kept"
            else:
                info = dropped.get(p.name, {})
                reason = info.get("reason")
                rel = info.get("relative_error", math.nan)
                if reason == "rank":
                    why = "the log does not determine it: the Jacobian is rank deficient in its direction"
                elif reason == "bound":
                    why = (f"the fit ran to its bound (standard error {rel:.3g} of its prior spread): the log does not "
                           "determine it")  # fmt: skip
                elif reason == "consider":
                    why = (f"the log determines it only through the prior of parameters it does not determine: its standard "
                           f"error with their prior spread would be {rel:.3g} of its own prior spread")  # fmt: skip
                else:
                    why = f"the log does not determine it: its standard error from the data would be {rel:.3g} of its prior spread"
                if info.get("confounded_with"):
                    why += f"; confounded with {', '.join(info['confounded_with'])}"
                if p.name in UNDETERMINED_HINTS:
                    why += f" ({UNDETERMINED_HINTS[p.name]})"
                entry["why_not"] = why + "; prior value kept"
        params.append(entry)
    free_names = [names[k] for k in np.flatnonzero(free)]
    calibrated = _calibrated_design(problem, r3.d, free, se_d, sources)
    report = {
        "sources": sources,
        "model": problem.model.spec,
        "holds": problem.n_holds,
        "tensions_used": problem.use_tensions,
        "noise": {"imu_deg": problem.noise.imu_deg, "tension_N": problem.noise.tension_N},
        "variance_factor": phi,
        "standard_errors_include": "noise scaled by the variance factor, plus the prior spread of every undetermined "
        "parameter held at its prior value (consider covariance)"
        + (f", plus the systematic sensor errors the logs state ({', '.join(sensor_terms)})" if sensor_terms else ""),
        "sensor_errors": {"acc_scale_sd": list(problem.noise.acc_scale_sd), "loadcell_gain_sd": problem.noise.loadcell_gain_sd,
                          "loadcell_zero_sd_N": problem.noise.loadcell_zero_sd_N, "propagated": bool(sensor_terms)},
        "parameters": params,
        "correlations": {"names": free_names, "matrix": corr.tolist()},
        "identifiability": {
            "singular_values_prior_scaled": ident.singular_values.tolist(),
            "rank": ident.rank,
            "candidates": int(candidates.sum()),
            "condition_number": ident.condition_number,
            "undetermined": [x["name"] for x in ident.dropped],
            "dropped": ident.dropped,
            "criterion": "singular values > 1e-7 of the largest; standard error from the data <= 0.2 of the prior spread; "
            "with the prior spread of the undetermined parameters propagated <= 0.5 of it",
        },
        "residual_rms_before": _residual_summary(problem, before["e"]),
        "residual_rms_after": _residual_summary(problem, ev3["e"]),
        "imu_mount_deg": {a: (float(r3.d[ps.index(f"imu_mount_{a}_deg")]) if free[ps.index(f"imu_mount_{a}_deg")] else None)
                          for a in ("roll", "pitch", "yaw")},  # fmt: skip
        "outlier_holds": [int(h) for h in np.flatnonzero(np.min(irls_weights(ev3["z"], scale3), axis=0) < 0.3)],
        "solver": {"status": r3.status, "iterations": r3.iterations},
    }
    return CalibrationResult(design=calibrated, report=report, problem=problem, d=r3.d,
                             residual_before=before["e"], residual_after=ev3["e"])  # fmt: skip


def _check_converged(r: FitResult, which: str) -> None:
    """Raise CalibrationError unless IPOPT solved the fit (to its tolerance or the acceptable one)."""
    if not r.success and r.status != "Solved_To_Acceptable_Level":
        raise CalibrationError(f"the {which} fit did not converge: IPOPT {r.status}")


def _fmt_se(v: float) -> str:
    return f"{v:.3g}"


def _calibrated_design(problem: CalibrationProblem, d: np.ndarray, free: np.ndarray, se_d: np.ndarray, sources: list[str]) -> Design:
    ps = problem.pset
    design = problem.design_for(d, free)
    src = dict(problem.design.sources)
    files = ", ".join(Path(s).name for s in sources)
    zero_vals, zero_kept = [], []
    for k, p in enumerate(ps.parameters):
        if not p.in_design:
            continue
        if p.name.startswith("servo_zero_offsets_deg["):
            i = p.name[len("servo_zero_offsets_deg[") : -1]
            if free[k]:
                zero_vals.append(f"[{i}] {p.value(d[k]):.4g} (± {_fmt_se(p.standard_error(d[k], se_d[k]))}) deg")
            else:
                zero_kept.append(i)
            continue
        key = "carried_com_m" if p.name == "carried_com_m[3]" else p.name
        if free[k]:
            extra = " (z component)" if key == "carried_com_m" else ""
            src[key] = f"calibrated from {files}{extra} (± {_fmt_se(p.standard_error(d[k], se_d[k]))})"
    if zero_vals:
        txt = f"calibrated from {files}: " + ", ".join(zero_vals)
        if zero_kept:
            txt += f"; entries {', '.join(zero_kept)} not determined by the log, prior kept"
        src["servo_zero_offsets_deg"] = txt
    return design.replace(sources=src, name=f"{problem.design.name}-calibrated")


def calibrate_logs(
    design: Design,
    paths: list[str | Path],
    noise: NoiseModel | None = None,
    hold_settings: HoldSettings | None = None,
    use_tensions: bool | None = None,
    fix: tuple[str, ...] = (),
) -> CalibrationResult:
    """Read logs, find their holds and :func:`calibrate`."""
    logs: list[CalibrationLog] = [read_log(design, p) for p in paths]
    holds: list[Hold] = []
    for lg in logs:
        holds.extend(find_holds(lg, hold_settings))
    noise = _stated_sensor_errors(logs, noise or NoiseModel())
    res = calibrate(design, holds, [str(p) for p in paths], noise, use_tensions, fix)
    res.extras["logs"] = logs
    return res


def expected_errors(design: Design, hold_commands_rad: np.ndarray, samples_per_hold: int, noise: NoiseModel,
                    with_tensions: bool) -> dict[str, Any]:  # fmt: skip
    """Standard errors the plan's holds would give at the prior design for the stated noise (no model error).

    The synthetic measurements are the prior's own predictions, so the residuals vanish and the
    variance factor is 1: these are the errors of the noise alone (:mod:`.advice`).
    """
    from cauto_opt.calibration.advice import assess, plan_jacobian

    a = assess(plan_jacobian(design, hold_commands_rad, noise), samples_per_hold, with_tensions)
    return {"standard_errors": a.standard_errors, "undetermined": [x["name"] for x in a.identifiability.dropped],
            "dropped": a.identifiability.dropped, "holds": len(hold_commands_rad), "samples_per_hold": samples_per_hold,
            "noise": {"imu_deg": noise.imu_deg, "tension_N": noise.tension_N if with_tensions else None}}  # fmt: skip
