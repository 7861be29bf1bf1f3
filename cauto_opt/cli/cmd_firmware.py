"""``cauto-opt firmware``: build and flash the servo board firmware (ATmega328P: Arduino Uno/Nano).

``build`` compiles the sources shipped in :mod:`cauto_opt.drive.firmware` with ``avr-gcc`` into
``--out`` and prints flash and RAM use; ``flash`` builds (or takes ``--hex``) and writes it with
``avrdude`` through the board's serial bootloader (``--dry-run`` prints both command lines and runs
neither); ``header`` prints (or ``--write``s, ``--check``s)
the protocol header generated from :mod:`cauto_opt.drive.protocol`.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from cauto_opt.cli.common import emit
from cauto_opt.errors import InputError


def _add_build_options(p: argparse.ArgumentParser) -> None:
    from cauto_opt.drive.firmware import DEFAULT_LINK_TIMEOUT_MS

    p.add_argument("--out", type=Path, default=None,
                   help="build directory (default $CAUTO_OPT_CACHE/firmware or ~/.cache/cauto_opt/firmware)")
    p.add_argument("--link-timeout-ms", type=int, default=DEFAULT_LINK_TIMEOUT_MS,
                   help=f"link watchdog: silence [ms] after which the board holds its pose and refuses P lines "
                        f"until a new handshake (default {DEFAULT_LINK_TIMEOUT_MS})")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("firmware", help="build / flash the servo board firmware (ATmega328P, Arduino Uno/Nano)",
                       description="Firmware of the servo board speaking the protocol of cauto_opt.drive.protocol: "
                       "servos 1-4 on D4-D7, status LED on D13, 115200 baud.",
                       epilog="Example: cauto-opt firmware build --out build/firmware && cauto-opt firmware flash --port /dev/ttyACM0")
    fsub = p.add_subparsers(dest="firmware_command", required=True, metavar="ACTION")

    b = fsub.add_parser("build", help="compile with avr-gcc into a .hex; prints flash and RAM use",
                        description="Compile the firmware shipped with the package (make, avr-gcc, avr-libc) into "
                        "--out/servo_board.hex and print its flash and static RAM use against the ATmega328P's.",
                        epilog="Example: cauto-opt firmware build --out build/firmware --link-timeout-ms 500 --json")  # fmt: skip
    _add_build_options(b)
    b.add_argument("--json", action="store_true", help="print machine-readable JSON")
    b.set_defaults(func=run_build)

    f = fsub.add_parser("flash", help="build, then write the .hex to the board with avrdude",
                        description="Build the firmware (or take --hex) and write it to the board with avrdude through "
                        "its serial bootloader; --dry-run prints the build and avrdude command lines instead of running them, "
                        "without the toolchain, avrdude or the board.",
                        epilog="Example: cauto-opt firmware flash --port /dev/ttyACM0 --baud 57600")  # fmt: skip
    f.add_argument("--port", default=None, help="serial device of the board, e.g. /dev/ttyACM0 (required unless --dry-run)")
    f.add_argument("--hex", type=Path, default=None, help="flash this .hex instead of building")
    f.add_argument("--programmer", default="arduino", help="avrdude programmer (default arduino: the serial bootloader)")
    f.add_argument("--baud", type=int, default=115200, help="bootloader baud rate (Uno 115200; old Nano bootloader 57600)")
    f.add_argument("--dry-run", action="store_true",
                   help="print the build and avrdude command lines instead of running them (needs neither the toolchain nor the board)")  # fmt: skip
    _add_build_options(f)
    f.set_defaults(func=run_flash)

    h = fsub.add_parser("header", help="the protocol header generated from cauto_opt.drive.protocol",
                        description="Print the firmware's C header of the serial protocol, generated from "
                        "cauto_opt.drive.protocol; --write puts it into the firmware sources, --check exits 1 when the "
                        "shipped one differs.",
                        epilog="Example: cauto-opt firmware header --check")  # fmt: skip
    g = h.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help="write it into the firmware sources")
    g.add_argument("--check", action="store_true", help="exit 1 if the shipped header differs")
    h.set_defaults(func=run_header)


def _build(args: argparse.Namespace):
    from cauto_opt.drive.firmware import BuildError, build

    try:
        return build(args.out, link_timeout_ms=args.link_timeout_ms)
    except BuildError as e:
        print(f"cauto-opt firmware: {e}", file=sys.stderr)
        return None


def run_build(args: argparse.Namespace) -> int:
    res = _build(args)
    if res is None:
        return 1
    s = res.summary()
    rows = [
        ("hex", s["hex"]),
        ("flash", f"{res.flash_bytes} bytes ({100 * s['flash_fraction_with_bootloader']:.1f} % of 32256 with the bootloader)"),
        ("ram", f"{res.ram_bytes} bytes static ({100 * s['ram_fraction']:.1f} % of 2048; stack on top)"),
        ("link_timeout_ms", res.link_timeout_ms),
    ]
    emit(args, s, rows)
    return 0


#: Debian packages of the tools, for the messages.
_TOOLCHAIN_PACKAGES = "apt-get install gcc-avr avr-libc binutils-avr make"


def run_flash(args: argparse.Namespace) -> int:
    from cauto_opt.drive.firmware import check_baud, flash_command

    if args.dry_run:
        return _dry_run_flash(args)
    if args.port is None:
        raise InputError("--port", None, "the serial device of the board, e.g. /dev/ttyACM0 (only --dry-run goes without)")
    check_baud(args.baud)  # the library's check of flash_command, before any build
    avrdude = shutil.which("avrdude")
    if avrdude is None:
        raise InputError("avrdude", "not found on PATH", "avrdude installed (Debian: apt-get install avrdude)")
    if args.hex is not None:
        hex_path = _existing_hex(args.hex)
    else:
        res = _build(args)
        if res is None:
            return 1
        hex_path = res.hex_path
    cmd = flash_command(hex_path, args.port, programmer=args.programmer, baud=args.baud, avrdude=avrdude)
    print(" ".join(cmd), flush=True)
    return subprocess.run(cmd).returncode


def _existing_hex(path: Path) -> Path:
    if not path.is_file():
        raise InputError("--hex", str(path), "an existing Intel HEX file")
    return path


def _dry_run_flash(args: argparse.Namespace) -> int:
    """Print the build and avrdude command lines ``flash`` would run (shell-quoted, one a line; notes
    start with '#'). Compiles and flashes nothing; needs neither the toolchain, avrdude nor the board."""
    import shlex

    from cauto_opt.drive.firmware import build_command, flash_command, header_is_current, toolchain_missing

    hex_path = None if args.hex is None else _existing_hex(args.hex)
    build = build_command(args.out, args.link_timeout_ms) if hex_path is None else None  # checks --link-timeout-ms
    if build is not None:
        hex_path = build[1]
    avrdude = shutil.which("avrdude")
    port = args.port if args.port is not None else "PORT"
    # built before anything is printed: flash_command checks --baud
    flash = flash_command(hex_path, port, programmer=args.programmer, baud=args.baud, avrdude=avrdude or "avrdude")
    print("# dry run: the commands 'cauto-opt firmware flash' would run; nothing is compiled or flashed")
    missing = []
    if build is not None:
        print(shlex.join(build[0]))
        missing = [f"{', '.join(toolchain_missing())} (to build: {_TOOLCHAIN_PACKAGES})"] if toolchain_missing() else []
        if not header_is_current():
            print("# the build would stop: the shipped protocol header differs from protocol.py "
                  "(cauto-opt firmware header --write)")  # fmt: skip
    if avrdude is None:
        missing.append("avrdude (to flash: apt-get install avrdude)")
    print(shlex.join(flash))
    if args.port is None:
        print("# PORT: the board's serial device, e.g. --port /dev/ttyACM0")
    if missing:
        print(f"# not on PATH: {'; '.join(missing)}")
    return 0


def run_header(args: argparse.Namespace) -> int:
    from cauto_opt.drive.firmware import FIRMWARE_DIR, HEADER_NAME, generate_header, header_is_current

    text = generate_header()
    if args.check:
        ok = header_is_current()
        print(f"{FIRMWARE_DIR / HEADER_NAME}: {'up to date' if ok else 'differs from protocol.py'}")
        return 0 if ok else 1
    if args.write:
        (FIRMWARE_DIR / HEADER_NAME).write_text(text)
        print(f"wrote {FIRMWARE_DIR / HEADER_NAME}")
        return 0
    sys.stdout.write(text)
    return 0
