"""``cauto-opt firmware flash --dry-run``: prints the build and avrdude command lines and runs neither,
without the AVR toolchain, avrdude or a board.

The expected avrdude line is the serial-bootloader command written out here (part, programmer,
port, baud, no chip erase, write the Intel HEX), as in tests/test_firmware.py; the expected ``.hex``
is where a real build puts it (checked against the toolchain when it is installed)."""

from __future__ import annotations

import shlex
import stat
from pathlib import Path

import pytest

from cauto_opt.cli.main import main
from cauto_opt.drive import firmware


def _lines(out: str) -> tuple[list[list[str]], list[str]]:
    """(commands, each shell-split; notes, the '#' lines)."""
    lines = [line for line in out.splitlines() if line.strip()]
    return [shlex.split(line) for line in lines if not line.startswith("#")], [line for line in lines if line.startswith("#")]


def _spy(dirpath: Path, name: str, record: Path) -> None:
    """A fake tool that records being run (a dry run must run none)."""
    p = dirpath / name
    p.write_text(f"#!/bin/sh\necho {name} >> {record}\nexit 0\n")
    p.chmod(p.stat().st_mode | stat.S_IXUSR)


def test_dry_run_without_toolchain_avrdude_or_port_prints_both_command_lines(tmp_path, monkeypatch, capsys):
    bare = tmp_path / "bin"
    bare.mkdir()
    monkeypatch.setenv("PATH", str(bare))  # no make, avr-gcc, avr-objcopy, avr-size, avrdude
    assert firmware.toolchain_missing() == list(firmware.BUILD_TOOLS)
    out_dir = tmp_path / "fw"
    assert main(["firmware", "flash", "--dry-run", "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    (make, avrdude), notes = _lines(out)
    assert make == ["make", "--no-print-directory", "-C", str(firmware.FIRMWARE_DIR), f"OUT={out_dir.resolve()}", "LINK_TIMEOUT_MS=500"]
    hex_path = out_dir.resolve() / "servo_board.hex"
    assert avrdude == ["avrdude", "-p", "atmega328p", "-c", "arduino", "-P", "PORT", "-b", "115200", "-D", "-U", f"flash:w:{hex_path}:i"]
    note = " ".join(notes)
    assert "dry run" in note and "PORT" in note and "--port" in note
    # what is missing is named, with what installs it
    assert "avr-gcc" in note and "avrdude" in note and "apt-get install" in note
    assert not hex_path.exists()


def test_dry_run_runs_no_tool_and_quotes_paths(tmp_path, monkeypatch, capsys):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    record = tmp_path / "ran"
    for tool in (*firmware.BUILD_TOOLS, "avrdude"):
        _spy(bindir, tool, record)
    monkeypatch.setenv("PATH", str(bindir))
    out_dir = tmp_path / "build dir"
    argv = ["firmware", "flash", "--dry-run", "--port", "/dev/ttyUSB3", "--baud", "57600", "--out", str(out_dir), "--link-timeout-ms", "800"]
    assert main(argv) == 0
    (make, avrdude), notes = _lines(capsys.readouterr().out)
    assert not record.exists(), record.read_text()
    assert make[-2:] == [f"OUT={out_dir.resolve()}", "LINK_TIMEOUT_MS=800"]  # one argument despite the space
    assert avrdude[0] == str(bindir / "avrdude") and avrdude[1:] == [
        "-p", "atmega328p", "-c", "arduino", "-P", "/dev/ttyUSB3", "-b", "57600", "-D", "-U",
        f"flash:w:{out_dir.resolve() / 'servo_board.hex'}:i"]  # fmt: skip
    assert not any("not on PATH" in n or "PORT" in n for n in notes)


def test_dry_run_with_a_hex_prints_only_avrdude(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    hexf = tmp_path / "board.hex"
    hexf.write_text(":00000001FF\n")
    assert main(["firmware", "flash", "--dry-run", "--hex", str(hexf), "--port", "/dev/ttyACM0"]) == 0
    (avrdude,), _notes = _lines(capsys.readouterr().out)
    assert avrdude[0] == "avrdude" and avrdude[-1] == f"flash:w:{hexf}:i"


@pytest.mark.parametrize(("argv", "option"), [
    (["--dry-run", "--link-timeout-ms", "5"], "--link-timeout-ms"),
    (["--dry-run", "--baud", "0"], "--baud"),
    (["--dry-run", "--hex", "missing.hex"], "--hex"),
    (["--hex", "missing.hex"], "--port"),  # a real flash needs the board
])  # fmt: skip
def test_dry_run_still_refuses_bad_values(argv, option, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    assert main(["firmware", "flash", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"cauto-opt firmware: error: {option} = ") and "Traceback" not in captured.err
    assert captured.out == ""


def test_the_dry_run_hex_is_where_a_real_build_writes_it(tmp_path, capsys):
    missing = firmware.toolchain_missing()
    if missing:
        pytest.skip(f"needs the AVR toolchain ({', '.join(missing)} not installed)")
    out_dir = tmp_path / "fw"
    assert main(["firmware", "flash", "--dry-run", "--out", str(out_dir), "--port", "/dev/ttyACM0"]) == 0
    (make, avrdude), _ = _lines(capsys.readouterr().out)
    built = firmware.build(out_dir)
    assert avrdude[-1] == f"flash:w:{built.hex_path}:i" and built.hex_path.is_file()
