"""Firmware of the servo board (ATmega328P, 16 MHz: Arduino Uno/Nano), shipped as package data.

The C sources in this directory implement the controller side of :mod:`cauto_opt.drive.protocol`.
The protocol constants the C code uses live in ``protocol_consts.h``, which is generated from the
Python module by :func:`generate_header` (``cauto-opt firmware header --write``); the tests and
:func:`build` check that the shipped header equals a fresh generation, so the two sides cannot
drift apart.

:func:`build` runs the directory's Makefile out of tree (``avr-gcc``/``avr-libc``; the package
directory may be read-only; :func:`build_command` is that command line) and reads flash and RAM use
from ``avr-size``; :func:`flash_command` is the ``avrdude`` command line that writes the ``.hex`` through the board's serial bootloader.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from cauto_opt.drive import protocol
from cauto_opt.errors import InputError

__all__ = [
    "DEFAULT_LINK_TIMEOUT_MS",
    "FIRMWARE_DIR",
    "HEADER_NAME",
    "BuildError",
    "BuildResult",
    "BAUD_RANGE",
    "build",
    "build_command",
    "check_baud",
    "default_build_dir",
    "flash_command",
    "generate_header",
    "header_is_current",
    "toolchain_missing",
]

FIRMWARE_DIR = Path(__file__).resolve().parent
HEADER_NAME = "protocol_consts.h"
HEX_NAME = "servo_board.hex"
ELF_NAME = "servo_board.elf"
#: Silence on the link [ms] after which the board stops accepting P lines (hold last pose).
DEFAULT_LINK_TIMEOUT_MS = 500
#: The link timeout the Makefile accepts [ms] (below a few PWM frames the host cannot keep up).
LINK_TIMEOUT_RANGE_MS = (60, 60000)
MCU = "atmega328p"
#: Bootloader baud rates ``flash_command`` accepts: the lowest standard rate up to the ATmega328P's
#: fastest UART rate at 16 MHz (F_CPU / 8 with double speed, 2 Mbaud).
BAUD_RANGE = (300, 2_000_000)
FLASH_BYTES = 32768
#: Flash left to the application by the Uno's Optiboot bootloader (512 bytes at the top).
FLASH_BYTES_WITH_BOOTLOADER = 32256
RAM_BYTES = 2048
BUILD_TOOLS = ("make", "avr-gcc", "avr-objcopy", "avr-size")


class BuildError(Exception):
    """The firmware did not compile (message carries the tail of make's output)."""


@dataclass(frozen=True)
class BuildResult:
    """A firmware build.

    Attributes
    ----------
    hex_path, elf_path : Path
    flash_bytes : int
        Program memory used (.text + .data initialisers) [bytes].
    ram_bytes : int
        Static RAM used (.data + .bss + .noinit) [bytes]; the stack comes on top.
    link_timeout_ms : int
    """

    hex_path: Path
    elf_path: Path
    flash_bytes: int
    ram_bytes: int
    link_timeout_ms: int

    def summary(self) -> dict[str, object]:
        return {
            "hex": str(self.hex_path),
            "elf": str(self.elf_path),
            "mcu": MCU,
            "flash_bytes": self.flash_bytes,
            "flash_fraction_with_bootloader": self.flash_bytes / FLASH_BYTES_WITH_BOOTLOADER,
            "ram_bytes": self.ram_bytes,
            "ram_fraction": self.ram_bytes / RAM_BYTES,
            "link_timeout_ms": self.link_timeout_ms,
        }


def _kinds() -> dict[str, str]:
    """Line kinds, read off the encoders and the reply parser of protocol.py."""
    kinds = {
        "HANDSHAKE": protocol.encode_handshake(0, 4, 50),
        "LIMITS": protocol.encode_limits(1, 1, 1000, 2000),
        "PULSES": protocol.encode_pulses(2, [1500]),
        "STOP": protocol.encode_stop(3),
    }
    out = {name: chr(line[0]) for name, line in kinds.items()}
    mark = protocol.CHECKSUM_MARK
    for name, line in kinds.items():  # the framing the C parser relies on: "K <seq> ...*HH\n"
        text = line.decode("ascii")
        body, _, tail = text.rstrip("\n").rpartition(mark)
        if text[1] != " " or len(tail) != 2 or protocol.checksum(body) != tail or not text.endswith("\n"):
            raise AssertionError(f"protocol.py framing changed ({name}: {line!r}); update the firmware parser")
    for letter in "ABCDEFGHIJKLMNOPQRSTUVWXYZ":  # replies are framed alike (link.c seal)
        try:
            r = protocol.parse_reply(protocol.frame(f"{letter} 0 RANGE text"))
        except protocol.ProtocolError:
            continue
        out["ERROR" if r.error_code is not None else "ACK"] = letter
    if set(out) != {"HANDSHAKE", "LIMITS", "PULSES", "STOP", "ACK", "ERROR"}:
        raise AssertionError(f"protocol.py reply kinds changed: {out}")
    return out


def generate_header() -> str:
    """Text of ``protocol_consts.h`` from :mod:`cauto_opt.drive.protocol` (and the host's baud rate
    and PWM rate in :mod:`cauto_opt.drive.serial_link`)."""
    from cauto_opt.drive.serial_link import DEFAULT_BAUDRATE, DEFAULT_PWM_HZ  # pyserial/numpy: only when generating

    kinds = _kinds()
    lines = [
        "/* Generated from cauto_opt/drive/protocol.py by cauto_opt.drive.firmware.generate_header()",
        " * (cauto-opt firmware header --write). Do not edit: the tests compare it with a fresh generation. */",
        "#ifndef PROTOCOL_CONSTS_H",
        "#define PROTOCOL_CONSTS_H",
        "",
        f"#define PROTO_VERSION {protocol.PROTOCOL_VERSION}",
        f"#define PROTO_MAX_LINE_BYTES {protocol.MAX_LINE_BYTES}",
        f"#define PROTO_SEQ_MODULUS {protocol.SEQ_MODULUS}UL",
        f"#define PROTO_CHECKSUM_DIGITS {protocol._CHECKSUM_DIGITS}",
        "/* every line, host's and board's, ends in <mark><hex digits> before its newline */",
        f"#define PROTO_CHECKSUM_MARK '{protocol.CHECKSUM_MARK}'",
        "/* sequence number of an E reply to an unreadable line */",
        "#define PROTO_SEQ_UNREADABLE (-1)",
        f"#define PROTO_BAUDRATE {DEFAULT_BAUDRATE}UL",
        f"#define PROTO_PWM_HZ {DEFAULT_PWM_HZ}",
        "",
    ]
    for name in ("HANDSHAKE", "LIMITS", "PULSES", "STOP", "ACK", "ERROR"):
        lines.append(f"#define PROTO_KIND_{name} '{kinds[name]}'")
    lines.append("")
    for code in protocol.ErrorCode:
        lines.append(f'#define PROTO_ERR_{code.name} "{code.value}"')
    lines += [
        "",
        "/* version 3: sensors (D lines, the handshake's <sensors> field) */",
        f"#define PROTO_KIND_SAMPLE '{protocol.SAMPLE_KIND}'",
        f"#define PROTO_SAMPLE_HZ {protocol.SAMPLE_HZ}",
        f"#define PROTO_LOADCELLS_MAX {protocol.LOADCELLS_MAX}",
        f'#define PROTO_SENSORS_NONE "{protocol.SENSORS_NONE}"',
        f"#define PROTO_MPU6050_ADDRESS 0x{protocol.MPU6050_ADDRESS:02X}",
        f"#define PROTO_MPU6050_WHO_AM_I_REG 0x{protocol.MPU6050_WHO_AM_I_REG:02X}",
        f"#define PROTO_MPU6050_WHO_AM_I 0x{protocol.MPU6050_WHO_AM_I:02X}",
        f"#define PROTO_MPU6050_ACCEL_XOUT_H 0x{protocol.MPU6050_ACCEL_XOUT_H:02X}",
        "/* register, value pairs written at boot (full scales: the host's conversions) */",
        "#define PROTO_MPU6050_INIT { " + ", ".join(f"0x{r:02X}, 0x{v:02X}" for r, v in protocol.MPU6050_INIT.items()) + " }",
        f"#define PROTO_INA219_ADDRESS 0x{protocol.INA219_ADDRESS:02X}",
        f"#define PROTO_INA219_CONFIG 0x{protocol.INA219_CONFIG:04X}",
        f"#define PROTO_INA219_CALIBRATION {protocol.INA219_CALIBRATION}",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def header_is_current(directory: Path = FIRMWARE_DIR) -> bool:
    """Whether the shipped header equals :func:`generate_header`."""
    try:
        return (directory / HEADER_NAME).read_text() == generate_header()
    except OSError:
        return False


def toolchain_missing(tools: tuple[str, ...] = BUILD_TOOLS) -> list[str]:
    """Names of the build tools that are not on PATH."""
    return [t for t in tools if shutil.which(t) is None]


def default_build_dir() -> Path:
    """``$CAUTO_OPT_CACHE/firmware`` or ``~/.cache/cauto_opt/firmware``."""
    base = os.environ.get("CAUTO_OPT_CACHE")
    return (Path(base) if base else Path.home() / ".cache" / "cauto_opt") / "firmware"


def _check_timeout(link_timeout_ms: int) -> None:
    lo, hi = LINK_TIMEOUT_RANGE_MS
    if not (isinstance(link_timeout_ms, int) and lo <= link_timeout_ms <= hi):
        raise InputError("--link-timeout-ms", link_timeout_ms, f"an integer in [{lo}, {hi}] ms")


def _sizes(elf: Path) -> tuple[int, int]:
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    sec = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\w+)\s+(\d+)\s+\d+\s*$", out, re.M)}
    flash = sec.get(".text", 0) + sec.get(".data", 0)
    ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)
    return flash, ram


def build_command(out_dir: Path | None = None, link_timeout_ms: int = DEFAULT_LINK_TIMEOUT_MS) -> tuple[list[str], Path]:
    """The ``make`` command line :func:`build` runs for ``out_dir`` (default :func:`default_build_dir`),
    and the ``.hex`` it writes; runs nothing, creates nothing and needs no build tool."""
    _check_timeout(link_timeout_ms)
    out = (Path(out_dir) if out_dir is not None else default_build_dir()).resolve()
    return ["make", "--no-print-directory", "-C", str(FIRMWARE_DIR), f"OUT={out}", f"LINK_TIMEOUT_MS={link_timeout_ms}"], out / HEX_NAME


def build(out_dir: Path | None = None, link_timeout_ms: int = DEFAULT_LINK_TIMEOUT_MS, timeout_s: float = 120.0) -> BuildResult:
    """Compile the firmware into ``out_dir`` (default :func:`default_build_dir`).

    Raises
    ------
    InputError
        A build tool is missing, or a bad ``link_timeout_ms``.
    BuildError
        The compiler failed, or the shipped protocol header is out of date.
    """
    _check_timeout(link_timeout_ms)
    missing = toolchain_missing()
    if missing:
        raise InputError("toolchain", " ".join(missing), "make, gcc-avr and avr-libc on PATH (Debian: apt-get install gcc-avr avr-libc binutils-avr make)")
    if not header_is_current():
        raise BuildError(f"{FIRMWARE_DIR / HEADER_NAME} differs from protocol.py; regenerate it with `cauto-opt firmware header --write`")
    out = Path(out_dir) if out_dir is not None else default_build_dir()
    out.mkdir(parents=True, exist_ok=True)
    cmd, _hex = build_command(out, link_timeout_ms)
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise BuildError(f"make timed out after {timeout_s:g} s") from None
    if res.returncode != 0:
        tail = "\n".join((res.stdout + res.stderr).strip().splitlines()[-15:])
        raise BuildError(f"firmware build failed ({' '.join(cmd)}):\n{tail}")
    elf, hexf = out / ELF_NAME, out / HEX_NAME
    flash, ram = _sizes(elf)
    return BuildResult(hexf.resolve(), elf.resolve(), flash, ram, link_timeout_ms)


def check_baud(baud: int) -> int:
    """``baud`` if it is an integer in :data:`BAUD_RANGE`, else :class:`InputError` naming ``baud``."""
    lo, hi = BAUD_RANGE
    if isinstance(baud, bool) or not isinstance(baud, int) or not lo <= baud <= hi:
        raise InputError("baud", baud, f"an integer baud rate in [{lo}, {hi}] (Uno 115200, old Nano 57600)")
    return baud


def flash_command(hex_path: Path, port: str, programmer: str = "arduino", baud: int = 115200, avrdude: str = "avrdude") -> list[str]:
    """The ``avrdude`` command writing ``hex_path`` through the board's bootloader on ``port``
    (Uno/Optiboot: ``arduino`` at 115200 baud; old Nano bootloader: 57600). ``baud`` is checked
    (:func:`check_baud`)."""
    check_baud(baud)
    return [avrdude, "-p", MCU, "-c", programmer, "-P", port, "-b", str(baud), "-D", "-U", f"flash:w:{hex_path}:i"]
