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

from cauto_opt.analysis.wrench.feasibility import (
    WrenchFeasibility,
    WrenchFeasibilityBatch,
    constraint_labels,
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
    StrokeCheck,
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
