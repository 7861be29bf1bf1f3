"""C code generation of the IK solver, a small C driver, compilation and a ctypes binding.

:func:`generate_c_code` writes the CasADi-generated C source of the whole solve function of
:func:`cauto_opt.analysis.ik.method.solve_function` (SQP with qrqp, model, derivatives, KKT
measures), plus a batch loop. Where :func:`cauto_opt.analysis.ik.kkt_c.supports` the problem (the
constant-curvature model, objective min sum F^2 or a pretension) the same source also holds
``<name>_fast``: Newton on the KKT conditions with the active set of the tension bounds, in C, the
generated SQP its fallback inside the same call (:mod:`cauto_opt.analysis.ik.kkt_c`); the compiled
solver, the batch loop and the driver call it. :func:`driver_source` is a stand-alone ``main`` for the servo
controller: it reads the solver inputs from stdin and prints the outputs. :class:`CompiledIK`
compiles the code once into a shared library (through :mod:`cauto_opt.model.compile_cache`, the one
compile-and-cache helper: cached on disk by content hash, same compiler, flags and failure
behaviour as the compiled FK) and calls it through ctypes, which removes CasADi's per-call overhead.
When the library cannot be built, :class:`cauto_opt.errors.CompileError` is raised:
``Method.COMPILED`` is an explicit request, so it has no silent fallback.

Input order of the generated function: ``x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0``; outputs:
``x, g, lam_x, lam_g, stationarity, violation`` (see ``solve_function``).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np

from cauto_opt.analysis.ik import kkt_c
from cauto_opt.analysis.ik.method import Method, function_name, solve_function
from cauto_opt.analysis.ik.problem import NlpLayout, Objective, TargetKind, layout
from cauto_opt.errors import CompileError
from cauto_opt.model.backbone import BackboneModel
from cauto_opt.model.compile_cache import CACHE_ENV, CompiledLibrary, compile_functions, find_compiler, write_c_code
from cauto_opt.model.tolerances import STATIONARITY_TOL, VIOLATION_TOL

__all__ = ["CACHE_ENV", "CompiledIK", "c_compiler", "compile_shared", "driver_source", "generate_c_code"]

_N_IN = 8
_N_OUT = 6

#: Path of the system C compiler (``$CC``, ``cc`` or ``gcc``), or None: the one finder of
#: :mod:`cauto_opt.model.compile_cache`.
c_compiler = find_compiler

_BATCH_TEMPLATE = """
/* Batch loop: item k reads input i at arg0[i] + k * sin[i] (stride 0 = shared) and writes
   output j at res0[j] + k * sout[j]. Returns the OR of the per-item return flags.
   Appended to the generated source, so it needs no header. */
CASADI_SYMBOL_EXPORT int {name}_batch(casadi_int m, const casadi_real** arg0, const casadi_int* sin,
    casadi_real** res0, const casadi_int* sout, const casadi_real** arg, casadi_real** res,
    casadi_int* iw, casadi_real* w, int mem) {{
  casadi_int k, i;
  int flag = 0;
  for (k = 0; k < m; ++k) {{
    for (i = 0; i < {n_in}; ++i) arg[i] = arg0[i] ? arg0[i] + k * sin[i] : 0;
    for (i = 0; i < {n_out}; ++i) res[i] = res0[i] ? res0[i] + k * sout[i] : 0;
    flag |= {call}(arg, res, iw, w, mem);
  }}
  return flag;
}}
"""

_DRIVER_TEMPLATE = """/* Stand-alone driver of the generated IK solver {name}.
   Reads, from stdin, whitespace-separated numbers: x0 ({nx}), p ({np}), lbx ({nx}), ubx ({nx}),
   lbg ({ng}), ubg ({ng}), lam_x0 ({nx}), lam_g0 ({ng}) ("inf" and "-inf" accepted), solves, and
   prints the outputs x, g, lam_x, lam_g, stationarity, violation, one per line, as %.17g. */
#include <stdio.h>
#include <stdlib.h>
#include "{name}.h"
{prototype}
static const int SIZES_IN[{n_in}] = {{{nx}, {np}, {nx}, {nx}, {ng}, {ng}, {nx}, {ng}}};
static const int SIZES_OUT[{n_out}] = {{{nx}, {ng}, {nx}, {ng}, 1, 1}};

int main(void) {{
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  int i, j, flag, mem;
  char token[64];
  double *in[{n_in}], *out[{n_out}];
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
  if ({name}_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 3;
  arg = (const casadi_real**)calloc(sz_arg > {n_in} ? sz_arg : {n_in}, sizeof(*arg));
  res = (casadi_real**)calloc(sz_res > {n_out} ? sz_res : {n_out}, sizeof(*res));
  iw = (casadi_int*)calloc(sz_iw + 1, sizeof(*iw));
  w = (casadi_real*)calloc(sz_w + 1, sizeof(*w));
  for (i = 0; i < {n_in}; ++i) {{
    in[i] = (double*)calloc(SIZES_IN[i], sizeof(double));
    for (j = 0; j < SIZES_IN[i]; ++j) {{
      if (scanf("%63s", token) != 1) {{ fprintf(stderr, "input %d: expected %d numbers\\n", i, SIZES_IN[i]); return 2; }}
      in[i][j] = strtod(token, NULL);
    }}
    arg[i] = in[i];
  }}
  for (i = 0; i < {n_out}; ++i) {{ out[i] = (double*)calloc(SIZES_OUT[i], sizeof(double)); res[i] = out[i]; }}
  {name}_incref();
  mem = {name}_checkout();
  flag = {call}(arg, res, iw, w, mem);
  {name}_release(mem);
  {name}_decref();
  for (i = 0; i < {n_out}; ++i) {{
    for (j = 0; j < SIZES_OUT[i]; ++j) printf(j ? " %.17g" : "%.17g", out[i][j]);
    printf("\\n");
  }}
  return {failed} ? 1 : 0;
}}
"""


def _newton(kind: TargetKind, objective: Objective, model: BackboneModel) -> bool:
    return kkt_c.supports(kind, objective, model)


def _sources(kind: TargetKind, objective: Objective, model: BackboneModel) -> tuple[list[ca.Function], str, str]:
    """The CasADi functions, the appended C code and the C symbol that solves (``_fast`` or the SQP)."""
    name = function_name(kind, objective, model)
    functions = [solve_function(kind, objective, model, Method.SQP)]
    extra = ""
    call = name
    if _newton(kind, objective, model):
        functions += [kkt_c.parts_function(kind, objective, model), kkt_c.hessian_function(kind, objective, model)]
        extra = kkt_c.driver_code(kind, objective, model, STATIONARITY_TOL, VIOLATION_TOL)
        call = f"{name}_fast"
    return functions, extra + _BATCH_TEMPLATE.format(name=name, call=call, n_in=_N_IN, n_out=_N_OUT), call


def generate_c_code(kind: TargetKind, objective: Objective, model: BackboneModel, directory: str | Path) -> tuple[Path, Path]:
    """Write ``<name>.c`` (solver, the Newton path where supported, batch loop) and ``<name>.h`` into ``directory``.

    Returns
    -------
    (source, header) : tuple of Path
    """
    name = function_name(kind, objective, model)
    functions, extra, _ = _sources(kind, objective, model)
    source = write_c_code(functions, name, directory, header=True)
    with source.open("a", encoding="utf-8") as fh:
        fh.write(extra)
    return source, source.with_suffix(".h")


def driver_source(kind: TargetKind, objective: Objective, model: BackboneModel) -> str:
    """C source of a stand-alone ``main`` that runs the generated solver once on stdin input."""
    lay = layout(kind, objective, model)
    name = function_name(kind, objective, model)
    _, _, call = _sources(kind, objective, model)
    prototype = (
        f"int {call}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);\n" if call != name else ""
    )
    return _DRIVER_TEMPLATE.format(
        name=name, call=call, prototype=prototype, failed="(flag & ~255)" if call != name else "flag", nx=lay.nx, np=lay.np, ng=lay.ng, n_in=_N_IN, n_out=_N_OUT
    )


def _library(kind: TargetKind, objective: Objective, model: BackboneModel) -> CompiledLibrary:
    """The compiled, cached and loaded solver library (raises :class:`CompileError`)."""
    name = function_name(kind, objective, model)
    functions, extra, _ = _sources(kind, objective, model)
    try:
        return compile_functions(functions, extra, name)
    except CompileError as exc:
        raise CompileError(f"Method.COMPILED: {exc.reason}; use Method.SQP instead", exc.command) from exc


def compile_shared(kind: TargetKind, objective: Objective, model: BackboneModel) -> Path:
    """Generate, compile (once; cached by content hash) and return the shared library path.

    Raises
    ------
    CompileError
        No C compiler, or the build failed (a :class:`cauto_opt.errors.CautoOptError`).
    """
    return _library(kind, objective, model).path


_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


class CompiledIK:
    """The generated IK solve function in a shared library, called through ctypes.

    Parameters
    ----------
    kind, objective, model
        As :func:`cauto_opt.analysis.ik.method.solve_function`.

    Attributes
    ----------
    newton : bool
        Whether the Newton path of :mod:`cauto_opt.analysis.ik.kkt_c` answers first.
    fallbacks : int
        Single solves (:meth:`solve_fixed_bounds`, calls) the Newton path handed to the SQP.
    last_reason : int
        Return value of the last single solve (0: Newton answered; see ``kkt_c.REASONS``).
    """

    def __init__(self, kind: TargetKind, objective: Objective, model: BackboneModel) -> None:
        self.layout: NlpLayout = layout(kind, objective, model)
        library = _library(kind, objective, model)
        self.path = library.path
        name = function_name(kind, objective, model)
        _, _, call = _sources(kind, objective, model)
        self.newton = call != name
        self.fallbacks = 0
        self.last_reason = 0
        self._lib = library.library
        self._fn = getattr(self._lib, call)
        self._batch = getattr(self._lib, f"{name}_batch")
        int_t = ctypes.c_longlong
        sizes = (int_t * 4)()
        getattr(self._lib, f"{name}_work")(*(ctypes.byref(sizes, 8 * i) for i in range(4)))
        sz_arg, sz_res, sz_iw, sz_w = (int(s) for s in sizes)
        self._arg = (_DOUBLE_P * max(sz_arg, _N_IN))()
        self._res = (_DOUBLE_P * max(sz_res, _N_OUT))()
        self._iw = np.zeros(sz_iw + 1, dtype=np.int64)
        self._w = np.zeros(sz_w + 1, dtype=np.float64)
        getattr(self._lib, f"{name}_incref")()
        self._mem = getattr(self._lib, f"{name}_checkout")()
        lay = self.layout
        self._in_sizes = (lay.nx, lay.np, lay.nx, lay.nx, lay.ng, lay.ng, lay.nx, lay.ng)
        self._out_sizes = (lay.nx, lay.ng, lay.nx, lay.ng, 1, 1)
        self._inputs = [np.zeros(s) for s in self._in_sizes]
        self._outputs = [np.zeros(s) for s in self._out_sizes]
        for i, a in enumerate(self._inputs):
            self._arg[i] = a.ctypes.data_as(_DOUBLE_P)
        for i, a in enumerate(self._outputs):
            self._res[i] = a.ctypes.data_as(_DOUBLE_P)
        self._iw_p = self._iw.ctypes.data_as(ctypes.POINTER(int_t))
        self._w_p = self._w.ctypes.data_as(_DOUBLE_P)
        self._mem_c = ctypes.c_int(self._mem)
        self._fn.restype = ctypes.c_int
        self._batch.restype = ctypes.c_int

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        """Solve once; inputs and outputs as :func:`solve_function` (copies of the outputs)."""
        for buf, value in zip(self._inputs, inputs, strict=True):
            buf[:] = value
        self._call()
        return [o.copy() for o in self._outputs]

    def _call(self) -> None:
        reason = self._fn(self._arg, self._res, self._iw_p, self._w_p, self._mem_c)
        if self.newton:
            self.last_reason = reason
            if reason:
                self.fallbacks += 1

    def set_bounds(self, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> None:
        """Store the bounds once for :meth:`solve_fixed_bounds`."""
        for i, v in zip((2, 3, 4, 5), (lbx, ubx, lbg, ubg), strict=True):
            self._inputs[i][:] = v

    def solve_fixed_bounds(self, x0: np.ndarray, p: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> list[np.ndarray]:
        """Solve once with the bounds of :meth:`set_bounds` (the servo-loop fast path)."""
        inp = self._inputs
        inp[0][:] = x0
        inp[1][:] = p
        inp[6][:] = lam_x0
        inp[7][:] = lam_g0
        self._call()
        return [o.copy() for o in self._outputs]

    def batch(self, *inputs: np.ndarray) -> list[np.ndarray]:
        """Solve m problems in one C loop.

        Parameters
        ----------
        inputs : ndarray
            Eight arrays, each of shape (size,) (shared by all items) or (m, size).

        Returns
        -------
        outputs : list of ndarray
            Six arrays of shape (m, size).
        """
        arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in inputs]
        m = max((a.shape[0] for a in arrays if a.ndim == 2), default=1)
        int_t = ctypes.c_longlong
        arg0 = (_DOUBLE_P * _N_IN)()
        sin = (int_t * _N_IN)()
        for i, (a, size) in enumerate(zip(arrays, self._in_sizes, strict=True)):
            if a.shape[-1] != size or (a.ndim == 2 and a.shape[0] != m):
                raise ValueError(f"input {i} must have shape ({size},) or ({m}, {size}), got {a.shape}")
            arg0[i] = a.ctypes.data_as(_DOUBLE_P)
            sin[i] = size if a.ndim == 2 else 0
        outs = [np.zeros((m, s)) for s in self._out_sizes]
        res0 = (_DOUBLE_P * _N_OUT)()
        sout = (int_t * _N_OUT)()
        for j, (o, size) in enumerate(zip(outs, self._out_sizes, strict=True)):
            res0[j] = o.ctypes.data_as(_DOUBLE_P)
            sout[j] = size
        work_arg = (_DOUBLE_P * len(self._arg))()
        work_res = (_DOUBLE_P * len(self._res))()
        self._batch(int_t(m), arg0, sin, res0, sout, work_arg, work_res, self._iw_p, self._w_p, self._mem_c)
        return outs
