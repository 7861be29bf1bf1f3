"""The paper's experiment trajectory (section 3.2) for the study's baseline, planned by
:mod:`cauto_opt.analysis.trajectory` (centre -> border -> once around -> centre, four times)."""

from __future__ import annotations

from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory import PlannerSettings, experiment_path, plan_waypoints, planning_space

__all__ = ["TRAJECTORY_STORED_RATE_HZ", "experiment_trajectory"]

#: Rate at which the planned samples are stored for the report figure [Hz].
TRAJECTORY_STORED_RATE_HZ = 50.0
_BORDER_SAMPLES = 361


def experiment_trajectory(study: Any) -> dict[str, Any]:
    """Plan the experiment for ``study.base``; its summary plus samples for the report (JSON-ready).

    Returns
    -------
    dict
        ``summary`` (the planner's scalar results, paper Table 3 comparisons), ``samples``
        (``time_s``, ``ux_rad``, ``uy_rad``, ``theta_rad``, ``phi_rad``, ``servo_angles_rad`` at
        :data:`TRAJECTORY_STORED_RATE_HZ`), ``border`` (workspace border ``ux_rad``, ``uy_rad``).
    """
    space = planning_space(study.base)
    result = plan_waypoints(space, experiment_path(space), PlannerSettings())
    tr = result.trajectory
    step = max(1, int(round(tr.rate_hz / TRAJECTORY_STORED_RATE_HZ)))
    sl = slice(None, None, step)
    phi = np.linspace(0.0, 2.0 * np.pi, _BORDER_SAMPLES)
    rad = np.asarray(space.radial_limit(phi), float)
    return {
        "summary": result.summary(),
        "samples": {
            "time_s": tr.time_s[sl].tolist(),
            "ux_rad": tr.position[sl, 0].tolist(),
            "uy_rad": tr.position[sl, 1].tolist(),
            "theta_rad": tr.theta_rad[sl].tolist(),
            "phi_rad": tr.phi_rad[sl].tolist(),
            "servo_angles_rad": tr.servo_angles_rad[sl].tolist(),
        },
        "border": {"ux_rad": (rad * np.cos(phi)).tolist(), "uy_rad": (rad * np.sin(phi)).tolist()},
    }
