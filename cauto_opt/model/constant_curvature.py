"""The constant-curvature (single-arc) backbone model of the paper (Eq. 1-5).

Coordinates are the four bending coordinates ``(u_x, u_y, dl, dphi)`` and nothing else: the
backbone is one circular arc of length ``ell + dl``, twisted by ``dphi``. The formulas are those of
:mod:`cauto_opt.model.arc` (singularity-free in the bending vector). The elastic energy is
``1/2 k_b (u_x^2 + u_y^2) + 1/2 k_c dl^2 + 1/2 k_t dphi^2``. The weights of the vertebra disks act
at the arc points ``k ell / N`` (k = 1..N), where the disks sit.

Tendon lengths are affine in ``(u_x, u_y, dl)`` at fixed torsion
(:attr:`~cauto_opt.model.backbone.Capability.AFFINE_TENDON_LENGTHS`), which the workspace border,
the tendon-length inverse and the trajectory planner use in closed form. The model also offers its
closed forms as batch evaluations (:attr:`~cauto_opt.model.backbone.Capability.ARC_KINEMATICS`:
numpy, its own compiled FK of configurations and CasADi Jacobians), which the design-level
functions of :mod:`cauto_opt.model.kinematics` call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cauto_opt.model.arc import casadi_model, fk_components, pose_components, tendon_length_components
from cauto_opt.model.backbone import (
    TENDON_BACKBONE_PARAMETERS,
    BackboneModel,
    Capability,
    CoordinateLayout,
    Kinematics,
    ParameterLayout,
)
from cauto_opt.model.backend import NUMPY, Ops

__all__ = ["ConstantCurvature"]

_LAYOUT = CoordinateLayout(names=("u_x", "u_y", "dl", "dphi"), units=("rad", "rad", "m", "rad"))


@dataclass(frozen=True)
class ConstantCurvature(BackboneModel):
    """Single circular arc with elongation and torsion (see the module docstring)."""

    name: ClassVar[str] = "constant_curvature"
    parameters: ClassVar[ParameterLayout] = TENDON_BACKBONE_PARAMETERS
    capabilities: ClassVar[frozenset[Capability]] = frozenset({Capability.AFFINE_TENDON_LENGTHS, Capability.ARC_KINEMATICS})

    @property
    def layout(self) -> CoordinateLayout:
        return _LAYOUT

    def kinematics(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Kinematics:
        ux, uy, dl, dphi = q
        par = self.split_parameters(p, self.n_tendons)
        ell = par["ell"]
        rot, trans = pose_components(ux, uy, dl, dphi, ell, ops)
        lengths = tendon_length_components(ux, uy, dl, dphi, ell, par["radius"], par["angles"], ops)
        n_disks = self.vertebra_count if self.disk_weights else 1  # weightless disks: no need to place them
        disks = []
        for k in range(1, n_disks):
            s = k / n_disks
            _, tk = pose_components(s * ux, s * uy, s * dl, s * dphi, s * ell, ops)
            disks.append(tuple(tk))
        disks.append(tuple(trans))
        return Kinematics(rotation=rot, translation=trans, tendon_lengths=lengths, disk_positions=tuple(disks))

    def elastic_energy(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Any:
        ux, uy, dl, dphi = q
        par = self.split_parameters(p, self.n_tendons)
        return 0.5 * (par["kb"] * (ux * ux + uy * uy) + par["kc"] * dl * dl + par["kt"] * dphi * dphi)

    def stiffness_scale(self, p: Any) -> list[Any]:
        par = self.split_parameters(p, self.n_tendons)
        return [par["kb"], par["kb"], par["kc"], par["kt"]]

    def coordinates_from_bending_coordinates(self, b: Any) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        if b.ndim == 0 or b.shape[-1] != 4:
            raise ValueError(f"bending coordinates must have shape (..., 4), got {b.shape}")
        return b.copy()

    def joint_profile(self, q: Any) -> np.ndarray:
        """The arc cut into N equal segments: each carries 1/N of every coordinate."""
        q = np.asarray(q, dtype=float)
        n = self.vertebra_count
        return np.repeat(q[..., None, :] / n, n, axis=-2)

    # Closed forms -------------------------------------------------------------------------------
    def _geometry(self, p: Any) -> tuple[Any, Any, list[Any]]:
        par = self.split_parameters(p, self.n_tendons)
        return par["ell"], par["radius"], par["angles"]

    def closed_form_pose(self, ux: Any, uy: Any, dl: Any, dphi: Any, p: Any) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
        return pose_components(ux, uy, dl, dphi, p[0])

    def closed_form_tendon_lengths(self, ux: Any, uy: Any, dl: Any, dphi: Any, p: Any) -> tuple[Any, ...]:
        ell, radius, angles = self._geometry(p)
        return tendon_length_components(ux, uy, dl, dphi, ell, radius, angles)

    def closed_form_fk(self, ux: Any, uy: Any, dl: Any, dphi: Any, p: Any) -> tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]]:
        ell, radius, angles = self._geometry(p)
        return fk_components(ux, uy, dl, dphi, ell, radius, angles)

    def closed_form_jacobians(self, b: np.ndarray, p: Any) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_tendons
        jp, jl = casadi_model(n).jacobians(np.asarray(b, dtype=float).T, self.compiled_configuration_fk_parameters(p))
        return np.asarray(jp).T.reshape(-1, 4, 6).transpose(0, 2, 1), np.asarray(jl).T.reshape(-1, 4, n).transpose(0, 2, 1)

    def compiled_configuration_fk(self) -> Any:
        from cauto_opt.model.compiled import compiled_fk  # lazy: builds the library on first use

        return compiled_fk(self.n_tendons)

    def compiled_configuration_fk_parameters(self, p: np.ndarray) -> np.ndarray:
        """The geometry ``[ell, r, alpha_1..n]`` (the first 2 + n parameters)."""
        return np.ascontiguousarray(np.asarray(p, dtype=float)[: 2 + self.n_tendons])
