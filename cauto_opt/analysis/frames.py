"""Analysis results as pandas DataFrames (pandas is imported only when one is asked for).

* :func:`wrench_map_frame`: one row per grid pose of a wrench-feasibility map (feasible, closure,
  margins, tension extremes, the binding limits).
* :func:`workspace_border_frame`: the geometric workspace border, one row per direction.
* :func:`trajectory_frame`: a sampled trajectory, one row per sample (time, theta, phi, bending
  vector and its rates, servo angles and their rates, tendon lengths).

Angles are given in degrees in columns suffixed ``_deg`` (and in radians where the result itself
stores radians, suffixed ``_rad``); every column name carries its unit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["require_pandas", "trajectory_frame", "workspace_border_frame", "wrench_map_frame"]


def require_pandas(what: str) -> Any:
    """The ``pandas`` module, imported on first use; an ImportError naming ``what`` and how to
    install pandas when it is missing."""
    try:
        import pandas
    except ImportError as e:
        raise ImportError(
            f"{what} returns a pandas DataFrame, but pandas is not installed; "
            "install it with: pip install 'cauto-opt[notebook]' (or: pip install pandas)"
        ) from e
    return pandas


def wrench_map_frame(ws: Any, analysed_only: bool = True) -> Any:
    """The poses of a wrench-feasibility map as a DataFrame, one row per (theta, phi) grid pose.

    Parameters
    ----------
    ws : WrenchWorkspace or WrenchMap
        What :func:`cauto_opt.analysis.wrench.wrench_feasible_workspace` returns (or its ``map``).
    analysed_only : bool
        Keep only the poses within the bending limit (``in_workspace``, the analysed region);
        False: every grid pose, with the column ``in_workspace``.

    Returns
    -------
    pandas.DataFrame
        Columns ``theta_deg``, ``phi_deg``, ``theta_rad``, ``phi_rad``, ``in_workspace``,
        ``feasible``, ``wrench_closure``, ``capacity_margin_Nm``, ``tension_margin_N``,
        ``tension_max_N``, ``tension_min_N`` and ``binding`` (the limits that set the tension
        margin, ``""`` where the map has none), in the grid's order (theta major, phi minor).
    """
    pd = require_pandas("wrench_map_frame")
    m = getattr(ws, "map", ws)
    tt, pp = np.meshgrid(m.theta_rad, m.phi_rad, indexing="ij")
    binding = m.binding if m.binding is not None else np.full(tt.shape, "", dtype=object)
    frame = pd.DataFrame(
        {
            "theta_deg": np.degrees(tt).ravel(),
            "phi_deg": np.degrees(pp).ravel(),
            "theta_rad": tt.ravel(),
            "phi_rad": pp.ravel(),
            "in_workspace": np.asarray(m.in_workspace, bool).ravel(),
            "feasible": np.asarray(m.feasible, bool).ravel(),
            "wrench_closure": np.asarray(m.wrench_closure, bool).ravel(),
            "capacity_margin_Nm": np.asarray(m.capacity_margin, float).ravel(),
            "tension_margin_N": np.asarray(m.tension_margin_N, float).ravel(),
            "tension_max_N": np.asarray(m.tension_max_N, float).ravel(),
            "tension_min_N": np.asarray(m.tension_min_N, float).ravel(),
            "binding": np.asarray(binding, dtype=object).ravel(),
        }
    )
    if analysed_only:
        frame = frame[frame["in_workspace"]].reset_index(drop=True)
    return frame


def workspace_border_frame(ws: Any) -> Any:
    """The border of a geometric workspace, one row per direction.

    Parameters
    ----------
    ws : Workspace
        What :func:`cauto_opt.analysis.workspace.geometric_workspace` returns.

    Returns
    -------
    pandas.DataFrame
        Columns ``phi_deg``, ``phi_rad``, ``theta_max_deg``, ``theta_max_rad``, ``limit`` (the
        constraint that sets the border: ``bending_angle_max``, ``tendon_length_min`` or
        ``tendon_length_max``) and the endpoint at the border ``x_mm``, ``y_mm``, ``z_mm``; the
        directions as in the workspace (covering [0, 360] deg, first = last).
    """
    pd = require_pandas("workspace_border_frame")
    border_mm = 1e3 * np.asarray(ws.positions)[-1]
    return pd.DataFrame(
        {
            "phi_deg": np.degrees(ws.phi),
            "phi_rad": np.asarray(ws.phi, float),
            "theta_max_deg": np.degrees(ws.theta_max),
            "theta_max_rad": np.asarray(ws.theta_max, float),
            "limit": [getattr(lim, "value", str(lim)) for lim in ws.limit],
            "x_mm": border_mm[:, 0],
            "y_mm": border_mm[:, 1],
            "z_mm": border_mm[:, 2],
        }
    )


def trajectory_frame(tr: Any) -> Any:
    """The samples of a trajectory, one row per sample.

    Parameters
    ----------
    tr : SampledTrajectory or TrajectoryResult
        A sampled trajectory (or a planner result, whose ``trajectory`` is taken).

    Returns
    -------
    pandas.DataFrame
        Columns ``time_s``, ``theta_deg``, ``phi_deg``, the bending vector ``ux_rad``,
        ``uy_rad`` and its rates ``ux_rad_s``, ``uy_rad_s``, ``ux_rad_s2``, ``uy_rad_s2``, then per
        servo ``servoI_deg``, ``servoI_rad_s``, ``servoI_rad_s2`` and per tendon
        ``tendonI_length_mm`` (I from 1).
    """
    pd = require_pandas("trajectory_frame")
    tr = getattr(tr, "trajectory", tr)
    data: dict[str, Any] = {
        "time_s": np.asarray(tr.time_s, float),
        "theta_deg": np.degrees(tr.theta_rad),
        "phi_deg": np.degrees(tr.phi_rad),
        "ux_rad": tr.position[:, 0],
        "uy_rad": tr.position[:, 1],
        "ux_rad_s": tr.velocity[:, 0],
        "uy_rad_s": tr.velocity[:, 1],
        "ux_rad_s2": tr.acceleration[:, 0],
        "uy_rad_s2": tr.acceleration[:, 1],
    }
    angles, vel, acc = tr.servo_angles_rad, tr.servo_velocities_rad_s, tr.servo_accelerations_rad_s2
    for i in range(angles.shape[1]):
        data[f"servo{i + 1}_deg"] = np.degrees(angles[:, i])
        data[f"servo{i + 1}_rad_s"] = vel[:, i]
        data[f"servo{i + 1}_rad_s2"] = acc[:, i]
    lengths = tr.tendon_lengths_m
    for i in range(lengths.shape[1]):
        data[f"tendon{i + 1}_length_mm"] = 1e3 * lengths[:, i]
    return pd.DataFrame(data)
