"""Compiled batch evaluation of the model: CasADi C code of the single model definition, built once.

The CasADi expressions of :mod:`cauto_opt.model.kinematics` (the same code that the numpy path
runs) form one function ``fk(q, params) -> (T row-major (16,), l (n,))`` (:func:`fk_function`),
which :func:`cauto_opt.model.compile_cache.compiled_batch` wraps in a C loop over configurations,
compiles with the system C compiler and caches on disk (see :mod:`cauto_opt.model.compile_cache`).
Any model with its own coordinate size gets its batch evaluator the same way:
``compiled_batch(its_fk_function)``.

:func:`compiled_fk` is the evaluator of the constant-curvature model that
:func:`cauto_opt.model.kinematics.forward_kinematics_from_configuration` uses when available; it
returns None (and logs the reason) when the library cannot be built, so ``Evaluator.AUTO`` falls
back to numpy.
"""

from __future__ import annotations

import functools
import logging

import casadi as ca

from cauto_opt.errors import CompileError
from cauto_opt.model.arc import CasadiModel
from cauto_opt.model.compile_cache import CompiledBatch, compiled_batch, find_compiler, register_memo

__all__ = ["CompiledBatch", "CompiledFK", "compiled_batch", "compiled_fk", "compiler_available", "fk_function"]

_LOG = logging.getLogger(__name__)

#: The batch evaluator type (kept under its former name).
CompiledFK = CompiledBatch

#: Same finder as every compiled path (``$CC``, ``cc``, ``gcc``).
compiler_available = find_compiler



@functools.lru_cache(maxsize=8)
def fk_function(n: int = 4) -> ca.Function:
    """The constant-curvature FK as ``cauto_fk_<n>(q (4,), geom (2 + n,)) -> (T (16,) row-major, l (n,))``.

    ``q = (theta, phi, dl, dphi)`` and ``geom`` is :meth:`Design.geometry_vector`.
    """
    q = ca.SX.sym("q", 4)
    geom = ca.SX.sym("geom", 2 + n)
    b = ca.SX.sym("b", 4)
    e = CasadiModel.expressions(b, geom, n)
    t = ca.vertcat(ca.horzcat(e["R"], e["t"]), ca.horzcat(0, 0, 0, 1))
    fb = ca.Function("fk_b", [b, geom], [ca.vec(t.T), e["l"]])  # row-major T
    t_q, l_q = fb(ca.vertcat(q[0] * ca.cos(q[1]), q[0] * ca.sin(q[1]), q[2], q[3]), geom)
    return ca.Function(f"cauto_fk_{n}", [q, geom], [t_q, l_q], ["q", "geom"], ["T", "l"])


#: Per tendon count: the evaluator or the reason it cannot be built. A plain dict lookup, because
#: every batch FK call asks (an environment-keyed memo would cost microseconds per call);
#: :func:`cauto_opt.model.compile_cache.clear_memo` empties it.
_FK_MEMO: dict[int, CompiledBatch | CompileError] = register_memo({})


def compiled_fk(n: int = 4, *, required: bool = False) -> CompiledBatch | None:
    """The compiled batch FK for ``n`` tendons: ``fk(q (m, 4), geom, T (m, 4, 4), l (m, n))``.

    Built on first use and cached on disk. When it cannot be built (no compiler, the compiler
    fails), returns None and logs the reason once, or raises the :class:`CompileError` when
    ``required``. Cheap to call repeatedly: the outcome is memoised for the process (see
    :func:`cauto_opt.model.compile_cache.clear_memo`).
    """
    known = _FK_MEMO.get(n)
    if known is None:
        try:
            known = compiled_batch(fk_function(n))
        except CompileError as exc:  # a broken compiler is worth a warning, a missing one is not
            level = logging.WARNING if find_compiler() is not None else logging.INFO
            _LOG.log(level, "compiled forward kinematics unavailable, numpy is used: %s", exc.reason)
            known = exc
        _FK_MEMO[n] = known
    if isinstance(known, CompileError):
        if required:
            raise CompileError(known.reason, known.command)
        return None
    return known
