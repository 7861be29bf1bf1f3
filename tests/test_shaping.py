"""Input shapers (cauto_opt.analysis.trajectory.shaping): closed-form oscillator, plans, streaming.

References: the residual vibration of ZV/ZVD on a damped single mode (Singer & Seering 1990:
undamped ZV ``|cos(pi r / 2)|``, ZVD ``cos^2(pi r / 2)``, r = frequency ratio) and a direct
simulation of a linear oscillator (scipy solve_ivp of x'' + 2 z w x' + w^2 x = w^2 u(t)), neither
of which uses the shaper code's formula.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cauto_opt.analysis.trajectory import PlannerSettings, plan_point_to_point, planning_space
from cauto_opt.analysis.trajectory.shaping import (
    EI_VTOL,
    ShaperKind,
    design_shaper,
    residual_vibration,
    shaper_for,
)
from cauto_opt.analysis.trajectory.streaming import StreamingPlanner
from cauto_opt.errors import InputError
from cauto_opt.model.design import PRESETS

DESIGN = PRESETS["larmbot"]


@pytest.fixture(scope="module")
def space():
    return planning_space(DESIGN)


def _oscillator_residual(shaper, f_true, zeta_true, t_ramp=0.05):
    """Residual vibration amplitude after a shaped ramp step, simulated, relative to the unshaped step
    that ends at the same time (started ``shaper.duration_s`` later: the standard normalisation)."""
    w = 2 * math.pi * f_true

    def ramp(t):
        return np.clip(t / t_ramp, 0.0, 1.0)

    def command(t, shaped):
        if not shaped:
            return ramp(t - shaper.duration_s)
        return sum(a * ramp(t - ti) for a, ti in zip(shaper.amplitudes, shaper.times_s, strict=True))

    def amp(shaped):
        t_end = t_ramp + shaper.duration_s
        sol = solve_ivp(lambda t, y: [y[1], w * w * (command(t, shaped) - y[0]) - 2 * zeta_true * w * y[1]],
                        (0.0, t_end), [0.0, 0.0], rtol=1e-11, atol=1e-13, max_step=1e-3)  # fmt: skip
        x, v = sol.y[0, -1] - 1.0, sol.y[1, -1]
        wd = w * math.sqrt(1 - zeta_true**2)
        # amplitude of the free response from the state at t_end (envelope at t_end)
        return math.hypot(x, (v + zeta_true * w * x) / wd)

    return amp(True) / amp(False)


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.12])
def test_residual_vibration_closed_form_and_simulation(kind, zeta):
    f0 = 5.0
    sh = design_shaper(kind, f0, zeta)
    assert sum(sh.amplitudes) == pytest.approx(1.0) and min(sh.amplitudes) > 0
    v0 = residual_vibration(sh.times_s, sh.amplitudes, f0, zeta)
    assert v0 == pytest.approx(EI_VTOL if kind == "ei" else 0.0, abs=1e-9)
    # the simulated linear oscillator agrees with the closed form at and off the design frequency
    # (the ramp's own spectrum cancels in the ratio)
    for r in (0.8, 1.0, 1.2):
        sim = _oscillator_residual(sh, r * f0, zeta)
        assert sim == pytest.approx(float(residual_vibration(sh.times_s, sh.amplitudes, r * f0, zeta)), abs=2e-4)


def test_textbook_sensitivity_undamped():
    r = np.linspace(0.5, 1.5, 41)
    f0 = 3.0
    zv = design_shaper("zv", f0, 0.0)
    zvd = design_shaper("zvd", f0, 0.0)
    ei = design_shaper("ei", f0, 0.0)
    assert np.allclose(residual_vibration(zv.times_s, zv.amplitudes, r * f0, 0.0), np.abs(np.cos(np.pi * r / 2)), atol=1e-12)
    assert np.allclose(residual_vibration(zvd.times_s, zvd.amplitudes, r * f0, 0.0), np.cos(np.pi * r / 2) ** 2, atol=1e-12)
    # robustness at +-20 %: ZVD below 9.6 % (cos^2(0.4 pi) = 0.0955); EI at its 5 % tolerance
    # (its 5 % insensitivity band is 0.3984 wide: 5.03 % at exactly +-20 %)
    for sh, lim in ((zvd, 0.0955 + 1e-4), (ei, 0.0504)):
        v = residual_vibration(sh.times_s, sh.amplitudes, np.linspace(0.8, 1.2, 81) * f0, 0.0)
        assert np.max(v) <= lim
    assert residual_vibration(zv.times_s, zv.amplitudes, 0.8 * f0, 0.0) > 0.3


def test_durations():
    f, z = 5.0, 0.12
    td = 1.0 / (f * math.sqrt(1 - z * z))
    assert design_shaper("zv", f, z).duration_s == pytest.approx(td / 2)
    assert design_shaper("zvd", f, z).duration_s == pytest.approx(td)
    assert design_shaper("ei", f, z).duration_s == pytest.approx(td)
    assert design_shaper("none", f, z).duration_s == 0.0
    with pytest.raises(InputError):
        design_shaper("zvd", -1.0, 0.1)


def test_fir_taps_positive_and_exact_on_grid():
    sh = design_shaper("zvd", 5.0, 0.0)  # impulses at 0, 0.1, 0.2 s: on a 100 Hz grid
    assert sh.fir_taps(0.01) == [(0, 0.25), (10, 0.5), (20, 0.25)]
    taps = design_shaper("zvd", 5.1, 0.12).fir_taps(0.01)
    assert all(w > 0 for _, w in taps) and sum(w for _, w in taps) == pytest.approx(1.0)


def test_auto_uses_the_model_mode_and_the_grid(space):
    sh = shaper_for(space, ShaperKind.AUTO, (0.0, 0.0), rate_hz=100.0)
    # the model's first bending mode at the straight servo-held pose (twin: 5.08 / 5.12 Hz)
    assert 4.5 < sh.mode_Hz < 5.7
    assert sh.duration_s == pytest.approx(round(sh.duration_s * 100) / 100, abs=1e-12)
    assert sh.duration_s <= 1.0 / (sh.mode_Hz * math.sqrt(1 - sh.damping_ratio**2)) + 1e-12
    assert abs(sh.frequency_Hz / sh.mode_Hz - 1) <= 0.05


def test_shaped_plans_same_end_states_and_limits(space):
    """600 random point-to-point moves at the full servo limits, shaped: same start and end states,
    every servo limit still holds after sampling, duration + the shaper's."""
    rng = np.random.default_rng(11)
    sh = design_shaper("zvd", 5.1, 0.12)
    settings = PlannerSettings(check_tensions=False)
    r_max = 0.95 * math.radians(14.6)
    for _ in range(600):
        a, b = (rng.uniform(0, r_max) * np.array([math.cos(p), math.sin(p)]) for p in rng.uniform(0, 2 * math.pi, 2))
        plain = plan_point_to_point(space, a, b, settings)
        shaped = plan_point_to_point(space, a, b, settings, shaper=sh)
        assert shaped.checks.ok, shaped.checks.violations
        tr, tp = shaped.trajectory, plain.trajectory
        assert np.allclose(tr.position[0], tp.position[0], atol=1e-12) and np.allclose(tr.position[-1], b, atol=1e-8)
        assert np.allclose(tr.velocity[[0, -1]], 0.0, atol=1e-9) and np.allclose(tr.acceleration[[0, -1]], 0.0, atol=1e-7)
        assert shaped.unshaped_duration_s + sh.duration_s <= tr.duration_s + 1e-9 < shaped.unshaped_duration_s + sh.duration_s + 0.01 + 1e-9
        for k in ("velocity", "acceleration", "jerk"):
            assert np.all(getattr(shaped.checks, f"fd_servo_{k}_rad_s" + {"velocity": "", "acceleration": "2", "jerk": "3"}[k])
                          <= getattr(plain.checks, f"fd_servo_{k}_rad_s" + {"velocity": "", "acceleration": "2", "jerk": "3"}[k]) * (1 + 1e-3) + 1e-9)  # fmt: skip


def test_streaming_fir_matches_offline_convolution(space):
    """The streaming FIR of a rest-to-rest move equals the offline convolution of the same Ruckig
    states on the grid, and adds exactly the shaper's duration (<= one mode period)."""
    sh = design_shaper("zvd", 5.0, 0.0)  # impulses on the 100 Hz grid
    target = (math.radians(10.0), 0.0)
    raw, shaped = StreamingPlanner(space), StreamingPlanner(space, shaper=sh)
    xs, ys = [], []
    for _ in range(80):
        xs.append(list(raw.step(*target)))
        ys.append(list(shaped.step(*target)))
    xs, ys = np.array(xs), np.array(ys)
    pad = np.vstack([np.zeros((20, 2)), xs])
    conv = 0.25 * pad[20:] + 0.5 * pad[10:-10] + 0.25 * pad[:-20]
    assert np.allclose(ys, conv, atol=1e-12)
    n_raw = int(np.argmax(np.all(np.abs(xs - target) < 1e-12, axis=1)))
    n_sh = int(np.argmax(np.all(np.abs(ys - target) < 1e-12, axis=1)))
    assert n_sh - n_raw == 20
    assert shaped.finished
