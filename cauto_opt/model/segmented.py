"""The segmented backbone: N four-valued segments whose values are totals plus deviations.

The vertebra chain (:mod:`cauto_opt.model.vertebrae`, a segment is a spring joint) and the
Cosserat rod (:mod:`cauto_opt.model.cosserat`, a segment is a rod element of constant strain)
share their coordinates and their segment stiffness; this base holds that once. Each model adds
what is its own: how one segment moves its frame and the tendons (its kinematics).

Coordinates
-----------
``q = (u_x, u_y, dl, dphi, d_1, ..., d_(N-1))`` with N = ``vertebra_count`` segments: the first
four are the *totals* over the segments (total bending vector, total axial extension, total
twist: the bending coordinates every model shares, see :mod:`cauto_opt.model.backbone`), then the
deviations ``d_k`` (4 values each, in the same order) of segments 1..N-1 from the uniform share;
segment N takes the rest::

    segment_k = (u_x, u_y, dl, dphi) / N + d_k   (k < N),   segment_N = (...) / N - sum_k d_k.

Each segment's values are ``(v_x, v_y, s, tau)``: bending vector [rad], axial extension [m],
twist [rad]. All ``d_k = 0`` is the uniform shape of the bending coordinates.

Energy
------
Segment stiffness ``N k_b`` (both bending components), ``N k_c`` (extension), ``N k_t`` (twist):
N segments in series give the whole backbone's ``k_b, k_c, k_t``, the design's stiffness keys.
The energy is separable in totals and deviations (the cross terms cancel), so the stiffness of
the totals is exactly ``k_b, k_b, k_c, k_t`` and that of each deviation ``2 N`` times it.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cauto_opt.model.backbone import N_BENDING_COORDINATES, BackboneModel, CoordinateLayout, Kinematics
from cauto_opt.model.backend import NUMPY, Ops

__all__ = ["SegmentedBackbone", "matmul3", "apply3"]

#: Suffixes of a deviation's four coordinate names, in the order of the bending coordinates.
_COMPONENTS = ("ux", "uy", "dl", "dphi")
_TOTAL_NAMES = ("u_x", "u_y", "dl", "dphi")
_UNITS = ("rad", "rad", "m", "rad")

Segment = tuple[Any, Any, Any, Any]


def matmul3(a: tuple[Any, ...], b: tuple[Any, ...]) -> tuple[Any, ...]:
    """Product of two row-major 3x3 matrices given as 9-tuples (backend values)."""
    return tuple(sum(a[3 * i + k] * b[3 * k + j] for k in range(3)) for i in range(3) for j in range(3))


def apply3(a: tuple[Any, ...], v: tuple[Any, Any, Any]) -> tuple[Any, Any, Any]:
    """A row-major 3x3 matrix (9-tuple) times a 3-vector (backend values)."""
    return tuple(a[3 * i] * v[0] + a[3 * i + 1] * v[1] + a[3 * i + 2] * v[2] for i in range(3))


@dataclass(frozen=True)
class SegmentedBackbone(BackboneModel):
    """A backbone of ``vertebra_count`` segments in totals-plus-deviations coordinates (see the module docstring).

    A model subclasses it, names the prefix of its deviation coordinates and supplies
    :meth:`kinematics_of_joints`; the coordinates, the map to segment values, the segment energy
    and the uniform shape are this class's.
    """

    #: Prefix of the deviation coordinates' names: ``d`` gives ``d1_ux``, ``d1_uy``, ...
    deviation_prefix: ClassVar[str] = "d"

    # Description -------------------------------------------------------------------------------
    @property
    def layout(self) -> CoordinateLayout:
        names = list(_TOTAL_NAMES)
        units = list(_UNITS)
        for k in range(1, self.vertebra_count):
            names += [f"{self.deviation_prefix}{k}_{c}" for c in _COMPONENTS]
            units += _UNITS
        return CoordinateLayout(names=tuple(names), units=tuple(units))

    @property
    def spec(self) -> str:
        return f"{self.name}:{self.vertebra_count}"

    # Segment values: linear in the coordinates -------------------------------------------------
    def joints(self, q: Sequence[Any]) -> list[Segment]:
        """Segment values ``(v_x, v_y, s, tau)`` of segments 1..N from coordinates (backend values)."""
        n = self.vertebra_count
        totals = q[:N_BENDING_COORDINATES]
        dev = [q[N_BENDING_COORDINATES + 4 * k : N_BENDING_COORDINATES + 4 * k + 4] for k in range(n - 1)]
        out = [tuple(totals[c] / n + dev[k][c] for c in range(4)) for k in range(n - 1)]
        last = []
        for c in range(4):
            v = totals[c] / n
            for k in range(n - 1):
                v = v - dev[k][c]
            last.append(v)
        out.append(tuple(last))
        return out

    def joint_matrix(self) -> np.ndarray:
        """``T`` of shape (4 N, nq) with ``vec(segment values) = T q``: they are linear in the coordinates.

        Row ``4 (k - 1) + c`` is component c of segment k (:meth:`joints`). Statics use it to take
        derivatives in the segment values, where each tendon's length over a segment depends on
        that segment only.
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

    def joint_profile(self, q: Any) -> np.ndarray:
        """Per segment its values (bending vector x, y [rad], axial extension [m], twist [rad]), shape (..., N, 4)."""
        q = np.asarray(q, dtype=float)
        segments = self.joints([q[..., i] for i in range(self.nq)])
        return np.stack([np.stack(np.broadcast_arrays(*s), axis=-1) for s in segments], axis=-2)

    # The model ---------------------------------------------------------------------------------
    @abc.abstractmethod
    def kinematics_of_joints(self, joints: Sequence[Segment], p: Any, ops: Ops = NUMPY) -> Kinematics:
        """:meth:`kinematics` from the values ``(v_x, v_y, s, tau)`` of segments 1..N."""

    def kinematics(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Kinematics:
        return self.kinematics_of_joints(self.joints(q), p, ops)

    def _segment_elastic_energy(self, joints: Sequence[Segment], p: Any, ops: Ops = NUMPY) -> Any:
        """Elastic energy [J] from the segment values: each segment's springs are N times the backbone's.

        Private on purpose: the compiled chain statics recognise a chain by a public
        ``joint_elastic_energy`` (:func:`cauto_opt.model.statics.has_chain_structure`), which only
        the vertebra chain exposes.
        """
        par = self.split_parameters(p, self.n_tendons)
        energy = 0.0
        for vx, vy, s, tau in joints:
            energy = energy + par["kb"] * (vx * vx + vy * vy) + par["kc"] * s * s + par["kt"] * tau * tau
        return 0.5 * self.vertebra_count * energy

    def elastic_energy(self, q: Sequence[Any], p: Any, ops: Ops = NUMPY) -> Any:
        return self._segment_elastic_energy(self.joints(q), p, ops)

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
