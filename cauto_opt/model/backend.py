"""Elementary operations for the single model definition, on numpy arrays or CasADi symbols.

The model formulas in :mod:`cauto_opt.model.kinematics` are written once against this small
interface. :data:`NUMPY` evaluates them on broadcastable float arrays (batch evaluation);
:data:`CASADI` builds CasADi SX/MX expressions (automatic differentiation, IK, code generation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["Ops", "NUMPY", "CASADI"]


@dataclass(frozen=True)
class Ops:
    """Namespace of elementary functions used by the model formulas."""

    name: str
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    where: Callable[[Any, Any, Any], Any]
    #: ``piecewise(mask, series, x, exact)``: ``series(x)`` where ``mask``, else ``exact``. numpy
    #: evaluates ``series`` only on the masked entries; CasADi builds an ``if_else``.
    piecewise: Callable[[Any, Callable[[Any], Any], Any, Any], Any]


def _numpy_piecewise(mask: Any, series: Callable[[Any], Any], x: Any, exact: Any) -> Any:
    mask = np.asarray(mask)
    if not mask.any():
        return exact
    out = np.array(np.broadcast_to(exact, mask.shape), dtype=float)
    out[mask] = series(np.broadcast_to(x, mask.shape)[mask])
    return out


def _casadi_piecewise(mask: Any, series: Callable[[Any], Any], x: Any, exact: Any) -> Any:
    return ca.if_else(mask, series(x), exact)


NUMPY = Ops(name="numpy", sin=np.sin, cos=np.cos, sqrt=np.sqrt, where=np.where, piecewise=_numpy_piecewise)
CASADI = Ops(name="casadi", sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt, where=ca.if_else, piecewise=_casadi_piecewise)
