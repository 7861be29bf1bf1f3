"""Servo commands from the inverse statics: bending vector ``u`` -> servo angles under load.

The planner works in the bending vector ``u`` (:mod:`~cauto_opt.analysis.trajectory.space`), but the
servo angles it commands must be those the inverse statics (:mod:`cauto_opt.analysis.ik`) gives for
that bending vector: the backbone compresses under the tendon tensions (``dl = -sum(F) / k_c``) and
the carried mass loads it, so the purely kinematic map at ``dl = 0`` commands tendons that are too
long (slack) and a pose that is not the planned one.

Tension distribution
--------------------
:attr:`Objective.PRETENSION`: the tensions closest to a pretension ``F_pre`` (default
:data:`DEFAULT_PRETENSION_PER_MIN` times ``tension_min_N``, 2 N for the preset) that balance the load,
with ``F_min <= F <= F_max``. With every tendon well above ``F_min`` no tension bound is active
anywhere in the workspace, so the map ``u -> servo angles`` is smooth (one active set); the minimum
sum of squares instead puts the unloaded tendons at ``F_min`` and the map has kinks where that set
changes (a polynomial fit is then off by ~1e-3 rad). For the preset at 0.8 kg the compression is
about -0.317 mm and varies by < 2 um over the workspace.

Two evaluations of the same map
-------------------------------
* **Exact** (offline, :meth:`ServoCommandMap.exact`): batched IK at every sampled ``u``
  (:attr:`Method.COMPILED` when a C compiler is available, else :attr:`Method.SQP`).
* **Fitted** (streaming, :meth:`ServoCommandMap.servo_angles`, :class:`FastServoMap`): the affine
  kinematic map at the loaded elongation plus a bivariate polynomial of degree :data:`FIT_DEGREE`
  fitted by least squares to IK solutions on a polar grid at start-up, then verified against IK at
  other points (:attr:`ServoCommandMap.fit_error_rad`; refused above :data:`FIT_TOL_RAD`). Its
  derivatives give the servo velocities and accelerations of the samples.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.analysis.ik import Method, Objective, ik_solver
from cauto_opt.analysis.ik.codegen import c_compiler
from cauto_opt.analysis.ik.problem import BendingTarget, TargetKind
from cauto_opt.analysis.trajectory.errors import PlanningError
from cauto_opt.analysis.trajectory.model_maps import affine_tendon_model, bending_vector, is_affine, radial_limit_affine
from cauto_opt.errors import InputError
from cauto_opt.model.bound import BoundModel, bending_angle_and_direction, bind_model, configuration_parts, design_of
from cauto_opt.model.design import Design
from cauto_opt.model.statics import Load, check_payload_kg

__all__ = [
    "DEFAULT_PRETENSION_PER_MIN",
    "FIT_DEGREE",
    "FIT_TOL_RAD",
    "FastServoMap",
    "ServoCommandMap",
    "StaticsSettings",
    "servo_command_map",
]

#: Default pretension as a multiple of the design's minimum tension (2 N for the preset).
DEFAULT_PRETENSION_PER_MIN = 4.0
#: Total degree of the polynomial correction of the fitted map.
FIT_DEGREE = 4
#: Largest accepted difference between the fitted map and the IK [rad] (1e-6 rad of servo is
#: 0.01 um of tendon for a 10 mm spool, far below one pulse quantum).
FIT_TOL_RAD = 1e-6
#: Polar fitting grid: directions and radii (fractions of the border radius at the loaded elongation).
_FIT_DIRECTIONS = 72
_FIT_FRACTIONS = (0.0, 0.25, 0.5, 0.7, 0.85, 0.95, 0.99)
#: Verification points: directions offset by half a grid step, radii between the fitting radii.
_CHECK_DIRECTIONS = 61
_CHECK_FRACTIONS = (0.12, 0.37, 0.6, 0.78, 0.9, 0.97)
#: Doublings of the default pretension tried when tension bounds become active.
_PRETENSION_DOUBLINGS = 4


@dataclass(frozen=True)
class StaticsSettings:
    """Load and tension distribution of the commanded servo angles.

    Attributes
    ----------
    payload_kg : float or None
        Carried mass [kg]; None: the design's ``carried_mass_kg``.
    pretension_N : float or None
        Pretension of :attr:`Objective.PRETENSION` [N]; None: ``DEFAULT_PRETENSION_PER_MIN * tension_min_N``.
    method : Method or None
        IK method; None: COMPILED when a C compiler is available and the model has affine tendon
        lengths (constant curvature), else SQP.
    """

    payload_kg: float | None = None
    pretension_N: float | None = None
    method: Method | None = None

    def __post_init__(self) -> None:
        if self.payload_kg is not None:
            check_payload_kg(self.payload_kg)
        if self.pretension_N is not None and not (math.isfinite(self.pretension_N) and self.pretension_N > 0.0):
            raise InputError("pretension_N", self.pretension_N, "a finite tension > 0 N")
        if self.method is not None and not isinstance(self.method, Method):
            raise InputError("method", self.method, f"a Method: {[m.name for m in Method]}")

    def resolved(self, design: Design | BoundModel) -> tuple[Load, float, Method]:
        """``(load, pretension [N], method)`` for a design (pretension checked against its range)."""
        bm = bind_model(design)
        design = bm.design
        load = Load.from_design(design, self.payload_kg) if self.payload_kg is not None else Load.from_design(design)
        pre = (
            min(DEFAULT_PRETENSION_PER_MIN * design.tension_min_N, design.tension_max_N)
            if self.pretension_N is None
            else float(self.pretension_N)
        )
        if not design.tension_min_N <= pre <= design.tension_max_N:
            raise InputError("pretension_N", pre, f"a tension in [{design.tension_min_N:g}, {design.tension_max_N:g}] N")
        if self.method is not None:
            method = self.method
        elif c_compiler() is not None and is_affine(bm):
            method = Method.COMPILED
        else:
            # the generated C of a model with internal shape (vertebrae: 4 N coordinates) takes
            # minutes to compile (> 300 s for N = 8 measured): the in-process SQP is the default there
            method = Method.SQP
        return load, pre, method


def _exponents(degree: int) -> tuple[tuple[int, int], ...]:
    return tuple((i, j) for i in range(degree + 1) for j in range(degree + 1 - i))


@dataclass(frozen=True, eq=False)
class ExactCommands:
    """IK servo commands of many bending vectors.

    Attributes
    ----------
    ok : ndarray of bool, shape (N,)
        IK solved (statically achievable, every limit held).
    servo_angles_rad : ndarray, shape (N, n)
        [rad] (NaN where not ok).
    tensions_N : ndarray, shape (N, n)
    configuration : ndarray, shape (N, 4)
        (theta, phi, dl, dphi) of the IK equilibrium.
    tendon_lengths_m : ndarray, shape (N, n)
        Geometric tendon lengths of the IK equilibrium [m] (the servos command these minus the
        stretch ``F / k_s`` of elastic tendons).
    """

    ok: np.ndarray
    servo_angles_rad: np.ndarray
    tensions_N: np.ndarray
    configuration: np.ndarray
    tendon_lengths_m: np.ndarray


@dataclass(frozen=True, eq=False)
class ServoCommandMap:
    """Servo angles of bending vectors under a load, with all tendons taut (see the module docstring).

    Attributes
    ----------
    design : Design
    load : Load
    pretension_N : float
    method : Method
    dl_m : float
        Elongation of the IK equilibrium at the straight pose [m] (negative: compression).
    offset_rad : ndarray, shape (n,)
        IK servo angles at ``u = 0`` [rad].
    matrix : ndarray, shape (n, 2)
        Kinematic ``d angle / d u`` at constant elongation [rad/rad].
    coefficients : ndarray, shape (m, n)
        Polynomial correction in ``u / scale`` (exponents :attr:`exponents`) [rad].
    exponents : tuple of (int, int), length m
    scale_rad : float
        Normalisation of ``u`` in the polynomial (the design's bending-angle limit) [rad].
    fit_error_rad : float
        Largest ``|fitted - IK|`` servo angle at the verification points [rad].
    length_deviation_m : (float, float)
        Smallest and largest IK tendon length minus the affine length at :attr:`dl_m` over the fitting
        and verification points [m] (the planning space widens its margins by these).
    tension_range_N : (float, float)
        Smallest and largest IK tension at those points [N].
    """

    design: Design
    load: Load
    pretension_N: float
    method: Method
    dl_m: float
    offset_rad: np.ndarray
    matrix: np.ndarray
    coefficients: np.ndarray
    exponents: tuple[tuple[int, int], ...]
    scale_rad: float
    fit_error_rad: float
    length_deviation_m: tuple[float, float]
    tension_range_N: tuple[float, float]

    # ---------------------------------------------------------------- fitted map (batched)
    def _powers(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = u[..., 0:1] / self.scale_rad
        y = u[..., 1:2] / self.scale_rad
        deg = max(i + j for i, j in self.exponents)
        k = np.arange(deg + 1)
        return x**k, y**k  # (..., deg + 1)

    def servo_angles(self, u: object) -> np.ndarray:
        """Fitted servo angles [rad], shape (..., 2) -> (..., n)."""
        u = np.asarray(u, float)
        xp, yp = self._powers(u)
        basis = np.stack([xp[..., i] * yp[..., j] for i, j in self.exponents], axis=-1)
        return self.offset_rad + u @ self.matrix.T + basis @ self.coefficients

    def jacobian(self, u: object) -> np.ndarray:
        """``d angle / d u`` of the fitted map [rad/rad], shape (..., 2) -> (..., n, 2)."""
        u = np.asarray(u, float)
        xp, yp = self._powers(u)
        s = self.scale_rad
        dx = np.stack([i * xp[..., max(i - 1, 0)] * yp[..., j] for i, j in self.exponents], axis=-1) / s
        dy = np.stack([j * xp[..., i] * yp[..., max(j - 1, 0)] for i, j in self.exponents], axis=-1) / s
        return self.matrix + np.stack([dx @ self.coefficients, dy @ self.coefficients], axis=-1)

    def hessian_contraction(self, u: object, du: object) -> np.ndarray:
        """``d2 angle / du2 [du, du]`` of the fitted map [rad/rad^2 * du^2], shapes (..., 2) -> (..., n)."""
        u, du = np.asarray(u, float), np.asarray(du, float)
        xp, yp = self._powers(u)
        s2 = self.scale_rad**2
        a, b = du[..., 0:1], du[..., 1:2]

        def p(arr: np.ndarray, e: int) -> np.ndarray:
            return arr[..., e] if e >= 0 else np.zeros(arr.shape[:-1])

        terms = [
            (i * (i - 1) * p(xp, i - 2) * p(yp, j) * a[..., 0] ** 2
             + 2 * i * j * p(xp, i - 1) * p(yp, j - 1) * a[..., 0] * b[..., 0]
             + j * (j - 1) * p(xp, i) * p(yp, j - 2) * b[..., 0] ** 2) / s2
            for i, j in self.exponents
        ]  # fmt: skip
        return np.stack(terms, axis=-1) @ self.coefficients

    def summary(self) -> dict[str, object]:
        """Unit-suffixed figures of the map for reports."""
        return {
            "payload_kg": self.load.mass_kg,
            "pretension_N": self.pretension_N,
            "ik_method": self.method.value,
            "dl_mm": 1e3 * self.dl_m,
            "fit_error_rad": self.fit_error_rad,
            "length_deviation_um": [1e6 * self.length_deviation_m[0], 1e6 * self.length_deviation_m[1]],
            "tension_range_N": list(self.tension_range_N),
        }

    def fast(self) -> FastServoMap:
        """Plain-Python evaluator of the fitted map for the streaming hot path."""
        return FastServoMap(self)

    # ---------------------------------------------------------------- exact map
    def exact(self, u: object) -> ExactCommands:
        """IK servo angles of bending vectors, shape (N, 2) -> :class:`ExactCommands`."""
        u = np.atleast_2d(np.asarray(u, float))
        return _solve(self.design, self.load, self.pretension_N, self.method, u)


class FastServoMap:
    """The fitted map in plain Python floats (one evaluation per control cycle, ~ a few us)."""

    __slots__ = ("_rows", "_terms", "_inv_scale", "_deg")

    def __init__(self, m: ServoCommandMap) -> None:
        self._rows = tuple((float(o), float(r[0]), float(r[1])) for o, r in zip(m.offset_rad, m.matrix, strict=True))
        self._terms = tuple((i, j, tuple(float(c) for c in m.coefficients[k])) for k, (i, j) in enumerate(m.exponents))
        self._inv_scale = 1.0 / m.scale_rad
        self._deg = max(i + j for i, j in m.exponents)

    def servo_angles(self, x: float, y: float) -> list[float]:
        """Servo angles [rad] of the bending vector ``(x, y)`` [rad]."""
        out = [o + sx * x + sy * y for o, sx, sy in self._rows]
        xs, ys = x * self._inv_scale, y * self._inv_scale
        xp, yp = [1.0], [1.0]
        for _ in range(self._deg):
            xp.append(xp[-1] * xs)
            yp.append(yp[-1] * ys)
        n = len(out)
        for i, j, c in self._terms:
            m = xp[i] * yp[j]
            for k in range(n):
                out[k] += c[k] * m
        return out


def _solve(design: Design, load: Load, pretension: float, method: Method, u: np.ndarray) -> ExactCommands:
    solver = ik_solver(design, TargetKind.BENDING, Objective.PRETENSION, method)
    theta, phi = bending_angle_and_direction(u)
    targets = [BendingTarget(float(t), float(p)) for t, p in zip(theta, phi, strict=True)]
    r = solver.solve_batch(targets, load, pretension)
    ok = np.asarray(r.ok, bool) & np.all(np.isfinite(r.servo_angles_rad), axis=-1)
    return ExactCommands(
        ok=ok, servo_angles_rad=r.servo_angles_rad, tensions_N=r.tensions_N, configuration=r.configuration,
        tendon_lengths_m=r.tendon_lengths_m,
    )  # fmt: skip


def exact_commands(design: Design | BoundModel, statics: StaticsSettings, u: Any) -> ExactCommands:
    """IK servo commands of bending vectors ``u`` (N, 2) [rad] under ``statics`` (its pretension as
    given, or the default level; no doubling)."""
    design = design_of(design)
    load, pre, method = statics.resolved(design)
    return _solve(design, load, pre, method, np.asarray(u, float).reshape(-1, 2))


def _polar(design: Design | BoundModel, dl: float, n_dir: int, fractions: tuple[float, ...], offset: float) -> np.ndarray:
    """Bending vectors on a polar grid: ``fractions`` of the affine border at elongation ``dl``."""
    phi = offset + np.linspace(0.0, 2.0 * np.pi, n_dir, endpoint=False)
    bm = bind_model(design)
    l0, l_u, _ = affine_tendon_model(bm, dl)
    rad = radial_limit_affine(bm, l0, l_u, phi)
    pts = [np.zeros((1, 2))] if 0.0 in fractions else []
    for f in fractions:
        if f > 0.0:
            pts.append(bending_vector(f * rad, phi))
    return np.concatenate(pts)


def servo_command_map(design: Design | BoundModel, statics: StaticsSettings | None = None) -> ServoCommandMap:
    """Fit and verify the servo command map of a design under a load (cached).

    Without an explicit pretension, the default ``DEFAULT_PRETENSION_PER_MIN * tension_min_N`` is
    doubled (up to ``tension_max_N``, :data:`_PRETENSION_DOUBLINGS` times) until no tension reaches
    ``tension_min_N`` on the fitting and verification grids and the fit holds :data:`FIT_TOL_RAD`.

    Raises
    ------
    InputError
        The straight pose is not statically achievable under the load.
    PlanningError
        The fitted map is off the IK by more than :data:`FIT_TOL_RAD` (e.g. a pretension so low
        that tension bounds become active).
    """
    return _servo_command_map(design_of(design), statics)


@functools.lru_cache(maxsize=16)
def _servo_command_map(design: Design, statics: StaticsSettings | None) -> ServoCommandMap:
    statics = statics or StaticsSettings()
    load, pre, method = statics.resolved(design)
    if statics.pretension_N is not None:
        return _fit_map(design, load, pre, method)
    last: PlanningError | None = None
    for _ in range(_PRETENSION_DOUBLINGS + 1):
        try:
            m = _fit_map(design, load, pre, method)
        except PlanningError as e:
            last = e
        else:
            if m.tension_range_N[0] > design.tension_min_N:
                return m
            last = PlanningError(f"tension_min_N reached at pretension {pre:g} N")
        if pre >= design.tension_max_N:
            break
        pre = min(2.0 * pre, design.tension_max_N)
    raise PlanningError(f"no pretension up to {pre:g} N gives a smooth, verified servo map: {last}")


def _fit_map(design: Design, load: Load, pre: float, method: Method) -> ServoCommandMap:
    zero = _solve(design, load, pre, method, np.zeros((1, 2)))
    if not zero.ok[0]:
        raise InputError(
            "design", design.name, f"a design whose straight pose is statically achievable under the load (pretension {pre:g} N)"
        )
    dl = float(configuration_parts(zero.configuration)[2][0])
    l0, l_u, _ = affine_tendon_model(design, dl)
    # servo angle = z + s (ell - l) / rho (cauto_opt.model.servo): d angle / d u = -s / rho d l / d u
    matrix = -np.asarray(design.servo_directions, float)[:, None] * l_u / design.spool_radius_m
    offset = zero.servo_angles_rad[0]
    scale = design.bending_angle_max_rad
    exps = _exponents(FIT_DEGREE)
    fit_u = _polar(design, dl, _FIT_DIRECTIONS, _FIT_FRACTIONS, 0.0)
    fit = _solve(design, load, pre, method, fit_u)
    fu = fit_u[fit.ok]
    x, y = fu[:, 0] / scale, fu[:, 1] / scale
    basis = np.stack([x**i * y**j for i, j in exps], axis=-1)
    resid = fit.servo_angles_rad[fit.ok] - offset - fu @ matrix.T
    coeffs, *_ = np.linalg.lstsq(basis, resid, rcond=None)
    m = ServoCommandMap(
        design=design, load=load, pretension_N=pre, method=method, dl_m=dl, offset_rad=offset, matrix=matrix,
        coefficients=coeffs, exponents=exps, scale_rad=scale, fit_error_rad=math.nan,
        length_deviation_m=(0.0, 0.0), tension_range_N=(math.nan, math.nan),
    )  # fmt: skip
    chk_u = _polar(design, dl, _CHECK_DIRECTIONS, _CHECK_FRACTIONS, np.pi / _CHECK_DIRECTIONS)
    chk = _solve(design, load, pre, method, chk_u)
    err = float(np.max(np.abs(m.servo_angles(chk_u[chk.ok]) - chk.servo_angles_rad[chk.ok]))) if np.any(chk.ok) else math.inf
    if not err <= FIT_TOL_RAD:
        raise PlanningError(
            f"fitted servo map off the inverse statics by {err:.3g} rad > {FIT_TOL_RAD:g} rad "
            f"(pretension {pre:g} N too low for a smooth tension distribution? raise it)"
        )
    all_u = np.concatenate([fu, chk_u[chk.ok]])
    all_t = np.concatenate([fit.tensions_N[fit.ok], chk.tensions_N[chk.ok]])
    ik_len = np.concatenate([fit.tendon_lengths_m[fit.ok], chk.tendon_lengths_m[chk.ok]])
    dev = ik_len - (l0 + all_u @ l_u.T)
    return ServoCommandMap(
        design=design, load=load, pretension_N=pre, method=method, dl_m=dl, offset_rad=offset, matrix=matrix,
        coefficients=coeffs, exponents=exps, scale_rad=scale, fit_error_rad=err,
        length_deviation_m=(float(np.min(dev)), float(np.max(dev))),
        tension_range_N=(float(np.min(all_t)), float(np.max(all_t))),
    )  # fmt: skip
