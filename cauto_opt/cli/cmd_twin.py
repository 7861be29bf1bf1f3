"""``cauto-opt twin``: the MuJoCo digital twin (export, statics, modes, replay, errors)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from cauto_opt.cli.common import add_common_arguments, emit, finite_float, parse_floats, to_jsonable
from cauto_opt.errors import InputError
from cauto_opt.model.backbone import parse_model_spec
from cauto_opt.model.bound import configuration_parts
from cauto_opt.model.design import Design, load_design

_MM = 1e3


def _add_twin_options(p: argparse.ArgumentParser) -> None:
    add_common_arguments(p)
    p.add_argument("--vertebrae", type=int, default=None, metavar="N",
                   help="number of vertebra disks of the twin (default: the design's vertebra_count)")  # fmt: skip
    p.add_argument("--payload-kg", type=finite_float("--payload-kg"), default=None,
                   help="carried mass above {S} [kg] (default: the design's carried_mass_kg; 0 = none)")  # fmt: skip


def _with_model(design: Design, args: argparse.Namespace) -> Design:
    """``--model vertebrae[:N]`` sets the twin's vertebra count; the twin is always a vertebra chain."""
    spec = getattr(args, "model", None)
    if spec is None:
        return design
    name, count = parse_model_spec(spec, "--model")
    if name != "vertebrae":
        raise InputError("--model", spec, "vertebrae[:N]: the twin is a vertebra chain (its N sets the twin's disks)")
    return design if count is None else design.replace(vertebra_count=count)


def _design(args: argparse.Namespace) -> Design:
    # the design checks the vertebra count, the twin's model the payload (the error names the option)
    design = _with_model(load_design(args.design), args)
    if args.vertebrae is not None:
        design = design.replace(vertebra_count=int(args.vertebrae))
    return design


def _gravity(args: argparse.Namespace) -> tuple[float, float, float] | None:
    return (0.0, 0.0, 0.0) if getattr(args, "no_gravity", False) else None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("twin", help="MuJoCo digital twin: export MJCF, statics, modes, replay of servo CSVs",
                       description="An independent physics check of any design in MuJoCo: the vertebra chain with "
                       "spatial tendons and servo actuators.",
                       epilog="Example: cauto-opt trajectory --path experiment --csv exp.csv && cauto-opt twin replay exp.csv --out results/replay")
    tsub = p.add_subparsers(dest="twin_command", required=True, metavar="TWIN_COMMAND")

    e = tsub.add_parser("export", help="write the twin's MJCF (opens in MuJoCo's viewer: python -m mujoco.viewer --mjcf FILE)",
                        description="The twin's MJCF, standing at its neutral pretensioned pose: qpos0 and the keyframe 'neutral' "
                        "hold it, and the actuators servoN_angle_from_neutral_rad take the servo angle minus its neutral set "
                        "point [rad], so ctrl = 0 holds the pretension.",
                        epilog="Example: cauto-opt twin export --out torso.xml && python -m mujoco.viewer --mjcf torso.xml")  # fmt: skip
    _add_twin_options(e)
    e.add_argument("--out", required=True, help="output file (.xml)")
    e.add_argument("--pretension-n", type=finite_float("--pretension-n"), default=None,
                   help="tension per tendon of the neutral pose [N] (default 4 x tension_min_N)")  # fmt: skip
    e.set_defaults(func=run_export)

    s = tsub.add_parser("statics", help="static equilibrium in MuJoCo (Newton on generalised forces) vs the project's models",
                        description="The twin's static equilibrium under fixed tendon tensions (--tensions, servos off) or "
                        "held servo angles (--servo-deg), the carried mass and an optional wrench, solved by Newton on "
                        "the generalised forces; prints the pose, tensions and stability, and the tip position and "
                        "orientation error of each project model at the same load.",
                        epilog="Example: cauto-opt twin statics --tensions 4,0.5,0.5,0.5 --payload-kg 0.5 --json")  # fmt: skip
    _add_twin_options(s)
    s.add_argument("--tensions", default=None, help="fixed tendon tensions F1,...,Fn [N] (servos off)")
    s.add_argument("--servo-deg", default=None, help="servo angles A1,...,An [deg]: the servos hold the commanded lengths")
    s.add_argument("--wrench", default=None, help="external wrench Px,Py,Pz,Wx,Wy,Wz at {S}, in {S0} [N, N m]")
    s.add_argument("--no-gravity", action="store_true", help="no gravity (tendon loads and --wrench only)")
    s.set_defaults(func=run_statics)

    mo = tsub.add_parser("modes", help="linearised modes at an equilibrium: frequency, damping ratio, shape",
                         description="The twin linearised at an equilibrium (default: the servos hold the straight torso at "
                         "--pretension-n per tendon): natural frequency, damping ratio, node count and kind (bending, "
                         "torsion, axial) of its lowest modes.",
                         epilog="Example: cauto-opt twin modes --pretension-n 3 --count 4 --json")  # fmt: skip
    _add_twin_options(mo)
    mo.add_argument("--servo-deg", default=None, help="servo angles A1,...,An [deg] the servos hold")
    mo.add_argument("--tensions", default=None, help="fixed tensions F1,...,Fn [N] instead (servos off)")
    mo.add_argument("--pretension-n", type=finite_float("--pretension-n"), default=None,
                    help="default pose: servos hold the straight torso at this tension per tendon [N] (4 x tension_min_N)")  # fmt: skip
    mo.add_argument("--count", type=int, default=8, help="number of modes listed (default 8)")
    mo.set_defaults(func=run_modes)

    r = tsub.add_parser("replay", help="play a servo CSV (cauto-opt trajectory --csv) in the twin; log CSV, summary JSON, plots",
                        description="Play a servo command CSV (as written by cauto-opt trajectory --csv) in the twin, the "
                        "servos moving at their velocity limit: writes the 1 ms log (log.csv), summary.json (tracking "
                        "error, sway after each stop, slack, tension and servo power peaks) and the sway and tension plots.",
                        epilog="Example: cauto-opt twin replay exp.csv --out results/replay --settle-s 3")  # fmt: skip
    _add_twin_options(r)
    r.add_argument("servo_csv", metavar="SERVO.csv", help="servo command CSV: time_s, servoN_deg[, servoN_us]")
    r.add_argument("--out", required=True, metavar="DIR", help="output directory (created): log.csv, summary.json, sway.png, tensions.png")
    r.add_argument("--settle-s", type=finite_float("--settle-s"), default=None, help="simulated time after the last command [s] (default 2)")
    r.add_argument("--log-every", type=int, default=1, help="log every K-th 1 ms step (default 1)")
    r.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    r.add_argument("--plan-samples", type=int, default=None, metavar="K",
                   help="solve the quasi-static plan of the tracking error at K command instants at most (uniform stride; "
                        "default 2000, i.e. every command of a stream up to 20 s at 100 Hz); the plan dominates the run time")  # fmt: skip
    r.add_argument("--no-slew", action="store_true",
                   help="servo set points jump at every command (pure zero-order hold) instead of moving at the servo's velocity limit")  # fmt: skip
    r.set_defaults(func=run_replay)

    er = tsub.add_parser("errors", help="error maps: tip position and orientation error of each project model against the twin "
                         "over bending angle, direction and payload (CSV, PNG, SVG)",
                         description="Error maps of the project's backbone models against the twin: at every (bending "
                         "angle, direction) of a grid and every carried mass, the inverse statics' tendon tensions are "
                         "applied to the twin and to each model, and the distance and rotation between their {S} are "
                         "mapped (error_map.csv, summary.json, PNG/SVG maps); poses no tension can hold are marked.",
                         epilog="Example: cauto-opt twin errors --out results/errors --payload-kg 0 0.8 --theta-step 5 --phi-step 45")  # fmt: skip
    add_common_arguments(er)
    er.add_argument("--vertebrae", type=int, default=None, metavar="N",
                    help="number of vertebra disks of the twin and of the vertebrae model (default: the design's vertebra_count)")  # fmt: skip
    er.add_argument("--out", dest="out_dir", required=True, metavar="DIR", type=_dir_text("--out"),
                    help="output directory (created): error_map.csv, summary.json, tip_error.png/.svg, orientation_error.png/.svg")  # fmt: skip
    er.add_argument("--payload-kg", dest="payloads_kg", nargs="+", type=finite_float("--payload-kg"), default=None, metavar="M",
                    help="carried masses above {S} [kg] (default: 0 and the design's carried_mass_kg)")  # fmt: skip
    er.add_argument("--theta-step", type=finite_float("--theta-step"), default=None,
                    help="bending angle step [deg]; the grid runs from one step to bending_angle_max_deg (default 2.5)")  # fmt: skip
    er.add_argument("--phi-step", type=finite_float("--phi-step"), default=None, help="bending direction step [deg] (default 30)")
    er.add_argument("--no-gravity", action="store_true", help="no gravity: tendon loads alone (payloads then weigh nothing)")
    er.add_argument("--no-plots", action="store_true", help="skip the PNG/SVG maps")
    er.set_defaults(func=run_errors)


def _dir_text(option: str):
    """argparse ``type=`` of an output directory: a non-empty path (checked and created before computing)."""

    def conv(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{option} = {text!r}: expected a directory path")
        return text

    return conv


def run_export(args: argparse.Namespace) -> int:
    from cauto_opt.drive.formats import check_output_file
    from cauto_opt.twin.export import export_mjcf
    from cauto_opt.twin.mjcf import NEUTRAL_KEYFRAME, actuator_names, compile_model, twin_spec

    design = _design(args)
    out = check_output_file("--out", args.out, (".xml",))
    exported = export_mjcf(design, twin_spec(design, payload_kg=args.payload_kg), pretension_N=args.pretension_n)
    model = compile_model(exported.xml)
    Path(out).write_text(exported.xml, encoding="utf-8")
    nt = exported.neutral
    data = {"out": str(out), "vertebrae": design.vertebra_count, "bodies": int(model.nbody), "joints": int(model.njnt),
            "tendons": int(model.ntendon), "actuators": int(model.nu), "sensors": int(model.nsensor),
            "actuator_names": actuator_names(design, True), "keyframe": NEUTRAL_KEYFRAME,
            "pretension_N": nt.pretension_N, "neutral_servo_deg": np.degrees(nt.servo_angles_rad).tolist(),
            "neutral_set_point_lengths_mm": (1e3 * nt.set_point_lengths_m).tolist(), "neutral_tensions_N": nt.tensions_N.tolist(),
            "neutral_position_mm": (1e3 * nt.position_m).tolist(), "qpos0_offset_from_keyframe_rad": exported.qpos0_offset_rad}  # fmt: skip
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
        tensions = np.array(parse_floats(args.tensions, n, "--tensions", "N"))  # >= 0: the twin checks
    else:
        servo = np.radians(parse_floats(args.servo_deg, n, "--servo-deg", "deg"))
        if np.any(servo < 0.0) or np.any(servo > math.radians(design.servo_range_deg)):
            raise InputError("--servo-deg", args.servo_deg, f"angles in [0, {design.servo_range_deg:g}] deg")
    wrench = parse_floats(args.wrench, 6, "--wrench", "N and N m") if args.wrench else None
    gravity = _gravity(args)
    st = twin_statics(design, tensions=tensions, servo_angles_rad=servo, payload_kg=args.payload_kg, gravity_m_s2=gravity, wrench=wrench)
    load = project_load(design, args.payload_kg, gravity, wrench)
    models = compare_with_models(design, st, load)
    theta, phi, dl, dphi = configuration_parts(st.configuration)
    data = {
        "vertebrae": design.vertebra_count,
        "configuration": {"theta_deg": math.degrees(theta), "phi_deg": math.degrees(phi),
                          "dl_mm": _MM * dl, "dphi_deg": math.degrees(dphi)},  # fmt: skip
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


def run_modes(args: argparse.Namespace) -> int:
    from cauto_opt.twin.modes import twin_modes

    design = _design(args)
    n = design.n_tendons
    if args.servo_deg is not None and args.tensions is not None:
        raise InputError("--servo-deg", args.servo_deg, "either --servo-deg or --tensions, not both")
    if args.count < 1:
        raise InputError("--count", args.count, "an integer >= 1")
    servo = tensions = None
    if args.servo_deg is not None:
        servo = np.radians(parse_floats(args.servo_deg, n, "--servo-deg", "deg"))
        if np.any(servo < 0.0) or np.any(servo > math.radians(design.servo_range_deg)):
            raise InputError("--servo-deg", args.servo_deg, f"angles in [0, {design.servo_range_deg:g}] deg")
    if args.tensions is not None:
        tensions = np.array(parse_floats(args.tensions, n, "--tensions", "N"))  # >= 0: the twin checks
    if args.pretension_n is not None and not 0.0 <= args.pretension_n <= design.tension_max_N:
        raise InputError("--pretension-n", args.pretension_n, f"a tension in [0, tension_max_N = {design.tension_max_N:g}] N")
    res = twin_modes(design, servo_angles_rad=servo, tensions=tensions, pretension_N=args.pretension_n, payload_kg=args.payload_kg)
    st = res.equilibrium
    modes = [{"frequency_Hz": md.frequency_Hz, "damped_frequency_Hz": md.damped_frequency_Hz, "damping_ratio": md.damping_ratio,
              "kind": md.kind, "nodes": md.nodes, "energy_share": md.energy_share,
              "joint_bending": md.joint_bending, "tip_direction": md.tip_direction} for md in res.modes[: args.count]]  # fmt: skip
    data = {
        "vertebrae": design.vertebra_count,
        "servo_deg": None if res.servo_angles_rad is None else np.degrees(res.servo_angles_rad),
        "tensions_N": st.tensions,
        "position_mm": _MM * st.position,
        "stable": st.stable,
        "modes": modes,
        "overdamped_modes": res.overdamped,
    }
    if args.json:
        emit(args, to_jsonable(data))
    else:
        print(f"equilibrium: tensions {np.round(st.tensions, 3).tolist()} N, stable {st.stable}; "
              f"{res.overdamped} over-damped eigenvalues not listed")  # fmt: skip
        print(f"{'#':>2}  {'f [Hz]':>8}  {'zeta':>6}  {'nodes':>5}  kind")
        for i, md in enumerate(modes, start=1):
            print(f"{i:>2}  {md['frequency_Hz']:8.3f}  {md['damping_ratio']:6.3f}  {md['nodes']:>5}  {md['kind']}")
    return 0 if st.converged else 1


def run_replay(args: argparse.Namespace) -> int:
    import json

    from cauto_opt.twin.engine import SimulationError
    from cauto_opt.twin.replay import PLAN_MAX_SAMPLES, SETTLE_S, plot_replay, read_servo_csv, replay, write_log_csv

    design = _design(args)
    plan_samples = PLAN_MAX_SAMPLES if args.plan_samples is None else args.plan_samples  # replay checks both
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("--out", str(out), "a directory (created if missing), not a file")
    commands = read_servo_csv(design, args.servo_csv)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError("--out", str(out), f"a directory that can be created ({e.strerror or e})") from None
    settle = SETTLE_S if args.settle_s is None else args.settle_s
    try:
        result = replay(design, commands, payload_kg=args.payload_kg, settle_s=settle, log_every=args.log_every,
                        slew=not args.no_slew, plan_max_samples=plan_samples)  # fmt: skip
    except SimulationError as e:
        print(f"cauto-opt twin replay: {e}", file=sys.stderr)
        return 1
    files = {"log": str(write_log_csv(out / "log.csv", result))}
    if not args.no_plots:
        for p in plot_replay(result, design, out):
            files[p.stem] = str(p)
    summary = {**result.summary, "files": {**files, "summary": str(out / "summary.json")}}
    (out / "summary.json").write_text(json.dumps(to_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    if args.json:
        emit(args, to_jsonable(summary))
    else:
        tr = summary["tracking_error_mm"]
        rows = [("tracking_error_max_mm", tr["max"]), ("tracking_error_rms_mm", tr["rms"]),
                ("static_offset_mm", summary["static_offset_mm"])]  # fmt: skip
        for i, s in enumerate(summary["stops"], start=1):
            rows.append((f"stop{i}_at_s", s["start_s"]))
            rows.append((f"stop{i}_sway_mm", s["amplitude_mm"]))
            rows.append((f"stop{i}_sway_after_0.5s_mm", s["amplitude_after_0p5s_mm"]))
            rows.append((f"stop{i}_sway_Hz", s["frequency_Hz"]))
        rows += [("move_end_s", summary["move_end_s"]), ("slack_fraction_moving", summary["slack_fraction_moving"]),
                 ("slack_fraction_settling", "-" if summary["slack_fraction_settling"] is None else summary["slack_fraction_settling"]),
                 ("tension_peak_N", summary["tension_peak_N"]),
                 ("servo_power_peak_W", summary["servo_power_peak_W"]), ("realtime_factor", summary["realtime_factor"]),
                 ("out", str(out))]  # fmt: skip
        emit(args, summary, rows)
    return 0


def run_errors(args: argparse.Namespace) -> int:
    import json

    from cauto_opt.cli.common import check_output_path
    from cauto_opt.twin.error_maps import (
        DEFAULT_PHI_STEP_DEG,
        DEFAULT_THETA_STEP_DEG,
        error_map,
        error_map_grid,
        plot_error_map,
        write_error_map_csv,
    )

    design = _with_model(load_design(args.design), args)
    if args.vertebrae is not None:  # the design checks the count
        design = design.replace(vertebra_count=int(args.vertebrae))
    theta_step = DEFAULT_THETA_STEP_DEG if args.theta_step is None else args.theta_step
    phi_step = DEFAULT_PHI_STEP_DEG if args.phi_step is None else args.phi_step
    error_map_grid(design, args.payloads_kg, theta_step, phi_step)  # the steps and the grid's size, before --out is created
    out = check_output_path("--out", args.out_dir, "dir")
    emap = error_map(design, payloads_kg=args.payloads_kg, theta_step_deg=theta_step, phi_step_deg=phi_step, gravity_m_s2=_gravity(args))
    files = {"csv": str(write_error_map_csv(out / "error_map.csv", emap))}
    if not args.no_plots:
        for p in plot_error_map(emap, out):
            files[f"{p.stem}_{p.suffix.lstrip('.')}"] = str(p)
    summary = {**emap.summary(), "files": {**files, "summary": str(out / "summary.json")}}
    (out / "summary.json").write_text(json.dumps(to_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    if args.json:
        emit(args, to_jsonable(summary))
    else:
        rows: list[tuple[str, object]] = [("vertebrae", emap.vertebra_count), ("held_points", f"{summary['held_points']} of {summary['points']}")]
        for entry in summary["payloads"]:
            for name, m in entry["models"].items():
                if m is None:
                    continue
                key = f"{name}@{entry['payload_kg']:g}kg"
                rows.append((f"{key}_tip_error_max_mm", m["tip_error_max_mm"]))
                rows.append((f"{key}_orientation_error_max_deg", m["orientation_error_max_deg"]))
        rows.append(("out", str(out)))
        emit(args, summary, rows)
    return 0 if summary["twin_all_converged"] else 1
