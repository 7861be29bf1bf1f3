"""The vertebra-chain backbone model: rigid disks joined by spring joints, tendons as chords.

This is how the prototype is built (rigid disk vertebrae joined by shaft couplers). Geometry:

* N vertebra disks above the base (design key ``vertebra_count``); disk 0 is {S0}, disk N is {S}.
  On the straight backbone disk k sits at arc position ``k h``, ``h = ell / N``.
* Joint k sits midway between disks k-1 and k. It has two bending rotations (a bending vector
  ``v_k``, rotation by ``|v_k|`` about ``(-v_ky, v_kx, 0)`` as the constant-curvature model's
  bending rotation), a twist ``tau_k`` about the local z axis and an axial slide ``s_k``:
  ``T_k = T_(k-1) Tz(h/2) Rb(v_k) Rz(tau_k) Tz(h/2 + s_k)``.
* Joint stiffness ``N k_b`` (both bending rotations), ``N k_t`` (twist), ``N k_c`` (slide): N
  springs in series give the continuum values, so both models share the design's stiffness keys.
* Tendon i passes through a hole at radius r and angle alpha_i on every disk (disk 0's holes on
  {S0}); its length is the sum of the N straight chords between successive holes.
* The carried mass is rigid with disk N; each disk's weight (``vertebra_mass_kg``) acts at its
  centre.

Coordinates
-----------
``q = (u_x, u_y, dl, dphi, d_1, ..., d_(N-1))``: the first four are the *totals* over the joints
(total bending vector, total slide, total twist: the bending coordinates every model shares, see
:mod:`cauto_opt.model.backbone`), then the deviations ``d_k`` (4 values each, in the same order) of
joints 1..N-1 from the uniform share; joint N takes the rest::

    joint_k = (u_x, u_y, dl, dphi) / N + d_k   (k < N),   joint_N = (...) / N - sum_k d_k.

A uniform chain (all ``d_k = 0``) is the discrete counterpart of the arc with the same bending
coordinates. The energy is separable in totals and deviations (the cross terms cancel), so the
stiffness of the totals is exactly ``k_b, k_b, k_c, k_t``. For planar shapes the total bending
angle ``|u|`` is the tilt of {S}; out of plane they differ at second order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cauto_opt.model.arc import pose_components
from cauto_opt.model.backbone import (
    N_BENDING_COORDINATES,
    TENDON_BACKBONE_PARAMETERS,
    BackboneModel,
    Capability,
    CoordinateLayout,
    Kinematics,
    ParameterLayout,
)
from cauto_opt.model.backend import NUMPY, Ops

__all__ = ["Vertebrae"]

_COMPONENTS = ("ux", "uy", "dl", "dphi")


def _matmul(a: tuple[Any, ...], b: tuple[Any, ...]) -> tuple[Any, ...]:
    """Product of two row-major 3x3 matrices given as 9-tuples."""
    return tuple(sum(a[3 * i + k] * b[3 * k + j] for k in range(3)) for i in range(3) for j in range(3))


def _apply(a: tuple[Any, ...], v: tuple[Any, Any, Any]) -> tuple[Any, Any, Any]:
    return tuple(a[3 * i] * v[0] + a[3 * i + 1] * v[1] + a[3 * i + 2] * v[2] for i in range(3))


@dataclass(frozen=True)
class Vertebrae(BackboneModel):
    """Chain of N rigid disks on spring joints (see the module docstring)."""

    name: ClassVar[str] = "vertebrae"
    parameters: ClassVar[ParameterLayout] = TENDON_BACKBONE_PARAMETERS
    capabilities: ClassVar[frozenset[Capability]] = frozenset()

    @property
    def layout(self) -> CoordinateLayout:
        names = ["u_x", "u_y", "dl", "dphi"]
        units = ["rad", "rad", "m", "rad"]
        for k in range(1, self.vertebra_count):
            names += [f"d{k}_{c}" for c in _COMPONENTS]
            units += units[:4]
        return CoordinateLayout(names=tuple(names), units=tuple(units))

    @property
    def spec(self) -> str:
        return f"{self.name}:{self.vertebra_count}"

    def joints(self, q: Sequence[Any]) -> list[tuple[Any, Any, Any, Any]]:
        """Joint values ``(v_x, v_y, s, tau)`` of joints 1..N from coordinates (backend values)."""
        n = self.vertebra_count
        totals = q[:N_BENDING_COORDINATES]
        dev = [q[N_BENDING_COORDINATES + 4 * k : N_BENDING_COORDINATES + 4 * k + 4] for k in range(n - 1)]
        out = []
        for k in range(n - 1):
            out.append(tuple(totals[c] / n + dev[k][c] for c in range(4)))
        last = []
        for c in range(4):
            v = totals[c] / n
            for k in range(n - 1):
                v = v - dev[k][c]
            last.append(v)
        out.append(tuple(last))
        return out

    def joint_matrix(self) -> np.ndarray:
        """``T`` of shape (4 N, nq) with ``vec(joints) = T q``: the joint values are linear in the coordinates.

        Row ``4 (k - 1) + c`` is component c of joint k (:meth:`joints`). Statics use it to take
        derivatives in the joint values, where each tendon chord depends on one joint only.
        """
        n = self.vertebra_count
        t = np.zeros((4 * n, self.nq))
        for k in range(n):
            for c in range(N_BENDING_COORDINATES):
                t[4 * k + c, c] = 1.0 / n
                if k < n - 1:
                    t[4 * k + c, N_BENDING_COORDINATES + 4 * k + c] = 1.0
                else:
                    t[4 * k + c, N_BENDING_COORDINATES + c :: 4] = -1.0
        return t

    def kinematics(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Kinematics:
        return self.kinematics_of_joints(self.joints(q), p, ops)

    def kinematics_of_joints(self, joints: Sequence[tuple[Any, Any, Any, Any]], p: Any, ops: Ops = NUMPY) -> Kinematics:
        """:meth:`kinematics` from the joint values ``(v_x, v_y, s, tau)`` of joints 1..N."""
        n_t = self.n_tendons
        par = self.split_parameters(p, n_t)
        h = par["ell"] / self.vertebra_count
        r = par["radius"]
        hole_offsets = [(r * ops.cos(a), r * ops.sin(a), 0.0 * r) for a in par["angles"]]
        rot: tuple[Any, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        pos: tuple[Any, Any, Any] = (0.0, 0.0, 0.0)
        lengths: list[Any] = [0.0] * n_t
        disks = []
        for vx, vy, s, tau in joints:
            up = _apply(rot, (0.0, 0.0, 0.5 * h))
            pos = tuple(pos[i] + up[i] for i in range(3))
            joint_rot, _ = pose_components(vx, vy, 0.0 * vx, tau, 0.0, ops)
            # chord of each tendon in the frame of the lower disk: a function of this joint only
            # (the rigid motion of the lower disk does not change its length), which keeps the
            # derivatives of the tendon lengths local to each joint
            # upper hole - lower hole = Tz(h/2) Rj (hole offset + (0, 0, h/2 + s)) - hole offset,
            # the offsets in the disk planes: the axial part is shared by every tendon
            ax = 0.5 * h + s
            axial = (joint_rot[2] * ax, joint_rot[5] * ax, joint_rot[8] * ax + 0.5 * h)
            for i, (ox, oy, _) in enumerate(hole_offsets):
                d = tuple(joint_rot[3 * j] * ox + joint_rot[3 * j + 1] * oy + axial[j] for j in range(3))
                d = (d[0] - ox, d[1] - oy, d[2])
                lengths[i] = lengths[i] + ops.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            rot = _matmul(rot, joint_rot)
            up = _apply(rot, (0.0, 0.0, 0.5 * h + s))
            pos = tuple(pos[i] + up[i] for i in range(3))
            disks.append(pos)
        return Kinematics(rotation=rot, translation=pos, tendon_lengths=tuple(lengths), disk_positions=tuple(disks))

    def elastic_energy(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Any:
        return self.joint_elastic_energy(self.joints(q), p, ops)

    def joint_elastic_energy(self, joints: Sequence[tuple[Any, Any, Any, Any]], p: Any, ops: Ops = NUMPY) -> Any:
        """:meth:`elastic_energy` from the joint values ``(v_x, v_y, s, tau)`` of joints 1..N."""
        par = self.split_parameters(p, self.n_tendons)
        n = self.vertebra_count
        energy = 0.0
        for vx, vy, s, tau in joints:
            energy = energy + par["kb"] * (vx * vx + vy * vy) + par["kc"] * s * s + par["kt"] * tau * tau
        return 0.5 * n * energy

    def stiffness_scale(self, p: Any) -> list[Any]:
        par = self.split_parameters(p, self.n_tendons)
        n = self.vertebra_count
        totals = [par["kb"], par["kb"], par["kc"], par["kt"]]
        return totals + [2.0 * n * k for k in totals] * (n - 1)

    def coordinates_from_bending_coordinates(self, b: Any) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        if b.ndim == 0 or b.shape[-1] != N_BENDING_COORDINATES:
            raise ValueError(f"bending coordinates must have shape (..., 4), got {b.shape}")
        out = np.zeros(b.shape[:-1] + (self.nq,))
        out[..., :N_BENDING_COORDINATES] = b
        return out

    def joint_profile(self, q: Any) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        joints = self.joints([q[..., i] for i in range(self.nq)])
        return np.stack([np.stack(j, axis=-1) for j in joints], axis=-2)
