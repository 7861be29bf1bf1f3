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
servo-held torso's mode is stiffer and more damped, and how much depends on the pose (bent, a
released tendon, the pretension). Every stop is therefore mapped through the twin at its own
commanded pose: of the twin's bending modes there, with the design's current value ``zeta_0``, the
one nearest the measured frequency has ratio ``zeta_twin_i``; damping proportional to ``beta``
gives ``zeta_0 zeta_meas_i / zeta_twin_i`` for that stop. The stops are combined by
:func:`combine_stops`: a stop whose frequency does not match its twin mode (relative to the other
stops' match) measured another motion than that linear mode and is left out, so is a mapped value
far out in the others' spread (robust: 1.4826 MAD); the value is the median of the rest and its
standard error comes from their spread, ``sqrt(pi/2) s / sqrt(n)`` with ``s`` their sample standard
deviation (the asymptotic error of the median of a normal sample). The standard deviation rather
than the MAD: the stops' values scatter with the pose, not only with the noise, and a tight core of
similar poses would make the MAD hide that scatter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cauto_opt.calibration.log import CalibrationLog
from cauto_opt.model.design import Design

__all__ = ["CombinedStops", "DynamicResult", "combine_stops", "fit_free_decay", "identify_first_mode"]

MIN_PEAK_FACTOR = 10.0
#: A stop's measured frequency over its twin mode's may differ from the median of that ratio over
#: the stops by at most this fraction; beyond it the sway was not that linear mode.
FREQUENCY_MATCH = 0.05
#: Mapped values farther from the median than this many robust standard deviations (1.4826 MAD) are outliers.
OUTLIER_SDS = 3.5
#: Asymptotic standard error of the median of a normal sample, in units of sigma / sqrt(n).
_MEDIAN_SE = math.sqrt(math.pi / 2.0)
_MAD_TO_SD = 1.4826
_CMD_TOL_RAD = 1e-9


@dataclass
class DynamicResult:
    """First mode from stops (None where not identified)."""

    frequency_Hz: float | None
    damping_ratio: float | None
    damping_ratio_se: float | None
    structural_damping_ratio: float | None
    report: dict[str, Any] = field(default_factory=dict)
    structural_damping_ratio_se: float | None = None


@dataclass(frozen=True)
class CombinedStops:
    """Robust combination of per-stop values (see :func:`combine_stops`).

    Attributes
    ----------
    value, standard_error : float or None
        Median of the kept values and its standard error from their spread (None for fewer than
        two kept values; value None when none is kept).
    used : tuple of int
        Indices of the kept values.
    excluded : dict of int to str
        Index of each excluded value and why.
    """

    value: float | None
    standard_error: float | None
    used: tuple[int, ...]
    excluded: dict[int, str]


def combine_stops(values: Any, frequency_ratio: Any = None) -> CombinedStops:
    """Median of per-stop values without the stops that do not fit, with the standard error of their spread.

    Parameters
    ----------
    values : array_like, shape (n,)
        One value per stop.
    frequency_ratio : array_like, shape (n,), optional
        Measured frequency over the twin mode's at each stop; a stop whose ratio differs from the
        median ratio by more than :data:`FREQUENCY_MATCH` (relative) is excluded first.

    Then a value farther than :data:`OUTLIER_SDS` robust standard deviations (1.4826 MAD of the
    remaining values) from their median is excluded, and the result is the median of the rest with
    standard error ``sqrt(pi/2) s / sqrt(n)``, ``s`` the sample standard deviation of the rest.
    """
    from cauto_opt.errors import InputError

    v = np.asarray(values, float).reshape(-1)
    excluded: dict[int, str] = {}
    if frequency_ratio is not None:
        r = np.asarray(frequency_ratio, float).reshape(-1)
        if r.shape != v.shape:
            raise InputError("frequency_ratio", r.tolist(), f"one ratio per value ({v.size})")
        mid = float(np.median(r))
        for i in np.flatnonzero(np.abs(r / mid - 1.0) > FREQUENCY_MATCH):
            excluded[int(i)] = (f"frequency ratio measured / twin mode {r[i]:.3f} where the stops' median is {mid:.3f} "
                                f"(more than {FREQUENCY_MATCH:.0%} off): the sway was not that linear mode "
                                "(a slack tendon, or two close modes beating)")  # fmt: skip
    keep = np.array([i not in excluded for i in range(v.size)])
    if keep.any():
        med = float(np.median(v[keep]))
        sd = _MAD_TO_SD * float(np.median(np.abs(v[keep] - med)))
        if sd > 0:
            for i in np.flatnonzero(keep & (np.abs(v - med) > OUTLIER_SDS * sd)):
                excluded[int(i)] = (f"mapped value {v[i]:.4g} is {abs(v[i] - med) / sd:.1f} robust standard deviations "
                                    f"(1.4826 MAD = {sd:.2g}) from the median {med:.4g} of the stops (limit {OUTLIER_SDS:g})")  # fmt: skip
            keep = np.array([i not in excluded for i in range(v.size)])
    used = tuple(int(i) for i in np.flatnonzero(keep))
    if not used:
        return CombinedStops(None, None, used, excluded)
    kept = v[keep]
    med = float(np.median(kept))
    se = _MEDIAN_SE * float(np.std(kept, ddof=1)) / math.sqrt(kept.size) if kept.size > 1 else None
    return CombinedStops(med, se, used, dict(sorted(excluded.items())))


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
    struct = struct_se = None
    if twin_check and design.structural_damping_ratio > 0:
        try:
            struct, struct_se = _map_through_twin(design, cmds, fs, zs, used, rep)
        except Exception as e:  # noqa: BLE001 - MuJoCo missing or the twin fails: report, keep the prior
            rep["twin_error"] = f"{e.__class__.__name__}: {e}"
    return DynamicResult(f, z, z_se, struct, rep, struct_se)


def _map_through_twin(design: Design, cmds: list, fs: list, zs: list, used: list, rep: dict[str, Any]) -> tuple[float | None, float | None]:
    """Map every stop's damping ratio through the twin at its own pose and combine (module docstring)."""
    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.mjcf import twin_spec
    from cauto_opt.twin.modes import twin_modes

    zeta0 = design.structural_damping_ratio
    twin = Twin(design, twin_spec(design))
    mapped, ratio = [], []
    for cmd, f_i, z_i, entry in zip(cmds, fs, zs, used, strict=True):
        modes = [m for m in twin_modes(design, servo_angles_rad=cmd, twin=twin).modes if m.kind.startswith("bending")]
        if not modes:
            raise ValueError(f"the twin has no under-damped bending mode at the stop of line {entry['line']}")
        m = min(modes, key=lambda m: abs(m.frequency_Hz - f_i))
        entry["twin_mode"] = {"frequency_Hz": m.frequency_Hz, "damping_ratio": m.damping_ratio, "kind": m.kind}
        entry["structural_damping_ratio"] = zeta0 * z_i / m.damping_ratio
        mapped.append(entry["structural_damping_ratio"])
        ratio.append(f_i / m.frequency_Hz)
    comb = combine_stops(mapped, ratio)
    for i, entry in enumerate(used):
        entry["excluded"] = comb.excluded.get(i)
    rep["structural_damping_ratio"] = comb.value
    rep["structural_damping_ratio_se"] = comb.standard_error
    rep["structural_damping_ratio_stops"] = len(comb.used)
    rep["excluded_stops"] = [{"source": used[i]["source"], "line": used[i]["line"], "why": why} for i, why in comb.excluded.items()]
    rep["structural_damping_rule"] = ("each stop's damping ratio mapped through the twin's bending mode nearest its frequency at "
                                      f"its own pose (at structural_damping_ratio {zeta0:g}); median over the stops after excluding "
                                      f"frequency mismatches > {FREQUENCY_MATCH:.0%} and values > {OUTLIER_SDS:g} robust SDs out; "
                                      "standard error sqrt(pi/2) sd / sqrt(n) of the kept stops")  # fmt: skip
    if comb.value is None:
        rep["note"] = "no stop's sway matches the twin's mode at its pose; structural_damping_ratio not calibrated"
        return None, None
    rep["twin_upright_damping_ratio"] = twin_modes(design.replace(structural_damping_ratio=comb.value)).modes[0].damping_ratio
    return comb.value, comb.standard_error
