"""How the inverse statics NLP is solved (rockit-style "method"): solver choice, options, caching.

:attr:`Method.SQP` and :attr:`Method.COMPILED` run the same algorithm (CasADi ``sqpmethod`` with the
exact Hessian and the active-set QP solver ``qrqp``), once inside CasADi's virtual machine and once
as generated C code compiled with the system C compiler (see :mod:`cauto_opt.analysis.ik.codegen`).
For a model with shape coordinates (the vertebra chain) the SQP's C code is too large to compile
(its Hessian of the Lagrangian holds third derivatives of the chain's energy): there
:attr:`Method.COMPILED` solves bending targets by Newton's method on the KKT conditions with
compiled statics (:mod:`cauto_opt.analysis.ik.structured`), the in-process SQP as its fallback.
:attr:`Method.IPOPT` is the interior-point reference. Every solver is built once per (target kind,
objective, tendon count) and cached; designs, loads and targets are parameters.

For the constant-curvature model with the objective min sum F^2 or a pretension,
:attr:`Method.COMPILED` first runs Newton's method on the KKT conditions in C
(:mod:`cauto_opt.analysis.ik.kkt_c`) and the generated SQP only when that declines.

The default method (:func:`default_method`, used when no method is given) is
:attr:`Method.COMPILED` wherever a C compiler exists and the model has no shape coordinates (the
constant-curvature model: its C code compiles in seconds, once, then it is cached on disk), else
:attr:`Method.SQP` (no compiler; or the vertebra chain, whose compiled statics take minutes to
build the first time; ask for ``Method.COMPILED`` explicitly there). A default that cannot be
compiled (a broken compiler) falls back to the SQP with a warning; an explicit
``Method.COMPILED`` raises instead.

The solve function wraps the NLP solver and appends the KKT measures computed at its output
(stationarity of the Lagrangian and the largest bound violation) so that success is judged in the
same way for every method, including the generated C code.
"""

from __future__ import annotations

import enum
import functools
from typing import Any

import casadi as ca

from cauto_opt.analysis.ik.problem import NlpLayout, Objective, TargetKind, ik_nlp, layout
from cauto_opt.model.backbone import BackboneModel

__all__ = [
    "IPOPT_OPTIONS",
    "Method",
    "SQP_OPTIONS",
    "default_method",
    "function_name",
    "kkt_function",
    "nlp_solver",
    "solve_function",
]


class Method(enum.Enum):
    """Numerical method for the inverse statics NLP."""

    #: CasADi sqpmethod + qrqp (exact Hessian), in CasADi's virtual machine.
    SQP = "sqp"
    #: The same SQP as generated C code, compiled once with the system C compiler, called via ctypes
    #: (models with shape coordinates: Newton on the KKT conditions with compiled statics).
    COMPILED = "compiled"
    #: IPOPT interior point (reference).
    IPOPT = "ipopt"


#: Primal and dual tolerances of the SQP (constraints are scaled to units of b: rad, m).
SQP_TOL_PRIMAL = 1e-12
SQP_TOL_DUAL = 1e-10
SQP_MAX_ITER = 50
SQP_MIN_STEP = 1e-20
IPOPT_TOL = 1e-12

SQP_OPTIONS: dict[str, Any] = {
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "print_time": False,
    "tol_pr": SQP_TOL_PRIMAL,
    "tol_du": SQP_TOL_DUAL,
    "max_iter": SQP_MAX_ITER,
    # Full Newton steps: the problem is nearly linear in (F, dl, dphi) and starts near the solution;
    # a line search only shortens the dual update and stops the SQP before the multipliers converge.
    # A diverging solve is caught by the KKT check and handed to the reference method.
    "max_iter_ls": 0,
    "min_step_size": SQP_MIN_STEP,
    "error_on_fail": False,
}

IPOPT_OPTIONS: dict[str, Any] = {
    "print_time": False,
    "error_on_fail": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": IPOPT_TOL,
    "ipopt.bound_relax_factor": 0.0,
    "ipopt.max_iter": 500,
}


def default_method(model: BackboneModel) -> Method:
    """The method used when none is given: :attr:`Method.COMPILED` where a C compiler exists and the
    model has no shape coordinates, else :attr:`Method.SQP` (see the module docstring)."""
    from cauto_opt.model.compile_cache import find_compiler

    has_shape = model.nq > model.layout.shape.start
    return Method.COMPILED if find_compiler() is not None and not has_shape else Method.SQP


@functools.lru_cache(maxsize=64)
def nlp_solver(kind: TargetKind, objective: Objective, model: BackboneModel, method: Method) -> ca.Function:
    """The CasADi ``nlpsol`` of the IK NLP (built once per arguments)."""
    nlp, _ = ik_nlp(kind, objective, model)
    problem = {k: nlp[k] for k in ("x", "p", "f", "g")}
    if method is Method.IPOPT:
        return ca.nlpsol("ik_ipopt", "ipopt", problem, IPOPT_OPTIONS)
    return ca.nlpsol("ik_sqp", "sqpmethod", problem, SQP_OPTIONS)


@functools.lru_cache(maxsize=64)
def kkt_function(kind: TargetKind, objective: Objective, model: BackboneModel) -> ca.Function:
    """``(x, p, lam_g, lam_x) -> (stationarity (nx,), g (ng,))``: gradient of the Lagrangian and constraints."""
    nlp, _ = ik_nlp(kind, objective, model)
    x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lam_g = ca.SX.sym("lam_g", g.numel())
    lam_x = ca.SX.sym("lam_x", x.numel())
    grad = ca.gradient(f, x) + ca.jtimes(g, x, lam_g, True) + lam_x
    return ca.Function("ik_kkt", [x, p, lam_g, lam_x], [grad, g], ["x", "p", "lam_g", "lam_x"], ["grad", "g"])


@functools.lru_cache(maxsize=64)
def solve_function(kind: TargetKind, objective: Objective, model: BackboneModel, method: Method = Method.SQP) -> ca.Function:
    """The NLP solver with KKT measures appended (MX function; code-generatable for SQP).

    Signature ``(x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0) -> (x, g, lam_x, lam_g, stationarity,
    violation)`` where ``stationarity`` is the infinity norm of the Lagrangian gradient and
    ``violation`` the largest violation of a bound on x or g.
    """
    lay = layout(kind, objective, model)
    solver = nlp_solver(kind, objective, model, Method.IPOPT if method is Method.IPOPT else Method.SQP)
    kkt = kkt_function(kind, objective, model)
    ins = [ca.MX.sym(name, size) for name, size in _input_sizes(lay)]
    x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0 = ins
    sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_x0=lam_x0, lam_g0=lam_g0)
    x, lam_x, lam_g = sol["x"], sol["lam_x"], sol["lam_g"]
    grad, g = kkt(x, p, lam_g, lam_x)
    stationarity = ca.norm_inf(grad)
    violation = ca.fmax(
        ca.fmax(ca.mmax(ca.fmax(lbx - x, x - ubx)), ca.mmax(ca.fmax(lbg - g, g - ubg))),
        0.0,
    )
    names_in = [name for name, _ in _input_sizes(lay)]
    return ca.Function(
        function_name(kind, objective, model),
        ins,
        [x, g, lam_x, lam_g, stationarity, violation],
        names_in,
        ["x", "g", "lam_x", "lam_g", "stationarity", "violation"],
    )


def function_name(kind: TargetKind, objective: Objective, model: BackboneModel) -> str:
    """Name (and C symbol) of the solve function."""
    return f"cauto_ik_{kind.value}_{objective.value}_{model.key}"


def _input_sizes(lay: NlpLayout) -> list[tuple[str, int]]:
    return [
        ("x0", lay.nx),
        ("p", lay.np),
        ("lbx", lay.nx),
        ("ubx", lay.nx),
        ("lbg", lay.ng),
        ("ubg", lay.ng),
        ("lam_x0", lay.nx),
        ("lam_g0", lay.ng),
    ]
