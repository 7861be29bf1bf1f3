"""cauto_opt: design, analysis and driving of tendon-driven compliant robot torsos.

The public API is small; everything else is reachable through its subpackage
(``cauto_opt.model``, ``cauto_opt.analysis``, ...). Names are imported lazily on first access so
that ``import cauto_opt`` and the CLI start fast (cvxpy and CasADi solvers load only when used).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    # model
    "PRESETS": "cauto_opt.model.design",
    "Design": "cauto_opt.model.design",
    "check_design": "cauto_opt.model.design",
    "design_from_file": "cauto_opt.model.design",
    "design_to_dict": "cauto_opt.model.design",
    "load_design": "cauto_opt.model.design",
    "bending_coordinates_from_configuration": "cauto_opt.model.kinematics",
    "configuration_from_bending_coordinates": "cauto_opt.model.kinematics",
    "configuration_from_tendon_lengths": "cauto_opt.model.kinematics",
    "forward_kinematics_from_configuration": "cauto_opt.model.kinematics",
    "pose_jacobian": "cauto_opt.model.kinematics",
    "position_from_configuration": "cauto_opt.model.kinematics",
    "tendon_length_jacobian": "cauto_opt.model.kinematics",
    "tendon_lengths_from_configuration": "cauto_opt.model.kinematics",
    "transform_from_configuration": "cauto_opt.model.kinematics",
    "servo_angles_from_tendon_lengths": "cauto_opt.model.servo",
    "tendon_lengths_from_servo_angles": "cauto_opt.model.servo",
    "Load": "cauto_opt.model.statics",
    "StaticsResult": "cauto_opt.model.statics",
    "forward_statics": "cauto_opt.model.statics",
    "CautoOptError": "cauto_opt.errors",
    "InputError": "cauto_opt.errors",
    # analyses
    "Workspace": "cauto_opt.analysis.workspace",
    "geometric_workspace": "cauto_opt.analysis.workspace",
    "theta_max_per_direction": "cauto_opt.analysis.workspace",
    "BendingTarget": "cauto_opt.analysis.ik",
    "IKResult": "cauto_opt.analysis.ik",
    "IKStatus": "cauto_opt.analysis.ik",
    "ForwardStatus": "cauto_opt.analysis.ik",
    "Method": "cauto_opt.analysis.ik",
    "Objective": "cauto_opt.analysis.ik",
    "forward_statics_slack": "cauto_opt.analysis.ik",
    "ik_solver": "cauto_opt.analysis.ik",
    "inverse_statics": "cauto_opt.analysis.ik",
    "LoadCase": "cauto_opt.analysis.wrench",
    "WrenchWorkspace": "cauto_opt.analysis.wrench",
    "wrench_feasibility": "cauto_opt.analysis.wrench",
    "wrench_feasible_workspace": "cauto_opt.analysis.wrench",
    "JoystickMapping": "cauto_opt.analysis.trajectory",
    "StreamingPlanner": "cauto_opt.analysis.trajectory",
    "experiment_path": "cauto_opt.analysis.trajectory",
    "plan_point_to_point": "cauto_opt.analysis.trajectory",
    "plan_waypoints": "cauto_opt.analysis.trajectory",
    # studies and reports
    "RunOptions": "cauto_opt.study",
    "load_study": "cauto_opt.study",
    "run_study": "cauto_opt.study",
    "build_report": "cauto_opt.report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cauto_opt' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
