"""The residual-sway measure of the co-simulation (cauto_opt.cosim.closed_loop.residual_sway_m) on known
signals: a sinusoid of amplitude A about a fixed pose reads A (closed form: the moving average over one
period of the sinusoid is zero), whatever the spacing of the plant's steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.cosim.closed_loop import residual_sway_m

MODE_HZ = 3.8935


def _frame_steps(duration_s: float) -> np.ndarray:
    """Step instants as the emulator's plant takes them: each 20 ms PWM frame split at the four servos' pulse ends
    and the 10 ms sample instants (steps of 1, 1, 2, 2, 4 and 10 ms)."""
    frame = np.cumsum([0.0, 0.001, 0.001, 0.002, 0.002, 0.004])
    starts = np.arange(0.0, duration_s, 0.020)
    return np.sort(np.concatenate([starts[:, None] + frame[None, :], starts[:, None] + 0.010], axis=None))


@pytest.mark.parametrize("spacing", ["uniform 2 ms", "PWM frame steps"])
def test_a_sinusoid_reads_its_amplitude(spacing):
    t = np.arange(0.0, 6.0, 0.002) if spacing == "uniform 2 ms" else _frame_steps(6.0)
    pos = np.zeros((t.size, 3))
    pos[:, 0] = 1e-3 * np.sin(2 * math.pi * MODE_HZ * t) + 0.05  # 1 mm about a pose 50 mm off the axis
    pos[:, 2] = 0.127
    got = residual_sway_m(t, pos, MODE_HZ, 2.0, 1.0)
    print(spacing, "reads", got * 1e3, "mm")
    assert got == pytest.approx(1e-3, rel=0.01)


def test_a_decaying_oscillation_reads_its_largest_deviation_in_the_window():
    t = _frame_steps(6.0)
    zeta, w = 0.08, 2 * math.pi * MODE_HZ
    pos = np.zeros((t.size, 3))
    pos[:, 1] = 1e-3 * np.exp(-zeta * w * t) * np.cos(w * math.sqrt(1 - zeta**2) * t)
    # the largest |x| in [2, 3] s on a fine uniform grid (its first peak after 2 s); the one-period average of a
    # lightly damped oscillation is small against it
    fine = np.arange(2.0, 3.0, 1e-5)
    largest = float(np.max(np.abs(1e-3 * np.exp(-zeta * w * fine) * np.cos(w * math.sqrt(1 - zeta**2) * fine))))
    assert residual_sway_m(t, pos, MODE_HZ, 2.0, 1.0) == pytest.approx(largest, rel=0.05)
