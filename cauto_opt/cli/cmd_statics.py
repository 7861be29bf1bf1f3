"""``cauto-opt statics``: equilibrium under given tendon tensions and an optional external wrench."""

from __future__ import annotations

import argparse

import numpy as np

from cauto_opt.cli.common import (
    add_common_arguments,
    design_from_args,
    emit,
    finite_float,
    limit_violations,
    parse_floats,
)
from cauto_opt.errors import InputError
from cauto_opt.model.statics import Load, forward_statics

_MM = 1e3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("statics", help="forward statics: tensions (+ wrench) -> equilibrium configuration")
    add_common_arguments(p)
    p.add_argument("--tensions", required=True, help="tendon tensions F1,...,Fn [N], each >= 0")
    p.add_argument("--wrench", default=None, help="external wrench Px,Py,Pz,Wx,Wy,Wz at {S}, in {S0} [N, N m]")
    p.add_argument(
        "--payload-kg",
        type=finite_float("--payload-kg"),
        default=None,
        help="mass carried above {S} at the design's centre of mass [kg]; default: the design's carried_mass_kg; "
        "0 = no gravity load",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    tensions = parse_floats(args.tensions, design.n_tendons, "--tensions", "N")
    if min(tensions) < 0.0:
        raise InputError("--tensions", args.tensions, "tensions >= 0 N (tendons can only pull)")
    wrench = parse_floats(args.wrench, 6, "--wrench", "N and N m") if args.wrench else None
    load = Load.from_design(design, payload_kg=args.payload_kg, wrench=wrench)
    res = forward_statics(design, np.array(tensions), load)
    q = res.configuration
    data = {
        "configuration": {
            "theta_deg": float(np.degrees(q[0])),
            "phi_deg": float(np.degrees(q[1])),
            "dl_mm": float(_MM * q[2]),
            "dphi_deg": float(np.degrees(q[3])),
        },
        "position_mm": _MM * res.position,
        "tendon_lengths_mm": _MM * res.tendon_lengths,
        "converged": bool(res.converged),
        "residual": float(res.residual_norm),
        "stable": bool(res.stable),
        "relative_stiffness": float(res.relative_stiffness),
        "payload_kg": load.mass_kg,
        "violations": limit_violations(design, float(q[0]), res.tendon_lengths, tensions),
    }
    rows = [*data["configuration"].items(), ("position_mm", data["position_mm"]),
            ("tendon_lengths_mm", data["tendon_lengths_mm"]), ("converged", data["converged"]),
            ("stable", data["stable"]), ("payload_kg", load.mass_kg), ("violations", data["violations"] or "none")]  # fmt: skip
    emit(args, data, rows)
    return 0 if res.converged else 1
