"""Elementary operations for the single model definition, on numpy arrays or CasADi symbols.

The model formulas in :mod:`cauto_opt.model.kinematics` are written once against this small
interface. :data:`NUMPY` evaluates them on broadcastable float arrays (batch evaluation);
:data:`CASADI` builds CasADi SX/MX expressions (automatic differentiation, IK, code generation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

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


NUMPY = Ops(name="numpy", sin=np.sin, cos=np.cos, sqrt=np.sqrt, where=np.where)
CASADI = Ops(name="casadi", sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt, where=ca.if_else)
