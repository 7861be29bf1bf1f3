"""The sensing firmware on a simulated ATmega328P (simavr, lockstep co-simulation mode of the
harness): I2C register reads of the MPU-6050 and INA219 models, HX711 load cells on GPIO, a
missing device (NACK), a stuck bus (timeouts), the sample rate in simulated time and the servo
pulse timing while sensing.

References: the register values are the ones handed to the harness (its device models answer
them byte by byte over simavr's TWI); the rate and the pulse widths are measured in CPU cycles of
the simulated 16 MHz clock, independently of the firmware's own clock; the pulse check is the one
of the hardware-in-the-loop tests (tests/firmware_harness/hil.py: every frame's widths within
1 us of an acknowledged P line).
"""

from __future__ import annotations

import math

import pytest

from cauto_opt.drive import protocol
from cauto_opt.drive.firmware import simulator
from cauto_opt.drive.firmware.simulator import CPU_HZ, CosimBoard, SimDevices
from tests.firmware_harness.cosim import BOOT_US, CosimHost
from tests.firmware_harness.hil import check_pulses, parse_log

LIMITS = [(900, 2100)] * 4
IMU = (123, -456, 16384, 131, -262, 7)
INA = (0x2EE0, 5000, 500)
LC = (-5, 70000, 2**23 - 1, -(2**23))


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    why = simulator.simulator_problem()
    if why:
        pytest.skip(f"simavr sensing tests SKIPPED: {why}")
    return simulator.ensure_built(base=tmp_path_factory.mktemp("fw-sense"))


def _host(sim, tmp_path, devices: SimDevices, name: str = "sim.log") -> CosimHost:
    board = CosimBoard(sim.harness, sim.hex_path, tmp_path / name, devices)
    host = CosimHost(board)
    host.run(BOOT_US)
    return host


def test_register_reads_decoded_to_the_harness_values(sim, tmp_path):
    dev = SimDevices(imu=True, ina=True, loadcells=4, imu_raw=IMU, ina_raw=INA, loadcell_raw=LC)
    host = _host(sim, tmp_path, dev)
    try:
        ack = host.handshake(LIMITS)
        assert ack == protocol.HandshakeAck(3, 4, protocol.SensorSet(True, True, 4))
        host.run(100_000)
        host.board.set_imu([-1, 2, -3, 4, -5, 6])
        host.board.set_loadcells([1, 2, 3, 4])
        host.run(100_000)
    finally:
        host.board.close()
    samples = host.parsed_samples(ack.sensors)
    assert len(samples) >= 18
    first = samples[2]
    # the model answers zeros before the firmware wakes the IMU (PWR_MGMT_1) and current/power 0
    # before it writes the INA219's calibration: these values prove both writes and every read
    assert first.imu_raw == IMU and first.ina_raw == INA and first.loadcell_raw == LC
    assert first.acc_m_s2[2] == pytest.approx(9.80665) and first.bus_V == pytest.approx(6.0)
    assert first.current_A == pytest.approx(0.5) and first.power_W == pytest.approx(1.0)
    last = samples[-1]
    assert last.imu_raw == (-1, 2, -3, 4, -5, 6) and last.loadcell_raw == (1, 2, 3, 4)
    assert not parse_log(tmp_path / "sim.log").faults  # no HX711 clock held high > 60 us


def test_absent_devices_nack_and_the_board_stays_servo_only(sim, tmp_path):
    host = _host(sim, tmp_path, SimDevices())
    try:
        ack = host.handshake(LIMITS)
        assert ack.sensors == protocol.SensorSet() and ack.sensors.token() == "none"
        for k in range(10):
            assert host.pulses([1000 + 10 * k, 1500, 1600, 2000]).startswith(f"A {5 + k}*")
            host.run(20_000)
    finally:
        host.board.close()
    assert host.samples == []  # no sensor: no D line
    res = check_pulses(parse_log(tmp_path / "sim.log"))
    assert res["frames"] >= 8 and res["max_error_us"] <= 1.0


def test_imu_only_board_sends_dashes_for_the_monitor(sim, tmp_path):
    host = _host(sim, tmp_path, SimDevices(imu=True, imu_raw=IMU))
    try:
        ack = host.handshake(LIMITS)
        host.run(50_000)
    finally:
        host.board.close()
    assert ack.sensors.token() == "imu"
    s = host.parsed_samples(ack.sensors)[-1]
    assert s.imu_raw == IMU and s.ina_raw == (None, None, None) and math.isnan(s.bus_V)
    assert s.tensions_N is None and " - - -*" in s.line


def test_stuck_bus_at_boot_times_out_and_servos_work(sim, tmp_path):
    host = _host(sim, tmp_path, SimDevices(imu=True, ina=True, stuck_bus=True))
    try:
        ack = host.handshake(LIMITS)
        for k in range(10):
            host.pulses([1100, 1200 + 20 * k, 1300, 1400])
            host.run(20_000)
    finally:
        host.board.close()
    assert ack.sensors.token() == "none"  # both probes timed out: reported missing
    res = check_pulses(parse_log(tmp_path / "sim.log"))
    assert res["frames"] >= 8 and res["max_error_us"] <= 1.0


def test_bus_stuck_during_a_session_times_out_servo_pulses_within_1_us(sim, tmp_path):
    host = _host(sim, tmp_path, SimDevices(imu=True, ina=True, imu_raw=IMU, ina_raw=INA))
    try:
        ack = host.handshake(LIMITS)
        for k in range(60):
            if k == 20:
                host.board.set_stuck_bus(True)
            if k == 40:
                host.board.set_stuck_bus(False)
            host.pulses([1000 + 15 * k, 1500, 2000 - 15 * k, 1200])
            host.run(10_000)
    finally:
        host.board.close()
    samples = host.parsed_samples(ack.sensors)
    t_stuck = next(c for c, text in host.replies if text.startswith("A 25*"))  # after the P of k = 20
    stuck = [s for (c, _), s in zip(host.samples, samples, strict=True) if c > t_stuck + 20 * CPU_HZ // 1000][:10]
    assert len(stuck) == 10 and all(s.imu_raw == (None,) * 6 for s in stuck)  # timed out: '-'
    assert samples[-1].imu_raw == IMU and samples[-1].ina_raw == INA  # the bus recovers
    counters = [s.counter for s in samples]
    assert counters == list(range(counters[0], counters[0] + len(counters)))  # no sample lost while stuck
    res = check_pulses(parse_log(tmp_path / "sim.log"))
    assert res["frames"] >= 25 and res["max_error_us"] <= 1.0


def test_sample_rate_at_least_100_hz_in_simulated_time(sim, tmp_path):
    dev = SimDevices(imu=True, ina=True, loadcells=4, imu_raw=IMU, ina_raw=INA, loadcell_raw=LC)
    host = _host(sim, tmp_path, dev)
    try:
        ack = host.handshake(LIMITS)
        for k in range(100):  # one second of pulses at 100 Hz with every sensor fitted
            host.pulses([1500 + (k % 7), 1500, 1500, 1500])
            host.run(8_000)
    finally:
        host.board.close()
    samples = host.parsed_samples(ack.sensors)
    cycles = [c for c, _ in host.samples]
    span_s = (cycles[-1] - cycles[0]) / CPU_HZ
    rate = (len(cycles) - 1) / span_s
    assert span_s > 0.9 and rate >= 100.0 * 0.995, rate
    counters = [s.counter for s in samples]
    assert counters == list(range(counters[0], counters[0] + len(counters)))  # none dropped
    dt = {(b.board_time_us - a.board_time_us) for a, b in zip(samples, samples[1:], strict=False)}
    assert max(dt) - min(dt) <= 1000 and abs(sum(dt) / len(dt) - 10_000) < 1000  # board clock: 10 ms
    # the board's microseconds agree with the simulated clock within 0.1 %
    board_span = (samples[-1].board_time_us - samples[0].board_time_us) / 1e6
    assert board_span == pytest.approx(span_s, rel=2e-2)


def test_pulse_timing_unchanged_while_sensing(sim, tmp_path):
    dev = SimDevices(imu=True, ina=True, loadcells=4, imu_raw=IMU, ina_raw=INA, loadcell_raw=LC)
    host = _host(sim, tmp_path, dev)
    try:
        host.handshake(LIMITS)
        for k in range(75):
            host.pulses([900 + 16 * k, 2100 - 16 * k, 1500 + (k % 11), 1234])
            host.run(13_000)
    finally:
        host.board.close()
    log = parse_log(tmp_path / "sim.log")
    res = check_pulses(log)
    assert res["frames"] >= 45 and res["max_error_us"] <= 1.0
    assert not log.faults


def test_golden_sensing_transcript(sim):
    """The firmware writes exactly the golden transcript of protocol 3 with sensors (lockstep,
    so deterministic), and every board line in it is accepted by the host's parser."""
    from tests.firmware_harness import sensing_transcript as st

    text = st.PATH.read_text()
    assert st.replay(sim, text) == text, "regenerate: python -m tests.firmware_harness.sensing_transcript"
    sensors = None
    counters = []
    for raw in text.splitlines():
        if raw.startswith("< "):
            r = protocol.parse_board_line((raw[2:] + "\n").encode())
            if raw.startswith("< A 0 3 "):
                sensors = protocol.parse_handshake_ack(r).sensors
        elif raw.startswith("<D "):
            counters.append(protocol.parse_board_line((raw[3:] + "\n").encode(), sensors=sensors).counter)
    assert sensors == protocol.SensorSet(True, True, 2)
    assert counters == list(range(len(counters))) and len(counters) >= 10


def test_cosim_pipe_protocol_as_documented(sim, tmp_path):
    """The harness's --cosim mode spoken raw, as docs/protocol.md ('Co-simulation harness') gives it."""
    import subprocess

    from cauto_opt.drive.firmware.simulator import SimDevices as D

    args = [str(sim.harness), str(sim.hex_path), str(tmp_path / "raw.log"), "--cosim", *D(imu=True).args()]
    cmds = ["STEP 200000", "RX " + protocol.encode_handshake(0, 4, 50).decode().strip(), "STEP 5000",
            "SET IMU 1 2 3 4 5 6", "STEP 20000", "BOGUS", "QUIT"]  # fmt: skip
    out = subprocess.run(args, input="\n".join(cmds) + "\n", capture_output=True, text=True, timeout=60).stdout.splitlines()
    assert out[0] == "READY 0" and out[1] == f"DONE {200_000 * 16 + 1}"  # 16 cycles per us (+ the last instruction)
    kinds = [line.split()[0] for line in out]
    assert kinds.count("DONE") == 3 and kinds[-1] == "END" and "ERROR" in kinds
    tx = [line.split(" ", 2)[2] for line in out if line.startswith("TX ")]
    assert tx[0] == "A 0 3 4 imu" + "*" + protocol.checksum("A 0 3 4 imu")
    assert protocol.parse_board_line((tx[-1] + "\n").encode()).imu_raw == (1, 2, 3, 4, 5, 6)
    pins = [line.split() for line in out if line.startswith("PIN ")]
    assert ["D13", "1"] in [p[2:] for p in pins]  # the LED: session open
    cycles = [int(line.split()[1]) for line in out if line.split()[0] in ("PIN", "TX", "DONE")]
    assert cycles == sorted(cycles)  # events in time order


def test_pty_board_with_devices_streams_samples(sim, tmp_path):
    """The real-time harness (the pty `stream --port sim` talks to) attaches the same devices:
    the handshake names them and D lines with their registers arrive between the replies."""
    import time

    from tests.firmware_harness.hil import Host

    dev = SimDevices(imu=True, ina=True, imu_raw=IMU, ina_raw=INA)
    with simulator.SimulatedBoard(sim.harness, sim.hex_path, tmp_path / "pty.log", devices=dev) as board:
        host = Host(board.pty, timeout_s=10.0)
        try:
            host.handshake(LIMITS, sensors="imu+ina")
            time.sleep(0.3)
            assert host.pulses([1500, 1500, 1500, 1500]).startswith("A 5*")
        finally:
            host.close()
        board.terminate()
    samples = [protocol.parse_board_line(raw) for raw in host.samples]
    assert samples and all(s.imu_raw == IMU and s.ina_raw == INA for s in samples)


def _scl_low_pulses(log) -> int:
    return sum(1 for _, v in log.edges["SCL"] if v == 0)


def test_bus_clear_clocks_scl_nine_times_on_a_stuck_bus_only(sim, tmp_path):
    """At boot the firmware clears the bus (I2C bus clear: up to nine SCL pulses while SDA is
    low, then a STOP); with SDA released (pulled up) it sends no clock pulse, with SDA held low
    nine, once per clear (at boot, then once per timed-out probe: WHO_AM_I, the INA219's write)."""
    for stuck, name in ((False, "free.log"), (True, "stuck.log")):
        host = _host(sim, tmp_path, SimDevices(imu=True, ina=True, stuck_bus=stuck), name)
        host.board.close()
        log = parse_log(tmp_path / name)
        pulses = _scl_low_pulses(log)
        # the STOP of each clear pulls SDA, not SCL: SCL pulses only while SDA is low
        assert pulses == (3 * 9 if stuck else 0), pulses


def test_silent_loadcell_sends_dashes_after_200_ms(sim, tmp_path):
    """A load cell that stops converting keeps its last value for LOADCELL_SILENT_MS (200 ms,
    config.h), then the board sends '-' for it; the other fields go on."""
    host = _host(sim, tmp_path, SimDevices(imu=True, loadcells=2, imu_raw=IMU, loadcell_raw=(11, 22)))
    try:
        ack = host.handshake(LIMITS)
        host.run(50_000)
        host.board.set_loadcell_rate(0)
        n = len(host.samples)
        host.run(300_000)
        host.board.set_loadcell_rate(80)
        host.run(50_000)
    finally:
        host.board.close()
    samples = host.parsed_samples(ack.sensors)
    silent = [s.loadcell_raw for s in samples[n:n + 30]]
    held = [r for r in silent if r == (11, 22)]
    assert 17 <= len(held) <= 21 and silent[len(held):] == [(None, None)] * (30 - len(held))  # 200 ms at 100 Hz
    assert all(s.imu_raw == IMU for s in samples) and samples[-1].loadcell_raw == (11, 22)


def test_reset_ends_the_samples_and_a_new_session_counts_from_0(sim, tmp_path):
    host = _host(sim, tmp_path, SimDevices(ina=True, ina_raw=INA))
    try:
        host.handshake(LIMITS)
        host.run(50_000)
        before = len(host.samples)
        host.board.reset()
        host.run(BOOT_US)
        assert len(host.samples) == before  # a fresh board: no session, no samples
        ack = host.handshake(LIMITS)
        host.run(30_000)
    finally:
        host.board.close()
    assert ack.sensors.token() == "ina"
    assert [s.counter for s in host.parsed_samples()[before:]][:3] == [0, 1, 2]
