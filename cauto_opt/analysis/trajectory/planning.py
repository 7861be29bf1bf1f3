"""Jerk-limited trajectories with Ruckig in the bending-vector space (problem vs method).

Problems (*what*): :class:`WaypointPath` (two points = point to point), built from configurations
with :meth:`WaypointPath.from_configurations_deg` or by :func:`experiment_path` (paper section 3.2:
centre -> workspace border -> once around the border -> centre, four times). Method (*how*):
:class:`PlannerSettings` and :func:`plan_waypoints`; online streaming in
:mod:`cauto_opt.analysis.trajectory.streaming`.

Method: geometric path + time scaling. The waypoints are joined by a C^2 piecewise quintic
Bezier path ``u(s)`` in the bending-vector space (:mod:`~cauto_opt.analysis.trajectory.geometry`:
through every waypoint, with the tangent and curvature of the circle through each pass-through
waypoint and its neighbours; straight chords between stops), and each stretch between stops is
timed by one rest-to-rest, one-DoF Ruckig profile of ``s`` whose speed, acceleration and jerk
limits imply every servo limit, curvature (centripetal) terms included
(:mod:`~cauto_opt.analysis.trajectory.timescale`). Servo velocity and acceleration are then
continuous along the whole path and the jerk changes sign only a few times per stretch, instead
of the bang-bang chatter of a chain of short time-optimal point-to-point segments.

The community Ruckig wheel has two gaps, handled here:

* **Intermediate waypoints** would call a cloud API: each Ruckig call plans one DoF (``s``)
  from rest to rest, with no intermediate waypoint.
* **Position limits** are not enforced: the path is kept inside the (convex) admissible set by the
  convex-hull property of its Bezier pieces (checked on the control points; pass-through
  derivatives are halved, then the waypoint becomes a stop, where a piece would leave it). A
  straight chord between admissible waypoints is admissible, so every waypoint path inside the
  workspace is plannable. Rest-to-rest point to point is the straight, time-optimal Ruckig move.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import ruckig

from cauto_opt.analysis.trajectory.checks import check_trajectory
from cauto_opt.analysis.trajectory.geometry import NodeMotion, PlanningError, build_path
from cauto_opt.analysis.trajectory.reach import WAYPOINT_TOL_DEG, node_reach, waypoint_reach
from cauto_opt.analysis.trajectory.results import SampledTrajectory, TrajectoryResult
from cauto_opt.analysis.trajectory.space import DEFAULT_TOL_RAD, PLANNING_DOFS, PlanningSpace
from cauto_opt.analysis.trajectory.timescale import node_velocities, sample_path, time_scale, with_dwells
from cauto_opt.errors import InputError
from cauto_opt.model.bound import bending_angle_and_direction
from cauto_opt.model.kinematics import bending_coordinates_from_configuration
from cauto_opt.progress import NO_PHASES, Phases

__all__ = [
    "DEFAULT_RATE_HZ",
    "PassThrough",
    "PlannerSettings",
    "PlanningError",
    "WaypointMiss",
    "WaypointPath",
    "experiment_path",
    "inscribed_radius",
    "plan_point_to_point",
    "plan_waypoints",
    "sample_segments",
    "with_exact_commands",
]

#: Default control / sampling rate [Hz].
DEFAULT_RATE_HZ = 100.0
#: Allowed sampling rates [Hz].
RATE_RANGE_HZ = (1.0, 10000.0)
#: Smallest fraction of the servo limits a plan may use (below it a plan lasts too long to sample).
SPEED_FRACTION_MIN = 1e-3
#: Paper's experiment: repetitions and default border resolution.
EXPERIMENT_REPETITIONS = 4
EXPERIMENT_BORDER_POINTS = 36
#: The border waypoints sit this fraction inside the border of the (statically achievable) planning
#: space, so that the control points of the smooth path through them (about 2e-4 rad outside the
#: waypoint loop) stay admissible (checked by the convex-hull test, not assumed). For the preset at
#: 0.8 kg the border is the bending limit except near the tendon directions, where the shortest
#: tendon binds (14.63 deg at phi = 0).
EXPERIMENT_BORDER_FRACTION = 0.98
#: Directions sampled for the inscribed circle of the planning space.
_INSCRIBED_DIRECTIONS = 3600
#: Waypoints beyond the border by more than this are refused: the inverse statics' tolerance.
_TOL_RAD = DEFAULT_TOL_RAD
#: Range of the waypoint tolerance [deg]: above the refinement's resolution, below a coarse miss.
_MIN_WAYPOINT_TOL_DEG, _MAX_WAYPOINT_TOL_DEG = 1e-4, 5.0
#: Longest rest at a stop [s].
MAX_DWELL_S = 600.0
#: Rounds of lowering the speed at missed pass-through waypoints before they become stops.
MAX_SLOW_ROUNDS = 6
#: A missed waypoint's speed is lowered for a cut of this fraction of the tolerance (cut ~ v^2).
SLOW_TARGET_FRACTION = 0.8


class PassThrough(enum.Enum):
    """How interior waypoints are traversed."""

    STOP = "stop"  # rest at every waypoint (straight lines)
    BLEND = "blend"  # pass through with a planned velocity (no stop)


class WaypointMiss(enum.Enum):
    """What a shaped plan does where its command would pass a waypoint farther than the tolerance.

    Stops are always reached: a shaped plan rests at each for the shaper's span
    (:mod:`~cauto_opt.analysis.trajectory.reach`). At a pass-through waypoint the shaper cuts the
    curve by about ``kappa v^2 sigma^2 / 2``; the waypoint is then reached by

    * ``SLOW``: a lower path speed there, until the cut is within the tolerance (the waypoint
      stays a pass-through, the motion smooth); one still missed after :data:`MAX_SLOW_ROUNDS`
      becomes a stop;
    * ``STOP``: a stop there, with the rest for the shaper's span;
    * ``AUTO`` (default): whichever of the two plans is shorter (a sharp corner is quicker to stop
      at; a gently curved path, such as the experiment's loop, quicker to slow down on);
    * ``REFUSE``: nothing; :class:`PlanningError` names the first waypoint missed and the angle
      reached (the plan's timing is kept, or there is no plan).

    The notes say which waypoints were missed, by how much, and what was done.
    """

    AUTO = "auto"
    SLOW = "slow"
    STOP = "stop"
    REFUSE = "refuse"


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
        Run the statics checks after sampling: tension feasibility and the closed loop of the
        commanded servo angles through the forward statics.
    waypoint_miss : WaypointMiss
        What a shaped plan does where it would miss a pass-through waypoint.
    waypoint_tol_deg : float
        Largest distance of the command from a waypoint that counts as reaching it [deg].
    dwell_s : float
        Rest at every interior stop after the (shaped) command has reached it [s] (a shaped plan
        rests the shaper's span on top of this; an unshaped plan with 0 does not rest).
    """

    rate_hz: float = DEFAULT_RATE_HZ
    pass_through: PassThrough = PassThrough.BLEND
    speed_fraction: float = 1.0
    check_tensions: bool = True
    waypoint_miss: WaypointMiss = WaypointMiss.AUTO
    waypoint_tol_deg: float = WAYPOINT_TOL_DEG
    dwell_s: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = RATE_RANGE_HZ
        if not (isinstance(self.rate_hz, (int, float)) and math.isfinite(self.rate_hz) and lo <= self.rate_hz <= hi):
            raise InputError("rate_hz", self.rate_hz, f"a rate in [{lo:g}, {hi:g}] Hz")
        if not isinstance(self.pass_through, PassThrough):
            raise InputError("pass_through", self.pass_through, f"one of {[p.value for p in PassThrough]}")
        f = self.speed_fraction
        if not (isinstance(f, (int, float)) and math.isfinite(f) and SPEED_FRACTION_MIN <= f <= 1.0):
            raise InputError("speed_fraction", f, f"a fraction in [{SPEED_FRACTION_MIN:g}, 1] of the servo limits "
                             "(a smaller one makes a plan too long to sample)")
        if not isinstance(self.waypoint_miss, WaypointMiss):
            raise InputError("waypoint_miss", self.waypoint_miss, f"one of {[w.value for w in WaypointMiss]}")
        tol = self.waypoint_tol_deg
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and _MIN_WAYPOINT_TOL_DEG <= tol <= _MAX_WAYPOINT_TOL_DEG):
            raise InputError("waypoint_tol_deg", tol, f"a distance in [{_MIN_WAYPOINT_TOL_DEG:g}, {_MAX_WAYPOINT_TOL_DEG:g}] deg")
        d = self.dwell_s
        if not (isinstance(d, (int, float)) and math.isfinite(d) and 0.0 <= d <= MAX_DWELL_S):
            raise InputError("dwell_s", d, f"a rest in [0, {MAX_DWELL_S:g}] s")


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
        zeros = np.zeros_like(th)
        return cls(bending_coordinates_from_configuration(np.stack([th, ph, zeros, zeros], axis=-1))[..., 0:2])

    def check_inside(self, space: PlanningSpace) -> None:
        """Raise :class:`InputError` naming the first waypoint outside the workspace."""
        viol = space.violation(self.points)
        bad = np.nonzero(viol > _TOL_RAD)[0]
        if bad.size:
            i = int(bad[0])
            th, ph = (math.degrees(float(x)) for x in bending_angle_and_direction(self.points[i]))
            lim = math.degrees(float(space.radial_limit(math.radians(ph))))
            raise InputError(
                f"waypoint[{i}]",
                f"theta={th:.4g} deg, phi={ph:.4g} deg",
                f"theta <= {lim:.4g} deg in that direction (workspace border: bending and tendon-length limits)",
            )


def inscribed_radius(space: PlanningSpace) -> float:
    """Radius of the largest circle about the straight pose inside the planning space [rad]
    (smallest radial limit over :data:`_INSCRIBED_DIRECTIONS` directions)."""
    phi = np.linspace(0.0, 2.0 * np.pi, _INSCRIBED_DIRECTIONS, endpoint=False)
    return float(np.min(space.radial_limit(phi)))


def experiment_path(
    space: PlanningSpace,
    repetitions: int = EXPERIMENT_REPETITIONS,
    border_points: int = EXPERIMENT_BORDER_POINTS,
    border_fraction: float = EXPERIMENT_BORDER_FRACTION,
    phi_start_rad: float = 0.0,
) -> WaypointPath:
    """The paper's experiment: centre -> border -> once around the border -> centre, repeated.

    The loop is the circle of radius ``border_fraction`` times :func:`inscribed_radius`: the
    statically achievable border is not round under load (preset: 14.63 deg toward the tendons,
    15 deg between them), and a circle keeps the servo signals sinusoidal.

    Parameters
    ----------
    space : PlanningSpace
    repetitions : int
        Number of loops (paper: 4).
    border_points : int
        Waypoints per loop around the border (>= 3).
    border_fraction : float
        Waypoints at ``border_fraction`` times the inscribed radius, in (0, 1].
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
    rad = np.full_like(phi, border_fraction * inscribed_radius(space))
    zeros = np.zeros_like(phi)
    border = bending_coordinates_from_configuration(np.stack([rad, phi, zeros, zeros], axis=-1))[:, 0:2]
    centre = np.zeros((1, PLANNING_DOFS))
    loops = [np.concatenate([centre, border]) for _ in range(int(repetitions))]
    return WaypointPath(np.concatenate([*loops, centre]))


def plan_waypoints(
    space: PlanningSpace, path: WaypointPath, settings: PlannerSettings | None = None, shaper: Any = None,
    phases: Phases = NO_PHASES,
) -> TrajectoryResult:
    """Plan a jerk-limited trajectory through waypoints, sample it and check it.

    Parameters
    ----------
    space : PlanningSpace
    path : WaypointPath
        Every waypoint must be admissible (checked; :class:`InputError` names the first that is not).
    settings : PlannerSettings, optional
    shaper : Shaper, optional
        Input shaper (:mod:`~cauto_opt.analysis.trajectory.shaping`) convolved with the whole plan;
        the result lasts ``shaper.duration_s`` longer and is checked like any plan.
    phases : Phases, optional
        Times (and shows) the steps: ``planning`` (path, time scaling, shaping and the waypoint
        reach), ``statics`` (the exact inverse statics at every sample), ``checks`` (limits and the
        closed loop).

    Returns
    -------
    TrajectoryResult
        ``checks.status`` is OK unless a limit is violated after sampling.
    """
    settings = settings or PlannerSettings()
    path.check_inside(space)
    pts = path.points
    shaped = shaper is not None and not shaper.is_identity
    # a shaped plan rests at every interior stop for the shaper's span: its command reaches the stop
    dwell = settings.dwell_s + (shaper.duration_s if shaped else 0.0)
    mode = settings.waypoint_miss
    if not shaped:
        mode = WaypointMiss.SLOW  # nothing is cut: one round, whatever the setting
    choice = ""
    with phases.phase("planning", "planning the path"):
        if mode is WaypointMiss.AUTO:
            slow = _reaching_plan(space, pts, settings, shaper, dwell, WaypointMiss.SLOW)
            plan = slow
            if slow.first_miss:  # the faster of lowering the speed and stopping at the missed waypoints
                stop = _reaching_plan(space, pts, settings, shaper, dwell, WaypointMiss.STOP)
                plan = stop if stop.duration_s < slow.duration_s else slow
                choice = (f" (the shorter plan: {plan.duration_s:.4g} s; slowing down there "
                          f"{slow.duration_s:.4g} s, stopping there {stop.duration_s:.4g} s)")  # fmt: skip
        else:
            plan = _reaching_plan(space, pts, settings, shaper, dwell, mode)
    geom, runs, sampled, reach, first_miss, stops = (
        plan.geom, plan.runs, plan.sampled, plan.reach, plan.first_miss, plan.stops
    )
    notes: list[str] = []
    if geom.halved:
        notes.append(f"pass-through derivatives reduced at {geom.halved} waypoint(s) to stay inside the workspace")
    if shaped:
        notes.append(
            f"shaped: {shaper.kind.upper()} at {shaper.frequency_Hz:.4g} Hz, damping {shaper.damping_ratio:.3g}: "
            f"+{shaper.duration_s:.4g} s"
        )
        rests = sum(1 for k in range(1, geom.node_points.shape[0] - 1) if geom.node_motion[k] is NodeMotion.STOP)
        if rests:
            notes.append(f"rests at least {dwell:.4g} s at each of {rests} interior stop(s) so that the shaped command "
                         "reaches them (the shaper's span" + (f" + a {settings.dwell_s:.4g} s hold)" if settings.dwell_s else ")"))  # fmt: skip
        if first_miss:
            slowed = sorted(set(first_miss) - stops)
            worst = math.degrees(max(first_miss.values()))
            what = []
            if slowed:
                what.append(f"path speed lowered at {_waypoint_list(geom, slowed)}")
            if stops:
                what.append(f"stopped at {_waypoint_list(geom, sorted(stops))}")
            notes.append(f"the shaped command would pass {len(first_miss)} waypoint(s) up to {worst:.3g} deg away "
                         f"(tolerance {settings.waypoint_tol_deg:g} deg): " + "; ".join(what) + choice)  # fmt: skip
    elif settings.dwell_s:
        notes.append(f"rests at least {settings.dwell_s:.4g} s at each interior stop")
    with phases.phase("statics", "inverse statics at every sample"):
        sampled, failed = with_exact_commands(sampled)
    if failed:
        notes.append(f"inverse statics failed at {failed} sample(s): commands undefined there")
    with phases.phase("checks", "limit and closed-loop checks"):
        checks = check_trajectory(sampled, settings.check_tensions)
    return TrajectoryResult(
        trajectory=sampled,
        checks=checks,
        waypoints=pts,
        pass_velocities=node_velocities(geom, runs)[geom.node_index],
        notes=tuple(notes),
        shaper=shaper,
        unshaped_duration_s=float(runs[-1].t_start + runs[-1].duration) if runs else 0.0,
        reach=waypoint_reach(geom, pts, reach),
        waypoint_tol_deg=float(settings.waypoint_tol_deg),
    )


#: Re-planning rounds at most (slowing and stopping at missed waypoints).
_MAX_ROUNDS = 4 * MAX_SLOW_ROUNDS


@dataclass(frozen=True, eq=False)
class _ReachingPlan:
    """A sampled plan whose command reaches its waypoints, and what it took."""

    geom: Any
    runs: list[Any]
    sampled: SampledTrajectory
    reach: tuple[np.ndarray, np.ndarray, np.ndarray]
    first_miss: dict[int, float]  # node -> distance when first missed [rad]
    stops: frozenset[int]  # nodes made stops

    @property
    def duration_s(self) -> float:
        return self.sampled.duration_s


def _reaching_plan(space: PlanningSpace, pts: np.ndarray, settings: PlannerSettings, shaper: Any, dwell: float,
                   mode: WaypointMiss) -> _ReachingPlan:  # fmt: skip
    """Plan, sample and measure the closest approach to every waypoint; where the shaped command
    misses a pass-through waypoint, lower the speed there (``SLOW``; a stop after
    :data:`MAX_SLOW_ROUNDS`), make it a stop (``STOP``) or raise (``REFUSE``), and plan again."""
    shaped = shaper is not None and not shaper.is_identity
    blend = settings.pass_through is PassThrough.BLEND
    tol = math.radians(settings.waypoint_tol_deg)
    stops: set[int] = set()
    geom = build_path(space, pts, blend)
    caps = np.full(geom.n_pieces, math.inf)  # largest |du/dt| on each piece [rad/s]
    rounds: dict[int, int] = {}
    first_miss: dict[int, float] = {}
    for round_no in range(_MAX_ROUNDS + 1):
        u_s_max = np.hypot(*geom.derivative_bounds(np.eye(PLANNING_DOFS))[0].T) if geom.n_pieces else np.zeros(0)
        runs = with_dwells(time_scale(space, geom, settings.speed_fraction, caps / np.maximum(u_s_max, 1e-300)),
                           geom, dwell, settings.rate_hz)  # fmt: skip
        sampled = sample_path(space, geom, runs, settings.rate_hz, shaper)
        reach = node_reach(geom, runs, shaper, sampled)
        missed = [int(k) for k in np.flatnonzero(reach[2] > tol)]
        if not missed or not shaped:
            return _ReachingPlan(geom, runs, sampled, reach, first_miss, frozenset(stops))
        for k in missed:
            first_miss.setdefault(k, float(reach[2][k]))
        if mode is WaypointMiss.REFUSE or any(geom.node_motion[k] is NodeMotion.STOP for k in missed):
            raise _missed_error(geom, pts, reach, missed, shaper, settings, refused=mode is WaypointMiss.REFUSE)
        if round_no == _MAX_ROUNDS:
            break
        speed = np.hypot(*node_velocities(geom, runs).T)
        new_stops = set()
        for k in missed:
            rounds[k] = rounds.get(k, 0) + 1
            if mode is WaypointMiss.STOP or rounds[k] > MAX_SLOW_ROUNDS or not speed[k] > 0.0:
                new_stops.add(k)
                continue
            # the cut grows as the square of the speed there
            v = float(speed[k]) * math.sqrt(SLOW_TARGET_FRACTION * tol / float(reach[2][k]))
            caps[k - 1] = min(caps[k - 1], v)
            caps[k] = min(caps[k], v)
        if new_stops:
            stops |= new_stops
            geom = build_path(space, pts, blend, frozenset(stops))
    raise _missed_error(geom, pts, reach, missed, shaper, settings, refused=False)


def _waypoint_list(geom: Any, nodes: list[int], most: int = 8) -> str:
    """``waypoint(s) 3, 5, 7`` (input rows of the nodes; the first ``most``)."""
    rows = [int(np.flatnonzero(geom.node_index == k)[0]) for k in nodes]
    more = f" and {len(rows) - most} more" if len(rows) > most else ""
    return f"waypoint{'s' if len(rows) > 1 else ''} " + ", ".join(str(r) for r in rows[:most]) + more


def _missed_error(geom: Any, pts: np.ndarray, reach: Any, missed: list[int], shaper: Any, settings: PlannerSettings,
                  refused: bool) -> PlanningError:  # fmt: skip
    """The error naming the first missed waypoint: requested and reached angle, and the ways out."""
    k = missed[0]
    row = int(np.flatnonzero(geom.node_index == k)[0])
    (th, ph), (rth, rph) = (
        tuple(math.degrees(float(x)) for x in bending_angle_and_direction(u)) for u in (pts[row], reach[1][k])
    )
    msg = (f"waypoint[{row}] (theta={th:.4g} deg, phi={ph:.4g} deg): the {shaper.kind.upper()}-shaped command comes "
           f"closest at theta={rth:.4g} deg, phi={rph:.4g} deg, {math.degrees(float(reach[2][k])):.3g} deg away "
           f"(tolerance {settings.waypoint_tol_deg:g} deg; {len(missed)} waypoint(s) missed)")  # fmt: skip
    if refused:
        return PlanningError(msg + "; refused (waypoint miss: refuse): plan slower (speed fraction), stop at the "
                             "waypoints, or let the planner slow down or stop there (waypoint miss: auto)")  # fmt: skip
    return PlanningError(msg + ": not reached after lowering the speed and stopping there")


def with_exact_commands(tr: SampledTrajectory) -> tuple[SampledTrajectory, int]:
    """The trajectory with its commanded servo angles from the exact inverse statics at every sample.

    Returns
    -------
    (SampledTrajectory, int)
        Commands NaN where the IK fails, and the number of such samples.
    """
    exact = tr.space.commands.exact(tr.position)
    ang = np.where(exact.ok[:, None], exact.servo_angles_rad, np.nan)
    return dataclasses.replace(tr, commanded_servo_angles_rad=ang), int(np.sum(~exact.ok))


def plan_point_to_point(
    space: PlanningSpace, start: Any, target: Any, settings: PlannerSettings | None = None, shaper: Any = None
) -> TrajectoryResult:
    """Rest-to-rest, phase-synchronised (straight-line) move between two bending vectors [rad], each (2,)."""
    path = WaypointPath(np.stack([np.asarray(start, float), np.asarray(target, float)]))
    return plan_waypoints(space, path, settings, shaper)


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
