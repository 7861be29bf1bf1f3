"""``cauto-opt ik``: inverse kinematics and statics of one target (tendon lengths, tensions, servo angles).

An infeasible target is an answer (exit 0, ``status: infeasible`` with the binding constraints);
a malformed request is an error (exit 2). The forward question (``--forward-servo-deg``,
``--forward-lengths-mm``) accepts only commands the servos can give (angles in [0, servo range],
the lengths those reach); an equilibrium beyond a design limit is an answer with
``status: limits_violated`` and the violated limits in ``binding``; ``unstable`` flags an
equilibrium that is not an energy minimum. Constraint names number the tendons 1..n.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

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
    parse_floats,
    profile_rows,
)
from cauto_opt.errors import InputError

_MM = 1e3
#: Help of --method (the per-solve costs are measured by ``cauto-opt bench --select ik_``).
METHOD_HELP = (
    "default: compiled where a C compiler (cc/gcc or $CC) exists, else sqp. "
    "compiled: generated C (Newton on the KKT conditions, the generated SQP as its fallback); the "
    "first use compiles it once (seconds for the constant-curvature model, then cached in the compile "
    "cache, ~/.cache/cauto_opt or $CAUTO_OPT_CACHE; the vertebra chain's statics take minutes, so its "
    "default stays sqp); sqp: CasADi SQP in process, nothing to compile; ipopt: interior-point "
    "reference, slower. All give the same answer (measure on your machine: cauto-opt bench --select ik_)"
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ik",
        help="inverse statics: target pose -> tendon lengths, tensions and servo angles under a load",
        description="Tendon lengths, tensions and servo angles that hold the torso at a target under a load. "
        "Give --theta/--phi, --imu-deg or --position-mm; or --forward-servo-deg / --forward-lengths-mm for "
        "the forward question (where does the torso go with the servos here?).",
        epilog="Example: cauto-opt ik --theta 10 --phi 30 --payload-kg 0.8 --json",
    )
    add_common_arguments(p)
    p.add_argument("--theta", type=finite_float("--theta"), help="bending angle [deg]")
    p.add_argument("--phi", type=finite_float("--phi"), help="bending direction [deg]")
    p.add_argument("--imu-deg", default=None, help="target ROLL,PITCH of the upper torso as an IMU reports it, Z-Y-X convention "
                   "(R = Rz(yaw) Ry(pitch) Rx(roll)) [deg]")
    p.add_argument("--position-mm", default=None, help="target X,Y,Z of the origin of {S} in {S0} [mm]")
    p.add_argument("--forward-servo-deg", default=None,
                   help="instead of a target: forward statics with the servos at A1,..,An [deg], each within the servo "
                   "range [0, servo_range_deg] (tendons may go slack; status limits_violated names broken limits)")
    p.add_argument("--forward-lengths-mm", default=None,
                   help="instead of a target: forward statics with commanded tendon lengths L1,..,Ln [mm], each within "
                   "what its servo reaches")
    p.add_argument("--payload-kg", type=finite_float("--payload-kg"), default=None,
                   help=f"mass carried above {{S}} [kg] (default: the design's carried_mass_kg; {PAYLOAD_ZERO_HELP})")  # fmt: skip
    add_gravity_argument(p)
    p.add_argument("--base-tilt-deg", default="0,0", help="ROLL,PITCH of the base in the world [deg]")
    p.add_argument("--wrench", default=None, help="external wrench Px,Py,Pz,Wx,Wy,Wz at {S}, in {S0} [N, N m]")
    p.add_argument("--objective", default="min_sum_squares", choices=["min_sum_squares", "min_max_tension", "pretension"],
                   help="min_sum_squares (default), min_max_tension or pretension")
    p.add_argument("--pretension", type=finite_float("--pretension"), default=None, help="pretension for --objective pretension [N]")
    p.add_argument("--method", default=None, choices=["sqp", "compiled", "ipopt"], help=METHOD_HELP)
    p.add_argument("--nearest", action="store_true", help="for an infeasible target, print the nearest feasible solution")
    p.set_defaults(func=run)


def _enum(enum_cls: Any, text: str, option: str) -> Any:
    for member in enum_cls:
        if member.value == text:
            return member
    raise InputError(option, text, ", ".join(m.value for m in enum_cls))


def _target(args: argparse.Namespace) -> Any:
    from cauto_opt.analysis.ik import BendingTarget, ImuTiltTarget, PositionTarget

    given = [name for name, v in (("--theta/--phi", args.theta if args.theta is not None else args.phi),
                                  ("--imu-deg", args.imu_deg), ("--position-mm", args.position_mm)) if v is not None]  # fmt: skip
    if len(given) != 1:
        raise InputError("target", given or None, "exactly one of --theta/--phi, --imu-deg, --position-mm")
    if args.imu_deg is not None:
        roll, pitch = parse_floats(args.imu_deg, 2, "--imu-deg", "deg")
        return ImuTiltTarget(math.radians(roll), math.radians(pitch))
    if args.position_mm is not None:
        return PositionTarget(np.array(parse_floats(args.position_mm, 3, "--position-mm", "mm")) / _MM)
    if args.theta is None or args.phi is None:
        raise InputError("--theta/--phi", [args.theta, args.phi], "both --theta and --phi (deg)")
    # BendingTarget checks the same bound in rad (its message would give the value in rad): said here in deg
    from cauto_opt.analysis.ik.problem import THETA_INPUT_MAX_RAD

    if not 0.0 <= args.theta <= math.degrees(THETA_INPUT_MAX_RAD):
        raise InputError("--theta", args.theta, f"a bending angle in [0, {math.degrees(THETA_INPUT_MAX_RAD):g}] deg")
    return BendingTarget(math.radians(args.theta), math.radians(args.phi))


def result_to_dict(result: Any) -> dict[str, Any]:
    """The JSON document of an :class:`~cauto_opt.analysis.ik.IKResult` (mm and deg where named)."""
    from cauto_opt.model.bound import configuration_parts

    theta, phi, dl, dphi = configuration_parts(result.configuration)
    return {
        "configuration": {
            "theta_deg": math.degrees(theta),
            "phi_deg": math.degrees(phi),
            "dl_mm": dl * _MM,
            "dphi_deg": math.degrees(dphi),
        },
        "tensions_N": result.tensions_N,
        "tendon_lengths_mm": result.tendon_lengths_m * _MM,
        "servo_angles_deg": np.degrees(result.servo_angles_rad),
        "status": result.status.value,
        "binding": list(result.binding),
        "active": list(result.active),
        "nearest": result.nearest,
        "method": result.method.value,
    }


def _profile(bm: Any, coordinates: np.ndarray) -> tuple[str, np.ndarray]:
    """The model's ``--model`` text and joint profile at coordinates (``bm`` a bound model)."""
    return bm.spec, bm.model.joint_profile(coordinates)


def _check_forward_command(args: argparse.Namespace, design: Any) -> tuple[str, np.ndarray]:
    """The commanded servo angles [rad] or tendon lengths [m], checked against what the servos reach."""
    from cauto_opt.analysis.ik.slack_statics import COMMAND_TOL_RAD, commanded_length_limits_m
    from cauto_opt.model.servo import servo_angle_limits_rad

    n = design.n_tendons
    if args.forward_servo_deg is not None:
        option = "--forward-servo-deg"
        values = np.array(parse_floats(args.forward_servo_deg, n, option, "deg"))
        lo, hi = (math.degrees(a) for a in servo_angle_limits_rad(design))
        tol = math.degrees(COMMAND_TOL_RAD)
        if np.any(values < lo - tol) or np.any(values > hi + tol):
            raise InputError(option, args.forward_servo_deg, f"{n} servo angles in the servo range [{lo:g}, {hi:g}] deg")
        return "servo", np.radians(values)
    option = "--forward-lengths-mm"
    values = np.array(parse_floats(args.forward_lengths_mm, n, option, "mm"))
    lo_m, hi_m = commanded_length_limits_m(design)
    tol = COMMAND_TOL_RAD * design.spool_radius_m * _MM
    if np.any(values < lo_m * _MM - tol) or np.any(values > hi_m * _MM + tol):
        ranges = ", ".join(f"L{i + 1} in [{lo_m[i] * _MM:.4f}, {hi_m[i] * _MM:.4f}]" for i in range(n))
        raise InputError(option, args.forward_lengths_mm, f"tendon lengths the servos can command: {ranges} mm")
    return "lengths", values / _MM


def _run_forward(args: argparse.Namespace, bm: Any, load: Any) -> int:
    from cauto_opt.analysis.ik.slack_statics import forward_statics_from_servo_angles, forward_statics_slack
    from cauto_opt.model.bound import configuration_parts

    design = bm.design
    if args.forward_servo_deg is not None and args.forward_lengths_mm is not None:
        raise InputError("--forward-servo-deg/--forward-lengths-mm", None, "only one of them")
    if any(v is not None for v in (args.theta, args.phi, args.imu_deg, args.position_mm)):
        raise InputError("target", "given with a forward command", "either a target or a forward command, not both")
    kind, command = _check_forward_command(args, design)
    if kind == "servo":
        res = forward_statics_from_servo_angles(bm, command, load)
    else:
        res = forward_statics_slack(bm, command, load)
    theta, phi, dl, dphi = configuration_parts(res.configuration)
    data = {
        "configuration": {"theta_deg": math.degrees(theta), "phi_deg": math.degrees(phi), "dl_mm": dl * _MM,
                          "dphi_deg": math.degrees(dphi)},
        "tensions_N": res.tensions_N,
        "tendon_lengths_mm": res.tendon_lengths_m * _MM,
        "slack": res.slack,
        "status": res.status[()].value,
        "binding": list(res.binding_at()),
        "stable": bool(res.stable),
        "gravity": load.gravity_loads(design),
    }  # fmt: skip
    spec, profile = _profile(bm, res.coordinates)
    data["model"] = spec
    data["joint_profile"] = joint_profile_table(profile)
    conf = data["configuration"]
    rows = [
        *profile_rows(spec, profile),
        ("status", data["status"]),
        ("binding", ", ".join(data["binding"]) or "-"),
        ("stable", data["stable"]),
        ("theta_deg, phi_deg", [conf["theta_deg"], conf["phi_deg"]]),
        ("dl_mm, dphi_deg", [conf["dl_mm"], conf["dphi_deg"]]),
        ("tensions_N", data["tensions_N"]),
        ("tendon_lengths_mm", data["tendon_lengths_mm"]),
        ("slack", [bool(v) for v in res.slack]),
        ("gravity", gravity_text(data["gravity"])),
    ]
    emit(args, data, rows)
    return 0


def run(args: argparse.Namespace) -> int:
    from cauto_opt.analysis.ik import Method, Objective, ik_solver
    from cauto_opt.model.bound import bind_model
    from cauto_opt.model.statics import Load

    design = design_from_args(args)
    bm = bind_model(design)  # built once: the forward statics and the joint profile share it
    objective = _enum(Objective, args.objective, "--objective")
    method = None if args.method is None else _enum(Method, args.method, "--method")  # None: default_method
    roll, pitch = parse_floats(args.base_tilt_deg, 2, "--base-tilt-deg", "deg")
    wrench = None if args.wrench is None else parse_floats(args.wrench, 6, "--wrench", "N, N m")
    if wrench is not None:
        check_load_bounds(design, "--wrench", args.wrench, wrench[:3], wrench[3:])
    if args.no_gravity and args.imu_deg is not None:
        raise InputError("--no-gravity", True, "gravity with an --imu-deg target (an IMU target is the direction of gravity in {S})")
    load = Load.from_design(design, args.payload_kg, (math.radians(roll), math.radians(pitch)), wrench, gravity=not args.no_gravity)
    load.check_representable(design)
    if args.pretension is not None:
        check_load_bounds(design, "--pretension", args.pretension, [design.n_tendons * args.pretension])
    if args.forward_servo_deg is not None or args.forward_lengths_mm is not None:
        return _run_forward(args, bm, load)
    target = _target(args)
    solver = ik_solver(design, target.kind, objective, method)
    result = solver.solve(target, load, pretension_N=args.pretension, nearest=args.nearest)
    data = result_to_dict(result)
    data["gravity"] = load.gravity_loads(design)
    spec, profile = _profile(bm, result.coordinates)
    data["model"] = spec
    data["joint_profile"] = joint_profile_table(profile)
    conf = data["configuration"]
    rows = [
        *profile_rows(spec, profile),
        ("status", data["status"]),
        ("binding", ", ".join(data["binding"]) or "-"),
        ("theta_deg, phi_deg", [conf["theta_deg"], conf["phi_deg"]]),
        ("dl_mm, dphi_deg", [conf["dl_mm"], conf["dphi_deg"]]),
        ("tensions_N", data["tensions_N"]),
        ("tendon_lengths_mm", data["tendon_lengths_mm"]),
        ("servo_angles_deg", data["servo_angles_deg"]),
        ("active", ", ".join(data["active"]) or "-"),
        ("gravity", gravity_text(data["gravity"])),
    ]
    emit(args, data, rows)
    return 0
