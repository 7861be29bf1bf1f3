"""Co-simulation: the device models at register level against the datasheet formulas, the servo power
model against its closed form, the twin plant (rest reads +g and the twin's own statics tensions, a
pulse step slews at the servo's speed limit), the emulator's lockstep clock and sample lines (parsed
by protocol.parse_board_line, not by the emulator), --plant-design, the speed (at least real time),
and the firmware under simavr as the co-simulated board (skipped where simavr is not installed)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cauto_opt.drive import protocol
from cauto_opt.drive.sensors import HX711, INA219, MPU6050, PlantState, SensorSuite, ServoPowerModel
from cauto_opt.model.design import PRESETS

DESIGN = PRESETS["larmbot"]
G = protocol.STANDARD_GRAVITY


def _rng():
    return np.random.default_rng(0)


def test_mpu6050_registers_ideal_device():
    m = MPU6050(_rng(), noise_scale=0.0, bias_scale=0.0)
    assert m.read(MPU6050.WHO_AM_I) == b"\x68"
    m.update((1.0, -2.0, G), (0.1, -0.2, 0.3))
    assert m.raw() == (0,) * 6  # asleep after power-up (PWR_MGMT_1 = 0x40)
    for reg, v in protocol.MPU6050_INIT.items():
        m.write(reg, bytes((v,)))
    m.update((1.0, -2.0, G), (0.1, -0.2, 0.3))
    want_a = [round(a / G * 16384) for a in (1.0, -2.0, G)]
    want_g = [round(math.degrees(w) * 131) for w in (0.1, -0.2, 0.3)]
    assert m.raw() == (*want_a, *want_g)
    assert m.read(0x3B, 2) == (want_a[0] & 0xFFFF).to_bytes(2, "big")  # big-endian, auto-increment below
    assert m.read(0x3D, 2) == (want_a[1] & 0xFFFF).to_bytes(2, "big")
    m.update((0.0, 0.0, 5 * G), (0.0, 0.0, 0.0))
    assert m.raw()[2] == 32767  # saturates at +-2 g
    m.write(MPU6050.ACCEL_CONFIG, b"\x08")  # +-4 g: 8192 LSB/g
    m.update((0.0, 0.0, G), (0.0, 0.0, 0.0))
    assert m.raw()[2] == 8192


def test_mpu6050_noise_and_bias_magnitudes():
    m = MPU6050(np.random.default_rng(1))
    m.write(MPU6050.PWR_MGMT_1, b"\x01")
    acc = []
    for _ in range(4000):
        m.update((0.0, 0.0, G), (0.0, 0.0, 0.0))
        acc.append(m.raw()[:3])
    sd = np.std(np.array(acc) / 16384 * G, axis=0)
    want = 400e-6 * G * math.sqrt(44.0)  # datasheet density over the 44 Hz filter
    assert np.allclose(sd, want, rtol=0.15)


def test_ina219_registers_follow_the_datasheet_equations():
    ina = INA219(_rng(), noise_scale=0.0, bias_scale=0.0)
    ina.update(6.0, 0.5)
    assert int.from_bytes(ina.read(INA219.CURRENT), "big") == 0  # calibration 0 after power-up
    ina.write(INA219.CALIBRATION, protocol.INA219_CALIBRATION)
    ina.update(5.952, 0.5)
    shunt = int.from_bytes(ina.read(INA219.SHUNT), "big", signed=True)
    bus = int.from_bytes(ina.read(INA219.BUS), "big")
    cur = int.from_bytes(ina.read(INA219.CURRENT), "big", signed=True)
    pwr = int.from_bytes(ina.read(INA219.POWER), "big")
    assert shunt == round(0.5 * 0.1 / 10e-6)
    assert bus >> 3 == round(5.952 / 0.004) and bus & 0x2  # CNVR set
    assert cur == math.trunc(shunt * protocol.INA219_CALIBRATION / 4096)
    assert pwr == math.trunc(cur * (bus >> 3) / 5000)
    assert protocol.current_A(cur) == pytest.approx(0.5, abs=protocol.INA219_CURRENT_LSB_A)
    assert protocol.bus_voltage_V(bus) == pytest.approx(5.952, abs=0.004)
    assert protocol.power_W(pwr) == pytest.approx(0.5 * 5.952, abs=2 * protocol.INA219_POWER_LSB_W)
    assert not int.from_bytes(ina.read(INA219.BUS), "big") & 0x2  # reading power cleared CNVR


def test_hx711_shifts_out_24_bit_twos_complement():
    cell = HX711(_rng(), noise_scale=0.0, bias_scale=0.0)
    cell.update(-3.0)
    bits = cell.shift_out()
    assert len(bits) == 25 and bits[-1] == 1 and bits[0] == 1  # negative: MSB set; the 25th pulse (gain 128)
    word = int("".join(map(str, bits[:24])), 2)
    counts = word - (1 << 24)
    assert protocol.tension_N(counts) == pytest.approx(-3.0, abs=protocol.LOADCELL_N_PER_COUNT)


def test_servo_power_model_closed_form():
    pm = ServoPowerModel()
    tau, w = [0.2, 0.1, 0.0, 0.3], [2.0, -1.0, 0.0, 0.0]
    p = [2.4 * (t / 0.44) ** 2 + max(t * x, 0.0) for t, x in zip(tau, w, strict=True)]
    assert pm.servo_power_W(tau, w) == pytest.approx(p)
    v, i, pw = pm.bus(tau, w)
    assert i == pytest.approx(4 * 0.010 + sum(p) / v, rel=1e-9)
    assert v == pytest.approx(6.0 - 0.05 * i, rel=1e-9) and pw == pytest.approx(v * i)


def test_suite_is_seeded():
    st = PlantState(0.0, (0.1, 0.0, G), (0.01, 0.0, 0.0), (5.0,) * 4, (0.05,) * 4, (0.0,) * 4)
    runs = []
    for seed in (7, 7, 8):
        s = SensorSuite(seed=seed, load_cells=4)
        s.configure()
        out = []
        for _ in range(5):
            s.update(st)
            out.append(s.raw())
        runs.append(out)
    assert runs[0] == runs[1] and runs[0] != runs[2]


@pytest.fixture(scope="module")
def plant():
    from cauto_opt.cosim.plant import TwinPlant

    return TwinPlant(DESIGN)


def test_plant_at_rest_reads_g_and_the_twin_statics_tensions(plant):
    from cauto_opt.twin.statics import twin_statics

    pulses = (1582, 1582, 1582, 1582)
    plant.prepare(pulses)
    st = plant(0.05, pulses)
    assert np.linalg.norm(st.specific_force_m_s2) == pytest.approx(G, rel=1e-3)
    assert np.allclose(st.angular_velocity_rad_s, 0.0, atol=1e-3)
    ref = twin_statics(DESIGN, servo_angles_rad=plant.angles_from_pulses(pulses), twin=plant.twin)
    assert np.allclose(st.tensions_N, ref.tensions, rtol=1e-3, atol=1e-3)
    assert st.servo_torques_Nm == pytest.approx(tuple(t * DESIGN.spool_radius_m for t in st.tensions_N))


def test_plant_servo_slews_at_its_speed_limit(plant):
    pulses = (1582, 1582, 1582, 1582)
    plant.prepare(pulses)
    start = plant.setpoint_rad.copy()
    far = (1582 + 300, 1582, 1582, 1582)
    plant(0.02, far)  # 20 steps of 1 ms toward a target far away
    assert plant.setpoint_rad[0] - start[0] == pytest.approx(DESIGN.servo_max_velocity_rad_s * 0.02, rel=1e-9)
    assert np.array_equal(plant.setpoint_rad[1:], start[1:])


def test_emulator_lockstep_samples_parse_independently(plant):
    from cauto_opt.drive.emulator import BoardEmulator

    plant.prepare((1582,) * 4)
    emu = BoardEmulator(sensors=SensorSuite(seed=1), plant=plant, lockstep_period_s=0.02)
    try:
        board = emu.board
        for line in (b"H 0 3 4 50", b"L 1 1 900 2200", b"L 2 2 900 2200", b"L 3 3 900 2200", b"L 4 4 900 2200"):
            body = line.decode()
            emu.handle((body + "*" + protocol.checksum(body)).encode())
        assert emu.replies[0].startswith("A 0 3 4 imu+ina*") and board.state == "run"
        for k in range(5):
            body = f"P {5 + k} 1582 1582 1582 1582"
            emu.handle((body + "*" + protocol.checksum(body)).encode())
    finally:
        emu.close()
    samples = [protocol.parse_board_line((r + "\n").encode(), sensors=protocol.SensorSet(True, True)) for r in emu.replies if r[0] == "D"]
    # 5 periods of 20 ms at 100 Hz: the samples at 0, 10, ..., 100 ms
    assert [s.board_time_us for s in samples] == list(range(0, 100_001, 10_000))
    assert [s.counter for s in samples] == list(range(11))
    assert all(np.linalg.norm(s.acc_m_s2) == pytest.approx(G, rel=0.02) for s in samples)
    assert emu.clock_us == 100_000
    acks = [r for r in emu.replies if r[0] == "A"]
    assert len(acks) == 10  # every line acknowledged after its period's samples


def _plan_csv(tmp_path, seconds=1.0):
    t = np.arange(0.0, seconds, 0.01)
    p = tmp_path / "rest.csv"
    p.write_text("time_s,servo1_deg,servo2_deg,servo3_deg,servo4_deg\n" + "".join(f"{x:.6f},97.38,97.38,97.38,97.38\n" for x in t))
    return str(p)


def _stream(capsys, *argv):
    from cauto_opt.cli.main import main

    rc = main(["stream", *argv, "--report-json"])
    cap = capsys.readouterr()
    return rc, json.loads(cap.out) if cap.out.strip() else None, cap.err


def test_plant_design_builds_the_plant_and_is_recorded(tmp_path, capsys):
    from cauto_opt.drive.record import design_sha256

    plant_file = tmp_path / "stiff.json"
    plant_file.write_text(json.dumps({"preset": "larmbot", "bending_stiffness_Nm_per_rad": 1.9}))
    rec = tmp_path / "r.csv"
    rc, out, err = _stream(capsys, "--port", "sim", "--sim", "python", "--plan", _plan_csv(tmp_path), "--record", str(rec),
                           "--plant-design", str(plant_file), "--no-realtime", "--still-s", "0.2")  # fmt: skip
    assert rc == 0, (out, err)
    head = [ln for ln in rec.read_text().splitlines() if ln.startswith("#")]
    plant_hash = out["sim"]["plant_design_sha256"]
    assert f"# plant_design_sha256: {plant_hash}" in head and plant_hash != design_sha256(DESIGN)
    assert f"# design_sha256: {design_sha256(DESIGN)}" in head
    # at least real time: the simulation's own cost (board, devices, plant) against the simulated time
    assert out["cosim"]["simulated_s"] == pytest.approx(out["frames_acknowledged"] * 0.01)
    assert out["cosim"]["realtime_factor"] > 1.0, out["cosim"]


def test_plant_design_needs_the_simulated_board(capsys):
    rc, _, err = _stream(capsys, "--port", "/dev/null", "--plant-design", "larmbot")
    assert rc == 2 and "--plant-design" in err and "--port sim" in err


def test_simavr_board_as_the_cosimulated_board(tmp_path, capsys):
    from cauto_opt.drive.firmware import simulator

    why = simulator.simulator_problem()
    if why:
        pytest.skip(f"simavr co-simulation SKIPPED: {why}")
    rec = tmp_path / "s.csv"
    rc, out, err = _stream(capsys, "--port", "sim", "--sim", "simavr", "--plan", _plan_csv(tmp_path, 0.6), "--record", str(rec),
                           "--no-realtime", "--still-s", "0.2", "--sim-sensors", "imu+ina")  # fmt: skip
    assert rc == 0, (out, err)
    assert out["sim"]["backend"] == "simavr" and out["samples"]["garbled"] == 0
    from cauto_opt.calibration.log import read_log

    log = read_log(DESIGN, rec)
    text = rec.read_text()
    cols = next(ln for ln in text.splitlines() if ln.startswith("time_s")).split(",")
    rows = [ln.split(",") for ln in text.splitlines() if ln[:1].isdigit()]
    acc = np.array([[float(r[cols.index(c)]) for c in ("acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2")] for r in rows])
    # the firmware read the twin's IMU through the harness's registers: +g at rest (bias within 0.1 g)
    assert np.allclose(np.linalg.norm(acc, axis=1), G, rtol=0.1)
    assert log.time_s.size >= 50
    bus = np.array([float(r[cols.index("bus_V")]) for r in rows])
    assert np.all((bus > 5.5) & (bus < 6.1))


@pytest.mark.slow
def test_simavr_cosimulated_recording_is_deterministic_for_a_seed(tmp_path, capsys):
    """The firmware under simavr in lockstep: the same plan and sensor seed give the same recording,
    byte for byte but its start time (the harness runs on simulated cycles only)."""
    from cauto_opt.drive.firmware import simulator

    why = simulator.simulator_problem()
    if why:
        pytest.skip(f"simavr co-simulation SKIPPED: {why}")
    plan = _plan_csv(tmp_path, 0.6)
    texts = []
    for name in ("a", "b"):
        rec = tmp_path / f"{name}.csv"
        rc, out, err = _stream(capsys, "--port", "sim", "--sim", "simavr", "--plan", plan, "--record", str(rec), "--sensor-seed", "5",
                               "--no-realtime", "--still-s", "0.2", "--sim-sensors", "imu+ina")  # fmt: skip
        assert rc == 0, (out, err)
        assert out["sim"]["backend"] == "simavr" and out["record"]["rows"] > 50
        texts.append([ln for ln in rec.read_text().splitlines() if not ln.startswith("# start_utc:")])
    assert texts[0] == texts[1]
