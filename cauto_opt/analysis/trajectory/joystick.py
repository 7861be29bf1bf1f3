"""Joystick -> bending target mapping (paper section 3.2, Fig. 6).

The stick deflection ``(x, y)`` (each in [-1, 1], x toward the robot's x0 axis, y toward y0) sets
the bending *direction* ``phi = atan2(y, x)`` and, linearly in its magnitude, the bending *angle*
``theta = m' theta_max(phi)``, where ``m'`` rescales the magnitude past the dead zone to [0, 1]
(magnitudes above 1, e.g. the corners of a square gate, saturate). ``theta_max(phi)`` is the
workspace border in that direction (bending-angle limit and tendon-length limits), so full
deflection reaches the border in every direction. Inside the dead zone the target is the straight
pose: a released, spring-centred stick returns the torso to the centre, smoothly, because the
target change goes through the jerk-limited planner.

:class:`StickFilter` is an optional first-order low-pass on the deflection (a noisy or twitchy
analog stick); it runs before the mapping, so the dead zone applies to the filtered deflection.

The mapping is written in plain Python floats: it runs once per control cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cauto_opt.analysis.trajectory.space import FastChecker, PlanningSpace
from cauto_opt.errors import InputError

__all__ = ["DEFAULT_DEAD_ZONE", "JoystickMapping", "StickFilter", "experiment_stick_script"]

#: Default dead zone radius (fraction of full deflection); typical of spring-centred hobby sticks.
DEFAULT_DEAD_ZONE = 0.05
#: The dead zone must leave a usable range of deflection.
_MAX_DEAD_ZONE = 0.9


@dataclass(frozen=True, eq=False)
class JoystickMapping:
    """Map stick deflections to bending-vector targets.

    Parameters
    ----------
    space : PlanningSpace
    dead_zone : float
        Deflection magnitude below which the target is the centre, in [0, 0.9).
    border_fraction : float
        Full deflection reaches ``border_fraction * theta_max(phi)``, in (0, 1].
    """

    space: PlanningSpace
    dead_zone: float = DEFAULT_DEAD_ZONE
    border_fraction: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dead_zone) and 0.0 <= self.dead_zone < _MAX_DEAD_ZONE):
            raise InputError("dead_zone", self.dead_zone, f"a number in [0, {_MAX_DEAD_ZONE})")
        if not (math.isfinite(self.border_fraction) and 0.0 < self.border_fraction <= 1.0):
            raise InputError("border_fraction", self.border_fraction, "a number in (0, 1]")
        object.__setattr__(self, "_checker", self.space.fast_checker(tol=0.0))

    def target(self, x: float, y: float) -> tuple[float, float]:
        """Bending-vector target ``(u_x, u_y)`` [rad] of a stick deflection ``(x, y)`` (unitless).

        Non-finite deflections (a glitching device) give the centre.
        """
        m = math.hypot(x, y)
        if not m > self.dead_zone or not math.isfinite(m):
            return 0.0, 0.0
        c, s = x / m, y / m
        scaled = (min(m, 1.0) - self.dead_zone) / (1.0 - self.dead_zone)
        checker: FastChecker = self._checker  # type: ignore[attr-defined]
        theta = scaled * self.border_fraction * checker.radial_limit(c, s)
        return theta * c, theta * s

    def targets(self, sticks: np.ndarray) -> np.ndarray:
        """Targets of a sequence of deflections, shape (N, 2) -> (N, 2) [rad]."""
        return np.array([self.target(float(x), float(y)) for x, y in np.asarray(sticks, float)]).reshape(-1, 2)


class StickFilter:
    """First-order low-pass of the stick deflection, one step per control cycle.

    ``y_k = y_{k-1} + a (x_k - y_{k-1})`` with ``a = 1 - exp(-2 pi f_c / rate)``: the discrete
    equivalent of ``1 / (1 + s / (2 pi f_c))`` sampled at ``rate``. ``cutoff_hz = 0`` passes the
    deflection through unchanged. Non-finite samples are treated as the centre.

    Parameters
    ----------
    cutoff_hz : float
        Corner frequency [Hz], 0 (off) or in (0, rate / 2].
    rate_hz : float
        Control rate [Hz].
    """

    def __init__(self, cutoff_hz: float, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError("rate_hz", rate_hz, "a positive rate [Hz]")
        if not (math.isfinite(cutoff_hz) and 0.0 <= cutoff_hz <= 0.5 * rate_hz):
            raise InputError("--joystick-filter-hz", cutoff_hz, f"0 (off) or a corner frequency in (0, {0.5 * rate_hz:g}] Hz")
        self.cutoff_hz = float(cutoff_hz)
        self.alpha = 1.0 if cutoff_hz == 0 else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz / rate_hz)
        self._y = (0.0, 0.0)

    def step(self, x: float, y: float) -> tuple[float, float]:
        if not (math.isfinite(x) and math.isfinite(y)):
            x, y = 0.0, 0.0
        a, (px, py) = self.alpha, self._y
        self._y = (px + a * (x - px), py + a * (y - py))
        return self._y

    def apply(self, sticks):
        """Filter an iterable of ``(x, y)``; a generator of the filtered samples.

        After the last input the output keeps converging to the last input (at most ten time
        constants, then exactly it), so a released stick still ends at the centre."""
        last = (0.0, 0.0)
        for x, y in sticks:
            last = (float(x), float(y)) if math.isfinite(x) and math.isfinite(y) else (0.0, 0.0)
            yield self.step(*last)
        if self.alpha < 1.0:
            for _ in range(int(math.ceil(10.0 / self.alpha))):
                if max(abs(a - b) for a, b in zip(self._y, last, strict=True)) < 1e-4:
                    break
                yield self.step(*last)
        self._y = last
        yield last


#: Default timing of the synthesised experiment stick script [s]: push to the rim, one loop, release, wait.
STICK_PUSH_S = 0.5
STICK_LOOP_S = 3.0
STICK_HOLD_S = 0.5


def experiment_stick_script(
    rate_hz: float,
    repetitions: int = 4,
    push_s: float = STICK_PUSH_S,
    loop_s: float = STICK_LOOP_S,
    hold_s: float = STICK_HOLD_S,
) -> np.ndarray:
    """Stick deflections of the paper's experiment done by hand: push to the rim at phi = 0, go once
    around the rim, release (the spring centres the stick), wait; repeated.

    Returns
    -------
    ndarray, shape (N, 2)
        ``(x, y)`` per control cycle (unitless deflections).
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError("rate_hz", rate_hz, "a positive rate [Hz]")
    for name, v in (("push_s", push_s), ("loop_s", loop_s), ("hold_s", hold_s)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(name, v, "a positive duration [s]")
    if int(repetitions) != repetitions or repetitions < 1:
        raise InputError("repetitions", repetitions, "an integer >= 1")
    dt = 1.0 / rate_hz
    push = np.arange(0.0, push_s, dt) / push_s
    loop = 2.0 * np.pi * np.arange(0.0, loop_s, dt) / loop_s
    one = np.concatenate(
        [
            np.stack([push, np.zeros_like(push)], -1),
            np.stack([np.cos(loop), np.sin(loop)], -1),
            np.zeros((int(round(hold_s * rate_hz)), 2)),
        ]
    )
    return np.concatenate([one] * int(repetitions))
