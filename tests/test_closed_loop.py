"""Closed-loop tilt control (cauto_opt.control.tilt) and its proof in the co-simulation against open loop
on the same commands (cauto_opt.cosim.closed_loop): plant with 1.2 kg carried instead of 0.8 kg, k_b
20 % below the host's design, the base rolled 5 deg. Seeded; the Python emulator as board in the fast
tests (the firmware under simavr in the slow ones)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cauto_opt.errors import InputError

RATE = 100.0


@pytest.fixture(scope="module")
def host():
    from cauto_opt.analysis.trajectory import planning_space
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    return d, planning_space(d)


@pytest.fixture(scope="module")
def plant_design(host):
    d, _ = host
    return d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)


@pytest.fixture(scope="module")
def settings():
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.control.tilt import tuning_rule
    from cauto_opt.model.design import load_design

    m = first_bending_mode(load_design("larmbot"))
    return tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)


# ---------------------------------------------------------------------------------------- units
def test_settings_refuse_bad_values_naming_the_field():
    from cauto_opt.control.tilt import ControllerSettings

    with pytest.raises(InputError, match="ki_per_s"):
        ControllerSettings(ki_per_s=-1.0)
    with pytest.raises(InputError, match="still_s"):
        ControllerSettings(still_s=0.0)
    with pytest.raises(InputError, match="acc_offset_m_s2"):
        ControllerSettings(acc_offset_m_s2=(0.0, math.nan, 0.0))


def test_loop_response_at_the_mode_is_the_closed_form():
    """Without latency |L(j w1)| = K_i / w1 / (2 zeta) (integrator times the resonance peak)."""
    from cauto_opt.control.tilt import _loop_response

    w1 = 2 * math.pi * 5.0
    val = abs(_loop_response(np.array([w1]), 3.0, 0.0, 5.0, 0.1, 0.0)[0])
    assert val == pytest.approx(3.0 / w1 / 0.2, rel=1e-12)


def test_tuning_rule_keeps_the_margin_targets(settings):
    from cauto_opt.control.tilt import GAIN_MARGIN_TARGET, PHASE_MARGIN_TARGET_DEG, loop_margins

    m = loop_margins(settings.ki_per_s, settings.mode_hz, settings.damping_ratio, settings.latency_s)
    assert m["gain_margin"] >= GAIN_MARGIN_TARGET and m["phase_margin_deg"] >= PHASE_MARGIN_TARGET_DEG
    # the largest such gain: 5 % more breaks a target
    m2 = loop_margins(1.05 * settings.ki_per_s, settings.mode_hz, settings.damping_ratio, settings.latency_s)
    assert m2["gain_margin"] < GAIN_MARGIN_TARGET or m2["phase_margin_deg"] < PHASE_MARGIN_TARGET_DEG
    assert settings.kp == 0.0


def test_estimator_follows_the_twin_with_its_own_gyro(host):
    """Gyro propagation alone (no accelerometer pull) against the twin's IMU site orientation, on a
    tilted base while the command ramps: the reference is MuJoCo's site frame itself."""
    from cauto_opt.control.tilt import TiltEstimator
    from cauto_opt.cosim.closed_loop import DisturbedPlant
    from cauto_opt.model.servo import pulse_widths_from_servo_angles

    d, space = host
    pl = DisturbedPlant(d, base_roll_deg=5.0)
    pl.prepare(pulse_widths_from_servo_angles(d, space.servo_angles(np.zeros(2)), quantise=False))
    est = TiltEstimator(0.0)
    est.reset(pl.state().specific_force_m_s2)
    dt = 0.001
    worst = 0.0
    for k in range(1, 800):
        u = (0.0, min(0.06 * k * dt, 0.04))
        st = pl(k * dt, pulse_widths_from_servo_angles(d, space.servo_angles(np.array(u)), quantise=False))
        est.update(st.angular_velocity_rad_s, st.specific_force_m_s2, dt)
        worst = max(worst, float(np.linalg.norm(np.array(est.bending_vector()) - np.array(pl.truth[-1][1:3]))))
    assert math.degrees(worst) < 0.01
    assert math.degrees(abs(pl.truth[-1][2])) > 2.0  # it did move (from -5 deg toward -2.7)


def test_integrator_holds_while_the_reference_moves_fast(host, settings):
    """Conditional integration, against the closed form of one cycle: the accelerometer reads 2 deg of
    tilt, so the error is clipped to 1 deg and each integrating cycle adds K_i dt 1 deg; a reference
    moving at twice integrate_max_rate_rad_s adds nothing, at half of it the full amount."""
    from dataclasses import replace

    from cauto_opt.control.tilt import MOVING_LAG_DEG, TiltController

    _, space = host
    w1 = 2 * math.pi * settings.mode_hz
    settings = replace(settings, settle_s=0.0)  # the hold after the move: tests/test_closed_loop_after_move.py
    assert settings.integrate_max_rate_rad_s == pytest.approx(math.radians(MOVING_LAG_DEG) * w1 / (2 * settings.damping_ratio))
    ctl = TiltController(space, settings)
    g, a = 9.80665, math.radians(2.0)
    acc, gyro = (g * math.sin(a), 0.0, g * math.cos(a)), (0.0, 0.0, 0.0)
    us = 0
    ref = [0.0, 0.0]

    def step():
        nonlocal us
        us += 10000
        ctl.on_sample(acc, gyro, us)
        ctl.cycle(tuple(ref))
        return math.hypot(*ctl.state.integrator)

    for _ in range(int(settings.still_s * RATE) + 1):
        step()
    per_cycle = settings.ki_per_s / RATE * math.radians(1.0)
    c0 = step()
    assert step() - c0 == pytest.approx(per_cycle, rel=1e-6)
    for fraction, expected in ((2.0, 0.0), (0.5, per_cycle)):
        v = fraction * settings.integrate_max_rate_rad_s
        ref[1] += v / RATE
        before = step()  # the first moving cycle
        ref[1] += v / RATE
        assert step() - before == pytest.approx(expected, abs=1e-12 if expected == 0 else 0.1 * per_cycle), fraction
        assert ctl.state.status.value == "closed"


# ---------------------------------------------------------------------------------------- co-simulation
def _case(host, plant_design, settings, closed, targets, duration, **kw):
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case

    d, space = host
    plant_kw = {k: kw.pop(k) for k in ("step_time_s", "step_kg") if k in kw}
    pl = DisturbedPlant(plant_design, base_roll_deg=5.0, **plant_kw)
    return run_case(d, pl, targets, duration, closed, settings, space=space, seed=3, noise_scale=1.0, bias_scale=0.0, **kw)


@pytest.fixture(scope="module")
def held_move(host, plant_design, settings):
    targets = [(0.0, 0.0, 0.0), (1.5, 0.08, 0.0)]
    return {c: _case(host, plant_design, settings, c, targets, 6.0, speed_fraction=0.5) for c in (False, True)}


def test_steady_state_tilt_error_closed_against_open_loop(held_move):
    """Moved at half speed to u = (0.08, 0) and held: closed loop <= 0.2 deg over the last 0.5 s of
    6 s; open loop keeps the base's 5 deg (plus the payload's and the stiffness's share)."""
    err = {c: r.tilt_error_deg()[r.window(5.5, 6.0)] for c, r in held_move.items()}
    print("tilt error [deg] (max, mean) open/closed:", {c: (float(e.max()), float(e.mean())) for c, e in err.items()})
    assert float(err[False].mean()) > 4.5
    assert float(err[True].max()) <= 0.2


def test_the_design_pretension_goes_slack_during_the_unshaped_move(held_move):
    """The failure the stream's pretension choice removes: at the design's 8 N a tendon of the heavier,
    softer plant goes slack during the unshaped move, open and closed loop alike (the host's own
    tension forecast of this move at 8 N is below zero too: tests/test_stream_pretension.py)."""
    for r in held_move.values():
        assert r.min_tension_N() <= 0.0


@pytest.fixture(scope="module")
def taut_space(host):
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension

    d, _ = host
    return stream_pretension(d, RATE, 0.5).space  # unshaped, as the cases stream


def test_no_slack_tendon_and_no_limit_violation(host, plant_design, settings, taut_space):
    """The same move at the pretension of the worst stick motion at half speed (the stream's choice):
    every tendon taut, no limit violated, open and closed loop; the closed loop still holds the tilt."""
    targets = [(0.0, 0.0, 0.0), (1.5, 0.08, 0.0)]
    d, _ = host
    for closed in (False, True):
        r = _case((d, taut_space), plant_design, settings, closed, targets, 6.0, speed_fraction=0.5)
        print("pretension", taut_space.commands.pretension_N, "min/max tension [N]:", r.min_tension_N(), r.max_tension_N())
        assert r.limit_violations() == [], r.limit_violations()
        assert r.min_tension_N() > d.tension_min_N
        if closed:
            assert float(r.tilt_error_deg()[r.window(5.5, 6.0)].max()) <= 0.2


def test_sensor_loss_falls_back_to_open_loop_without_a_jump(host, plant_design, settings):
    """IMU samples stop for 0.5 s, then go bad (NaN) for 0.5 s: the loop says so, holds its correction
    (the command moves by no more than in the cycles around it), then closes again."""
    targets = [(0.0, 0.0, 0.0)]
    for kind in ("stop", "bad"):
        r = _case(host, plant_design, settings, True, targets, 4.5, sensor_fault=(2.5, 3.0, kind))
        t = r.time_s
        lost = np.array([s == "sensor_lost" for s in r.status])
        assert lost[(t > 2.6) & (t < 3.0)].all(), kind
        assert not lost[t > 3.5].any(), kind
        du = np.degrees(np.linalg.norm(np.diff(r.u_cmd, axis=0), axis=1))
        assert float(du[(t[1:] > 2.45) & (t[1:] < 3.3)].max()) < 0.05, kind
        held = r.integrator[(t > 2.6) & (t < 3.0)]
        assert np.ptp(held, axis=0).max() == 0.0, kind
        assert r.limit_violations() == []


def test_payload_step_rejected_within_one_second(host, plant_design, settings, taut_space):
    """+0.3 kg added to the carried 1.2 kg mid-run (at 5 s, the pose held since the move's end), the
    same commands open and closed loop. The pose (0, -0.2) rad bends the top toward the base's roll, so
    the gravity torque and with it the step's sag are large: open loop the step shifts the held tilt by
    more than 0.1 deg (the size of the disturbance, measured on the same plant); closed loop the error
    is at most 0.2 deg from 1 s after the step to the end of the run (2 s after it), and every tendon
    stays taut within the limits (the pretension of the worst half-speed stick motion)."""
    targets = [(0.0, 0.0, 0.0), (1.5, 0.0, -0.2)]
    d, _ = host
    t_step = 5.0
    res = {c: _case((d, taut_space), plant_design, settings, c, targets, 7.0, speed_fraction=0.5, step_time_s=t_step, step_kg=0.3)
           for c in (False, True)}  # fmt: skip
    e = {c: r.tilt_error_deg() for c, r in res.items()}
    before = {c: r.window(t_step - 0.5, t_step - 0.01) for c, r in res.items()}
    after = {c: r.window(t_step + 1.0, 7.0) for c, r in res.items()}
    shift = float(e[False][after[False]].mean() - e[False][before[False]].mean())
    closed = res[True]
    peak = float(e[True][closed.window(t_step, t_step + 1.0)].max())
    settle = closed.truth_time[(closed.truth_time >= t_step) & (e[True] > 0.2)]
    print(f"payload step: open-loop shift {shift:.3f} deg; closed loop before {e[True][before[True]].max():.3f}, "
          f"peak {peak:.3f}, from 1 s after {e[True][after[True]].max():.3f} deg, last above 0.2 deg at "
          f"{(float(settle[-1]) - t_step) if settle.size else None} s after the step")  # fmt: skip
    assert shift > 0.1  # the step is a disturbance the goal can see
    assert peak > float(e[True][before[True]].max())  # and the closed loop sees it
    assert float(e[True][after[True]].max()) <= 0.2
    for r in res.values():
        assert r.limit_violations() == [], r.limit_violations()
        assert r.min_tension_N() > d.tension_min_N
