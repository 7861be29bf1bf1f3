"""``cauto-opt stream``: teleoperate the servos over a serial port from joystick samples."""

from __future__ import annotations

import argparse
import json
import sys

from cauto_opt.cli.cmd_trajectory import (
    add_shaping_arguments,
    add_statics_arguments,
    shaper_from_args,
    statics_from_args,
)
from cauto_opt.cli.common import add_model_argument, design_from_args, emit, finite_float, to_jsonable

EXPERIMENT = "experiment"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stream",
        help="stream jerk-limited servo commands to a controller over serial (see cauto_opt.drive.protocol)",
        description="Joystick samples -> (phi, theta) mapping -> one Ruckig update per cycle -> PWM pulse widths "
        "sent with the line protocol of cauto_opt.drive.protocol. A joystick file is CSV time_s,x,y.",
    )
    p.add_argument("--design", default="larmbot", help="preset name (larmbot) or design file (.json/.toml)")
    add_model_argument(p)
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyACM0")
    p.add_argument("--joystick", default=EXPERIMENT,
                   help="'experiment' (scripted stick: push, one loop around the rim, release; x4) or a CSV file time_s,x,y")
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


def run(args: argparse.Namespace) -> int:
    from cauto_opt.analysis.trajectory import JoystickMapping, check_trajectory, planning_space
    from cauto_opt.analysis.trajectory.files import read_joystick_file
    from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
    from cauto_opt.analysis.trajectory.planning import PlannerSettings
    from cauto_opt.drive.live import JoystickStream
    from cauto_opt.drive.serial_link import CommandLimits, LinkSettings, LinkStatus, ServoLink, stream_commands

    design = design_from_args(args)
    settings = PlannerSettings(rate_hz=args.rate, speed_fraction=args.speed_fraction)  # validates both
    sticks = experiment_stick_script(args.rate) if args.joystick == EXPERIMENT else read_joystick_file(args.joystick, args.rate)
    space = planning_space(design, statics_from_args(args))  # fits and verifies the statics map (start-up)
    mapping = JoystickMapping(space, dead_zone=args.dead_zone)
    link_settings = LinkSettings(baudrate=args.baud, ack_timeout_s=args.ack_timeout)
    period = 1.0 / settings.rate_hz
    link = ServoLink.open(args.port, CommandLimits.from_space(space, period), link_settings)
    source = JoystickStream(mapping, sticks, settings.rate_hz, settings.speed_fraction)
    # joystick targets move anywhere: the shaper is designed at the straight pose
    shaper = shaper_from_args(args, space, (0.0, 0.0), settings.rate_hz)
    source.planner.set_shaper(shaper)
    report = stream_commands(link, source, period, realtime=not args.no_realtime)
    checks = check_trajectory(source.sampled(), check_tensions=True)  # incl. the closed loop of what was sent
    summary = {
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
        "planner": str(source.planner.stats()),
        "closed_loop": checks.closed_loop.summary() if checks.closed_loop is not None else None,
        "statics": space.commands.summary(),
        "shaping": shaper.summary(),
    }
    if args.report_json:
        json.dump(to_jsonable(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        emit(argparse.Namespace(json=False), summary)
    return 0 if report.status is LinkStatus.COMPLETED and checks.ok else 1
