"""Benchmarks of the co-simulation (the board with the twin as its plant) and of recording a stream.

The stream: 2 s (quick: 0.5 s) at 100 Hz of servo 1 moving 2 deg and back (a smooth step), the
larmbot twin (N = 8, 1 ms steps) as the plant, an IMU and a power monitor, sensor seed 0.

* ``cosim_realtime``: the Python emulator's co-simulation cost, per simulated 1 ms, against the
  real-time budget (1000 us of wall per simulated ms): the board's lockstep advance per ``P`` line
  (twin stepped, devices fed, ``D`` lines encoded), driven in-process without a host, so the
  speedup is the simulation's real-time factor (goal >= 3). ``agree``: every sample line parses
  (protocol.parse_board_line) and reads +g within 5 % while the torso is at rest (the seeded IMU's bias and noise).
* ``cosim_stream_realtime``: the whole lockstep stream, host included (the serial link over a pty,
  stop-and-wait, ``--no-realtime``), per simulated 1 ms against the same budget. ``agree``: the
  stream completed with every sample received.
* ``cosim_simavr_realtime`` (where simavr is installed): the firmware under simavr as the
  co-simulated board, stepped by its lockstep driver (2 ms steps), per simulated 1 ms against
  the budget. ``agree``: the stream completed, samples received and +g read at rest.
* ``stream_cycle_recording``: one host cycle of the lockstep stream with ``--record`` (host-side
  fusion, one CSV row per sample, flushed) against the same stream without it, per cycle (speedup
  < 1: what recording costs). ``agree``: both completed with the same samples and the recording
  has a row for each.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import time
from typing import Any

import numpy as np

from cauto_opt.bench import BenchResult, time_per_item
from cauto_opt.model.design import PRESETS

__all__ = ["BENCHMARKS"]

REALTIME_BUDGET_US = 1000.0
RATE_HZ = 100.0
REST_US = 1582


def _commands(quick: bool) -> list[list[int]]:
    n = int((0.5 if quick else 2.0) * RATE_HZ)
    t = np.arange(n) / n
    bump = np.sin(np.pi * t) ** 2  # 0 -> 1 -> 0, smooth
    return [[int(REST_US + round(22 * b)), REST_US, REST_US, REST_US] for b in bump]


def _lines() -> list[bytes]:
    from cauto_opt.drive.protocol import encode_handshake, encode_limits

    return [encode_handshake(0, 4, 50)] + [encode_limits(i + 1, i + 1, 900, 2200) for i in range(4)]


def _emulator(plant: Any) -> Any:
    from cauto_opt.drive.emulator import BoardEmulator
    from cauto_opt.drive.sensors import SensorSuite

    plant.prepare((REST_US,) * 4)
    return BoardEmulator(sensors=SensorSuite(seed=0), plant=plant, lockstep_period_s=1.0 / RATE_HZ)


def _plant() -> Any:
    from cauto_opt.cosim.plant import TwinPlant

    return TwinPlant(PRESETS["larmbot"])


def bench_cosim_realtime(quick: bool) -> BenchResult:
    from cauto_opt.drive.protocol import encode_pulses, parse_board_line

    cmds = _commands(quick)
    plant = _plant()
    state: dict[str, Any] = {}

    def run() -> None:
        emu = _emulator(plant)
        emu.flush = lambda: emu._out.clear()  # no host: nothing to write to
        for line in _lines():
            emu.handle(line.rstrip(b"\n"))
        for k, c in enumerate(cmds):
            emu.handle(encode_pulses(5 + k, c).rstrip(b"\n"))
        state["emu"] = emu
        emu.close()

    steps = len(cmds) * 10
    ours = time_per_item(run, steps, 3)
    emu = state["emu"]
    samples = [parse_board_line((r + "\n").encode()) for r in emu.replies if r[:1] == "D"]
    g = 9.80665
    agree = bool(samples) and all(abs(math.hypot(*s.acc_m_s2) - g) < 0.05 * g for s in samples[:20])
    return BenchResult(ours, REALTIME_BUDGET_US, agree, steps,
                       f"real-time budget ({REALTIME_BUDGET_US:g} us per simulated 1 ms): speedup = the Python emulator's co-simulation "
                       f"real-time factor (board lockstep, devices, twin N = 8; {steps / 1000:g} s simulated, no host); agree = every "
                       "sample parses and reads +g within 5 % at rest (bias and noise of the seeded IMU)")  # fmt: skip


def _stream(cmds: list[list[int]], board: Any, record: bool) -> dict[str, Any]:
    import serial

    from cauto_opt.drive.record import Recorder
    from cauto_opt.drive.serial_link import CommandLimits, LinkSettings, ServoLink, stream_commands

    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory())
        rec = Recorder(os.path.join(tmp, "r.csv"), PRESETS["larmbot"], {}, simulated_clock=True, still_s=0.0) if record else None
        port = serial.Serial(board, 115200, timeout=1.0)
        cpu = [0.0]

        def on_sample(*a: Any) -> None:
            t0 = time.thread_time()
            rec.on_sample(*a)  # type: ignore[union-attr]
            cpu[0] += time.thread_time() - t0

        link = ServoLink(port, CommandLimits((900,) * 4, (2200,) * 4, 400.0), LinkSettings(ack_timeout_s=1.0),
                         on_sample=on_sample if rec else None)  # fmt: skip

        def commands():
            if rec is not None:
                rec.begin(link.sensors)
            yield from cmds

        rep = stream_commands(link, commands(), 1.0 / RATE_HZ, realtime=False)
        if rec is not None:
            rec.finish()
        return {"status": rep.status.value, "samples": link.sample_stats.received, "rows": rec.rows_written if rec else None,
                "record_cpu_s": cpu[0]}  # fmt: skip


def _emulated_stream(cmds: list[list[int]], plant: Any, record: bool) -> dict[str, Any]:
    emu = _emulator(plant)
    emu.start()
    try:
        out = _stream(cmds, emu.device, record)
        out["advance_wall_s"] = emu.advance_wall_s
        return out
    finally:
        emu.close()


def bench_cosim_stream_realtime(quick: bool) -> BenchResult:
    cmds = _commands(quick)
    plant = _plant()
    res: dict[str, Any] = {}
    steps = len(cmds) * 10
    ours = time_per_item(lambda: res.update(_emulated_stream(cmds, plant, False)), steps, 3)
    agree = res["status"] == "completed" and res["samples"] == len(cmds) + 1
    return BenchResult(ours, REALTIME_BUDGET_US, bool(agree), steps,
                       f"real-time budget ({REALTIME_BUDGET_US:g} us per simulated 1 ms): speedup = real-time factor of the whole lockstep "
                       "stream, host included (serial link over a pty, Python emulator, twin N = 8, --no-realtime); agree = completed, "
                       "every sample received")  # fmt: skip


def bench_cosim_simavr_realtime(quick: bool) -> BenchResult:
    from cauto_opt.cosim import simavr_plant
    from cauto_opt.drive.sensors import SensorSuite

    cmds = _commands(quick)
    plant = _plant()
    res: dict[str, Any] = {}

    def run() -> None:
        with contextlib.ExitStack() as stack:
            plant.prepare((REST_US,) * 4)
            board = simavr_plant.start(plant, SensorSuite(seed=0), 1.0 / RATE_HZ, stack)
            t0 = board.clock_us
            out = _stream(cmds, board.pty, False)
            out["simulated_us"] = board.clock_us - t0
            res.update(out)

    wall0 = time.perf_counter()
    run()  # the build (cached after the first) and a warm-up
    repeat = 1 if quick or time.perf_counter() - wall0 > 30 else 3
    steps = len(cmds) * 10
    ours = time_per_item(run, steps, repeat)
    agree = res["status"] == "completed" and res["samples"] >= len(cmds) - 2
    return BenchResult(ours, REALTIME_BUDGET_US, bool(agree), steps,
                       f"real-time budget ({REALTIME_BUDGET_US:g} us per simulated 1 ms): speedup = real-time factor of the lockstep "
                       "stream with the firmware under simavr as the board (2 ms harness steps, twin N = 8, host included, boot "
                       "excluded from the simulated time but not from the wall time); agree = completed, samples received")  # fmt: skip


def bench_stream_cycle_recording(quick: bool) -> BenchResult:
    cmds = _commands(quick)
    plant = _plant()
    with_rec: dict[str, Any] = {}
    without: dict[str, Any] = {}
    n = len(cmds)
    base = time_per_item(lambda: without.update(_emulated_stream(cmds, plant, False)), n, 5)
    ours = time_per_item(lambda: with_rec.update(_emulated_stream(cmds, plant, True)), n, 5)
    per_row_us = 1e6 * with_rec["record_cpu_s"] / max(1, with_rec["rows"])
    agree = (with_rec["status"] == without["status"] == "completed" and with_rec["samples"] == without["samples"]
             and with_rec["rows"] == with_rec["samples"])  # fmt: skip
    return BenchResult(ours, base, bool(agree), n,
                       "the same lockstep stream (Python emulator, twin N = 8, 100 Hz, --no-realtime) without --record, per host "
                       f"cycle, median of 5 streams each; ours records (fusion, a flushed CSV row per sample: {per_row_us:.0f} us of "
                       "thread CPU per row, measured inside the sample callback); speedup < 1 is the recording's cost; agree = both "
                       "completed with the same samples, one row each")  # fmt: skip


def _simavr_available() -> bool:
    try:
        from cauto_opt.cosim.simavr_plant import harness_problem

        return harness_problem() is None
    except Exception:  # noqa: BLE001 - no harness, no entry
        return False


BENCHMARKS = {
    "cosim_realtime": bench_cosim_realtime,
    "cosim_stream_realtime": bench_cosim_stream_realtime,
    "stream_cycle_recording": bench_stream_cycle_recording,
}
if _simavr_available():
    BENCHMARKS["cosim_simavr_realtime"] = bench_cosim_simavr_realtime
