"""``cauto-opt stream``: teleoperate the servos over a serial port from a joystick.

The port is opened before anything is planned (a missing board fails in a fraction of a second,
not after the statics fit). ``--port sim`` needs no hardware: the servo firmware runs on a
simulated ATmega328P (simavr; harness and ``.hex`` built on first use into the cache directory),
or, where simavr is not installed (or ``--sim python``), on the Python emulator of the board
(:mod:`cauto_opt.drive.emulator`), named as such in the output.

The joystick is the scripted experiment, a CSV file ``time_s,x,y``, a recorded evdev event file,
a device ``/dev/input/eventN`` or ``auto`` (see :mod:`cauto_opt.drive.joystick_device`); or, with
``--plan``, a planned servo trajectory (the servo CSV of ``cauto-opt trajectory --csv`` or of
``cauto-opt calibrate plan``) is streamed instead, held sample by sample at the control rate.

Co-simulation (``--port sim`` with ``--record``, ``--plant-design`` or ``--plant twin``): the
simulated board has sensors (``--sim-sensors``, seeded ``--sensor-seed``) and the MuJoCo twin of the
plant design as its plant, in lockstep on simulated time (:mod:`cauto_opt.cosim`).

Recording (``--record FILE.csv``): the board's samples as a calibration log with a provenance
header (:mod:`cauto_opt.drive.record`); the path is checked before anything starts; the stream
begins with ``--still-s`` of the first command held (the IMU's gyro bias and initial tilt). On a
terminal a status line shows the rate, acknowledged and refused lines, theta from the IMU and the
power while streaming.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import stat
import sys
import tempfile
from pathlib import Path
from typing import Any

from cauto_opt.cli.cmd_trajectory import (
    add_shaping_arguments,
    add_statics_arguments,
    shaper_from_args,
    statics_from_args,
)
from cauto_opt.cli.common import add_model_argument, design_from_args, emit, finite_float, to_jsonable
from cauto_opt.errors import InputError

EXPERIMENT = "experiment"
AUTO = "auto"
SIM = "sim"
SIM_BACKENDS = ("auto", "simavr", "python")


class SimPort:
    """``--port sim`` (not a device path: the device checks do not apply)."""

    def __str__(self) -> str:
        return SIM


def _port_arg(text: str) -> str | SimPort:
    return SimPort() if text == SIM else text


def _ascii_int(text: str, base: int = 10) -> int:
    """An integer of ASCII digits (``0x..`` too with ``base=0``); ValueError otherwise (int() takes any script's digits and ``1_0``)."""
    s = text.strip()
    if not (re.fullmatch(r"[+-]?[0-9]{1,18}", s, re.ASCII) or (base == 0 and re.fullmatch(r"0[xX][0-9a-fA-F]{1,16}", s, re.ASCII))):
        raise ValueError(text)
    return int(s, base)


def _range_arg(text: str) -> tuple[int, int]:
    try:
        lo, hi = (_ascii_int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected MIN,MAX (integers)") from None
    if not hi > lo:
        raise argparse.ArgumentTypeError(f"{text!r}: MAX must exceed MIN")
    return lo, hi


def _axes_arg(text: str) -> tuple[int, int]:
    try:
        x, y = (_ascii_int(v, 0) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y evdev ABS codes, e.g. 0,1 (left stick) or 3,4") from None
    if not (0 <= x < 0x40 and 0 <= y < 0x40 and x != y):
        raise argparse.ArgumentTypeError(f"{text!r}: two different ABS codes in 0..63")
    return x, y


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stream",
        help="stream jerk-limited servo commands to a controller over serial (see cauto_opt.drive.protocol)",
        description="Joystick samples -> (phi, theta) mapping -> one Ruckig update per cycle -> PWM pulse widths "
        "sent with the line protocol of cauto_opt.drive.protocol (docs/protocol.md). The port is opened before "
        "planning. --port sim: the servo firmware on a simulated board (simavr, else the Python emulator).",
        epilog="Example: cauto-opt stream --port sim --joystick experiment   (no hardware: the firmware under simavr)",
    )
    p.add_argument("--design", default="larmbot", help="preset name (larmbot) or design file (.json/.toml)")
    add_model_argument(p)
    p.add_argument("--port", required=True, type=_port_arg,
                   help="serial device, e.g. /dev/ttyACM0, or 'sim' (no hardware: simulated board)")
    p.add_argument("--sim", choices=SIM_BACKENDS, default="auto",
                   help="with --port sim: 'simavr' (the firmware on a simulated ATmega328P), 'python' (the Python "
                        "emulator of the board) or 'auto' (simavr where installed, else python; default)")
    p.add_argument("--joystick", default=None,
                   help="'experiment' (scripted stick: push, one loop around the rim, release; x4), a CSV file "
                        "time_s,x,y, a recorded evdev event file (cat /dev/input/eventN > f), a device "
                        "/dev/input/eventN, or 'auto' (the first joystick/gamepad)")
    p.add_argument("--joystick-duration-s", type=finite_float("--joystick-duration-s"), default=None,
                   help="live joystick: session length [s] (default: until Ctrl-C or the device goes away; "
                        "either way the torso is brought back to the centre before the stop)")
    p.add_argument("--joystick-filter-hz", type=finite_float("--joystick-filter-hz"), default=0.0,
                   help="first-order low-pass of the stick deflection [Hz] (default 0: off)")
    p.add_argument("--joystick-axes", type=_axes_arg, default=None,
                   help="evdev ABS codes of the stick X,Y (default 0,1: ABS_X,ABS_Y; 3,4 is a gamepad's right stick)")
    p.add_argument("--joystick-range", type=_range_arg, default=None,
                   help="raw axis range MIN,MAX (default: what the device reports; for a recording -32768,32767)")
    p.add_argument("--plan", default=None, metavar="SERVO.csv",
                   help="stream this planned servo trajectory instead of a joystick: the servo CSV of 'cauto-opt trajectory "
                        "--csv' or 'cauto-opt calibrate plan' (time_s, servoI_deg[, servoI_us]), held row by row at --rate")
    p.add_argument("--record", default=None, metavar="FILE.csv",
                   help="write the board's sensor samples as a calibration log with a provenance header "
                        "(cauto_opt.drive.record; calibrate reads it); checked before streaming")
    p.add_argument("--still-s", type=finite_float("--still-s"), default=1.0,
                   help="with --record: hold the first command this long first (gyro bias, initial tilt; default 1)")
    p.add_argument("--plant", choices=("auto", "twin", "none"), default="auto",
                   help="with --port sim: 'twin' (the MuJoCo twin is the simulated board's plant, sensors fitted), 'none' "
                        "(a servo-only board) or 'auto' (twin with --record or --plant-design; default)")
    p.add_argument("--plant-design", default=None, metavar="FILE",
                   help="with --port sim: build the simulated torso from this design (preset or file) instead of --design")
    p.add_argument("--sim-sensors", default="imu+ina",
                   help="with the twin as plant: the simulated board's sensors, e.g. imu+ina (default), imu+ina+lc4, imu")
    p.add_argument("--sensor-seed", type=int, default=0, help="seed of the simulated sensors' bias and noise (default 0)")
    p.add_argument("--sensor-noise", type=finite_float("--sensor-noise"), default=1.0,
                   help="scale of the simulated sensors' noise and bias (1: datasheet-like, default; 0: ideal)")
    p.add_argument("--rate", type=finite_float("--rate"), default=None,
                   help="control rate [Hz] (default 100; with --plan the plan's own rate)")
    p.add_argument("--speed-fraction", type=finite_float("--speed-fraction"), default=1.0, help="fraction of the servo limits")
    p.add_argument("--dead-zone", type=finite_float("--dead-zone"), default=0.05, help="stick dead zone (default 0.05)")
    p.add_argument("--ack-timeout", type=finite_float("--ack-timeout"), default=0.2, help="acknowledgement timeout [s]")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    p.add_argument("--no-realtime", action="store_true", help="send as fast as acknowledgements allow (testing)")
    p.add_argument("--closed-loop", action="store_true",
                   help="close the tilt loop on the board's IMU on the host at the stream rate (cauto_opt.control; "
                        "docs/control.md): the planner's reference plus an integral correction; the first --still-s "
                        "held open (gyro bias, initial tilt), then the accelerometer offset calibration's poses "
                        "(cauto_opt.control.imu_calibration; unless --no-acc-calibration); refused on a board that "
                        "announces no IMU")
    p.add_argument("--no-acc-calibration", action="store_true",
                   help="with --closed-loop: skip the start-up calibration of the accelerometer's zero-g offset (the "
                        "torso bent 10 deg four ways and back, open loop, about 12 s); an uncalibrated offset is held as tilt")
    add_statics_arguments(p)
    add_shaping_arguments(p)
    p.add_argument("--json", "--report-json", dest="report_json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


# ------------------------------------------------------------------------------------------ port
def _open_serial(device: str, baud: int, timeout_s: float) -> Any:
    import serial

    try:
        return serial.Serial(device, baudrate=baud, timeout=timeout_s, write_timeout=timeout_s)
    except (serial.SerialException, OSError, ValueError) as e:
        raise InputError("--port", device, f"a serial device that can be opened ({e})") from None


def _start_sim(backend: str, stack: contextlib.ExitStack) -> tuple[str, dict[str, Any]]:
    """Start a simulated board; (its pty, description)."""
    from cauto_opt.drive.firmware import BuildError
    from cauto_opt.drive.firmware import simulator as sim

    why = sim.simulator_problem() if backend != "python" else "not requested (--sim python)"
    if backend == "simavr" and why:
        raise InputError("--sim", "simavr", f"an installed simulator ({why}); or --sim python")
    if why is None:
        try:
            built = sim.ensure_built()
        except BuildError as e:
            raise InputError("--port", SIM, f"a simulated board that builds ({str(e)[:500]}); or --sim python") from None
        logdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="cauto_opt_sim_")))
        board = sim.SimulatedBoard(built.harness, built.hex_path, logdir / "sim.log")
        stack.callback(board.close)
        stack.callback(board.terminate)
        return board.pty, {"port": "sim (simavr: servo firmware on a simulated ATmega328P)",
                           "sim": {"backend": "simavr", "hex": str(built.hex_path), "cached_build": built.cached,
                                   "link_timeout_ms": built.link_timeout_ms}}
    from cauto_opt.drive.emulator import EMULATOR_NAME, BoardEmulator

    emu = BoardEmulator()
    emu.start()
    stack.callback(emu.close)
    return emu.device, {"port": EMULATOR_NAME, "sim": {"backend": "python", "why_not_simavr": why}}


# ------------------------------------------------------------------------------------------ joystick
def _stick_axes(args: argparse.Namespace, default_ranges: bool):
    from cauto_opt.drive.joystick_device import AxisRange, StickAxes

    if args.joystick_axes is None and args.joystick_range is None and not default_ranges:
        return None  # a device: the kernel's ranges
    x, y = args.joystick_axes or (0, 1)
    r = AxisRange(*args.joystick_range) if args.joystick_range else AxisRange()
    return StickAxes(x_code=x, y_code=y, x_range=r, y_range=r)


def _open_joystick(args: argparse.Namespace):
    """(sticks: ndarray or LiveJoystick, description). Devices are opened here (before planning)."""
    from cauto_opt.analysis.trajectory.files import read_joystick_file
    from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
    from cauto_opt.drive import joystick_device as jd

    j = args.joystick
    if j == EXPERIMENT:
        return experiment_stick_script(args.rate), {"source": "experiment"}
    path = jd.find_joystick() if j == AUTO else j
    try:
        st = os.stat(path)
    except OSError as e:
        raise InputError("--joystick", j, f"'experiment', 'auto', a CSV or event file, or /dev/input/eventN ({e.strerror})") from None
    if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
        live = jd.LiveJoystick(path, _stick_axes(args, default_ranges=False), args.joystick_duration_s, args.rate)
        ax = live.axes
        return live, {"source": "device", "device": path, "axes": [ax.x_code, ax.y_code],
                      "range": [[ax.x_range.minimum, ax.x_range.maximum], [ax.y_range.minimum, ax.y_range.maximum]],
                      "range_from_kernel": live.kernel_ranges}
    if Path(path).suffix.lower() in (".csv", ".txt"):
        return read_joystick_file(path, args.rate), {"source": "csv", "file": path}
    axes = _stick_axes(args, default_ranges=True)
    return jd.read_event_file(path, args.rate, axes), {
        "source": "event recording", "file": path, "axes": [axes.x_code, axes.y_code],
        "range": [axes.x_range.minimum, axes.x_range.maximum]}


@contextlib.contextmanager
def _stop_on_sigint(live):
    """Ctrl-C during a live session: end it (back to the centre, then S), not a traceback."""
    if live is None or not hasattr(signal, "SIGINT"):
        yield
        return
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        live.request_stop()

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _check_options(args: argparse.Namespace) -> None:
    """Option combinations and the record path, before anything is opened or planned."""
    sim = isinstance(args.port, SimPort)
    if args.plan is not None and args.joystick is not None:
        raise InputError("--plan", args.plan, "either --plan or --joystick, not both")
    if args.closed_loop and args.plan is not None:
        raise InputError("--plan", args.plan, "a joystick with --closed-loop (the loop corrects the planner's reference)")
    if args.closed_loop and sim:  # a simulated board's sensors are known now (a real board's from its handshake)
        from cauto_opt.drive.protocol import ProtocolError, SensorSet

        try:
            imu = args.plant != "none" and SensorSet.parse(args.sim_sensors).imu
        except ProtocolError:
            imu = True  # the co-simulation names the bad token
        if not imu:
            raise InputError("--closed-loop", f"board sensors: {'none' if args.plant == 'none' else args.sim_sensors}",
                             "a board whose handshake announces an IMU (imu)")  # fmt: skip
    if args.no_acc_calibration and not args.closed_loop:
        raise InputError("--no-acc-calibration", True, "an option of --closed-loop (the calibration is the loop's start-up)")
    if args.closed_loop and not (args.still_s > 0):
        raise InputError("--still-s", args.still_s, "a still phase > 0 s with --closed-loop (the gyro bias and the initial tilt)")
    if not sim:
        for opt, val in (("--plant-design", args.plant_design), ("--plant", None if args.plant == "auto" else args.plant)):
            if val is not None:
                raise InputError(opt, val, "an option of --port sim (a real board's plant is the torso)")
    elif args.plant == "none" and args.plant_design is not None:
        raise InputError("--plant-design", args.plant_design, "a plant: not with --plant none")
    if args.record is not None:
        from cauto_opt.drive.formats import CSV_SUFFIXES, check_output_file

        check_output_file("--record", args.record, CSV_SUFFIXES)
        if sim and args.plant == "none":
            raise InputError("--record", args.record, "a board with sensors: --port sim records with the twin as plant, "
                             "not with --plant none")  # fmt: skip
    if not args.still_s >= 0:
        raise InputError("--still-s", args.still_s, "a duration >= 0 s")
    if not args.sensor_noise >= 0:
        raise InputError("--sensor-noise", args.sensor_noise, "a scale >= 0 (1: datasheet-like, 0: ideal)")


def _cosim_wanted(args: argparse.Namespace) -> bool:
    if not isinstance(args.port, SimPort) or args.plant == "none":
        return False
    return args.plant == "twin" or args.record is not None or args.plant_design is not None or args.closed_loop


def _read_plan(path: str, design, rate_hz: float | None):
    """(pulses per control cycle (K, n), rate [Hz], description) of a servo CSV, held row by row."""
    import numpy as np

    from cauto_opt.model.servo import pulse_widths_from_servo_angles
    from cauto_opt.twin.replay import read_servo_csv

    cmd = read_servo_csv(design, path)
    t = cmd.time_s
    dt = np.diff(t)
    own = float(1.0 / np.median(dt)) if dt.size else 100.0
    rate = own if rate_hz is None else float(rate_hz)
    if not (np.isfinite(rate) and 1.0 <= rate <= 1000.0):
        raise InputError("--rate", rate, "a control rate in [1, 1000] Hz")
    k = np.arange(int(np.floor(t[-1] * rate + 1e-9)) + 1)
    rows = np.searchsorted(t, k / rate + 1e-9, side="right") - 1
    pulses = pulse_widths_from_servo_angles(design, cmd.angles_rad[rows], quantise=True)
    return pulses, rate, {"source": "plan", "file": path, "rows": int(t.size), "plan_rate_Hz": own, "duration_s": float(t[-1])}


def run(args: argparse.Namespace) -> int:
    from cauto_opt.progress import Phases

    # the steps before streaming are shown on stderr while they run (on a terminal, or
    # CAUTO_OPT_PROGRESS=1); stdout stays the summary alone
    phases = Phases()
    _check_options(args)
    with phases.phase("loading", "loading the planner"):
        from cauto_opt.analysis.trajectory.planning import PlannerSettings
    design = design_from_args(args)
    plant_design = None
    if args.plant_design is not None:
        from cauto_opt.model.design import load_design

        plant_design = load_design(args.plant_design)
    plan = None
    rate = args.rate
    if args.plan is not None:
        plan = _read_plan(args.plan, design, args.rate)
        rate = plan[1]
    args.rate = 100.0 if rate is None else rate
    settings = PlannerSettings(rate_hz=args.rate, speed_fraction=args.speed_fraction)  # validates both
    from cauto_opt.analysis.trajectory.joystick import StickFilter

    stick_filter = StickFilter(args.joystick_filter_hz, settings.rate_hz)  # validates before opening anything
    from cauto_opt.drive.joystick_device import LiveJoystick

    with contextlib.ExitStack() as stack:
        # 1. the joystick (a device is opened now: quick checks first)
        if plan is None:
            if args.joystick is None:
                args.joystick = EXPERIMENT
            sticks, joystick = _open_joystick(args)
        else:
            sticks, joystick = None, plan[2]
        live = sticks if isinstance(sticks, LiveJoystick) else None
        if live is not None:
            stack.callback(live.close)
        # 2. the port (and a simulated board behind it), before any planning
        cosim = None
        if isinstance(args.port, SimPort) and _cosim_wanted(args):
            from cauto_opt.cosim import start_cosimulation

            with phases.phase("board", "starting the co-simulated board (the twin as plant)"):
                cosim = start_cosimulation(design, plant_design, settings.rate_hz, stack, seed=args.sensor_seed,
                                           sensors=args.sim_sensors, backend=args.sim, noise_scale=args.sensor_noise,
                                           bias_scale=args.sensor_noise)  # fmt: skip
            device, described = cosim.device, dict(cosim.description)
        elif isinstance(args.port, SimPort):
            with phases.phase("board", "starting the simulated board"):
                device, described = _start_sim(args.sim, stack)
        else:
            device, described = args.port, {"port": args.port}
        port = _open_serial(device, args.baud, args.ack_timeout)
        stack.callback(port.close)
        if plan is None:
            joystick["filter_hz"] = stick_filter.cutoff_hz
        return _plan_and_stream(args, design, settings, port, sticks, live, stick_filter,
                                {**described, "joystick" if plan is None else "plan": joystick}, phases, plan, cosim)


def print_summary(summary: dict, planner: str | None = None) -> None:
    """The stream summary as text: one ``key  value`` line each, nested tables as ``table.key``
    lines, numbers with 6 significant digits (no Python reprs)."""
    rows: list[tuple[str, object]] = []

    def add(prefix: str, value: object) -> None:
        if isinstance(value, dict):
            if not value:
                rows.append((prefix, "-"))
            for k, v in value.items():
                add(f"{prefix}.{k}" if prefix else str(k), v)
        elif value is None or value == "":
            rows.append((prefix, "-"))
        else:
            rows.append((prefix, value))

    for key, value in summary.items():
        if key == "planner" and planner is not None:
            rows.append((key, planner))
        elif key == "violations":
            rows.append((key, "; ".join(value) if value else "none"))
        else:
            add(key, value)
    emit(argparse.Namespace(json=False), {}, rows)


class _Cycles:
    """The commands as streamed: the first one held ``still`` extra cycles (recording), the stream
    ended early when the recording fails, a status line on a terminal."""

    def __init__(self, commands, still: int, recorder, link, status: bool, rate_hz: float, loop=None) -> None:
        self.commands, self.still, self.recorder, self.link = commands, still, recorder, link
        self.loop = loop  # a TiltController (--closed-loop): its state in the status line
        self.status, self.rate_hz = status, rate_hz
        self.sent = 0
        self.stopped: str | None = None
        self._t_status = 0.0
        self._times: list[float] = []

    def __iter__(self):
        import itertools
        import time

        it = iter(self.commands)
        first = next(it, None)
        if first is None:
            return
        if self.recorder is not None and self.link.sensors is not None:
            self.recorder.begin(self.link.sensors)
        for cmd in itertools.chain(itertools.repeat(first, self.still + 1), it):
            if self.recorder is not None and self.recorder.failure is not None:
                self.stopped = self.recorder.failure
                break
            if self.status:
                now = time.monotonic()
                self._times.append(now)
                if now - self._t_status >= 0.25:
                    self._t_status = now
                    self._print_status(now)
            self.sent += 1
            yield cmd
        if self.status:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def _print_status(self, now: float) -> None:
        import math

        recent = [t for t in self._times if now - t <= 1.0]
        self._times = recent
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and recent[-1] > recent[0] else 0.0
        st = self.link.sample_stats
        theta = power = math.nan
        if self.recorder is not None and self.recorder.last:
            theta, power = self.recorder.last["theta_deg"], self.recorder.last["power_W"]
        elif self.link.last_sample is not None:
            a = self.link.last_sample.acc_m_s2
            norm = math.sqrt(sum(v * v for v in a))
            theta = math.degrees(math.acos(max(-1.0, min(1.0, a[2] / norm)))) if norm > 0 else math.nan
            power = self.link.last_sample.power_W
        sys.stderr.write(f"\rstreaming {rate:6.1f} Hz  ack {max(0, self.sent - 1):6d}  refused {st.garbled:3d}  "
                         f"samples {st.received:6d}  theta {theta:6.2f} deg  power {power:6.2f} W "
                         + (f" {self.loop.status_text()} " if self.loop is not None else ""))  # fmt: skip
        sys.stderr.flush()


def _plan_and_stream(args, design, settings, port, sticks, live, stick_filter, described, phases, plan=None, cosim=None) -> int:
    import time

    from cauto_opt.analysis.trajectory import JoystickMapping, check_trajectory, planning_space
    from cauto_opt.drive.live import JoystickStream
    from cauto_opt.drive.serial_link import (
        LOCKSTEP_STALL_S,
        CommandLimits,
        LinkSettings,
        LinkStatus,
        ServoLink,
        stream_commands,
    )

    pretension = None
    if plan is None and args.pretension_n is None and (live is not None or args.closed_loop):
        # a live stick's motion is not known ahead: the pretension of the worst motion the planner admits
        from cauto_opt.analysis.trajectory.stick_pretension import stream_pretension

        with phases.phase("pretension_search", "pretension from the worst stick motion (tension forecast)"):
            taut = stream_pretension(design, settings.rate_hz, settings.speed_fraction, statics_from_args(args),
                                     shaper_for=lambda s: shaper_from_args(args, s, (0.0, 0.0), settings.rate_hz),
                                     phases=phases)  # fmt: skip
        space = taut.space
        pretension = {**taut.summary(),
                      "pretension_choice": f"worst stick motion at speed fraction {settings.speed_fraction:g} (tension forecast)"}  # fmt: skip
    else:
        with phases.phase("commands", "servo command map (inverse statics fit)"):
            space = planning_space(design, statics_from_args(args))  # fits and verifies the statics map (start-up)
    # a co-simulated board runs in lockstep on simulated time: it meets the acknowledgement timeout in its own time
    # by construction, the wall clock only says how fast this machine simulates (LinkSettings.lockstep_stall_s)
    link_settings = LinkSettings(baudrate=args.baud, ack_timeout_s=args.ack_timeout,
                                 lockstep_stall_s=LOCKSTEP_STALL_S if cosim is not None else None)  # fmt: skip
    period = 1.0 / settings.rate_hz
    shaper = source = None
    if plan is None:
        mapping = JoystickMapping(space, dead_zone=args.dead_zone)
        filtered = sticks if stick_filter.alpha == 1.0 else stick_filter.apply(sticks)
        source = JoystickStream(mapping, filtered, settings.rate_hz, settings.speed_fraction)
        # joystick targets move anywhere: the shaper is designed at the straight pose
        with phases.phase("shaping", "shaper design (the mode at the straight pose)"):
            shaper = shaper_from_args(args, space, (0.0, 0.0), settings.rate_hz)
        source.planner.set_shaper(shaper)
        first = source.planner.pulse_widths()
        commands = source
    loop = None
    if args.closed_loop:
        from cauto_opt.control.stream import ClosedLoopCommands, controller_settings
        from cauto_opt.control.tilt import TiltController

        ctl = TiltController(space, controller_settings(design, settings.rate_hz, args.still_s), closed=True)
        routine = None
        if not args.no_acc_calibration:
            from cauto_opt.control.imu_calibration import OffsetCalibration, OffsetCalibrationSettings

            routine = OffsetCalibration(OffsetCalibrationSettings(), settings.rate_hz)
        commands = loop = ClosedLoopCommands(source, ctl, calibration=routine)
    elif plan is not None:
        commands = plan[0].tolist()
        first = commands[0]
    recorder = None
    if args.record is not None:
        from cauto_opt.drive.record import Recorder

        prov = dict(cosim.provenance) if cosim is not None else {"firmware": "board (protocol 3)", "port": str(args.port)}
        recorder = (Recorder if loop is None else loop.recording)(args.record, design, prov, simulated_clock=cosim is not None, still_s=args.still_s,
                            host_start=time.monotonic(),
                            truth=getattr(cosim.plant, "true_orientation_at", None) if cosim is not None else None)  # fmt: skip
    link = ServoLink(port, CommandLimits.from_space(space, period), link_settings,
                     on_sample=loop.on_link_sample(recorder) if loop is not None else
                     recorder.on_sample if recorder is not None else None)  # fmt: skip
    if loop is not None:
        loop.link = link  # its handshake must announce an IMU
    if cosim is not None:
        with phases.phase("plant", "the plant at rest under the first command"):
            cosim.prepare(first)
    # with --closed-loop the loop holds the first reference itself (its still phase)
    still = int(round(args.still_s * settings.rate_hz)) if recorder is not None and loop is None else 0
    cycles = _Cycles(commands, still, recorder, link, status=sys.stderr.isatty() and not args.report_json, rate_hz=settings.rate_hz,
                     loop=loop.controller if loop is not None else None)  # fmt: skip
    wall0 = time.perf_counter()
    # not shown: no redrawing thread beside the real-time loop
    with _stop_on_sigint(live), phases.phase("streaming", show=False):
        report = stream_commands(link, cycles, period, realtime=not args.no_realtime)
    wall = time.perf_counter() - wall0
    if recorder is not None:
        recorder.finish()
    checks = None
    if source is not None:
        with phases.phase("checks", "limit and closed-loop checks of what was sent"):
            checks = check_trajectory(source.sampled(), check_tensions=True)  # incl. the closed loop of what was sent
    if live is not None:
        described["joystick"].update(end=live.end_reason, frames=live.decoder.frames, dropped=live.decoder.dropped)
    message = report.message
    if cycles.stopped is not None:
        message = f"stream stopped: {cycles.stopped}" + (f"; {message}" if message else "")
    summary = {
        **described,
        "link_status": report.status.value,
        "frames_acknowledged": report.frames_acknowledged,
        "message": message,
        "sensors": link.sensors.token() if link.sensors is not None else None,
        "samples": link.sample_stats.summary(),
    }
    if recorder is not None:
        summary["record"] = recorder.summary()
        if recorder.rows_written == 0 and recorder.failure is None:
            why = ("the board found no sensors (its handshake: none)" if link.sensors is not None and not link.sensors.any
                   else "no sample line arrived after the first command")  # fmt: skip
            summary["record"]["failure"] = f"nothing recorded: {why}"
    if cosim is not None:
        summary["cosim"] = cosim.speed(wall)
    if loop is not None:
        summary["loop"] = loop.summary()
    if pretension is not None:
        summary["pretension"] = pretension
    if checks is not None:
        summary.update({
            "trajectory_status": checks.status.value,
            "violations": list(checks.violations),
            "max_bending_angle_deg": checks.max_bending_angle_deg,
            "max_servo_velocity_rad_s": checks.max_servo_velocity_rad_s.tolist(),
            "max_servo_acceleration_rad_s2": checks.max_servo_acceleration_rad_s2.tolist(),
            "max_servo_jerk_rad_s3": checks.max_servo_jerk_rad_s3.tolist(),
            "max_bending_angular_acceleration_rad_s2": checks.max_bending_angular_acceleration_rad_s2,
            "planner": source.planner.stats().summary(),
            "closed_loop": checks.closed_loop.summary() if checks.closed_loop is not None else None,
            "statics": space.commands.summary(),
            "shaping": shaper.summary(),
        })  # fmt: skip
    else:
        summary["statics"] = space.commands.summary()
    if args.report_json:
        json.dump(to_jsonable(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print_summary(summary, planner=source.planner.stats().describe() if source is not None else None)
    ok = report.status is LinkStatus.COMPLETED and (checks is None or checks.ok) and cycles.stopped is None
    if recorder is not None and (recorder.failure is not None or recorder.rows_written == 0):
        ok = False
    return 0 if ok else 1
