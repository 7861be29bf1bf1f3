"""Time scaling ``s(t)`` of a geometric path with one-dimensional Ruckig profiles.

A *run* is a stretch of the path between two stop waypoints
(:meth:`~cauto_opt.analysis.trajectory.geometry.BezierPath.runs`); it starts and ends at rest.
A run is cut into *sections* of consecutive pieces whose path-speed limits differ by at most
:data:`SECTION_SPEED_RATIO` (a run on a circle or a gently curved path is one section). Each
section is traversed by one jerk-limited Ruckig profile of the path parameter ``s`` (one DoF, no
intermediate waypoints, so the community wheel suffices) between boundary speeds chosen by a
forward and a backward reachability pass (closed-form shortest distance of a jerk-limited speed
change), at zero path acceleration: accelerate, cruise, decelerate. The jerk of ``s`` switches
sign a handful of times per section instead of several times per waypoint. A profile whose
parameter would leave its section (where its limits are valid) has a boundary speed halved (then
zeroed); a rest-to-rest profile is monotone, so this always ends.

Path limits from the servo limits
---------------------------------
With ``angle_i(t) = a0_i + S_i u(s(t))``, by the chain rule::

    angle'   = S u_s s'
    angle''  = S (u_ss s'^2 + u_s s'')
    angle''' = S (u_sss s'^3 + 3 u_ss s' s'' + u_s s''')

With ``d_k,i >= max |S_i d^k u / ds^k|`` over the section (rigorous hodograph bounds) and
``|s'| <= V``, ``|s''| <= A``, ``|s'''| <= J`` (what Ruckig guarantees), every servo limit holds if,
for every servo i::

    d_1 V <= v,    d_2 V^2 + d_1 A <= a,    d_3 V^3 + 3 d_2 V A + d_1 J <= j.

:func:`path_limits` picks ``V`` (at most the velocity limit, and small enough that the centripetal
term ``d_2 V^2`` takes at most :data:`CENTRIPETAL_SHARE` of the acceleration budget and each of the
two curvature terms of the jerk at most :data:`JERK_TERM_SHARE` of the jerk budget), then the
largest ``A`` and ``J`` left. On a straight chord ``d_2 = d_3 = 0``: the profile is exactly the
time-optimal straight-line Ruckig move (per-axis limits of a phase-synchronised plan).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import ruckig

from cauto_opt.analysis.trajectory.geometry import BezierPath, NodeMotion, PlanningError
from cauto_opt.analysis.trajectory.results import SampledTrajectory
from cauto_opt.analysis.trajectory.space import PLANNING_DOFS, PlanningSpace

__all__ = [
    "CENTRIPETAL_SHARE", "JERK_TERM_SHARE", "PathLimits", "TimedRun", "evaluate_path", "node_times", "path_limits",
    "sample_path", "time_scale", "with_dwells",
]

#: Largest share of a servo's acceleration limit used by the curvature term at full path speed.
CENTRIPETAL_SHARE = 0.5
#: Largest share of a servo's jerk limit used by each curvature term (u_sss s'^3, 3 u_ss s' s'').
JERK_TERM_SHARE = 1.0 / 3.0
_OK_RESULTS = (ruckig.Result.Working, ruckig.Result.Finished)
#: Consecutive pieces whose path-speed limits differ by at most this ratio share one section (one
#: profile, limits of the slowest); a larger spread starts a new section (one more speed change).
SECTION_SPEED_RATIO = 2.0
#: Boundary speeds are planned for this fraction of a section's length (float safety).
_MARGIN = 1.0 - 1e-9
#: A boundary speed halved below this fraction of the section's speed limit becomes zero.
_MIN_SPEED_FRACTION = 1e-3
#: Tolerance on the path parameter staying within its section [rad].
_S_TOL = 1e-12
#: Bisection steps to locate a waypoint's time on a run (monotone s(t)); 2^-60 of the duration.
_BISECTION_STEPS = 60


@dataclass(frozen=True)
class PathLimits:
    """Limits of the path parameter ``s`` on one run.

    Attributes
    ----------
    velocity, acceleration, jerk : float
        ``|s'|`` [rad/s], ``|s''|`` [rad/s^2], ``|s'''|`` [rad/s^3] (``s`` in rad of u).
    """

    velocity: float
    acceleration: float
    jerk: float


def path_limits(bounds: np.ndarray, velocity: float, acceleration: float, jerk: float, max_speed: float = math.inf) -> PathLimits:
    """Path limits implying the servo limits (see the module docstring).

    Parameters
    ----------
    bounds : ndarray, shape (3, n)
        ``d_k,i``: bounds of ``|d^k angle_i / ds^k|`` over the run, k = 1, 2, 3 [rad/rad^k].
    velocity, acceleration, jerk : float
        Servo limits [rad/s, rad/s^2, rad/s^3].
    max_speed : float
        Further cap on ``|s'|`` [rad/s] (the shaped plans' speed at pass-through waypoints); the
        acceleration and jerk left are computed for the capped speed.

    Returns
    -------
    PathLimits
    """
    # A servo with d1 = 0 keeps a constant angle on the run (then d2 = d3 = 0 too): no constraint.
    servos = [(float(d1), float(d2), float(d3)) for d1, d2, d3 in np.asarray(bounds, float).T if d1 > 0.0]
    if not servos:
        raise PlanningError("path run does not move any servo (zero length)")
    v = float(max_speed)
    for d1, d2, d3 in servos:
        v = min(v, velocity / d1)
        if d2 > 0.0:
            v = min(v, math.sqrt(CENTRIPETAL_SHARE * acceleration / d2))
        if d3 > 0.0:
            v = min(v, (JERK_TERM_SHARE * jerk / d3) ** (1.0 / 3.0))
    a = math.inf
    for d1, d2, _ in servos:
        a = min(a, (acceleration - d2 * v * v) / d1)
        if d2 > 0.0:
            a = min(a, JERK_TERM_SHARE * jerk / (3.0 * d2 * v))
    j = min((jerk - d3 * v**3 - 3.0 * d2 * v * a) / d1 for d1, d2, d3 in servos)
    return PathLimits(velocity=v, acceleration=a, jerk=j)


@dataclass(frozen=True, eq=False)
class TimedRun:
    """One section of a run of the path with its time scaling.

    Attributes
    ----------
    pieces : (int, int)
        Piece range ``[first, last)``.
    s_start : float
        Path parameter at the section's first node [rad].
    length : float
        Parameter length of the section [rad].
    t_start : float
        Start time [s].
    limits : PathLimits
    profile : ruckig.Trajectory
        One-DoF profile of ``s - s_start`` from 0 to ``length``, at zero path acceleration at
        both ends (at rest at the ends of the run).
    """

    pieces: tuple[int, int]
    s_start: float
    length: float
    t_start: float
    limits: PathLimits
    profile: ruckig.Trajectory

    @property
    def duration(self) -> float:
        """Duration of the section [s]."""
        return float(self.profile.duration)

    def state(self, tau: float) -> tuple[float, float, float]:
        """``(s - s_start, s', s'')`` at local time ``tau`` (clamped to the section) [rad, rad/s, rad/s^2]."""
        p, v, a = self.profile.at_time(min(max(tau, 0.0), self.duration))
        return min(max(p[0], 0.0), self.length), v[0], a[0]

    def time_at(self, s_local: float) -> float:
        """Local time at which ``s - s_start`` first reaches ``s_local`` (bisection; s is monotone) [s]."""
        lo, hi = 0.0, self.duration
        for _ in range(_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            if self.state(mid)[0] < s_local:
                lo = mid
            else:
                hi = mid
        return hi


def _profile(length: float, lim: PathLimits, v0: float = 0.0, v1: float = 0.0) -> ruckig.Trajectory | None:
    """One-DoF Ruckig profile of ``s`` from (0, v0, 0) to (length, v1, 0); None if it fails or leaves [0, length]."""
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [length], [v1], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [lim.velocity], [lim.acceleration], [lim.jerk]
    traj = ruckig.Trajectory(1)
    res = ruckig.Ruckig(1).calculate(inp, traj)
    if res not in _OK_RESULTS:
        return None
    ext = traj.position_extrema[0]
    if ext.min < -_S_TOL or ext.max > length + _S_TOL:
        return None  # the parameter would leave the section, where its limits are not valid
    return traj


def _speed_change_distance(v0: float, v1: float, lim: PathLimits) -> float:
    """Shortest distance to change the path speed from v0 to v1 at zero acceleration at both ends
    (jerk-limited, acceleration-limited profile; Biagiotti & Melchiorri 2008, Sec. 3.4) [rad]."""
    dv = abs(v1 - v0)
    if dv * lim.jerk >= lim.acceleration**2:
        t = dv / lim.acceleration + lim.acceleration / lim.jerk
    else:
        t = 2.0 * math.sqrt(dv / lim.jerk)
    return 0.5 * (v0 + v1) * t


def _reachable_speed(v0: float, cap: float, length: float, lim: PathLimits) -> float:
    """Largest speed in [0, cap] reachable from (or, by symmetry, able to reach) v0 over ``length``."""
    if _speed_change_distance(v0, cap, lim) <= length:
        return cap
    lo, hi = (v0, cap) if cap > v0 else (0.0, cap)
    if cap <= v0:
        return cap
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if _speed_change_distance(v0, mid, lim) <= length:
            lo = mid
        else:
            hi = mid
    return lo


def _sections(piece_limits: list[PathLimits], first: int) -> list[tuple[int, int]]:
    """Group consecutive pieces whose speed limits differ by at most :data:`SECTION_SPEED_RATIO`."""
    out: list[tuple[int, int]] = []
    start, lo, hi = 0, math.inf, 0.0
    for i, lim in enumerate(piece_limits):
        lo2, hi2 = min(lo, lim.velocity), max(hi, lim.velocity)
        if i > start and hi2 > SECTION_SPEED_RATIO * lo2:
            out.append((first + start, first + i))
            start, lo2, hi2 = i, lim.velocity, lim.velocity
        lo, hi = lo2, hi2
    out.append((first + start, first + len(piece_limits)))
    return out


def time_scale(space: PlanningSpace, path: BezierPath, fraction: float, speed_caps: Any = None) -> list[TimedRun]:
    """Time scaling of every run (see the module docstring), at ``fraction`` of the servo limits.

    Parameters
    ----------
    space : PlanningSpace
    path : BezierPath
    fraction : float
        Fraction in (0, 1] of the servo velocity, acceleration and jerk limits.
    speed_caps : array_like, shape (m,), optional
        Largest path-parameter speed ``|s'|`` on each piece [rad/s] (default: none beyond the
        servo limits).

    Returns
    -------
    list of TimedRun
        Sections, consecutive in time.
    """
    d = space.design
    fraction = fraction * space.limit_fraction  # KINEMATIC_MARGIN below the servo limits
    servo = (fraction * d.servo_max_velocity_rad_s, fraction * d.servo_max_acceleration_rad_s2,
             fraction * d.servo_max_jerk_rad_s3)
    bounds = path.derivative_bounds(space.servo_matrix)  # (3, m, n)
    caps = np.full(path.n_pieces, math.inf) if speed_caps is None else np.asarray(speed_caps, float)
    if caps.shape != (path.n_pieces,) or not np.all(caps > 0.0):
        raise PlanningError(f"speed caps of shape {caps.shape}: one positive cap per piece ({path.n_pieces})")
    starts = path.starts
    out: list[TimedRun] = []
    t = 0.0
    for first, last in path.runs():
        secs = _sections([path_limits(bounds[:, p, :], *servo, caps[p]) for p in range(first, last)], first)
        lims = [path_limits(np.max(bounds[:, a:b, :], axis=1), *servo, float(np.min(caps[a:b]))) for a, b in secs]
        lengths = [float(starts[b] - starts[a]) for a, b in secs]
        # boundary speeds: forward and backward reachability passes, rest at both ends of the run
        w = [0.0] + [min(lims[i].velocity, lims[i + 1].velocity) for i in range(len(secs) - 1)] + [0.0]
        for i in range(len(secs)):
            w[i + 1] = min(w[i + 1], _reachable_speed(w[i], w[i + 1], _MARGIN * lengths[i], lims[i]))
        for i in reversed(range(len(secs))):
            w[i] = min(w[i], _reachable_speed(w[i + 1], w[i], _MARGIN * lengths[i], lims[i]))
        profiles: list[ruckig.Trajectory | None] = [None] * len(secs)
        i = 0
        while i < len(secs):
            prof = _profile(lengths[i], lims[i], w[i], w[i + 1])
            if prof is not None:
                profiles[i] = prof
                i += 1
                continue
            if w[i + 1] > 0.0:  # slow down at the end of the section, else at its start (backtrack)
                w[i + 1] = 0.0 if w[i + 1] < _MIN_SPEED_FRACTION * lims[i].velocity else 0.5 * w[i + 1]
            elif w[i] > 0.0:
                w[i] = 0.0 if w[i] < _MIN_SPEED_FRACTION * lims[i].velocity else 0.5 * w[i]
                i -= 1
            else:
                raise PlanningError(f"Ruckig failed on a rest-to-rest section of length {lengths[i]:.6g} rad with {lims[i]}")
        for (a, b), lim, length, prof in zip(secs, lims, lengths, profiles, strict=True):
            run = TimedRun((a, b), float(starts[a]), length, t, lim, prof)
            out.append(run)
            t += run.duration
    return out


def with_dwells(runs: list[TimedRun], path: BezierPath, dwell_s: float, rate_hz: float) -> list[TimedRun]:
    """The sections with a rest of at least ``dwell_s`` at every interior stop waypoint [s].

    Each rest is rounded up so that it ends on the sample grid ``k / rate_hz``. The motion arrives
    at the stop at rest and leaves it when the rest ends; a shaper whose impulses span at most the
    rest then has every impulse's copy of the plan at the stop at the rest's end, so the shaped
    command is *exactly* the waypoint there, and that instant is a sample.
    """
    if not dwell_s > 0.0 or not runs:
        return list(runs)
    if not (math.isfinite(dwell_s) and math.isfinite(rate_hz) and rate_hz > 0.0):
        raise PlanningError(f"dwell {dwell_s!r} s at rate {rate_hz!r} Hz: finite, positive values needed")
    run_ends = {b for _, b in path.runs()}
    out: list[TimedRun] = []
    t = runs[0].t_start
    for i, run in enumerate(runs):
        out.append(dataclasses.replace(run, t_start=t))
        t += run.duration  # as time_scale accumulates them
        if run.pieces[1] in run_ends and i + 1 < len(runs):
            k = math.ceil((t + dwell_s) * rate_hz)
            while k / rate_hz < t + dwell_s:
                k += 1
            t = k / rate_hz  # the grid's own value of that instant
    return out


def node_times(path: BezierPath, runs: list[TimedRun]) -> tuple[np.ndarray, np.ndarray]:
    """Times at which the plan arrives at and leaves each node [s], two arrays of shape (m + 1,)
    (equal at pass-through waypoints; a stop's rest lies between them)."""
    n_nodes = path.node_points.shape[0]
    arrive, depart = np.zeros(n_nodes), np.zeros(n_nodes)
    starts = path.starts
    for run in runs:
        a, b = run.pieces
        depart[a] = run.t_start
        arrive[b] = depart[b] = run.t_start + run.duration
        for k in range(a + 1, b):
            arrive[k] = depart[k] = run.t_start + run.time_at(float(starts[k]) - run.s_start)
        if path.node_motion[a] is NodeMotion.PASS:
            arrive[a] = depart[a]
    return arrive, depart


def sample_path(
    space: PlanningSpace, path: BezierPath, runs: list[TimedRun], rate_hz: float, shaper: Any = None
) -> SampledTrajectory:
    """Sample ``u(s(t))`` and its time derivatives on the uniform grid ``k / rate_hz``.

    The grid runs to the first instant at or after the end; the last sample is the final state.
    With a :class:`~cauto_opt.analysis.trajectory.shaping.Shaper` the samples are its convolution
    of the plan (evaluated exactly at the shifted times), and the end is ``shaper.duration_s`` later.
    """
    if not runs:
        p = path.node_points[-1:].copy()
        z = np.zeros_like(p)
        return SampledTrajectory(space=space, time_s=np.zeros(1), position=p, velocity=z, acceleration=z.copy(),
                                 rate_hz=float(rate_hz))
    total = runs[-1].t_start + runs[-1].duration
    extra = 0.0 if shaper is None else shaper.duration_s
    n = int(math.ceil((total + extra) * rate_hz - 1e-9)) + 1
    t = np.arange(n) / rate_hz
    if shaper is None or shaper.is_identity:
        u, vel, acc = evaluate_path(path, runs, t)
    else:
        u, vel, acc = shaper.apply(lambda tt: evaluate_path(path, runs, tt), t)
    return SampledTrajectory(space=space, time_s=t, position=u, velocity=vel, acceleration=acc, rate_hz=float(rate_hz))


def evaluate_path(path: BezierPath, runs: list[TimedRun], t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``u``, ``du/dt``, ``d2u/dt2`` at times ``t`` [s], shape (N,) -> 3 x (N, 2) (at rest at the start
    before 0 and at the end after the last run)."""
    t = np.asarray(t, float)
    n = t.size
    t_starts = np.array([r.t_start for r in runs])
    ridx = np.clip(np.searchsorted(t_starts, t, side="right") - 1, 0, len(runs) - 1)
    s = np.empty(n)
    sd = np.empty(n)
    sdd = np.empty(n)
    piece = np.empty(n, dtype=int)
    starts = path.starts
    for k in range(n):
        run = runs[ridx[k]]
        sl, sd[k], sdd[k] = run.state(t[k] - run.t_start)
        s[k] = run.s_start + sl
        first, last = run.pieces
        piece[k] = min(max(int(np.searchsorted(starts, s[k], side="right")) - 1, first), last - 1)
    sigma = np.clip((s - starts[piece]) / path.lengths[piece], 0.0, 1.0)
    u, u_s, u_ss = path.evaluate(piece, sigma)
    vel = u_s * sd[:, None]
    acc = u_ss * (sd * sd)[:, None] + u_s * sdd[:, None]
    return u, vel, acc


def node_velocities(path: BezierPath, runs: list[TimedRun]) -> np.ndarray:
    """Velocity ``du/dt`` at every node [rad/s], shape (m + 1, 2) (exactly zero at stops)."""
    out = np.zeros((path.node_points.shape[0], PLANNING_DOFS))
    starts = path.starts
    for run in runs:
        first, last = run.pieces
        for k in range(first, last):
            if not np.any(path.node_tangent[k]):
                continue
            _, sd, _ = run.state(run.time_at(float(starts[k]) - run.s_start))
            out[k] = path.node_tangent[k] * sd
    return out
