"""Online streaming: one Ruckig update per control cycle toward a moving target (joystick).

Each cycle :meth:`StreamingPlanner.step` takes the latest target (e.g. from
:class:`~cauto_opt.analysis.trajectory.joystick.JoystickMapping`), and, when it changed, computes a
new Ruckig trajectory from the current commanded state (position, velocity, acceleration) to the
target at rest; then it advances one period along the current trajectory.

Position limits (not enforced by the community Ruckig) are kept by an invariant: *the commanded
state always lies on a trajectory whose every future command sample is admissible*. A candidate
trajectory is accepted only if its remaining command samples (the cycle grid) are inside the
admissible set, tested sample by sample, skipping samples that are closer to an already tested one
than its distance to the border allows to move. A rejected candidate leaves the previous,
already verified, trajectory in force, unless a target pulled 3 % toward the centre passes the
same test (the real target is retried every cycle). Targets outside the
workspace are projected radially onto its border. The commanded servo angles are those of the
inverse statics under the load, through the fitted map of
:class:`~cauto_opt.analysis.trajectory.commands.ServoCommandMap` (built and verified against the IK
once, at start-up). Everything in the cycle is plain Python floats (no numpy) to stay far below the
100 us budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import ruckig

from cauto_opt.analysis.trajectory.checks import check_trajectory
from cauto_opt.analysis.trajectory.planning import DEFAULT_RATE_HZ, RATE_RANGE_HZ
from cauto_opt.analysis.trajectory.results import SampledTrajectory, TrajectoryResult
from cauto_opt.analysis.trajectory.space import DEFAULT_TOL_RAD, PLANNING_DOFS, PlanningSpace
from cauto_opt.errors import InputError
from cauto_opt.model.servo import pulse_us_per_rad

__all__ = ["StreamingPlanner", "StreamingStats", "stream_targets"]

#: Radial projection lands this fraction inside the border (keeps targets strictly admissible).
_PROJECTION_FRACTION = 1.0 - 1e-9
#: Fallback re-target when the direct one would leave the workspace: this fraction of the target.
_RETARGET_SHRINK = 0.97
_OK_RESULTS = (ruckig.Result.Working, ruckig.Result.Finished)
#: Tolerance of the admissibility test of future samples [rad].
_TOL_RAD = DEFAULT_TOL_RAD  # the inverse statics' bending tolerance; Ruckig reaches its targets to ~1e-9 rad


@dataclass(frozen=True)
class StreamingStats:
    """Counters of a streaming run.

    Attributes
    ----------
    cycles : int
    replans : int
        Accepted re-targets.
    rejected : int
        Direct re-targets refused because a future sample would leave the workspace (or Ruckig
        failed); then a target 3 % closer to the centre was tried, else the previous verified
        trajectory was kept.
    projected : int
        Targets outside the workspace projected onto its border.
    """

    cycles: int
    replans: int
    rejected: int
    projected: int

    def summary(self) -> dict[str, int]:
        """The counters as a plain dict (JSON)."""
        return {"cycles": self.cycles, "replans": self.replans, "rejected": self.rejected, "projected": self.projected}

    def describe(self) -> str:
        """One line for people, e.g. ``1200 cycles, 35 re-targets accepted, 2 refused, 0 projected onto the border``."""
        return (f"{self.cycles} cycles, {self.replans} re-targets accepted, {self.rejected} refused "
                f"(would leave the workspace), {self.projected} targets projected onto the border")  # fmt: skip


class StreamingPlanner:
    """Jerk-limited online re-targeting in the bending-vector space.

    Parameters
    ----------
    space : PlanningSpace
    rate_hz : float
        Control rate [Hz].
    speed_fraction : float
        Fraction in (0, 1] of the servo limits.
    start : (float, float)
        Initial bending vector at rest [rad]; must be admissible.
    """

    def __init__(
        self,
        space: PlanningSpace,
        rate_hz: float = DEFAULT_RATE_HZ,
        speed_fraction: float = 1.0,
        start: tuple[float, float] = (0.0, 0.0),
        shaper: Any = None,
    ) -> None:
        lo, hi = RATE_RANGE_HZ
        if not (math.isfinite(rate_hz) and lo <= rate_hz <= hi):
            raise InputError("rate_hz", rate_hz, f"a rate in [{lo:g}, {hi:g}] Hz")
        if not (math.isfinite(speed_fraction) and 0.0 < speed_fraction <= 1.0):
            raise InputError("speed_fraction", speed_fraction, "a fraction in (0, 1] of the servo limits")
        self.space = space
        self.dt = 1.0 / rate_hz
        self.rate_hz = float(rate_hz)
        self._check = space.fast_checker(_TOL_RAD)
        if not self._check.inside(float(start[0]), float(start[1])):
            raise InputError("start", tuple(start), "an admissible bending vector (inside the workspace)")
        self._inp = ruckig.InputParameter(PLANNING_DOFS)
        self._inp.max_velocity = (speed_fraction * space.max_velocity).tolist()
        self._inp.max_acceleration = (speed_fraction * space.max_acceleration).tolist()
        self._inp.max_jerk = (speed_fraction * space.max_jerk).tolist()
        self._inp.target_velocity = [0.0, 0.0]
        self._inp.target_acceleration = [0.0, 0.0]
        # Phase synchronisation (a straight line) whenever the state allows it, e.g. from rest;
        # Ruckig falls back to time synchronisation otherwise.
        self._inp.synchronization = ruckig.Synchronization.Phase
        self._otg = ruckig.Ruckig(PLANNING_DOFS)
        self._traj = ruckig.Trajectory(PLANNING_DOFS)
        self._cand = ruckig.Trajectory(PLANNING_DOFS)
        self._has_traj = False
        self._t = 0.0
        self.position = [float(start[0]), float(start[1])]
        self.velocity = [0.0, 0.0]
        self.acceleration = [0.0, 0.0]
        self._target = (float(start[0]), float(start[1]))
        self._servo_map = space.commands.fast()
        # farthest the bending vector moves in one cycle at the velocity limits [rad] (a hair more)
        self._cycle_step = self.dt * math.hypot(*self._inp.max_velocity) * (1.0 + 1e-9) + 1e-15
        design = space.design
        self._pulse = (float(design.servo_pulse_min_us), float(pulse_us_per_rad(design)), float(design.servo_pulse_resolution_us))
        self._cycles = self._replans = self._rejected = self._projected = 0
        self.set_shaper(shaper)
        self._warm_up()

    def _warm_up(self) -> None:
        """Run the cycle's code paths once (a Ruckig calculation, sampling, the checks, the maps) on a
        scratch trajectory, so that the first real cycle does not pay for first-call set-up (measured
        several times the median cycle); the planner's state is left untouched."""
        inp = self._inp
        x, y = self._raw[0]
        inp.current_position, inp.current_velocity, inp.current_acceleration = [x, y], [0.0, 0.0], [0.0, 0.0]
        inp.target_position = [0.5 * x, 0.5 * y] if (x, y) != (0.0, 0.0) else [self._check.radial_limit(1.0, 0.0) * 0.5, 0.0]
        if self._otg.calculate(inp, self._cand) in _OK_RESULTS:
            self._future_inside(self._cand)
            self._cand.at_time(0.5 * self._cand.duration)
        self._check.margin(x, y)
        self.pulse_widths()

    def set_shaper(self, shaper: Any) -> None:
        """Shape the commanded state with a :class:`~cauto_opt.analysis.trajectory.shaping.Shaper`
        (None: no shaping): a short FIR of the Ruckig state over the last cycles, each impulse split
        between its two neighbouring cycles (positive weights summing to one, so the shaped state is a
        convex combination of verified states). Only at rest (before streaming or between moves)."""
        if getattr(self, "_hist", None) is not None and not self.finished:
            raise InputError("shaper", "set while moving", "a planner at rest")
        raw = (list(self._raw[0]), list(self._raw[1]), list(self._raw[2])) if hasattr(self, "_raw") else (
            list(self.position), list(self.velocity), list(self.acceleration))
        self._raw = raw
        self.shaper = shaper
        taps = [(0, 1.0)] if shaper is None or shaper.is_identity else shaper.fir_taps(self.dt)
        self._taps = [(k, float(w)) for k, w in taps]
        depth = self._taps[-1][0] + 1
        px, py = raw[0]
        self._hist = [(px, py, 0.0, 0.0, 0.0, 0.0)] * depth  # ring buffer of raw states (x, y, vx, vy, ax, ay)
        self._head = 0
        self._rest_cycles = depth  # cycles the raw state has been at rest (the FIR is settled at >= depth)
        self.position, self.velocity, self.acceleration = [px, py], [0.0, 0.0], [0.0, 0.0]

    @property
    def target(self) -> tuple[float, float]:
        """Target of the trajectory in force [rad]."""
        return self._target

    @property
    def finished(self) -> bool:
        """Whether the trajectory in force has ended (the state is at rest at :attr:`target`)."""
        raw_done = not self._has_traj or self._t >= self._traj.duration
        return raw_done and (len(self._taps) == 1 or self._rest_cycles >= len(self._hist))

    def stats(self) -> StreamingStats:
        """Counters since construction."""
        return StreamingStats(self._cycles, self._replans, self._rejected, self._projected)

    def _future_inside(self, traj: ruckig.Trajectory) -> bool:
        """Whether every future cycle sample of ``traj`` is admissible (module docstring).

        The samples are tested, skipping those that cannot be outside: a sample at distance ``m``
        from the border (:meth:`FastChecker.margin`) keeps the next ``floor(m / step)`` samples
        inside, ``step`` being the farthest the bending vector moves in one cycle at the velocity
        limits. A move through the interior is then proved with a few samples; one along the border
        needs them all. (The community Ruckig's ``position_extrema`` is not used: it can miss the
        extremum of a profile that starts moving, pantor/ruckig#215, e.g. x max 0.2382 reported for
        a trajectory reaching 0.2439 rad, tests/test_trajectory_stream.py.)"""
        check = self._check
        dt, dur = self.dt, traj.duration
        step = self._cycle_step
        k = 1
        while True:
            t = k * dt
            p = traj.at_time(t if t < dur else dur)[0]
            m = check.margin(p[0], p[1])
            if m < 0.0:
                return False
            if t >= dur:
                return True
            skip = int(m / step)  # samples k+1 .. k+skip are inside
            if (k + skip) * dt >= dur:
                return True  # so is every remaining one, the clamped end included
            k += skip + 1

    def _accept(self, target: tuple[float, float]) -> None:
        self._traj, self._cand = self._cand, self._traj
        self._has_traj = True
        self._t = 0.0
        self._target = target
        self._replans += 1

    def step(self, tx: float, ty: float) -> list[float]:
        """One control cycle toward target ``(tx, ty)`` [rad]; returns the new bending vector [rad].

        The velocity and acceleration of the returned state are in :attr:`velocity` and
        :attr:`acceleration`; servo angles in :meth:`servo_angles`.
        """
        self._cycles += 1
        if not (math.isfinite(tx) and math.isfinite(ty)):
            tx, ty = self._target
        if not self._check.inside(tx, ty):
            m = math.hypot(tx, ty)
            lim = self._check.radial_limit(tx / m, ty / m) * _PROJECTION_FRACTION
            tx, ty = lim * tx / m, lim * ty / m
            self._projected += 1
        if (tx, ty) != self._target:
            inp = self._inp
            inp.current_position, inp.current_velocity, inp.current_acceleration = self._raw
            inp.target_position = [tx, ty]
            res = self._otg.calculate(inp, self._cand)
            if res in _OK_RESULTS and self._future_inside(self._cand):
                self._accept((tx, ty))
            else:
                # A curved re-target near the border may bulge out: try once a target pulled
                # slightly inward (the real target is retried next cycle).
                sx, sy = _RETARGET_SHRINK * tx, _RETARGET_SHRINK * ty
                inp.target_position = [sx, sy]
                res = self._otg.calculate(inp, self._cand)
                if res in _OK_RESULTS and self._future_inside(self._cand):
                    self._accept((sx, sy))
                self._rejected += 1
        if self._has_traj:
            self._t += self.dt
            if self._t < self._traj.duration:
                self._raw = self._traj.at_time(self._t)
                self._rest_cycles = 0
            else:
                # At the end the state is at rest by construction; drop the float residue
                # (~1e-15) so that the next move from rest is phase-synchronised (a straight line).
                self._raw = (self._traj.at_time(self._traj.duration)[0], [0.0, 0.0], [0.0, 0.0])
                self._rest_cycles += 1
        taps = self._taps
        if len(taps) == 1:
            self.position, self.velocity, self.acceleration = (list(x) for x in self._raw)
            return self.position
        (px, py), (vx, vy), (ax, ay) = self._raw
        hist = self._hist
        depth = len(hist)
        head = (self._head + 1) % depth
        hist[head] = (px, py, vx, vy, ax, ay)
        self._head = head
        sx = sy = svx = svy = sax = say = 0.0
        for k, w in taps:
            h = hist[head - k]  # negative index wraps around the ring
            sx += w * h[0]
            sy += w * h[1]
            svx += w * h[2]
            svy += w * h[3]
            sax += w * h[4]
            say += w * h[5]
        self.position, self.velocity, self.acceleration = [sx, sy], [svx, svy], [sax, say]
        return self.position

    def pulse_widths(self) -> list[float]:
        """Quantised PWM pulse widths of :meth:`servo_angles` [us], length n, in plain floats: the
        values of :func:`cauto_opt.model.servo.pulse_widths_from_servo_angles` (same rounding, half
        to even) without its numpy overhead, which would be the largest item of the cycle."""
        lo, slope, q = self._pulse
        x, y = self.position
        if q > 0.0:
            return [round((lo + a * slope) / q) * q for a in self._servo_map.servo_angles(x, y)]
        return [lo + a * slope for a in self._servo_map.servo_angles(x, y)]

    def servo_angles(self) -> list[float]:
        """Commanded servo angles of the current state [rad], length n: the inverse statics under
        the planning space's load, through its fitted map (verified against the IK at start-up)."""
        x, y = self.position
        return self._servo_map.servo_angles(x, y)


def stream_targets(
    space: PlanningSpace,
    targets: np.ndarray,
    rate_hz: float = DEFAULT_RATE_HZ,
    speed_fraction: float = 1.0,
    settle: bool = True,
    check_tensions: bool = True,
    shaper: Any = None,
) -> tuple[TrajectoryResult, StreamingStats]:
    """Run the streaming planner over a target sequence (one target per cycle) and check the result.

    Parameters
    ----------
    targets : ndarray, shape (N, 2)
        Bending-vector targets, one per control cycle [rad].
    settle : bool
        Keep cycling on the last target until the motion is at rest.

    Returns
    -------
    (TrajectoryResult, StreamingStats)
    """
    targets = np.asarray(targets, dtype=float)
    if targets.ndim != 2 or targets.shape[1] != PLANNING_DOFS or targets.shape[0] < 1:
        raise InputError("targets", f"array of shape {targets.shape}", "shape (N, 2), N >= 1")
    planner = StreamingPlanner(space, rate_hz, speed_fraction, shaper=shaper)
    pos, vel, acc, accepted = [list(planner.position)], [list(planner.velocity)], [list(planner.acceleration)], []
    rows = targets.tolist()
    last = rows[-1]
    k = 0
    max_settle = int(10.0 * rate_hz)  # generous: the longest rest-to-rest move takes well under 1 s
    last_target = (float(last[0]), float(last[1]))
    while k < len(rows) or (
        settle and k < len(rows) + max_settle and not (planner.finished and planner.target == last_target)
    ):
        tx, ty = rows[k] if k < len(rows) else last
        before = planner.target
        planner.step(tx, ty)
        if planner.target != before:
            accepted.append(planner.target)
        pos.append(list(planner.position))
        vel.append(list(planner.velocity))
        acc.append(list(planner.acceleration))
        k += 1
    n = len(pos)
    sampled = SampledTrajectory(
        space=space,
        time_s=np.arange(n) / rate_hz,
        position=np.array(pos),
        velocity=np.array(vel),
        acceleration=np.array(acc),
        rate_hz=float(rate_hz),
    )
    wp = np.array(accepted) if accepted else np.zeros((0, PLANNING_DOFS))
    result = TrajectoryResult(
        trajectory=sampled,
        checks=check_trajectory(sampled, check_tensions),
        waypoints=wp,
        pass_velocities=np.zeros_like(wp),
        notes=(f"streamed: {planner.stats()}",),
    )
    return result, planner.stats()
