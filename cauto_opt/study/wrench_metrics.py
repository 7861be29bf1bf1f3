"""Wrench-feasibility metrics of one design, from :mod:`cauto_opt.analysis.wrench` (not reimplemented).

The definitions are the analysis' own (:func:`~cauto_opt.analysis.wrench.wrench_feasible_workspace`,
every load case must be held; the study's pose grid sets its theta and phi steps):

``wrench_feasible_fraction``
    Feasible area fraction of the geometric workspace in the bending plane (u_x, u_y).
``wrench_theta_all_directions_rad``
    Largest bending angle such that, in every direction, every pose from the straight one out to
    it is feasible (crossing located by bisection of the same per-pose verdict as ``cauto-opt
    feasible``: every wrench-set vertex at its own equilibrium, tendon lengths at that
    equilibrium's compression, capped only by the design's bending limit -- not by the geometric
    boundary at ``dl = 0``).
``wrench_feasible_area_rad2``
    The fraction times the area of the bending-limit disc, ``pi theta_max^2`` on the grid
    [rad^2] (displayed in deg^2).

Profiles (per direction, closed curves): ``wrench_theta_rad`` and ``wrench_binding`` (what stops
each direction: ``bending_limit`` or the limits that set the tension margin just beyond the
boundary, e.g. ``tension_max[1]``, ``tendon_length_min[3]``).

Computed here, on top of the analysis' public functions:

``tension_limit_needed_N`` (formerly ``peak_tension_N``)
    The smallest tension limit F_max with which every pose of the geometric workspace is holdable
    under every load case, as far as the tension limits go (with the design's F_min; the
    tendon-length limits, which a larger F_max cannot relax, are not part of it): the tension the
    servos must be able to hold. It is not a tension reached in any motion: per pose it is the
    smallest achievable largest tension (``min_F max_i F_i`` over ``A F = m``, ``F >= F_min``),
    and the metric is the largest of these over the poses and the wrench-set vertices. A value
    above the design's own ``tension_max_N`` means that some of the workspace is not holdable with
    that limit. Found by bisection on the analysis' closed-form certificate
    (:func:`~cauto_opt.analysis.wrench.certificate.zonotope_certificate`) over the geometric
    workspace (``dl = 0``), every wrench-set vertex at its own equilibrium (that of the design's
    own tension limits). The shift of that equilibrium with a different F_max (the compression
    changes by about n dF / k_c) is neglected: a first-order quantity, 0.3 % in F for the
    prototype's numbers. Needs a second batch pass (the workspace result does not expose the
    structure matrices), so it is computed only when a study names it.
``servo_torque_needed_Nm`` (formerly ``peak_servo_torque_Nm``)
    ``tension_limit_needed_N`` times the spool radius.

The pose that sets ``tension_limit_needed_N`` is stored as the profile
``tension_limit_needed_pose`` = ``[theta_rad, phi_rad, load_case_index, moment_along_bend_Nm,
tension_max_N]`` (:data:`~cauto_opt.study.metrics.LIMITING_POSE_PROFILE`, read by
:func:`~cauto_opt.study.metrics.limiting_pose`): the bending vector, the study load case
(0-based), the component of the required bending moment ``m`` (what the tendons must supply,
``A F = m``) along the bending direction ``(cos phi, sin phi)``, and the design's own tension limit
the need is compared with. ``m`` is the backbone's elastic restoring moment less the moment of the
weights (on an upright base the carried mass and the disks lean with the torso and pull it further
into the bend; on a tilted one, toward the low side) and of the external wrench. Positive: the
tendons on the bend side pull the torso into the bend against its elasticity, and where the weight
pulls the same way a heavier mass needs *less*. Negative: the weight overcomes the elasticity, the
tendons on the other side hold the torso back, and a heavier mass needs more. That is why the need
is not monotone in the carried mass.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cauto_opt.analysis.wrench import wrench_feasible_workspace
from cauto_opt.analysis.wrench.certificate import zonotope_certificate
from cauto_opt.analysis.wrench.feasibility import wrench_feasibility_batch
from cauto_opt.analysis.wrench.problem import LoadCase as WrenchLoadCase
from cauto_opt.model.design import Design
from cauto_opt.study.metrics import LIMITING_POSE_PROFILE, Metric

__all__ = [
    "TENSION_LIMIT_METRICS",
    "TENSION_LIMIT_REL_TOL",
    "grid_steps",
    "workspace_poses",
    "wrench_load_case",
    "wrench_metrics",
    "wrench_workspace",
]

#: Relative tolerance of the bisection for the tension limit needed.
TENSION_LIMIT_REL_TOL = 1e-3
#: The bracket for the tension limit needed grows up to this multiple of the design's F_max.
_BRACKET_FACTOR = 64.0
_BISECTION_MAX_ITER = 60
_FULL_TURN = 2.0 * math.pi
#: Metrics that need the second (structure) pass.
TENSION_LIMIT_METRICS = (Metric.TENSION_LIMIT_NEEDED, Metric.SERVO_TORQUE_NEEDED)


def wrench_load_case(lc: Any) -> WrenchLoadCase:
    """The analysis' load case for a study load case (fixed wrench as a one-vertex set, or a box)."""
    fixed = tuple(float(x) for x in lc.wrench)
    vertices = (fixed,) if any(fixed) else None
    return WrenchLoadCase(
        payload_kg=lc.payload_kg,
        wrench_box=tuple(lc.wrench_box),
        wrench_vertices=vertices,
        base_roll_pitch_rad=tuple(lc.base_roll_pitch_rad),
        name=lc.name,
    )


def _infeasible(a: np.ndarray, m0: np.ndarray, dev: np.ndarray, f_min: float, f_max: float) -> np.ndarray:
    """Indices of the poses that the closed-form certificate rejects with tension limits [f_min, f_max]."""
    return np.flatnonzero(~(zonotope_certificate(a, m0, dev, f_min, f_max).capacity_margin >= 0.0))


def _tension_limit_needed(design: Design, a: np.ndarray, m0: np.ndarray) -> tuple[float, int]:
    """Smallest F_max (bisection) with every vertex problem ``A F = m0`` (one row each) feasible,
    and the row that needs it; only problems still infeasible are re-tested.

    The row returned is, among the rows the final lower bracket does not hold (each needs a limit
    within the tolerance of the value), the one with the smallest capacity margin at the value.
    """
    dev = np.zeros((a.shape[0], 2, 1))
    bad_rows = np.flatnonzero(~np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1))
    if bad_rows.size:
        return float("inf"), int(bad_rows[0])
    lo_limit = design.tension_min_N
    hi = design.tension_max_N
    idx = _infeasible(a, m0, dev, lo_limit, hi)
    low = lo_limit
    while idx.size:  # grow the bracket until every pose is feasible
        low = hi
        hi *= 2.0
        if hi > _BRACKET_FACTOR * design.tension_max_N:
            return float("inf"), int(idx[0])
        idx = idx[_infeasible(a[idx], m0[idx], dev[idx], lo_limit, hi)]
    # Invariant: every pose feasible at hi; the poses in `cand` may be infeasible at low.
    cand = _infeasible(a, m0, dev, lo_limit, low) if low > lo_limit else np.arange(a.shape[0])
    for _ in range(_BISECTION_MAX_ITER):
        if hi - low <= TENSION_LIMIT_REL_TOL * hi or cand.size == 0:
            break
        mid = 0.5 * (low + hi)
        bad = _infeasible(a[cand], m0[cand], dev[cand], lo_limit, mid)
        if bad.size:
            low, cand = mid, cand[bad]
        else:
            hi = mid
    if cand.size == 0:
        return hi, 0
    rho = zonotope_certificate(a[cand], m0[cand], dev[cand], lo_limit, hi).capacity_margin
    return hi, int(cand[int(np.argmin(rho))])


def grid_steps(design: Design, n_theta: int, n_phi: int) -> tuple[float, float]:
    """Theta and phi steps [rad] of the analysis' map for a study pose grid of n_theta x n_phi
    (theta from 0 to the bending limit, as the map)."""
    extent = design.bending_angle_max_rad
    theta_step = min(max(extent, 1e-9) / max(n_theta - 1, 1), design.bending_angle_max_rad)
    return theta_step, _FULL_TURN / n_phi


def wrench_workspace(design: Design, load_cases: Sequence[Any], n_theta: int, n_phi: int) -> Any:
    """The analysis' :class:`~cauto_opt.analysis.wrench.WrenchWorkspace` on the study's pose grid."""
    theta_step, phi_step = grid_steps(design, n_theta, n_phi)
    return wrench_feasible_workspace(design, [wrench_load_case(lc) for lc in load_cases], theta_step, phi_step)


def workspace_poses(ws: Any) -> tuple[np.ndarray, np.ndarray]:
    """The poses of the geometric workspace on the study's grid: the grid poses inside the
    geometric boundary (``dl = 0``) and the boundary of each direction (theta, phi) [rad]."""
    m = ws.map
    tt, pp = np.meshgrid(m.theta_rad, m.phi_rad, indexing="ij")
    inside = tt <= m.geometric_theta_max_rad[None, :] * (1.0 + 1e-12)
    return np.concatenate([tt[inside], m.geometric_theta_max_rad]), np.concatenate([pp[inside], m.phi_rad])


def _tension_limit_over_workspace(design: Design, load_cases: Sequence[Any], ws: Any) -> tuple[float, list[float]]:
    """``tension_limit_needed_N`` and the pose that sets it (:data:`LIMITING_POSE_PROFILE`)."""
    theta, phi = workspace_poses(ws)
    need, pose = 0.0, [float("nan")] * 5
    n = design.n_tendons
    for i, lc in enumerate(load_cases):
        r = wrench_feasibility_batch(design, theta, phi, wrench_load_case(lc))
        a, m0 = r.vertex_structure_matrix.reshape(-1, 2, n), r.vertex_required.reshape(-1, 2)
        value, row = _tension_limit_needed(design, a, m0)
        if value > need or i == 0:
            k = row // r.vertex_structure_matrix.shape[1]
            th, ph = float(theta[k]), float(phi[k])
            need, pose = value, [th, ph, float(i), float(m0[row] @ np.array([math.cos(ph), math.sin(ph)])), float(design.tension_max_N)]
    return need, pose


def wrench_metrics(
    design: Design, load_cases: Sequence[Any], n_theta: int, n_phi: int, with_peak: bool = True
) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Worst-case wrench metrics over ``load_cases`` on the study's pose grid.

    Parameters
    ----------
    design : Design
    load_cases : sequence of study LoadCase
    n_theta, n_phi : int
        Pose grid: about ``n_theta`` bending angles up to the largest geometric limit, ``n_phi``
        directions over [0, 2 pi).
    with_peak : bool
        Also compute ``tension_limit_needed_N`` and ``servo_torque_needed_Nm`` (a second batch
        pass) and the pose that sets them (profile :data:`LIMITING_POSE_PROFILE`).

    Returns
    -------
    metrics : dict
    profiles : dict
        ``wrench_phi_rad`` (n_phi + 1,) and ``wrench_theta_rad`` (n_phi + 1,): the wrench-feasible
        boundary per direction, closed curve; ``wrench_binding`` (n_phi + 1,) of str: what stops
        each direction; with ``with_peak`` also :data:`LIMITING_POSE_PROFILE`.
    """
    ws = wrench_workspace(design, load_cases, n_theta, n_phi)
    m = ws.map
    dphi = float(m.phi_rad[1] - m.phi_rad[0]) if m.phi_rad.size > 1 else _FULL_TURN
    disc_area = float(np.sum(0.5 * dphi * np.full(m.phi_rad.size, float(m.theta_rad[-1])) ** 2))
    metrics = {
        Metric.WRENCH_FEASIBLE_FRACTION.value: float(ws.feasible_fraction),
        Metric.WRENCH_FEASIBLE_AREA.value: float(ws.feasible_fraction) * disc_area,
        Metric.WRENCH_THETA_ALL_DIRECTIONS.value: float(ws.theta_max_all_directions_rad),
    }
    pose = None
    if with_peak:
        need, pose = _tension_limit_over_workspace(design, load_cases, ws)
        metrics[Metric.TENSION_LIMIT_NEEDED.value] = need
        metrics[Metric.SERVO_TORQUE_NEEDED.value] = need * design.spool_radius_m
    per_dir = np.asarray(ws.theta_feasible_per_direction_rad, float)
    profiles = {
        "wrench_phi_rad": np.append(m.phi_rad, _FULL_TURN).tolist(),
        "wrench_theta_rad": np.append(per_dir, per_dir[0]).tolist(),
    }
    if ws.binding_per_direction:
        stops = list(ws.binding_per_direction)
        profiles["wrench_binding"] = stops + stops[:1]
    if pose is not None:
        profiles[LIMITING_POSE_PROFILE] = pose
    return metrics, profiles
