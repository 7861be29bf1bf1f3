"""What the inverse statics problem is: targets, objectives and the CasADi NLP (rockit-style "problem").

The problem is built from whichever backbone model the design selects
(:mod:`cauto_opt.model.backbone`). Unknowns are the model's coordinates ``q`` (nq,; the first four
are the bending coordinates ``(u_x, u_y, dl, dphi)`` of every model) and the tendon tensions ``F``
(n,); the objective :attr:`Objective.MIN_MAX_TENSION` adds a bound ``t`` on the largest tension.
Decision vector ``x = [q (nq), F (n), (t)]``.

Constraints, in the order of the constraint vector ``g``:

1. static equilibrium ``dU/dq + J_l^T F - (load) = 0`` (nq rows, from
   :func:`cauto_opt.model.statics.statics_expressions`), each row divided by its stiffness scale
   so that it is measured in units of ``q``;
2. the target (2 or 3 rows, see :class:`TargetKind`);
3. tendon lengths ``l_min <= l_i(q) <= l_max`` (n rows);
4. bending angle ``theta^2 <= theta_max^2`` of the total bending vector (1 row);
5. only for MIN_MAX_TENSION: ``F_i - t <= 0`` (n rows).

Tension limits ``F_min <= F_i <= F_max`` are simple bounds on ``x``.

The NLP parameter vector is ``p = [model parameters (6 + n), Load.vector() (13), target (3),
pretension (1)]``, so one NLP (and one compiled solver) serves every design with the same model
and tendon count, every load and every target of a kind.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.arc import pose_components
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.backend import CASADI
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.configuration import bending_vector_of
from cauto_opt.model.design import Design
from cauto_opt.model.kinematics import bending_coordinates_from_configuration, transform_from_bending_coordinates
from cauto_opt.model.statics import LOAD_SIZE, Load, base_rotation_from_roll_pitch, statics_expressions

__all__ = [
    "BENDING_LIMIT_TOL_RAD",
    "BendingTarget",
    "ImuTiltTarget",
    "NlpLayout",
    "Objective",
    "OrientationTarget",
    "PositionTarget",
    "Target",
    "TargetKind",
    "constraint_names",
    "ik_nlp",
    "parameter_vector",
    "tendon_label",
]

#: Entries of the target parameter block (padded with zeros for kinds that need fewer).
TARGET_SIZE = 3
#: Weight of 1/2 sum F^2 added to MIN_MAX_TENSION so that its solution is unique [1/N].
MIN_MAX_REGULARIZATION = 1.0e-4
#: Tolerance on the orthonormality of a target rotation matrix.
ROTATION_TOL = 1.0e-9
#: Largest target bending angle accepted as input at all [rad]; larger is malformed, not infeasible.
THETA_INPUT_MAX_RAD = math.pi / 2
#: The one tolerance of the bending limit shared by the trajectory planner and the inverse statics
#: [rad]: a bending angle up to ``theta_max + BENDING_LIMIT_TOL_RAD`` is admissible to both (the
#: planner's waypoint, sample and streaming checks, the NLP's bending row and the batch re-check).
#: Ruckig reaches its targets to ~1e-9 rad; 1e-8 rad is 0.6 micro-degree, far below any servo pulse.
BENDING_LIMIT_TOL_RAD = 1.0e-8


class Objective(enum.Enum):
    """How the tension distribution is chosen among the admissible ones."""

    #: Minimise 1/2 sum F_i^2 (default): the least total tendon load.
    MIN_SUM_SQUARES = "min_sum_squares"
    #: Minimise the largest tension (plus ``MIN_MAX_REGULARIZATION`` 1/2 sum F^2 for uniqueness).
    MIN_MAX_TENSION = "min_max_tension"
    #: Minimise 1/2 sum (F_i - F_pre)^2 for a given pretension F_pre.
    PRETENSION = "pretension"


class TargetKind(enum.Enum):
    """What the target prescribes."""

    #: Bending angle and direction (theta, phi); elongation and torsion follow from statics.
    BENDING = "bending"
    #: Full orientation of {S} in {S0} (fixes u_x, u_y and dphi); elongation follows from statics.
    ORIENTATION = "orientation"
    #: Roll and pitch of {S} as an IMU on the upper torso reports them (gravity direction in {S}).
    IMU_TILT = "imu_tilt"
    #: Position of the origin of {S} in {S0} (fixes u_x, u_y, dl); torsion follows from statics.
    POSITION = "position"


_TARGET_ROWS = {TargetKind.BENDING: 2, TargetKind.ORIENTATION: 3, TargetKind.IMU_TILT: 2, TargetKind.POSITION: 3}


def _finite_vector(field: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise InputError(field, np.asarray(value).tolist(), f"finite numbers of shape {shape}")
    return a


@dataclass(frozen=True)
class BendingTarget:
    """Bending angle and direction of the torso.

    Attributes
    ----------
    theta_rad : float
        Bending angle theta [rad], in [0, pi/2] (limits of the design are checked by the solver).
    phi_rad : float
        Bending direction phi from x0 about z0 [rad].
    """

    theta_rad: float
    phi_rad: float
    kind = TargetKind.BENDING

    def __post_init__(self) -> None:
        if not math.isfinite(self.theta_rad) or not 0.0 <= self.theta_rad <= THETA_INPUT_MAX_RAD:
            raise InputError("theta", self.theta_rad, f"a finite angle in [0, {THETA_INPUT_MAX_RAD:.6g}] rad")
        if not math.isfinite(self.phi_rad):
            raise InputError("phi", self.phi_rad, "a finite angle")

    def vector(self, design: Design, load: Load) -> np.ndarray:
        """Target parameters ``(u_x, u_y, 0)``, shape (3,)."""
        ux, uy = bending_vector_of(self.theta_rad, self.phi_rad)
        return np.array([ux, uy, 0.0])


@dataclass(frozen=True)
class OrientationTarget:
    """Orientation of {S} in {S0}.

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        Rotation matrix of {S} in {S0}.
    """

    rotation: np.ndarray
    kind = TargetKind.ORIENTATION

    def __post_init__(self) -> None:
        r = _finite_vector("rotation", self.rotation, (3, 3))
        if np.max(np.abs(r.T @ r - np.eye(3))) > ROTATION_TOL or np.linalg.det(r) <= 0.0:
            raise InputError("rotation", r.tolist(), "a proper rotation matrix (R^T R = I, det R = +1)")
        object.__setattr__(self, "rotation", r)

    def vector(self, design: Design, load: Load) -> np.ndarray:
        """Target parameters ``(u_x, u_y, dphi)`` recovered from the rotation, shape (3,)."""
        r = self.rotation
        theta = math.acos(min(1.0, max(-1.0, r[2, 2])))
        if theta > THETA_INPUT_MAX_RAD:
            raise InputError("rotation", r.tolist(), f"a bending angle <= {THETA_INPUT_MAX_RAD:.6g} rad")
        phi = math.atan2(r[1, 2], r[0, 2]) if theta > 0.0 else 0.0
        b = bending_coordinates_from_configuration([theta, phi, 0.0, 0.0])
        rb = transform_from_bending_coordinates(design, b)[:3, :3]  # the bending part, dphi = 0
        twist = rb.T @ r  # = Rz(dphi)
        dphi = math.atan2(twist[1, 0], twist[0, 0])
        return np.array([b[0], b[1], dphi])


@dataclass(frozen=True)
class ImuTiltTarget:
    """Roll and pitch of {S} in the world, as an IMU on the upper torso reports them.

    The convention is that of :func:`cauto_opt.model.statics.base_rotation_from_roll_pitch`, the
    Z-Y-X (yaw-pitch-roll) Tait-Bryan sequence that IMUs report: the world orientation of {S} is
    ``Rz(yaw) Ry(pitch) Rx(roll)`` for some yaw (scipy ``Rotation.from_euler("ZYX", [yaw, pitch,
    roll])``), so the target fixes the direction of gravity seen in {S},
    ``(Ry(pitch) Rx(roll))^T (0, 0, -1) = (sin p, -cos p sin r, -cos p cos r)``. Gravity in {S0} is
    taken from the load (base tilt).

    Attributes
    ----------
    roll_rad, pitch_rad : float
        [rad].
    """

    roll_rad: float
    pitch_rad: float
    kind = TargetKind.IMU_TILT

    def __post_init__(self) -> None:
        for name, v in (("roll", self.roll_rad), ("pitch", self.pitch_rad)):
            if not math.isfinite(v) or abs(v) > THETA_INPUT_MAX_RAD:
                raise InputError(name, v, f"a finite angle in [-{THETA_INPUT_MAX_RAD:.6g}, {THETA_INPUT_MAX_RAD:.6g}] rad")

    def vector(self, design: Design, load: Load) -> np.ndarray:
        """Gravity direction in {S}, shape (3,) (the solver constrains its x and y components)."""
        if not np.any(np.asarray(load.gravity_m_s2, dtype=float)):
            raise InputError("gravity_m_s2", list(load.gravity_m_s2), "a nonzero gravity vector (an IMU target needs one)")
        return base_rotation_from_roll_pitch(self.roll_rad, self.pitch_rad).T @ np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class PositionTarget:
    """Position of the origin of {S} (upper end of the backbone centreline) in {S0}.

    Attributes
    ----------
    position_m : ndarray, shape (3,)
        [m].
    """

    position_m: np.ndarray
    kind = TargetKind.POSITION

    def __post_init__(self) -> None:
        p = _finite_vector("position", self.position_m, (3,))
        if p[2] <= 0.0:
            raise InputError("position", p.tolist(), "a point above the base (z > 0), m")
        object.__setattr__(self, "position_m", p)

    def vector(self, design: Design, load: Load) -> np.ndarray:
        """The position, shape (3,) [m]."""
        return self.position_m.copy()


Target = BendingTarget | OrientationTarget | ImuTiltTarget | PositionTarget


def parameter_vector(design: Design | BoundModel, load: Load, target_vector: Any, pretension_N: float = 0.0) -> np.ndarray:
    """NLP parameters ``[model (n_params), load (13), target (3), pretension (1)]``, shape (n_params + 17,)."""
    return np.concatenate([bind_model(design).params, load.vector(), np.asarray(target_vector, float), [pretension_N]])


@dataclass(frozen=True)
class NlpLayout:
    """Sizes and index ranges of the NLP for a (kind, objective, n).

    Attributes
    ----------
    n : int
        Number of tendons.
    nq : int
        Number of model coordinates.
    nx, ng, np : int
        Sizes of x, g and p.
    target_rows : int
        Rows of the target block.
    """

    n: int
    nq: int
    kind: TargetKind
    objective: Objective
    nx: int
    ng: int
    np: int
    target_rows: int

    @property
    def coordinate_slice(self) -> slice:
        return slice(0, self.nq)

    @property
    def tension_slice(self) -> slice:
        return slice(self.nq, self.nq + self.n)

    @property
    def bound_slice(self) -> slice:
        """The MIN_MAX_TENSION bound ``t`` (empty for the other objectives)."""
        return slice(self.nq + self.n, self.nx)

    @property
    def length_slice(self) -> slice:
        start = self.nq + self.target_rows
        return slice(start, start + self.n)

    @property
    def bending_row(self) -> int:
        return self.nq + self.target_rows + self.n

    @property
    def equality_rows(self) -> int:
        return self.nq + self.target_rows


def layout(kind: TargetKind, objective: Objective, model: BackboneModel) -> NlpLayout:
    """The :class:`NlpLayout` of the NLP built by :func:`ik_nlp` for a backbone model."""
    n, nq = model.n_tendons, model.nq
    k = _TARGET_ROWS[kind]
    extra = 1 if objective is Objective.MIN_MAX_TENSION else 0
    nx = nq + n + extra
    ng = nq + k + n + 1 + (n if extra else 0)
    np_ = model.n_params + LOAD_SIZE + TARGET_SIZE + 1
    return NlpLayout(n=n, nq=nq, kind=kind, objective=objective, nx=nx, ng=ng, np=np_, target_rows=k)


def tendon_label(group: str, index: int) -> str:
    """User-facing name of a per-tendon constraint: ``group[i + 1]`` for the 0-based array index ``i``.

    Tendons are numbered 1..n in every label, like the paper, the CSV columns (``servo1``..) and
    the wrench analysis: ``tendon_label("tension_min", 0) == "tension_min[1]"`` is tendon 1.
    """
    return f"{group}[{index + 1}]"


def constraint_names(n: int) -> dict[str, tuple[str, ...]]:
    """Names of the inequality constraints reported as binding/active, by group (tendons 1..n)."""
    groups = ("tension_min", "tension_max", "tendon_length_min", "tendon_length_max")
    names: dict[str, tuple[str, ...]] = {g: tuple(tendon_label(g, i) for i in range(n)) for g in groups}
    names["bending_angle_max"] = ("bending_angle_max",)
    return names


def _target_residual(kind: TargetKind, b: Any, e: dict[str, Any], tp: Any, load: Any, ell: Any) -> Any:
    if kind is TargetKind.BENDING:
        return b[0:2] - tp[0:2]
    if kind is TargetKind.ORIENTATION:
        # the rotation error vee(R_t^T R - R^T R_t) / 2 (zero iff R = R_t for errors below pi), with
        # R_t rebuilt from the target parameters (u_x, u_y, dphi) as the arc's rotation
        rot, _ = pose_components(tp[0], tp[1], 0.0, tp[2], 0.0, CASADI)
        r_t = ca.vertcat(*[ca.horzcat(*rot[3 * i : 3 * i + 3]) for i in range(3)])
        d = r_t.T @ e["R"]
        return 0.5 * ca.vertcat(d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1])
    if kind is TargetKind.IMU_TILT:
        grav = load[4:7]
        g_hat = grav / ca.norm_2(grav)
        seen = e["R"].T @ g_hat
        return seen[0:2] - tp[0:2]
    if kind is TargetKind.POSITION:
        return (e["t"] - tp) / ell  # dimensionless, like the angles
    raise AssertionError(kind)  # pragma: no cover


def ik_nlp(kind: TargetKind, objective: Objective, model: BackboneModel) -> tuple[dict[str, Any], NlpLayout]:
    """The NLP ``{x, p, f, g}`` (CasADi SX) of the inverse statics problem and its layout.

    Parameters
    ----------
    kind : TargetKind
    objective : Objective
    model : BackboneModel
        The backbone model (its coordinates and tendon count).

    Returns
    -------
    nlp : dict
        ``x`` (nx,), ``p`` (np,), ``f`` scalar, ``g`` (ng,), plus ``target`` (the target residual
        expression, used by the nearest-feasible problem).
    layout : NlpLayout
    """
    lay = layout(kind, objective, model)
    n, npar = model.n_tendons, model.n_params
    x = ca.SX.sym("x", lay.nx)
    p = ca.SX.sym("p", lay.np)
    q, f_t = x[lay.coordinate_slice], x[lay.tension_slice]
    params = p[0:npar]
    load = p[npar : npar + LOAD_SIZE]
    tp = p[npar + LOAD_SIZE : npar + LOAD_SIZE + TARGET_SIZE]
    pretension = p[lay.np - 1]
    e = statics_expressions(model, q, params, f_t, load)
    bend = q[model.layout.bending]
    target = _target_residual(kind, bend, e, tp, load, params[0])
    rows = [e["residual"] / e["scale"], target, e["l"], ca.sumsqr(bend)]
    if objective is Objective.MIN_SUM_SQUARES:
        f = 0.5 * ca.sumsqr(f_t)
    elif objective is Objective.PRETENSION:
        f = 0.5 * ca.sumsqr(f_t - pretension)
    else:
        t = x[lay.nq + n]
        f = t + MIN_MAX_REGULARIZATION * 0.5 * ca.sumsqr(f_t)
        rows.append(f_t - t)
    g = ca.vertcat(*rows)
    return {"x": x, "p": p, "f": f, "g": g, "target": target}, lay


def bounds(
    design: Design, lay: NlpLayout, bending_tol_rad: float = BENDING_LIMIT_TOL_RAD
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(lbx, ubx, lbg, ubg)`` of the NLP for a design (inf where unbounded).

    The bending row admits ``theta <= theta_max + bending_tol_rad`` (default: the tolerance the
    trajectory planner admits, :data:`BENDING_LIMIT_TOL_RAD`); 0 gives the exact limit (used for
    the nearest feasible pose, which then lies on the limit, not beyond it).
    """
    lbx = np.full(lay.nx, -np.inf)
    ubx = np.full(lay.nx, np.inf)
    lbx[lay.tension_slice] = design.tension_min_N
    ubx[lay.tension_slice] = design.tension_max_N
    lbg = np.zeros(lay.ng)
    ubg = np.zeros(lay.ng)
    lbg[lay.length_slice] = design.tendon_length_min_m
    ubg[lay.length_slice] = design.tendon_length_max_m
    lbg[lay.bending_row] = -np.inf
    ubg[lay.bending_row] = (design.bending_angle_max_rad + bending_tol_rad) ** 2
    if lay.objective is Objective.MIN_MAX_TENSION:
        lbg[lay.bending_row + 1 :] = -np.inf
        ubg[lay.bending_row + 1 :] = 0.0
    return lbx, ubx, lbg, ubg
