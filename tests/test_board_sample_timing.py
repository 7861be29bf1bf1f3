"""The two co-simulated boards (the Python emulator in lockstep, cauto_opt.drive.emulator; the firmware
under simavr, cauto_opt.cosim.simavr_plant) give the host the same samples of the same plant: each
sample carries the plant's state at its own board time, it reaches the host in the same cycle
relative to the commands, and each servo takes its new pulse at the same phase of the sample
grid: when its pulse ends in the PWM frame (the firmware's pwm.c outputs servo 1's pulse, then servo
2's, ...), so the 50 Hz ripple the servos' steps put into the IMU's readings is sampled at the same
phase by both boards. The simavr side is slow and skipped, with the reason, only where the firmware
cannot be built and simulated.
"""

from __future__ import annotations

import numpy as np
import pytest

from cauto_opt.drive.emulator import BoardEmulator, seal

RATE = 100.0


class _Recorder:
    """A plant that records each call ``(board time [us], pulses)`` and stays at rest."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, tuple[int, ...] | None]] = []

    def __call__(self, t_s, pulses):
        from cauto_opt.drive.sensors import PlantState

        self.calls.append((int(round(t_s * 1e6)), pulses))
        return PlantState.at_rest(4)


def test_emulator_servo_takes_its_pulse_when_the_pulse_ends():
    """Lockstep, 10 ms per P line, frames every 20 ms from board time 0. A frame at 20 ms with the
    pulses (1000, 1100, 1200, 1300) us after (1500, 1600, 1700, 1800): the slots are servo 1's pulse,
    then servo 2's, ... (firmware pwm.c), so servo i switches at 20 ms + the new widths of servos 1..i
    (21.0, 22.1, 23.3, 24.6 ms, closed form), the plant running the old pulses of the servos still
    to switch until then; the sample at 30 ms sees all four new."""
    plant = _Recorder()
    emu = BoardEmulator(link_timeout_ms=None, plant=plant, lockstep_period_s=1.0 / RATE)
    try:
        lines = ["H 0 3 4 50"] + [f"L {i} {i} 500 2500" for i in range(1, 5)]
        lines += ["P 5 1500 1600 1700 1800", "P 6 1000 1100 1200 1300", "P 7 1000 1100 1200 1300"]
        for text in lines:
            emu.handle(seal(text).encode("ascii"))
        assert all(r.startswith("A ") for r in emu.replies), emu.replies
    finally:
        emu.close()
    old, new = (1500, 1600, 1700, 1800), (1000, 1100, 1200, 1300)
    expected = [(20_000, old), (21_000, old), (22_100, (1000, 1600, 1700, 1800)),
                (23_300, (1000, 1100, 1700, 1800)), (24_600, (1000, 1100, 1200, 1800)), (30_000, new)]  # fmt: skip
    assert [c for c in plant.calls if 20_000 <= c[0] <= 30_000] == expected
    # the first frame (board time 0): the plant is limp until every servo has a pulse (servo 4 at 6.6 ms), then runs them from there
    assert [c for c in plant.calls if 0 < c[0] < 20_000] == [(10_000, old)]


def _case(backend: str):
    """The main case's short closed loop (the base rolled 5 deg, the correction ramping) without sensor
    noise: the samples, the cycle each is consumed in, the plant's states and its pulse switches."""
    from cauto_opt.analysis.modes import first_bending_mode
    from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension
    from cauto_opt.control.tilt import TiltController, tuning_rule
    from cauto_opt.cosim import closed_loop
    from cauto_opt.cosim.closed_loop import DisturbedPlant, run_case
    from cauto_opt.model.design import load_design

    d = load_design("larmbot")
    m = first_bending_mode(d)
    settings = tuning_rule(m.frequency_Hz, m.damping_ratio, RATE)
    pd = d.replace(bending_stiffness_Nm_per_rad=0.8 * d.bending_stiffness_Nm_per_rad, carried_mass_kg=1.2)
    states: list[tuple[float, ...]] = []
    calls: list[tuple[float, tuple | None]] = []
    consumed: list[tuple[int, int]] = []

    class Plant(DisturbedPlant):
        def __call__(self, t_s, pulses_us):
            calls.append((float(t_s), None if pulses_us is None else tuple(pulses_us)))
            return super().__call__(t_s, pulses_us)

        def state(self):
            s = super().state()
            states.append((s.time_s, *s.specific_force_m_s2, *s.angular_velocity_rad_s))
            return s

    class Controller(TiltController):
        cycles = 0

        def on_sample(self, acc, gyro, board_time_us=None):
            consumed.append((int(board_time_us), self.cycles))
            super().on_sample(acc, gyro, board_time_us)

        def cycle(self, *a, **k):
            Controller.cycles += 1
            return super().cycle(*a, **k)

    plant = Plant(pd, base_roll_deg=5.0)
    mp = pytest.MonkeyPatch()
    mp.setattr(closed_loop, "TiltController", Controller)
    try:
        r = run_case(d, plant, [(0.0, 0.0, 0.0)], 1.5, True, settings, space=stream_pretension(d, RATE, 0.5).space,
                     seed=3, speed_fraction=0.5, backend=backend, noise_scale=0.0)  # fmt: skip
    finally:
        mp.undo()
    assert r.backend == backend and r.link == "completed"
    return r, np.array(states), calls, np.array(consumed)


def _summary(r, states, calls, consumed) -> dict:
    """From 1.0 s of the schedule (the correction ramping) on: the sample's content against the plant's
    state at its board time, its age when the controller takes it, each servo's switch phase."""
    s = r.extra["samples"]
    t_from = float(r.time_s[int(1.0 * RATE)])
    sel = s[:, 0] >= t_from
    st = states[np.argsort(states[:, 0], kind="stable")]
    # the plant's last state at or before each sample's board time (its 1 ms steps)
    k = np.searchsorted(st[:, 0], s[sel, 0] + 1e-9, side="right") - 1
    acc_err = float(np.max(np.abs(s[sel, 1:4] - st[k, 1:4])))
    gyro_err = float(np.max(np.abs(s[sel, 4:7] - st[k, 4:7])))
    # the cycle each sample is consumed in: its age then (the cycle's time minus its board time)
    board_s = consumed[:, 0] / 1e6
    age = np.array([r.time_s[c] - b for b, c in zip(board_s, consumed[:, 1], strict=True) if c < len(r.time_s) and b >= t_from])
    phase0 = float(s[0, 0] % 0.01)
    switch = {ch: [] for ch in range(4)}
    for (t0, p0), (_, p1) in zip(calls[:-1], calls[1:], strict=True):
        if t0 >= t_from and p0 is not None and p1 is not None:
            for ch in range(4):
                if p1[ch] != p0[ch]:
                    switch[ch].append((t0 - phase0) % 0.02)
    return {"acc_err": acc_err, "gyro_err": gyro_err, "age_ms": (1e3 * age.min(), 1e3 * age.max()),
            "switch_ms": {ch: 1e3 * np.median(v) if v else np.nan for ch, v in switch.items()},
            "meas": r.u_meas, "time_s": r.time_s, "truth": r.truth}  # fmt: skip


ACC_LSB = 9.80665 / 16384.0  # +-2 g full scale [m/s^2]
GYRO_LSB = np.radians(1.0 / 131.0)  # +-250 deg/s full scale [rad/s]


@pytest.mark.slow
def test_both_boards_give_the_same_samples_of_the_same_plant():
    """Per board, from 1 s of the schedule on (no noise, no bias: the device models' quantisation
    only): every sample's acc and gyro equal the plant's state at its board time within one LSB
    plus the conversion's rounding; every sample is taken by the controller at the same age (the
    cycle's time minus its board time, within 1 ms): the emulator's at 0 (its sample of the period's
    end instant comes with the period's acknowledgement), the firmware's one period (the sample it
    reads 13 us into the period comes with that period's acknowledgement), a timing difference the
    boards still have; each servo switches to a new pulse at the
    same phase of the 20 ms frame relative to the sample grid within 1 ms on both boards (the
    firmware's frame starts about half a millisecond after its sample instant; the emulator's at it);
    and the fused estimate's error against the truth, largest while the correction ramps, within
    0.05 deg of each other."""
    from cauto_opt.drive.firmware import simulator

    why = simulator.simulator_problem()
    if why:
        pytest.skip(f"simavr sample-timing comparison SKIPPED: {why}")
    out = {b: _summary(*_case(b)) for b in ("python", "simavr")}
    est_err = {}
    for b, o in out.items():
        t = o["time_s"]
        tru = np.stack([np.interp(t, o["truth"][:, 0], o["truth"][:, i]) for i in (1, 2)], axis=1)
        k = np.arange(int(1.0 * RATE), len(t))
        est_err[b] = float(np.degrees(np.max(np.linalg.norm(o["meas"][k] - tru[k], axis=1))))
        print(b, {key: o[key] for key in ("acc_err", "gyro_err", "age_ms", "switch_ms")}, "estimate error [deg]", est_err[b])
    for b, o in out.items():
        assert o["acc_err"] <= 1.5 * ACC_LSB, b
        assert o["gyro_err"] <= 1.5 * GYRO_LSB, b
        assert o["age_ms"][1] - o["age_ms"][0] <= 1.0, (b, o["age_ms"])
    # the emulator's sample of a period's end instant comes with that period's acknowledgement; the
    # firmware's is read after the acknowledgement's period started: one period older when taken
    assert abs(out["python"]["age_ms"][0]) <= 1.0
    assert abs(out["simavr"]["age_ms"][0] - 1e3 / RATE) <= 1.0
    moved = [ch for ch in range(4) if np.isfinite(out["simavr"]["switch_ms"][ch])]  # the roll's correction: servos 2, 4
    assert len(moved) >= 2
    for ch in moved:
        assert abs(out["python"]["switch_ms"][ch] - out["simavr"]["switch_ms"][ch]) <= 1.0, ch
    assert abs(est_err["python"] - est_err["simavr"]) <= 0.05
