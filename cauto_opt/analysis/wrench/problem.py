"""What is asked (problem) and how it is solved (settings): input parameter objects and options.

A :class:`LoadCase` is the *required wrench set* at a pose: the weight of the carried mass at its
centre of mass (pose dependent), plus a set of external wrenches ``w = (P, W)`` at the origin of
{S}, components in {S0} [N, N m] -- a symmetric box of half-widths, or a polytope given by its
vertices. :class:`FeasibilitySettings` holds the tension limits, the tension-distribution objective
and the method.
"""

from __future__ import annotations

import enum
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.statics import Load, check_payload_kg, check_representable_load

#: Default grid steps of the feasibility maps [rad] (here, not in :mod:`.maps`, so that the CLI can
#: show them without loading the solvers).
DEFAULT_THETA_STEP_RAD = math.radians(0.5)
DEFAULT_PHI_STEP_RAD = math.radians(2.0)
#: Bounds of the map's grid steps (:func:`check_map_steps`): at most this many theta steps across the
#: design's bending range, and phi steps in [PHI_STEP_RANGE_RAD] (at least four directions); finer
#: grids exceed memory.
THETA_STEPS_MAX = 1500
PHI_STEP_RANGE_RAD = (math.radians(0.05), math.pi / 2.0)
_ANGLE_UNITS = {"rad": 1.0, "deg": 180.0 / math.pi}


def check_map_steps(design: Design, theta_step: object, phi_step: object, unit: str = "rad",
                    fields: tuple[str, str] = ("theta_step_rad", "phi_step_rad")) -> tuple[float, float]:  # fmt: skip
    """The map's largest grid steps in ``unit`` ("rad" or "deg") checked, returned in rad.

    theta: in ``[extent / THETA_STEPS_MAX, extent]``, extent the design's bending limit; phi: in
    :data:`PHI_STEP_RANGE_RAD`. Else :class:`InputError` naming ``fields`` and the range in ``unit``.
    """
    scale = _ANGLE_UNITS[unit]
    extent = float(design.bending_angle_max_rad)
    out = []
    for name, value, (lo, hi), what in (
        (fields[0], theta_step, (extent / THETA_STEPS_MAX, extent), "a theta step"),
        (fields[1], phi_step, PHI_STEP_RANGE_RAD, "a phi step"),
    ):
        allowed = f"{what} in [{scale * lo:.6g}, {scale * hi:.6g}] {unit} (finer grids exceed memory)"
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise InputError(name, value, allowed)
        v = float(value) / scale
        if not lo * (1.0 - 1e-12) <= v <= hi * (1.0 + 1e-12):  # nan too; round-off of the unit's conversion
            raise InputError(name, value, allowed)
        out.append(min(max(v, lo), hi))
    return out[0], out[1]

__all__ = [
    "FeasibilityMethod",
    "FeasibilitySettings",
    "FeasibilityStatus",
    "LoadCase",
    "StrokeCheck",
    "TensionSource",
    "VertexModel",
    "MIN_SUM_SQUARES_REFERENCE_N",
    "PHI_STEP_RANGE_RAD",
    "THETA_INPUT_LIMIT_RAD",
    "THETA_STEPS_MAX",
    "WRENCH_SIZE",
    "check_angles",
    "check_map_steps",
]

#: Reference tension of the default distribution: minimise sum F_i^2 [N].
MIN_SUM_SQUARES_REFERENCE_N = 0.0
#: Largest bending angle accepted as input at all [rad]; beyond the design's limit (but below this)
#: the answer is ``FeasibilityStatus.OUTSIDE_WORKSPACE``.
THETA_INPUT_LIMIT_RAD = math.pi
#: Bending angles up to this much [rad] above the design's limit count as on it (round-off).
THETA_LIMIT_TOL_RAD = 1e-12
#: Components of a wrench (P_x, P_y, P_z, W_x, W_y, W_z).
WRENCH_SIZE = 6
_BOX_OPTION = "--wrench-box"
_BOX_ALLOWED = "6 finite half-widths >= 0 (Px,Py,Pz in N, Wx,Wy,Wz in N m)"


class FeasibilityMethod(enum.Enum):
    """How verdicts and the tension margin are computed.

    ``CLOSED_FORM``: exact support-function test against the facets of the available bending-force
    zonotope (vectorised numpy). ``CLARABEL``: the tension-margin linear program, a cvxpy DPP
    problem compiled once per batch size and solved by Clarabel for many poses at once.
    """

    CLOSED_FORM = "closed_form"
    CLARABEL = "clarabel"


class VertexModel(enum.Enum):
    """How the external wrench set enters the equilibrium.

    ``LINEARISED``: the structure is evaluated once, at the nominal equilibrium, and the set enters
    linearly (``m = m_0 + B w``, the deflections following the wrench to first order): exact
    containment test of the linearised statics. Fast; used for maps.
    ``EXACT``: every vertex of the set is held at its own equilibrium ``(dl_v, dphi_v)`` reached with
    its own optimal tension distribution (the model's full nonlinear statics); v times the work.
    """

    LINEARISED = "linearised"
    EXACT = "exact"


class StrokeCheck(enum.Enum):
    """Whether the tendon-length (stroke) limits enter the verdict.

    ``EQUILIBRIUM`` (default): every tendon length at the equilibrium elongation and torsion must
    be within ``[tendon_length_min_m, tendon_length_max_m]``. ``IGNORE``: tension limits only (the
    caller bounds theta otherwise, e.g. by the geometric workspace at ``dl = 0``); for comparison
    with formulations that check the lengths at the neutral elongation.
    """

    EQUILIBRIUM = "equilibrium"
    IGNORE = "ignore"


class FeasibilityStatus(enum.Enum):
    """Verdict at one pose."""

    FEASIBLE = "feasible"
    INFEASIBLE = "infeasible"
    NO_WRENCH_CLOSURE = "no_wrench_closure"
    #: The bending angle exceeds the design's ``bending_angle_max_deg`` (an answer, not an input error).
    OUTSIDE_WORKSPACE = "outside_workspace"


class TensionSource(enum.Enum):
    """Where the reported (nominal) tension distribution comes from."""

    CLOSED_FORM = "closed_form"
    CLARABEL = "clarabel"
    #: The exact enumeration QP of :mod:`.exact_lp` (a tendon-length limit binds).
    EXACT_QP = "exact_qp"
    NONE = "none"  # the nominal load itself cannot be held: no distribution reported


def _finite_vector(name: str, values: Sequence[float], size: int, allowed: str) -> tuple[float, ...]:
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(name, values, allowed) from None
    if arr.size != size or not np.all(np.isfinite(arr)):
        raise InputError(name, list(np.asarray(values).reshape(-1)), allowed)
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class LoadCase:
    """The required wrench set at every pose.

    Attributes
    ----------
    payload_kg : float or None
        Carried mass above {S} [kg] at the design's centre of mass ``carried_com_m``; ``None`` uses
        ``design.carried_mass_kg``; 0 means no carried mass (the vertebra disks still weigh).
    wrench_box : tuple of float, shape (6,)
        Half-widths of a symmetric box of external wrenches at the origin of {S}, components in
        {S0} (P_x, P_y, P_z [N], W_x, W_y, W_z [N m]). Every wrench in the box must be held.
    wrench_vertices : tuple of tuple of float, shape (v, 6), optional
        Vertices of a polytope of external wrenches (instead of the box). Every wrench in their
        convex hull must be held.
    base_roll_pitch_rad : tuple of float, shape (2,)
        Tilt of the base {S0} in the world (sets the gravity direction) [rad].
    name : str
        Label for reports and maps.
    gravity : bool
        False: no gravity at all, the weightless case (neither the carried mass nor the disks weigh).
    """

    payload_kg: float | None = None
    wrench_box: tuple[float, ...] = (0.0,) * WRENCH_SIZE
    wrench_vertices: tuple[tuple[float, ...], ...] | None = None
    base_roll_pitch_rad: tuple[float, float] = (0.0, 0.0)
    name: str = "load"
    gravity: bool = True
    _deviations: np.ndarray = field(init=False, repr=False, compare=False, hash=False)
    _centre: np.ndarray = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.payload_kg is not None:
            check_payload_kg(self.payload_kg)
        if not isinstance(self.gravity, (bool, np.bool_)):
            raise InputError("gravity", self.gravity, "True or False (False: no gravity, nothing weighs)")
        box = _finite_vector(_BOX_OPTION, self.wrench_box, WRENCH_SIZE, _BOX_ALLOWED)
        if any(x < 0.0 for x in box):
            raise InputError(_BOX_OPTION, list(box), _BOX_ALLOWED + " (a symmetric box has non-negative half-widths)")
        object.__setattr__(self, "wrench_box", box)
        _finite_vector("base_roll_pitch_rad", self.base_roll_pitch_rad, 2, "2 finite angles (roll, pitch) in rad")
        if self.wrench_vertices is not None:
            try:
                verts = np.asarray(self.wrench_vertices, dtype=float)
            except (TypeError, ValueError):
                raise InputError("wrench_vertices", self.wrench_vertices, "a (v, 6) array of finite wrenches") from None
            if verts.ndim != 2 or verts.shape[1] != WRENCH_SIZE or verts.shape[0] < 1 or not np.all(np.isfinite(verts)):
                raise InputError("wrench_vertices", np.asarray(self.wrench_vertices).tolist(), "a (v, 6) array of finite wrenches, v >= 1")
            if any(box):
                raise InputError(_BOX_OPTION, list(box), "all zero when wrench_vertices is given (one set, not both)")
            centre = verts.mean(axis=0)
            object.__setattr__(self, "wrench_vertices", tuple(tuple(float(x) for x in row) for row in verts))
            dev = verts - centre
        else:
            centre = np.zeros(WRENCH_SIZE)
            active = [i for i, h in enumerate(box) if h > 0.0]
            rows = []
            for signs in itertools.product((-1.0, 1.0), repeat=len(active)):
                w = np.zeros(WRENCH_SIZE)
                for i, s in zip(active, signs, strict=True):
                    w[i] = s * box[i]
                rows.append(w)
            dev = np.array(rows)
        object.__setattr__(self, "_deviations", dev)
        object.__setattr__(self, "_centre", centre)

    @property
    def centre_wrench(self) -> np.ndarray:
        """Centre of the external wrench set (zero for a box) [N, N m], shape (6,)."""
        return self._centre.copy()

    @property
    def box_generators(self) -> np.ndarray | None:
        """Generators of the box (half-width times unit wrench, non-zero ones only), shape (p, 6); None for a polytope."""
        if self.wrench_vertices is not None:
            return None
        rows = [h * np.eye(WRENCH_SIZE)[i] for i, h in enumerate(self.wrench_box) if h > 0.0]
        return np.array(rows).reshape(-1, WRENCH_SIZE)

    @property
    def deviations(self) -> np.ndarray:
        """Vertices of the external wrench set minus its centre [N, N m], shape (v, 6)."""
        return self._deviations.copy()

    def load(self, design: Design, wrench: np.ndarray) -> Load:
        """Gravity of the carried mass (unless ``gravity`` is False) plus the external ``wrench``, as a model :class:`Load`."""
        return Load.from_design(design, self.payload_kg, tuple(self.base_roll_pitch_rad), wrench, gravity=bool(self.gravity))

    def nominal_load(self, design: Design) -> Load:
        """Gravity of the carried mass plus the centre of the external wrench set, as a model :class:`Load`."""
        return self.load(design, self.centre_wrench)

    def check_representable(self, design: Design) -> None:
        """Refuse a load case the model cannot represent, by the model's one rule
        (:func:`~cauto_opt.model.statics.check_representable_load`, the same as the statics and the
        inverse statics apply): the carried mass's weight (field ``payload_kg``) and every wrench
        of the set (field ``--wrench-box`` or ``wrench_vertices``), each on its own."""
        self.load(design, np.zeros(WRENCH_SIZE)).check_representable(design)
        field_name, value = (_BOX_OPTION, list(self.wrench_box)) if self.wrench_vertices is None else ("wrench_vertices", [list(v) for v in self.wrench_vertices])
        for w in self._centre + self._deviations:
            check_representable_load(design, field_name, value, w[:3], w[3:])

    def mass_kg(self, design: Design) -> float:
        """The carried mass used [kg]."""
        return design.carried_mass_kg if self.payload_kg is None else float(self.payload_kg)


@dataclass(frozen=True)
class FeasibilitySettings:
    """Tension limits, tension-distribution objective and method.

    Attributes
    ----------
    tension_min_N, tension_max_N : float or None
        Admissible tensions [N]; ``None`` takes the design's ``tension_min_N`` / ``tension_max_N``.
    reference_tension_N : float or None
        The reported tension distribution minimises ``||F - F_ref||^2`` (all entries ``F_ref``)
        subject to equilibrium, the tension limits and the tendon-length limits; ``None`` is
        ``F_ref = 0``, the minimum sum of squares (the least total tendon load), which is what the
        inverse statics (:mod:`cauto_opt.analysis.ik`, ``Objective.MIN_SUM_SQUARES``) commands.
        A finite value >= 0 [N], e.g. the middle of the range, keeps the tensions away from both
        limits (Pott 2013, "improved closed-form" distribution).
    method : FeasibilityMethod
        How verdicts and the tension margin are computed.
    vertex_model : VertexModel
        How the external wrench set enters the equilibrium.
    stroke : StrokeCheck
        Whether the tendon-length limits enter the verdict (default: at the equilibrium).
    """

    tension_min_N: float | None = None
    tension_max_N: float | None = None
    reference_tension_N: float | None = None
    method: FeasibilityMethod = FeasibilityMethod.CLOSED_FORM
    vertex_model: VertexModel = VertexModel.EXACT
    stroke: StrokeCheck = StrokeCheck.EQUILIBRIUM

    def __post_init__(self) -> None:
        for name in ("tension_min_N", "tension_max_N", "reference_tension_N"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v)):
                raise InputError(name, v, "a finite number of newtons (or None for the design value)")
        if self.tension_min_N is not None and self.tension_min_N < 0.0:
            raise InputError("tension_min_N", self.tension_min_N, "a tension >= 0 N (tendons only pull)")
        if not isinstance(self.method, FeasibilityMethod):
            raise InputError("method", self.method, f"one of {[m.value for m in FeasibilityMethod]}")
        if not isinstance(self.stroke, StrokeCheck):
            raise InputError("stroke", self.stroke, f"one of {[m.value for m in StrokeCheck]}")
        if not isinstance(self.vertex_model, VertexModel):
            raise InputError("vertex_model", self.vertex_model, f"one of {[m.value for m in VertexModel]}")

    def limits(self, design: Design) -> tuple[float, float, float]:
        """``(F_min, F_max, F_ref)`` [N] for ``design``, validated."""
        lo = design.tension_min_N if self.tension_min_N is None else float(self.tension_min_N)
        hi = design.tension_max_N if self.tension_max_N is None else float(self.tension_max_N)
        if not lo < hi:
            raise InputError("tension_min_N", lo, f"< tension_max_N = {hi} (F_min must be below F_max)")
        ref = MIN_SUM_SQUARES_REFERENCE_N if self.reference_tension_N is None else float(self.reference_tension_N)
        if not 0.0 <= ref <= hi:
            raise InputError("reference_tension_N", ref, f"within [0, F_max] = [0, {hi}] N")
        return lo, hi, ref


def check_angles(theta_rad: np.ndarray, phi_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast and validate bending angles and directions [rad].

    NaN, infinity or theta outside [0, pi) -> InputError (malformed input). A theta beyond the
    design's ``bending_angle_max_deg`` is valid input: its answer is ``OUTSIDE_WORKSPACE``.
    """
    try:
        th, ph = np.broadcast_arrays(np.asarray(theta_rad, dtype=float), np.asarray(phi_rad, dtype=float))
    except (TypeError, ValueError):
        raise InputError("theta/phi", (theta_rad, phi_rad), "broadcastable arrays of finite angles (rad)") from None
    if not np.all(np.isfinite(th)):
        raise InputError("theta_rad", th.tolist(), "finite bending angles in rad (not NaN or infinity)")
    if not np.all(np.isfinite(ph)):
        raise InputError("phi_rad", ph.tolist(), "finite bending directions in rad (not NaN or infinity)")
    if np.any(th < 0.0) or np.any(th >= THETA_INPUT_LIMIT_RAD):
        raise InputError("theta_rad", th.tolist(), f"bending angles in [0, {THETA_INPUT_LIMIT_RAD:.6g}) rad")
    return th, ph
