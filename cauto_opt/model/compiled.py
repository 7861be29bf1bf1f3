"""Compiled batch evaluation of the model: CasADi C code of the single model definition, built once.

The CasADi expressions of :mod:`cauto_opt.model.kinematics` (the same code that the numpy path
runs) are exported with CasADi's code generator, wrapped in a small C loop over configurations and
compiled with the system C compiler into a shared library, cached by the hash of its source. Used by
:func:`cauto_opt.model.kinematics.forward_kinematics_from_configuration` when available; if no
compiler is found the numpy path is used.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from cauto_opt.model.kinematics import CasadiModel

__all__ = ["CompiledFK", "compiled_fk", "compiler_available"]

_COMPILER_ENV = "CC"
_CACHE_ENV = "CAUTO_OPT_CACHE"
_CFLAGS = ("-O3", "-fPIC", "-shared", "-fno-math-errno")
_COMPILE_TIMEOUT_S = 120

_DRIVER = r"""
#include <stddef.h>
int cauto_fk_batch(const casadi_real* q, const casadi_real* geom, casadi_real* t, casadi_real* l, long m) {
  const casadi_real* arg[%(n_arg)d];
  casadi_real* res[%(n_res)d];
  casadi_int iw[%(n_iw)d + 1];
  casadi_real w[%(n_w)d + 1];
  long i;
  for (i = 0; i < m; ++i) {
    arg[0] = q + 4 * i;
    arg[1] = geom;
    res[0] = t + 16 * i;
    res[1] = l + %(n)d * i;
    if (cauto_fk(arg, res, iw, w, 0)) return 1;
  }
  return 0;
}
"""


def compiler_available() -> str | None:
    """Path of the C compiler (``$CC``, ``cc`` or ``gcc``), or None."""
    for name in (os.environ.get(_COMPILER_ENV), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _cache_dir() -> Path:
    base = os.environ.get(_CACHE_ENV) or os.path.join(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"), "cauto_opt")
    path = Path(base)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _source(n: int) -> str:
    q = ca.SX.sym("q", 4)
    geom = ca.SX.sym("geom", 2 + n)
    b = ca.SX.sym("b", 4)
    e = CasadiModel.expressions(b, geom, n)
    t = ca.vertcat(ca.horzcat(e["R"], e["t"]), ca.horzcat(0, 0, 0, 1))
    fb = ca.Function("fk_b", [b, geom], [ca.vec(t.T), e["l"]])  # row-major T
    t_q, l_q = fb(ca.vertcat(q[0] * ca.cos(q[1]), q[0] * ca.sin(q[1]), q[2], q[3]), geom)
    f = ca.Function("cauto_fk", [q, geom], [t_q, l_q])
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("cauto_fk.c", {"with_header": False})
        cg.add(f)
        cg.generate(tmp + os.sep)
        code = Path(tmp, "cauto_fk.c").read_text()
    sizes = {"n": n, "n_arg": f.sz_arg(), "n_res": f.sz_res(), "n_iw": f.sz_iw(), "n_w": f.sz_w()}
    return code + _DRIVER % sizes


class CompiledFK:
    """Batch FK + tendon lengths through a compiled library (see module docstring)."""

    def __init__(self, library: Path, n: int) -> None:
        self.n = n
        self._lib = ctypes.CDLL(str(library))
        fn = self._lib.cauto_fk_batch
        ptr = ctypes.POINTER(ctypes.c_double)
        fn.argtypes = [ptr, ptr, ptr, ptr, ctypes.c_long]
        fn.restype = ctypes.c_int
        self._fn = fn

    def __call__(self, q: np.ndarray, geom: np.ndarray, t_out: np.ndarray, l_out: np.ndarray) -> None:
        """Evaluate ``q`` (m, 4) C-contiguous into ``t_out`` (m, 4, 4) and ``l_out`` (m, n)."""
        ptr = ctypes.POINTER(ctypes.c_double)
        geom = np.ascontiguousarray(geom, dtype=float)
        status = self._fn(q.ctypes.data_as(ptr), geom.ctypes.data_as(ptr), t_out.ctypes.data_as(ptr), l_out.ctypes.data_as(ptr), q.shape[0])
        if status:
            raise RuntimeError("compiled forward kinematics failed")


@functools.lru_cache(maxsize=8)
def compiled_fk(n: int = 4) -> CompiledFK | None:
    """The compiled evaluator for ``n`` tendons, built on first use and cached on disk; None if no compiler."""
    cc = compiler_available()
    if cc is None:
        return None
    src = _source(n)
    digest = hashlib.sha256((src + " ".join(_CFLAGS)).encode()).hexdigest()[:16]
    lib = _cache_dir() / f"cauto_fk_{n}_{digest}.so"
    if not lib.exists():
        c_file = lib.with_suffix(".c")
        c_file.write_text(src)
        tmp_lib = lib.with_suffix(f".{os.getpid()}.tmp.so")
        try:
            subprocess.run([cc, *_CFLAGS, str(c_file), "-o", str(tmp_lib), "-lm"], check=True, capture_output=True, timeout=_COMPILE_TIMEOUT_S)
        except (OSError, subprocess.SubprocessError):
            return None
        os.replace(tmp_lib, lib)  # atomic: concurrent builders never see a partial library
    return CompiledFK(lib, n)
