"""The planning space of the trajectories: the bending vector ``u = (u_x, u_y)``.

Why the bending vector
----------------------
Three candidate spaces were considered.

* **Servo angles (4 DoF).** Ruckig would see the servo limits directly, but four independently
  time-synchronised profiles leave the two-dimensional set of *consistent* tendon lengths
  (``l1 + l3 = l2 + l4`` for the 90-degree pattern): between the waypoints one tendon is then
  too long (slack) or too short (it fights the others). The robot has only three tendon-controlled
  DoF (theta, phi, dl), so a 4-DoF plan over-parametrises the motion.
* **(theta, phi).** The paper's joystick variables, but phi is undefined at the straight pose and
  wraps at 360 degrees: a straight move through the centre becomes a jump in phi.
* **Bending vector u = theta (cos phi, sin phi)** (chosen), at constant elongation ``dl`` and zero
  torsion (torsion is not tendon-controlled; the paper measures it negligible). It is the model's
  own singularity-free coordinate. Tendon lengths, hence servo angles, are *affine* in ``u``
  (``angle = a0 + S u``, read off :mod:`cauto_opt.model`), so servo velocity, acceleration and jerk
  are exactly ``S`` times those of ``u``: with per-axis limits ``L = servo_limit / max_i sum_j
  |S_ij|`` every servo limit holds by construction, and for the 90-degree four-tendon pattern
  (each servo sees one axis) the bound is exact, not conservative. The admissible set (bending
  angle <= theta_max, tendon lengths and servo angles within range) is convex in ``u`` (a disc cut
  by half-planes), so a straight rest-to-rest move between admissible points stays admissible.

Everything here is a thin layer over the model's public functions: the affine maps are obtained by
evaluating :func:`~cauto_opt.model.kinematics.tendon_lengths_from_bending_coordinates` and
:func:`~cauto_opt.model.servo.servo_angles_from_tendon_lengths` at the origin and the unit vectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.kinematics import tendon_lengths_from_bending_coordinates
from cauto_opt.model.servo import servo_angle_limits_rad, servo_angles_from_tendon_lengths

__all__ = ["PLANNING_DOFS", "PlanningSpace", "planning_space"]

#: Planned coordinates: the bending vector (u_x, u_y).
PLANNING_DOFS = 2
#: Coefficients below this magnitude [rad/rad] are treated as exactly zero (cos(90 deg) ~ 6e-17).
_ZERO_COEFF = 1e-12
#: Default tolerance of admissibility checks on u [rad] (far below any physical resolution).
DEFAULT_TOL_RAD = 1e-8


@dataclass(frozen=True, eq=False)
class PlanningSpace:
    """Affine maps and limits of the bending-vector planning space of one design.

    Attributes
    ----------
    design : Design
    dl_m : float
        Elongation held constant during the motion [m].
    servo_offset_rad : ndarray, shape (n,)
        Servo angles at ``u = 0`` [rad].
    servo_matrix : ndarray, shape (n, 2)
        ``d angle / d u`` [rad/rad].
    tendon_offset_m : ndarray, shape (n,)
        Tendon lengths at ``u = 0`` [m].
    tendon_matrix : ndarray, shape (n, 2)
        ``d l / d u`` [m/rad].
    max_velocity, max_acceleration, max_jerk : ndarray, shape (2,)
        Per-axis limits of ``u`` that imply every servo limit [rad/s, rad/s^2, rad/s^3].
    constraint_matrix : ndarray, shape (m, 2)
        ``G`` of the linear constraints ``G u <= h`` (tendon length and servo angle ranges).
    constraint_bound : ndarray, shape (m,)
        ``h``.
    theta_max_rad : float
        Largest bending angle (design.bending_angle_max_deg) [rad].
    """

    design: Design
    dl_m: float
    servo_offset_rad: np.ndarray
    servo_matrix: np.ndarray
    tendon_offset_m: np.ndarray
    tendon_matrix: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray
    constraint_matrix: np.ndarray
    constraint_bound: np.ndarray
    theta_max_rad: float

    # ---------------------------------------------------------------- maps (batched)
    def tendon_lengths(self, u: Any) -> np.ndarray:
        """Tendon lengths [m], shape (..., 2) -> (..., n)."""
        return self.tendon_offset_m + np.asarray(u, float) @ self.tendon_matrix.T

    def servo_angles(self, u: Any) -> np.ndarray:
        """Servo angles [rad], shape (..., 2) -> (..., n)."""
        return self.servo_offset_rad + np.asarray(u, float) @ self.servo_matrix.T

    def servo_rates(self, du: Any) -> np.ndarray:
        """Servo velocity/acceleration/jerk from the same derivative of u, shape (..., 2) -> (..., n)."""
        return np.asarray(du, float) @ self.servo_matrix.T

    def bending_coordinates(self, u: Any) -> np.ndarray:
        """Model bending coordinates (u_x, u_y, dl, 0), shape (..., 2) -> (..., 4)."""
        u = np.asarray(u, float)
        lead = u.shape[:-1]
        return np.concatenate([u, np.full(lead + (1,), self.dl_m), np.zeros(lead + (1,))], axis=-1)

    # ---------------------------------------------------------------- admissible set
    def violation(self, u: Any) -> np.ndarray:
        """Largest constraint violation of each point [rad of u]; <= 0 inside.

        Parameters
        ----------
        u : array_like, shape (..., 2)

        Returns
        -------
        ndarray, shape (...)
            ``max(|u| - theta_max, (G u - h) / |G_row|)``: the distance outside the nearest violated
            constraint (negative: distance to the nearest constraint).
        """
        u = np.asarray(u, float)
        norms = np.linalg.norm(self.constraint_matrix, axis=1)
        lin = (u @ self.constraint_matrix.T - self.constraint_bound) / norms
        return np.maximum(np.linalg.norm(u, axis=-1) - self.theta_max_rad, np.max(lin, axis=-1))

    def contains(self, u: Any, tol: float = DEFAULT_TOL_RAD) -> np.ndarray:
        """Whether points are admissible, shape (..., 2) -> bool (...)."""
        return self.violation(u) <= tol

    def radial_limit(self, phi: Any) -> np.ndarray:
        """Largest admissible bending angle in each direction [rad], shape (...) -> (...).

        Computed on this space's constraints; cross-checked in the tests against
        :func:`cauto_opt.analysis.workspace.theta_max_per_direction` (a second method).
        """
        phi = np.asarray(phi, float)
        d = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        gd = d @ self.constraint_matrix.T  # (..., m)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(gd > _ZERO_COEFF, self.constraint_bound / gd, np.inf)
        return np.maximum(np.minimum(np.min(t, axis=-1), self.theta_max_rad), 0.0)

    def fast_checker(self, tol: float = DEFAULT_TOL_RAD) -> FastChecker:
        """Scalar, allocation-free admissibility test for the streaming hot path."""
        return FastChecker(self, tol)


class FastChecker:
    """Pure-Python admissibility test and radial projection (no numpy overhead per call).

    Used once per control cycle by the streaming planner. Same constraints as
    :meth:`PlanningSpace.violation` (tested against it).
    """

    __slots__ = ("_rows", "_theta_sq", "_theta")

    def __init__(self, space: PlanningSpace, tol: float) -> None:
        rows = []
        for g, h in zip(space.constraint_matrix, space.constraint_bound, strict=True):
            n = math.hypot(g[0], g[1])
            rows.append((float(g[0]) / n, float(g[1]) / n, float(h) / n + tol))
        self._rows = tuple(rows)
        self._theta = space.theta_max_rad + tol
        self._theta_sq = self._theta * self._theta

    def inside(self, x: float, y: float) -> bool:
        """Whether ``(x, y)`` [rad] is admissible (within the tolerance)."""
        if x * x + y * y > self._theta_sq:
            return False
        for gx, gy, h in self._rows:
            if gx * x + gy * y > h:
                return False
        return True

    def radial_limit(self, c: float, s: float) -> float:
        """Largest admissible t with ``t (c, s)`` inside, for a unit direction (c, s) [rad]."""
        t = self._theta
        for gx, gy, h in self._rows:
            gd = gx * c + gy * s
            if gd > _ZERO_COEFF:
                t = min(t, h / gd)
        return max(t, 0.0)


def planning_space(design: Design, dl_m: float = 0.0) -> PlanningSpace:
    """Build the bending-vector planning space of a design at elongation ``dl_m``.

    Raises
    ------
    InputError
        If the straight pose at ``dl_m`` is not admissible (no motion possible).
    """
    if not math.isfinite(dl_m):
        raise InputError("dl_m", dl_m, "a finite elongation [m]")
    base_b = np.array([[0.0, 0.0, dl_m, 0.0], [1.0, 0.0, dl_m, 0.0], [0.0, 1.0, dl_m, 0.0]])
    lengths = tendon_lengths_from_bending_coordinates(design, base_b)  # (3, n)
    angles = servo_angles_from_tendon_lengths(design, lengths)
    l0, a0 = lengths[0], angles[0]
    lmat = np.stack([lengths[1] - l0, lengths[2] - l0], axis=-1)
    smat = np.stack([angles[1] - a0, angles[2] - a0], axis=-1)
    lmat[np.abs(lmat) < _ZERO_COEFF * design.tendon_radius_m] = 0.0
    smat[np.abs(smat) < _ZERO_COEFF] = 0.0
    row_sum = np.max(np.sum(np.abs(smat), axis=1))
    limits = [
        np.full(PLANNING_DOFS, lim / row_sum)
        for lim in (design.servo_max_velocity_rad_s, design.servo_max_acceleration_rad_s2, design.servo_max_jerk_rad_s3)
    ]
    smin, smax = servo_angle_limits_rad(design)
    g = np.concatenate([lmat, -lmat, smat, -smat], axis=0)
    h = np.concatenate([design.tendon_length_max_m - l0, l0 - design.tendon_length_min_m, smax - a0, a0 - smin])
    keep = np.linalg.norm(g, axis=1) > 0.0
    if np.any(h < 0.0):
        raise InputError(
            "dl_m",
            dl_m,
            "an elongation at which the straight pose keeps every tendon length and servo angle within range",
        )
    return PlanningSpace(
        design=design,
        dl_m=float(dl_m),
        servo_offset_rad=a0,
        servo_matrix=smat,
        tendon_offset_m=l0,
        tendon_matrix=lmat,
        max_velocity=limits[0],
        max_acceleration=limits[1],
        max_jerk=limits[2],
        constraint_matrix=g[keep],
        constraint_bound=h[keep],
        theta_max_rad=design.bending_angle_max_rad,
    )
