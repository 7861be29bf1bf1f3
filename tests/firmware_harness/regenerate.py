"""Write the board's replies into golden_transcript.txt by running the firmware under simavr.

    .venv/bin/python -m tests.firmware_harness.regenerate           # rewrite every "< " line
    .venv/bin/python -m tests.firmware_harness.regenerate --check   # exit 1 if one differs

The ``> `` lines and the comments are kept as written; each ``< `` line becomes the reply the
firmware (built from the working tree) gave to the host line before it, with its checksum, so the
transcript's replies are the firmware's, not typed. The replays (tests/test_firmware_hil.py,
tests/test_serial_link.py) then hold the firmware and the Python emulator to them.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from cauto_opt.drive import firmware
from tests.firmware_harness.hil import Host, SimBoard, build_harness, toolchain_problem
from tests.firmware_harness.transcript import PATH, read_transcript


def firmware_replies(path: Path = PATH) -> list[str]:
    """The firmware's reply to every host line of the transcript at ``path``, in order."""
    why = toolchain_problem()
    if why:
        raise SystemExit(why)
    steps = read_transcript(path)
    with tempfile.TemporaryDirectory(prefix="cauto_opt_transcript_") as tmp:
        d = Path(tmp)
        fw = firmware.build(d / "fw")
        harness = build_harness(d)
        with SimBoard(harness, fw.hex_path, d / "sim.log") as sim:
            host = Host(sim.pty)
            try:
                replies = [host.send(line) for line, _ in steps]
            finally:
                host.close()
            sim.stop()
    return replies


def rewrite(text: str, replies: list[str]) -> str:
    """``text`` with its ``< `` lines replaced, in order, by ``replies``."""
    out, it = [], iter(replies)
    for raw in text.splitlines():
        out.append(f"< {next(it)}" if raw.startswith("< ") else raw)
    if next(it, None) is not None:
        raise AssertionError("more replies than '< ' lines")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 if a reply differs")
    args = ap.parse_args(argv)
    old = PATH.read_text()
    new = rewrite(old, firmware_replies())
    if args.check:
        diff = [(a, b) for a, b in zip(old.splitlines(), new.splitlines(), strict=True) if a != b]
        for a, b in diff:
            print(f"transcript: {a!r}\nfirmware:   {b!r}")
        return 1 if diff else 0
    PATH.write_text(new)
    print(f"wrote {PATH} ({sum(1 for line in new.splitlines() if line.startswith('< '))} replies)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
