"""Live teleoperation: joystick samples -> mapping -> one Ruckig update per cycle -> pulse widths."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from cauto_opt.analysis.trajectory.joystick import JoystickMapping
from cauto_opt.analysis.trajectory.results import SampledTrajectory
from cauto_opt.analysis.trajectory.streaming import StreamingPlanner

__all__ = ["JoystickStream"]

#: After the last stick sample, keep cycling at most this long to come to rest [s].
SETTLE_MAX_S = 5.0


class JoystickStream:
    """Iterable of pulse-width commands (one list per cycle) from stick deflections; records the states.

    Parameters
    ----------
    mapping : JoystickMapping
    sticks : ndarray, shape (N, 2), or an iterable of (x, y)
        Deflections per control cycle (an iterable: a live device, pulled once per cycle; after its
        last sample the planner comes to rest at that sample's target).
    rate_hz : float
    speed_fraction : float
    """

    def __init__(self, mapping: JoystickMapping, sticks: np.ndarray | Iterable[tuple[float, float]], rate_hz: float,
                 speed_fraction: float = 1.0) -> None:
        self.mapping = mapping
        self.sticks = np.asarray(sticks, dtype=float) if isinstance(sticks, np.ndarray | list) else sticks
        self.planner = StreamingPlanner(mapping.space, rate_hz, speed_fraction)
        self.rate_hz = rate_hz
        self._pos: list[list[float]] = []
        self._vel: list[list[float]] = []
        self._acc: list[list[float]] = []

    def __iter__(self) -> Iterator[list[float]]:
        p = self.planner
        last = (0.0, 0.0)

        def cycle() -> list[float]:
            p.step(*last)
            self._pos.append(list(p.position))
            self._vel.append(list(p.velocity))
            self._acc.append(list(p.acceleration))
            return p.pulse_widths()  # the plain-float values of pulse_widths_from_servo_angles (quantised)

        for x, y in self.sticks:
            last = self.mapping.target(float(x), float(y))
            yield cycle()
        for _ in range(int(SETTLE_MAX_S * self.rate_hz)):
            if p.finished and p.target == last:
                break
            yield cycle()

    def sampled(self) -> SampledTrajectory:
        """States commanded so far (after the initial rest state)."""
        zero = [[0.0, 0.0]]
        pos = np.array(zero + self._pos)
        n = pos.shape[0]
        return SampledTrajectory(
            space=self.mapping.space,
            time_s=np.arange(n) / self.rate_hz,
            position=pos,
            velocity=np.array(zero + self._vel),
            acceleration=np.array(zero + self._acc),
            rate_hz=float(self.rate_hz),
        )
