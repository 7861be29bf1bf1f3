"""Protocol version 3 on the host side: the sensors of the handshake, the ``D`` sample lines
(grammar, checksum, conversions) and the refusal of a version-2 board.

References: the checksum is recomputed here with functools.reduce (independent of
protocol.checksum); the conversions are the datasheets' (MPU-6050 register map tables 6.1/6.2:
16384 LSB/g at +-2 g, 131 LSB/(deg/s) at +-250 deg/s; INA219 section 8.5.1: Cal =
trunc(0.04096 / (current_LSB R_shunt)), power_LSB = 20 current_LSB, bus voltage bits 15..3 x 4 mV).
"""

from __future__ import annotations

import functools
import math
import operator
import re
from pathlib import Path

import pytest

from cauto_opt.drive import protocol

ROOT = Path(__file__).resolve().parents[1]


def _seal(body: str) -> bytes:
    cs = functools.reduce(operator.xor, body.encode("ascii"), 0)
    return f"{body}*{cs:02X}\n".encode()


def test_sample_line_hand_written_decodes_to_its_values():
    body = "D FFFF FFFFFFFF 8000 7FFF 4000 0083 FF7D 0000 2EE0 1388 01F4 800000 7FFFFF 000001 -"
    s = protocol.parse_board_line(_seal(body), sensors=protocol.SensorSet(imu=True, ina=True, loadcells=4))
    assert isinstance(s, protocol.SensorSample)
    assert (s.counter, s.board_time_us) == (65535, 2**32 - 1)
    assert s.imu_raw == (-32768, 32767, 16384, 131, -131, 0)
    assert s.acc_m_s2 == pytest.approx((-2 * 9.80665, 32767 / 16384 * 9.80665, 9.80665))
    assert s.gyro_rad_s == pytest.approx((math.pi / 180, -math.pi / 180, 0.0))
    assert s.ina_raw == (0x2EE0, 0x1388, 0x01F4)
    assert (s.bus_V, s.current_A, s.power_W) == pytest.approx((6.0, 0.5, 1.0))
    assert s.loadcell_raw == (-(2**23), 2**23 - 1, 1, None)
    assert s.tensions_N[:3] == pytest.approx(tuple(c * protocol.LOADCELL_N_PER_COUNT for c in (-(2**23), 2**23 - 1, 1)))
    assert math.isnan(s.tensions_N[3])
    assert s.line == _seal(body).decode().rstrip("\n")


def test_encoder_round_trip_and_absent_fields():
    line = protocol.encode_sample_line(70000, 2**32 + 5, None, [1, 0xFFFF, 2], [])
    assert line == _seal("D 1170 00000005 - - - - - - 0001 FFFF 0002")  # 70000 mod 65536 = 0x1170
    s = protocol.parse_board_line(line)
    assert all(math.isnan(v) for v in (*s.acc_m_s2, *s.gyro_rad_s))
    assert s.current_A == pytest.approx(-1e-4) and s.tensions_N is None
    full = protocol.encode_sample_line(65535, 2**32 - 1, [-1] * 6, [0xFFFF] * 3, [-1] * 4)
    assert len(full) == 92 <= protocol.MAX_LINE_BYTES
    assert protocol.parse_board_line(full).loadcell_raw == (-1, -1, -1, -1)


def test_loadcell_scale_and_offset_per_channel():
    line = protocol.encode_sample_line(1, 2, None, None, [1000, 2000])
    s = protocol.parse_board_line(line, loadcell_scale=[0.01, 0.02], loadcell_offset=[100, 0])
    assert s.tensions_N == pytest.approx((9.0, 40.0))
    with pytest.raises(protocol.ProtocolError, match="2 load cell fields, the handshake announced 4"):
        protocol.parse_board_line(line, sensors=protocol.SensorSet(loadcells=4))


def test_conversion_constants_are_the_datasheets():
    assert protocol.INA219_CALIBRATION == 4096 == int(0.04096 / (1e-4 * 0.1))
    assert protocol.INA219_POWER_LSB_W == pytest.approx(2e-3)
    assert protocol.bus_voltage_V(0x2EE3) == pytest.approx(6.0)  # CNVR/OVF bits ignored
    assert protocol.acc_m_s2([16384]) == pytest.approx((9.80665,))
    assert protocol.gyro_rad_s([131 * 90]) == pytest.approx((math.pi / 2,))
    # 5 kg at 1 mV/V, 5 V excitation: 5 mV of the +-20 mV (gain 128) full scale = 2**21 counts
    assert protocol.tension_N(2**21) == pytest.approx(5 * 9.80665)


@pytest.mark.parametrize(
    ("raw", "why"),
    [
        (_seal("D 0001 00000002 - - - - - - 0001 0002 0003").replace(b"0003*", b"0002*"), "wrong checksum"),
        (_seal("D 0001 00000002 - - - - - - 0001 0002 0003").replace(b"*", b"#"), "no checksum"),
        (_seal("D 0001 00000002 - - - - - - 0001 0002 0003").rstrip(b"\n"), "no line end"),
        (_seal("D 0001 00000002 - - - - - - 0001 0002 000a"), r"field 11 \(power\) '000a'"),
        (_seal("D 0001 00000002 - - - - - - 0001 0002 03"), r"field 11 \(power\) '03'"),
        (_seal("D 1 00000002 - - - - - - 0001 0002 0003"), r"field 1 \(sample counter\) '1'"),
        (_seal("D 0001 - - - - - - - 0001 0002 0003"), r"field 2 \(board time\) '-'"),
        (_seal("D 0001 00000002 0000 - - - - - 0001 0002 0003 12345"), r"field 12 \(load cell 1\) '12345'"),
        (_seal("D 0001 00000002 - - - - - - 0001 0002"), "10 fields"),
        (_seal("D 0001 00000002 - - - - - - 0001 0002 0003" + " 000000" * 5), "longer than 96 bytes|16 fields"),
        (_seal("D 0001 00000002 - - - - - - 0001  0002 0003"), r"field 10 \(current\) ''"),
        (_seal("Dx 0001 00000002 - - - - - - 0001 0002 0003"), "fields"),
    ],
)
def test_garbled_sample_lines_are_refused_by_name(raw, why):
    with pytest.raises(protocol.ProtocolError, match=why) as e:
        protocol.parse_board_line(raw)
    assert "sample line b'D" in str(e.value)


def test_board_line_dispatches_replies_to_parse_reply():
    assert protocol.parse_board_line(b"A 5*54\n") == protocol.Reply("A", 5, ())
    with pytest.raises(protocol.ProtocolError, match="reply b'X 5"):
        protocol.parse_board_line(_seal("X 5"))


@pytest.mark.parametrize(
    ("token", "sensors"),
    [
        ("none", protocol.SensorSet()),
        ("imu", protocol.SensorSet(imu=True)),
        ("ina", protocol.SensorSet(ina=True)),
        ("imu+ina+lc4", protocol.SensorSet(True, True, 4)),
        ("ina+lc2", protocol.SensorSet(ina=True, loadcells=2)),
        ("lc1", protocol.SensorSet(loadcells=1)),
    ],
)
def test_sensor_set_tokens(token, sensors):
    assert protocol.SensorSet.parse(token) == sensors and sensors.token() == token
    assert sensors.any == (token != "none")


@pytest.mark.parametrize("token", ["", "imu+", "ina+imu", "lc5", "lc0", "imu++ina", "IMU", "lc4+imu", "imu+none"])
def test_sensor_set_refuses_other_tokens(token):
    with pytest.raises(protocol.ProtocolError, match=re.escape(repr(token))):
        protocol.SensorSet.parse(token)


def test_handshake_ack_of_version_3_and_refusal_of_version_2():
    ack = protocol.parse_handshake_ack(protocol.parse_reply(_seal("A 0 3 4 imu+ina")))
    assert ack == protocol.HandshakeAck(3, 4, protocol.SensorSet(imu=True, ina=True))
    with pytest.raises(protocol.BoardVersionError, match="board speaks version 2, this host version 3") as e:
        protocol.parse_handshake_ack(protocol.parse_reply(b"A 0 2 4*57\n"))
    assert e.value.board_version == 2
    for bad in ("A 0 3 4", "A 0 3 4 imu extra", "A 0 3 x imu"):
        with pytest.raises(protocol.ProtocolError, match="3 fields") as e:
            protocol.parse_handshake_ack(protocol.parse_reply(_seal(bad)))
        assert not isinstance(e.value, protocol.BoardVersionError)
    with pytest.raises(protocol.ProtocolError, match="sensors field 'imu\\+'"):
        protocol.parse_handshake_ack(protocol.parse_reply(_seal("A 0 3 4 imu+")))


def test_protocol_page_sample_examples_parse():
    """Every D line quoted in docs/protocol.md carries its checksum and parses."""
    doc = (ROOT / "docs" / "protocol.md").read_text()
    quoted = re.findall(r"`(D [0-9A-F][^`]*)`", doc)
    assert len(quoted) >= 2
    for q in quoted:
        body, _, cs = q.rpartition("*")
        assert _seal(body) == f"{q}\n".encode(), q
        assert isinstance(protocol.parse_board_line(f"{q}\n".encode()), protocol.SensorSample)
    assert f"version {protocol.PROTOCOL_VERSION}" in doc and "`A 0 3 4 imu+ina*4A`" in doc
