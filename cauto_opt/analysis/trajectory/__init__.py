"""Jerk-limited trajectories (Ruckig) of the torso: joystick mapping, planning, checks, results.

Planning happens in the bending-vector space ``u = theta (cos phi, sin phi)`` at constant
elongation; :mod:`~cauto_opt.analysis.trajectory.space` explains why. Offline paths:
:func:`plan_waypoints` / :func:`plan_point_to_point` / :func:`experiment_path`, planned as a smooth
geometric path through the waypoints (:mod:`~cauto_opt.analysis.trajectory.geometry`) timed by
one-DoF Ruckig profiles of the path parameter (:mod:`~cauto_opt.analysis.trajectory.timescale`);
online: :class:`StreamingPlanner` (one Ruckig update per control cycle). Every result is checked
after sampling by :func:`check_trajectory`.
"""

from cauto_opt.analysis.trajectory.checks import check_trajectory
from cauto_opt.analysis.trajectory.joystick import JoystickMapping
from cauto_opt.analysis.trajectory.planning import (
    PassThrough,
    PlannerSettings,
    PlanningError,
    WaypointPath,
    experiment_path,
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
    "JoystickMapping",
    "PassThrough",
    "PlannerSettings",
    "PlanningError",
    "PlanningSpace",
    "SampledTrajectory",
    "StreamingPlanner",
    "StreamingStats",
    "TensionCheck",
    "TrajectoryChecks",
    "TrajectoryResult",
    "TrajectoryStatus",
    "WaypointPath",
    "check_trajectory",
    "experiment_path",
    "plan_point_to_point",
    "plan_waypoints",
    "planning_space",
    "stream_targets",
]
