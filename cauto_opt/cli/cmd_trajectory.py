"""``cauto-opt trajectory``: plan a jerk-limited path, check it, write servo commands."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

# the command's defaults: the default request, which the study report's experiment plans use too
from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST, SHAPINGS, WAYPOINT_MISSES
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
    """The shaper the options ask for, designed at ``pose`` (bending vector where the plan stops); the
    library's :class:`~cauto_opt.analysis.trajectory_request.TrajectoryRequest` checks the values."""
    from cauto_opt.analysis.trajectory_request import TrajectoryRequest

    request = TrajectoryRequest(rate_hz=rate_hz, shaping=args.shaping, mode_hz=args.mode_hz, mode_damping=args.mode_damping)
    return request.shaper(space, pose)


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
    p.add_argument("--dwell-s", type=finite_float("--dwell-s"), default=d.dwell_s,
                   help=f"hold every interior stop this long once the command is there [s] (default {d.dwell_s:g}; a "
                   "shaped plan also rests the shaper's span at each stop, so that its command reaches it)")
    p.add_argument("--waypoint-miss", choices=WAYPOINT_MISSES, default=d.waypoint_miss,
                   help="where the shaped command would pass a waypoint farther than --waypoint-tol-deg: auto "
                   "(default) slows down or stops there, whichever plan is shorter; slow; stop; refuse: no plan, "
                   "the message names the waypoint and the angle reached")
    p.add_argument("--waypoint-tol-deg", type=finite_float("--waypoint-tol-deg"), default=d.waypoint_tol_deg,
                   help=f"distance within which the command reaches a waypoint [deg] (default {d.waypoint_tol_deg:g})")
    add_statics_arguments(p)
    add_shaping_arguments(p)
    p.add_argument("--csv", default=None, metavar="FILE", help="write time_s, servoN_deg, servoN_us on the uniform grid")
    p.add_argument("--ros-json", default=None, metavar="FILE", help="write a ROS 2 trajectory_msgs/JointTrajectory JSON")
    p.add_argument("--plot", default=None, metavar="FILE",
                   help="plot theta, phi, servo angles, velocity, acceleration, jerk (.png or .svg)")
    p.add_argument("--json", nargs="?", const=True, default=False, metavar="FILE",
                   help="print the summary as JSON (as on every command); deprecated: --json FILE writes the ROS "
                   "trajectory file, now --ros-json FILE")  # fmt: skip
    p.add_argument("--report-json", action="store_true", help="deprecated: the same as --json")
    p.set_defaults(func=run)


def request_from_args(args: argparse.Namespace):  # -> TrajectoryRequest
    """The :class:`~cauto_opt.analysis.trajectory_request.TrajectoryRequest` of the options."""
    from cauto_opt.analysis.trajectory_request import TrajectoryRequest

    request = TrajectoryRequest(
        rate_hz=args.rate, speed_fraction=args.speed_fraction, stop_at_waypoints=args.stop_at_waypoints,
        shaping=args.shaping, mode_hz=args.mode_hz, mode_damping=args.mode_damping,
        payload_kg=args.payload_kg, pretension_N=args.pretension_n,
        waypoint_miss=args.waypoint_miss, waypoint_tol_deg=args.waypoint_tol_deg, dwell_s=args.dwell_s,
    )
    # the planner's and the statics' settings check their values before any planning (the CLI's
    # error handler names the option of each field)
    request.planner_settings()
    request.statics()
    return request


def resolve_deprecated_json(args: argparse.Namespace) -> None:
    """The earlier options, kept for one release with a warning on stderr: ``--json FILE`` (the ROS
    trajectory file, now ``--ros-json FILE``) and ``--report-json`` (now ``--json``, as on every
    command). Afterwards ``args.json`` is a bool and ``args.ros_json`` the ROS file or None."""
    if isinstance(args.json, str):
        if args.ros_json is not None:
            raise InputError("--json", args.json, "no file name together with --ros-json (--json alone prints the summary)")
        print("cauto-opt trajectory: warning: '--json FILE' is deprecated and will be removed; it writes the ROS "
              "trajectory file, which is now '--ros-json FILE' ('--json' alone prints the summary)", file=sys.stderr)  # fmt: skip
        args.ros_json, args.json = args.json, bool(args.report_json)
    if args.report_json:
        print("cauto-opt trajectory: warning: '--report-json' is deprecated and will be removed; use '--json'",
              file=sys.stderr)  # fmt: skip
        args.json = True
    args.json = bool(args.json)


def run(args: argparse.Namespace) -> int:
    from cauto_opt.progress import Phases

    resolve_deprecated_json(args)
    # each step is shown on stderr while it runs (on a terminal, or CAUTO_OPT_PROGRESS=1); stdout
    # stays the summary alone
    phases = Phases()
    with phases.phase("loading", "loading the planner"):
        from cauto_opt.analysis.trajectory.files import read_waypoint_file
        from cauto_opt.analysis.trajectory_request import plan_request
        from cauto_opt.drive.formats import (
            check_output_file,
            write_joint_trajectory_json,
            write_servo_csv,
        )

        if args.plot:
            from cauto_opt.analysis.trajectory.plot import PLOT_SUFFIXES, plot_trajectory
    # every input and output is checked before the (longer) planning and statics checks
    outputs = {"--csv": (args.csv, None), "--ros-json": (args.ros_json, None)}
    if args.plot:
        outputs["--plot"] = (args.plot, PLOT_SUFFIXES)
    for option, (value, suffixes) in outputs.items():
        if value:
            check_output_file(option, value, suffixes)
    design = design_from_args(args)
    request = request_from_args(args)
    waypoints = None if args.path == EXPERIMENT else read_waypoint_file(args.path)
    # without --pretension-n the pretension is chosen per plan: the smallest (from the default on) whose
    # forecast tensions while moving stay above the floor (cauto_opt.analysis.trajectory.tensions)
    plan = plan_request(design, request, waypoints, phases=phases)
    result = plan.result
    summary = plan.summary()
    if not np.all(np.isfinite(result.trajectory.servo_angles_rad)):
        summary["not_written"] = "commands undefined at some samples (inverse statics failed): no command files written"
        args.csv = args.ros_json = None
    written = [f for f in (args.csv, args.ros_json, args.plot) if f]
    try:
        with phases.phase("writing", "writing " + ", ".join(written), show=bool(written)):
            if args.csv:
                summary["csv"] = str(write_servo_csv(args.csv, result.trajectory))
            if args.ros_json:
                summary["ros_json"] = str(write_joint_trajectory_json(args.ros_json, result.trajectory))
            if args.plot:
                title = f"{design.name}: {args.path} ({summary['status']})"
                summary["plot"] = str(plot_trajectory(result.trajectory, args.plot, title))
    except OSError as e:
        raise InputError("output", e.filename, f"a writable file ({e.strerror or e})") from None
    if args.json:
        json.dump(to_jsonable(summary), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        emit(argparse.Namespace(json=False), summary, [(k, v) for k, v in summary.items() if k != "waypoints_reached"])
        print_waypoint_table(summary.get("waypoints_reached") or [])
    return 0 if result.checks.ok else 1


#: Columns of the text table of the waypoints: (key in the summary rows, heading, format).
_WAYPOINT_COLUMNS = (
    ("index", "waypoint", "{:d}"), ("theta_deg", "theta_deg", "{:.4f}"), ("phi_deg", "phi_deg", "{:.4f}"),
    ("reached_theta_deg", "reached_theta_deg", "{:.4f}"), ("reached_phi_deg", "reached_phi_deg", "{:.4f}"),
    ("error_deg", "error_deg", "{:.2e}"), ("time_s", "time_s", "{:.3f}"), ("stop", "stop", "{}"),
)  # fmt: skip


def print_waypoint_table(rows: list[dict]) -> None:
    """Every waypoint: requested and reached angles, the distance between them and when (text output)."""
    if not rows:
        return
    cells = [[fmt.format("yes" if v is True else "no" if v is False else v) for key, _h, fmt in _WAYPOINT_COLUMNS
              for v in (r[key],)] for r in rows]  # fmt: skip
    heads = [h for _k, h, _f in _WAYPOINT_COLUMNS]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    print("waypoints reached (distance of the bending vectors; phi is arbitrary at theta 0):")
    print("  ".join(h.rjust(w) for h, w in zip(heads, widths, strict=True)))
    for c in cells:
        print("  ".join(x.rjust(w) for x, w in zip(c, widths, strict=True)))
