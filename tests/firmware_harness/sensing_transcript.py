"""Golden transcript of protocol version 3 with sensors (golden_sensing_transcript.txt), on the
lockstep co-simulation, where it is deterministic to the microsecond.

    .venv/bin/python -m tests.firmware_harness.sensing_transcript           # rewrite the board's lines
    .venv/bin/python -m tests.firmware_harness.sensing_transcript --check   # exit 1 if one differs

Lines of the file: ``# `` comments, ``> `` a host line, ``< `` the board's reply, ``~ <us>``
run that much simulated time, ``= <command>`` a harness command (``SET IMU ...``), ``<D `` a
sample line the board wrote (after the ``~`` or ``>`` that let simulated time pass). The ``#``,
``>``, ``~`` and ``=`` lines are written by hand; the ``<`` and ``<D`` lines by running the firmware.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from cauto_opt.drive.firmware import simulator
from cauto_opt.drive.firmware.simulator import CosimBoard, SimDevices
from tests.firmware_harness.cosim import BOOT_US, CosimHost

PATH = Path(__file__).resolve().parent / "golden_sensing_transcript.txt"
DEVICES = SimDevices(imu=True, ina=True, loadcells=2, imu_raw=(120, -340, 16400, 131, -262, 5),
                     ina_raw=(0x2EE0, 5000, 500), loadcell_raw=(-5, 70000))  # fmt: skip


def replay(build: simulator.SimBuild, text: str) -> str:
    """``text`` with its ``<`` and ``<D`` lines replaced by what the firmware writes."""
    out: list[str] = []
    with tempfile.TemporaryDirectory(prefix="cauto_opt_sensing_") as tmp:
        host = CosimHost(CosimBoard(build.harness, build.hex_path, Path(tmp) / "sim.log", DEVICES))
        try:
            host.run(BOOT_US)
            for raw in text.splitlines():
                if raw.startswith("<"):
                    continue
                out.append(raw)
                n = len(host.samples)
                if raw.startswith("> "):
                    out.append("< " + host.send(raw[2:].encode() + b"\n"))
                elif raw.startswith("~ "):
                    host.run(float(raw[2:]))
                elif raw.startswith("= "):
                    host.board._send(raw[2:])
                out += [f"<D {t}" for _, t in host.samples[n:]]
        finally:
            host.board.close()
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 if a line differs")
    args = ap.parse_args(argv)
    why = simulator.simulator_problem()
    if why:
        raise SystemExit(why)
    old = PATH.read_text()
    new = replay(simulator.ensure_built(), old)
    if args.check:
        diff = [(a, b) for a, b in zip(old.splitlines(), new.splitlines(), strict=False) if a != b]
        for a, b in diff:
            print(f"transcript: {a!r}\nfirmware:   {b!r}")
        return 1 if diff or len(old.splitlines()) != len(new.splitlines()) else 0
    PATH.write_text(new)
    print(f"wrote {PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
