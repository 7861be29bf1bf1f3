"""Servo board firmware without the simulator: the protocol header is the one protocol.py
generates, the golden transcript agrees with protocol.py, the sources are package data, and the
``cauto-opt firmware`` commands (build with avr-gcc when it is installed; flash through avrdude)."""

from __future__ import annotations

import fnmatch
import functools
import operator
import re
import stat
import tomllib
import warnings
from pathlib import Path

import pytest

from cauto_opt.cli.main import main
from cauto_opt.drive import firmware, protocol
from tests.firmware_harness.transcript import read_transcript

ROOT = Path(__file__).resolve().parents[1]


def _defines(text: str) -> dict[str, str]:
    return dict(re.findall(r"^#define (\w+) (.+)$", text, re.M))


def _xor_hex(body: str) -> str:
    """NMEA checksum written out independently of protocol.checksum."""
    return f"{functools.reduce(operator.xor, body.encode('ascii'), 0):02X}"


def test_shipped_header_is_generated_from_protocol_py():
    shipped = (firmware.FIRMWARE_DIR / firmware.HEADER_NAME).read_text()
    assert shipped == firmware.generate_header(), "run `cauto-opt firmware header --write`"
    assert main(["firmware", "header", "--check"]) == 0


def test_header_values_match_protocol_module():
    """Independent of the generator: every constant the C code uses, read back from the header."""
    from cauto_opt.drive.serial_link import DEFAULT_BAUDRATE, DEFAULT_PWM_HZ

    d = _defines((firmware.FIRMWARE_DIR / firmware.HEADER_NAME).read_text())
    assert int(d["PROTO_VERSION"]) == protocol.PROTOCOL_VERSION
    assert int(d["PROTO_MAX_LINE_BYTES"]) == protocol.MAX_LINE_BYTES
    assert int(d["PROTO_SEQ_MODULUS"].rstrip("UL")) == protocol.SEQ_MODULUS
    assert int(d["PROTO_BAUDRATE"].rstrip("UL")) == DEFAULT_BAUDRATE
    assert int(d["PROTO_PWM_HZ"]) == DEFAULT_PWM_HZ
    assert d["PROTO_CHECKSUM_MARK"] == f"'{protocol.CHECKSUM_MARK}'"
    assert int(d["PROTO_CHECKSUM_DIGITS"]) == len(protocol.checksum("A 1"))
    codes = {k.removeprefix("PROTO_ERR_"): v.strip('"') for k, v in d.items() if k.startswith("PROTO_ERR_")}
    assert codes == {c.name: c.value for c in protocol.ErrorCode}
    kinds = {k.removeprefix("PROTO_KIND_"): v.strip("'") for k, v in d.items() if k.startswith("PROTO_KIND_")}
    assert kinds["HANDSHAKE"] == protocol.encode_handshake(0, 4, 50)[:1].decode()
    assert kinds["LIMITS"] == protocol.encode_limits(1, 1, 1000, 2000)[:1].decode()
    assert kinds["PULSES"] == protocol.encode_pulses(1, [1500])[:1].decode()
    assert kinds["STOP"] == protocol.encode_stop(1)[:1].decode()
    ack, err = f"{kinds['ACK']} 3", f"{kinds['ERROR']} 3 RANGE x"
    assert protocol.parse_reply(f"{ack}*{_xor_hex(ack)}\n".encode()).kind == "A"
    assert protocol.parse_reply(f"{err}*{_xor_hex(err)}\n".encode()).error_code is protocol.ErrorCode.RANGE


def test_c_sources_use_no_literal_protocol_constants():
    """The C code takes the protocol from the generated header, not from its own literals."""
    names = sorted(p.name for p in firmware.FIRMWARE_DIR.glob("*.c"))
    assert {"link.c", "main.c", "pwm.c", "sense.c", "twi.c"} <= set(names)
    for name in names:
        text = (firmware.FIRMWARE_DIR / name).read_text()
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        for code_name in protocol.ErrorCode:
            assert f'"{code_name.value}"' not in code, f"{name}: literal error code {code_name.value}"
        for literal in ("115200", "96", "65536", "50"):
            assert not re.search(rf"\b{literal}\b", code), f"{name}: literal {literal}"


def test_golden_transcript_agrees_with_protocol_py():
    """Acknowledged lines carry protocol.py's checksum (and valid lines are what its encoders
    write), CHECKSUM-refused ones do not; every reply (the firmware's, written by
    tests/firmware_harness/regenerate.py) carries its own checksum, is accepted by the host's parser
    and answers the host line's number; the docstring example of protocol.py is in it verbatim."""
    steps = read_transcript()
    assert len(steps) >= 30
    for host, reply in steps:
        text = host.decode("latin-1").rstrip("\n").rstrip("\r")
        body, star, cs = text.rpartition("*")
        valid = bool(star) and len(cs) == 2 and protocol.checksum(body) == cs
        rbody, rstar, rcs = reply.rpartition("*")
        assert rstar and rcs == _xor_hex(rbody), f"reply {reply!r} without its checksum"
        r = protocol.parse_reply(f"{reply}\n".encode())
        host_seq = text.split(" ")[1].split("*")[0] if text[1:2] == " " else ""
        if r.seq >= 0 and valid:
            assert str(r.seq) == host_seq, (text, reply)
        assert (r.kind == "A") == (r.error_code is None)
        if reply.startswith("A ") or reply.split()[2:3] in (["SEQ"], ["STATE"], ["RANGE"], ["VERSION"]):
            assert valid, f"{text!r} should carry a valid checksum"
        if reply.split()[2:3] == ["CHECKSUM"]:
            assert not valid, f"{text!r} is refused for its checksum but has a valid one"
        if valid and reply.startswith("A ") and text[0] == "P":
            seq, *pulses = (int(x) for x in body.split()[1:])
            assert protocol.encode_pulses(seq, pulses).decode().rstrip("\n") == text
    doc = protocol.__doc__.split("Example::", 1)[1]
    example = re.findall(r"^\s+(\S.*?\*[0-9A-F]{2})\s+->\s+(.+)$", doc, re.M)
    assert len(example) == 4
    pairs = {(h.decode("latin-1").rstrip("\n"), r) for h, r in steps}
    for host, reply in example:
        assert (host, reply.strip()) in pairs, f"docstring example {host} -> {reply} missing from the transcript"


def test_firmware_sources_are_package_data():
    """Every non-Python file of the firmware directory matches the package-data patterns, so the
    wheel (and a pip-installed user) has the sources and the Makefile."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = cfg["tool"]["setuptools"]["package-data"]["cauto_opt.drive.firmware"]
    files = [p.name for p in firmware.FIRMWARE_DIR.iterdir() if p.is_file() and p.suffix not in (".py", ".pyc")]
    assert {"Makefile", "main.c", "link.c", "pwm.c", "config.h", "protocol_consts.h"} <= set(files)
    for f in files:
        assert any(fnmatch.fnmatch(f, pat) for pat in patterns), f"{f} is not package data"
    # the simavr harness (cauto-opt stream --port sim, and the HIL tests: one copy)
    sim = [p.relative_to(firmware.FIRMWARE_DIR).as_posix() for p in (firmware.FIRMWARE_DIR / "sim").iterdir() if p.is_file()]
    assert "sim/sim_board.c" in sim
    for f in sim:
        assert any(fnmatch.fnmatch(f, pat) for pat in patterns), f"{f} is not package data"
    assert not (ROOT / "tests" / "firmware_harness" / "sim_board.c").exists(), "one harness: the package's"


def _fake_tool(dirpath: Path, name: str, body: str) -> Path:
    p = dirpath / name
    p.write_text("#!/bin/sh\n" + body)
    p.chmod(p.stat().st_mode | stat.S_IXUSR)
    return p


def test_flash_without_avrdude_exits_2(tmp_path, monkeypatch, capsys):
    hexf = tmp_path / "x.hex"
    hexf.write_text(":00000001FF\n")
    monkeypatch.setenv("PATH", str(tmp_path))
    assert main(["firmware", "flash", "--port", "/dev/ttyACM0", "--hex", str(hexf)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "avrdude" in err


def test_flash_calls_avrdude_with_the_bootloader_command_line(tmp_path, monkeypatch, capsys):
    hexf = tmp_path / "board.hex"
    hexf.write_text(":00000001FF\n")
    record = tmp_path / "args"
    _fake_tool(tmp_path, "avrdude", f'printf "%s\\n" "$@" > {record}\nexit 0\n')
    monkeypatch.setenv("PATH", f"{tmp_path}:/usr/bin:/bin")
    assert main(["firmware", "flash", "--port", "/dev/ttyUSB7", "--hex", str(hexf)]) == 0
    args = record.read_text().split("\n")
    assert args[:9] == ["-p", "atmega328p", "-c", "arduino", "-P", "/dev/ttyUSB7", "-b", "115200", "-D"]
    assert args[9:11] == ["-U", f"flash:w:{hexf}:i"]
    # a failing avrdude is a failing flash; other bootloader speed (old Nano)
    _fake_tool(tmp_path, "avrdude", f'printf "%s\\n" "$@" > {record}\nexit 3\n')
    assert main(["firmware", "flash", "--port", "/dev/ttyUSB7", "--hex", str(hexf), "--baud", "57600"]) == 3
    assert "57600" in record.read_text().split("\n")
    assert main(["firmware", "flash", "--port", "/dev/ttyUSB7", "--hex", str(tmp_path / "missing.hex")]) == 2


def test_build_refuses_bad_link_timeout(capsys):
    assert main(["firmware", "build", "--link-timeout-ms", "5"]) == 2
    assert "--link-timeout-ms" in capsys.readouterr().err


@pytest.fixture(scope="module")
def avr_toolchain():
    missing = firmware.toolchain_missing()
    if missing:
        msg = f"firmware build tests SKIPPED: {', '.join(missing)} not installed (apt-get install gcc-avr avr-libc)"
        warnings.warn(msg, stacklevel=1)
        pytest.skip(msg)


def test_cli_build_prints_flash_and_ram(avr_toolchain, tmp_path, capsys):
    assert main(["firmware", "build", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^flash\s+\d+ bytes", out, re.M) and re.search(r"^ram\s+\d+ bytes", out, re.M)
    assert main(["firmware", "build", "--out", str(tmp_path), "--json"]) == 0
    import json

    s = json.loads(capsys.readouterr().out)
    hexf = Path(s["hex"])
    assert hexf.read_text().startswith(":") and hexf.parent == tmp_path
    assert 1000 < s["flash_bytes"] < firmware.FLASH_BYTES_WITH_BOOTLOADER
    assert 0 < s["ram_bytes"] < firmware.RAM_BYTES // 2  # leaves room for the stack
    assert s["link_timeout_ms"] == firmware.DEFAULT_LINK_TIMEOUT_MS


def test_link_timeout_is_compiled_in(avr_toolchain, tmp_path):
    a = firmware.build(tmp_path / "a", link_timeout_ms=500)
    b = firmware.build(tmp_path / "b", link_timeout_ms=1000)
    assert a.hex_path.read_text() != b.hex_path.read_text()


def test_standalone_makefile_builds(avr_toolchain, tmp_path):
    """The shipped Makefile on its own (what a user without Python would run)."""
    import subprocess

    res = subprocess.run(["make", "-C", str(firmware.FIRMWARE_DIR), f"OUT={tmp_path}"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "servo_board.hex").is_file()
    assert ".text" in res.stdout  # avr-size output


def _synthetic_log(widths_us: list[tuple[float, ...]], commanded: list[tuple[int, ...]]):
    """A harness log: each command acknowledged, then one frame per command with these widths."""
    from tests.firmware_harness.hil import CYCLES_PER_US, FRAME_CYCLES, SERVO_PINS, Line, Log

    log = Log()
    t = 1000
    for k, (w, p) in enumerate(zip(widths_us, commanded, strict=True)):
        log.rx.append(Line(t, t - 500, protocol.encode_pulses(k, p).decode().rstrip("\n")))
        log.tx.append(Line(t + 200, t + 100, f"A {k}*{_xor_hex(f'A {k}')}"))
        start = t + 1000
        for pin, width in zip(SERVO_PINS, w, strict=True):
            log.edges[pin] += [(start, 1), (start + round(width * CYCLES_PER_US), 0)]
            start += round(width * CYCLES_PER_US)
        t += FRAME_CYCLES
    return log


def test_pulse_checker_catches_wrong_widths():
    """The HIL pulse check is not vacuous: 1.5 us off, or channels from different commands, fail."""
    from tests.firmware_harness.hil import check_pulses

    cmds = [(1500, 1400, 1600, 1700), (1510, 1410, 1610, 1710)]
    assert check_pulses(_synthetic_log([tuple(float(x) for x in c) for c in cmds], cmds))["max_error_us"] == 0.0
    assert check_pulses(_synthetic_log([(1500.5, 1400, 1600, 1700), cmds[1]], cmds))["max_error_us"] == 0.5
    with pytest.raises(AssertionError, match="error 1.5"):
        check_pulses(_synthetic_log([(1501.5, 1400, 1600, 1700), cmds[1]], cmds))
    with pytest.raises(AssertionError):  # servo 4 from the other command
        check_pulses(_synthetic_log([(1500, 1400, 1600, 1710), cmds[1]], cmds))


def test_hil_counts_only_acknowledgements_the_host_accepts():
    """The HIL checks count an acknowledgement only with its right checksum (the host's parser)."""
    from tests.firmware_harness.hil import Line, acknowledged_seq

    assert acknowledged_seq(Line(0, 0, f"A 5*{_xor_hex('A 5')}")) == 5
    for text in ("A 5", "A 5*00", f"A 5*{_xor_hex('A 5').lower()}x", f"E 5 RANGE x*{_xor_hex('E 5 RANGE x')}"):
        assert acknowledged_seq(Line(0, 0, text)) is None, text


def test_protocol_doc_matches_the_code():
    """docs/protocol.md: the avrdude line is what `firmware flash` runs, every error code is listed,
    the transcript excerpt is in the golden transcript, the example is protocol.py's."""
    doc = (ROOT / "docs" / "protocol.md").read_text()
    assert " ".join(firmware.flash_command(Path("servo_board.hex"), "/dev/ttyACM0")) in doc
    # every framed line quoted in the page carries its right checksum (replies and host lines),
    # except the ones the page shows as refused for it
    framed = re.findall(r"`([AEHLPS] [^`*]*)\*([0-9A-F]{2})`", doc)
    assert len(framed) >= 8
    for body, cs in framed:
        assert cs == _xor_hex(body) or f"`{body}*{cs}` (wrong" in doc, (body, cs)
    for code in protocol.ErrorCode:
        assert f"| `{code.value}` |" in doc, code
    steps = {(h.decode("latin-1").rstrip("\n"), r) for h, r in read_transcript()}
    lines = [line for line in doc.splitlines() if line.startswith(("> ", "< "))]
    pairs = list(zip(lines[::2], lines[1::2], strict=True))
    assert len(pairs) >= 5
    for host, reply in pairs:
        assert (host[2:], reply[2:]) in steps, (host, reply)
    assert f"version {protocol.PROTOCOL_VERSION}" in doc
    # the page's examples of refused replies are refused by the host's parser, its accepted ones accepted
    refused = doc.split("Examples of\nrefused replies:", 1)[1].split("Error codes", 1)[0]
    rows = re.findall(r"^\| `([^`]+)`", refused, re.M)
    assert len(rows) >= 8
    for row in rows:
        with pytest.raises(protocol.ProtocolError):
            protocol.parse_reply(row.encode() + b"\n")
    for ok in ("A 5*54", "A 0 3 4 none*7C", "A 0 3 4 imu+ina*4A", "E 7 STATE stopped, handshake first*4D",
               "E 0 VERSION board speaks version 3*03", "E 0 VERSION board speaks version 2*02"):
        assert f"`{ok}`" in doc and protocol.parse_reply(ok.encode() + b"\n")
    from cauto_opt.drive.serial_link import VersionMismatch

    assert str(VersionMismatch(1, "E 0 VERSION board speaks version 1")) in doc  # the message shown
    example = protocol.__doc__.split("Example::", 1)[1].strip().splitlines()
    for line in example:
        assert line.strip() in doc, line
    assert str(protocol.MAX_LINE_BYTES) in doc and f"{protocol.MAX_LINE_BYTES} bytes" in doc


def test_protocol_doc_flash_and_ram_are_a_fresh_builds(avr_toolchain, tmp_path):
    """docs/protocol.md's flash and RAM figures of the default build are what avr-size reports
    for a build of this tree (firmware.build reads `avr-size -A`), and its percentages follow."""
    doc = (ROOT / "docs" / "protocol.md").read_text()
    m = re.search(r"^\| default \| (\d+) bytes \(([\d.]+) % of the (\d+) bytes left by Optiboot\) \| (\d+) bytes \(([\d.]+) % of (\d+)\) \|$", doc, re.M)
    assert m, "default row of the 'Flash and RAM' table"
    fw = firmware.build(tmp_path / "fw")
    assert (fw.flash_bytes, fw.ram_bytes) == (int(m[1]), int(m[4])), "update docs/protocol.md, 'Flash and RAM'"
    assert (int(m[3]), int(m[6])) == (firmware.FLASH_BYTES_WITH_BOOTLOADER, firmware.RAM_BYTES)
    assert float(m[2]) == round(100 * fw.flash_bytes / int(m[3]), 1) and float(m[5]) == round(100 * fw.ram_bytes / int(m[6]), 1)
