"""Inverse kinematics and statics of the torso in CasADi.

Modules: :mod:`.problem` (targets, objectives, the NLP), :mod:`.method` (solvers and options),
:mod:`.solver` (results, infeasibility reporting, batch), :mod:`.feasibility` (what binds, nearest
feasible solution), :mod:`.codegen` (C code, driver, compiled solver), :mod:`.slack_statics`
(forward statics with slack tendons, :class:`ForwardStatus`).

Every user-facing constraint name numbers the tendons 1..n like the paper (``"tension_min[1]"`` is
tendon 1, array index 0).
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
    ForwardStatus,
    SlackStaticsResult,
    forward_statics_from_servo_angles,
    forward_statics_slack,
)
from cauto_opt.analysis.ik.solver import IKBatchResult, IKResult, IKSolver, IKStatus, ik_solver, inverse_statics

__all__ = [
    "BendingTarget",
    "ForwardStatus",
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
