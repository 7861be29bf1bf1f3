"""Input shaping of the plans: positive-impulse shapers that cancel the torso's first bending mode.

A shaper is a sequence of impulses ``A_i`` at times ``t_i`` (``A_i > 0``, ``sum A_i = 1``); the
shaped command is the convolution ``u_s(t) = sum_i A_i u(t - t_i)`` of the planned bending vector
(and, by linearity, of its velocity, acceleration and jerk). Because the weights are positive and
sum to one, every shaped sample is a convex combination of planned samples: it stays inside the
convex admissible set of bending vectors, and every limit that is a convex function of the command
and its derivatives (servo velocity, acceleration and jerk, which are affine in u up to the small
curvature of the statics map) keeps holding. The plans are still checked after sampling; nothing
here is trusted. A shaped move starts and ends at the same states as the plan and lasts
``t_last`` longer.

Residual vibration of a shaper on a linear mode of natural frequency ``w`` and damping ratio
``z`` (Singer & Seering 1990; Singhose 1994), the amplitude after the last impulse relative to one
unit impulse::

    V(w, z) = exp(-z w t_n) sqrt( (sum A_i exp(z w t_i) cos(w_d t_i))^2 + (sum A_i exp(z w t_i) sin(w_d t_i))^2 )

with ``w_d = w sqrt(1 - z^2)``. Designs (``K = exp(-z pi / sqrt(1 - z^2))``, ``T_d = 2 pi / w_d``):

* ZV: ``[1, K] / (1 + K)`` at ``[0, T_d/2]``; V = 0 at the design frequency only.
* ZVD: ``[1, 2K, K^2] / (1 + K)^2`` at ``[0, T_d/2, T_d]``; V = 0 with zero slope (undamped:
  ``V = cos^2(pi r / 2)``, 9.5 % at +-20 % frequency error).
* EI (extra-insensitive, Singhose, Seering & Singer 1994): three impulses over ``T_d`` with
  ``V = V_tol`` (default 5 %) and zero slope at the design frequency; its two zeros straddle it, so
  it stays below ``V_tol`` over about +-20 %. Undamped: ``[(1+V)/4, (1-V)/2, (1+V)/4]`` at
  ``[0, T/2, T]``; damped: the amplitudes and middle time are solved numerically from the same
  three conditions (fixed end ``T_d``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from cauto_opt.errors import InputError

__all__ = [
    "EI_VTOL",
    "Shaper",
    "ShaperKind",
    "IDENTITY",
    "design_shaper",
    "mode_for_shaping",
    "residual_vibration",
    "shaper_for",
]

#: Residual vibration tolerance of the EI shaper at its design frequency.
EI_VTOL = 0.05
#: Largest damping ratio a shaper is designed for.
_ZETA_MAX = 0.5


class ShaperKind(enum.Enum):
    """Shaper choices of ``trajectory --shaping``."""

    NONE = "none"
    ZV = "zv"
    ZVD = "zvd"
    EI = "ei"
    AUTO = "auto"  # ZVD at the model's first bending mode where the plan stops


@dataclass(frozen=True)
class Shaper:
    """Impulses ``amplitudes`` [-] at ``times_s`` [s] (first at 0, positive, summing to 1).

    Attributes
    ----------
    kind : str
    frequency_Hz : float
        Design (natural) frequency; 0 for the identity.
    damping_ratio : float
        Design damping ratio.
    mode_Hz : float or None
        Frequency of the mode it is meant for, when the design frequency differs (``auto`` rounds
        the period to the sample grid).
    """

    times_s: tuple[float, ...]
    amplitudes: tuple[float, ...]
    kind: str = "none"
    frequency_Hz: float = 0.0
    damping_ratio: float = 0.0
    mode_Hz: float | None = None

    def __post_init__(self) -> None:
        a = np.asarray(self.amplitudes, float)
        t = np.asarray(self.times_s, float)
        if a.ndim != 1 or a.shape != t.shape or a.size < 1:
            raise InputError("shaper", f"{a.size} amplitudes, {t.size} times", "one time per impulse")
        if np.any(a <= 0.0) or abs(float(np.sum(a)) - 1.0) > 1e-9:
            raise InputError("shaper amplitudes", a.tolist(), "positive values summing to 1")
        if t[0] != 0.0 or np.any(np.diff(t) < 0.0):
            raise InputError("shaper times", t.tolist(), "non-decreasing times starting at 0")

    @property
    def duration_s(self) -> float:
        """Time of the last impulse: what the shaper adds to a plan [s]."""
        return float(self.times_s[-1])

    @property
    def delay_s(self) -> float:
        """Centroid ``sum A_i t_i`` [s]: the mean delay of the shaped command."""
        return float(np.dot(self.amplitudes, self.times_s))

    @property
    def is_identity(self) -> bool:
        """A single impulse at 0 (no shaping)."""
        return len(self.times_s) == 1

    def apply(self, evaluate: Any, times: np.ndarray) -> Any:
        """``sum_i A_i evaluate(times - t_i)`` for a function returning an array or a tuple of arrays."""
        out = None
        for a, ti in zip(self.amplitudes, self.times_s, strict=True):
            v = evaluate(np.asarray(times, float) - ti)
            if not isinstance(v, tuple):
                v = (v,)
            out = [a * x for x in v] if out is None else [o + a * x for o, x in zip(out, v, strict=True)]
        assert out is not None
        return out[0] if len(out) == 1 else tuple(out)

    def fir_taps(self, dt: float) -> list[tuple[int, float]]:
        """Discrete taps ``(delay in samples, weight)`` for a period ``dt``: each impulse split between
        the two neighbouring samples by linear interpolation (weights stay positive, sum 1)."""
        taps: dict[int, float] = {}
        for a, ti in zip(self.amplitudes, self.times_s, strict=True):
            x = ti / dt
            k = int(math.floor(x + 1e-12))
            f = x - k
            if f < 1e-12:
                taps[k] = taps.get(k, 0.0) + a
            else:
                taps[k] = taps.get(k, 0.0) + a * (1.0 - f)
                taps[k + 1] = taps.get(k + 1, 0.0) + a * f
        return sorted((k, w) for k, w in taps.items() if w > 0.0)

    def summary(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"kind": self.kind, "frequency_Hz": self.frequency_Hz, "damping_ratio": self.damping_ratio,
                "times_s": list(self.times_s), "amplitudes": list(self.amplitudes),
                "mode_Hz": self.frequency_Hz if self.mode_Hz is None else self.mode_Hz,
                "added_duration_s": self.duration_s, "mean_delay_s": self.delay_s}  # fmt: skip


IDENTITY = Shaper(times_s=(0.0,), amplitudes=(1.0,))


def residual_vibration(times_s: Any, amplitudes: Any, frequency_Hz: Any, damping_ratio: float) -> np.ndarray:
    """Residual vibration ``V`` of impulses on a linear mode (module docstring), for each frequency [Hz]."""
    t = np.asarray(times_s, float)
    a = np.asarray(amplitudes, float)
    w = 2.0 * math.pi * np.atleast_1d(np.asarray(frequency_Hz, float))[:, None]
    z = float(damping_ratio)
    wd = w * math.sqrt(1.0 - z * z)
    e = np.exp(z * w * (t - t[-1]))
    c = np.sum(a * e * np.cos(wd * t), axis=1)
    s = np.sum(a * e * np.sin(wd * t), axis=1)
    v = np.hypot(c, s)
    return v if np.ndim(frequency_Hz) else v[0]


def _ei(frequency_Hz: float, zeta: float, vtol: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    wn = 2.0 * math.pi * frequency_Hz
    td = 2.0 * math.pi / (wn * math.sqrt(1.0 - zeta * zeta))
    if zeta == 0.0:
        return (0.0, 0.5 * td, td), ((1 + vtol) / 4, (1 - vtol) / 2, (1 + vtol) / 4)
    h = 1e-6 * frequency_Hz

    # unknowns a1, a2, t2; conditions V = vtol and dV/dw = 0 at the design frequency, and the
    # residual vector's sine component zero (as in the undamped design); from the undamped EI
    def res(x: np.ndarray) -> np.ndarray:
        a1, a2, t2 = x
        t = (0.0, t2, td)
        a = (a1, a2, 1.0 - a1 - a2)
        v0 = residual_vibration(t, a, frequency_Hz, zeta)
        dv = (residual_vibration(t, a, frequency_Hz + h, zeta) - residual_vibration(t, a, frequency_Hz - h, zeta)) / (2 * h)
        # the residual vector (c, s) of the undamped EI points along the first impulse; keep s = 0
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        e = np.exp(zeta * wn * (np.asarray(t) - td))
        s = float(np.sum(np.asarray(a) * e * np.sin(wd * np.asarray(t))))
        return np.array([v0 - vtol, dv * frequency_Hz, s])

    x0 = np.array([(1 + vtol) / 4, (1 - vtol) / 2, 0.5 * td])
    sol = scipy.optimize.least_squares(res, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    a1, a2, t2 = sol.x
    a = (float(a1), float(a2), float(1.0 - a1 - a2))
    if not sol.success or np.max(np.abs(res(sol.x))) > 1e-9 or min(a) <= 0.0 or not 0.0 < t2 < td:
        raise InputError("damping_ratio", zeta, "a damping ratio the EI shaper can be designed for")
    return (0.0, float(t2), td), a


def design_shaper(kind: ShaperKind | str, frequency_Hz: float, damping_ratio: float = 0.0, vtol: float = EI_VTOL) -> Shaper:
    """A ZV, ZVD or EI shaper for a mode (``NONE``: the identity).

    Parameters
    ----------
    kind : ShaperKind or str
        ``none``, ``zv``, ``zvd`` or ``ei`` (``auto`` is resolved by the caller to ZVD).
    frequency_Hz : float
        Natural frequency of the mode [Hz].
    damping_ratio : float
        In [0, 0.5).
    """
    kind = ShaperKind(kind) if isinstance(kind, str) else kind
    if kind is ShaperKind.NONE:
        return IDENTITY
    if kind is ShaperKind.AUTO:
        kind = ShaperKind.ZVD
    if not (isinstance(frequency_Hz, (int, float)) and math.isfinite(frequency_Hz) and frequency_Hz > 0.0):
        raise InputError("--mode-hz", frequency_Hz, "a frequency > 0 Hz")
    z = float(damping_ratio)
    if not (math.isfinite(z) and 0.0 <= z < _ZETA_MAX):
        raise InputError("damping_ratio", z, f"a damping ratio in [0, {_ZETA_MAX:g})")
    wd = 2.0 * math.pi * frequency_Hz * math.sqrt(1.0 - z * z)
    td = 2.0 * math.pi / wd
    k = math.exp(-z * math.pi / math.sqrt(1.0 - z * z))
    if kind is ShaperKind.ZV:
        t, a = (0.0, 0.5 * td), (1.0 / (1 + k), k / (1 + k))
    elif kind is ShaperKind.ZVD:
        s = (1 + k) ** 2
        t, a = (0.0, 0.5 * td, td), (1.0 / s, 2 * k / s, k * k / s)
    else:
        t, a = _ei(frequency_Hz, z, vtol)
    return Shaper(times_s=tuple(float(x) for x in t), amplitudes=tuple(float(x) for x in a), kind=kind.value,
                  frequency_Hz=float(frequency_Hz), damping_ratio=z)  # fmt: skip


def mode_for_shaping(space: Any, bending_vector: Any) -> Any:
    """The model's first bending mode where the servo commands of ``space`` hold ``bending_vector``
    (:mod:`cauto_opt.analysis.modes`; the two bending planes averaged, as one shaper serves both).

    Returns
    -------
    (float, float)
        Natural frequency [Hz] and damping ratio.
    """
    from cauto_opt.analysis.modes import modes_at_servo_angles

    u = np.asarray(bending_vector, float).reshape(1, 2)
    ex = space.commands.exact(u)
    if not bool(ex.ok[0]):
        raise InputError("pose", u.ravel().tolist(), "a pose the inverse statics can hold (for the mode)")
    mm = modes_at_servo_angles(space.design, ex.servo_angles_rad[0], space.commands.load)
    bend = [m for m in mm.modes if m.kind.startswith("bending")][:2]
    if not bend:
        raise InputError("pose", u.ravel().tolist(), "a pose with an under-damped bending mode")
    return float(np.mean([m.frequency_Hz for m in bend])), float(np.mean([m.damping_ratio for m in bend]))


#: ``auto`` rounds the ZVD period down to the sample grid when that moves the frequency by at most this.
AUTO_GRID_TOL = 0.05


def shaper_for(
    space: Any, kind: ShaperKind | str, bending_vector: Any = (0.0, 0.0), mode_hz: float | None = None,
    damping_ratio: float | None = None, rate_hz: float | None = None,
) -> Shaper:
    """The shaper of ``trajectory --shaping``; the frequency and damping ratio are the model's first
    bending mode at ``bending_vector`` (where the plan stops) unless given.

    ``auto`` is ZVD with, given ``rate_hz``, its damped period rounded *down* to a whole number of
    samples when that shifts the design frequency by at most :data:`AUTO_GRID_TOL` (ZVD's residual
    at 5 % error is below 0.7 %): the shaped plan then ends on the grid no later than one mode
    period after the unshaped one.
    """
    kind = ShaperKind(kind) if isinstance(kind, str) else kind
    if kind is ShaperKind.NONE:
        return IDENTITY
    if mode_hz is None or damping_ratio is None:
        f, z = mode_for_shaping(space, bending_vector)
        mode_hz = f if mode_hz is None else mode_hz
        damping_ratio = z if damping_ratio is None else damping_ratio
    sh = design_shaper(kind, float(mode_hz), float(damping_ratio))
    if kind is ShaperKind.AUTO and rate_hz is not None:
        steps = math.floor(sh.duration_s * rate_hz + 1e-9)
        if steps >= 2:
            scale = sh.duration_s / (steps / rate_hz)  # >= 1: frequency raised by this factor
            if scale - 1.0 <= AUTO_GRID_TOL:
                sh = design_shaper(ShaperKind.ZVD, float(mode_hz) * scale, float(damping_ratio))
        sh = Shaper(sh.times_s, sh.amplitudes, "auto(zvd)", sh.frequency_Hz, sh.damping_ratio, float(mode_hz))
    return sh
