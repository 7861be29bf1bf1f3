"""``cauto-opt twin``: the MuJoCo digital twin (export, statics, modes, replay)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from cauto_opt.cli.common import add_common_arguments, emit, finite_float, parse_floats, to_jsonable
from cauto_opt.errors import InputError
from cauto_opt.model.design import Design, load_design

_MM = 1e3


def _add_twin_options(p: argparse.ArgumentParser) -> None:
    add_common_arguments(p)
    p.add_argument("--vertebrae", type=int, default=None, metavar="N",
                   help="number of vertebra disks of the twin (default: the design's vertebra_count)")  # fmt: skip
    p.add_argument("--payload-kg", type=finite_float("--payload-kg"), default=None,
                   help="carried mass above {S} [kg] (default: the design's carried_mass_kg; 0 = none)")  # fmt: skip


def _design(args: argparse.Namespace) -> Design:
    design = load_design(args.design)
    if args.vertebrae is not None:
        if args.vertebrae < 1:
            raise InputError("--vertebrae", args.vertebrae, "an integer >= 1")
        design = design.replace(vertebra_count=int(args.vertebrae))
    if args.payload_kg is not None and not args.payload_kg >= 0.0:
        raise InputError("--payload-kg", args.payload_kg, "a mass >= 0 kg")
    return design


def _gravity(args: argparse.Namespace) -> tuple[float, float, float] | None:
    return (0.0, 0.0, 0.0) if getattr(args, "no_gravity", False) else None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("twin", help="MuJoCo digital twin: export MJCF, statics, modes, replay of servo CSVs")
    tsub = p.add_subparsers(dest="twin_command", required=True, metavar="TWIN_COMMAND")

    e = tsub.add_parser("export", help="write the twin's MJCF (opens in MuJoCo's viewer: python -m mujoco.viewer --mjcf FILE)")
    _add_twin_options(e)
    e.add_argument("--out", required=True, help="output file (.xml)")
    e.set_defaults(func=run_export)

    s = tsub.add_parser("statics", help="static equilibrium in MuJoCo (Newton on generalised forces) vs the project's models")
    _add_twin_options(s)
    s.add_argument("--tensions", default=None, help="fixed tendon tensions F1,...,Fn [N] (servos off)")
    s.add_argument("--servo-deg", default=None, help="servo angles A1,...,An [deg]: the servos hold the commanded lengths")
    s.add_argument("--wrench", default=None, help="external wrench Px,Py,Pz,Wx,Wy,Wz at {S}, in {S0} [N, N m]")
    s.add_argument("--no-gravity", action="store_true", help="no gravity (tendon loads and --wrench only)")
    s.set_defaults(func=run_statics)


def run_export(args: argparse.Namespace) -> int:
    from cauto_opt.drive.formats import check_output_file
    from cauto_opt.twin.mjcf import build_mjcf, compile_model, twin_spec

    design = _design(args)
    out = check_output_file("--out", args.out, (".xml",))
    xml = build_mjcf(design, twin_spec(design, payload_kg=args.payload_kg))
    model = compile_model(xml)
    Path(out).write_text(xml, encoding="utf-8")
    data = {"out": str(out), "vertebrae": design.vertebra_count, "bodies": int(model.nbody), "joints": int(model.njnt),
            "tendons": int(model.ntendon), "actuators": int(model.nu), "sensors": int(model.nsensor)}  # fmt: skip
    emit(args, data)
    return 0


def run_statics(args: argparse.Namespace) -> int:
    from cauto_opt.twin.compare import compare_with_models, project_load
    from cauto_opt.twin.statics import twin_statics

    design = _design(args)
    if (args.tensions is None) == (args.servo_deg is None):
        raise InputError("--tensions", args.tensions, "exactly one of --tensions or --servo-deg")
    n = design.n_tendons
    tensions = servo = None
    if args.tensions is not None:
        tensions = np.array(parse_floats(args.tensions, n, "--tensions", "N"))
        if np.any(tensions < 0.0):
            raise InputError("--tensions", args.tensions, "tensions >= 0 N (tendons can only pull)")
    else:
        servo = np.radians(parse_floats(args.servo_deg, n, "--servo-deg", "deg"))
        if np.any(servo < 0.0) or np.any(servo > math.radians(design.servo_range_deg)):
            raise InputError("--servo-deg", args.servo_deg, f"angles in [0, {design.servo_range_deg:g}] deg")
    wrench = parse_floats(args.wrench, 6, "--wrench", "N and N m") if args.wrench else None
    gravity = _gravity(args)
    st = twin_statics(design, tensions=tensions, servo_angles_rad=servo, payload_kg=args.payload_kg, gravity_m_s2=gravity, wrench=wrench)
    load = project_load(design, args.payload_kg, gravity, wrench)
    models = compare_with_models(design, st, load)
    conf = st.configuration
    data = {
        "vertebrae": design.vertebra_count,
        "configuration": {"theta_deg": math.degrees(conf[0]), "phi_deg": math.degrees(conf[1]),
                          "dl_mm": _MM * conf[2], "dphi_deg": math.degrees(conf[3])},  # fmt: skip
        "position_mm": _MM * st.position,
        "tensions_N": st.tensions,
        "tendon_lengths_mm": _MM * st.tendon_lengths,
        "joint_bending_deg": st.joint_bending_deg,
        "stable": st.stable,
        "relative_stiffness": st.relative_stiffness,
        "converged": st.converged,
        "residual": st.residual,
        "payload_kg": load.mass_kg,
        "models": models,
    }
    rows = [*data["configuration"].items(), ("position_mm", data["position_mm"]), ("tensions_N", st.tensions),
            ("joint_bending_deg", st.joint_bending_deg), ("stable", st.stable),
            ("relative_stiffness", st.relative_stiffness), ("converged", st.converged)]  # fmt: skip
    for name, m in models.items():
        if "error" in m:
            rows.append((f"{name}", m["error"]))
        else:
            rows.append((f"{name}_tip_error_mm", m["tip_error_mm"]))
            rows.append((f"{name}_orientation_error_deg", m["orientation_error_deg"]))
    emit(args, to_jsonable(data), rows)
    return 0 if st.converged else 1
