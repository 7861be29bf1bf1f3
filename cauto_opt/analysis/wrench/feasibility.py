"""Wrench closure and wrench feasibility at given poses (batched), the per-pose analysis.

What "feasible" means
---------------------
A pose ``(theta, phi)`` is *feasible* for a load case iff

1. ``0 <= theta <= design.bending_angle_max_deg`` (beyond it: status ``OUTSIDE_WORKSPACE``;
   ``theta`` outside ``[0, 180)`` deg or NaN is an input error), and
2. for every wrench ``w`` of the required set (gravity of the carried mass plus the external box or
   polytope) there are tensions ``F_w`` in ``[F_min, F_max]^n`` that hold it -- the model's
   equilibrium ``K b + J_l^T F - J_pose^T w(b) = 0`` with ``(dl, dphi)`` following from its axial
   and torsion rows -- AND keep every tendon length ``l_i = ell + dl - theta r cos(phi - alpha_i -
   dphi)`` (the model's ``tendon_lengths``) within ``[tendon_length_min_m, tendon_length_max_m]``
   at that equilibrium elongation ``dl`` and torsion ``dphi``.

Tensions compress the backbone (``dl ~ -(sum F + load_z) / k_c``), so the stroke limits are linear
constraints on the tensions: the tendon on the inside of the bend is shortened by both the bending
and the compression, and high tensions can make a geometrically reachable pose infeasible.

How it is evaluated
-------------------
A fixed point finds each equilibrium: the passive coordinates (``dl``, ``dphi`` and any shape
coordinates) from their rows at the current tensions -> structure linearised there
(:func:`~.structure.pose_structure`: the passive rows eliminated, so ``A``, ``m_0``, ``B`` describe
the bending rows with the deflections following the tensions and the wrench, and ``S_F``, ``S_w``
the tendon lengths) -> optimal tensions -> repeat until the tensions settle. At convergence the
tensions are the exact KKT point of "minimise ``||F - F_ref||^2`` subject to the full equilibrium,
the tension and the length limits" at this bending target (with the default ``F_ref = 0`` the
tensions the inverse statics commands). They come from the semismooth Newton of
:func:`~.certificate.box_qp_tensions` where no length limit binds, else from the enumeration QP of
:mod:`.exact_lp` (Clarabel beyond ``exact_lp.MAX_TENDONS`` tendons).

:attr:`VertexModel.EXACT` (the default): every vertex of the required set runs its own fixed point
(its own equilibrium and optimal tensions, so its stroke check is exact too), started from the
nominal equilibrium's first-order prediction (:func:`_vertex_predictor`, which only saves passes);
the margins are the smallest over the vertices. :attr:`VertexModel.LINEARISED` (``--approximate``,
labelled in every output): the set enters linearly about the nominal equilibrium, ``A F_w = m_0 +
B w`` and ``l = l_0 + S_F (F_w - F_0) + S_w w`` (its error against exact: README and
``tests/test_wrench.py``).

Verdict and margins (:attr:`FeasibilityMethod.CLOSED_FORM`, default): the zonotope certificate
(:mod:`.certificate`, tension limits only, exact) gives the capacity margin and the tension-only
margin; where a length row may bind (an interval bound over the tension box says whether) the exact
enumeration LP of :mod:`.exact_lp` gives the margin. :attr:`FeasibilityMethod.CLARABEL` solves
that LP by Clarabel (reference). The *tension margin* ``t`` [N] is the largest ``t`` with tensions in
``[F_min + t, F_max - t]`` and lengths in ``[l_min + t / k_c, l_max - t / k_c]`` (one newton of
margin = one newton of backbone compression); ``t >= 0`` iff feasible. Where no tensions satisfy
every limit for some vertex (an infeasible pose) its equilibrium is taken at the tensions clipped to
the limits, so the negative margin is an estimate (``tension_margin_exact`` False). The *capacity
margin* [N m] is the zonotope's (tension limits only). :class:`StrokeCheck` ``IGNORE`` drops the
length limits. Ties (values within ``certificate.TIE_RTOL``: mirror-symmetric poses) are broken by
the first tied facet, basis or vertex, and the binding limits are the union over the tied ones.

The per-problem loops of the exact path (fixed points, predictor, verdict, closure) run compiled
for the constant-curvature model (:mod:`.kernel`), the same algorithm step for step; the numpy
functions here are the reference, the fallback for the branches the compiled loop flags and the
path for other models.

Reported constraint names number the tendons from 1, as the IK: ``active`` are the limits active at
the reported tensions (``"tension_min[1]"``, ``"tendon_length_min[1]"``, ...); ``limiting_facet``
the tension limits of the facet of the available set nearest the required set (what the capacity
margin measures against), which need not be active at the reported tensions.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from cauto_opt.analysis.wrench.certificate import (
    ZonotopeCertificate,
    box_qp_tensions,
    first_tied,
    gram2,
    length_range_over_box,
    singular_values2,
    solve2,
    zonotope_certificate,
    zonotope_vertices,
)
from cauto_opt.analysis.wrench.exact_lp import MAX_TENDONS, constraint_names, margin_lp, min_norm_qp
from cauto_opt.analysis.wrench.kernel import (
    FLAG_CLOSURE,
    FLAG_CONVERGED,
    FLAG_FALLBACK,
    FLAG_NEEDS_LP,
    FLAG_NOT_HELD,
    SOURCES,
    Kernel,
    kernel_for,
)
from cauto_opt.analysis.wrench.problem import (
    THETA_LIMIT_TOL_RAD,
    FeasibilityMethod,
    FeasibilitySettings,
    FeasibilityStatus,
    LoadCase,
    StrokeCheck,
    TensionSource,
    VertexModel,
    check_angles,
)
from cauto_opt.analysis.wrench.solver import LengthRows, solve_tension_distribution, solve_tension_margin
from cauto_opt.analysis.wrench.structure import (
    PoseStructure,
    axial_torsional_equilibrium,
    elastic_passive_stiffness,
    pose_structure,
    wrench_closure,
)
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import Design
from cauto_opt.model.kinematics import bending_coordinates_from_configuration
from cauto_opt.model.statics import Load
from cauto_opt.model.tolerances import (
    CLARABEL_FIXED_POINT_TOL_N,
    EXACT_QP_FIXED_POINT_TOL_N,
    FIXED_POINT_MAX_ITER,
    FIXED_POINT_TOL_N,
    LENGTH_TOL_M,
    NOT_HOLDABLE_ITER,
    QP_BOUND_RELAX_N,
    SOURCE_SWITCH_FIXED_POINT_TOL_N,
)

__all__ = [
    "WrenchFeasibility",
    "WrenchFeasibilityBatch",
    "constraint_labels",
    "wrench_feasibility",
    "wrench_feasibility_batch",
]

# The fixed point's iteration limits and stopping rules (FIXED_POINT_MAX_ITER, FIXED_POINT_TOL_N,
# the per-source tolerances, NOT_HOLDABLE_ITER), QP_BOUND_RELAX_N and LENGTH_TOL_M are shared with
# the compiled loop (:mod:`.kernel`): :mod:`cauto_opt.model.tolerances` defines them.
#: A tension within this much of a limit [N], a tendon length within this much of a limit [m],
#: is reported as active.
ACTIVE_TOL_N = 1e-7
ACTIVE_TOL_M = 1e-9
#: A length-row shortfall must exceed this [N of compression] to certify infeasibility; vertex
#: tensions may exceed the limits by this much (round-off of the 2 x 2 solves).
SHORTFALL_TOL_N = 1e-9


@dataclass(frozen=True)
class _Limits:
    lo: float
    hi: float
    ref: float
    l_min: float
    l_max: float
    scale: float  # [N/m]: length rows in newtons of backbone compression
    check_lengths: bool = True


def constraint_labels(tension_row: np.ndarray, length_row: np.ndarray | None = None) -> tuple[str, ...]:
    """Constraint names (tendons numbered from 1, as the IK) of one row of limit codes.

    ``tension_row`` (n,): +1 at ``F_max`` -> ``"tension_max[i]"``, -1 at ``F_min`` ->
    ``"tension_min[i]"``; ``length_row`` (n,): +1 -> ``"tendon_length_max[i]"``, -1 ->
    ``"tendon_length_min[i]"``; 0 -> nothing.
    """
    out = []
    for name, row in (("tension", tension_row), ("tendon_length", length_row)):
        if row is None:
            continue
        for i, code in enumerate(row):
            if code > 0:
                out.append(f"{name}_max[{i + 1}]")
            elif code < 0:
                out.append(f"{name}_min[{i + 1}]")
    return tuple(out)


@dataclass(frozen=True)
class WrenchFeasibilityBatch:
    """Per-pose results for k poses and one load case.

    Attributes
    ----------
    theta_rad, phi_rad : ndarray, shape (k,)
        Poses asked for [rad].
    feasible : ndarray of bool, shape (k,)
        ``theta <= theta_max`` and tensions in [F_min, F_max] exist that hold every wrench of the
        required set with every tendon length in [l_min, l_max] (module docstring).
    in_workspace : ndarray of bool, shape (k,)
        ``theta <= design.bending_angle_max_deg``.
    wrench_closure : ndarray of bool, shape (k,)
        See :func:`~cauto_opt.analysis.wrench.structure.wrench_closure`.
    capacity_margin : ndarray, shape (k,)
        [N m], see :mod:`~cauto_opt.analysis.wrench.certificate`: the tension limits only (the
        stroke limits are not in it); ``< 0`` implies infeasible.
    tension_margin_N : ndarray, shape (k,)
        [N]; >= 0 iff feasible (apart from ``in_workspace``). The largest ``t`` such that every
        required wrench is held with tensions in ``[F_min + t, F_max - t]`` and tendon lengths in
        ``[l_min + t/k_c, l_max - t/k_c]`` (module docstring); where
        ``tension_margin_exact`` is False, a certified lower bound (>= 0) on it.
    tension_margin_exact : ndarray of bool, shape (k,)
        Whether ``tension_margin_N`` is the exact margin (see above). False where no tensions
        satisfy every limit for some vertex (tension source ``NONE``: an infeasible pose) or its
        fixed point did not converge: the negative margin is then an estimate, its equilibrium
        taken at tensions clipped to the limits.
    stroke_limited : ndarray of bool, shape (k,)
        The tension limits alone would hold the required set; the tendon-length limits do not.
    tensions_N : ndarray, shape (k, n)
        Optimal tension distribution for the nominal load (NaN where it cannot be held) [N].
    tendon_lengths_m : ndarray, shape (k, n)
        Tendon lengths at the nominal equilibrium with those tensions [m] (NaN likewise).
    tension_active, length_active : ndarray of int, shape (k, n)
        Limits active at the reported tensions: +1 at the upper limit, -1 at the lower, 0 free.
    limiting_facet : ndarray of int, shape (k, n)
        Tension limits of the facet of the available set nearest the required set (+1 F_max,
        -1 F_min, 0 free): what limits the capacity margin, not a property of the reported tensions.
    bending_coordinates : ndarray, shape (k, 4)
        Nominal equilibrium ``(u_x, u_y, dl, dphi)`` [rad, rad, m, rad].
    coordinates : ndarray, shape (k, nq)
        All coordinates of the design's backbone model at the nominal equilibrium (the bending
        coordinates, then any shape coordinates).
    tension_source : ndarray of object, shape (k,)
        :class:`TensionSource` per pose.
    fixed_point_converged : ndarray of bool, shape (k,)
    structure : PoseStructure
        Linearised structure at the nominal equilibrium (also with ``VertexModel.EXACT``).
    deviations : ndarray, shape (k, 2, v)
        Linearised required bending-force deviations ``B w_v`` of the external set [N m].
    tension_limits_N : tuple of float
        ``(F_min, F_max)`` used.
    length_rows : LengthRows
        The tendon-length limits as linear constraints on the tensions used for the verdict
        (with the wrench set's direct effect on the lengths, see module docstring); with
        ``VertexModel.EXACT`` those of the worst vertex's equilibrium.
    binding : ndarray of bool, shape (k, 4n)
        The limits that set the tension margin (rows of :func:`~.exact_lp.constraint_names`:
        tension max, tension min, tendon length max, tendon length min of tendons 1..n), at the
        worst vertex; see :meth:`binding_labels`.
    vertex_model : VertexModel
        ``EXACT`` (each vertex its own equilibrium) or ``LINEARISED`` (an approximation).
    worst_wrench : ndarray, shape (k, 6)
        The external wrench of the vertex with the smallest tension margin (NaN when linearised).
    vertex_structure_matrix, vertex_required : ndarray, shape (k, v, 2, n), (k, v, 2)
        Structure matrix and required bending force of every vertex problem (per vertex at its own
        equilibrium when exact; the linearised set's planar vertices otherwise).
    vertex_length_rows : LengthRows or None
        Tendon-length rows of every vertex problem, ``k v`` of them, vertex index fastest (exact);
        None when linearised (the rows are common, :attr:`length_rows`).
    """

    theta_rad: np.ndarray
    phi_rad: np.ndarray
    feasible: np.ndarray
    in_workspace: np.ndarray
    wrench_closure: np.ndarray
    capacity_margin: np.ndarray
    tension_margin_N: np.ndarray
    tension_margin_exact: np.ndarray
    stroke_limited: np.ndarray
    tensions_N: np.ndarray
    tendon_lengths_m: np.ndarray
    tension_active: np.ndarray
    length_active: np.ndarray
    limiting_facet: np.ndarray
    bending_coordinates: np.ndarray
    coordinates: np.ndarray
    tension_source: np.ndarray
    fixed_point_converged: np.ndarray
    structure: PoseStructure
    deviations: np.ndarray
    tension_limits_N: tuple[float, float]
    length_rows: LengthRows
    binding: np.ndarray
    vertex_model: VertexModel
    worst_wrench: np.ndarray
    vertex_structure_matrix: np.ndarray
    vertex_required: np.ndarray
    vertex_length_rows: LengthRows | None = None

    @property
    def approximate(self) -> bool:
        """Whether verdicts and margins come from an approximation (:attr:`VertexModel.LINEARISED`)."""
        return self.vertex_model is not VertexModel.EXACT

    def binding_labels(self, i: int) -> tuple[str, ...]:
        """Limits that set the tension margin at pose ``i`` (``"tension_max[1]"``, ``"tendon_length_min[3]"``,
        ...; ``"bending_limit"`` beyond the design's bending angle)."""
        names = constraint_names(self.tensions_N.shape[1])
        out = tuple(nm for nm, b in zip(names, self.binding[i], strict=True) if b)
        return out if self.in_workspace[i] else ("bending_limit",) + out

    def binding_label_array(self) -> np.ndarray:
        """``"+".join(binding_labels(i))`` for every pose, object array (k,): one label per distinct
        pattern of binding rows (a map has a few dozen), not one per pose."""
        k = self.binding.shape[0]
        codes = self.binding.astype(np.int64) @ (np.int64(1) << np.arange(self.binding.shape[1], dtype=np.int64))
        codes = codes * 2 + ~self.in_workspace
        uniq, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
        labels = np.array(["+".join(self.binding_labels(int(i))) for i in first], dtype=object)
        return labels[inverse.reshape(k)] if k else np.array([], dtype=object)

    @property
    def status(self) -> np.ndarray:
        """:class:`FeasibilityStatus` per pose, shape (k,)."""
        out = np.where(self.feasible, FeasibilityStatus.FEASIBLE, FeasibilityStatus.INFEASIBLE)
        out = np.where(self.wrench_closure, out, FeasibilityStatus.NO_WRENCH_CLOSURE)
        return np.where(self.in_workspace, out, FeasibilityStatus.OUTSIDE_WORKSPACE)


@dataclass(frozen=True)
class WrenchFeasibility:
    """Result at one pose (see :class:`WrenchFeasibilityBatch` for the fields).

    Attributes
    ----------
    feasible, wrench_closure, stroke_limited, tension_margin_exact : bool
    capacity_margin : float
        [N m].
    tension_margin_N : float
        [N].
    tensions_N : tuple of float, shape (n,)
        [N] (NaN if the nominal load cannot be held).
    tendon_lengths_m : tuple of float, shape (n,)
        [m] (NaN likewise).
    active : tuple of str
        Limits active at the reported tensions, e.g. ``("tension_min[3]", "tendon_length_min[1]")``.
    limiting_facet : tuple of str
        Tension limits of the facet that sets the capacity margin, e.g. ``("tension_max[1]", "tension_min[3]")``.
    status : FeasibilityStatus
    tension_source : TensionSource
    bending_coordinates : tuple of float, shape (4,)
        [rad, rad, m, rad].
    configuration : tuple of float, shape (4,)
        ``(theta, phi, dl, dphi)`` [rad, rad, m, rad].
    binding : tuple of str
        Limits that set the tension margin, e.g. ``("tension_max[1]", "tendon_length_min[3]")``
        (``"bending_limit"`` first beyond the design's bending angle).
    approximate : bool
        True with ``VertexModel.LINEARISED``.
    worst_wrench : tuple of float, shape (6,)
        External wrench of the vertex with the smallest margin (NaN when linearised).
    """

    feasible: bool
    wrench_closure: bool
    stroke_limited: bool
    capacity_margin: float
    tension_margin_N: float
    tension_margin_exact: bool
    tensions_N: tuple[float, ...]
    tendon_lengths_m: tuple[float, ...]
    active: tuple[str, ...]
    limiting_facet: tuple[str, ...]
    status: FeasibilityStatus
    tension_source: TensionSource
    bending_coordinates: tuple[float, ...]
    configuration: tuple[float, ...]
    binding: tuple[str, ...] = ()
    approximate: bool = False
    worst_wrench: tuple[float, ...] = ()


def _length_rows(s: PoseStructure, lim: _Limits, wrench_low: np.ndarray | None = None, wrench_high: np.ndarray | None = None) -> LengthRows:
    """``l_min <= l_0 + S_F (F - F_0) + S_w dw <= l_max`` as rows on F, for the worst ``S_w dw`` of the set.

    ``wrench_low``/``wrench_high`` (k, n): smallest/largest direct length change over the wrench
    set [m] (None: nominal load only).
    """
    if not lim.check_lengths:
        k, n = s.tendon_lengths.shape
        return LengthRows(np.zeros((k, n, n)), np.full((k, n), -np.inf), np.full((k, n), np.inf))
    base = s.tendon_lengths - np.einsum("kij,kj->ki", s.length_sensitivity, s.linearisation_tensions)
    low = lim.l_min - base - (0.0 if wrench_low is None else wrench_low)
    high = lim.l_max - base - (0.0 if wrench_high is None else wrench_high)
    return LengthRows(lim.scale * s.length_sensitivity, lim.scale * low, lim.scale * high)


def _coordinates(design: Design, bending: np.ndarray, passive: np.ndarray) -> np.ndarray:
    """Model coordinates (k, nq) from the bending vector (k, 2) and the passive coordinates (k, p)."""
    layout = bind_model(design).layout
    q = np.empty((bending.shape[0], layout.nq))
    q[:, layout.bending], q[:, layout.passive] = bending, passive
    return q


def _rows_or_none(rows: LengthRows, idx: np.ndarray, lim: _Limits) -> LengthRows | None:
    return rows.take(idx) if lim.check_lengths else None


def _rank2(a: np.ndarray) -> np.ndarray:
    return singular_values2(a)[:, -1] > 0.0


def _margin(a: np.ndarray, m: np.ndarray, lim: _Limits, rows: LengthRows | None, upper: np.ndarray | None = None,
            with_binding: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Exact tension margin of one required bending force per problem (:func:`~.exact_lp.margin_lp`;
    the Clarabel LP for more than ``MAX_TENDONS`` tendons or where the enumeration finds no basis).
    With ``with_binding`` also the binding rows (k, 4n) (``exact_lp.constraint_names`` order)."""
    k, _, n = a.shape
    if n <= MAX_TENDONS:
        t, bind = margin_lp(a, m, lim.lo, lim.hi, *((rows.rows, rows.low, rows.high) if rows is not None else ()), upper=upper)
    else:
        t, bind = np.full(k, np.nan), np.zeros((k, 4 * n), dtype=bool)
    redo = np.flatnonzero(np.isnan(t))
    if redo.size:
        t[redo] = solve_tension_margin(a[redo], m[redo], np.zeros((redo.size, 2, 1)), lim.lo, lim.hi,
                                       rows.take(redo) if rows is not None else None)  # fmt: skip
    return (t, bind) if with_binding else t


def _nominal_tensions(s: PoseStructure, lim: _Limits, rows: LengthRows, mu_start: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Optimal nominal tensions: semismooth Newton (exact) where the lengths do not bind, Clarabel QP
    with the length rows where they do and the nominal load is holdable.

    ``mu_start`` (k, 2): warm start of the semismooth Newton's multipliers (e.g. the previous
    pass's). Returns tensions (k, n) used for the deflections (within the tension limits), the
    reported tensions (NaN where not holdable), the source per pose and the multipliers (k, 2).
    """
    a, m0 = s.structure_matrix, s.required_nominal
    f, conv, mu = box_qp_tensions(a, m0, lim.ref, lim.lo, lim.hi, mu_start=mu_start, return_multipliers=True)
    sf = np.einsum("kij,kj->ki", rows.rows, f)
    tol = max(lim.scale * LENGTH_TOL_M, QP_BOUND_RELAX_N)  # the QP below relaxes the rows by as much
    cert = conv & np.all((sf >= rows.low - tol) & (sf <= rows.high + tol), axis=1)
    source = np.where(cert, TensionSource.CLOSED_FORM, TensionSource.NONE).astype(object)
    holdable = cert.copy()
    rest = np.flatnonzero(~cert)
    if rest.size:
        t_zon = zonotope_certificate(a[rest], m0[rest], np.zeros((rest.size, 2, 1)), lim.lo, lim.hi).tension_margin
        keep = _rank2(a[rest]) & (t_zon >= -0.5 * QP_BOUND_RELAX_N)
        rest, t_zon = rest[keep], t_zon[keep]
    if rest.size:
        sub_rows = _rows_or_none(rows, rest, lim)
        t0 = _margin(a[rest], m0[rest], lim, sub_rows, t_zon)
        idx = rest[t0 >= -0.5 * QP_BOUND_RELAX_N]
        if idx.size:
            r = rows.take(idx)
            relaxed = LengthRows(r.rows, r.low - QP_BOUND_RELAX_N, r.high + QP_BOUND_RELAX_N) if lim.check_lengths else None
            lo_r, hi_r = lim.lo - QP_BOUND_RELAX_N, lim.hi + QP_BOUND_RELAX_N
            if a.shape[2] <= MAX_TENDONS:
                fq, ok = min_norm_qp(a[idx], m0[idx], lim.ref, lo_r, hi_r, *((relaxed.rows, relaxed.low, relaxed.high) if relaxed else ()))
                if not np.all(ok):  # round-off at the very edge: the interior-point QP decides
                    bad = np.flatnonzero(~ok)
                    fq[bad] = solve_tension_distribution(a[idx[bad]], m0[idx[bad]], lim.ref, lo_r, hi_r, relaxed.take(bad) if relaxed else None)
                f[idx] = fq
            else:
                f[idx] = solve_tension_distribution(a[idx], m0[idx], lim.ref, lo_r, hi_r, relaxed)
            source[idx] = TensionSource.EXACT_QP if a.shape[2] <= MAX_TENDONS else TensionSource.CLARABEL
            holdable[idx] = True
    used = np.clip(f, lim.lo, lim.hi)
    reported = np.where(holdable[:, None], used, np.nan)
    return used, reported, source, mu


def _predict_passive(s: PoseStructure, q: np.ndarray, f_new: np.ndarray) -> np.ndarray:
    """The next pass's start: the passive coordinates ``q`` (k, p) of the equilibrium at the
    linearisation's tensions moved by their first-order response to the new tensions,
    ``q + dq/dF (F_new - F_0)`` (unchanged where that is not finite). The converged point is the
    same; the chord iterations start within the second-order error of the tension change."""
    dq = np.einsum("kpi,ki->kp", s.passive_tension_sensitivity, f_new - s.linearisation_tensions)
    return np.where(np.all(np.isfinite(dq), axis=1, keepdims=True), q + dq, q)


@dataclass(frozen=True)
class _Equilibrium:
    structure: PoseStructure
    used: np.ndarray
    reported: np.ndarray
    source: np.ndarray
    backbone_stiffness: np.ndarray
    converged: np.ndarray
    multipliers: np.ndarray  # (k, 2) of the last tension QP (warm starts)
    closure: np.ndarray | None = None  # (k,) wrench closure where the compiled loop decided it


def _fixed_point(design: Design, bending: np.ndarray, start: np.ndarray, load: Load | np.ndarray, lim: _Limits,
                 f_start: np.ndarray | None = None, mu_start: np.ndarray | None = None,
                 stiffness_start: np.ndarray | None = None) -> _Equilibrium:  # fmt: skip
    """Deflections from rows 3-4 -> structure linearised there -> optimal tensions -> repeat.

    ``bending`` (k, 2) [rad], ``start`` (k, p) initial passive coordinates (``layout.passive``:
    dl, dphi and any shape coordinates), ``load`` one Load or (k, 13) vectors, ``f_start`` (k, n)
    initial tensions (default ``F_ref`` clipped to the limits), ``mu_start`` (k, 2) initial
    multipliers of the tension QP (a warm start only; NaN: none), ``stiffness_start`` (k, p, p)
    the passive tangent stiffness the first pass's chord iterations use (default: the bare
    backbone's). At convergence the tensions are optimal for the linearisation at themselves: the
    KKT point of the full problem (the one the inverse statics solves at this bending target).
    """
    k, n = bending.shape[0], design.n_tendons
    n_passive = start.shape[1]
    per_pose = not isinstance(load, Load)
    q = np.array(start, dtype=float)
    f = np.full((k, n), float(np.clip(lim.ref, lim.lo, lim.hi))) if f_start is None else np.clip(f_start, lim.lo, lim.hi)
    parts: dict[str, np.ndarray] = {}
    reported_all = np.full((k, n), np.nan)
    source_all = np.full(k, TensionSource.NONE, dtype=object)
    kblock = np.zeros((k, n_passive, n_passive))
    converged = np.zeros(k, dtype=bool)
    mu = np.full((k, 2), np.nan) if mu_start is None else np.array(mu_start, dtype=float)
    active = np.arange(k)
    # The passive equilibrium runs residual-only (chord) iterations with the tangent stiffness of
    # the previous linearisation (first pass: the bare backbone's), one Jacobian per pass, from the
    # previous equilibrium moved by its first-order response to the new tensions (_predict_passive).
    guess = np.broadcast_to(elastic_passive_stiffness(design) if stiffness_start is None else stiffness_start, (k, n_passive, n_passive))
    prev_source = np.full(k, TensionSource.NONE, dtype=object)
    for it in range(FIXED_POINT_MAX_ITER):
        ld = load[active] if per_pose else load
        q_new, _, _ = axial_torsional_equilibrium(design, bending[active], f[active], ld, start=q[active], stiffness_guess=guess[active])
        q[active] = q_new
        sub = pose_structure(design, _coordinates(design, bending[active], q_new), f[active], ld)
        kb = sub.passive_stiffness
        if it == 0:
            guess = np.array(guess)
        guess[active] = kb
        used, reported, source, mu[active] = _nominal_tensions(sub, lim, _length_rows(sub, lim), mu[active])
        for fld in dataclasses.fields(PoseStructure):
            val = getattr(sub, fld.name)
            if val is None:
                continue
            if fld.name not in parts:
                parts[fld.name] = np.zeros((k,) + val.shape[1:])
            parts[fld.name][active] = val
        reported_all[active], source_all[active], kblock[active] = reported, source, kb
        change = np.max(np.abs(used - f[active]), axis=1)
        q[active] = _predict_passive(sub, q_new, used)
        f[active] = used
        tol = np.where(source == TensionSource.CLARABEL, CLARABEL_FIXED_POINT_TOL_N,
                       np.where(source == TensionSource.EXACT_QP, EXACT_QP_FIXED_POINT_TOL_N, FIXED_POINT_TOL_N))  # fmt: skip
        # An optimum within the QP's relaxation of a length limit can alternate between the two
        # sources (the closed form accepts it, the QP clips it to the relaxed row).
        exact_pair = np.isin(source, (TensionSource.CLOSED_FORM, TensionSource.EXACT_QP)) & np.isin(
            prev_source[active], (TensionSource.CLOSED_FORM, TensionSource.EXACT_QP))
        tol = np.where(exact_pair & (source != prev_source[active]), SOURCE_SWITCH_FIXED_POINT_TOL_N, tol)
        done = change <= tol
        prev_source[active] = source
        converged[active[done]] = True
        done |= (source == TensionSource.NONE) & (it + 1 >= NOT_HOLDABLE_ITER)
        active = active[~done]
        if active.size == 0:
            break
    # Each pose's structure is linearised at the tensions of its last pass, its reported tensions
    # are the optimum of that linearisation (equal to within FIXED_POINT_TOL_N when converged).
    return _Equilibrium(PoseStructure(**parts), f, reported_all, source_all, kblock, converged, mu)


@dataclass(frozen=True)
class _Verdict:
    capacity_margin: np.ndarray
    tension_margin: np.ndarray
    margin_exact: np.ndarray
    feasible: np.ndarray
    stroke_limited: np.ndarray
    limiting_facet: np.ndarray
    binding: np.ndarray  # (k, 4n) rows that set the tension margin (exact_lp.constraint_names)


def _facet_rows(cert: ZonotopeCertificate) -> np.ndarray:
    """The tension rows binding the certificate's tension margin (every tied facet) as binding rows (k, 4n)."""
    k, n2 = cert.tension_binding.shape
    out = np.zeros((k, 2 * n2), dtype=bool)
    out[:, :n2] = cert.tension_binding
    return out


def _single_wrench_verdict(s: PoseStructure, rows: LengthRows, lim: _Limits, method: FeasibilityMethod) -> _Verdict:
    """Exact verdict and margins of one required bending force per problem (each vertex at its own equilibrium).

    The zonotope certificate gives the capacity margin and the tension-only margin ``t_z`` (exact).
    Where every tension in the (widened) box keeps every length at least ``t_z`` inside its
    limits, ``t_z`` is the combined margin; elsewhere the exact LP (:func:`_margin`) decides.
    """
    a, m0 = s.structure_matrix, s.required_nominal
    k, _, n = a.shape
    cert = zonotope_certificate(a, m0, np.zeros((k, 2, 1)), lim.lo, lim.hi)
    rho, t = cert.capacity_margin, cert.tension_margin.copy()
    binding = _facet_rows(cert)
    idx = np.flatnonzero(_needs_length_lp(_rank2(a), t, rows, lim, method))
    if idx.size and method is not FeasibilityMethod.CLARABEL:
        # where the tension-only optimum (on its facet) keeps every length row, t_z is the margin
        idx = idx[~_facet_point_keeps_lengths(a[idx], m0[idx], cert.tension_facet[idx], t[idx], rows.take(idx), lim)]
    if idx.size:
        sub_rows = _rows_or_none(rows, idx, lim)
        if method is FeasibilityMethod.CLARABEL:
            t[idx] = solve_tension_margin(a[idx], m0[idx], np.zeros((idx.size, 2, 1)), lim.lo, lim.hi, sub_rows)
            _, bind = _margin(a[idx], m0[idx], lim, sub_rows, t[idx], with_binding=True)
        else:
            t[idx], bind = _margin(a[idx], m0[idx], lim, sub_rows, t[idx], with_binding=True)
        binding[idx] = bind
    feasible = t >= 0.0
    return _Verdict(rho, t, np.ones(k, dtype=bool), feasible, (rho >= 0.0) & ~feasible, cert.limiting_facet, binding)


def _facet_point_keeps_lengths(a: np.ndarray, m: np.ndarray, facet: np.ndarray, t: np.ndarray, rows: LengthRows, lim: _Limits) -> np.ndarray:
    """Whether the tensions on the zonotope's tension facet at margin ``t`` satisfy every length row
    with margin ``t``: then ``t`` (an upper bound of the margin with the length rows, the optimum
    without them) is attained, so it is the margin with them (no enumeration needed).

    On the facet the tendons with a non-zero code sit at ``F_max - t`` / ``F_min + t``; with exactly
    one free tendon (code 0) its tension follows from ``A F = m``. Other cases (several free
    tendons: the optimal tensions are not unique) answer False, as do rows violated by any amount.
    """
    k, _, n = a.shape
    ar = np.arange(k)
    tt = t[:, None]
    free = facet == 0
    one = np.sum(free, axis=1) == 1
    i = np.argmax(free, axis=1)
    f = np.where(facet > 0, lim.hi - tt, lim.lo + tt)
    f[ar, i] = 0.0
    ai = a[ar, :, i]  # (k, 2)
    rest = m - np.einsum("kdi,ki->kd", a, f)
    norm2 = np.sum(ai * ai, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        fi = np.sum(ai * rest, axis=1) / norm2
    f[ar, i] = fi
    resid = np.max(np.abs(m - np.einsum("kdi,ki->kd", a, f)), axis=1)
    scale = np.sqrt(norm2) * max(abs(lim.hi), 1.0)
    lengths = np.einsum("kij,kj->ki", rows.rows, f)
    with np.errstate(invalid="ignore"):
        ok = one & np.isfinite(fi) & (fi >= lim.lo + t) & (fi <= lim.hi - t) & (resid <= 1e-12 * scale)
        ok &= np.all((lengths - rows.low >= t[:, None]) & (rows.high - lengths >= t[:, None]), axis=1)
    return ok


def _needs_length_lp(rank: np.ndarray, t: np.ndarray, rows: LengthRows, lim: _Limits, method: FeasibilityMethod) -> np.ndarray:
    """Poses whose margin the tension certificate cannot settle: a length row may bind below ``t``.

    Every full-rank pose with :attr:`FeasibilityMethod.CLARABEL`; otherwise those where the tendon
    lengths over the tension box (shrunk by a negative margin) can reach a length limit.
    """
    if method is FeasibilityMethod.CLARABEL:
        return rank
    if not lim.check_lengths:
        return np.zeros(t.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        t_fin = np.where(np.isfinite(t), np.minimum(t, 0.0), 0.0)
        low_w, high_w = length_range_over_box(rows.rows, lim.lo + t_fin, lim.hi - t_fin)
        return rank & ~(np.min(np.minimum(low_w - rows.low, rows.high - high_w), axis=1) >= t)


def _verdict(s: PoseStructure, dev: np.ndarray, lp_dev: np.ndarray, rows: LengthRows, lim: _Limits, method: FeasibilityMethod) -> _Verdict:
    """Verdict and margins of the linearised required set (:attr:`VertexModel.LINEARISED`, an approximation).

    The zonotope certificate (tension limits) and, where a length row may bind, the exact LP of the
    *linearised* problem: one tension vector per vertex of the set's planar image ``lp_dev``, the
    length rows common (worst direct effect of the set, module docstring). The margins are exact
    for that linearised problem; its error against :attr:`VertexModel.EXACT` is documented in the
    README.
    """
    k, _, n = s.structure_matrix.shape
    cert = zonotope_certificate(s.structure_matrix, s.required_nominal, dev, lim.lo, lim.hi)
    rho, t = cert.capacity_margin, cert.tension_margin.copy()
    binding = _facet_rows(cert)
    idx = np.flatnonzero(_needs_length_lp(_rank2(s.structure_matrix), t, rows, lim, method))
    if idx.size:
        v = lp_dev.shape[2]
        sub_rows = _rows_or_none(rows, idx, lim)
        if method is FeasibilityMethod.CLARABEL:
            t[idx] = solve_tension_margin(s.structure_matrix[idx], s.required_nominal[idx], lp_dev[idx], lim.lo, lim.hi, sub_rows)
        rep = np.repeat(np.arange(idx.size), v)
        a = s.structure_matrix[idx][rep]
        m = (s.required_nominal[idx][:, :, None] + lp_dev[idx]).transpose(0, 2, 1).reshape(-1, 2)
        tv, bind = _margin(a, m, lim, sub_rows.take(rep) if sub_rows is not None else None, np.repeat(t[idx], v), with_binding=True)
        tv = tv.reshape(idx.size, v)
        _, tied = first_tied(tv)
        if method is not FeasibilityMethod.CLARABEL:
            t[idx] = np.min(tv, axis=1)
        binding[idx] = np.any(bind.reshape(idx.size, v, -1) & tied[:, :, None], axis=1)  # every tied vertex's limits
    feasible = (rho >= 0.0) & (t >= 0.0)
    return _Verdict(rho, t, np.ones(k, dtype=bool), feasible, (rho >= 0.0) & ~feasible, cert.limiting_facet, binding)


def _vertex_predictor(s: PoseStructure, eq: _Equilibrium, dev: np.ndarray, dev_w: np.ndarray, passive: slice,
                      lim: _Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Start of every vertex's fixed point: the nominal equilibrium's first-order prediction.

    Tensions: the optimum (tension limits only) of the linearised bending rows
    ``A F = m_0 + B (w_v - w_0)`` by the semismooth Newton, started from one Newton step of the
    nominal problem's KKT equations with its active set,
    ``mu_v = mu_0 + (A_free A_free^T)^-1 B (w_v - w_0)``, the tensions ``clip(F_ref + A^T mu_v)``; passive
    coordinates ``q_0 + dq/dF (F_v - F_0) + dq/dw (w_v - w_0)``. Only a starting point: each vertex
    then converges to its own equilibrium (its QP warm-started from ``mu_v``).

    Returns tensions (k v, n), passive coordinates (k v, p) and QP multipliers (k v, 2), vertex
    index fastest.
    """
    a_nom = s.structure_matrix
    k, _, n = a_nom.shape
    v = dev.shape[2]
    mu0 = eq.multipliers
    z0 = lim.ref + np.einsum("kdi,kd->ki", a_nom, np.nan_to_num(mu0))
    free = (z0 > lim.lo) & (z0 < lim.hi)
    jac = gram2(a_nom * free[:, None, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        dmu = solve2(np.repeat(jac, v, axis=0), dev.transpose(0, 2, 1).reshape(-1, 2)).reshape(k, v, 2)
    mu = (mu0[:, None, :] + dmu).reshape(k * v, 2)
    mu[~np.all(np.isfinite(mu), axis=1)] = np.nan
    # that start, polished by the semismooth Newton into the optimum of the linearised rows
    m = (s.required_nominal[:, :, None] + dev).transpose(0, 2, 1).reshape(-1, 2)
    f, ok, mu = box_qp_tensions(np.repeat(a_nom, v, axis=0), m, lim.ref, lim.lo, lim.hi, mu_start=mu, return_multipliers=True)
    f = np.where(ok[:, None], f, np.repeat(eq.used, v, axis=0))
    mu[~ok] = np.nan
    df = (f - np.repeat(s.linearisation_tensions, v, axis=0)).reshape(k, v, n)
    dq = np.einsum("kpn,kvn->kvp", s.passive_tension_sensitivity, df) + np.einsum("kpw,vw->kvp", s.passive_load_sensitivity, dev_w)
    q = s.coordinates[:, None, passive] + dq
    return f, q.reshape(k * v, -1), mu


def _take_structure(s: PoseStructure, idx: np.ndarray) -> PoseStructure:
    return PoseStructure(**{f.name: getattr(s, f.name)[idx] for f in dataclasses.fields(PoseStructure) if getattr(s, f.name) is not None})


def _lp_vertices(s: PoseStructure, loads: LoadCase, dev: np.ndarray) -> np.ndarray:
    """Vertices of the required deviation set for the LP: for a box, the <= 2p vertices of its planar
    image (a zonotope) instead of all 2^p box vertices; for a polytope, its vertices."""
    gens = loads.box_generators
    if gens is None or gens.shape[0] == 0 or 2 * gens.shape[0] >= dev.shape[2]:
        return dev
    return zonotope_vertices(np.einsum("kdw,pw->kdp", s.load_map, gens))


def _active(values: np.ndarray, low: float, high: float, tol: float) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.where(values >= high - tol, 1, np.where(values <= low + tol, -1, 0)).astype(int)


#: Whether the compiled loops (:mod:`.kernel`) run the exact analysis where they can (tests compare
#: them with the numpy path by turning this off).
USE_KERNEL = True


def _kernel_of(design: Design, settings: FeasibilitySettings) -> Kernel | None:
    if not USE_KERNEL or settings.method is FeasibilityMethod.CLARABEL:
        return None
    return kernel_for(bind_model(design).model)


@functools.lru_cache(maxsize=64)
def _kernel_constants(design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per design (cached: studies call the analysis many times per design): the model's parameter
    vector, the bare backbone's passive stiffness and the residual scale of the passive rows."""
    bm = bind_model(design)
    return np.array(bm.params), elastic_passive_stiffness(bm), np.array(bm.stiffness_scale)[bm.layout.passive]


def _kernel_limits(lim: _Limits) -> np.ndarray:
    return np.array([lim.lo, lim.hi, lim.ref, lim.l_min, lim.l_max, lim.scale, float(lim.check_lengths)])


def _kernel_fixed_point(kern: Kernel, design: Design, bending: np.ndarray, start: np.ndarray, load: Load, lim: _Limits) -> _Equilibrium:
    """:func:`_fixed_point` of the nominal problems by the compiled loop; flagged problems by :func:`_fixed_point`."""
    model = kern.model
    k, n = bending.shape[0], design.n_tendons
    f0 = np.full((k, n), float(np.clip(lim.ref, lim.lo, lim.hi)))
    params, guess, scale = _kernel_constants(design)
    outs, flags, codes = kern.nominal(bending, start, load.vector(), f0, np.full((k, 2), np.nan), guess, params, _kernel_limits(lim), scale)
    q = outs["q"]
    parts = {
        "coordinates": q, "structure_matrix": outs["a"], "required_nominal": outs["m0"], "load_map": outs["b"],
        "full_structure": outs["afull"], "linearisation_tensions": outs["flin"], "tendon_lengths": outs["l0"],
        "length_sensitivity": outs["sf"], "length_load_map": outs["sw"], "passive_stiffness": outs["kq"],
        "passive_tension_sensitivity": outs["dqdf"], "passive_load_sensitivity": outs["dqdw"],
    }  # fmt: skip
    used, mu, kblock, reported = outs["used"], outs["mu"], outs["kq"], outs["reported"]
    source = np.array([TensionSource(name) for name in SOURCES], dtype=object)[np.minimum(codes, len(SOURCES) - 1)]
    converged = (flags & FLAG_CONVERGED) != 0
    closure = (flags & FLAG_CLOSURE) != 0
    fb = np.flatnonzero(flags & FLAG_FALLBACK)
    if fb.size:
        sub = _fixed_point(design, bending[fb], start[fb], load, lim)
        for name in parts:
            parts[name][fb] = getattr(sub.structure, name)
        used[fb], reported[fb], source[fb], kblock[fb], converged[fb], mu[fb] = (
            sub.used, sub.reported, sub.source, sub.backbone_stiffness, sub.converged, sub.multipliers)
        closure[fb] = wrench_closure(sub.structure, sub.backbone_stiffness)
    bc = model.bending_coordinates_from_coordinates(q)
    return _Equilibrium(PoseStructure(bending_coordinates=bc, **parts), used, reported, source, kblock, converged, mu, closure)


def _kernel_single_verdict(kern: Kernel, a: np.ndarray, m0: np.ndarray, rows: LengthRows, lim: _Limits) -> _Verdict:
    """:func:`_single_wrench_verdict` (closed-form method) by the compiled loop; the enumeration LP where it is flagged."""
    rho, t, _, lfacet, flags, binding = kern.verdict(a, m0, rows.rows, rows.low, rows.high, _kernel_limits(lim))
    idx = np.flatnonzero(flags & FLAG_NEEDS_LP)
    if idx.size:
        t[idx], binding[idx] = _margin(a[idx], m0[idx], lim, _rows_or_none(rows, idx, lim), t[idx], with_binding=True)
    feasible = t >= 0.0
    return _Verdict(rho, t, np.ones(t.shape, dtype=bool), feasible, (rho >= 0.0) & ~feasible, lfacet, binding)


def _kernel_vertices(kern: Kernel, design: Design, s: PoseStructure, eq: _Equilibrium, bending: np.ndarray, dev_w: np.ndarray,
                     per_vertex: np.ndarray, lim: _Limits, settings: FeasibilitySettings
                     ) -> tuple[_Verdict, LengthRows, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The vertex branch of :func:`wrench_feasibility_batch` by the compiled loop (predictor, fixed
    point, verdict, closure per vertex); flagged vertices by the numpy path from the same start.

    Returns the per-vertex verdict, length rows, structure matrices (k v, 2, n), required forces
    (k v, 2), closure, convergence and whether the vertex's load can be held (k v,), rows
    ``pose * v + vertex``.
    """
    k, v = bending.shape[0], dev_w.shape[0]
    params, _, scale = _kernel_constants(design)
    nominal = {"a": s.structure_matrix, "m0": s.required_nominal, "b": s.load_map, "q": s.coordinates, "flin": s.linearisation_tensions,
               "used": eq.used, "mu": eq.multipliers, "kq": eq.backbone_stiffness, "dqdf": s.passive_tension_sensitivity,
               "dqdw": s.passive_load_sensitivity}  # fmt: skip
    outs, flags, _, lfacet, binding = kern.vertices(dev_w, per_vertex, nominal, params, _kernel_limits(lim), scale)
    a, m0, rho, t = outs["a"], outs["m0"], outs["rho"], outs["t"]
    rows = LengthRows(outs["rows"], outs["low"], outs["high"])
    closure = (flags & FLAG_CLOSURE) != 0
    converged = (flags & FLAG_CONVERGED) != 0
    held = (flags & FLAG_NOT_HELD) == 0
    lp = np.flatnonzero(((flags & FLAG_NEEDS_LP) != 0) & ((flags & FLAG_FALLBACK) == 0))
    if lp.size:
        t[lp], binding[lp] = _margin(a[lp], m0[lp], lim, _rows_or_none(rows, lp, lim), t[lp], with_binding=True)
    fb = np.flatnonzero(flags & FLAG_FALLBACK)
    if fb.size:
        pose = fb // v
        eqv = _fixed_point(design, bending[pose], outs["qpred"][fb], per_vertex[fb % v], lim, f_start=outs["fpred"][fb],
                           mu_start=outs["mupred"][fb], stiffness_start=eq.backbone_stiffness[pose])  # fmt: skip
        sv = eqv.structure
        rows_fb = _length_rows(sv, lim)
        vf = _single_wrench_verdict(sv, rows_fb, lim, settings.method)
        a[fb], m0[fb] = sv.structure_matrix, sv.required_nominal
        rows.rows[fb], rows.low[fb], rows.high[fb] = rows_fb.rows, rows_fb.low, rows_fb.high
        rho[fb], t[fb], binding[fb], lfacet[fb] = vf.capacity_margin, vf.tension_margin, vf.binding, vf.limiting_facet
        closure[fb], converged[fb] = wrench_closure(sv, eqv.backbone_stiffness), eqv.converged
        held[fb] = eqv.source != TensionSource.NONE
    feasible = t >= 0.0
    verdict = _Verdict(rho, t, np.ones(k * v, dtype=bool), feasible, (rho >= 0.0) & ~feasible, lfacet, binding)
    return verdict, rows, a, m0, closure, converged, held


def wrench_feasibility_batch(
    design: Design,
    theta_rad: np.ndarray,
    phi_rad: np.ndarray,
    loads: LoadCase | None = None,
    settings: FeasibilitySettings | None = None,
) -> WrenchFeasibilityBatch:
    """Wrench closure, feasibility, margins and tensions at many poses for one load case.

    Parameters
    ----------
    design : Design
    theta_rad, phi_rad : array_like, shape (k,) (broadcast)
        Bending angle in [0, pi) and direction [rad]; beyond ``design.bending_angle_max_deg``
        the status is ``OUTSIDE_WORKSPACE`` (and ``feasible`` False).
    loads : LoadCase, optional
        Required wrench set; default: the design's carried mass, no external wrench.
    settings : FeasibilitySettings, optional

    Returns
    -------
    WrenchFeasibilityBatch
    """
    loads = LoadCase() if loads is None else loads
    loads.check_representable(design)  # the model's one rule for loads, as in the statics
    settings = FeasibilitySettings() if settings is None else settings
    lo, hi, f_ref = settings.limits(design)
    lim = _Limits(lo, hi, f_ref, design.tendon_length_min_m, design.tendon_length_max_m, design.axial_stiffness_N_per_m,
                  settings.stroke is StrokeCheck.EQUILIBRIUM)  # fmt: skip
    th, ph = check_angles(theta_rad, phi_rad)
    th, ph = th.reshape(-1), ph.reshape(-1)
    k = th.size
    zeros = np.zeros(k)
    model = bind_model(design).model
    bend, passive = model.layout.bending, model.layout.passive
    # the uniform straight shape of the model at these bending vectors: its passive part starts the fixed point
    q_start = model.coordinates_from_bending_coordinates(bending_coordinates_from_configuration(np.stack([th, ph, zeros, zeros], axis=-1)))
    bending = q_start[:, bend]
    kern = _kernel_of(design, settings)
    nominal = loads.nominal_load(design)
    if kern is not None:
        eq = _kernel_fixed_point(kern, design, bending, q_start[:, passive], nominal, lim)
    else:
        eq = _fixed_point(design, bending, q_start[:, passive], nominal, lim)
    s, b = eq.structure, eq.structure.bending_coordinates
    dev_w = loads.deviations  # (v, 6)
    dev = np.einsum("kdw,vw->kdv", s.load_map, dev_w)
    closure = wrench_closure(s, eq.backbone_stiffness) if eq.closure is None else eq.closure
    converged = eq.converged
    held = eq.source != TensionSource.NONE  # the nominal load can be held (then its margin is exact)
    n = design.n_tendons
    exact = settings.vertex_model is VertexModel.EXACT
    if exact and bool(np.any(dev_w)):
        # Every vertex wrench at its own equilibrium (dl_v, dphi_v, shape) with its own optimal tensions.
        v = dev_w.shape[0]
        centre = loads.centre_wrench
        per_vertex = np.stack([loads.load(design, centre + w).vector() for w in dev_w])
        if kern is not None:
            vv, rows_v, a_v, m_v, closure_v, converged_v, held_v = _kernel_vertices(kern, design, s, eq, bending, dev_w, per_vertex, lim,
                                                                                    settings)  # fmt: skip
        else:
            f_pred, q_pred, mu_pred = _vertex_predictor(s, eq, dev, dev_w, passive, lim)
            eqv = _fixed_point(design, np.repeat(bending, v, axis=0), q_pred, np.tile(per_vertex, (k, 1)), lim,
                               f_start=f_pred, mu_start=mu_pred, stiffness_start=np.repeat(eq.backbone_stiffness, v, axis=0))  # fmt: skip
            sv = eqv.structure
            rows_v = _length_rows(sv, lim)
            vv = _single_wrench_verdict(sv, rows_v, lim, settings.method)
            a_v, m_v = sv.structure_matrix, sv.required_nominal
            closure_v, converged_v = wrench_closure(sv, eqv.backbone_stiffness), eqv.converged
            held_v = eqv.source != TensionSource.NONE
        rho_v = vv.capacity_margin.reshape(k, v)
        t_v = vv.tension_margin.reshape(k, v)
        worst_rho, _ = first_tied(rho_v)
        worst, tied = first_tied(np.where(np.isnan(t_v), -np.inf, t_v))
        ar = np.arange(k)
        verdict = _Verdict(
            np.min(rho_v, axis=1),
            np.where(np.any(np.isnan(t_v), axis=1), np.nan, np.min(t_v, axis=1)),
            np.ones(k, dtype=bool),
            np.all(vv.feasible.reshape(k, v), axis=1),
            np.any(vv.stroke_limited.reshape(k, v), axis=1),
            vv.limiting_facet.reshape(k, v, -1)[ar, worst_rho],
            np.any(vv.binding.reshape(k, v, -1) & tied[:, :, None], axis=1),  # the limits of every tied vertex
        )
        closure = closure & np.all(closure_v.reshape(k, v), axis=1)
        converged = converged & np.all(converged_v.reshape(k, v), axis=1)
        held = held & np.all(held_v.reshape(k, v), axis=1)
        rows = rows_v.take(ar * v + worst)
        worst_wrench = centre + dev_w[worst]
        vertex_a = a_v.reshape(k, v, 2, n)
        vertex_m = m_v.reshape(k, v, 2)
        vertex_rows = rows_v
    elif exact:
        rows = _length_rows(s, lim)
        if kern is not None:
            verdict = _kernel_single_verdict(kern, s.structure_matrix, s.required_nominal, rows, lim)
        else:
            verdict = _single_wrench_verdict(s, rows, lim, settings.method)
        worst_wrench = np.broadcast_to(loads.centre_wrench + dev_w[0], (k, dev_w.shape[1])).copy()
        vertex_a, vertex_m = s.structure_matrix[:, None], s.required_nominal[:, None]
        vertex_rows = rows
    else:
        direct = np.einsum("kiw,vw->kiv", s.length_load_map, dev_w)  # (k, n, v) [m]
        rows = _length_rows(s, lim, np.min(direct, axis=2), np.max(direct, axis=2))
        lp_dev = _lp_vertices(s, loads, dev)
        verdict = _verdict(s, dev, lp_dev, rows, lim, settings.method)
        worst_wrench = np.full((k, dev_w.shape[1]), np.nan)  # the linearised set has no single worst wrench
        vertex_a = np.broadcast_to(s.structure_matrix[:, None], (k, lp_dev.shape[2], 2, n))
        vertex_m = (s.required_nominal[:, :, None] + lp_dev).transpose(0, 2, 1)
        vertex_rows = None
    in_ws = th <= design.bending_angle_max_rad + THETA_LIMIT_TOL_RAD
    reported = eq.reported
    lengths = s.tendon_lengths + np.einsum("kij,kj->ki", s.length_sensitivity, reported - s.linearisation_tensions)
    return WrenchFeasibilityBatch(
        theta_rad=th,
        phi_rad=ph,
        feasible=verdict.feasible & in_ws,
        in_workspace=in_ws,
        wrench_closure=closure,
        capacity_margin=verdict.capacity_margin,
        tension_margin_N=verdict.tension_margin,
        tension_margin_exact=verdict.margin_exact & converged & held,
        stroke_limited=verdict.stroke_limited,
        tensions_N=reported,
        tendon_lengths_m=lengths,
        tension_active=_active(reported, lo, hi, ACTIVE_TOL_N),
        length_active=_active(lengths, lim.l_min, lim.l_max, ACTIVE_TOL_M),
        limiting_facet=verdict.limiting_facet,
        bending_coordinates=b,
        coordinates=s.coordinates,
        tension_source=eq.source,
        fixed_point_converged=converged,
        structure=s,
        deviations=dev,
        tension_limits_N=(lo, hi),
        length_rows=rows,
        binding=verdict.binding,
        vertex_model=settings.vertex_model,
        worst_wrench=worst_wrench,
        vertex_structure_matrix=vertex_a,
        vertex_required=vertex_m,
        vertex_length_rows=vertex_rows,
    )


def wrench_feasibility(
    design: Design,
    theta_rad: float,
    phi_rad: float,
    loads: LoadCase | None = None,
    settings: FeasibilitySettings | None = None,
) -> WrenchFeasibility:
    """Wrench closure, feasibility, capacity margin and optimal tensions at one pose.

    Parameters
    ----------
    design : Design
    theta_rad, phi_rad : float
        Bending angle in [0, pi) and direction [rad].
    loads : LoadCase, optional
    settings : FeasibilitySettings, optional

    Returns
    -------
    WrenchFeasibility
    """
    r = wrench_feasibility_batch(design, np.array([theta_rad]), np.array([phi_rad]), loads, settings)
    b = r.bending_coordinates[0]
    return WrenchFeasibility(
        feasible=bool(r.feasible[0]),
        wrench_closure=bool(r.wrench_closure[0]),
        stroke_limited=bool(r.stroke_limited[0]),
        capacity_margin=float(r.capacity_margin[0]),
        tension_margin_N=float(r.tension_margin_N[0]),
        tension_margin_exact=bool(r.tension_margin_exact[0]),
        tensions_N=tuple(float(x) for x in r.tensions_N[0]),
        tendon_lengths_m=tuple(float(x) for x in r.tendon_lengths_m[0]),
        active=constraint_labels(r.tension_active[0], r.length_active[0]),
        limiting_facet=constraint_labels(r.limiting_facet[0]),
        status=r.status[0],
        tension_source=r.tension_source[0],
        bending_coordinates=tuple(float(x) for x in b),
        configuration=(float(r.theta_rad[0]), float(r.phi_rad[0]), float(b[2]), float(b[3])),
        binding=r.binding_labels(0),
        approximate=r.approximate,
        worst_wrench=tuple(float(x) for x in r.worst_wrench[0]),
    )
