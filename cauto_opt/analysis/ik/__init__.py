"""Inverse kinematics and statics of the torso in CasADi (issue 3).

Modules: :mod:`.problem` (targets, objectives, the NLP), :mod:`.method` (solvers and options),
:mod:`.solver` (results, infeasibility reporting, batch), :mod:`.feasibility` (what binds, nearest
feasible solution), :mod:`.codegen` (C code, driver, compiled solver), :mod:`.slack_statics`
(forward statics with slack tendons).
"""

from cauto_opt.analysis.ik.method import Method
from cauto_opt.analysis.ik.problem import (
    BendingTarget,
    ImuTiltTarget,
    Objective,
    OrientationTarget,
    PositionTarget,
    TargetKind,
)
from cauto_opt.analysis.ik.slack_statics import (
    SlackStaticsResult,
    forward_statics_from_servo_angles,
    forward_statics_slack,
)
from cauto_opt.analysis.ik.solver import IKBatchResult, IKResult, IKSolver, IKStatus, ik_solver, inverse_statics

__all__ = [
    "BendingTarget",
    "IKBatchResult",
    "IKResult",
    "IKSolver",
    "IKStatus",
    "ImuTiltTarget",
    "Method",
    "Objective",
    "OrientationTarget",
    "PositionTarget",
    "SlackStaticsResult",
    "TargetKind",
    "forward_statics_from_servo_angles",
    "forward_statics_slack",
    "ik_solver",
    "inverse_statics",
]
