"""Where a plan passes its waypoints: the closest approach of the commanded reference to each one.

An input shaper replaces the planned bending vector ``u(t)`` by ``u_s(t) = sum_i A_i u(t - t_i)``
(:mod:`~cauto_opt.analysis.trajectory.shaping`), a weighted mean of the plan over the shaper's
span. Two consequences for waypoints:

* **A stop is reached only if the plan rests there for the whole span.** A plan that arrives at
  rest and leaves at once (a reversal, ``--stop-at-waypoints``) gives a shaped command that turns
  back before the waypoint: it never gets there. Resting at least ``t_last`` (the last impulse's
  time) puts every impulse's copy of the plan at the waypoint at the end of the rest, where the
  shaped command *is* the waypoint (:func:`~cauto_opt.analysis.trajectory.timescale.with_dwells`).
* **A pass-through waypoint is cut on the inside of the curve.** Expanding ``u`` about the shaped
  command's mean delay ``d = sum A_i t_i``, ``u_s(t) = u(t - d) + (sigma^2 / 2) u''(t - d) + ...``
  with ``sigma^2 = sum A_i (t_i - d)^2``; the normal part of ``u''`` is ``kappa v^2`` (curvature
  times the squared speed), so the shaped command passes the waypoint about
  ``kappa v^2 sigma^2 / 2`` inside it. Only a lower speed there (``cut ~ v^2``) or a stop (above)
  reduces that; the planner does one or the other, or refuses
  (:class:`~cauto_opt.analysis.trajectory.planning.WaypointMiss`).

The angle reached is measured on the command itself, not assumed: the closest point of the
(shaped) reference to the waypoint, over the time between leaving the previous waypoint and
arriving at the next (plus the shaper's span), located on the samples and refined on the exact
reference between the neighbouring samples (two zooms on a fine grid, then a parabola). The error is the distance of
the bending vectors ``|u - u_wp|``, which is the tilt between the two orientations of {S}, to
second order in the angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory.geometry import BezierPath, NodeMotion
from cauto_opt.analysis.trajectory.results import SampledTrajectory
from cauto_opt.analysis.trajectory.timescale import TimedRun, evaluate_path, node_times
from cauto_opt.model.bound import bending_angle_and_direction

__all__ = ["WAYPOINT_TOL_DEG", "WaypointReach", "node_reach", "reference_position", "waypoint_reach"]

#: Largest distance at which a plan counts as reaching a waypoint [deg] (of the bending vector).
WAYPOINT_TOL_DEG = 0.05
#: The closest approach is refined on this many instants between the neighbouring samples, twice
#: (each time between the neighbours of the best), then by a parabola through the best three.
_REFINE_POINTS = 17
_REFINE_LEVELS = 2


@dataclass(frozen=True)
class WaypointReach:
    """How close the command comes to one waypoint the user gave.

    Attributes
    ----------
    index : int
        Row of the waypoint in the input.
    theta_deg, phi_deg : float
        Requested bending angle and direction [deg] (direction in [0, 360); 0 at the straight pose).
    reached_theta_deg, reached_phi_deg : float
        Those of the closest point of the command [deg].
    error_deg : float
        Distance of the bending vectors ``|u - u_wp|`` [deg] (module docstring).
    time_s : float
        When the command is there [s].
    stop : bool
        The plan rests at the waypoint.
    """

    index: int
    theta_deg: float
    phi_deg: float
    reached_theta_deg: float
    reached_phi_deg: float
    error_deg: float
    time_s: float
    stop: bool

    def row(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {"index": self.index, "theta_deg": self.theta_deg, "phi_deg": self.phi_deg,
                "reached_theta_deg": self.reached_theta_deg, "reached_phi_deg": self.reached_phi_deg,
                "error_deg": self.error_deg, "time_s": self.time_s, "stop": self.stop}  # fmt: skip


def _theta_phi_deg(u: np.ndarray) -> tuple[float, float]:
    """Bending angle and direction [deg] of the bending vector ``u`` (the model's conversion)."""
    theta, phi = bending_angle_and_direction(u)
    return math.degrees(float(theta)), math.degrees(float(phi))


def reference_position(path: BezierPath, runs: list[TimedRun], shaper: Any, t: Any) -> np.ndarray:
    """The commanded bending vector at times ``t`` [s], shape (N,) -> (N, 2): the plan, convolved
    with ``shaper`` (None or the identity: the plan itself)."""
    t = np.atleast_1d(np.asarray(t, float))
    if shaper is None or shaper.is_identity:
        return evaluate_path(path, runs, t)[0]
    return sum(a * evaluate_path(path, runs, t - ti)[0] for a, ti in zip(shaper.amplitudes, shaper.times_s, strict=True))


def node_reach(path: BezierPath, runs: list[TimedRun], shaper: Any, sampled: SampledTrajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest approach of the command to every node of the path (module docstring).

    Returns
    -------
    time_s : ndarray, shape (m + 1,)
    point : ndarray, shape (m + 1, 2)
        Closest point of the command [rad].
    distance : ndarray, shape (m + 1,)
        Its distance from the node [rad].
    """
    nodes = path.node_points
    n_nodes = nodes.shape[0]
    t = sampled.time_s
    pos = sampled.position
    span = 0.0 if shaper is None else float(shaper.duration_s)
    if runs:
        arrive, depart = node_times(path, runs)
    else:
        arrive = depart = np.zeros(n_nodes)
    out_t, out_p, out_d = np.zeros(n_nodes), np.zeros((n_nodes, 2)), np.zeros(n_nodes)
    lo_all, hi_all = np.zeros(n_nodes), np.zeros(n_nodes)
    for k in range(n_nodes):
        lo = depart[k - 1] if k > 0 else t[0]
        hi = arrive[k + 1] + span if k + 1 < n_nodes else t[-1]
        sel = np.flatnonzero((t >= lo - 1e-12) & (t <= hi + 1e-12))
        if sel.size == 0:  # a window shorter than a sample period: the nearest sample
            sel = np.array([int(np.clip(np.searchsorted(t, lo), 0, t.size - 1))])
        j = int(sel[int(np.argmin(np.hypot(*(pos[sel] - nodes[k]).T)))])
        out_t[k], out_p[k], out_d[k] = float(t[j]), pos[j], float(np.hypot(*(pos[j] - nodes[k])))
        lo_all[k] = max(float(t[max(j - 1, 0)]), lo)
        hi_all[k] = min(float(t[min(j + 1, t.size - 1)]), hi)
    # refine between the neighbouring samples on the exact command: zoom in twice on a fine grid,
    # then the vertex of the parabola through the three best squared distances (all nodes at once)
    todo = np.flatnonzero((out_d > 0.0) & (hi_all > lo_all))
    a, b = lo_all[todo], hi_all[todo]
    frac = np.linspace(0.0, 1.0, _REFINE_POINTS)
    for level in range(_REFINE_LEVELS):
        if todo.size == 0:
            break
        tt = a[:, None] + (b - a)[:, None] * frac[None, :]
        pp = reference_position(path, runs, shaper, tt.ravel()).reshape(todo.size, _REFINE_POINTS, 2)
        d2 = np.sum((pp - nodes[todo, None, :]) ** 2, axis=-1)
        i = np.argmin(d2, axis=1)
        rows = np.arange(todo.size)
        better = d2[rows, i] < out_d[todo] ** 2
        out_t[todo[better]], out_p[todo[better]] = tt[rows, i][better], pp[rows, i][better]
        out_d[todo[better]] = np.sqrt(d2[rows, i][better])
        il, ir = np.maximum(i - 1, 0), np.minimum(i + 1, _REFINE_POINTS - 1)
        if level + 1 < _REFINE_LEVELS:
            a, b = tt[rows, il], tt[rows, ir]
            continue
        # vertex of the parabola through (il, i, ir) where i is interior
        inner = (i > 0) & (i < _REFINE_POINTS - 1)
        y0, y1, y2 = d2[rows, il], d2[rows, i], d2[rows, ir]
        h = (b - a) / (_REFINE_POINTS - 1)
        den = y0 - 2.0 * y1 + y2
        ok = inner & (den > 0.0)
        tv = tt[rows, i] + np.where(ok, 0.5 * h * (y0 - y2) / np.where(ok, den, 1.0), 0.0)
        if np.any(ok):
            pv = reference_position(path, runs, shaper, tv[ok])
            dv = np.hypot(*(pv - nodes[todo[ok]]).T)
            win = dv < out_d[todo[ok]]
            idx = todo[ok][win]
            out_t[idx], out_p[idx], out_d[idx] = tv[ok][win], pv[win], dv[win]
    return out_t, out_p, out_d


def waypoint_reach(path: BezierPath, points: np.ndarray, reach: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[WaypointReach, ...]:
    """One :class:`WaypointReach` per input waypoint (``points``, shape (k, 2)), from :func:`node_reach`."""
    times, closest, dist = reach
    out = []
    for i, node in enumerate(path.node_index):
        th, ph = _theta_phi_deg(points[i])
        rth, rph = _theta_phi_deg(closest[node])
        out.append(WaypointReach(index=i, theta_deg=th, phi_deg=ph, reached_theta_deg=rth, reached_phi_deg=rph,
                                 error_deg=math.degrees(float(dist[node])), time_s=float(times[node]),
                                 stop=path.node_motion[node] is NodeMotion.STOP))  # fmt: skip
    return tuple(out)
