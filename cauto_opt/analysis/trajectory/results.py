"""Result objects of trajectory planning: sampled trajectories, checks and their status."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory.space import PlanningSpace
from cauto_opt.model.bound import bending_angle_and_direction
from cauto_opt.model.servo import tendon_lengths_from_servo_angles

__all__ = ["SampledTrajectory", "TensionCheck", "TrajectoryChecks", "TrajectoryResult", "TrajectoryStatus"]


class TrajectoryStatus(enum.Enum):
    """Outcome of the post-sampling checks."""

    OK = "ok"
    LIMITS_VIOLATED = "limits_violated"


class TensionCheck(enum.Enum):
    """Outcome of the tension-feasibility check along the path."""

    NOT_AVAILABLE = "not_available"  # not requested (or samples not finite)
    FEASIBLE = "feasible"
    INFEASIBLE = "infeasible"


@dataclass(frozen=True, eq=False)
class SampledTrajectory:
    """A trajectory sampled on a uniform time grid.

    Attributes
    ----------
    space : PlanningSpace
        Planning space (design, elongation, affine maps to tendons and servos).
    time_s : ndarray, shape (N,)
        Uniform grid ``k / rate_hz`` [s].
    position : ndarray, shape (N, 2)
        Bending vector u [rad].
    velocity : ndarray, shape (N, 2)
        du/dt [rad/s].
    acceleration : ndarray, shape (N, 2)
        d2u/dt2 [rad/s^2].
    rate_hz : float
        Sampling rate [Hz].
    commanded_servo_angles_rad : ndarray, shape (N, n), optional
        Servo angles from the exact inverse statics at every sample (offline plans); None: the
        fitted statics map (streaming, what the streaming planner sends).
    """

    space: PlanningSpace
    time_s: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rate_hz: float
    commanded_servo_angles_rad: np.ndarray | None = None

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return float(self.time_s[-1])

    @property
    def theta_rad(self) -> np.ndarray:
        """Bending angle [rad], shape (N,)."""
        return bending_angle_and_direction(self.position)[0]

    @property
    def phi_rad(self) -> np.ndarray:
        """Bending direction in [0, 2 pi) [rad], shape (N,) (0 at the straight pose)."""
        return bending_angle_and_direction(self.position)[1]

    @property
    def servo_angles_rad(self) -> np.ndarray:
        """Commanded servo angles [rad], shape (N, n) (inverse statics under the load)."""
        if self.commanded_servo_angles_rad is not None:
            return self.commanded_servo_angles_rad
        return self.space.servo_angles(self.position)

    @property
    def servo_velocities_rad_s(self) -> np.ndarray:
        """Servo velocities [rad/s], shape (N, n): chain rule through the fitted statics map."""
        return np.einsum("kij,kj->ki", self.space.commands.jacobian(self.position), self.velocity)

    @property
    def servo_accelerations_rad_s2(self) -> np.ndarray:
        """Servo accelerations [rad/s^2], shape (N, n): chain rule through the fitted statics map."""
        cm = self.space.commands
        return np.einsum("kij,kj->ki", cm.jacobian(self.position), self.acceleration) + cm.hessian_contraction(
            self.position, self.velocity
        )

    @property
    def tendon_lengths_m(self) -> np.ndarray:
        """Commanded tendon lengths (held by the servos) [m], shape (N, n)."""
        return tendon_lengths_from_servo_angles(self.space.design, self.servo_angles_rad)

    @property
    def bending_coordinates(self) -> np.ndarray:
        """Model bending coordinates (u_x, u_y, dl, dphi), shape (N, 4)."""
        return self.space.bending_coordinates(self.position)


@dataclass(frozen=True, eq=False)
class TrajectoryChecks:
    """Post-sampling checks and the largest values reached (compare with paper Table 3).

    Attributes
    ----------
    status : TrajectoryStatus
    violations : tuple of str
        One human-readable line per violated limit (empty when ``status`` is OK).
    max_servo_velocity_rad_s, max_servo_acceleration_rad_s2, max_servo_jerk_rad_s3 : ndarray, shape (n,)
        Largest ``|velocity|``, ``|acceleration|`` (planner samples) and ``|jerk|`` (difference quotient of the
        sampled acceleration, a mean of the jerk over one sample period) per servo.
    fd_servo_velocity_rad_s, fd_servo_acceleration_rad_s2, fd_servo_jerk_rad_s3 : ndarray, shape (n,)
        Largest first, second and third difference quotients of the sampled servo *angles*: each
        is the derivative at an intermediate instant (mean-value theorem), so a limit violated
        here is violated by the trajectory.
    max_bending_angle_deg : float
    tendon_length_range_m : (float, float)
    servo_angle_range_deg : (float, float)
    max_bending_angular_acceleration_rad_s2 : float
        Largest norm of the angular acceleration of the upper torso {S} (difference quotient of
        the angular velocity J_omega(b) db/dt); paper Table 3 reports alpha_theta = 35.75 rad/s^2.
    tension : TensionCheck
    tension_note : str
    jerk_sign_reversals_per_s : ndarray, shape (n,)
        Smoothness figure per servo (see
        :func:`~cauto_opt.analysis.trajectory.checks.jerk_sign_reversals_per_s`) [1/s].
    closed_loop : ClosedLoopCheck or None
        Forward statics of the commanded angles
        (:func:`~cauto_opt.analysis.trajectory.closed_loop.closed_loop_check`); None: not run.
    """

    status: TrajectoryStatus
    violations: tuple[str, ...]
    max_servo_velocity_rad_s: np.ndarray
    max_servo_acceleration_rad_s2: np.ndarray
    max_servo_jerk_rad_s3: np.ndarray
    fd_servo_velocity_rad_s: np.ndarray
    fd_servo_acceleration_rad_s2: np.ndarray
    fd_servo_jerk_rad_s3: np.ndarray
    max_bending_angle_deg: float
    tendon_length_range_m: tuple[float, float]
    servo_angle_range_deg: tuple[float, float]
    max_bending_angular_acceleration_rad_s2: float
    tension: TensionCheck
    tension_note: str = ""
    jerk_sign_reversals_per_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    closed_loop: Any = None

    @property
    def ok(self) -> bool:
        """Whether every check passed."""
        return self.status is TrajectoryStatus.OK


@dataclass(frozen=True, eq=False)
class TrajectoryResult:
    """A planned (or streamed) trajectory with its checks.

    Attributes
    ----------
    trajectory : SampledTrajectory
    checks : TrajectoryChecks
    waypoints : ndarray, shape (k, 2)
        Bending vectors the path was asked to visit [rad] (for streaming: the accepted targets).
    pass_velocities : ndarray, shape (k, 2)
        Velocity planned at each waypoint [rad/s] (zero: the motion stops there).
    notes : tuple of str
        What the planner had to do (reduced pass-through speeds, rejected re-targets...).
    shaper : Shaper or None
        Input shaper convolved with the plan (:mod:`~cauto_opt.analysis.trajectory.shaping`).
    unshaped_duration_s : float or None
        Duration of the plan before shaping [s].
    reach : tuple of WaypointReach
        For every waypoint: the closest approach of the command
        (:mod:`~cauto_opt.analysis.trajectory.reach`); empty where not measured (streaming).
    waypoint_tol_deg : float or None
        Distance within which a waypoint counts as reached [deg].
    """

    trajectory: SampledTrajectory
    checks: TrajectoryChecks
    waypoints: np.ndarray
    pass_velocities: np.ndarray
    notes: tuple[str, ...] = field(default_factory=tuple)
    shaper: Any = None
    unshaped_duration_s: float | None = None
    reach: tuple[Any, ...] = ()
    waypoint_tol_deg: float | None = None

    def summary(self) -> dict[str, Any]:
        """Scalar and per-servo figures with unit-suffixed names for the CLI and reports."""
        c = self.checks
        tr = self.trajectory
        return {
            "status": c.status.value,
            "violations": list(c.violations),
            "duration_s": tr.duration_s,
            "samples": int(tr.time_s.size),
            "rate_hz": tr.rate_hz,
            "waypoints": int(self.waypoints.shape[0]),
            "stops_at_waypoints": int(np.sum(np.all(self.pass_velocities == 0.0, axis=1))),
            "max_bending_angle_deg": c.max_bending_angle_deg,
            "tendon_length_range_mm": [1e3 * c.tendon_length_range_m[0], 1e3 * c.tendon_length_range_m[1]],
            "servo_angle_range_deg": list(c.servo_angle_range_deg),
            "max_servo_velocity_rad_s": c.max_servo_velocity_rad_s.tolist(),
            "max_servo_acceleration_rad_s2": c.max_servo_acceleration_rad_s2.tolist(),
            "max_servo_jerk_rad_s3": c.max_servo_jerk_rad_s3.tolist(),
            "servo_limits_rad_s_s2_s3": [
                tr.space.design.servo_max_velocity_rad_s,
                tr.space.design.servo_max_acceleration_rad_s2,
                tr.space.design.servo_max_jerk_rad_s3,
            ],
            "max_bending_angular_acceleration_rad_s2": c.max_bending_angular_acceleration_rad_s2,
            "jerk_sign_reversals_per_s": c.jerk_sign_reversals_per_s.tolist(),
            "paper_table3_alpha_theta_rad_s2": PAPER_ALPHA_THETA_RAD_S2,
            "tension_check": c.tension.value,
            "tension_note": c.tension_note,
            "closed_loop": c.closed_loop.summary() if c.closed_loop is not None else None,
            "statics": tr.space.commands.summary(),
            "notes": list(self.notes),
            "shaping": self._shaping_summary(),
            **self._reach_summary(),
        }

    def _reach_summary(self) -> dict[str, Any]:
        if not self.reach:
            return {}
        return {
            "waypoint_tol_deg": self.waypoint_tol_deg,
            "max_waypoint_error_deg": max(r.error_deg for r in self.reach),
            "waypoints_reached": [r.row() for r in self.reach],
        }

    def _shaping_summary(self) -> dict[str, Any] | None:
        if self.shaper is None:
            return None
        out = self.shaper.summary()
        if self.unshaped_duration_s is not None:
            out["unshaped_duration_s"] = self.unshaped_duration_s
            out["shaped_duration_s"] = self.unshaped_duration_s + self.shaper.duration_s
        return out


#: Paper Table 3: largest measured angular acceleration about the bending axis [rad/s^2].
PAPER_ALPHA_THETA_RAD_S2 = 35.75
