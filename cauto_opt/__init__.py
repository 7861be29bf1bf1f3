"""cauto_opt: design, analysis and driving of tendon-driven compliant robot torsos.

The public API is small; everything else is reachable through its subpackage
(``cauto_opt.model``, ``cauto_opt.analysis``, ...).
"""

from cauto_opt.analysis.workspace import Workspace, geometric_workspace, theta_max_per_direction
from cauto_opt.errors import CautoOptError, InputError
from cauto_opt.model.design import PRESETS, Design, check_design, design_from_file, design_to_dict, load_design
from cauto_opt.model.kinematics import (
    bending_coordinates_from_configuration,
    configuration_from_bending_coordinates,
    configuration_from_tendon_lengths,
    forward_kinematics_from_configuration,
    pose_jacobian,
    position_from_configuration,
    tendon_length_jacobian,
    tendon_lengths_from_configuration,
    transform_from_configuration,
)
from cauto_opt.model.servo import servo_angles_from_tendon_lengths, tendon_lengths_from_servo_angles
from cauto_opt.model.statics import Load, StaticsResult, forward_statics

__version__ = "0.1.0"

__all__ = [
    "PRESETS",
    "CautoOptError",
    "Design",
    "InputError",
    "Load",
    "StaticsResult",
    "Workspace",
    "bending_coordinates_from_configuration",
    "check_design",
    "configuration_from_bending_coordinates",
    "configuration_from_tendon_lengths",
    "design_from_file",
    "design_to_dict",
    "forward_kinematics_from_configuration",
    "forward_statics",
    "geometric_workspace",
    "load_design",
    "pose_jacobian",
    "position_from_configuration",
    "servo_angles_from_tendon_lengths",
    "tendon_length_jacobian",
    "tendon_lengths_from_configuration",
    "tendon_lengths_from_servo_angles",
    "theta_max_per_direction",
    "transform_from_configuration",
]
