"""``cauto-opt stream``: teleoperate the servos over a serial port from a joystick.

The port is opened before anything is planned (a missing board fails in a fraction of a second,
not after the statics fit). ``--port sim`` needs no hardware: the servo firmware runs on a
simulated ATmega328P (simavr; harness and ``.hex`` built on first use into the cache directory),
or, where simavr is not installed (or ``--sim python``), on the Python emulator of the board
(:mod:`cauto_opt.drive.emulator`), named as such in the output.

The joystick is the scripted experiment, a CSV file ``time_s,x,y``, a recorded evdev event file,
a device ``/dev/input/eventN`` or ``auto`` (see :mod:`cauto_opt.drive.joystick_device`).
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
    p.add_argument("--joystick", default=EXPERIMENT,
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
    p.add_argument("--rate", type=finite_float("--rate"), default=100.0, help="control rate [Hz] (default 100)")
    p.add_argument("--speed-fraction", type=finite_float("--speed-fraction"), default=1.0, help="fraction of the servo limits")
    p.add_argument("--dead-zone", type=finite_float("--dead-zone"), default=0.05, help="stick dead zone (default 0.05)")
    p.add_argument("--ack-timeout", type=finite_float("--ack-timeout"), default=0.2, help="acknowledgement timeout [s]")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    p.add_argument("--no-realtime", action="store_true", help="send as fast as acknowledgements allow (testing)")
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


def run(args: argparse.Namespace) -> int:
    from cauto_opt.progress import Phases

    # the steps before streaming are shown on stderr while they run (on a terminal, or
    # CAUTO_OPT_PROGRESS=1); stdout stays the summary alone
    phases = Phases()
    with phases.phase("loading", "loading the planner"):
        from cauto_opt.analysis.trajectory.planning import PlannerSettings
    design = design_from_args(args)
    settings = PlannerSettings(rate_hz=args.rate, speed_fraction=args.speed_fraction)  # validates both
    from cauto_opt.analysis.trajectory.joystick import StickFilter

    stick_filter = StickFilter(args.joystick_filter_hz, settings.rate_hz)  # validates before opening anything
    from cauto_opt.drive.joystick_device import LiveJoystick

    with contextlib.ExitStack() as stack:
        # 1. the joystick (a device is opened now: quick checks first)
        sticks, joystick = _open_joystick(args)
        live = sticks if isinstance(sticks, LiveJoystick) else None
        if live is not None:
            stack.callback(live.close)
        # 2. the port (and a simulated board behind it), before any planning
        if isinstance(args.port, SimPort):
            with phases.phase("board", "starting the simulated board"):
                device, described = _start_sim(args.sim, stack)
        else:
            device, described = args.port, {"port": args.port}
        port = _open_serial(device, args.baud, args.ack_timeout)
        stack.callback(port.close)
        joystick["filter_hz"] = stick_filter.cutoff_hz
        return _plan_and_stream(args, design, settings, port, sticks, live, stick_filter,
                                {**described, "joystick": joystick}, phases)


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


def _plan_and_stream(args, design, settings, port, sticks, live, stick_filter, described, phases) -> int:
    from cauto_opt.analysis.trajectory import JoystickMapping, check_trajectory, planning_space
    from cauto_opt.drive.live import JoystickStream
    from cauto_opt.drive.serial_link import CommandLimits, LinkSettings, LinkStatus, ServoLink, stream_commands

    with phases.phase("commands", "servo command map (inverse statics fit)"):
        space = planning_space(design, statics_from_args(args))  # fits and verifies the statics map (start-up)
    mapping = JoystickMapping(space, dead_zone=args.dead_zone)
    link_settings = LinkSettings(baudrate=args.baud, ack_timeout_s=args.ack_timeout)
    period = 1.0 / settings.rate_hz
    link = ServoLink(port, CommandLimits.from_space(space, period), link_settings)
    filtered = sticks if stick_filter.alpha == 1.0 else stick_filter.apply(sticks)
    source = JoystickStream(mapping, filtered, settings.rate_hz, settings.speed_fraction)
    # joystick targets move anywhere: the shaper is designed at the straight pose
    with phases.phase("shaping", "shaper design (the mode at the straight pose)"):
        shaper = shaper_from_args(args, space, (0.0, 0.0), settings.rate_hz)
    source.planner.set_shaper(shaper)
    # not shown: no redrawing thread beside the real-time loop
    with _stop_on_sigint(live), phases.phase("streaming", show=False):
        report = stream_commands(link, source, period, realtime=not args.no_realtime)
    with phases.phase("checks", "limit and closed-loop checks of what was sent"):
        checks = check_trajectory(source.sampled(), check_tensions=True)  # incl. the closed loop of what was sent
    if live is not None:
        described["joystick"].update(end=live.end_reason, frames=live.decoder.frames, dropped=live.decoder.dropped)
    summary = {
        **described,
        "link_status": report.status.value,
        "frames_acknowledged": report.frames_acknowledged,
        "message": report.message,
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
    }
    if args.report_json:
        json.dump(to_jsonable(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print_summary(summary, planner=source.planner.stats().describe())
    return 0 if report.status is LinkStatus.COMPLETED and checks.ok else 1
