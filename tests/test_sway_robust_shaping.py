"""A robust shaper on the residual-sway case of test_closed_loop_margins (the Python emulator as board,
seeded): the plant carries 1.2 kg with k_b 20 % low, so its first bending mode (about 3.9 Hz) is well
below the host's (about 5.1 Hz) that ``shaper_for(space, "auto")`` cancels (ZVD, its period rounded
down to the 100 Hz grid: about 5.3 Hz). An EI shaper (``shaper_for(space, "ei", mode_hz=...)``)
designed between the two modes keeps both within its 5 % residual band and brings the top's sway in
the second after a full-speed move under 1 mm, with every tendon taut and the move about 0.04 s
longer."""

from __future__ import annotations

import math

import numpy as np
import pytest

RATE = 100.0  # as test_closed_loop_margins
MOVE = [(0.0, 0.0, 0.0), (1.5, 0.08, 0.0)]


def _robust_mode(host_design, space, plant_design):
    """The EI's design point: the geometric mean of the host's first bending mode (the one ``auto``
    uses) and the derated plant's, the damping ratio their mean."""
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.shaping import mode_for_shaping

    f_h, z_h = mode_for_shaping(space, (0.0, 0.0))
    mp = first_bending_mode(plant_design)
    return (f_h, z_h), (mp.frequency_Hz, mp.damping_ratio), (math.sqrt(f_h * mp.frequency_Hz), 0.5 * (z_h + mp.damping_ratio))


@pytest.fixture(scope="module")
def designs():
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    plant = d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)
    return d, planning_space(d), plant


def test_ei_between_the_modes_covers_both_and_auto_misses_the_plant(designs):
    """Closed form (residual_vibration, Singer & Seering 1990): the EI designed at the geometric mean
    of the two modes leaves at most its tolerance EI_VTOL (5 %) at either mode; the auto shaper leaves
    more than 10 % at the plant's."""
    from cauto_opt.analysis.trajectory.shaping import EI_VTOL, residual_vibration, shaper_for

    d, space, plant = designs
    host_mode, plant_mode, (f, z) = _robust_mode(d, space, plant)
    ei = shaper_for(space, "ei", (0.0, 0.0), f, z)
    auto = shaper_for(space, "auto", (0.0, 0.0), None, None, RATE)
    v_ei = [float(residual_vibration(ei.times_s, ei.amplitudes, fm, zm)) for fm, zm in (host_mode, plant_mode)]
    v_auto = float(residual_vibration(auto.times_s, auto.amplitudes, *plant_mode))
    print("modes host, plant, EI design [Hz]:", host_mode[0], plant_mode[0], f, "EI residual at host, plant:", v_ei,
          "auto's at the plant:", v_auto)  # fmt: skip
    assert max(v_ei) <= EI_VTOL + 1e-3
    assert v_auto > 0.10


@pytest.mark.slow
def test_ei_between_the_modes_meets_the_sway_goal_after_a_full_speed_move(designs):
    """The test_closed_loop_margins case (closed loop, full speed, the stream's pretension for the
    shaper, seed 3) with the EI between the modes: the top's sway in the second after the reference
    stops is at most 1 mm by CaseResult.sway_after_m, and also with the moving average taken over
    one period in time (the plant's steps, split at the servos' pulse ends, are not uniform: the
    truth resampled to 1 ms); no tendon slack, no limit violated; the shaper at most 0.05 s longer
    than auto's."""
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.cosim.closed_loop import DisturbedPlant, residual_sway_m, run_case

    d, space0, plant = designs
    _, plant_mode, (f, z) = _robust_mode(d, space0, plant)
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)

    def make(space):
        return shaper_for(space, "ei", (0.0, 0.0), f, z)

    space = stream_pretension(d, RATE, 1.0, shaper_for=make).space
    sh = make(space)
    auto = shaper_for(space, "auto", (0.0, 0.0), None, None, RATE)
    r = run_case(d, DisturbedPlant(plant, base_roll_deg=5.0), MOVE, 6.0, True, settings, space=space, seed=3,
                 shaper=sh, speed_fraction=1.0)  # fmt: skip
    moving = np.nonzero(np.linalg.norm(np.diff(r.u_ref, axis=0), axis=1) > 0)[0]
    t_end = float(r.time_s[moving[-1] + 1])
    sway = r.sway_after_m(t_end, plant_mode[0], 1.0)
    t = r.truth_time
    tu = np.arange(t[0], t[-1], 1e-3)
    pu = np.stack([np.interp(tu, t, r.truth[:, 5 + i]) for i in range(3)], axis=1)
    sway_u = residual_sway_m(tu, pu, plant_mode[0], t_end, 1.0)
    print("EI", sh.summary(), "sway [mm]", sway * 1e3, "time-uniform", sway_u * 1e3, "min tension [N]", r.min_tension_N(),
          "move", float(r.time_s[moving[0]]), "-", t_end, "s")  # fmt: skip
    assert r.limit_violations() == [], r.limit_violations()
    assert r.min_tension_N() > 0.0
    assert sway <= 1e-3 and sway_u <= 1e-3
    assert sh.duration_s - auto.duration_s <= 0.05
