"""Gradient-based design optimisation in CasADi (IPOPT): the workspace border as discretised constraints.

Problem (for the objective ``theta_all_directions_rad``)::

    maximise   theta
    over       the study's design variables x (within their bounds) and theta >= 0
    subject to l_min(x) <= l_i(theta cos phi_k, theta sin phi_k, 0, 0; ell(x), r(x)) <= l_max(x)
               theta <= bending_angle_max(x)
               for every direction phi_k = 2 pi k / K and every tendon i,

plus the design validator's own conditions (straight pose within the tendon range, positive
tendon lengths) and, when the study constrains ``servo_range_excess_rad <= 0``, servo angles within
the servo range at every border pose. The tendon lengths are the model's symbolic expressions
(``BoundModel.functions.fk`` of the design's bound model, called with a symbolic parameter vector
``[ell, r, alphas]``); the servo map is
read off :mod:`cauto_opt.model.servo` (it is affine in the tendon length and in ell).

For the objective ``wrench_theta_all_directions_rad`` every border pose must in addition be held
under every load case: per direction k and load case c there are tensions F_kc in [F_min, F_max]
and deflections (dl_kc, dphi_kc) that satisfy the model's equilibrium
(:func:`~cauto_opt.model.statics.casadi_statics`: ``K b + J_l^T F - J_pose^T w(b) = 0`` with the
stiffness and geometry symbolic). Only fixed loads (no ``wrench_box``) are supported there.

Each start point is one task; the design it converges to is evaluated with the same evaluation
function as every grid design, so the stored metrics never depend on the optimiser's discretisation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.bound import BoundModel, bind_model
from cauto_opt.model.design import Design, design_keys
from cauto_opt.model.servo import servo_angle_limits_rad, servo_angles_from_tendon_lengths
from cauto_opt.model.statics import Load, casadi_statics
from cauto_opt.study.metrics import Metric

__all__ = ["GRADIENT_OBJECTIVES", "check_gradient_problem", "optimise_from"]

#: Objectives the gradient method can optimise (maximised).
GRADIENT_OBJECTIVES = (Metric.THETA_ALL_DIRECTIONS, Metric.WRENCH_THETA_ALL_DIRECTIONS)
#: Constraints it can model (as ``max = 0``).
GRADIENT_CONSTRAINTS = (Metric.SERVO_RANGE_EXCESS,)
#: Variables it can handle: the ones that enter the geometric workspace and the servo map.
GRADIENT_FIELDS = (
    "backbone_length_m",
    "tendon_radius_m",
    "tendon_length_min_m",
    "tendon_length_max_m",
    "bending_angle_max_deg",
    "bending_stiffness_Nm_per_rad",
    "tension_max_N",
)
_LENGTH_SCALE_M = 1e-2  # constraint scaling: 10 mm
_TENSION_SCALE_N = 10.0  # variable scaling of the tensions
_MIN_GAP_M = 1e-6  # tendon_length_min < tendon_length_max by at least this
_ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_PROBE_M = 1e-3


def check_gradient_problem(study: Any, src: str | None = None) -> None:
    """Refuse a study the gradient method cannot solve faithfully, naming the offending key."""
    if len(study.objectives) != 1:
        raise InputError("objectives", len(study.objectives), "exactly one objective for method = \"gradient\"", src)
    obj = study.objectives[0]
    if obj.metric not in GRADIENT_OBJECTIVES or obj.sense.value != "maximize":
        raise InputError(
            "objectives[0].metric",
            obj.metric.value,
            f"for method = \"gradient\": maximize one of {', '.join(m.value for m in GRADIENT_OBJECTIVES)}",
            src,
        )
    for i, c in enumerate(study.constraints):
        if c.metric not in GRADIENT_CONSTRAINTS or c.max != 0.0 or c.min is not None:
            raise InputError(
                f"constraints[{i}]",
                c.metric.value,
                f"for method = \"gradient\": only {', '.join(m.value for m in GRADIENT_CONSTRAINTS)} with max = 0",
                src,
            )
    if obj.metric is Metric.WRENCH_THETA_ALL_DIRECTIONS:
        for i, lc in enumerate(study.load_cases):
            if any(lc.wrench_box):
                raise InputError(f"load_cases[{i}].wrench_box", list(lc.wrench_box),
                                 "all zero for method = \"gradient\" (fixed loads only; use a fixed wrench)", src)  # fmt: skip
    for i, v in enumerate(study.variables):
        if v.field not in GRADIENT_FIELDS:
            raise InputError(f"variables[{i}].field", v.field, f"for method = \"gradient\": one of {', '.join(GRADIENT_FIELDS)}", src)


def _servo_affine(design: Design) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Servo angle ``a_i = c0_i + cl_i l_i + ce_i ell`` read off the servo model (affine in l and ell)."""
    n = design.n_tendons
    ell = design.backbone_length_m
    a0 = servo_angles_from_tendon_lengths(design, np.full(n, ell))
    a_l = servo_angles_from_tendon_lengths(design, np.full(n, ell + _PROBE_M))
    d2 = design.replace(
        backbone_length_m=ell + _PROBE_M,
        tendon_length_max_m=max(design.tendon_length_max_m, ell + 2 * _PROBE_M),
    )
    a_e = servo_angles_from_tendon_lengths(d2, np.full(n, ell))
    cl = (a_l - a0) / _PROBE_M
    ce = (a_e - a0) / _PROBE_M
    c0 = a0 - cl * ell - ce * ell
    return c0, cl, ce


def _model_parameters(bm: BoundModel, value: Any) -> Any:
    """The model's parameter vector with the study's symbolic variables substituted (CasADi).

    The layout is the model's own (:meth:`BackboneModel.parameter_names`): entries named by a design
    key take ``value(key)`` (symbolic when the key is a study variable), the tendon angles come from
    the base design (they are not study variables).
    """
    keys = set(design_keys())
    return ca.vertcat(*[value(name) if name in keys else float(x) for name, x in zip(bm.parameter_names, bm.params, strict=True)])


def _add_statics(opti: Any, study: Any, value: Any, geom: Any, theta: Any, phis: list[float]) -> None:
    """Per border direction and load case: tensions within limits and deflections in equilibrium."""
    base: Design = study.base
    n = base.n_tendons
    bm = bind_model(base)
    lay = bm.layout
    params = _model_parameters(bm, value)
    statics = casadi_statics(bm.model)
    f_min, f_max = value("tension_min_N"), value("tension_max_N")
    scale = ca.DM(bm.stiffness_scale)
    # each passive coordinate (dl, dphi, shape) scaled by its stiffness relative to bending to order 1
    rest_scale = ca.sqrt(ca.DM(bm.stiffness_scale[lay.passive] / bm.stiffness_scale[lay.bending][0]))
    passive = bm.nq - lay.passive.start
    for lc in study.load_cases:
        load = Load.from_design(base, lc.payload_kg, tuple(lc.base_roll_pitch_rad), lc.wrench).vector()
        for phi in phis:
            f = _TENSION_SCALE_N * opti.variable(n)
            rest = opti.variable(passive) / rest_scale
            b = bm.symbolic_coordinates(ca.vertcat(theta * math.cos(phi), theta * math.sin(phi)), rest)
            residual = statics(b, params, f, load)[0]
            opti.subject_to(residual / scale == 0)
            opti.subject_to(opti.bounded(f_min, f, f_max))
            opti.set_initial(f, 0.5 * (base.tension_min_N + base.tension_max_N))


def optimise_from(study: Any, start: Mapping[str, float]) -> tuple[dict[str, float], float, str]:
    """Solve the study's NLP from ``start``; returns the optimum's variable values, objective and a status note.

    Parameters
    ----------
    study : Study
    start : dict
        Variable values to start from (design keys, their units).

    Returns
    -------
    values : dict
        Design key -> value at the solution (the start if the solver failed).
    objective : float
        The NLP's bending angle theta at the solution [rad] (border discretised with
        ``gradient.directions`` directions; NaN if the solver failed).
    message : str
        Empty on success, else the solver's return status.
    """
    base: Design = study.base
    variables = study.variables
    opti = ca.Opti()
    s = opti.variable(len(variables))  # unit-scaled design variables
    theta = opti.variable()
    sym: dict[str, Any] = {}
    for j, v in enumerate(variables):
        sym[v.field] = v.lower + s[j] * (v.upper - v.lower)

    def value(name: str) -> Any:
        return sym.get(name, getattr(base, name))

    ell = value("backbone_length_m")
    r = value("tendon_radius_m")
    lmin = value("tendon_length_min_m")
    lmax = value("tendon_length_max_m")
    bmax = value("bending_angle_max_deg") * (math.pi / 180.0)
    n = base.n_tendons
    geom = ca.vertcat(ell, r, *[float(a) for a in base.tendon_angles_rad])
    servo_constrained = any(c.metric is Metric.SERVO_RANGE_EXCESS for c in study.constraints)
    c0, cl, ce = _servo_affine(base) if servo_constrained else (None, None, None)
    lo_servo, hi_servo = servo_angle_limits_rad(base)
    bm = bind_model(base)
    lay = bm.layout
    fk = bm.functions.fk  # parameters are an input, so geometry can be symbolic
    params = _model_parameters(bm, value)
    k_dirs = study.gradient.directions
    phis = [2.0 * math.pi * k / k_dirs for k in range(k_dirs)]
    if study.objectives[0].metric is Metric.WRENCH_THETA_ALL_DIRECTIONS:
        _add_statics(opti, study, value, geom, theta, phis)
    for phi in phis:
        b = bm.symbolic_coordinates(ca.vertcat(theta * math.cos(phi), theta * math.sin(phi)), ca.DM.zeros(bm.nq - lay.passive.start))
        lengths = fk(b, params)[2]
        opti.subject_to((lengths - lmin) / _LENGTH_SCALE_M >= 0)
        opti.subject_to((lmax - lengths) / _LENGTH_SCALE_M >= 0)
        if servo_constrained:
            for i in range(n):
                angle = c0[i] + cl[i] * lengths[i] + ce[i] * ell
                opti.subject_to(opti.bounded(lo_servo, angle, hi_servo))
    opti.subject_to(opti.bounded(0.0, s, 1.0))
    opti.subject_to(theta >= 0.0)
    opti.subject_to(theta <= bmax)
    # The validator's conditions, so the optimum is a valid design.
    for cond in ((lmax - lmin) >= _MIN_GAP_M, (ell - bmax * r) / _LENGTH_SCALE_M >= 0):
        if not isinstance(cond, (bool, np.bool_)):  # constant when no variable enters it (base is valid)
            opti.subject_to(cond)
    opti.minimize(-theta)
    for j, v in enumerate(variables):
        opti.set_initial(s[j], (start[v.field] - v.lower) / (v.upper - v.lower))
    opti.set_initial(theta, 0.0)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": study.gradient.max_iter, "sb": "yes"})
    try:
        sol = opti.solve()
        sv = np.atleast_1d(np.asarray(sol.value(s), dtype=float))
        objective = float(sol.value(theta))
        status = sol.stats().get("return_status", "")
    except RuntimeError:
        sv = np.atleast_1d(np.asarray(opti.debug.value(s), dtype=float))
        objective = math.nan
        status = opti.stats().get("return_status", "solver failed")
    values = {v.field: float(v.lower + min(max(sv[j], 0.0), 1.0) * (v.upper - v.lower)) for j, v in enumerate(variables)}
    message = "" if status in _ACCEPTED else f"gradient solver: {status}"
    return values, objective, message
