"""The firmware under simavr as the co-simulated board: drives the harness's lockstep mode
(``sim_board --cosim``, docs/protocol.md "Co-simulation harness"; :class:`cauto_opt.drive.firmware.simulator.CosimBoard`).

The host talks to a pseudo-terminal as to any board. Each host line goes into the simulated UART
(``RX``) and simulated time then advances in steps of :data:`STEP_US` (2 ms): one host control period
after a ``P`` line (lockstep, as the Python emulator does), and after any other line until the
firmware has answered it (the boot included). Before each step the plant (the twin) is advanced to
that instant with the pulses the firmware's pins have been giving (``PIN`` edges: the time from a
servo pin's rise to its fall, D4..D7 = servos 1..4), and the devices' registers are set from the
plant's state through the same models as the Python emulator's (:mod:`cauto_opt.drive.sensors`:
``SET IMU``, ``SET INA``, ``SET LC``). What the firmware writes in the interval (replies and ``D``
lines, ``TX``) goes to the host in one write after the interval. The devices' registers are thus
at most one step (2 ms) older than the instant the firmware reads them (the twin itself steps at
1 ms); a 1 ms step would halve that at twice the pipe round trips. Before serving the host the
firmware boots for :data:`BOOT_US` of simulated time (its load-cell search and I2C probes), as a
real board has booted before its port is opened.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import select
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["SimavrBoard", "harness_problem", "start"]

STEP_US = 2000
#: Simulated time the firmware boots before the host is served [us] (load-cell search 120 ms, I2C probes).
BOOT_US = 200_000
#: Longest simulated wait for the firmware's answer to a line other than P (boot included) [us].
ANSWER_WITHIN_US = 3_000_000
_CPU_HZ = 16_000_000
_SERVO_PINS = ("D4", "D5", "D6", "D7")


def harness_problem() -> str | None:
    """Why the simavr harness cannot run the co-simulation here (None when it can)."""
    from cauto_opt.drive.firmware import simulator

    if not hasattr(simulator, "CosimBoard"):
        return "the simavr harness has no co-simulation mode in this version"
    return simulator.simulator_problem()


class SimavrBoard(threading.Thread):
    """The lockstep driver on a pty (see the module docstring).

    Attributes
    ----------
    pty : str
        The board's serial port for the host.
    clock_us : float
        Simulated time [us].
    advance_wall_s : float
        Wall time spent stepping the harness, the plant and the devices [s].
    firmware : str
        Which firmware runs (the .hex and its sha256).
    """

    def __init__(self, cosim_board: Any, plant: Any, sensors: Any, period_s: float, firmware: str, channels: int) -> None:
        super().__init__(daemon=True, name="simavr-cosim-driver")
        import tty

        self.sim = cosim_board
        self.plant = plant
        sensors.configure()  # the firmware's boot-time writes, which the harness's own registers take
        self.sensors = sensors
        self.period_us = int(round(period_s * 1e6))
        self.firmware = firmware
        self.channels = channels
        self.clock_us = cosim_board.cycle / (_CPU_HZ / 1e6)
        self.advance_wall_s = 0.0
        self.pulses: list[float | None] = [None] * channels
        self._rise: dict[str, int] = {}
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.pty = os.ttyname(self._slave)
        self._halt = threading.Event()
        self.error: str | None = None

    def _pulses(self) -> tuple[int, ...] | None:
        if any(p is None for p in self.pulses):
            return None
        return tuple(int(round(p)) for p in self.pulses)  # type: ignore[arg-type]

    def _step(self) -> list[str]:
        """One step: plant to now, devices set, the firmware run; its lines."""
        state = self.plant(self.clock_us / 1e6, self._pulses())
        s = self.sensors
        s.update(state)
        raw = s.raw()
        if raw["imu"] is not None:
            self.sim.set_imu(raw["imu"])
        if raw["ina"] is not None:
            self.sim.set_ina([v & 0xFFFF for v in raw["ina"]])
        if raw["lc"] is not None:
            self.sim.set_loadcells(raw["lc"])
        out = self.sim.step(STEP_US)
        for cycle, pin, level in out.edges:
            if pin not in _SERVO_PINS:
                continue
            if level:
                self._rise[pin] = cycle
            elif pin in self._rise:
                ch = _SERVO_PINS.index(pin)
                if ch < self.channels:
                    self.pulses[ch] = (cycle - self._rise.pop(pin)) / (_CPU_HZ / 1e6)
        self.clock_us = out.end_cycle / (_CPU_HZ / 1e6)
        return [text for _, text in out.lines]

    def handle(self, line: bytes) -> None:
        """A host line: into the UART, then simulated time until it is answered (P: one period)."""
        wall0 = time.perf_counter()
        self.sim.write_line(line)
        lines: list[str] = []
        if line[:1] == b"P":
            for _ in range(max(1, self.period_us // STEP_US)):
                lines += self._step()
        else:
            waited = 0
            while waited < ANSWER_WITHIN_US and not any(t[:1] in ("A", "E") for t in lines):
                lines += self._step()
                waited += STEP_US
        self.advance_wall_s += time.perf_counter() - wall0
        if lines:
            os.write(self._master, "".join(t + "\n" for t in lines).encode("ascii", "replace"))

    def run(self) -> None:
        buf = b""
        while not self._halt.is_set():
            try:
                r, _, _ = select.select([self._master], [], [], 0.02)
                chunk = os.read(self._master, 4096) if r else b""
            except (OSError, ValueError):
                return
            for c in chunk:
                if c == 0x0A:
                    try:
                        self.handle(buf)
                    except Exception as e:  # noqa: BLE001 - the harness ended: the host sees silence
                        self.error = f"{type(e).__name__}: {e}"
                        return
                    buf = b""
                else:
                    buf += bytes((c,))

    def close(self) -> None:
        self._halt.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(2.0)
        self.sim.close()
        for fd in (self._slave, self._master):
            try:
                os.close(fd)
            except OSError:
                pass


def start(plant: Any, sensors: Any, period_s: float, stack: contextlib.ExitStack) -> SimavrBoard:
    """Build (cached) and start the harness in lockstep mode with ``sensors``' devices; closed by ``stack``."""
    import tempfile

    from cauto_opt.drive.firmware import simulator

    built = simulator.ensure_built()
    logdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="cauto_opt_cosim_")))
    devices = simulator.SimDevices(imu=sensors.imu, ina=sensors.ina, loadcells=len(sensors.cells))
    board = simulator.CosimBoard(built.harness, built.hex_path, logdir / "sim.log", devices)
    stack.callback(board.close)
    board.step(BOOT_US)
    digest = hashlib.sha256(Path(built.hex_path).read_bytes()).hexdigest()
    driver = SimavrBoard(board, plant, sensors, period_s, f"servo firmware {Path(built.hex_path).name} sha256 {digest} "
                         "under simavr (ATmega328P, 16 MHz)", plant.n)  # fmt: skip
    driver.start()
    stack.callback(driver.close)
    return driver
