"""Geometric workspace of the torso (paper section 3.1, Fig. 5).

The reachable set of the upper endpoint of the backbone centreline (origin of {S}) for bending
angles within ``design.bending_angle_max_deg`` and tendon lengths within
``[tendon_length_min_m, tendon_length_max_m]``, at a given elongation (the paper assumes negligible
compression, ``dl = 0``) and zero torsion.

The backbone has the uniform shape of the design's model for the bending coordinates
``(theta cos phi, theta sin phi, dl, 0)`` (:meth:`~cauto_opt.model.backbone.BackboneModel.coordinates_from_bending_coordinates`):
a single arc for the constant-curvature model, equal joints for the vertebra chain. Every quantity
is read off the model's own forward kinematics (no second copy of Eq. 1-4).

Where the model declares :attr:`~cauto_opt.model.backbone.Capability.AFFINE_TENDON_LENGTHS`
(constant curvature) the tendon lengths are affine in theta at fixed direction phi
(``l_i = ell + dl + theta g_i(phi)``), so the largest admissible theta per direction is a
closed-form minimum over the tendons, with the slopes ``g_i`` read off the model. Otherwise (the
vertebra chain: sums of chords) it is found by bisection on theta with the model's FK
(``_BISECTION_ITER`` halvings of [0, bending_angle_max], resolution below 1e-15 rad); the tendon
lengths are monotone in theta along a ray there (each chord shortens or lengthens with the bend).

The workspace is *empty* when the straight pose already breaks a tendon-length limit: the straight
tendons are all ``ell + dl`` long, and a bend lengthens some tendon and shortens another, so no pose
at that elongation is admissible. :attr:`Workspace.empty` says so with a reason; its metrics then
report no reachable set (``None``) instead of the straight pose's figures.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.backbone import Capability
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.design import Design
from cauto_opt.model.statics import batch_forward_kinematics, check_elongation

__all__ = ["Limit", "Workspace", "empty_workspace_reason", "geometric_workspace", "theta_max_per_direction", "uniform_forward_kinematics"]

#: Default grid of the workspace surface.
DEFAULT_N_THETA = 61
DEFAULT_N_PHI = 361
#: Allowed grid sizes [low, high]: two radial points (centre and border) and three directions are the
#: least that span a surface; the upper ends bound the grid's arrays (a study evaluates up to 3600
#: directions plus the closing one, see :mod:`cauto_opt.study.schema`).
N_THETA_RANGE = (2, 2000)
N_PHI_RANGE = (3, 3601)
#: Stride of the per-direction table in :meth:`Workspace.metrics` (every 10 deg on the default grid).
_REPORT_EVERY = 10


class Limit(enum.Enum):
    """Which constraint sets the largest bending angle in a direction."""

    BENDING_ANGLE = "bending_angle_max"
    TENDON_MIN = "tendon_length_min"
    TENDON_MAX = "tendon_length_max"


#: Bisection steps on theta for models without affine tendon lengths.
_BISECTION_ITER = 52


def uniform_forward_kinematics(design: Design | BoundModel, configuration: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of {S} and tendon lengths at configurations ``(theta, phi, dl, dphi)`` (..., 4) with the
    model's uniform shape: ``T`` (..., 4, 4), ``l`` (..., n)."""
    bm = bind_model(design)
    return batch_forward_kinematics(bm, bm.coordinates_from_configuration(np.asarray(configuration, dtype=float)))


def _tendon_lengths(design: BoundModel, configuration: np.ndarray) -> np.ndarray:
    return uniform_forward_kinematics(design, configuration)[1]


def _limits_by_bisection(bm: BoundModel, phi: np.ndarray, dl: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Largest theta per direction with every tendon length within its limits (monotone along a ray)."""
    design = bm.design
    zeros = np.zeros_like(phi)
    lmin, lmax = design.tendon_length_min_m, design.tendon_length_max_m

    def lengths(theta: np.ndarray) -> np.ndarray:
        return _tendon_lengths(bm, np.stack([theta, phi, zeros + dl, zeros], -1))

    base = lengths(zeros)
    straight_ok = np.all((base >= lmin) & (base <= lmax), axis=-1)
    top = np.full(phi.shape, design.bending_angle_max_rad)
    l_top = lengths(top)
    top_ok = np.all((l_top >= lmin) & (l_top <= lmax), axis=-1)
    lo, hi = np.zeros_like(phi), top.copy()
    for _ in range(_BISECTION_ITER):
        mid = 0.5 * (lo + hi)
        lm = lengths(mid)
        ok = np.all((lm >= lmin) & (lm <= lmax), axis=-1)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    theta = np.where(top_ok, top, lo)
    theta = np.where(straight_ok, theta, 0.0)
    # which limit is crossed just beyond the border
    l_hi = lengths(np.where(top_ok, top, hi))
    below = np.max(lmin - l_hi, axis=-1)
    above = np.max(l_hi - lmax, axis=-1)
    kind = np.where(top_ok & straight_ok, 0, np.where(below >= above, 1, 2))
    return theta, kind, base


def _limits_per_direction(design: Design | BoundModel, phi: np.ndarray, dl: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    bm = bind_model(design)
    design = bm.design
    phi = np.asarray(phi, dtype=float)
    if not bm.has(Capability.AFFINE_TENDON_LENGTHS):
        return _limits_by_bisection(bm, phi, dl)
    zeros = np.zeros_like(phi)
    base = _tendon_lengths(bm, np.stack([zeros, phi, zeros + dl, zeros], -1))
    slope = _tendon_lengths(bm, np.stack([zeros + 1.0, phi, zeros + dl, zeros], -1)) - base
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(slope > 0, (design.tendon_length_max_m - base) / slope, np.inf)
        down = np.where(slope < 0, (design.tendon_length_min_m - base) / slope, np.inf)
    up_min, down_min = np.min(up, axis=-1), np.min(down, axis=-1)
    theta = np.minimum(np.minimum(up_min, down_min), design.bending_angle_max_rad)
    theta = np.maximum(theta, 0.0)
    kind = np.where(
        theta >= design.bending_angle_max_rad,
        0,
        np.where(down_min <= up_min, 1, 2),
    )
    return theta, kind, base


def theta_max_per_direction(design: Design | BoundModel, phi: np.ndarray, dl: float = 0.0) -> np.ndarray:
    """Largest admissible bending angle in each direction.

    Parameters
    ----------
    design : Design
    phi : array_like, shape (...)
        Bending directions [rad].
    dl : float
        Elongation of the backbone [m] (0: negligible compression, as in the paper).

    Returns
    -------
    theta_max : ndarray, shape (...)
        [rad]; 0 where even the straight pose violates a tendon limit.
    """
    return _limits_per_direction(design, np.asarray(phi, float), dl)[0]


@dataclass(frozen=True)
class Workspace:
    """Geometric workspace and its metrics.

    Attributes
    ----------
    phi : ndarray, shape (n_phi,)
        Bending directions [rad], covering [0, 2 pi] (first = last).
    theta_max : ndarray, shape (n_phi,)
        Largest admissible bending angle per direction [rad].
    limit : tuple of Limit, length n_phi
        Constraint that sets ``theta_max`` per direction.
    theta : ndarray, shape (n_theta, n_phi)
        Bending angles of the surface grid, ``theta_max * linspace(0, 1)`` [rad].
    positions : ndarray, shape (n_theta, n_phi, 3)
        Endpoint positions on the grid [m].
    tendon_length_range_m : (float, float)
        Smallest and largest tendon length over the workspace [m].
    reach_radius_m : float
        Largest horizontal distance of the endpoint from the z0 axis [m].
    height_range_m : (float, float)
        Lowest and highest endpoint z [m].
    surface_area_m2 : float
        Area of the reachable endpoint surface [m^2] (triangulated grid).
    orientation_cone_deg : (float, float)
        Smallest and largest tilt of z_S from z0 at the workspace border [deg].
    dl_m : float
        Elongation used [m].
    empty : bool
        No pose is admissible at this elongation (the straight pose breaks a tendon-length limit);
        the figures above then describe the straight pose only, not a reachable set.
    empty_reason : str
        Why the workspace is empty, in words with the numbers ("" when it is not).
    """

    phi: np.ndarray
    theta_max: np.ndarray
    limit: tuple[Limit, ...]
    theta: np.ndarray
    positions: np.ndarray
    tendon_length_range_m: tuple[float, float]
    reach_radius_m: float
    height_range_m: tuple[float, float]
    surface_area_m2: float
    orientation_cone_deg: tuple[float, float]
    dl_m: float
    empty: bool = False
    empty_reason: str = ""

    @property
    def theta_max_deg(self) -> float:
        """Largest bending angle over all directions [deg]."""
        return float(np.degrees(np.max(self.theta_max)))

    @property
    def theta_max_all_directions_deg(self) -> float:
        """Largest bending angle reachable in every direction [deg]."""
        return float(np.degrees(np.min(self.theta_max)))

    def metrics(self) -> dict[str, object]:
        """Scalar metrics with unit-suffixed names (mm, deg) for reports and the CLI.

        ``empty`` and ``empty_reason`` say whether any pose is reachable; for an empty workspace
        every figure of the reachable set is ``None`` (there is none to measure)."""
        if self.empty:
            return {
                "empty": True,
                "empty_reason": self.empty_reason,
                "dl_mm": 1e3 * self.dl_m,
                **dict.fromkeys(("theta_max_deg", "theta_max_all_directions_deg", "tendon_length_range_mm", "reach_radius_mm",
                                 "height_range_mm", "surface_area_mm2", "orientation_cone_deg", "directions_deg",
                                 "theta_max_per_direction_deg")),  # fmt: skip
            }
        return {
            "theta_max_deg": self.theta_max_deg,
            "theta_max_all_directions_deg": self.theta_max_all_directions_deg,
            "tendon_length_range_mm": [1e3 * self.tendon_length_range_m[0], 1e3 * self.tendon_length_range_m[1]],
            "reach_radius_mm": 1e3 * self.reach_radius_m,
            "height_range_mm": [1e3 * self.height_range_m[0], 1e3 * self.height_range_m[1]],
            "surface_area_mm2": 1e6 * self.surface_area_m2,
            "orientation_cone_deg": list(self.orientation_cone_deg),
            "dl_mm": 1e3 * self.dl_m,
            "directions_deg": [float(x) for x in np.degrees(self.phi[::_REPORT_EVERY])],
            "theta_max_per_direction_deg": [float(x) for x in np.degrees(self.theta_max[::_REPORT_EVERY])],
            "empty": False,
            "empty_reason": None,
        }


def _triangulated_area(p: np.ndarray) -> float:
    a, b, c, d = p[:-1, :-1], p[1:, :-1], p[1:, 1:], p[:-1, 1:]
    t1 = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=-1)
    t2 = 0.5 * np.linalg.norm(np.cross(c - a, d - a), axis=-1)
    return float(np.sum(t1) + np.sum(t2))


def empty_workspace_reason(design: Design | BoundModel, dl: float) -> str:
    """Why no pose is admissible at elongation ``dl`` [m], or "" when the straight pose is.

    The straight pose is the one every direction shares; when its tendons are outside
    ``[tendon_length_min_m, tendon_length_max_m]`` the workspace is empty. The reason names the
    straight length, the limit it breaks and the elongations whose straight tendons are within the
    limits (straight tendons are ``l_0 + dl`` long, ``l_0`` their length at ``dl = 0``).
    """
    bm = bind_model(design)
    design = bm.design
    zero = np.zeros((1, 4))
    straight = _tendon_lengths(bm, zero + [0.0, 0.0, dl, 0.0])[0]
    lmin, lmax = design.tendon_length_min_m, design.tendon_length_max_m
    if np.all((straight >= lmin) & (straight <= lmax)):
        return ""
    l0 = _tendon_lengths(bm, zero)[0]
    dl_lo, dl_hi = 1e3 * (lmin - float(np.min(l0))), 1e3 * (lmax - float(np.max(l0)))
    if np.any(straight > lmax):
        what = f"{1e3 * float(np.max(straight)):g} mm long, above the design's tendon_length_max {1e3 * lmax:g} mm"
    else:
        what = f"{1e3 * float(np.min(straight)):g} mm long, below the design's tendon_length_min {1e3 * lmin:g} mm"
    within = (f"the straight tendons are within [{1e3 * lmin:g}, {1e3 * lmax:g}] mm for dl in [{dl_lo:g}, {dl_hi:g}] mm"
              if dl_lo <= dl_hi else f"no elongation brings the straight tendons within [{1e3 * lmin:g}, {1e3 * lmax:g}] mm")  # fmt: skip
    return f"at dl = {1e3 * dl:g} mm the straight tendons are {what}: no pose is reachable ({within})"


def geometric_workspace(
    design: Design | BoundModel, n_theta: int = DEFAULT_N_THETA, n_phi: int = DEFAULT_N_PHI, dl: float = 0.0
) -> Workspace:
    """Reachable workspace of the endpoint within the bending and tendon-length limits.

    Parameters
    ----------
    design : Design
    n_theta, n_phi : int
        Grid size in the radial and angular directions (:data:`N_THETA_RANGE`, :data:`N_PHI_RANGE`).
    dl : float
        Elongation [m], within the backbone length (:func:`cauto_opt.model.statics.check_elongation`).

    Returns
    -------
    Workspace
        ``empty`` (with ``empty_reason``) where the straight pose breaks a tendon-length limit.
    """
    for name, v, (lo, hi) in (("n_theta", n_theta, N_THETA_RANGE), ("n_phi", n_phi, N_PHI_RANGE)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
            raise InputError(name, v, f"an integer in [{lo}, {hi}]")
    bm = bind_model(design)
    dl = check_elongation(bm.design, dl, "dl", "m")
    phi = np.linspace(0.0, 2.0 * np.pi, int(n_phi))
    theta_max, kind, _ = _limits_per_direction(bm, phi, dl)
    reason = empty_workspace_reason(bm, dl)
    frac = np.linspace(0.0, 1.0, int(n_theta))[:, None]
    theta = frac * theta_max[None, :]
    q = np.stack([theta, np.broadcast_to(phi, theta.shape), np.full(theta.shape, dl), np.zeros(theta.shape)], -1)
    transform, lengths = uniform_forward_kinematics(bm, q)
    pos = transform[..., :3, 3]
    border_rot = transform[-1, :, :3, :3]
    tilt = np.degrees(np.arccos(np.clip(border_rot[:, 2, 2], -1.0, 1.0)))
    kinds = (Limit.BENDING_ANGLE, Limit.TENDON_MIN, Limit.TENDON_MAX)
    return Workspace(
        phi=phi,
        theta_max=theta_max,
        limit=tuple(kinds[k] for k in kind),
        theta=theta,
        positions=pos,
        tendon_length_range_m=(float(lengths.min()), float(lengths.max())),
        reach_radius_m=float(np.max(np.hypot(pos[..., 0], pos[..., 1]))),
        height_range_m=(float(pos[..., 2].min()), float(pos[..., 2].max())),
        surface_area_m2=_triangulated_area(pos),
        orientation_cone_deg=(float(tilt.min()), float(tilt.max())),
        dl_m=float(dl),
        empty=bool(reason),
        empty_reason=reason,
    )
