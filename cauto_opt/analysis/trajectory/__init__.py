"""Jerk-limited trajectories (Ruckig) of the torso: joystick mapping, planning, checks, results.

Planning happens in the bending-vector space ``u = theta (cos phi, sin phi)``;
:mod:`~cauto_opt.analysis.trajectory.space` explains why. The commanded servo angles are those of
the inverse statics under the load with every tendon taut
(:mod:`~cauto_opt.analysis.trajectory.commands`), and every result is closed through the forward
statics after sampling (:mod:`~cauto_opt.analysis.trajectory.closed_loop`). Offline paths:
:func:`plan_waypoints` / :func:`plan_point_to_point` / :func:`experiment_path`, planned as a smooth
geometric path through the waypoints (:mod:`~cauto_opt.analysis.trajectory.geometry`) timed by
one-DoF Ruckig profiles of the path parameter (:mod:`~cauto_opt.analysis.trajectory.timescale`);
online: :class:`StreamingPlanner` (one Ruckig update per control cycle). Every result is checked
after sampling by :func:`check_trajectory`.
"""

from cauto_opt.analysis.trajectory.checks import check_trajectory
from cauto_opt.analysis.trajectory.closed_loop import ClosedLoopCheck, ClosedLoopStatus, closed_loop_check
from cauto_opt.analysis.trajectory.commands import ServoCommandMap, StaticsSettings, servo_command_map
from cauto_opt.analysis.trajectory.joystick import JoystickMapping
from cauto_opt.analysis.trajectory.planning import (
    PassThrough,
    PlannerSettings,
    PlanningError,
    WaypointPath,
    experiment_path,
    inscribed_radius,
    plan_point_to_point,
    plan_waypoints,
)
from cauto_opt.analysis.trajectory.results import (
    SampledTrajectory,
    TensionCheck,
    TrajectoryChecks,
    TrajectoryResult,
    TrajectoryStatus,
)
from cauto_opt.analysis.trajectory.space import PlanningSpace, planning_space
from cauto_opt.analysis.trajectory.streaming import StreamingPlanner, StreamingStats, stream_targets

__all__ = [
    "ClosedLoopCheck",
    "ClosedLoopStatus",
    "JoystickMapping",
    "PassThrough",
    "PlannerSettings",
    "PlanningError",
    "PlanningSpace",
    "SampledTrajectory",
    "ServoCommandMap",
    "StaticsSettings",
    "StreamingPlanner",
    "StreamingStats",
    "TensionCheck",
    "TrajectoryChecks",
    "TrajectoryResult",
    "TrajectoryStatus",
    "WaypointPath",
    "check_trajectory",
    "closed_loop_check",
    "experiment_path",
    "inscribed_radius",
    "plan_point_to_point",
    "plan_waypoints",
    "planning_space",
    "servo_command_map",
    "stream_targets",
]
