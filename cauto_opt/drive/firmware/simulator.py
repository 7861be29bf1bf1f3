"""The servo firmware on a simulated ATmega328P (simavr), its UART on a pseudo-terminal.

``sim/sim_board.c`` (package data) is a small C program on libsimavr: it loads the firmware's
``.hex``, bridges UART 0 to a pty and logs every servo-pin edge with its CPU cycle (format at the
top of the C file). It is what the hardware-in-the-loop tests run (``tests/firmware_harness``)
and what ``cauto-opt stream --port sim`` streams to. It also models the board's sensors at
register level (:class:`SimDevices`: an MPU-6050 and an INA219 on the TWI, HX711 load cells on
GPIO, a stuck bus) and has a lockstep co-simulation mode driven through pipes
(:class:`CosimBoard`; the pipe protocol is in docs/protocol.md, "Co-simulation harness").

:func:`simulator_problem` says why it cannot run here (None when it can); :func:`ensure_built`
compiles the harness (host C compiler, libsimavr) and the firmware (avr-gcc) on demand into a
directory keyed by a hash of the sources, under :func:`cauto_opt.model.compile_cache.cache_dir`
(a temporary directory when that is not writable); :class:`SimulatedBoard` runs it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cauto_opt.drive import firmware

__all__ = [
    "APT_HINT",
    "CPU_HZ",
    "HARNESS_SOURCE",
    "CosimBoard",
    "CosimStep",
    "SimBuild",
    "SimDevices",
    "SimulatedBoard",
    "build_harness",
    "ensure_built",
    "simulator_problem",
]

HARNESS_SOURCE = firmware.FIRMWARE_DIR / "sim" / "sim_board.c"
SIMAVR_HEADER = Path("/usr/include/simavr/sim_avr.h")
APT_HINT = "apt-get install gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config"
HARNESS_NAME = "sim_board"
#: The simulated ATmega328P's clock [Hz] (harness times are CPU cycles of it).
CPU_HZ = 16_000_000


@dataclass(frozen=True)
class SimDevices:
    """The sensors the harness attaches to the simulated board (none: a servo-only board).

    Attributes
    ----------
    imu, ina : bool
        An MPU-6050 at I2C 0x68 / an INA219 at 0x40.
    loadcells : int
        HX711 load cells on tendons 1..loadcells (0..4), converting at ``loadcell_sps``.
    imu_raw : 6 ints
        ACCEL_X/Y/Z, GYRO_X/Y/Z register values (signed counts) until changed (co-simulation).
    ina_raw : 3 ints
        Bus voltage, current, power register values (raw 16 bits).
    loadcell_raw : ints
        The load cells' conversions (signed 24-bit counts).
    stuck_bus : bool
        SDA held low: no START condition completes.
    """

    imu: bool = False
    ina: bool = False
    loadcells: int = 0
    loadcell_sps: float = 80.0
    imu_raw: tuple[int, ...] = (0, 0, 0, 0, 0, 0)
    ina_raw: tuple[int, ...] = (0, 0, 0)
    loadcell_raw: tuple[int, ...] = ()
    stuck_bus: bool = False

    def args(self) -> list[str]:
        """The harness's command-line options for these devices."""
        out: list[str] = []
        if self.imu:
            out += ["--imu", "--imu-raw", ",".join(str(int(v)) for v in self.imu_raw)]
        if self.ina:
            out += ["--ina", "--ina-raw", ",".join(str(int(v)) for v in self.ina_raw)]
        if self.loadcells:
            out += ["--loadcells", str(self.loadcells), "--lc-sps", f"{self.loadcell_sps:g}"]
            if self.loadcell_raw:
                out += ["--lc-raw", ",".join(str(int(v)) for v in self.loadcell_raw)]
        if self.stuck_bus:
            out.append("--stuck-bus")
        return out


def simulator_problem() -> str | None:
    """Why the firmware cannot be built and simulated here (None when it can)."""
    missing = firmware.toolchain_missing()
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        missing.append("cc")
    if not SIMAVR_HEADER.exists():
        missing.append("libsimavr-dev")
    if missing:
        return f"missing {', '.join(missing)} (Debian: {APT_HINT})"
    return None


def build_harness(out_dir: Path) -> Path:
    """Compile ``sim/sim_board.c`` against libsimavr into ``out_dir``; the executable's path."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise firmware.BuildError("no host C compiler (cc) for the simavr harness")
    try:
        flags = subprocess.run(["pkg-config", "--cflags", "--libs", "simavr"], capture_output=True, text=True,
                               check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        flags = ["-I/usr/include/simavr", "-lsimavr"]
    out_dir.mkdir(parents=True, exist_ok=True)
    exe = out_dir / HARNESS_NAME
    cmd = [cc, "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(HARNESS_SOURCE), *flags, "-lelf"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise firmware.BuildError(f"simavr harness build failed: {' '.join(cmd)}\n{res.stderr[-2000:]}")
    return exe


@dataclass(frozen=True)
class SimBuild:
    """A built harness and firmware (``cached``: reused from an earlier build)."""

    harness: Path
    hex_path: Path
    link_timeout_ms: int
    cached: bool


def _source_key(link_timeout_ms: int) -> str:
    h = hashlib.sha256(f"link_timeout_ms={link_timeout_ms}\n".encode())
    files = sorted(p for p in firmware.FIRMWARE_DIR.iterdir() if p.is_file() and p.suffix in (".c", ".h", ""))
    for p in [*files, HARNESS_SOURCE]:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d):
            pass
        return True
    except OSError:
        return False


def ensure_built(link_timeout_ms: int = firmware.DEFAULT_LINK_TIMEOUT_MS, base: Path | None = None) -> SimBuild:
    """The harness and the ``.hex`` for this source tree, built on first use.

    ``base`` defaults to ``cache_dir()/firmware-sim`` (a fresh temporary directory if that is not
    writable). A build goes to a private directory renamed into place, so concurrent callers do
    not see half-written files.

    Raises
    ------
    InputError
        A tool is missing (see :func:`simulator_problem`).
    BuildError
        A compiler failed.
    """
    from cauto_opt.errors import InputError
    from cauto_opt.model.compile_cache import cache_dir

    why = simulator_problem()
    if why:
        raise InputError("--port sim", "simavr", f"an installed simulator toolchain ({why})")
    if base is None:
        base = cache_dir() / "firmware-sim"
        if not _writable(base):
            base = Path(tempfile.mkdtemp(prefix="cauto_opt_sim_"))
    key = _source_key(link_timeout_ms)
    final = base / key
    harness, hexf = final / HARNESS_NAME, final / firmware.HEX_NAME
    if harness.is_file() and hexf.is_file():
        return SimBuild(harness, hexf, link_timeout_ms, cached=True)
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=base))
    try:
        firmware.build(tmp, link_timeout_ms=link_timeout_ms)
        build_harness(tmp)
        try:
            os.replace(tmp, final)
        except OSError:  # another process got there first (non-empty target)
            if not (harness.is_file() and hexf.is_file()):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return SimBuild(harness, hexf, link_timeout_ms, cached=False)


class SimulatedBoard:
    """The harness running ``hex_path``; :attr:`pty` is the board's serial port.

    Parameters
    ----------
    harness, hex_path : Path
    log_path : Path
        Event log of the harness (pin edges, UART lines).
    speed : float
        Simulated time per wall-clock time (1: real time, as a host's timeouts expect).
    """

    def __init__(self, harness: Path, hex_path: Path, log_path: Path, speed: float = 1.0,
                 devices: SimDevices | None = None) -> None:  # fmt: skip
        self.log_path = Path(log_path)
        extra = devices.args() if devices is not None else []
        self.proc = subprocess.Popen([str(harness), str(hex_path), str(log_path), "--speed", str(speed), *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line.startswith("PTY "):
            self.proc.kill()
            err = self.proc.stderr.read() if self.proc.stderr else ""
            self.proc.wait()
            raise firmware.BuildError(f"simavr harness did not start: {line!r} {err[-1000:]}")
        self.pty = line.split()[1]

    def reset(self) -> None:
        """Reset the AVR (the reset button / the DTR pulse of an Arduino)."""
        self.proc.send_signal(signal.SIGUSR1)

    def terminate(self, timeout_s: float = 10.0) -> int:
        """End the simulation (SIGTERM; the harness writes END to the log); its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def close(self) -> None:
        """Kill the harness if it still runs, close its pipes (idempotent)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()

    def __enter__(self) -> SimulatedBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class CosimStep:
    """What one ``STEP`` of the co-simulation produced.

    Attributes
    ----------
    end_cycle : int
        Simulated CPU cycle at its end (16 MHz, since the start).
    edges : list of (cycle, pin name, level)
        Servo pins D4..D7 and the LED D13.
    lines : list of (cycle, text)
        Lines the firmware wrote (replies and D lines, checksum included, without newline), at the
        cycle of their newline.
    """

    end_cycle: int
    edges: list[tuple[int, str, int]] = field(default_factory=list)
    lines: list[tuple[int, str]] = field(default_factory=list)


class CosimBoard:
    """The firmware under simavr in lockstep: simulated time moves only in :meth:`step`.

    Parameters
    ----------
    harness, hex_path : Path
    log_path : Path
        The harness's event log (as :class:`SimulatedBoard`'s).
    devices : SimDevices
        The register values given here hold until :meth:`set_imu` / :meth:`set_ina` /
        :meth:`set_loadcells` change them.
    """

    def __init__(self, harness: Path, hex_path: Path, log_path: Path, devices: SimDevices | None = None) -> None:
        extra = devices.args() if devices is not None else []
        self.proc = subprocess.Popen([str(harness), str(hex_path), str(log_path), "--cosim", *extra],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1)  # fmt: skip
        first = self._readline()
        if not first.startswith("READY "):
            self.close()
            raise firmware.BuildError(f"simavr harness did not start in co-simulation mode: {first!r}")
        self.cycle = int(first.split()[1])

    def _readline(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise firmware.BuildError(f"simavr harness ended: {err[-1000:]}")
        return line.rstrip("\n")

    def _send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")

    def set_imu(self, raw: Sequence[int]) -> None:
        """ACCEL_X/Y/Z, GYRO_X/Y/Z registers (signed counts) from now on."""
        self._send("SET IMU " + " ".join(str(int(v)) for v in raw))

    def set_ina(self, raw: Sequence[int]) -> None:
        """Bus voltage, current, power registers (raw 16 bits) from now on."""
        self._send("SET INA " + " ".join(str(int(v)) for v in raw))

    def set_loadcells(self, raw: Sequence[int]) -> None:
        """The load cells' next conversions (signed 24-bit counts)."""
        self._send("SET LC " + " ".join(str(int(v)) for v in raw))

    def set_loadcell_rate(self, sps: float) -> None:
        """The load cells' conversion rate from now on [1/s] (0: silent, no more conversions)."""
        self._send(f"SET LCSPS {float(sps):g}")

    def set_stuck_bus(self, stuck: bool) -> None:
        """Hold SDA low from now on (True: no START completes) or release it."""
        self._send(f"SET STUCK {1 if stuck else 0}")

    def write_line(self, line: bytes) -> None:
        """A host line (with or without its newline) into the board's UART, at 115200 baud from the next step."""
        text = line.decode("ascii").rstrip("\n")
        if "\n" in text:
            raise ValueError("one line at a time")
        self._send("RX " + text)

    def step(self, us: float, commands: Sequence[str] = ()) -> CosimStep:
        """Run ``us`` microseconds of simulated time; the pin edges and lines of that interval.

        ``commands`` (``SET ...`` lines) go to the harness in the same write as the ``STEP`` (the pipe
        is line-buffered: one flush, one wake-up of the harness)."""
        self._send("\n".join([*commands, f"STEP {us:.3f}"]))
        assert self.proc.stdin is not None
        self.proc.stdin.flush()
        out = CosimStep(end_cycle=self.cycle)
        while True:
            line = self._readline()
            kind, _, rest = line.partition(" ")
            if kind == "DONE":
                out.end_cycle = self.cycle = int(rest)
                return out
            if kind == "PIN":
                c, name, v = rest.split()
                out.edges.append((int(c), name, int(v)))
            elif kind == "TX":
                c, _, text = rest.partition(" ")
                out.lines.append((int(c), text))
            else:
                raise firmware.BuildError(f"simavr harness: {line}")

    def reset(self) -> None:
        """Reset the AVR (reset button)."""
        self._send("RESET")
        assert self.proc.stdin is not None
        self.proc.stdin.flush()
        while not self._readline().startswith("DONE"):
            pass

    def close(self) -> None:
        """End the harness (QUIT, then kill if it hangs); idempotent."""
        if self.proc.poll() is None:
            try:
                self._send("QUIT")
                assert self.proc.stdin is not None
                self.proc.stdin.close()
                self.proc.wait(10)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None and not f.closed:
                try:
                    f.close()
                except OSError:
                    pass

    def __enter__(self) -> CosimBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
