"""Wrench closure, wrench feasibility and tension-feasibility maps of the tendon-driven torso.

Per pose: :func:`wrench_feasibility` (one pose) and :func:`wrench_feasibility_batch` (many);
over the workspace: :func:`wrench_feasibility_map` and :func:`wrench_feasible_workspace` (the
metrics the design study optimises). Definitions of closure, feasibility and the margins are in
:mod:`.structure` and :mod:`.certificate`; the cvxpy/Clarabel problems in :mod:`.solver`.
Plots are in :mod:`cauto_opt.analysis.wrench.plots` (not imported here: it loads matplotlib).
"""

from cauto_opt.analysis.wrench.feasibility import (
    WrenchFeasibility,
    WrenchFeasibilityBatch,
    binding_labels,
    wrench_feasibility,
    wrench_feasibility_batch,
)
from cauto_opt.analysis.wrench.maps import (
    DEFAULT_PHI_STEP_RAD,
    DEFAULT_THETA_STEP_RAD,
    WrenchMap,
    WrenchWorkspace,
    wrench_feasibility_map,
    wrench_feasible_workspace,
    write_map_csv,
)
from cauto_opt.analysis.wrench.problem import (
    FeasibilityMethod,
    FeasibilitySettings,
    FeasibilityStatus,
    LoadCase,
    TensionSource,
    VertexModel,
)

__all__ = [
    "DEFAULT_PHI_STEP_RAD",
    "DEFAULT_THETA_STEP_RAD",
    "FeasibilityMethod",
    "FeasibilitySettings",
    "FeasibilityStatus",
    "LoadCase",
    "TensionSource",
    "VertexModel",
    "WrenchFeasibility",
    "WrenchFeasibilityBatch",
    "WrenchMap",
    "WrenchWorkspace",
    "binding_labels",
    "wrench_feasibility",
    "wrench_feasibility_batch",
    "wrench_feasibility_map",
    "wrench_feasible_workspace",
    "write_map_csv",
]
