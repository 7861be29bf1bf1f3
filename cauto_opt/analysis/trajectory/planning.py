"""Jerk-limited trajectories with Ruckig in the bending-vector space (problem vs method).

Problems (*what*): :class:`WaypointPath` (two points = point to point), built from configurations
with :meth:`WaypointPath.from_configurations_deg` or by :func:`experiment_path` (paper section 3.2:
centre -> workspace border -> once around the border -> centre, four times). Method (*how*):
:class:`PlannerSettings` and :func:`plan_waypoints`; online streaming in
:mod:`cauto_opt.analysis.trajectory.streaming`.

The community Ruckig wheel has two gaps, handled here:

* **Intermediate waypoints** would call a cloud API. Instead the path is a chain of Ruckig
  state-to-state segments with *pass-through velocities* chosen here (the bisector of the incoming
  and outgoing directions, scaled by ``(1 + cos turn) / 2`` and by what the per-axis velocity and
  acceleration limits allow over the shorter neighbouring segment).
* **Position limits** are not enforced. Each segment is sampled (every ``CHECK_STEP_S``) and
  checked against the admissible set; if it leaves it, the pass-through speed at its end is halved
  (then set to zero), backtracking to the previous segment when even a stop does not help. A
  rest-to-rest segment is phase-synchronised, i.e. a straight line, and the admissible set is
  convex, so the fallback always succeeds: every waypoint path inside the workspace is plannable.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import ruckig

from cauto_opt.analysis.trajectory.checks import check_trajectory
from cauto_opt.analysis.trajectory.results import SampledTrajectory, TrajectoryResult
from cauto_opt.analysis.trajectory.space import PLANNING_DOFS, PlanningSpace
from cauto_opt.errors import CautoOptError, InputError

__all__ = [
    "CHECK_STEP_S",
    "DEFAULT_RATE_HZ",
    "PassThrough",
    "PlannerSettings",
    "PlanningError",
    "WaypointPath",
    "experiment_path",
    "plan_point_to_point",
    "plan_waypoints",
    "sample_segments",
]

#: Default control / sampling rate [Hz] (the issue's 100 Hz).
DEFAULT_RATE_HZ = 100.0
#: Step of the admissibility check inside a segment [s]. Between checks a curve with per-axis
#: acceleration <= a deviates from its chord by at most sqrt(2) a h^2 / 8 (6e-6 rad for the preset).
CHECK_STEP_S = 1e-3
#: Allowed sampling rates [Hz].
RATE_RANGE_HZ = (1.0, 10000.0)
#: Halvings of a pass-through speed before it is set to zero.
_MAX_HALVINGS = 3
#: Paper's experiment: repetitions and default border resolution.
EXPERIMENT_REPETITIONS = 4
EXPERIMENT_BORDER_POINTS = 36
#: The border waypoints sit this fraction inside the workspace border, leaving room for the small
#: outward bulge of a blended curve between neighbouring border points (checked, not assumed).
EXPERIMENT_BORDER_FRACTION = 0.98
_OK_RESULTS = (ruckig.Result.Working, ruckig.Result.Finished)
_TOL_RAD = 1e-8  # Ruckig reaches its targets to ~1e-9 rad


class PlanningError(CautoOptError):
    """Ruckig could not compute a segment (message says which)."""


class PassThrough(enum.Enum):
    """How interior waypoints are traversed."""

    STOP = "stop"  # rest at every waypoint (straight lines)
    BLEND = "blend"  # pass through with a planned velocity (no stop)


@dataclass(frozen=True)
class PlannerSettings:
    """How to plan.

    Attributes
    ----------
    rate_hz : float
        Sampling rate of the output [Hz].
    pass_through : PassThrough
    speed_fraction : float
        Fraction in (0, 1] of the servo velocity, acceleration and jerk limits to plan with.
    check_tensions : bool
        Run the tension-feasibility check after sampling (when available).
    """

    rate_hz: float = DEFAULT_RATE_HZ
    pass_through: PassThrough = PassThrough.BLEND
    speed_fraction: float = 1.0
    check_tensions: bool = True

    def __post_init__(self) -> None:
        lo, hi = RATE_RANGE_HZ
        if not (isinstance(self.rate_hz, (int, float)) and math.isfinite(self.rate_hz) and lo <= self.rate_hz <= hi):
            raise InputError("rate_hz", self.rate_hz, f"a rate in [{lo:g}, {hi:g}] Hz")
        if not isinstance(self.pass_through, PassThrough):
            raise InputError("pass_through", self.pass_through, f"one of {[p.value for p in PassThrough]}")
        f = self.speed_fraction
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0.0 < f <= 1.0):
            raise InputError("speed_fraction", f, "a fraction in (0, 1] of the servo limits")


@dataclass(frozen=True, eq=False)
class WaypointPath:
    """Bending vectors to visit in order; the motion starts and ends at rest.

    Attributes
    ----------
    points : ndarray, shape (k, 2)
        Bending vectors u = theta (cos phi, sin phi) [rad], k >= 2.
    """

    points: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != PLANNING_DOFS or p.shape[0] < 2:
            raise InputError("waypoints", f"array of shape {p.shape}", "at least 2 waypoints of (theta, phi)")
        if not np.all(np.isfinite(p)):
            raise InputError("waypoints", "non-finite value", "finite numbers")
        object.__setattr__(self, "points", p)

    @classmethod
    def from_configurations_deg(cls, theta_deg: Any, phi_deg: Any) -> WaypointPath:
        """Path from bending angles and directions [deg], each shape (k,)."""
        th = np.radians(np.asarray(theta_deg, dtype=float))
        ph = np.radians(np.asarray(phi_deg, dtype=float))
        return cls(np.stack([th * np.cos(ph), th * np.sin(ph)], axis=-1))

    def check_inside(self, space: PlanningSpace) -> None:
        """Raise :class:`InputError` naming the first waypoint outside the workspace."""
        viol = space.violation(self.points)
        bad = np.nonzero(viol > _TOL_RAD)[0]
        if bad.size:
            i = int(bad[0])
            th = math.degrees(float(np.hypot(*self.points[i])))
            ph = math.degrees(math.atan2(self.points[i, 1], self.points[i, 0])) % 360.0
            lim = math.degrees(float(space.radial_limit(math.radians(ph))))
            raise InputError(
                f"waypoint[{i}]",
                f"theta={th:.4g} deg, phi={ph:.4g} deg",
                f"theta <= {lim:.4g} deg in that direction (workspace border: bending and tendon-length limits)",
            )


def experiment_path(
    space: PlanningSpace,
    repetitions: int = EXPERIMENT_REPETITIONS,
    border_points: int = EXPERIMENT_BORDER_POINTS,
    border_fraction: float = EXPERIMENT_BORDER_FRACTION,
    phi_start_rad: float = 0.0,
) -> WaypointPath:
    """The paper's experiment: centre -> border -> once around the border -> centre, repeated.

    Parameters
    ----------
    space : PlanningSpace
    repetitions : int
        Number of loops (paper: 4).
    border_points : int
        Waypoints per loop around the border (>= 3).
    border_fraction : float
        Waypoints at ``border_fraction * theta_max(phi)``, in (0, 1].
    phi_start_rad : float
        Direction of the first border point [rad].
    """
    if int(repetitions) != repetitions or repetitions < 1:
        raise InputError("repetitions", repetitions, "an integer >= 1")
    if int(border_points) != border_points or border_points < 3:
        raise InputError("border_points", border_points, "an integer >= 3")
    if not 0.0 < border_fraction <= 1.0:
        raise InputError("border_fraction", border_fraction, "a fraction in (0, 1]")
    phi = phi_start_rad + np.linspace(0.0, 2.0 * np.pi, int(border_points) + 1)
    rad = border_fraction * space.radial_limit(phi)
    border = np.stack([rad * np.cos(phi), rad * np.sin(phi)], axis=-1)
    centre = np.zeros((1, PLANNING_DOFS))
    loops = [np.concatenate([centre, border]) for _ in range(int(repetitions))]
    return WaypointPath(np.concatenate([*loops, centre]))


# ------------------------------------------------------------------------------------------------
# Ruckig segments
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Limits:
    v: list[float]
    a: list[float]
    j: list[float]


def _limits(space: PlanningSpace, fraction: float) -> _Limits:
    return _Limits(
        v=(fraction * space.max_velocity).tolist(),
        a=(fraction * space.max_acceleration).tolist(),
        j=(fraction * space.max_jerk).tolist(),
    )


def _segment(lim: _Limits, p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray) -> ruckig.Trajectory:
    inp = ruckig.InputParameter(PLANNING_DOFS)
    inp.current_position = p0.tolist()
    inp.current_velocity = v0.tolist()
    inp.current_acceleration = [0.0] * PLANNING_DOFS
    inp.target_position = p1.tolist()
    inp.target_velocity = v1.tolist()
    inp.target_acceleration = [0.0] * PLANNING_DOFS
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = lim.v, lim.a, lim.j
    rest = not np.any(v0) and not np.any(v1)
    inp.synchronization = ruckig.Synchronization.Phase if rest else ruckig.Synchronization.Time
    traj = ruckig.Trajectory(PLANNING_DOFS)
    res = ruckig.Ruckig(PLANNING_DOFS).calculate(inp, traj)
    if res not in _OK_RESULTS:
        raise PlanningError(f"Ruckig returned {res.name} from {p0.tolist()} to {p1.tolist()}")
    return traj


def _segment_inside(space: PlanningSpace, traj: ruckig.Trajectory) -> bool:
    n = max(2, int(math.ceil(traj.duration / CHECK_STEP_S)) + 1)
    pts = np.array([traj.at_time(t)[0] for t in np.linspace(0.0, traj.duration, n)])
    return bool(np.all(space.violation(pts) <= _TOL_RAD))


def _pass_velocities(space: PlanningSpace, pts: np.ndarray, lim: _Limits) -> np.ndarray:
    v = np.zeros_like(pts)
    vmax, amax = np.asarray(lim.v), np.asarray(lim.a)
    for i in range(1, pts.shape[0] - 1):
        d_in, d_out = pts[i] - pts[i - 1], pts[i + 1] - pts[i]
        n_in, n_out = float(np.linalg.norm(d_in)), float(np.linalg.norm(d_out))
        if n_in <= _TOL_RAD or n_out <= _TOL_RAD:
            continue
        t_in, t_out = d_in / n_in, d_out / n_out
        blend = 0.5 * (1.0 + float(t_in @ t_out))
        direction = t_in + t_out
        norm = float(np.linalg.norm(direction))
        if blend <= 0.0 or norm <= _TOL_RAD:
            continue
        direction /= norm
        comp = np.abs(direction)
        speed_v = float(np.min(vmax[comp > 0] / comp[comp > 0]))
        speed_a = math.sqrt(float(np.min(amax)) * min(n_in, n_out))
        v[i] = blend * min(speed_v, speed_a) * direction
    return v


def plan_waypoints(space: PlanningSpace, path: WaypointPath, settings: PlannerSettings | None = None) -> TrajectoryResult:
    """Plan a jerk-limited trajectory through waypoints, sample it and check it.

    Parameters
    ----------
    space : PlanningSpace
    path : WaypointPath
        Every waypoint must be admissible (checked; :class:`InputError` names the first that is not).
    settings : PlannerSettings, optional

    Returns
    -------
    TrajectoryResult
        ``checks.status`` is OK unless a limit is violated after sampling.
    """
    settings = settings or PlannerSettings()
    path.check_inside(space)
    pts = path.points
    lim = _limits(space, settings.speed_fraction)
    if settings.pass_through is PassThrough.BLEND:
        vel = _pass_velocities(space, pts, lim)
    else:
        vel = np.zeros_like(pts)
    halvings = np.zeros(pts.shape[0], dtype=int)
    segs: list[ruckig.Trajectory | None] = [None] * (pts.shape[0] - 1)
    notes: list[str] = []
    i = 0
    while i < len(segs):
        traj = _segment(lim, pts[i], vel[i], pts[i + 1], vel[i + 1])
        if _segment_inside(space, traj):
            segs[i] = traj
            i += 1
            continue
        # Leaves the workspace: slow down at the end of the segment, else at its start (backtrack).
        k = i + 1 if np.any(vel[i + 1]) else i
        if not np.any(vel[k]):
            raise PlanningError(f"rest-to-rest segment {i} leaves the workspace (non-convex limits?)")
        halvings[k] += 1
        vel[k] = 0.0 if halvings[k] > _MAX_HALVINGS else 0.5 * vel[k]
        i = k - 1 if k == i else i
        i = max(i, 0)
    reduced = int(np.sum(halvings > 0))
    if reduced:
        notes.append(f"pass-through speed reduced at {reduced} waypoint(s) to stay inside the workspace")
    sampled = sample_segments(space, [s for s in segs if s is not None], settings.rate_hz)
    return TrajectoryResult(
        trajectory=sampled,
        checks=check_trajectory(sampled, settings.check_tensions),
        waypoints=pts,
        pass_velocities=vel,
        notes=tuple(notes),
    )


def plan_point_to_point(
    space: PlanningSpace, start: Any, target: Any, settings: PlannerSettings | None = None
) -> TrajectoryResult:
    """Rest-to-rest, phase-synchronised (straight-line) move between two bending vectors [rad], each (2,)."""
    return plan_waypoints(space, WaypointPath(np.stack([np.asarray(start, float), np.asarray(target, float)])), settings)


def sample_segments(space: PlanningSpace, segments: list[ruckig.Trajectory], rate_hz: float) -> SampledTrajectory:
    """Sample consecutive Ruckig trajectories on one uniform grid ``k / rate_hz``.

    The grid runs to the first instant at or after the end; the last sample is the final state.
    """
    durations = np.array([s.duration for s in segments])
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    total = float(starts[-1])
    n = int(math.ceil(total * rate_hz - 1e-9)) + 1
    t = np.arange(n) / rate_hz
    idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(segments) - 1)
    p = np.empty((n, PLANNING_DOFS))
    v = np.empty_like(p)
    a = np.empty_like(p)
    for k in range(n):
        seg = segments[idx[k]]
        pk, vk, ak = seg.at_time(min(t[k] - starts[idx[k]], seg.duration))
        p[k], v[k], a[k] = pk, vk, ak
    return SampledTrajectory(space=space, time_s=t, position=p, velocity=v, acceleration=a, rate_hz=float(rate_hz))
