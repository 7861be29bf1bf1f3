"""``cauto-opt fk``: forward kinematics of one configuration (degrees and mm on the command line).

The configuration (theta, phi, dl, dphi) sets the bending coordinates of the design's backbone model
with a uniform shape (every vertebra joint takes 1/N of each), so both models print the same kind of
answer; ``tip`` is the tilt of {S} read off its rotation.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from cauto_opt.cli.common import (
    add_common_arguments,
    check_elongation_mm,
    design_from_args,
    emit,
    finite_float,
    joint_profile_table,
    limit_violations,
    profile_rows,
    tip_tilt_deg,
)
from cauto_opt.errors import InputError
from cauto_opt.model.bound import bind_model

_MM = 1e3
#: The model covers bending angles in [0, 180] deg (theta < 0 is the same pose as phi + 180 deg).
_THETA_RANGE_DEG = (0.0, 180.0)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fk",
        help="forward kinematics: configuration -> pose and tendon lengths",
        description="Pose of {S} and tendon lengths of one configuration (bending angle and direction, "
        "elongation, torsion), with the design limits it violates. Example: cauto-opt fk --theta 15 --phi 0 --json",
    )
    add_common_arguments(p)
    p.add_argument("--theta", type=finite_float("--theta"), required=True, help="bending angle [deg]")
    p.add_argument("--phi", type=finite_float("--phi"), required=True, help="bending direction [deg]")
    p.add_argument("--dl", type=finite_float("--dl"), default=0.0, help="backbone elongation [mm]")
    p.add_argument("--dphi", type=finite_float("--dphi"), default=0.0, help="torsion [deg]")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    if not _THETA_RANGE_DEG[0] <= args.theta <= _THETA_RANGE_DEG[1]:
        raise InputError("--theta", args.theta, f"a bending angle in [{_THETA_RANGE_DEG[0]:g}, {_THETA_RANGE_DEG[1]:g}] deg")
    check_elongation_mm(design, "--dl", args.dl)
    theta = math.radians(args.theta)
    q = np.array([theta, math.radians(args.phi), args.dl / _MM, math.radians(args.dphi)])
    bm = bind_model(design)
    coords = bm.coordinates_from_configuration(q)  # uniform shape
    t, lengths = bm.forward_kinematics(coords)
    profile = bm.model.joint_profile(coords)
    data = {
        "model": bm.spec,
        "configuration": {"theta_deg": args.theta, "phi_deg": args.phi, "dl_mm": args.dl, "dphi_deg": args.dphi},
        "tip": tip_tilt_deg(t[:3, :3]),
        "joint_profile": joint_profile_table(profile),
        "tendon_lengths_mm": _MM * lengths,
        "position_mm": _MM * t[:3, 3],
        "rotation": t[:3, :3],
        "violations": limit_violations(design, theta, lengths),
    }
    rows = [
        *profile_rows(bm.spec, profile),
        ("tendon_lengths_mm", _MM * lengths),
        ("position_mm", _MM * t[:3, 3]),
        *[(f"rotation[{i}]", t[i, :3]) for i in range(3)],
        ("violations", data["violations"] or "none"),
    ]
    emit(args, data, rows)
    return 0
