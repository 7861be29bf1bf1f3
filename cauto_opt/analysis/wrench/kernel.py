"""The exact analysis's per-problem loops compiled: fixed point, vertex predictor, verdict, closure.

The exact verdict holds every vertex of the required wrench set at its own equilibrium, so a map
of k poses and v vertices solves k v small nonlinear problems (passive equilibrium -> linearised
structure -> optimal tensions, repeated until the tensions settle) and k v tension margins. The
numpy path of :mod:`.feasibility` runs them as whole-array operations; here the same algorithm
runs one problem at a time in C (``fixed_point.c``), after the CasADi-generated code of the model's
residual, Jacobian and structure functions, compiled once through the project's one
compile-and-cache helper (:func:`~cauto_opt.model.compile_cache.compile_functions`).

One algorithm, two evaluations: the C code follows the numpy functions step for step (same
iterations, same tolerances, taken from the Python constants when the source is generated) and
covers their common path. Where the numpy path would branch into a rarer one -- a tendon-length
row binds the optimal tensions, the load cannot be held, or the margin needs the enumeration LP --
the problem is *flagged* and the caller runs the numpy path on it. Agreement with the numpy path is
tested on seeded poses (``tests/test_wrench_kernel.py``); the answers are not an approximation.

Every model whose first two coordinates are the bending vector is compiled, with any number of
passive coordinates (two for the constant-curvature model, 4 N - 2 for the vertebra chain);
machines without a C compiler use the numpy path. A model's generated functions above
:data:`~cauto_opt.model.compile_cache.LARGE_FUNCTION_INSTRUCTIONS` compile at -O1. The rows of a batch are split over threads
(the C loop runs without the GIL): ``CAUTO_OPT_THREADS`` sets their number (default: the CPUs this
process may use, at most :data:`MAX_THREADS`).
"""

from __future__ import annotations

import ctypes
import functools
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cauto_opt.analysis.wrench import certificate, exact_lp, structure
from cauto_opt.errors import CompileError
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.compile_cache import (  # noqa: F401 (the thread settings live there)
    MAX_THREADS,
    THREADS_ENV,
    CompiledLibrary,
    batch_opt_level,
    compile_functions,
    thread_count,
)
from cauto_opt.model.statics import CHAIN_OPT_LEVEL, LOAD_SIZE, _has_chain_structure, casadi_statics, chain_functions

__all__ = ["FLAG_CLOSURE", "FLAG_CONVERGED", "FLAG_FALLBACK", "FLAG_NEEDS_LP", "FLAG_NOT_HELD", "SOURCES", "Kernel", "kernel_for", "thread_count"]

_LOG = logging.getLogger(__name__)
_SOURCE = Path(__file__).with_name("fixed_point.c")

FLAG_FALLBACK = 1
FLAG_NEEDS_LP = 2
FLAG_CONVERGED = 4
FLAG_CLOSURE = 8
FLAG_NOT_HELD = 16

#: Tension sources of the nominal loop, by code (fixed_point.c: SRC_*).
SOURCES = ("closed_form", "exact_qp", "none")

#: Rows per thread below which a batch runs on the calling thread only.
MIN_ROWS_PER_THREAD = 256

_NOMINAL_OUT = ("q", "a", "m0", "b", "afull", "flin", "l0", "sf", "sw", "kq", "dqdf", "dqdw", "used", "mu", "rows", "low", "high",
                "reported")
_VERTEX_OUT = ("a", "m0", "rows", "low", "high", "rho", "t", "fpred", "qpred", "mupred")


def _ptr(a: np.ndarray) -> ctypes.c_void_p:
    """The address of a C-contiguous array's data (``ndarray.ctypes.data_as`` costs ~10 us a call)."""
    return ctypes.c_void_p(a.ctypes.data)


def _defines(model: BackboneModel, names: tuple[str, str, str], work: tuple[int, int, int, int]) -> str:
    """The macros of ``fixed_point.c``: sizes, function names and the numpy path's tolerances."""
    from cauto_opt.model import tolerances  # the tolerances' one source, shared with the numpy path

    values = {
        "NQ": model.nq,
        "NT": model.n_tendons,
        "NP": model.nq - model.layout.passive.start,
        "B0": model.layout.bending.start,
        "P0": model.layout.passive.start,
        "LOAD_SIZE": LOAD_SIZE,
        "SZ_ARG": work[0],
        "SZ_RES": work[1],
        "SZ_IW": work[2],
        "SZ_W": work[3],
        "FN_RES": names[0],
        "FN_RJ": names[1],
        "FN_ST": names[2],
        "NEWTON_MAX_ITER": structure._NEWTON_MAX_ITER,
        "NEWTON_TOL": repr(structure._NEWTON_TOL),
        "CHORD_MAX_ITER": structure._CHORD_MAX_ITER,
        "FIXED_POINT_MAX_ITER": tolerances.FIXED_POINT_MAX_ITER,
        "FIXED_POINT_TOL_N": repr(tolerances.FIXED_POINT_TOL_N),
        "LENGTH_TOL_M": repr(tolerances.LENGTH_TOL_M),
        "QP_BOUND_RELAX_N": repr(tolerances.QP_BOUND_RELAX_N),
        "EXACT_QP_FIXED_POINT_TOL_N": repr(tolerances.EXACT_QP_FIXED_POINT_TOL_N),
        "SOURCE_SWITCH_FIXED_POINT_TOL_N": repr(tolerances.SOURCE_SWITCH_FIXED_POINT_TOL_N),
        "NOT_HOLDABLE_ITER": tolerances.NOT_HOLDABLE_ITER,
        "DET_RTOL": repr(exact_lp.DET_RTOL),
        "WEIGHT_TOL": repr(exact_lp.WEIGHT_TOL),
        "QP_FEAS_TOL": repr(exact_lp.QP_FEAS_TOL),
        "GENERATOR_EPS": repr(structure.GENERATOR_EPS),
        "SPAN_GAP_TOL_RAD": repr(structure.SPAN_GAP_TOL_RAD),
        "RANK_RTOL": repr(certificate.RANK_RTOL),
        "TIE_RTOL": repr(certificate.TIE_RTOL),
        "PARALLEL_RTOL": repr(certificate.PARALLEL_RTOL),
        "SSN_MAX_ITER": certificate.SSN_MAX_ITER,
        "SSN_MAX_HALVINGS": certificate.SSN_MAX_HALVINGS,
        "SSN_ARMIJO": repr(certificate.SSN_ARMIJO),
        "SSN_REL_TOL": repr(certificate.SSN_REL_TOL),
        "SSN_RESIDUAL_DECREASE": repr(certificate.SSN_RESIDUAL_DECREASE),
        "SSN_WEAK_RTOL": repr(certificate.SSN_WEAK_RTOL),
        "SSN_REGULARISATION": repr(certificate.SSN_REGULARISATION),
    }
    return "".join(f"#define {k} {v}\n" for k, v in values.items())


@dataclass(frozen=True)
class Kernel:
    """The compiled loops of one backbone model (build with :func:`kernel_for`)."""

    model: BackboneModel
    library: CompiledLibrary
    nominal_fn: object
    vertex_fn: object
    verdict_fn: object

    # ------------------------------------------------------------------------------------------
    def _run(self, k: int, call) -> None:
        """``call(i0, i1)`` over [0, k), split over threads."""
        n = min(thread_count(), max(1, k // MIN_ROWS_PER_THREAD))
        if n <= 1:
            call(0, k)
            return
        edges = np.linspace(0, k, n + 1).astype(int)
        with ThreadPoolExecutor(max_workers=n) as pool:
            list(pool.map(lambda j: call(int(edges[j]), int(edges[j + 1])), range(n)))

    @staticmethod
    def _c(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    def nominal(self, bending: np.ndarray, q_passive: np.ndarray, load_vectors: np.ndarray, f_start: np.ndarray,
                mu_start: np.ndarray, guess: np.ndarray, params: np.ndarray, lim: np.ndarray, scale: np.ndarray
                ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:  # fmt: skip
        """Fixed points of k problems. ``load_vectors`` (13,) shared or (k, 13); returns the outputs
        (name -> (k, ...) arrays, ``_NOMINAL_OUT``), the flags (k,; with ``FLAG_CLOSURE`` the wrench
        closure at the equilibrium) and the tension sources (k,)
        (``SOURCES``; meaningless where flagged)."""
        model = self.model
        k, nq, n = bending.shape[0], model.nq, model.n_tendons
        p = nq - model.layout.passive.start
        shapes = {"q": (nq,), "a": (2, n), "m0": (2,), "b": (2, 6), "afull": (nq, n), "flin": (n,), "l0": (n,), "sf": (n, n),
                  "sw": (n, 6), "kq": (p, p), "dqdf": (p, n), "dqdw": (p, 6), "used": (n,), "mu": (2,), "rows": (n, n),
                  "low": (n,), "high": (n,), "reported": (n,)}  # fmt: skip
        outs = {name: np.full((k,) + shapes[name], np.nan) for name in _NOMINAL_OUT}
        flags = np.zeros(k, dtype=np.intc)
        source = np.zeros(k, dtype=np.intc)
        lv = self._c(load_vectors)
        stride = LOAD_SIZE if lv.ndim == 2 else 0
        ins = [self._c(x) for x in (bending, q_passive)] + [lv] + [self._c(x) for x in (f_start, mu_start, guess, params, lim, scale)]
        ptrs = (ctypes.c_void_p * len(_NOMINAL_OUT))(*(outs[name].ctypes.data for name in _NOMINAL_OUT))
        fp = [_ptr(x) for x in ins]

        def call(i0: int, i1: int) -> None:
            self.nominal_fn(ctypes.c_long(i0), ctypes.c_long(i1), fp[0], fp[1], fp[2], ctypes.c_long(stride), *fp[3:], ptrs,
                            _ptr(flags), _ptr(source))  # fmt: skip

        self._run(k, call)
        return outs, flags, source

    def verdict(self, a: np.ndarray, m0: np.ndarray, rows: np.ndarray, low: np.ndarray, high: np.ndarray, lim: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Verdicts of k single required bending forces: rho, t (k,), tension and limiting facet
        codes (k, n), flags (k,) (``FLAG_NEEDS_LP``: the numpy margin must decide) and the binding
        rows (k, 4n) (``exact_lp.constraint_names`` order)."""
        k, n = a.shape[0], self.model.n_tendons
        ins = [self._c(x) for x in (a, m0, rows, low, high, lim)]
        rho, t = np.empty(k), np.empty(k)
        tf, lf = np.zeros((k, n), dtype=np.intc), np.zeros((k, n), dtype=np.intc)
        flags = np.zeros(k, dtype=np.intc)
        binding = np.zeros((k, 4 * n), dtype=np.intc)
        args = [_ptr(x) for x in ins] + [_ptr(x) for x in (rho, t)]
        iargs = [_ptr(x) for x in (tf, lf, flags, binding)]

        def call(i0: int, i1: int) -> None:
            self.verdict_fn(ctypes.c_long(i0), ctypes.c_long(i1), *args, *iargs)

        self._run(k, call)
        return rho, t, tf.astype(int), lf.astype(int), flags, binding.astype(bool)

    def vertices(self, dev_w: np.ndarray, load_vectors: np.ndarray, nominal: dict[str, np.ndarray], params: np.ndarray,
                 lim: np.ndarray, scale: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Every vertex at its own equilibrium and its verdict; rows ``pose * v + vertex``.

        ``nominal``: the per-pose arrays of :meth:`nominal` (``a, m0, b, q, flin, used, mu, kq,
        dqdf, dqdw``). Returns the outputs (``_VERTEX_OUT``), flags, tension and limiting facet codes
        and the binding rows (k v, 4n).
        """
        model = self.model
        k, v = nominal["a"].shape[0], dev_w.shape[0]
        n, p = model.n_tendons, model.nq - model.layout.passive.start
        kv = k * v
        shapes = {"a": (2, n), "m0": (2,), "rows": (n, n), "low": (n,), "high": (n,), "rho": (), "t": (), "fpred": (n,), "qpred": (p,),
                  "mupred": (2,)}  # fmt: skip
        outs = {name: np.full((kv,) + shapes[name], np.nan) for name in _VERTEX_OUT}
        flags = np.zeros(kv, dtype=np.intc)
        tf, lf = np.zeros((kv, n), dtype=np.intc), np.zeros((kv, n), dtype=np.intc)
        binding = np.zeros((kv, 4 * n), dtype=np.intc)
        nom = [self._c(nominal[name]) for name in ("a", "m0", "b", "q", "flin", "used", "mu", "kq", "dqdf", "dqdw")]
        ins = [self._c(dev_w), self._c(load_vectors)] + nom + [self._c(x) for x in (params, lim, scale)]
        fp = [_ptr(x) for x in ins]
        ptrs = (ctypes.c_void_p * len(_VERTEX_OUT))(*(outs[name].ctypes.data for name in _VERTEX_OUT))
        iargs = [_ptr(x) for x in (flags, tf, lf, binding)]

        def call(i0: int, i1: int) -> None:
            self.vertex_fn(ctypes.c_long(i0), ctypes.c_long(i1), ctypes.c_long(v), *fp, ptrs, *iargs)

        self._run(kv, call)
        return outs, flags, tf.astype(int), lf.astype(int), binding.astype(bool)


    # ------------------------------------------------------------------------------------------
    def margin_lp(self, a: np.ndarray, m: np.ndarray, rows: np.ndarray, low: np.ndarray, high: np.ndarray, upper: np.ndarray,
                  lim: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The C enumeration LP alone (:func:`~.exact_lp.margin_lp`'s contract; four tendons only)."""
        k, n = a.shape[0], self.model.n_tendons
        t, binding = np.empty(k), np.zeros((k, 4 * n), dtype=np.intc)
        ins = [self._c(x) for x in (a, m, rows, low, high, upper, lim)]
        self.library.symbol("wfp_margin_lp")(ctypes.c_long(k), *(_ptr(x) for x in ins), _ptr(t), _ptr(binding))
        return t, binding.astype(bool)

    def passive_solve(self, kq: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``kq^-1 r`` of k problems (kq (k, p, p), r (k, p)) by the loop's two passive solves: the
        one-off elimination and the factors reused over right-hand sides (tests only)."""
        k, p = r.shape
        direct, factored = np.full((k, p), np.nan), np.full((k, p), np.nan)
        ins = [self._c(kq), self._c(r)]
        self.library.symbol("wfp_passive_solve")(ctypes.c_long(k), *(_ptr(x) for x in ins), _ptr(direct), _ptr(factored))
        return direct, factored

    def min_norm_qp(self, a: np.ndarray, m: np.ndarray, ref: float, lo: float, hi: float, rows: np.ndarray, low: np.ndarray,
                    high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The C enumeration QP alone (:func:`~.exact_lp.min_norm_qp`'s contract; four tendons only)."""
        k, n = a.shape[0], self.model.n_tendons
        f, found = np.full((k, n), np.nan), np.zeros(k, dtype=np.intc)
        ins = [self._c(x) for x in (a, m, rows, low, high)]
        self.library.symbol("wfp_min_norm_qp")(ctypes.c_long(k), _ptr(ins[0]), _ptr(ins[1]), ctypes.c_double(ref), ctypes.c_double(lo),
                                               ctypes.c_double(hi), *(_ptr(x) for x in ins[2:]), _ptr(f), _ptr(found))  # fmt: skip
        return f, found.astype(bool)


def _packed_mx(function, model: BackboneModel, name: str):
    """An MX ``function(q, params, tensions, load)`` as ``f(x = [q, tensions, load], params)`` with
    dense vector outputs (structure._packed for functions that call other functions)."""
    import casadi as ca

    x = ca.MX.sym("x", model.nq + model.n_tendons + LOAD_SIZE)
    p = ca.MX.sym("params", model.n_params)
    q, f, w = x[: model.nq], x[model.nq : model.nq + model.n_tendons], x[model.nq + model.n_tendons :]
    outs = function.call([q, p, f, w])
    return ca.Function(f"{name}_{model.key}", [x, p], [ca.densify(ca.vec(o)) for o in outs])


@functools.lru_cache(maxsize=16)
def kernel_for(model: BackboneModel) -> Kernel | None:
    """The compiled loops of ``model``, or None (no passive coordinate, the bending vector not first, or no working compiler)."""
    if model.nq - model.layout.passive.start < 1 or model.layout.bending.start != 0 or model.layout.bending.stop != 2:
        return None
    import casadi as ca

    if _has_chain_structure(model):  # the chain's functions call its one-joint function: small C code
        chain = chain_functions(model)
        packed = [_packed_mx(fn, model, nm) for fn, nm in ((chain["residual"], "wfp_res"), (chain["statics"], "wfp_rj"),
                                                          (chain["structure"], "wfp_st"))]  # fmt: skip
        level = CHAIN_OPT_LEVEL
    else:
        statics = casadi_statics(model)
        args = statics.sx_in()
        names = ["q", "params", "tensions", "load"]
        res = ca.Function("wfp_residual", args, statics.call(args)[:1], names, ["residual"])
        rj = ca.Function("wfp_statics", args, statics.call(args)[:2], names, ["residual", "jacobian"])
        packed = [structure._packed(fn, model, nm) for fn, nm in ((res, "wfp_res"), (rj, "wfp_rj"), (structure.structure_function(model), "wfp_st"))]
        level = min(batch_opt_level(f) for f in packed)  # -O1 when one function is very large
    work = tuple(max(getattr(f, attr)() for f in packed) for attr in ("sz_arg", "sz_res", "sz_iw", "sz_w"))
    fn_names = tuple(f.name() for f in packed)
    extra = "\n" + _defines(model, fn_names, work) + _SOURCE.read_text(encoding="utf-8")
    try:
        lib = compile_functions(packed, extra, name=f"wfp_{model.key}", opt_level=level)
    except CompileError as exc:  # logged; the numpy path is the fallback
        _LOG.info("compiled wrench fixed point unavailable: %s", exc)
        return None
    nominal_fn, vertex_fn, verdict_fn = (lib.symbol(s) for s in ("wfp_nominal", "wfp_vertex", "wfp_verdict"))
    for f in (nominal_fn, vertex_fn, verdict_fn):
        f.restype = ctypes.c_int
    return Kernel(model, lib, nominal_fn, vertex_fn, verdict_fn)
