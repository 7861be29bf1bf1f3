"""Calibration of a design from logged data (servo commands, IMU, optionally tendon tensions).

Problem (:mod:`.problem`: unknowns, constraints, residuals over the design's backbone model)
separate from the method (:mod:`.method`: robust NLS in CasADi/IPOPT, covariance,
identifiability). :mod:`.log` reads and validates logs (the twin's replay format), :mod:`.holds`
finds held poses, :mod:`.calibrate` runs the static fit, :mod:`.plan` writes an excitation
trajectory with expected standard errors, :mod:`.dynamics` identifies the first mode from stops.
"""

from cauto_opt.calibration.calibrate import (
    CalibrationError,
    CalibrationResult,
    calibrate,
    calibrate_logs,
    expected_errors,
)
from cauto_opt.calibration.holds import Hold, HoldSettings, find_holds
from cauto_opt.calibration.log import CalibrationLog, read_log
from cauto_opt.calibration.problem import CalibrationProblem, NoiseModel

__all__ = [
    "CalibrationError",
    "CalibrationLog",
    "CalibrationProblem",
    "CalibrationResult",
    "Hold",
    "HoldSettings",
    "NoiseModel",
    "calibrate",
    "calibrate_logs",
    "expected_errors",
    "find_holds",
    "read_log",
]
