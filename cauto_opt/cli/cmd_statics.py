"""``cauto-opt statics``: equilibrium under given tendon tensions and an optional external wrench.

``--compare-models`` solves the same load with every registered backbone model (at the design's,
or ``--model``'s, vertebra count) and prints where their tips differ, pair by pair.
"""

from __future__ import annotations

import argparse

import numpy as np

from cauto_opt.cli.common import (
    PAYLOAD_ZERO_HELP,
    add_common_arguments,
    add_gravity_argument,
    check_load_bounds,
    design_from_args,
    emit,
    finite_float,
    gravity_text,
    joint_profile_table,
    limit_violations,
    parse_floats,
    profile_rows,
    tip_tilt_deg,
)
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import MODEL_REGISTRY
from cauto_opt.model.bound import bind_model, configuration_parts
from cauto_opt.model.statics import Load, StaticsResult, forward_statics

_MM = 1e3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "statics",
        help="forward statics: tensions (+ wrench) -> equilibrium configuration",
        description="Equilibrium of the backbone under given tendon tensions, the carried mass and an optional "
        "external wrench. Loads the model cannot represent (an equilibrium bent 180 deg or more, negative lengths) "
        "are refused with exit 2. Example: cauto-opt statics --tensions 4,0.5,0.5,0.5 --json",
    )
    add_common_arguments(p)
    p.add_argument("--tensions", required=True, help="tendon tensions F1,...,Fn [N], each >= 0")
    p.add_argument("--wrench", default=None, help="external wrench Px,Py,Pz,Wx,Wy,Wz at {S}, in {S0} [N, N m]")
    p.add_argument(
        "--payload-kg",
        type=finite_float("--payload-kg"),
        default=None,
        help=f"mass carried above {{S}} at the design's centre of mass [kg]; default: the design's carried_mass_kg; "
        f"{PAYLOAD_ZERO_HELP}",
    )
    add_gravity_argument(p)
    p.add_argument("--base-tilt-deg", default="0,0", help="ROLL,PITCH of the base in the world [deg] (as for ik)")
    p.add_argument(
        "--compare-models",
        action="store_true",
        help="solve with every backbone model and print the tip position and orientation differences",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    tensions = parse_floats(args.tensions, design.n_tendons, "--tensions", "N")
    if min(tensions) < 0.0:
        raise InputError("--tensions", args.tensions, "tensions >= 0 N (tendons can only pull)")
    wrench = parse_floats(args.wrench, 6, "--wrench", "N and N m") if args.wrench is not None else None
    roll, pitch = parse_floats(args.base_tilt_deg, 2, "--base-tilt-deg", "deg")
    check_load_bounds(design, "--tensions", args.tensions, tensions)
    if wrench is not None:
        check_load_bounds(design, "--wrench", args.wrench, wrench[:3], wrench[3:])
    load = Load.from_design(design, payload_kg=args.payload_kg, base_roll_pitch_rad=(np.radians(roll), np.radians(pitch)),
                            wrench=wrench, gravity=not args.no_gravity)  # fmt: skip
    load.check_representable(design)
    if args.compare_models:
        return _compare(args, design, np.array(tensions), load)
    res = forward_statics(bind_model(design), np.array(tensions), load)
    theta, phi, dl, dphi = configuration_parts(res.configuration)
    _check_model_validity(args, res)
    data = {
        "model": res.model,
        "configuration": {
            "theta_deg": float(np.degrees(theta)),
            "phi_deg": float(np.degrees(phi)),
            "dl_mm": float(_MM * dl),
            "dphi_deg": float(np.degrees(dphi)),
        },
        "position_mm": _MM * res.position,
        "tendon_lengths_mm": _MM * res.tendon_lengths,
        "converged": bool(res.converged),
        "residual": float(res.residual_norm),
        "stable": bool(res.stable),
        "relative_stiffness": float(res.relative_stiffness),
        "payload_kg": load.mass_kg,
        "gravity": load.gravity_loads(design),
        "violations": limit_violations(design, float(theta), res.tendon_lengths, tensions),
        "tip": tip_tilt_deg(res.transform[:3, :3]),
        "joint_profile": joint_profile_table(res.joint_profile),
    }
    rows = [*profile_rows(res.model, res.joint_profile), *data["configuration"].items(), ("position_mm", data["position_mm"]),
            ("tendon_lengths_mm", data["tendon_lengths_mm"]), ("converged", data["converged"]),
            ("stable", data["stable"]), ("payload_kg", load.mass_kg), ("gravity", gravity_text(data["gravity"])),
            ("violations", data["violations"] or "none")]  # fmt: skip
    emit(args, data, rows)
    return 0 if res.converged else 1


#: The backbone models cover bending angles below 180 deg (see ``cauto-opt fk``).
_THETA_VALID_MAX_DEG = 180.0


def _check_model_validity(args: argparse.Namespace, res: StaticsResult) -> None:
    """Refuse an equilibrium the model does not represent: a bending angle of 180 deg or more, a
    tendon or backbone of length <= 0, or non-finite numbers. Such a load is outside the model's
    validity; printing the numbers with ``converged: true`` would be a wrong answer."""
    q = np.asarray(res.configuration, dtype=float)
    theta_deg = float(np.degrees(abs(configuration_parts(q)[0])))
    reasons = []
    if not np.all(np.isfinite(q)) or not np.all(np.isfinite(res.tendon_lengths)):
        reasons.append("the equilibrium is not finite")
    elif theta_deg >= _THETA_VALID_MAX_DEG:
        reasons.append(f"the equilibrium would bend the backbone {theta_deg:.4g} deg (the model covers < 180 deg)")
    elif float(np.min(res.tendon_lengths)) <= 0.0:
        reasons.append(f"a tendon would be {1e3 * float(np.min(res.tendon_lengths)):.4g} mm long")
    if reasons:
        raise InputError("--tensions", args.tensions, f"loads within the model's validity: {reasons[0]}")


def _rotation_angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle of the rotation taking one orientation to the other [deg]."""
    c = 0.5 * (float(np.trace(r_a.T @ r_b)) - 1.0)
    return float(np.degrees(np.arccos(min(1.0, max(-1.0, c)))))


def _compare(args: argparse.Namespace, design: object, tensions: np.ndarray, load: Load) -> int:
    results: dict[str, StaticsResult] = {}
    for name in MODEL_REGISTRY:
        results[name] = forward_statics(design.replace(backbone_model=name), tensions, load)  # type: ignore[attr-defined]
        _check_model_validity(args, results[name])
    names = list(results)
    ref = results[names[0]]
    models = {}
    for r in results.values():
        models[r.model] = {
            "position_mm": _MM * r.position,
            "tip": tip_tilt_deg(r.transform[:3, :3]),
            "converged": bool(r.converged),
            "stable": bool(r.stable),
            "relative_stiffness": float(r.relative_stiffness),
            "joint_bending_deg": [j["bending_deg"] for j in joint_profile_table(r.joint_profile)],
        }
    diffs = {}
    for name in names[1:]:
        r = results[name]
        key = f"{r.model} - {ref.model}"
        d = _MM * (r.position - ref.position)
        diffs[key] = {
            "position_mm": d,
            "distance_mm": float(np.linalg.norm(d)),
            "orientation_deg": _rotation_angle_deg(ref.transform[:3, :3], r.transform[:3, :3]),
        }
    data = {"payload_kg": load.mass_kg, "gravity": load.gravity_loads(design), "tensions_N": tensions, "models": models,
            "differences": diffs}  # fmt: skip
    rows = [("payload_kg", load.mass_kg), ("gravity", gravity_text(data["gravity"]))]
    for spec, m in models.items():
        rows += [(f"{spec}: position_mm", m["position_mm"]), (f"{spec}: tilt_deg", m["tip"]["tilt_deg"])]
    for key, d in diffs.items():
        rows += [(f"{key}: distance_mm", d["distance_mm"]), (f"{key}: orientation_deg", d["orientation_deg"])]
    emit(args, data, rows)
    return 0 if all(r.converged for r in results.values()) else 1
