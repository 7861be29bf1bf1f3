"""Dynamic identification: the first mode's frequency and damping ratio from the stops of a log.

After every stop (commands unchanged for at least ``min_hold_s``) the torso sways freely. The gyro
component with the largest variance over the first ``window_s`` after the stop is fitted by a
damped sinusoid ``A exp(-sigma t) sin(omega_d t + p) + c`` (scipy least squares, started from the
zero crossings); a stop counts when the sway's peak exceeds :data:`MIN_PEAK_FACTOR` times the
gyro's scatter at the end of the hold. Frequency ``f = sqrt(omega_d^2 + sigma^2) / 2 pi`` and
damping ratio ``zeta = sigma / (2 pi f)``; the reported values are the medians over the stops, the
standard errors ``1.2533 sd / sqrt(count)``.

The design's ``structural_damping_ratio`` is the ratio of the *bare upright backbone's* first
bending mode, with stiffness-proportional damping (:func:`cauto_opt.twin.mjcf.damping_beta`); the
servo-held torso's mode is stiffer and more damped. The measured ratio is therefore mapped through
the twin: the twin's first-mode damping ratio at the first stop's command, with the design's
current value ``zeta_0``, is ``zeta_twin``; damping proportional to ``beta`` gives
``structural_damping_ratio = zeta_0 zeta_meas / zeta_twin``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cauto_opt.calibration.log import CalibrationLog
from cauto_opt.model.design import Design

__all__ = ["DynamicResult", "fit_free_decay", "identify_first_mode"]

MIN_PEAK_FACTOR = 10.0
_CMD_TOL_RAD = 1e-9


@dataclass
class DynamicResult:
    """First mode from stops (None where not identified)."""

    frequency_Hz: float | None
    damping_ratio: float | None
    damping_ratio_se: float | None
    structural_damping_ratio: float | None
    report: dict[str, Any] = field(default_factory=dict)


def fit_free_decay(t: np.ndarray, x: np.ndarray) -> tuple[float, float] | None:
    """``(frequency [Hz], damping ratio)`` of a damped sinusoid fitted to samples x(t), or None."""
    from scipy.optimize import least_squares

    x = np.asarray(x, float)
    t = np.asarray(t, float) - t[0]
    xc = x - np.mean(x[-max(3, x.size // 5) :])
    sgn = np.signbit(xc)
    idx = np.flatnonzero(sgn[1:] != sgn[:-1])
    if idx.size < 3:
        return None
    wd0 = math.pi * (idx.size - 1) / (t[idx[-1]] - t[idx[0]])
    peaks = np.abs(xc)
    a0 = float(np.max(peaks))
    sigma0 = 0.1 * wd0

    def model(p):
        a, s, wd, ph, c = p
        return a * np.exp(-s * t) * np.sin(wd * t + ph) + c

    best = None
    for ph0 in np.linspace(0, 2 * math.pi, 4, endpoint=False):
        r = least_squares(lambda p: model(p) - x, [a0, sigma0, wd0, ph0, 0.0],
                          bounds=([0, 0, 0.5 * wd0, -10, -np.inf], [10 * a0 + 1e-12, 5 * wd0, 2 * wd0, 10, np.inf]))  # fmt: skip
        if best is None or r.cost < best.cost:
            best = r
    a, s, wd, _, _ = best.x
    wn = math.hypot(wd, s)
    return wn / (2 * math.pi), s / wn


def identify_first_mode(design: Design, logs: list[CalibrationLog], min_hold_s: float = 1.0, window_s: float = 1.0,
                        twin_check: bool = True) -> DynamicResult:  # fmt: skip
    """Identify the first mode from every stop in the logs (see the module docstring)."""
    fs, zs, cmds, used = [], [], [], []
    for lg in logs:
        t, c = lg.time_s, lg.commands_rad
        change = np.concatenate([[True], np.any(np.abs(np.diff(c, axis=0)) > _CMD_TOL_RAD, axis=1)])
        starts = np.flatnonzero(change)
        ends = np.append(starts[1:], t.size)
        for a, b in zip(starts, ends, strict=True):
            if a == 0 or t[b - 1] - t[a] < min_hold_s - 1e-9:
                continue
            w = (t >= t[a]) & (t < t[a] + window_s) & (np.arange(t.size) < b)
            g = lg.gyro_rad_s[w]
            if g.shape[0] < 20:
                continue
            k = int(np.argmax(np.var(g, axis=0)))
            tail = lg.gyro_rad_s[max(a, b - 20) : b, k]
            noise = max(float(np.std(tail)), 1e-6)
            if np.max(np.abs(g[:, k] - np.mean(tail))) < MIN_PEAK_FACTOR * noise:
                continue
            out = fit_free_decay(t[w], g[:, k])
            if out is None or not (0.0 < out[1] < 1.0):
                continue
            fs.append(out[0])
            zs.append(out[1])
            cmds.append(c[a])
            used.append({"source": lg.source, "line": int(lg.lines[a]), "frequency_Hz": out[0], "damping_ratio": out[1]})
    if not fs:
        return DynamicResult(None, None, None, None, {"stops": 0, "note": "no stop with a free sway above the gyro noise"})
    f = float(np.median(fs))
    z = float(np.median(zs))
    z_se = float(1.2533 * np.std(zs, ddof=1) / math.sqrt(len(zs))) if len(zs) > 1 else None
    f_se = float(1.2533 * np.std(fs, ddof=1) / math.sqrt(len(fs))) if len(fs) > 1 else None
    rep: dict[str, Any] = {"stops": len(fs), "frequency_Hz": f, "frequency_se_Hz": f_se, "damping_ratio": z,
                           "damping_ratio_se": z_se, "per_stop": used}  # fmt: skip
    struct = None
    if twin_check and design.structural_damping_ratio > 0:
        try:
            from cauto_opt.twin.modes import twin_modes

            m = twin_modes(design, servo_angles_rad=cmds[0]).modes[0]
            struct = design.structural_damping_ratio * z / m.damping_ratio
            rep["twin_first_mode"] = {"frequency_Hz": m.frequency_Hz, "damping_ratio": m.damping_ratio,
                                      "at_structural_damping_ratio": design.structural_damping_ratio}  # fmt: skip
            rep["structural_damping_ratio"] = struct
        except Exception as e:  # noqa: BLE001 - MuJoCo missing or the twin fails: report, keep the prior
            rep["twin_error"] = f"{e.__class__.__name__}: {e}"
    return DynamicResult(f, z, z_se, struct, rep)
