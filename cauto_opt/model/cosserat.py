"""The Cosserat-rod backbone model: a Kirchhoff rod with piecewise-constant strain.

A continuous elastic backbone (a rod, a spring, a continuum robot's backbone) bends, twists and
stretches along its length; this model is that continuum, discretised as *piecewise-constant
strain* (Renda, Boyer, Dias, Seneviratne, IEEE T-RO 2018): M elements of reference length
``h = ell / M``, each with constant strain along it, so that each element is a helical segment in
closed form and the discretisation is exact for every strain field that is constant per element.

Rod (Kirchhoff: cross-sections stay normal to the centre line, no shear)
-----------------------------------------------------------------------
* Element k carries the strain ``(v_x, v_y, s, tau)`` integrated over its length: the bending
  vector v (the rotation of the element is about ``(-v_y, v_x, 0)`` of its lower cross-section,
  as the constant-curvature model's and the vertebra joint's bending rotations), the axial
  extension s [m] and the twist tau [rad]. Along the element the angular rate in the cross-section
  frame is the constant ``w / h`` with ``w = (-v_y, v_x, tau)``, the centre line stretches by
  ``1 + s / h``. So the cross-section frame at the element's end is ``exp([w])`` of the one at its
  start (Rodrigues) and the element's end lies at ``(h + s) V(w) e_z`` with
  ``V(w) = I + B(|w|) [w] + C(|w|) [w]^2``, ``A = sin x / x``, ``B = (1 - cos x) / x^2``,
  ``C = (x - sin x) / x^3`` (the left Jacobian of SO(3)): a helix, an arc when ``tau = 0``.
* Stiffness per unit length, matching how the other models read the design's keys for the whole
  backbone: ``EI = k_b ell``, ``EA = k_c ell``, ``GJ = k_t ell``. A uniform rod of length ell under a
  uniform bending vector u stores ``1/2 EI (u / ell)^2 ell = 1/2 k_b u^2``, the constant-curvature
  model's energy; per element ``1/2 (EI / h) |v|^2 = 1/2 M k_b |v|^2`` (likewise ``M k_c``,
  ``M k_t``), the vertebra chain's joint stiffness ``N k_b`` at ``N = M``.
* Tendons are routed continuously: tendon i runs in a channel at radius r and angle alpha_i of
  every cross-section (fixed in the cross-section frame, no friction). On an element its tangent
  in that frame is the constant ``(1 + s/h) e_z + (w / h) x o_i``, so its length over the element is
  ``sqrt((tau r)^2 + (h + s - (v_x r cos alpha_i + v_y r sin alpha_i))^2)`` exactly, a function of
  that element's strain only. Without twist this is ``h + s - v . o_i``: affine, so a rod under
  tendon loads alone takes a uniform strain, the constant-curvature arc (closed form, both models
  agree to round-off).
* Disk weights act at the design's disk positions: the N disks (``vertebra_count``) sit at arc
  positions ``k ell / N`` on the rod, which are the element ends (M = N, below); disk N is {S}. The
  carried mass is rigid with {S}.

Element count
-------------
``--model cosserat:N`` (and ``vertebra_count``) means what it means for every model: the design's
N vertebra disks, where their weights act and what the twin builds. The rod is cut into **M = N
elements**, one per disk spacing, so every disk is an element end and the rod has the vertebra
chain's number of coordinates (4 N) and cost. A finer rod is a larger N; with weighing disks
(``vertebra_mass_kg > 0``) that also adds disks, so refine a rod whose disks weigh by lowering
``vertebra_mass_kg`` in proportion (same total disk mass). The rod converges to the continuum as
``O(1/M^2)`` in the tip pose (the piecewise-constant strain is the midpoint rule of the continuum's
strain integral). The vertebra chain converges to the rod as ``O(1/N^2)`` as well
(``tests/test_cosserat.py`` measures both rates, the chain's on an axially stiff backbone; with
the design's axial stiffness the chain's tip also carries a small term of lower order, of the
opposite sign, that shows from N ~ 64 on: probably its axial slide, which sits above each joint
instead of along the segment).

Not modelled: shear. A shear-deformable (Timoshenko / full Cosserat) variant needs a shear stiffness
the design does not have and two more coordinates per element; at the slenderness of a torso
backbone shear is negligible against bending.

Coordinates
-----------
As the vertebra chain: ``q = (u_x, u_y, dl, dphi, d_1, ..., d_(M-1))``, the first four the totals
over the elements (the bending coordinates every model shares, see
:mod:`cauto_opt.model.backbone`), then the deviations ``d_k`` (4 values each, same order) of
elements 1..M-1 from the uniform share; element M takes the rest::

    element_k = (u_x, u_y, dl, dphi) / M + d_k   (k < M),   element_M = (...) / M - sum_k d_k.

The energy is separable in totals and deviations, so the stiffness of the totals is exactly
``k_b, k_b, k_c, k_t``; the uniform rod (all ``d_k = 0``) is a helix of the bending coordinates.
With twist the rod differs from the constant-curvature model (whose torsion turns the end frame of
a planar arc): the rod's bending direction turns with the cross-sections along it, as the chain's
joints do.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from cauto_opt.model.backbone import TENDON_BACKBONE_PARAMETERS, Capability, Kinematics, ParameterLayout
from cauto_opt.model.backend import NUMPY, Ops
from cauto_opt.model.segmented import Segment, SegmentedBackbone, apply3, matmul3

__all__ = ["Cosserat", "element_pose"]

#: |w|^2 [rad^2] below which A and B use their Taylor series (as the arc's; error below 3e-18).
_SERIES_SQ_AB = 1.0e-2
#: |w|^2 below which C = (1 - A) / |w|^2 uses its series: the difference 1 - A cancels for small
#: |w|, so the series covers |w| < 1 rad (ten terms: truncation error below 1e-22).
_SERIES_SQ_C = 1.0
#: Taylor coefficients in s = x^2 of A = sin x / x, B = (1 - cos x) / x^2, C = (x - sin x) / x^3.
_A_COEFFS = (1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0)
_B_COEFFS = (0.5, -1.0 / 24.0, 1.0 / 720.0, -1.0 / 40320.0, 1.0 / 3628800.0)


def _inverse_factorials(start: int, count: int) -> tuple[float, ...]:
    out, f = [], 1.0
    for k in range(1, start + 2 * count):
        f *= k
        if k >= start and (k - start) % 2 == 0:
            out.append((-1.0) ** ((k - start) // 2) / f)
    return tuple(out[:count])


_C_COEFFS = _inverse_factorials(3, 10)


def _series(s: Any, coeffs: tuple[float, ...]) -> Any:
    out = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        out = out * s + c
    return out


def _rotation_functions(s: Any, ops: Ops) -> tuple[Any, Any, Any]:
    """``A, B, C`` of ``s = |w|^2`` (see the module docstring), analytic at ``s = 0``."""
    small = s < _SERIES_SQ_AB
    safe = ops.where(small, 1.0, s)
    root = ops.sqrt(safe)
    sh, ch = ops.sin(0.5 * root), ops.cos(0.5 * root)
    a_exact = 2.0 * sh * ch / root
    a = ops.piecewise(small, lambda x: _series(x, _A_COEFFS), s, a_exact)
    b = ops.piecewise(small, lambda x: _series(x, _B_COEFFS), s, 2.0 * sh * sh / safe)
    small_c = s < _SERIES_SQ_C
    safe_c = ops.where(small_c, 1.0, s)
    root_c = ops.sqrt(safe_c)
    c = ops.piecewise(small_c, lambda x: _series(x, _C_COEFFS), s, (1.0 - ops.sin(root_c) / root_c) / safe_c)
    return a, b, c


def element_pose(vx: Any, vy: Any, s: Any, tau: Any, h: Any, ops: Ops = NUMPY) -> tuple[tuple[Any, ...], tuple[Any, Any, Any]]:
    """Pose of an element's end cross-section in the frame of its start (row-major 9-tuple, 3-tuple).

    Parameters
    ----------
    vx, vy, s, tau : array_like or casadi expressions, shape (...)
        The element's strain over its length: bending vector [rad], extension [m], twist [rad].
    h : float or expression
        Reference length of the element [m].
    """
    w1, w2, w3 = -vy, vx, tau
    sq = vx * vx + vy * vy + tau * tau
    a, b, c = _rotation_functions(sq, ops)
    # Rodrigues: R = I + A [w] + B (w w^T - |w|^2 I)
    rot = (
        1.0 + b * (w1 * w1 - sq), -a * w3 + b * w1 * w2, a * w2 + b * w1 * w3,
        a * w3 + b * w1 * w2, 1.0 + b * (w2 * w2 - sq), -a * w1 + b * w2 * w3,
        -a * w2 + b * w1 * w3, a * w1 + b * w2 * w3, 1.0 + b * (w3 * w3 - sq),
    )  # fmt: skip
    # (h + s) V(w) e_z: e_z + B w x e_z + C w x (w x e_z), with 1 - C |v|^2 = A + C tau^2
    length = h + s
    ct = c * tau
    trans = (length * (b * vx - ct * vy), length * (b * vy + ct * vx), length * (a + ct * tau))
    return rot, trans


@dataclass(frozen=True)
class Cosserat(SegmentedBackbone):
    """Kirchhoff rod of M = N piecewise-constant-strain elements (see the module docstring).

    The coordinates, the element strains (:meth:`joints`, :meth:`joint_matrix`, a segment being an
    element), the uniform shape and the element energy are the segmented backbone's
    (:class:`~cauto_opt.model.segmented.SegmentedBackbone`); the rod's own are its kinematics: each
    element a helical segment, each tendon's length over it in closed form.
    """

    name: ClassVar[str] = "cosserat"
    parameters: ClassVar[ParameterLayout] = TENDON_BACKBONE_PARAMETERS
    capabilities: ClassVar[frozenset[Capability]] = frozenset()
    deviation_prefix: ClassVar[str] = "e"

    @property
    def element_count(self) -> int:
        """Number M of rod elements: one per disk spacing (the design's ``vertebra_count``)."""
        return self.vertebra_count

    def kinematics_of_joints(self, joints: Sequence[Segment], p: Any, ops: Ops = NUMPY) -> Kinematics:
        """:meth:`kinematics` from the element strains ``(v_x, v_y, s, tau)`` of elements 1..M."""
        n_t = self.n_tendons
        par = self.split_parameters(p, n_t)
        h = par["ell"] / self.element_count
        r = par["radius"]
        offsets = [(r * ops.cos(a), r * ops.sin(a)) for a in par["angles"]]
        rot: tuple[Any, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        pos: tuple[Any, Any, Any] = (0.0, 0.0, 0.0)
        lengths: list[Any] = [0.0] * n_t
        disks = []
        for vx, vy, s, tau in joints:
            el_rot, el_trans = element_pose(vx, vy, s, tau, h, ops)
            axial = h + s
            twist_sq = tau * tau * r * r
            for i, (ox, oy) in enumerate(offsets):
                along = axial - (vx * ox + vy * oy)
                lengths[i] = lengths[i] + ops.sqrt(twist_sq + along * along)
            step = apply3(rot, el_trans)
            pos = tuple(pos[i] + step[i] for i in range(3))
            rot = matmul3(rot, el_rot)
            disks.append(pos)
        return Kinematics(rotation=rot, translation=pos, tendon_lengths=tuple(lengths), disk_positions=tuple(disks))
