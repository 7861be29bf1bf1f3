"""The inverse statics solver: target + load -> configuration, tensions, tendon lengths, servo angles.

Usage::

    solver = ik_solver(design)                                  # built once, cached
    result = solver.solve(BendingTarget(theta, phi), load)      # IKResult
    batch = solver.solve_batch(targets, load)                   # IKBatchResult

Success is judged on the KKT measures returned by the solve function (stationarity and bound
violation), identically for every :class:`Method`. A failed solve is never clamped: the elastic
problem of :mod:`cauto_opt.analysis.ik.feasibility` names what binds, and the nearest feasible
solution is returned only when asked for (``nearest=True``); otherwise the solution fields are NaN.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cauto_opt.analysis.ik import feasibility, structured
from cauto_opt.analysis.ik.codegen import CompiledIK
from cauto_opt.analysis.ik.method import Method, default_method, solve_function
from cauto_opt.analysis.ik.problem import (
    BENDING_LIMIT_TOL_RAD,
    TARGET_SIZE,
    Objective,
    Target,
    TargetKind,
    bounds,
    constraint_names,
    layout,
    parameter_vector,
    tendon_label,
)
from cauto_opt.errors import CompileError, InputError
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.bound import bind_model
from cauto_opt.model.design import Design
from cauto_opt.model.servo import (
    commanded_lengths_from_tensions,
    held_tendon_compliance_m_per_N,
    servo_angle_limits_rad,
    servo_angles_from_tendon_lengths,
)
from cauto_opt.model.statics import LOAD_SIZE, Load
from cauto_opt.model.tolerances import STATIONARITY_TOL, VIOLATION_TOL

__all__ = ["IKBatchResult", "IKResult", "IKSolver", "IKStatus", "ik_solver", "inverse_statics"]

_LOG = logging.getLogger(__name__)
_LOAD_CACHE_SIZE = 64
# A KKT point is accepted by STATIONARITY_TOL and VIOLATION_TOL, shared with the structured path
# and the generated C (:mod:`cauto_opt.model.tolerances`).
#: Stationarity accepted from the interior-point reference (it stops at its own tolerance) [N].
REFERENCE_STATIONARITY_TOL = 1e-5
#: Distance to a bound below which an inequality is reported as active (relative to its range).
ACTIVE_TOL = 1e-8


class IKStatus(enum.Enum):
    """Outcome of an IK solve."""

    OK = "ok"
    INFEASIBLE = "infeasible"


@dataclass(frozen=True)
class IKResult:
    """One inverse statics solution.

    Attributes
    ----------
    status : IKStatus
    configuration : ndarray, shape (4,)
        (theta, phi, dl, dphi) [rad, rad, m, rad] of the total bending coordinates; NaN when
        infeasible and no nearest solution was asked.
    bending_coordinates : ndarray, shape (4,)
        (u_x, u_y, dl, dphi) [rad, rad, m, rad].
    coordinates : ndarray, shape (nq,)
        All coordinates of the design's backbone model (the first four are the bending coordinates).
    tensions_N : ndarray, shape (n,)
    tendon_lengths_m : ndarray, shape (n,)
    servo_angles_rad : ndarray, shape (n,)
        Servo angles that hold the pose: they command the tendon lengths minus the stretch of
        elastic tendons under the tensions (:func:`~cauto_opt.model.servo.commanded_lengths_from_tensions`).
    binding : tuple of str
        Constraints that prevent the target (empty when ``status`` is OK), tendons numbered 1..n.
    active : tuple of str
        Inequalities at their limit in the returned solution, tendons numbered 1..n (e.g.
        ``"tension_min[2]"`` is tendon 2, array index 1).
    nearest : bool
        Whether the solution fields hold the nearest feasible solution of an infeasible target.
    method : Method
        Method that produced the solution.
    stationarity, violation : float
        KKT measures of the returned solution (NaN when none).
    x, lam_x, lam_g : ndarray
        Raw NLP solution and multipliers (for warm starts and KKT checks).
    """

    status: IKStatus
    configuration: np.ndarray
    bending_coordinates: np.ndarray
    coordinates: np.ndarray
    tensions_N: np.ndarray
    tendon_lengths_m: np.ndarray
    servo_angles_rad: np.ndarray
    binding: tuple[str, ...]
    active: tuple[str, ...]
    nearest: bool
    method: Method
    stationarity: float
    violation: float
    x: np.ndarray = field(repr=False)
    lam_x: np.ndarray = field(repr=False)
    lam_g: np.ndarray = field(repr=False)

    @property
    def ok(self) -> bool:
        """Whether the target was reached."""
        return self.status is IKStatus.OK


_RESULT_FIELDS = frozenset(f.name for f in dataclasses.fields(IKResult))


def _ik_result(**fields: Any) -> IKResult:
    """An :class:`IKResult` from all its fields, without the frozen dataclass's per-field
    ``object.__setattr__`` (the result is built once per solve, in the servo loop)."""
    assert fields.keys() == _RESULT_FIELDS
    result = object.__new__(IKResult)
    result.__dict__.update(fields)
    return result


@dataclass(frozen=True)
class IKBatchResult:
    """Solutions of m targets (arrays stacked along the first axis).

    Attributes
    ----------
    ok : ndarray of bool, shape (m,)
    configuration : ndarray, shape (m, 4)
    tensions_N, tendon_lengths_m, servo_angles_rad : ndarray, shape (m, n)
    results : tuple of IKResult
        The full result of every target whose fast solve failed (index -> result via ``failed``).
    failed : tuple of int
        Indices of the targets that needed the slow path.
    """

    ok: np.ndarray
    configuration: np.ndarray
    tensions_N: np.ndarray
    tendon_lengths_m: np.ndarray
    servo_angles_rad: np.ndarray
    failed: tuple[int, ...]
    results: tuple[IKResult, ...]


class IKSolver:
    """Inverse statics for one design, target kind, objective and method (solvers built once).

    Parameters
    ----------
    design : Design
    kind : TargetKind
    objective : Objective
    method : Method, optional
        :attr:`Method.SQP` (in-process, nothing to compile), :attr:`Method.COMPILED` (generated C;
        needs a C compiler and compiles once on first use, seconds for the constant-curvature
        model, then cached on disk; there Newton on the KKT conditions in C answers first,
        :mod:`cauto_opt.analysis.ik.kkt_c`, the generated SQP its fallback; for a model with shape
        coordinates, Newton on the KKT conditions with compiled statics,
        :mod:`cauto_opt.analysis.ik.structured`, minutes to compile once) or the
        :attr:`Method.IPOPT` reference; ``cauto-opt bench --select ik_`` measures them side by
        side. Default (None): :func:`~cauto_opt.analysis.ik.method.default_method`, COMPILED where
        a C compiler exists and the model has no shape coordinates, else SQP; a default that fails
        to compile falls back to SQP with a warning (an explicit COMPILED raises
        :class:`~cauto_opt.errors.CompileError`). ``self.method`` is the method chosen.
    """

    def __init__(
        self,
        design: Design,
        kind: TargetKind = TargetKind.BENDING,
        objective: Objective = Objective.MIN_SUM_SQUARES,
        method: Method | None = None,
    ) -> None:
        if not isinstance(kind, TargetKind):
            raise InputError("kind", kind, f"a TargetKind: {[k.name for k in TargetKind]}")
        if not isinstance(objective, Objective):
            raise InputError("objective", objective, f"an Objective: {[o.name for o in Objective]}")
        if method is not None and not isinstance(method, Method):
            raise InputError("method", method, f"a Method: {[m.name for m in Method]} (or None: the default)")
        self.design = design
        self.kind = kind
        self.objective = objective
        n = design.n_tendons
        self.bound = bind_model(design)
        self.model = model = self.bound.model
        self.layout = layout(kind, objective, model)
        self.bounds = bounds(design, self.layout)
        explicit = method is not None
        if method is None:
            method = default_method(model)
        if method is Method.COMPILED:
            try:
                self._build_compiled(design, kind, objective, model)
            except CompileError as exc:
                if explicit:
                    raise
                _LOG.warning("IK: the compiled solver cannot be built (%s); using Method.SQP", exc.reason)
                method = Method.SQP
        self.method = method
        if method is not Method.COMPILED:
            fn = solve_function(kind, objective, model, method)
            self._compiled = None
            self._fn = lambda *a: [np.asarray(v).ravel() for v in fn(*a)]
            self._casadi_fn = fn
        names = constraint_names(n)
        self._tension_names = (names["tension_min"], names["tension_max"])
        self._length_names = (names["tendon_length_min"], names["tendon_length_max"])
        self._servo_limits = servo_angle_limits_rad(design)
        self._zeros_g = np.zeros(self.layout.ng)
        self._default_load = Load.from_design(design)
        self._load_vectors: dict[Load, np.ndarray] = {}
        self._p_template = parameter_vector(design, Load(), np.zeros(TARGET_SIZE), 0.0)
        self._zeros_x = np.zeros(self.layout.nx)
        self._cache_constants()

    def _build_compiled(self, design: Design, kind: TargetKind, objective: Objective, model: BackboneModel) -> None:
        """Set up :attr:`Method.COMPILED` (raises :class:`CompileError` when it cannot be built)."""
        # a model with shape coordinates: the SQP's C code is too large to compile; Newton on
        # the KKT conditions with compiled statics, the SQP as its fallback
        use_structured = structured.supports(kind, objective, model)
        if not use_structured and model.nq > model.layout.shape.start:
            # the SQP's C code for a chain does not compile in reasonable time or memory (> 11 min, 9 GB)
            raise InputError("method", Method.COMPILED.value, "sqp or ipopt for this target and objective on a model with shape "
                             f"coordinates ({model.name}); compiled covers bending targets with the "
                             "min_sum_squares or pretension objective on the vertebra chain")  # fmt: skip
        if use_structured:
            # the reference for the active set and the starting pose: the constant-curvature
            # counterpart's compiled solver (a compiler works: the chain's statics need one too)
            arc = ik_solver(design.replace(backbone_model="constant_curvature"), kind, objective, Method.COMPILED)
            self._compiled = structured.StructuredIK(design, kind, objective, model, arc)
        else:
            self._compiled = CompiledIK(kind, objective, model)
        self._compiled.set_bounds(*self.bounds)
        compiled = self._compiled
        self._fn = lambda x0, p, lbx, ubx, lbg, ubg, lx0, lg0: compiled.solve_fixed_bounds(x0, p, lx0, lg0)

    def _cache_constants(self) -> None:
        """Plain-float copies of what every result needs (a Design looks attributes up slowly)."""
        d, lay = self.design, self.layout
        self._n = d.n_tendons
        self._f_lim = (float(d.tension_min_N), float(d.tension_max_N))
        self._l_lim = (float(d.tendon_length_min_m), float(d.tendon_length_max_m))
        self._theta_max = float(d.bending_angle_max_rad)
        self._f_tol = ACTIVE_TOL * (self._f_lim[1] - self._f_lim[0])
        self._l_tol = ACTIVE_TOL * (self._l_lim[1] - self._l_lim[0])
        self._names = (self._tension_names[0], self._tension_names[1], self._length_names[0], self._length_names[1])
        self._servo_out_names = tuple(
            (tendon_label("servo_angle_min", i), tendon_label("servo_angle_max", i)) for i in range(self._n)
        )
        # servo map of :mod:`cauto_opt.model.servo`, same operations in the same order
        self._servo_zero = np.deg2rad(np.asarray(d.servo_zero_offsets_deg, float))
        self._servo_dir = np.asarray(d.servo_directions, float)
        self._servo_ell = d.backbone_length_m
        self._servo_rho = d.spool_radius_m
        self._compliance = held_tendon_compliance_m_per_N(d)
        self._servo_zero_list = self._servo_zero.tolist()
        self._servo_dir_list = self._servo_dir.tolist()
        self._sl_coord, self._sl_tension, self._sl_length = lay.coordinate_slice, lay.tension_slice, lay.length_slice
        npar = self.model.n_params
        self._sl_target = slice(npar + LOAD_SIZE, npar + LOAD_SIZE + TARGET_SIZE)
        self._sl_load = slice(npar, npar + LOAD_SIZE)
        x0 = np.zeros(lay.nx)
        x0[lay.tension_slice] = d.tension_min_N
        x0[lay.bound_slice] = d.tension_min_N
        self._x0_template = x0
        self._guess_bending = self.kind in (TargetKind.BENDING, TargetKind.ORIENTATION)
        self._bending_slice = self.model.layout.bending

    # ------------------------------------------------------------------------------------------
    def parameters(self, target: Target, load: Load | None = None, pretension_N: float | None = None) -> np.ndarray:
        """NLP parameter vector of a target under a load (default: the design's carried mass, upright)."""
        if getattr(target, "kind", None) is not self.kind:
            raise InputError("target", type(target).__name__, f"a target of kind {self.kind.name} for this solver")
        load = self._default_load if load is None else load
        lv = self._load_vectors.get(load)
        if lv is None:
            if len(self._load_vectors) >= _LOAD_CACHE_SIZE:
                self._load_vectors.clear()
            lv = self._load_vectors[load] = load.vector()
        p = self._p_template.copy()
        p[self._sl_load] = lv
        p[self._sl_target] = target.vector(self.design, load)
        p[-1] = self._pretension(pretension_N)
        return p

    def _pretension(self, pretension_N: float | None) -> float:
        if self.objective is not Objective.PRETENSION:
            return 0.0
        d = self.design
        if pretension_N is None or not math.isfinite(pretension_N) or not d.tension_min_N <= pretension_N <= d.tension_max_N:
            raise InputError(
                "pretension_N", pretension_N, f"a tension in [tension_min_N, tension_max_N] = [{d.tension_min_N}, {d.tension_max_N}] N"
            )
        return float(pretension_N)

    def initial_guess(self, p: np.ndarray) -> np.ndarray:
        """Straight pose (or the target's bending vector) with every tension at its minimum."""
        x0 = self._x0_template.copy()
        if self._guess_bending:
            x0[self._bending_slice] = p[self._sl_target][0:2]
        return x0

    def solve(
        self,
        target: Target,
        load: Load | None = None,
        pretension_N: float | None = None,
        nearest: bool = False,
        warm_start: IKResult | None = None,
    ) -> IKResult:
        """Solve one target.

        Parameters
        ----------
        target : BendingTarget, OrientationTarget, ImuTiltTarget or PositionTarget
            Of this solver's kind.
        load : Load, optional
            Default: the design's carried mass at its centre of mass, upright base, no wrench.
        pretension_N : float, optional
            Required for :attr:`Objective.PRETENSION` [N].
        nearest : bool
            For an infeasible target, return the nearest feasible solution instead of NaN fields.
        warm_start : IKResult, optional
            A previous solution (e.g. of the previous servo cycle) to start from.
        """
        p = self.parameters(target, load, pretension_N)
        return self.solve_parameters(p, nearest=nearest, warm_start=warm_start)

    def solve_parameters(self, p: np.ndarray, nearest: bool = False, warm_start: IKResult | None = None) -> IKResult:
        """Solve for a raw NLP parameter vector ``p`` (see :func:`problem.parameter_vector`)."""
        lbx, ubx, lbg, ubg = self.bounds
        if warm_start is not None and warm_start.x.shape != (self.layout.nx,):
            raise InputError("warm_start", warm_start.x.shape, f"a result of a solver with {self.layout.nx} unknowns")
        if warm_start is not None and np.all(np.isfinite(warm_start.x)) and np.all(np.isfinite(warm_start.lam_g)):
            x0, lx0, lg0 = warm_start.x, warm_start.lam_x, warm_start.lam_g
        else:
            x0, lx0, lg0 = self.initial_guess(p), self._zeros_x, self._zeros_g
        x, g, lam_x, lam_g, stat, viol = self._fn(x0, p, lbx, ubx, lbg, ubg, lx0, lg0)
        stat, viol = float(stat[0]), float(viol[0])
        if stat <= STATIONARITY_TOL and viol <= VIOLATION_TOL:
            # status turns INFEASIBLE (with the solution kept) only if a servo would leave its range
            return self._result(IKStatus.OK, x, g, lam_x, lam_g, stat, viol, self.method)
        return self._slow_path(p, x0, nearest)

    # ------------------------------------------------------------------------------------------
    def _result(
        self, status: IKStatus, x: np.ndarray, g: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray,
        stat: float, viol: float, method: Method, binding: Sequence[str] = (), nearest: bool = False,
    ) -> IKResult:  # fmt: skip
        # plain-float arithmetic: a handful of numbers, where each numpy call costs more than its work
        coords = x[self._sl_coord].copy()
        tensions = x[self._sl_tension].copy()
        lengths = g[self._sl_length].copy()
        bx, by, dl, dphi = coords[:4].tolist()  # the bending coordinates lead every model's coordinates
        theta = math.hypot(bx, by)
        phi = math.atan2(by, bx) % (2.0 * math.pi) if theta > 0.0 else 0.0
        f_list, l_list = tensions.tolist(), lengths.tolist()
        # servo_angles_from_tendon_lengths(commanded_lengths_from_tensions(...)): the same operations
        # in the same order on the same doubles, so the same angles to the last bit
        ell, rho, c = self._servo_ell, self._servo_rho, self._compliance
        zero, sign = self._servo_zero_list, self._servo_dir_list
        servo_list = [zero[i] + sign[i] * (ell - (l_list[i] - c * f_list[i])) / rho for i in range(self._n)]
        active = self._active(f_list, l_list, theta)
        binding = tuple(binding)
        lo, hi = self._servo_limits
        if not all(lo <= a <= hi for a in servo_list):
            names = self._servo_out_names
            servo_out = [names[i][0] for i, a in enumerate(servo_list) if a < lo] + [
                names[i][1] for i, a in enumerate(servo_list) if a > hi
            ]
            if servo_out:  # never command a servo outside its range silently
                status = IKStatus.INFEASIBLE
                binding = binding + tuple(s for s in servo_out if s not in binding)
        return _ik_result(
            status=status,
            configuration=np.array([theta, phi, dl, dphi]),
            bending_coordinates=np.array([bx, by, dl, dphi]),
            coordinates=coords,
            tensions_N=tensions,
            tendon_lengths_m=lengths,
            servo_angles_rad=np.array(servo_list),
            binding=binding,
            active=active,
            nearest=nearest,
            method=method,
            stationarity=stat,
            violation=viol,
            x=x,
            lam_x=lam_x,
            lam_g=lam_g,
        )

    def _active(self, tensions: Sequence[float], lengths: Sequence[float], theta: float) -> tuple[str, ...]:
        f_min, f_max = self._f_lim
        l_min, l_max = self._l_lim
        f_tol, l_tol = self._f_tol, self._l_tol
        f_lo, f_hi, l_lo, l_hi = self._names
        out: list[str] = []
        for i in range(self._n):
            f, ln = tensions[i], lengths[i]
            if f - f_min <= f_tol:
                out.append(f_lo[i])
            if f_max - f <= f_tol:
                out.append(f_hi[i])
            if ln - l_min <= l_tol:
                out.append(l_lo[i])
            if l_max - ln <= l_tol:
                out.append(l_hi[i])
        if self._theta_max - theta <= ACTIVE_TOL * self._theta_max:
            out.append("bending_angle_max")
        return tuple(out)

    def _evaluate_reference(self, p: np.ndarray, x0: np.ndarray) -> tuple[list[np.ndarray], float, float]:
        fn = solve_function(self.kind, self.objective, self.model, Method.IPOPT)
        lbx, ubx, lbg, ubg = self.bounds
        out = [np.asarray(v).ravel() for v in fn(x0, p, lbx, ubx, lbg, ubg, self._zeros_x, self._zeros_g)]
        return out, float(out[4][0]), float(out[5][0])

    def _kkt_of(self, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, float]:
        from cauto_opt.analysis.ik.method import kkt_function

        _, g = kkt_function(self.kind, self.objective, self.model)(x, p, self._zeros_g, self._zeros_x)
        g = np.asarray(g).ravel()
        lbx, ubx, lbg, ubg = self.bounds
        viol = max(0.0, float(np.max(np.maximum(lbg - g, g - ubg))), float(np.max(np.maximum(lbx - x, x - ubx))))
        return g, viol

    def _nan_result(self, binding: Sequence[str]) -> IKResult:
        n = self.design.n_tendons
        nan4, nann = np.full(4, np.nan), np.full(n, np.nan)
        return IKResult(
            status=IKStatus.INFEASIBLE, configuration=nan4, bending_coordinates=nan4.copy(),
            coordinates=np.full(self.layout.nq, np.nan), tensions_N=nann,
            tendon_lengths_m=nann.copy(), servo_angles_rad=nann.copy(), binding=tuple(binding), active=(),
            nearest=False, method=self.method, stationarity=math.nan, violation=math.nan,
            x=np.full(self.layout.nx, np.nan), lam_x=np.full(self.layout.nx, np.nan), lam_g=np.full(self.layout.ng, np.nan),
        )  # fmt: skip

    def _slow_path(self, p: np.ndarray, x0: np.ndarray, nearest: bool) -> IKResult:
        diag = feasibility.diagnose(self.design, self.kind, p, x0)
        binding = diag.binding
        if diag.feasible:  # the fast method failed numerically: fall back to the reference
            out, stat, viol = self._evaluate_reference(p, x0)
            if stat <= REFERENCE_STATIONARITY_TOL and viol <= VIOLATION_TOL:
                return self._result(IKStatus.OK, *out[:4], stat, viol, Method.IPOPT)
            # on the boundary of the feasible set within the slack tolerance: name the marginal ones
            binding = diag.marginal() or (feasibility.REACHABLE_SET,)
        if not nearest:
            return self._nan_result(binding)
        exact = bounds(self.design, self.layout, bending_tol_rad=0.0)  # nearest: on the limit, not beyond
        x, ok = feasibility.nearest_feasible(self.design, self.kind, self.objective, p, x0, exact)
        if not ok:
            return self._nan_result(binding)
        g, viol = self._kkt_of(x, p)
        nan_x, nan_g = np.full(self.layout.nx, np.nan), np.full(self.layout.ng, np.nan)
        res = self._result(IKStatus.INFEASIBLE, x, g, nan_x, nan_g, math.nan, viol, Method.IPOPT, binding, nearest=True)
        return res

    # ------------------------------------------------------------------------------------------
    def solve_batch(
        self, targets: Sequence[Target], load: Load | None = None, pretension_N: float | None = None, nearest: bool = False
    ) -> IKBatchResult:
        """Solve many targets in one call (one C loop for :attr:`Method.COMPILED`).

        Parameters
        ----------
        targets : sequence of Target, length m
        load : Load, optional
            Shared by all targets.

        Returns
        -------
        IKBatchResult
        """
        if len(targets) == 0:
            raise InputError("targets", [], "at least one target")
        ps = np.stack([self.parameters(t, load, pretension_N) for t in targets])
        return self.solve_parameters_batch(ps, nearest=nearest)

    def solve_parameters_batch(self, ps: np.ndarray, nearest: bool = False) -> IKBatchResult:
        """Batch solve for raw parameter vectors, shape (m, np)."""
        ps = np.atleast_2d(np.asarray(ps, dtype=float))
        m = ps.shape[0]
        lay = self.layout
        x0 = np.stack([self.initial_guess(p) for p in ps])
        lbx, ubx, lbg, ubg = self.bounds
        if self._compiled is not None:
            x, g, _lx, _lg, stat, viol = self._compiled.batch(x0, ps, lbx, ubx, lbg, ubg, self._zeros_x, self._zeros_g)
        else:
            fn = self._batch_function(m)
            outs = fn(x0.T, ps.T, lbx, ubx, lbg, ubg, self._zeros_x, self._zeros_g)
            x, g, _lx, _lg, stat, viol = (np.asarray(o).T.reshape(m, -1) for o in outs)
        ok = (stat[:, 0] <= STATIONARITY_TOL) & (viol[:, 0] <= VIOLATION_TOL)
        b = self.model.bending_coordinates_from_coordinates(x[:, lay.coordinate_slice])
        theta = np.hypot(b[:, 0], b[:, 1])
        phi = np.where(theta > 0.0, np.mod(np.arctan2(b[:, 1], b[:, 0]), 2.0 * np.pi), 0.0)
        conf = np.stack([theta, phi, b[:, 2], b[:, 3]], axis=-1)
        tensions = x[:, lay.tension_slice].copy()
        lengths = g[:, lay.length_slice].copy()
        servo = servo_angles_from_tendon_lengths(self.design, commanded_lengths_from_tensions(self.design, lengths, tensions))
        lo, hi = self._servo_limits
        ok &= np.all((servo >= lo) & (servo <= hi), axis=-1) & (theta <= self.design.bending_angle_max_rad + BENDING_LIMIT_TOL_RAD)
        failed = tuple(int(i) for i in np.flatnonzero(~ok))
        results = []
        for i in failed:
            r = self.solve_parameters(ps[i], nearest=nearest)
            results.append(r)
            conf[i], tensions[i], lengths[i], servo[i] = r.configuration, r.tensions_N, r.tendon_lengths_m, r.servo_angles_rad
            ok[i] = r.ok
        return IKBatchResult(ok=ok, configuration=conf, tensions_N=tensions, tendon_lengths_m=lengths,
                             servo_angles_rad=servo, failed=failed, results=tuple(results))  # fmt: skip

    @functools.lru_cache(maxsize=8)  # noqa: B019 - one solver object per design, few batch sizes
    def _batch_function(self, m: int) -> Any:
        return self._casadi_fn.map(m, "serial")


@functools.lru_cache(maxsize=32)
def ik_solver(
    design: Design,
    kind: TargetKind = TargetKind.BENDING,
    objective: Objective = Objective.MIN_SUM_SQUARES,
    method: Method | None = None,
) -> IKSolver:
    """Cached :class:`IKSolver` (one per design, kind, objective and method; None: the default
    method, :func:`~cauto_opt.analysis.ik.method.default_method`)."""
    return IKSolver(design, kind, objective, method)


def inverse_statics(
    design: Design,
    target: Target,
    load: Load | None = None,
    objective: Objective = Objective.MIN_SUM_SQUARES,
    method: Method | None = None,
    pretension_N: float | None = None,
    nearest: bool = False,
) -> IKResult:
    """Solve one target with a cached solver (see :meth:`IKSolver.solve`)."""
    return ik_solver(design, target.kind, objective, method).solve(target, load, pretension_N, nearest)
