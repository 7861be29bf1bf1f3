"""Wrench closure, wrench feasibility and tension-feasibility maps of the tendon-driven torso.

A pose is feasible when tensions within the limits hold every required wrench *and* keep every
tendon within its length limits at the equilibrium elongation, with theta within the design's
bending limit (precise statement: :mod:`.feasibility`).

Per pose: :func:`wrench_feasibility` (one pose) and :func:`wrench_feasibility_batch` (many);
over the workspace: :func:`wrench_feasibility_map` and :func:`wrench_feasible_workspace` (the
metrics the design study optimises). Definitions of closure, feasibility and the margins are in
:mod:`.structure` and :mod:`.certificate`; the cvxpy/Clarabel problems in :mod:`.solver`.
Plots are in :mod:`cauto_opt.analysis.wrench.plots` (not imported here: it loads matplotlib).
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> submodule. Imported on first use (PEP 562): the solver module loads cvxpy, about a
#: second of start-up that commands which never solve a conic problem should not pay.
_EXPORTS = {
    "WrenchFeasibility": "feasibility",
    "WrenchFeasibilityBatch": "feasibility",
    "constraint_labels": "feasibility",
    "wrench_feasibility": "feasibility",
    "wrench_feasibility_batch": "feasibility",
    "DEFAULT_PHI_STEP_RAD": "problem",
    "DEFAULT_THETA_STEP_RAD": "problem",
    "WrenchMap": "maps",
    "WrenchWorkspace": "maps",
    "wrench_feasibility_map": "maps",
    "wrench_feasible_workspace": "maps",
    "write_map_csv": "maps",
    "FeasibilityMethod": "problem",
    "FeasibilitySettings": "problem",
    "FeasibilityStatus": "problem",
    "LoadCase": "problem",
    "StrokeCheck": "problem",
    "TensionSource": "problem",
    "VertexModel": "problem",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "DEFAULT_PHI_STEP_RAD",
    "DEFAULT_THETA_STEP_RAD",
    "FeasibilityMethod",
    "FeasibilitySettings",
    "FeasibilityStatus",
    "LoadCase",
    "StrokeCheck",
    "TensionSource",
    "VertexModel",
    "WrenchFeasibility",
    "WrenchFeasibilityBatch",
    "WrenchMap",
    "WrenchWorkspace",
    "constraint_labels",
    "wrench_feasibility",
    "wrench_feasibility_batch",
    "wrench_feasibility_map",
    "wrench_feasible_workspace",
    "write_map_csv",
]
