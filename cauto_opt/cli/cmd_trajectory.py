"""``cauto-opt trajectory``: plan a jerk-limited path, check it, write servo commands."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

# the command's defaults: the default request, which the study report's experiment plans use too
from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST, SHAPINGS
from cauto_opt.cli.common import add_model_argument, design_from_args, emit, finite_float, to_jsonable
from cauto_opt.errors import InputError

EXPERIMENT = "experiment"


def add_statics_arguments(p: argparse.ArgumentParser) -> None:
    """``--payload-kg`` and ``--pretension-n``: the load and tension level of the commanded servo angles."""
    p.add_argument("--payload-kg", type=finite_float("--payload-kg"), default=DEFAULT_REQUEST.payload_kg,
                   help="carried mass the servo commands hold [kg] (default: the design's carried_mass_kg)")
    p.add_argument("--pretension-n", type=finite_float("--pretension-n"), default=DEFAULT_REQUEST.pretension_N,
                   help="tendon pretension of the inverse statics [N] (stream default: 4 x tension_min_N, raised if "
                   "needed; trajectory default: chosen per plan so that the forecast tensions while moving stay above "
                   "tension_min_N, with +-20 %% stiffness and damping error)")


def statics_from_args(args: argparse.Namespace):  # -> StaticsSettings (lazy import)
    """:class:`~cauto_opt.analysis.trajectory.commands.StaticsSettings` from the CLI options."""
    from cauto_opt.analysis.trajectory.commands import StaticsSettings

    return StaticsSettings(payload_kg=args.payload_kg, pretension_N=args.pretension_n)


def add_shaping_arguments(p: argparse.ArgumentParser) -> None:
    """``--shaping``, ``--mode-hz`` and ``--mode-damping``: the input shaper of the commands."""
    p.add_argument("--shaping", choices=SHAPINGS, default=DEFAULT_REQUEST.shaping,
                   help="input shaper against the first bending mode (default auto: ZVD at the model's mode where the "
                   "plan stops, period rounded down to the sample grid); none: the plain Ruckig plan")
    p.add_argument("--mode-hz", type=finite_float("--mode-hz"), default=DEFAULT_REQUEST.mode_hz,
                   help="mode frequency the shaper cancels [Hz] (default: the vertebra-chain model's first bending mode)")
    p.add_argument("--mode-damping", type=finite_float("--mode-damping"), default=DEFAULT_REQUEST.mode_damping,
                   help="damping ratio of that mode (default: the model's)")


def shaper_from_args(args: argparse.Namespace, space, pose, rate_hz: float):  # -> Shaper (lazy import)
    """The shaper the options ask for, designed at ``pose`` (bending vector where the plan stops)."""
    from cauto_opt.analysis.trajectory.shaping import shaper_for

    if args.mode_hz is not None and not args.mode_hz > 0.0:
        raise InputError("--mode-hz", args.mode_hz, "a frequency > 0 Hz")
    return shaper_for(space, args.shaping, pose, args.mode_hz, args.mode_damping, rate_hz)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "trajectory",
        help="jerk-limited trajectory (Ruckig) through waypoints or the paper's experiment; servo CSV/JSON",
        description="Plan in the bending-vector space, command the servo angles of the inverse statics under "
        "the load (all tendons taut), check servo/tendon/bending limits and the closed loop (forward statics of "
        "the commands) after sampling, and write servo commands. A waypoint file is CSV with header "
        "theta_deg,phi_deg (or JSON).",
        epilog="Example: cauto-opt trajectory --path experiment --csv results/experiment.csv --plot results/experiment.png",
    )
    p.add_argument("--design", default="larmbot", help="preset name (larmbot) or design file (.json/.toml)")
    add_model_argument(p)
    p.add_argument("--path", required=True, help="'experiment' (paper Sec. 3.2, four loops) or a waypoint file")
    d = DEFAULT_REQUEST
    p.add_argument("--rate", type=finite_float("--rate"), default=d.rate_hz, help=f"sampling rate [Hz] (default {d.rate_hz:g})")
    p.add_argument("--speed-fraction", type=finite_float("--speed-fraction"), default=d.speed_fraction,
                   help=f"fraction of the servo velocity/acceleration/jerk limits (default {d.speed_fraction:g})")
    p.add_argument("--stop-at-waypoints", action="store_true", help="rest at every waypoint instead of passing through")
    add_statics_arguments(p)
    add_shaping_arguments(p)
    p.add_argument("--csv", default=None, metavar="FILE", help="write time_s, servoN_deg, servoN_us on the uniform grid")
    p.add_argument("--json", default=None, metavar="FILE", help="write a ROS 2 trajectory_msgs/JointTrajectory JSON")
    p.add_argument("--plot", default=None, metavar="FILE",
                   help="plot theta, phi, servo angles, velocity, acceleration, jerk (.png or .svg)")
    p.add_argument("--report-json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def request_from_args(args: argparse.Namespace):  # -> TrajectoryRequest
    """The :class:`~cauto_opt.analysis.trajectory_request.TrajectoryRequest` of the options."""
    from cauto_opt.analysis.trajectory_request import TrajectoryRequest

    if args.mode_hz is not None and not args.mode_hz > 0.0:
        raise InputError("--mode-hz", args.mode_hz, "a frequency > 0 Hz")
    return TrajectoryRequest(
        rate_hz=args.rate, speed_fraction=args.speed_fraction, stop_at_waypoints=args.stop_at_waypoints,
        shaping=args.shaping, mode_hz=args.mode_hz, mode_damping=args.mode_damping,
        payload_kg=args.payload_kg, pretension_N=args.pretension_n,
    )


def run(args: argparse.Namespace) -> int:
    from cauto_opt.analysis.trajectory.files import read_waypoint_file
    from cauto_opt.analysis.trajectory_request import plan_request
    from cauto_opt.drive.formats import (
        check_output_file,
        write_joint_trajectory_json,
        write_servo_csv,
    )

    # every input and output is checked before the (longer) planning and statics checks
    outputs = {"--csv": (args.csv, None), "--json": (args.json, None)}
    if args.plot:
        from cauto_opt.analysis.trajectory.plot import PLOT_SUFFIXES, plot_trajectory

        outputs["--plot"] = (args.plot, PLOT_SUFFIXES)
    for option, (value, suffixes) in outputs.items():
        if value:
            check_output_file(option, value, suffixes)
    design = design_from_args(args)
    request = request_from_args(args)
    waypoints = None if args.path == EXPERIMENT else read_waypoint_file(args.path)
    # without --pretension-n the pretension is chosen per plan: the smallest (from the default on) whose
    # forecast tensions while moving stay above the floor (cauto_opt.analysis.trajectory.tensions)
    plan = plan_request(design, request, waypoints)
    result = plan.result
    summary = plan.summary()
    if not np.all(np.isfinite(result.trajectory.servo_angles_rad)):
        summary["not_written"] = "commands undefined at some samples (inverse statics failed): no command files written"
        args.csv = args.json = None
    try:
        if args.csv:
            summary["csv"] = str(write_servo_csv(args.csv, result.trajectory))
        if args.json:
            summary["json"] = str(write_joint_trajectory_json(args.json, result.trajectory))
        if args.plot:
            title = f"{design.name}: {args.path} ({summary['status']})"
            summary["plot"] = str(plot_trajectory(result.trajectory, args.plot, title))
    except OSError as e:
        raise InputError("output", e.filename, f"a writable file ({e.strerror or e})") from None
    if args.report_json:
        json.dump(to_jsonable(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        emit(argparse.Namespace(json=False), summary)
    return 0 if result.checks.ok else 1
