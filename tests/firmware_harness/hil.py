"""Hardware in the loop without hardware: the servo firmware under simavr (the harness is the
package's ``cauto_opt/drive/firmware/sim/sim_board.c``, run by
:mod:`cauto_opt.drive.firmware.simulator`; the same one ``cauto-opt stream --port sim`` uses).

:func:`toolchain_problem` says why the tests cannot run (None if they can); :func:`build_harness`
compiles the C harness against libsimavr; :class:`SimBoard` runs a ``.hex`` with its UART on a pty
and returns the event log, which :func:`parse_log` turns into pin edges, host lines (RX) and
firmware lines (TX) with their cycle times, and :func:`check_pulses` compares every simulated
pulse with the ``P`` lines the firmware acknowledged.
"""

from __future__ import annotations

import bisect
import os
import re
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from cauto_opt.drive.firmware.simulator import SimulatedBoard, simulator_problem
from cauto_opt.drive.firmware.simulator import build_harness as _build_harness

CPU_HZ = 16_000_000
CYCLES_PER_US = CPU_HZ // 1_000_000
FRAME_CYCLES = CPU_HZ // 50
SERVO_PINS = ("D4", "D5", "D6", "D7")
LED_PIN = "D13"


def toolchain_problem() -> str | None:
    """Why the firmware cannot be built and simulated here (None when it can)."""
    why = simulator_problem()
    return None if why is None else f"firmware HIL tests SKIPPED: {why}; .ci/run installs them"


def build_harness(out_dir: Path) -> Path:
    """Compile the package's sim_board.c (cauto_opt/drive/firmware/sim/) against libsimavr into ``out_dir``."""
    return _build_harness(out_dir)


@dataclass
class Line:
    cycle: int  # newline
    first: int  # first byte
    text: str


@dataclass
class Log:
    edges: dict[str, list[tuple[int, int]]] = field(default_factory=lambda: {p: [] for p in (*SERVO_PINS, LED_PIN, "SCL")})
    rx: list[Line] = field(default_factory=list)
    tx: list[Line] = field(default_factory=list)
    resets: list[int] = field(default_factory=list)
    end: int | None = None
    faults: list[str] = field(default_factory=list)  # HX711 events (a clock held high too long)

    def pulses(self, pin: str) -> list[tuple[int, int]]:
        """(rise, fall) cycles of every complete high pulse on ``pin``."""
        out, rise = [], None
        for c, v in self.edges[pin]:
            if v == 1:
                rise = c
            elif rise is not None:
                out.append((rise, c))
                rise = None
        return out

    def frames(self) -> list[tuple[int, tuple[float, ...]]]:
        """(start cycle, widths [us] of servos 1..4) of every frame with pulses on all four servos,
        except one cut short by a reset.

        Frame = servo 1's rising edge; servo k+1 rises when servo k falls (sequential slots)."""
        starts = {}
        for i, pin in enumerate(SERVO_PINS):
            for r, f in self.pulses(pin):
                starts.setdefault(i, {})[r] = f
        out = []
        for r1, f1 in sorted(starts.get(0, {}).items()):
            widths, t = [(f1 - r1) / CYCLES_PER_US], f1
            for i in range(1, len(SERVO_PINS)):
                f = starts.get(i, {}).get(t)
                if f is None:
                    break
                widths.append((f - t) / CYCLES_PER_US)
                t = f
            if len(widths) == len(SERVO_PINS) and not any(r1 < r <= t for r in self.resets):
                out.append((r1, tuple(widths)))
        return out


_EVENT = re.compile(r"^(\d+) (PIN|RX|TX|RESET|END|CRASHED|HX711)(?: (.*))?$")


def parse_log(path: Path) -> Log:
    log = Log()
    for raw in path.read_text().splitlines():
        m = _EVENT.match(raw)
        if not m:
            raise AssertionError(f"unexpected harness log line {raw!r}")
        c, kind, rest = int(m.group(1)), m.group(2), m.group(3) or ""
        if kind == "PIN":
            name, v = rest.split()
            log.edges[name].append((c, int(v)))
        elif kind in ("RX", "TX"):
            first, _, text = rest.partition(" ")
            text = re.sub(r"\\x([0-9a-f]{2})", lambda m: chr(int(m.group(1), 16)), text)
            (log.rx if kind == "RX" else log.tx).append(Line(c, int(first), text))
        elif kind == "RESET":
            log.resets.append(c)
        elif kind == "END":
            log.end = c
        elif kind == "HX711":
            log.faults.append(raw)
        else:
            raise AssertionError(f"simulated AVR crashed: {raw}")
    return log


class SimBoard(SimulatedBoard):
    """The firmware on a simulated board (the package's :class:`SimulatedBoard`); ``pty`` is its serial port."""

    def sim_lines(self) -> Log:
        """The log so far (flushed every 0.2 s by the harness)."""
        return parse_log(self.log_path)

    def wait_for(self, predicate, timeout_s: float) -> Log:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            log = self.sim_lines()
            if predicate(log):
                return log
            time.sleep(0.1)
        raise AssertionError("simulated board: condition not reached in time")

    def stop(self) -> Log:
        self.terminate()
        log = parse_log(self.log_path)
        assert log.end is not None, f"harness ended abnormally (rc {self.proc.returncode}): {self.proc.stderr.read()}"
        return log


_P = re.compile(r"^P (\d+)((?: -?\d+)+)\*[0-9A-F]{2}$")


def replies(log: Log) -> list[tuple[Line, Line | None]]:
    """Each host line with the firmware's reply: the first line other than a ``D`` sample the
    firmware started writing after the host line reached the UART (the host waits for the reply
    before the next line)."""
    answers = [t for t in log.tx if not t.text.startswith("D ")]  # sample lines answer nothing
    starts = [t.first for t in answers]
    out = []
    for r in log.rx:
        i = bisect.bisect_right(starts, r.cycle)
        out.append((r, answers[i] if i < len(answers) else None))
    return out


def acknowledged_seq(tx: Line) -> int | None:
    """The sequence number of a firmware line that is an acknowledgement the host's parser accepts
    (checksum included), else None."""
    from cauto_opt.drive import protocol

    try:
        r = protocol.parse_reply((tx.text + "\n").encode("latin-1"))
    except protocol.ProtocolError:
        return None
    return r.seq if r.kind == "A" else None


def accepted_pulses(log: Log) -> list[tuple[int, int, tuple[int, ...]]]:
    """(RX newline cycle, acknowledgement cycle, pulses) of every P line the firmware acknowledged,
    in order. The acknowledgement cycle is that of its first byte (the firmware publishes the
    pulses before queueing the A)."""
    out = []
    for r, reply in replies(log):
        m = _P.match(r.text.rstrip("\r"))
        if m and reply is not None and acknowledged_seq(reply) == int(m.group(1)):
            out.append((r.cycle, reply.first, tuple(int(x) for x in m.group(2).split())))
    return out


def check_pulses(log: Log, tolerance_us: float = 1.0) -> dict[str, float]:
    """Every frame's four pulse widths are those of one acknowledged P line, within
    ``tolerance_us``: the latest one acknowledged before the frame started, or one that reached
    the UART after it but before the frame started (the firmware may have published it before
    acknowledging). Returns the largest error [us] and counts; raises AssertionError otherwise."""
    cmds = accepted_pulses(log)
    assert cmds, "no P line was acknowledged"
    frames = log.frames()
    worst, checked = 0.0, 0
    for start, widths in frames:
        lo = max((i for i, (_, ack, _) in enumerate(cmds) if ack < start), default=None)
        hi = max((i for i, (rx, _, _) in enumerate(cmds) if rx < start), default=None)
        assert hi is not None, f"pulses at cycle {start} before any acknowledged P line"
        cand = range(lo if lo is not None else 0, hi + 1)
        errs = [max(abs(w - p) for w, p in zip(widths, cmds[j][2], strict=True)) for j in cand]
        best = min(errs)
        assert best <= tolerance_us, (
            f"frame at {start / CPU_HZ:.4f} s: widths {widths} us; commanded candidates "
            f"{[cmds[j][2] for j in cand]} (error {best:.3f} us)"
        )
        worst, checked = max(worst, best), checked + 1
    return {"frames": checked, "commands": len(cmds), "max_error_us": worst}


def frame_periods_us(log: Log, since: int = 0, until: int | None = None) -> list[float]:
    """Intervals between consecutive rising edges of servo 1 [us] within [since, until]."""
    rises = [r for r, _ in log.pulses(SERVO_PINS[0]) if r >= since and (until is None or r <= until)]
    return [(b - a) / CYCLES_PER_US for a, b in zip(rises, rises[1:], strict=False)]


def stream_cli(port: str, *extra: str, timeout_s: float = 120.0) -> tuple[int, dict, str]:
    """Run the real ``cauto-opt stream`` on ``port``; (exit status, JSON summary, stderr)."""
    import json
    import sys

    env = dict(os.environ, MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "cauto_opt.cli.main", "stream", "--port", port, "--json", *extra]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
    try:
        summary = json.loads(res.stdout)
    except ValueError:
        raise AssertionError(f"stream printed no JSON (rc {res.returncode}): {res.stdout[-500:]} {res.stderr[-2000:]}") from None
    return res.returncode, summary, res.stderr


class Host:
    """A minimal host on the board's pty: one line out, its reply back (stop-and-wait)."""

    def __init__(self, port: str, timeout_s: float = 2.0) -> None:
        import serial

        self.port = serial.Serial(port, 115200, timeout=timeout_s)
        self.seq = 0
        self.samples: list[bytes] = []

    def send(self, line: bytes) -> str:
        """Write ``line``, return the reply (``D`` sample lines before it are kept in :attr:`samples`)."""
        self.port.write(line)
        while True:
            reply = self.port.readline()
            assert reply.endswith(b"\n"), f"no reply to {line!r} (got {reply!r})"
            if not reply.startswith(b"D "):
                return reply.decode("ascii").rstrip("\n")
            self.samples.append(reply)

    def _next(self) -> int:
        seq, self.seq = self.seq, (self.seq + 1) % 65536
        return seq

    def handshake(self, limits: list[tuple[int, int]], sensors: str = "none") -> None:
        """``H`` and one ``L`` per channel; every reply must be an acknowledgement that the host's
        parser accepts (checksum included), the handshake's naming ``sensors``."""
        from cauto_opt.drive import protocol

        self.seq = 0
        r = protocol.parse_reply((self.send(protocol.encode_handshake(self._next(), len(limits), 50)) + "\n").encode())
        assert (r.kind, r.seq, r.payload) == ("A", 0, (str(protocol.PROTOCOL_VERSION), str(len(limits)), sensors)), r
        for ch, (lo, hi) in enumerate(limits, start=1):
            seq = self._next()
            r = protocol.parse_reply((self.send(protocol.encode_limits(seq, ch, lo, hi)) + "\n").encode())
            assert (r.kind, r.seq, r.payload) == ("A", seq, ()), r

    def pulses(self, us: list[int]) -> str:
        from cauto_opt.drive import protocol

        return self.send(protocol.encode_pulses(self._next(), us))

    def close(self) -> None:
        self.port.close()
