"""Servo command files: CSV on a uniform time grid and ROS 2 ``trajectory_msgs/JointTrajectory`` JSON.

CSV columns: ``time_s``, ``servo1_deg`` ... ``servoN_deg`` (the planned servo angles) and
``servo1_us`` ... ``servoN_us`` (the command units: PWM pulse widths quantised to the controller's
resolution, :func:`cauto_opt.model.servo.pulse_widths_from_servo_angles`).

JSON: a JointTrajectory message as a dict (``header``, ``joint_names``, ``points`` with
``positions`` [rad], ``velocities`` [rad/s], ``accelerations`` [rad/s^2], ``effort`` (empty),
``time_from_start`` as ``{sec, nanosec}``), the shape ``ros2 topic pub`` and rosbridge accept.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory.results import SampledTrajectory
from cauto_opt.errors import InputError
from cauto_opt.model.servo import pulse_widths_from_servo_angles

__all__ = [
    "CSV_SUFFIXES",
    "JSON_SUFFIXES",
    "check_output_file",
    "csv_header",
    "joint_names",
    "joint_trajectory_dict",
    "servo_pulse_widths_us",
    "write_joint_trajectory_json",
    "write_servo_csv",
]

_NS_PER_S = 1_000_000_000
#: Accepted extensions of the output files.
CSV_SUFFIXES = (".csv",)
JSON_SUFFIXES = (".json",)
#: Decimal places in the CSV: time [s], angles [deg], pulses [us].
_TIME_DECIMALS = 6
_ANGLE_DECIMALS = 6
_PULSE_DECIMALS = 3


def check_output_file(option: str, path: str | Path, suffixes: tuple[str, ...] | None = None) -> Path:
    """Check, before any computation, that an output file can be written; returns its path.

    The file is opened for appending (created if missing, then removed again), so a missing
    directory, a directory given as the file, a read-only place or a pseudo file system is found
    up front instead of after minutes of work. A symbolic link in any component of the path is
    refused first (:func:`cauto_opt.inputs.check_output_path`): nothing is written through one.

    Parameters
    ----------
    option : str
        CLI option name for the message, e.g. ``"--csv"``.
    path : str or Path
    suffixes : tuple of str, optional
        Accepted extensions (lower case, with the dot), e.g. ``(".png", ".svg")``.

    Raises
    ------
    InputError
        Wrong extension, or the file cannot be opened for writing (the OS reason is in the message).
    """
    from cauto_opt.inputs import check_output_path  # no symbolic link in any component

    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(option, str(p), f"a file name ending in {' or '.join(suffixes)}")
    check_output_path(option, p)
    existed = p.exists()
    if p.is_dir():
        raise InputError(option, str(p), "a file path, not a directory")
    try:
        with p.open("a", encoding="utf-8"):
            pass
    except OSError as e:
        raise InputError(option, str(p), f"a writable file path ({e.strerror or e})") from None
    if not existed:
        p.unlink(missing_ok=True)
    return p


def joint_names(n: int) -> list[str]:
    """``servo1`` ... ``servoN``."""
    return [f"servo{i + 1}" for i in range(n)]


def csv_header(n: int) -> list[str]:
    """Column names of the servo CSV."""
    return ["time_s", *[f"servo{i + 1}_deg" for i in range(n)], *[f"servo{i + 1}_us" for i in range(n)]]


def servo_pulse_widths_us(tr: SampledTrajectory) -> np.ndarray:
    """Quantised PWM pulse widths of every sample [us], shape (N, n)."""
    return pulse_widths_from_servo_angles(tr.space.design, tr.servo_angles_rad, quantise=True)


def write_servo_csv(path: str | Path, tr: SampledTrajectory) -> Path:
    """Write the servo CSV (header + one row per sample of the uniform grid); returns the path."""
    p = Path(path)
    n = tr.space.design.n_tendons
    deg = np.degrees(tr.servo_angles_rad)
    us = servo_pulse_widths_us(tr)
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(csv_header(n))
        for k in range(tr.time_s.size):
            w.writerow(
                [f"{tr.time_s[k]:.{_TIME_DECIMALS}f}"]
                + [f"{x:.{_ANGLE_DECIMALS}f}" for x in deg[k]]
                + [f"{x:.{_PULSE_DECIMALS}f}" for x in us[k]]
            )
    return p


def _duration(t: float) -> dict[str, int]:
    sec = int(math.floor(t))
    nsec = int(round((t - sec) * _NS_PER_S))
    if nsec >= _NS_PER_S:
        sec, nsec = sec + 1, nsec - _NS_PER_S
    return {"sec": sec, "nanosec": nsec}


def joint_trajectory_dict(tr: SampledTrajectory, frame_id: str = "") -> dict[str, Any]:
    """The trajectory as a ROS 2 ``trajectory_msgs/msg/JointTrajectory`` (dict, SI units)."""
    pos, vel, acc = tr.servo_angles_rad, tr.servo_velocities_rad_s, tr.servo_accelerations_rad_s2
    points = [
        {
            "positions": pos[k].tolist(),
            "velocities": vel[k].tolist(),
            "accelerations": acc[k].tolist(),
            "effort": [],
            "time_from_start": _duration(float(tr.time_s[k])),
        }
        for k in range(tr.time_s.size)
    ]
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
        "joint_names": joint_names(tr.space.design.n_tendons),
        "points": points,
    }


def write_joint_trajectory_json(path: str | Path, tr: SampledTrajectory) -> Path:
    """Write :func:`joint_trajectory_dict` as JSON; returns the path."""
    p = Path(path)
    p.write_text(json.dumps(joint_trajectory_dict(tr)), encoding="utf-8")
    return p
