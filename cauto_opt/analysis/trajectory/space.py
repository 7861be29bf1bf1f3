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
* **Bending vector u = theta (cos phi, sin phi)** (chosen), with zero torsion (torsion is not
  tendon-controlled; the paper measures it negligible). It is the model's own singularity-free
  coordinate. At constant elongation, tendon lengths, hence servo angles, are *affine* in ``u``
  (``angle = a0 + S u``, read off :mod:`cauto_opt.model`), so servo velocity, acceleration and jerk
  are ``S`` times those of ``u``: with per-axis limits ``L = servo_limit / max_i sum_j |S_ij|`` every
  servo limit holds, and for the 90-degree four-tendon pattern (each servo sees one axis) the bound
  is exact, not conservative. The admissible set (bending angle <= theta_max, tendon lengths within
  range) is convex in ``u`` (a disc cut by half-planes), so a straight rest-to-rest move between
  admissible points stays admissible.

Statics: what is commanded, and what is admissible
--------------------------------------------------
The commanded servo angles are *not* the kinematic ones at ``dl = 0``: they come from the inverse
statics under the design's load with every tendon taut
(:mod:`~cauto_opt.analysis.trajectory.commands`). The backbone is then compressed (preset at
0.8 kg and 2 N pretension: ``dl = -0.317 mm``, varying by < 2 um over the workspace), which
shortens every tendon: the inner tendon reaches ``tendon_length_min`` before ``theta_max`` near the
tendon directions (14.63 deg instead of 15 deg at phi = 0 for the preset). The planning space is
therefore built at the loaded elongation, with the tendon-length half-planes moved inward by the
measured deviation of the IK lengths from that affine model plus :data:`LENGTH_MARGIN_M`; its
border is verified by the IK in :data:`BORDER_CHECK_DIRECTIONS` directions (every border point
statically achievable with the commanded tension distribution, else the margin is doubled). The
border is that of the commanded distribution (every tension above ``tension_min_N``): an IK free
to drop the inner tensions to ``tension_min_N`` (less compression) reaches ~0.14 deg further toward
the tendons (~14.77 deg for the preset), at the price of a kinked command map and no tension margin. The commanded map is the affine one plus a
small smooth correction, so the planner uses a fraction :data:`KINEMATIC_MARGIN` below the servo
velocity, acceleration and jerk limits, and the post-sampling checks re-verify them on the
commanded angles by finite differences.

The radial border in each direction is
:func:`cauto_opt.analysis.workspace.theta_max_per_direction` at the shifted elongations.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.analysis.ik.problem import BENDING_LIMIT_TOL_RAD
from cauto_opt.analysis.trajectory.commands import ServoCommandMap, StaticsSettings, servo_command_map
from cauto_opt.analysis.trajectory.errors import PlanningError
from cauto_opt.analysis.trajectory.model_maps import (
    affine_tendon_model,
    bending_vector,
    coordinates,
    radial_limit_affine,
)
from cauto_opt.errors import InputError
from cauto_opt.model.bound import BoundModel, bending_angle_and_direction, bind_model, design_of
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angle_limits_rad

__all__ = ["KINEMATIC_MARGIN", "LENGTH_MARGIN_M", "PLANNING_DOFS", "PlanningSpace", "planning_space"]

#: Planned coordinates: the bending vector (u_x, u_y).
PLANNING_DOFS = 2
#: Coefficients below this magnitude [rad/rad] are treated as exactly zero (cos(90 deg) ~ 6e-17).
_ZERO_COEFF = 1e-12
#: Default tolerance of admissibility checks on u [rad]: the bending limit's tolerance shared with
#: the inverse statics (a point the planner admits is one the statics solves).
DEFAULT_TOL_RAD = BENDING_LIMIT_TOL_RAD
#: The planner uses this fraction below the servo velocity/acceleration/jerk limits: the commanded
#: map deviates from the affine one by ~1e-4 relative in its slope (preset), checked after sampling.
KINEMATIC_MARGIN = 0.01
#: Extra inward margin of the tendon-length limits beyond the measured statics deviation [m].
LENGTH_MARGIN_M = 2e-6
#: Directions in which the border of the planning space is verified by the inverse statics.
BORDER_CHECK_DIRECTIONS = 360
#: Doublings of the length margin tried when a border point is not statically achievable.
_MARGIN_DOUBLINGS = 4


@dataclass(frozen=True, eq=False)
class PlanningSpace:
    """Maps and limits of the bending-vector planning space of one design under its load.

    Attributes
    ----------
    design : Design
    commands : ServoCommandMap
        Servo angles from the inverse statics (fitted; exact IK via ``commands.exact``).
    dl_m : float
        Elongation of the loaded straight pose [m] (the affine maps below are taken there).
    servo_offset_rad : ndarray, shape (n,)
        Commanded servo angles at ``u = 0`` [rad].
    servo_matrix : ndarray, shape (n, 2)
        ``d angle / d u`` of the commanded (fitted statics) map at ``u = 0`` [rad/rad] (the
        planner's servo model; with rigid tendons and constant curvature the kinematic slope at
        constant elongation, with elastic tendons it includes the change of stretch ``F / k_s``).
    tendon_offset_m : ndarray, shape (n,)
        Tendon lengths at ``u = 0`` [m].
    tendon_matrix : ndarray, shape (n, 2)
        ``d l / d u`` [m/rad] (the affine tendon model, exact for constant curvature; see
        :mod:`~cauto_opt.analysis.trajectory.model_maps`).
    tendon_dl : ndarray, shape (n,)
        ``d l / d dl`` [m/m].
    max_velocity, max_acceleration, max_jerk : ndarray, shape (2,)
        Per-axis limits of ``u`` that imply ``1 - KINEMATIC_MARGIN`` of every servo limit
        [rad/s, rad/s^2, rad/s^3].
    limit_fraction : float
        ``1 - KINEMATIC_MARGIN``: fraction of the servo limits the planner uses.
    constraint_matrix : ndarray, shape (m, 2)
        ``G`` of the linear constraints ``G u <= h`` (tendon-length ranges with margins).
    constraint_bound : ndarray, shape (m,)
        ``h``.
    theta_max_rad : float
        Largest bending angle (design.bending_angle_max_deg) [rad].
    dl_border_m : (float, float)
        Elongations at which the shortest and the longest tendon limit are taken [m]
        (:attr:`dl_m` moved outward by the statics deviation and the margin).
    """

    design: Design
    commands: ServoCommandMap
    dl_m: float
    servo_offset_rad: np.ndarray
    servo_matrix: np.ndarray
    tendon_offset_m: np.ndarray
    tendon_matrix: np.ndarray
    tendon_dl: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray
    limit_fraction: float
    constraint_matrix: np.ndarray
    constraint_bound: np.ndarray
    theta_max_rad: float
    dl_border_m: tuple[float, float]

    # ---------------------------------------------------------------- maps (batched)
    def tendon_lengths(self, u: Any) -> np.ndarray:
        """Affine tendon lengths at :attr:`dl_m` [m], shape (..., 2) -> (..., n)."""
        return self.tendon_offset_m + np.asarray(u, float) @ self.tendon_matrix.T

    def servo_angles(self, u: Any) -> np.ndarray:
        """Commanded servo angles (fitted statics map) [rad], shape (..., 2) -> (..., n)."""
        return self.commands.servo_angles(u)

    def servo_rates(self, du: Any) -> np.ndarray:
        """Servo rates of the planner's affine model ``S du``, shape (..., 2) -> (..., n)."""
        return np.asarray(du, float) @ self.servo_matrix.T

    def bending_coordinates(self, u: Any) -> np.ndarray:
        """Model bending coordinates (u_x, u_y, dl, 0), shape (..., 2) -> (..., 4)."""
        q = self.coordinates(u)
        return self.bound.bending_coordinates_from_coordinates(q)

    def coordinates(self, u: Any) -> np.ndarray:
        """Coordinates of the design's model at ``u``, elongation :attr:`dl_m`, zero torsion and a
        uniform shape, shape (..., 2) -> (..., nq)."""
        return coordinates(self.bound, u, self.dl_m)

    @property
    def bound(self) -> BoundModel:
        """The design's bound model."""
        return bind_model(self.design)

    @property
    def model(self):
        """The design's backbone model."""
        return self.bound.model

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

        The affine tendon model with the shortest-tendon limit at ``dl_border_m[0]`` and the
        longest-tendon limit at ``dl_border_m[1]``
        (:func:`~cauto_opt.analysis.trajectory.model_maps.radial_limit_affine`; for constant
        curvature :func:`cauto_opt.analysis.workspace.theta_max_per_direction` at those elongations).
        """
        lo, hi = self.dl_border_m
        return radial_limit_affine(
            self.design, self.tendon_offset_m, self.tendon_matrix, phi,
            self.tendon_dl * (lo - self.dl_m), self.tendon_dl * (hi - self.dl_m),
        )  # fmt: skip

    def fast_checker(self, tol: float = DEFAULT_TOL_RAD) -> FastChecker:
        """Scalar, allocation-free admissibility test for the streaming hot path."""
        return FastChecker(self, tol)


class FastChecker:
    """Pure-Python admissibility test and radial projection (no numpy overhead per call).

    Used once per control cycle by the streaming planner (a numpy call costs more than the whole
    cycle budget). Same constraints as :meth:`PlanningSpace.violation`; its radial limit is tested
    against :meth:`PlanningSpace.radial_limit` (the workspace module).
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

    def margin(self, x: float, y: float) -> float:
        """Euclidean distance [rad] from an admissible ``(x, y)`` to the border of the (tolerance-widened)
        admissible set, or a negative number outside: the smallest distance to the bending-limit circle
        and to each tendon-length line (the set is their intersection, so no point closer than this
        to ``(x, y)`` is outside)."""
        m = self._theta - math.sqrt(x * x + y * y)
        for gx, gy, h in self._rows:
            d = h - gx * x - gy * y
            if d < m:
                m = d
        return m

    def radial_limit(self, c: float, s: float) -> float:
        """Largest admissible t with ``t (c, s)`` inside, for a unit direction (c, s) [rad]."""
        t = self._theta
        for gx, gy, h in self._rows:
            gd = gx * c + gy * s
            if gd > _ZERO_COEFF:
                t = min(t, h / gd)
        return max(t, 0.0)


def _build(design: Design, cmap: ServoCommandMap, margin_m: float) -> PlanningSpace:
    dl = cmap.dl_m
    dev_lo, dev_hi = cmap.length_deviation_m
    dl_lo = dl + min(dev_lo, 0.0) - margin_m
    dl_hi = dl + max(dev_hi, 0.0) + margin_m
    l0, lmat, l_dl = affine_tendon_model(design, dl)
    lmat = lmat.copy()
    lmat[np.abs(lmat) < _ZERO_COEFF * design.tendon_radius_m] = 0.0
    smat, frac = _servo_model(design, cmap, dl)
    row_sum = np.max(np.sum(np.abs(smat), axis=1))
    limits = [
        np.full(PLANNING_DOFS, frac * lim / row_sum)
        for lim in (design.servo_max_velocity_rad_s, design.servo_max_acceleration_rad_s2, design.servo_max_jerk_rad_s3)
    ]
    g = np.concatenate([lmat, -lmat], axis=0)
    h = np.concatenate([design.tendon_length_max_m - (l0 + l_dl * (dl_hi - dl)), (l0 + l_dl * (dl_lo - dl)) - design.tendon_length_min_m])
    if np.any(h < 0.0):
        raise InputError(
            "design",
            design.name,
            "a design whose loaded straight pose keeps every tendon length within range",
        )
    keep = np.linalg.norm(g, axis=1) > 0.0
    return PlanningSpace(
        design=design,
        commands=cmap,
        dl_m=float(dl),
        servo_offset_rad=cmap.offset_rad,
        servo_matrix=smat,
        tendon_offset_m=l0,
        tendon_matrix=lmat,
        tendon_dl=l_dl,
        max_velocity=limits[0],
        max_acceleration=limits[1],
        max_jerk=limits[2],
        limit_fraction=frac,
        constraint_matrix=g[keep],
        constraint_bound=h[keep],
        theta_max_rad=design.bending_angle_max_rad,
        dl_border_m=(float(dl_lo), float(dl_hi)),
    )


def _servo_model(design: Design, cmap: ServoCommandMap, dl: float) -> tuple[np.ndarray, float]:
    """The planner's affine servo model ``S`` and the fraction of the servo limits it may use.

    ``S`` is the slope of the commanded map at ``u = 0``. The commanded map is affine only for
    constant curvature with rigid tendons at fixed elongation; otherwise its slope varies over the
    workspace (elastic tendons: the stretch ``F / k_s`` follows the tensions; vertebra chain: the
    chord lengths are not affine). The fraction is ``1 - KINEMATIC_MARGIN`` less the largest
    relative change of a servo's slope row over the fitting grid (measured, not assumed), so the
    planned servo rates stay below the limits; every limit is checked again after sampling.
    """
    smat = np.asarray(cmap.jacobian(np.zeros(PLANNING_DOFS)), float)
    smat[np.abs(smat) < _ZERO_COEFF] = 0.0
    from cauto_opt.analysis.trajectory.commands import _FIT_DIRECTIONS, _FIT_FRACTIONS, _polar

    grid = _polar(design, dl, _FIT_DIRECTIONS, _FIT_FRACTIONS, 0.0)
    jac = np.asarray(cmap.jacobian(grid), float)  # (m, n, 2)
    rows = np.sum(np.abs(smat), axis=1)
    drift = float(np.max(np.sum(np.abs(jac - smat), axis=-1) / rows))
    return smat, 1.0 - KINEMATIC_MARGIN - drift


def border_points(space: PlanningSpace, n: int = BORDER_CHECK_DIRECTIONS) -> np.ndarray:
    """Bending vectors on the border of the planning space in ``n`` directions [rad], shape (n, 2)."""
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return bending_vector(space.radial_limit(phi), phi)


def planning_space(design: Design | BoundModel, statics: StaticsSettings | None = None) -> PlanningSpace:
    """Build the bending-vector planning space of a design under a load (cached).

    Parameters
    ----------
    design : Design or BoundModel
    statics : StaticsSettings, optional
        Payload, pretension and IK method of the commanded servo angles (default: the design's
        carried mass, ``DEFAULT_PRETENSION_PER_MIN * tension_min_N``).

    Raises
    ------
    InputError
        If the loaded straight pose is not admissible, or the servo range cuts into the workspace.
    PlanningError
        If the statics map cannot be fitted, or the border is not statically achievable even with
        the largest margin.
    """
    return _planning_space(design_of(design), statics)


@functools.lru_cache(maxsize=16)
def _planning_space(design: Design, statics: StaticsSettings | None) -> PlanningSpace:
    cmap = servo_command_map(design, statics)
    smin, smax = servo_angle_limits_rad(design)
    margin = LENGTH_MARGIN_M
    for _ in range(_MARGIN_DOUBLINGS + 1):
        space = _build(design, cmap, margin)
        border = border_points(space)
        exact = cmap.exact(border)
        if np.all(exact.ok):
            ang = exact.servo_angles_rad
            if np.min(ang) < smin or np.max(ang) > smax:
                raise InputError("design", design.name, "a servo range that covers every commanded angle of the workspace")
            return space
        margin *= 2.0
    bad = int(np.argmin(exact.ok))
    th, ph = (math.degrees(float(a)) for a in bending_angle_and_direction(border[bad]))
    raise PlanningError(
        f"workspace border not statically achievable at theta = {th:.4f} deg, phi = {ph:.2f} deg "
        f"even with a {1e6 * margin / 2.0:g} um length margin"
    )
