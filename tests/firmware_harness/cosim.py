"""A stop-and-wait host on the lockstep co-simulation (:class:`cauto_opt.drive.firmware.simulator.CosimBoard`):
the firmware's replies, its ``D`` lines and its pin edges, all on simulated time."""

from __future__ import annotations

from dataclasses import dataclass, field

from cauto_opt.drive import protocol
from cauto_opt.drive.firmware.simulator import CPU_HZ, CosimBoard

#: Simulated time after power-up before the host talks [us]: the load-cell search (120 ms) and
#: the I2C probes, with margin.
BOOT_US = 200_000


@dataclass
class CosimHost:
    board: CosimBoard
    seq: int = 0
    samples: list[tuple[int, str]] = field(default_factory=list)  # (cycle, D line)
    edges: list[tuple[int, str, int]] = field(default_factory=list)
    replies: list[tuple[int, str]] = field(default_factory=list)

    def run(self, us: float) -> None:
        """Advance simulated time, keeping every event."""
        st = self.board.step(us)
        self.edges += st.edges
        for c, text in st.lines:
            (self.samples if text.startswith("D ") else self.replies).append((c, text))

    def send(self, line: bytes, timeout_us: int = 50_000, chunk_us: int = 500) -> str:
        """Write ``line``, step until the board's reply (not a D line) arrives; the reply."""
        n = len(self.replies)
        self.board.write_line(line)
        waited = 0
        while len(self.replies) == n:
            assert waited < timeout_us, f"no reply to {line!r} within {timeout_us} us of simulated time"
            self.run(chunk_us)
            waited += chunk_us
        return self.replies[n][1]

    def _next(self) -> int:
        seq, self.seq = self.seq, (self.seq + 1) % protocol.SEQ_MODULUS
        return seq

    def handshake(self, limits: list[tuple[int, int]]) -> protocol.HandshakeAck:
        self.seq = 0
        reply = self.send(protocol.encode_handshake(self._next(), len(limits), 50))
        ack = protocol.parse_handshake_ack(protocol.parse_reply((reply + "\n").encode()))
        for ch, (lo, hi) in enumerate(limits, start=1):
            seq = self._next()
            r = self.send(protocol.encode_limits(seq, ch, lo, hi))
            assert protocol.parse_reply((r + "\n").encode()) == protocol.Reply("A", seq, ()), r
        return ack

    def pulses(self, us: list[int]) -> str:
        return self.send(protocol.encode_pulses(self._next(), us))

    def parsed_samples(self, sensors: protocol.SensorSet | None = None) -> list[protocol.SensorSample]:
        return [protocol.parse_board_line((t + "\n").encode(), sensors=sensors) for _, t in self.samples]


def seconds(cycle: int) -> float:
    return cycle / CPU_HZ
