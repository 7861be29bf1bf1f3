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

from cauto_opt.model.arc import pose_components
from cauto_opt.model.backbone import TENDON_BACKBONE_PARAMETERS, Capability, Kinematics, ParameterLayout
from cauto_opt.model.backend import NUMPY, Ops
from cauto_opt.model.segmented import Segment, SegmentedBackbone, apply3, matmul3

__all__ = ["Vertebrae"]


@dataclass(frozen=True)
class Vertebrae(SegmentedBackbone):
    """Chain of N rigid disks on spring joints (see the module docstring).

    The coordinates, the joint values (:meth:`joints`, :meth:`joint_matrix`), the uniform shape
    and the joint energy are the segmented backbone's (:class:`~cauto_opt.model.segmented.SegmentedBackbone`),
    a segment being a joint; the chain's own are its kinematics.
    """

    name: ClassVar[str] = "vertebrae"
    parameters: ClassVar[ParameterLayout] = TENDON_BACKBONE_PARAMETERS
    capabilities: ClassVar[frozenset[Capability]] = frozenset()
    deviation_prefix: ClassVar[str] = "d"

    def kinematics_of_joints(self, joints: Sequence[Segment], p: Any, ops: Ops = NUMPY) -> Kinematics:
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
            up = apply3(rot, (0.0, 0.0, 0.5 * h))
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
            rot = matmul3(rot, joint_rot)
            up = apply3(rot, (0.0, 0.0, 0.5 * h + s))
            pos = tuple(pos[i] + up[i] for i in range(3))
            disks.append(pos)
        return Kinematics(rotation=rot, translation=pos, tendon_lengths=tuple(lengths), disk_positions=tuple(disks))

    def joint_elastic_energy(self, joints: Sequence[Segment], p: Any, ops: Ops = NUMPY) -> Any:
        """:meth:`elastic_energy` from the joint values ``(v_x, v_y, s, tau)`` of joints 1..N.

        Public on the chain only: with :meth:`joint_matrix` and :meth:`kinematics_of_joints` it
        marks the model whose statics compile per joint (:func:`cauto_opt.model.statics.has_chain_structure`).
        """
        return self._segment_elastic_energy(joints, p, ops)
