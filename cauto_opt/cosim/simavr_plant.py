"""The firmware under simavr as the co-simulated board: drives the harness's lockstep mode
(``sim_board --cosim``, docs/protocol.md "Co-simulation harness"; :class:`cauto_opt.drive.firmware.simulator.CosimBoard`).

The host talks to a pseudo-terminal as to any board. Each host line goes into the simulated UART
(``RX``) and simulated time then advances in steps of at most :data:`STEP_US` (10 ms): one host control period
after a ``P`` line (lockstep, as the Python emulator does), and after any other line until the
firmware has answered it. Before each step the devices' registers are set from the plant's state
at the step's start through the same models as the Python emulator's (:mod:`cauto_opt.drive.sensors`:
``SET IMU``, ``SET INA``, ``SET LC``, one write); after it the plant (the twin, 1 ms steps) is
advanced over the same interval with the pulses the firmware's pins gave (``PIN`` edges: the time
from a servo pin's rise to its fall, D4..D7 = servos 1..4), each switching at the instant its pin
fell. Steps end :data:`SAMPLE_LEAD_US` before the firmware's next sample instant (its phase from the
first ``D`` line's board time, ``SAMPLE_HZ`` after): the registers the firmware reads are the
plant's state 50 us before the sample, not a step older. What the firmware writes in the interval
(replies and ``D`` lines, ``TX``) goes to the host in one write after the interval. A control period
ends just before a sample instant too (the nearest within half a period: lockstep periods of the
board's own length, one harness round trip per period at 100 Hz). Before serving the host the
firmware boots for :data:`BOOT_US` of simulated time (its load-cell search and I2C probes), as a
real board has booted before its port is opened.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import select
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["SimavrBoard", "harness_problem", "start"]

STEP_US = 10_000
#: A step ends this long before the firmware's next sample instant, so the registers it reads are the plant's of that instant [us].
SAMPLE_LEAD_US = 50
MIN_STEP_US = 20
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
        self.start_us = self.clock_us
        self.pulses: list[float | None] = [None] * channels
        self._plant_started = False
        self._sample_phase_us: float | None = None
        from cauto_opt.drive.protocol import SAMPLE_HZ

        self._sample_hz = float(SAMPLE_HZ)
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

    def _set_devices(self) -> list[str]:
        """The harness commands that set the devices' registers from the plant's state now."""
        s = self.sensors
        s.update(self.plant.state() if self._plant_started else self.plant(self.clock_us / 1e6, None))
        raw = s.raw()
        cmds = []
        if raw["imu"] is not None:
            cmds.append("SET IMU " + " ".join(str(int(v)) for v in raw["imu"]))
        if raw["ina"] is not None:
            cmds.append("SET INA " + " ".join(str(int(v) & 0xFFFF) for v in raw["ina"]))
        if raw["lc"] is not None:
            cmds.append("SET LC " + " ".join(str(int(v)) for v in raw["lc"]))
        return cmds

    def _run_step(self, cmds: list[str], us: float) -> Any:
        """The ``SET`` lines and the ``STEP`` in one write, then its output (:meth:`CosimBoard.step`)."""
        return self.sim.step(us, cmds)

    def _period_end_us(self, start_us: float) -> float:
        """Where one control period after ``start_us`` ends: ``start + period``, moved to the nearest
        instant just before a sample (within half a period) once the sample phase is known, so a period
        at the sample rate is one harness step."""
        target = start_us + self.period_us
        if self._sample_phase_us is None:
            return target
        period = 1e6 / self._sample_hz
        k = round((target + SAMPLE_LEAD_US - self._sample_phase_us) / period)
        snapped = self._sample_phase_us + k * period - SAMPLE_LEAD_US
        return snapped if abs(snapped - target) <= self.period_us / 2 and snapped > start_us + MIN_STEP_US else target

    def _next_step_us(self, limit_us: float) -> float:
        """Length of the next step: to just before the firmware's next sample instant (its D lines'
        board times give the phase), at most :data:`STEP_US`, and not past ``limit_us``."""
        now = self.clock_us
        end = now + STEP_US
        if self._sample_phase_us is not None:
            period = 1e6 / self._sample_hz
            k = math.floor((now + SAMPLE_LEAD_US - self._sample_phase_us) / period) + 1
            before = self._sample_phase_us + k * period - SAMPLE_LEAD_US
            if now + MIN_STEP_US <= before < end:
                end = before
        return max(MIN_STEP_US, min(end, limit_us) - now)

    def _step(self, limit_us: float) -> list[str]:
        """One step: the devices set from the plant now, the firmware run, then the plant advanced over
        the same interval with each servo's pulse switching at the instant its pin fell."""
        cmds = self._set_devices()
        t0 = self.clock_us
        out = self._run_step(cmds, self._next_step_us(limit_us))
        us_per_cycle = 1e6 / _CPU_HZ
        for cycle, pin, level in out.edges:
            if pin not in _SERVO_PINS:
                continue
            if level:
                self._rise[pin] = cycle
            elif pin in self._rise:
                ch = _SERVO_PINS.index(pin)
                if ch < self.channels:
                    t_edge = cycle * us_per_cycle
                    if t_edge > t0 and self._pulses() is not None:
                        self.plant(t_edge / 1e6, self._pulses())  # the old pulses until this one ended
                    self.pulses[ch] = (cycle - self._rise.pop(pin)) * us_per_cycle
        self.clock_us = out.end_cycle * us_per_cycle
        pulses = self._pulses()
        if pulses is not None:
            self.plant(self.clock_us / 1e6, pulses)
            self._plant_started = True
        texts = [text for _, text in out.lines]
        for text in texts:
            if text.startswith("D ") and self._sample_phase_us is None:
                try:
                    self._sample_phase_us = float(int(text.split(" ")[2], 16))
                except (IndexError, ValueError):
                    pass
        return texts

    def handle(self, line: bytes) -> None:
        """A host line: into the UART, then simulated time until it is answered (P: one period)."""
        wall0 = time.perf_counter()
        self.sim.write_line(line)
        lines: list[str] = []
        start = self.clock_us
        if line[:1] == b"P":
            end = self._period_end_us(start)
            while self.clock_us < end - 0.5:
                lines += self._step(end)
        else:
            while self.clock_us - start < ANSWER_WITHIN_US and not any(t[:1] in ("A", "E") for t in lines):
                lines += self._step(math.inf)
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
