"""Closed-loop control of the torso's tilt on the IMU of the last vertebra (:mod:`cauto_opt.control.tilt`)."""

from cauto_opt.control.tilt import (
    ControllerSettings,
    LoopState,
    LoopStatus,
    TiltController,
    TiltEstimator,
    loop_margins,
    tuning_rule,
)

__all__ = ["ControllerSettings", "LoopState", "LoopStatus", "TiltController", "TiltEstimator", "loop_margins", "tuning_rule"]
