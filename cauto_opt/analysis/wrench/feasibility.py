"""Wrench closure and wrench feasibility at given poses (batched), the per-pose analysis.

At a pose set by ``(theta, phi)`` the axial and torsional deflections ``(dl, dphi)`` follow from
equilibrium, which depends on the tensions actually applied. They are found by a fixed point:
structure at ``b = (u_x, u_y, dl, dphi)`` -> optimal nominal tensions -> ``(dl, dphi)`` from rows 3-4
of the equilibrium (Newton) -> repeat (converges in a few iterations: the backbone is stiff in
``dl, dphi``). The structure matrix ``A``, nominal required bending force ``m_0`` and load map ``B``
are then taken at that nominal equilibrium and, with :attr:`VertexModel.LINEARISED` (default),
the external wrench set enters linearly (``m = m_0 + B w``), which neglects the change of
``(dl, dphi)`` across the set (first order in ``|w| / k_c`` and ``|W_z| / k_t``; for the larmbot
preset and a box of 2 N / 0.2 N m / W_z 0.1 N m about 4 % of the straight-pose margin). With
:attr:`VertexModel.EXACT` every vertex of the set runs its own fixed point (its own equilibrium and
optimal tensions) and the margins are the smallest over the vertices.

Verdict and margins come from the exact closed-form certificate (:mod:`.certificate`) or, with
:attr:`FeasibilityMethod.CLARABEL`, from the tension-margin LP (:mod:`.solver`). The reported
tension distribution is closed-form where certified, Clarabel (one batched QP) elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cauto_opt.analysis.wrench.certificate import closed_form_tensions, zonotope_certificate, zonotope_vertices
from cauto_opt.analysis.wrench.problem import (
    FeasibilityMethod,
    FeasibilitySettings,
    FeasibilityStatus,
    LoadCase,
    TensionSource,
    VertexModel,
    check_angles,
)
from cauto_opt.analysis.wrench.solver import solve_tension_distribution, solve_tension_margin
from cauto_opt.analysis.wrench.structure import (
    PoseStructure,
    axial_torsional_equilibrium,
    pose_structure,
    wrench_closure,
)
from cauto_opt.model.design import Design
from cauto_opt.model.statics import Load

__all__ = ["WrenchFeasibility", "WrenchFeasibilityBatch", "binding_labels", "wrench_feasibility", "wrench_feasibility_batch"]

#: Outer fixed-point iterations (structure -> tensions -> dl, dphi) and their tolerance on the
#: change of (dl [m], dphi [rad]).
FIXED_POINT_MAX_ITER = 25
FIXED_POINT_TOL = 1e-10
#: The tension QP is solved with the limits widened by this much [N] (robust at the boundary);
#: its solution is then clipped into the limits.
QP_BOUND_RELAX_N = 1e-7


@dataclass(frozen=True)
class WrenchFeasibilityBatch:
    """Per-pose results for k poses and one load case.

    Attributes
    ----------
    theta_rad, phi_rad : ndarray, shape (k,)
        Poses asked for [rad].
    feasible : ndarray of bool, shape (k,)
        Every wrench of the required set can be held with tensions in [F_min, F_max].
    wrench_closure : ndarray of bool, shape (k,)
        See :func:`~cauto_opt.analysis.wrench.structure.wrench_closure`.
    capacity_margin : ndarray, shape (k,)
        [N m], see :mod:`~cauto_opt.analysis.wrench.certificate`; >= 0 iff feasible.
    tension_margin_N : ndarray, shape (k,)
        [N]; >= 0 iff feasible.
    tensions_N : ndarray, shape (k, n)
        Optimal tension distribution for the nominal load (NaN where it cannot be held) [N].
    binding : ndarray of int, shape (k, n)
        Tendon limits on the facet nearest the required set (+1 F_max, -1 F_min, 0 free).
    bending_coordinates : ndarray, shape (k, 4)
        Nominal equilibrium ``(u_x, u_y, dl, dphi)`` [rad, rad, m, rad].
    tension_source : ndarray of object, shape (k,)
        :class:`TensionSource` per pose.
    fixed_point_converged : ndarray of bool, shape (k,)
    structure : PoseStructure
        Structure at the nominal equilibrium (for cross-checks; also with ``VertexModel.EXACT``).
    deviations : ndarray, shape (k, 2, v)
        Linearised required bending-force deviations ``B w_v`` of the external set [N m].
    tension_limits_N : tuple of float
        ``(F_min, F_max)`` used.
    """

    theta_rad: np.ndarray
    phi_rad: np.ndarray
    feasible: np.ndarray
    wrench_closure: np.ndarray
    capacity_margin: np.ndarray
    tension_margin_N: np.ndarray
    tensions_N: np.ndarray
    binding: np.ndarray
    bending_coordinates: np.ndarray
    tension_source: np.ndarray
    fixed_point_converged: np.ndarray
    structure: PoseStructure
    deviations: np.ndarray
    tension_limits_N: tuple[float, float]

    @property
    def status(self) -> np.ndarray:
        """:class:`FeasibilityStatus` per pose, shape (k,)."""
        out = np.where(self.feasible, FeasibilityStatus.FEASIBLE, FeasibilityStatus.INFEASIBLE)
        return np.where(self.wrench_closure, out, FeasibilityStatus.NO_WRENCH_CLOSURE)


@dataclass(frozen=True)
class WrenchFeasibility:
    """Result at one pose (see :class:`WrenchFeasibilityBatch` for the fields).

    Attributes
    ----------
    feasible, wrench_closure : bool
    capacity_margin : float
        [N m].
    tension_margin_N : float
        [N].
    tensions_N : tuple of float, shape (n,)
        [N] (NaN if the nominal load cannot be held).
    binding : tuple of str
        E.g. ``("tendon 3 at F_max", "tendon 1 at F_min")``.
    status : FeasibilityStatus
    tension_source : TensionSource
    bending_coordinates : tuple of float, shape (4,)
        [rad, rad, m, rad].
    configuration : tuple of float, shape (4,)
        ``(theta, phi, dl, dphi)`` [rad, rad, m, rad].
    """

    feasible: bool
    wrench_closure: bool
    capacity_margin: float
    tension_margin_N: float
    tensions_N: tuple[float, ...]
    binding: tuple[str, ...]
    status: FeasibilityStatus
    tension_source: TensionSource
    bending_coordinates: tuple[float, ...]
    configuration: tuple[float, ...]


def binding_labels(binding_row: np.ndarray) -> tuple[str, ...]:
    """Readable labels of one row of :attr:`WrenchFeasibilityBatch.binding` (tendons numbered from 1)."""
    out = []
    for i, s in enumerate(binding_row):
        if s > 0:
            out.append(f"tendon {i + 1} at F_max")
        elif s < 0:
            out.append(f"tendon {i + 1} at F_min")
    return tuple(out)


def _tensions(
    s: PoseStructure, f_ref: float, lo: float, hi: float, t0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal tensions: closed form where certified, Clarabel where the nominal load is holdable.

    Returns tensions (k, n) used for the deflections, the reported tensions (NaN where not
    holdable) and the source per pose.
    """
    a, m0 = s.structure_matrix, s.required_nominal
    f, cert = closed_form_tensions(a, m0, f_ref, lo, hi)
    holdable = t0 >= -0.5 * QP_BOUND_RELAX_N
    hard = holdable & ~cert
    source = np.where(cert, TensionSource.CLOSED_FORM, TensionSource.NONE).astype(object)
    if np.any(hard):
        idx = np.flatnonzero(hard)
        f[idx] = solve_tension_distribution(a[idx], m0[idx], f_ref, lo - QP_BOUND_RELAX_N, hi + QP_BOUND_RELAX_N)
        source[idx] = TensionSource.CLARABEL
    used = np.clip(f, lo, hi)
    reported = np.where((cert | hard)[:, None], used, np.nan)
    return used, reported, source


@dataclass(frozen=True)
class _Equilibrium:
    structure: PoseStructure
    used: np.ndarray
    reported: np.ndarray
    source: np.ndarray
    backbone_stiffness: np.ndarray
    converged: np.ndarray


def _fixed_point(
    design: Design, bending: np.ndarray, start: np.ndarray, load: Load | np.ndarray, f_ref: float, lo: float, hi: float
) -> _Equilibrium:
    """Structure -> optimal tensions -> (dl, dphi) from rows 3-4 -> repeat, for the poses not yet converged.

    ``bending`` (k, 2) [rad], ``start`` (k, 2) initial (dl, dphi), ``load`` one Load or (k, 13) vectors.
    """
    k, n = bending.shape[0], design.n_tendons
    per_pose = not isinstance(load, Load)
    b = np.concatenate([bending, start], axis=1)
    a_all, m0_all = np.zeros((k, 2, n)), np.zeros((k, 2))
    bmap_all, full_all = np.zeros((k, 2, 6)), np.zeros((k, 4, n))
    used_all, reported_all = np.zeros((k, n)), np.full((k, n), np.nan)
    source_all = np.full(k, TensionSource.NONE, dtype=object)
    kblock = np.zeros((k, 2, 2))
    converged = np.zeros(k, dtype=bool)
    active = np.arange(k)
    for _ in range(FIXED_POINT_MAX_ITER):
        ld = load[active] if per_pose else load
        sub = pose_structure(design, b[active], ld)
        t0 = zonotope_certificate(sub.structure_matrix, sub.required_nominal, np.zeros((active.size, 2, 1)), lo, hi).tension_margin
        used, reported, source = _tensions(sub, f_ref, lo, hi, t0)
        new, _, kb = axial_torsional_equilibrium(design, b[active, :2], used, ld, start=b[active, 2:])
        change = np.max(np.abs(new - b[active, 2:]), axis=1)
        a_all[active], m0_all[active] = sub.structure_matrix, sub.required_nominal
        bmap_all[active], full_all[active] = sub.load_map, sub.full_structure
        used_all[active], reported_all[active], source_all[active], kblock[active] = used, reported, source, kb
        b[active, 2:] = new
        done = change <= FIXED_POINT_TOL
        converged[active[done]] = True
        active = active[~done]
        if active.size == 0:
            break
    # Structure and tensions of each pose's last pass were computed at b before its (converged) update.
    return _Equilibrium(PoseStructure(b, a_all, m0_all, bmap_all, full_all), used_all, reported_all, source_all, kblock, converged)


def _lp_margin(a: np.ndarray, m0: np.ndarray, dev: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Tension margin by the Clarabel LP where the structure has rank 2 (else -inf)."""
    t = np.full(a.shape[0], -np.inf)
    sv = np.linalg.svd(a, compute_uv=False)
    idx = np.flatnonzero(sv[:, -1] > 0.0)
    if idx.size:
        t[idx] = solve_tension_margin(a[idx], m0[idx], dev[idx], lo, hi)
    return t


def _lp_vertices(s: PoseStructure, loads: LoadCase, dev: np.ndarray) -> np.ndarray:
    """Vertices of the required deviation set for the LP: for a box, the <= 2p vertices of its planar
    image (a zonotope) instead of all 2^p box vertices; for a polytope, its vertices."""
    gens = loads.box_generators
    if gens is None or gens.shape[0] == 0 or 2 * gens.shape[0] >= dev.shape[2]:
        return dev
    return zonotope_vertices(np.einsum("kdw,pw->kdp", s.load_map, gens))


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
        Bending angle and direction [rad].
    loads : LoadCase, optional
        Required wrench set; default: the design's carried mass, no external wrench.
    settings : FeasibilitySettings, optional

    Returns
    -------
    WrenchFeasibilityBatch
    """
    loads = LoadCase() if loads is None else loads
    settings = FeasibilitySettings() if settings is None else settings
    lo, hi, f_ref = settings.limits(design)
    th, ph = check_angles(theta_rad, phi_rad)
    th, ph = th.reshape(-1), ph.reshape(-1)
    k = th.size
    bending = np.stack([th * np.cos(ph), th * np.sin(ph)], axis=-1)
    eq = _fixed_point(design, bending, np.zeros((k, 2)), loads.nominal_load(design), f_ref, lo, hi)
    s, b = eq.structure, eq.structure.bending_coordinates
    dev_w = loads.deviations  # (v, 6)
    dev = np.einsum("kdw,vw->kdv", s.load_map, dev_w)
    closure = wrench_closure(s, eq.backbone_stiffness)
    converged = eq.converged
    exact = settings.vertex_model is VertexModel.EXACT and bool(np.any(dev_w))
    if exact:
        # Every vertex wrench at its own equilibrium (dl_v, dphi_v) with its own optimal tensions.
        v = dev_w.shape[0]
        centre = loads.centre_wrench
        per_vertex = np.stack([
            Load.from_design(design, loads.payload_kg, tuple(loads.base_roll_pitch_rad), centre + w).vector() for w in dev_w
        ])  # fmt: skip
        eqv = _fixed_point(design, np.repeat(bending, v, axis=0), np.repeat(b[:, 2:], v, axis=0),
                           np.tile(per_vertex, (k, 1)), f_ref, lo, hi)  # fmt: skip
        sv_ = eqv.structure
        cv = zonotope_certificate(sv_.structure_matrix, sv_.required_nominal, np.zeros((k * v, 2, 1)), lo, hi)
        rho_v = cv.capacity_margin.reshape(k, v)
        worst = np.argmin(rho_v, axis=1)
        rho = rho_v[np.arange(k), worst]
        t = np.min(cv.tension_margin.reshape(k, v), axis=1)
        binding = cv.binding.reshape(k, v, -1)[np.arange(k), worst]
        closure = closure & np.all(wrench_closure(sv_, eqv.backbone_stiffness).reshape(k, v), axis=1)
        converged = converged & np.all(eqv.converged.reshape(k, v), axis=1)
    else:
        cert = zonotope_certificate(s.structure_matrix, s.required_nominal, dev, lo, hi)
        rho, t, binding = cert.capacity_margin, cert.tension_margin, cert.binding
    if settings.method is FeasibilityMethod.CLARABEL:
        if exact:
            t = np.min(_lp_margin(sv_.structure_matrix, sv_.required_nominal, np.zeros((k * v, 2, 1)), lo, hi).reshape(k, v), axis=1)
        else:
            t = _lp_margin(s.structure_matrix, s.required_nominal, _lp_vertices(s, loads, dev), lo, hi)
        feasible = t >= 0.0
    else:
        feasible = rho >= 0.0
    source, reported = eq.source, eq.reported
    return WrenchFeasibilityBatch(
        theta_rad=th,
        phi_rad=ph,
        feasible=feasible,
        wrench_closure=closure,
        capacity_margin=rho,
        tension_margin_N=t,
        tensions_N=reported,
        binding=binding,
        bending_coordinates=b,
        tension_source=source,
        fixed_point_converged=converged,
        structure=s,
        deviations=dev,
        tension_limits_N=(lo, hi),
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
        Bending angle and direction [rad].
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
        capacity_margin=float(r.capacity_margin[0]),
        tension_margin_N=float(r.tension_margin_N[0]),
        tensions_N=tuple(float(x) for x in r.tensions_N[0]),
        binding=binding_labels(r.binding[0]),
        status=r.status[0],
        tension_source=r.tension_source[0],
        bending_coordinates=tuple(float(x) for x in b),
        configuration=(float(r.theta_rad[0]), float(r.phi_rad[0]), float(b[2]), float(b[3])),
    )
