"""``cauto-opt trajectory``: plan a jerk-limited path, check it, write servo commands."""

from __future__ import annotations

import argparse
import json
import sys

from cauto_opt.cli.common import emit, finite_float, to_jsonable
from cauto_opt.model.design import load_design

EXPERIMENT = "experiment"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "trajectory",
        help="jerk-limited trajectory (Ruckig) through waypoints or the paper's experiment; servo CSV/JSON",
        description="Plan in the bending-vector space, check servo/tendon/bending limits after sampling, "
        "and write servo commands. A waypoint file is CSV with header theta_deg,phi_deg (or JSON).",
    )
    p.add_argument("--design", default="larmbot", help="preset name (larmbot) or design file (.json/.toml)")
    p.add_argument("--path", required=True, help="'experiment' (paper Sec. 3.2, four loops) or a waypoint file")
    p.add_argument("--rate", type=finite_float("--rate"), default=100.0, help="sampling rate [Hz] (default 100)")
    p.add_argument("--speed-fraction", type=finite_float("--speed-fraction"), default=1.0,
                   help="fraction of the servo velocity/acceleration/jerk limits (default 1)")
    p.add_argument("--stop-at-waypoints", action="store_true", help="rest at every waypoint instead of passing through")
    p.add_argument("--csv", default=None, metavar="FILE", help="write time_s, servoN_deg, servoN_us on the uniform grid")
    p.add_argument("--json", default=None, metavar="FILE", help="write a ROS 2 trajectory_msgs/JointTrajectory JSON")
    p.add_argument("--plot", default=None, metavar="FILE", help="plot theta, phi, servo angles, velocity, acceleration, jerk")
    p.add_argument("--report-json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cauto_opt.analysis.trajectory import (
        PassThrough,
        PlannerSettings,
        experiment_path,
        plan_waypoints,
        planning_space,
    )
    from cauto_opt.analysis.trajectory.files import read_waypoint_file
    from cauto_opt.drive.formats import write_joint_trajectory_json, write_servo_csv

    design = load_design(args.design)
    space = planning_space(design)
    settings = PlannerSettings(
        rate_hz=args.rate,
        pass_through=PassThrough.STOP if args.stop_at_waypoints else PassThrough.BLEND,
        speed_fraction=args.speed_fraction,
    )
    path = experiment_path(space) if args.path == EXPERIMENT else read_waypoint_file(args.path)
    result = plan_waypoints(space, path, settings)
    summary = result.summary()
    if args.csv:
        summary["csv"] = str(write_servo_csv(args.csv, result.trajectory))
    if args.json:
        summary["json"] = str(write_joint_trajectory_json(args.json, result.trajectory))
    if args.plot:
        from cauto_opt.analysis.trajectory.plot import plot_trajectory

        title = f"{design.name}: {args.path} ({summary['status']})"
        summary["plot"] = str(plot_trajectory(result.trajectory, args.plot, title))
    if args.report_json:
        json.dump(to_jsonable(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        emit(argparse.Namespace(json=False), summary)
    return 0 if result.checks.ok else 1
