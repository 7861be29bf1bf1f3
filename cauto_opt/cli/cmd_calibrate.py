"""``cauto-opt calibrate``: fit a design to logs; ``cauto-opt calibrate plan``: an excitation trajectory.

::

    cauto-opt calibrate LOG.csv [LOG2.csv ...] [--design D] [--model M] --out calibrated.json
    cauto-opt calibrate plan --out excitation.csv [--imu-noise-deg 0.1] [--with-tensions]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from cauto_opt.cli.common import add_common_arguments, design_from_args, emit, finite_float, to_jsonable
from cauto_opt.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate a design from logs (servo commands, IMU, tensions); 'calibrate plan' writes an excitation trajectory",
                       description="cauto-opt calibrate LOG.csv [LOG.csv ...] --out calibrated.json | cauto-opt calibrate plan --out excitation.csv",
                       epilog="Example: cauto-opt calibrate plan --out excitation.csv; (replay or run it, log) cauto-opt calibrate log.csv --out calibrated.json")  # fmt: skip
    add_common_arguments(p)
    p.add_argument("inputs", nargs="+", metavar="LOG.csv", help="log CSVs (the twin replay's log.csv format), or 'plan'")
    p.add_argument("--out", required=True, help="calibrated design (.json) or, for 'plan', the servo CSV (.csv)")
    p.add_argument("--report", default=None, help="report JSON (default: OUT with .report.json)")
    p.add_argument("--plot", default=None, help="residual plot (.png/.svg; default: OUT with .residuals.png; 'none' to skip)")
    p.add_argument("--imu-noise-deg", type=finite_float("--imu-noise-deg"), default=0.1, help="IMU noise per sample, RMS per axis [deg] (default 0.1)")
    p.add_argument("--tension-noise-n", type=finite_float("--tension-noise-n"), default=0.05, help="load-cell noise per sample, RMS [N] (default 0.05)")
    p.add_argument("--no-tensions", action="store_true", help="ignore logged tensions (fit the IMU only)")
    p.add_argument("--fix", default=None, help="comma-separated parameter names held at the design's value")
    p.add_argument("--min-hold-s", type=finite_float("--min-hold-s"), default=1.0, help="shortest hold that counts [s] (default 1)")
    p.add_argument("--settle-s", type=finite_float("--settle-s"), default=0.3, help="samples skipped after a command change [s] (default 0.3)")
    p.add_argument("--gyro-quiet", type=finite_float("--gyro-quiet"), default=0.05, help="gyro magnitude below which a hold is quiet [rad/s]")
    p.add_argument("--no-dynamics", action="store_true", help="skip the first-mode identification from the stops")
    # plan options
    p.add_argument("--directions", type=int, default=8, help="plan: directions of the held poses (default 8)")
    p.add_argument("--radius-fraction", type=finite_float("--radius-fraction"), default=0.8, help="plan: outer poses at this fraction of the bending limit")
    p.add_argument("--hold-s", type=finite_float("--hold-s"), default=None, help="plan: hold duration [s] (default: sway decay to 1 %% + window)")
    p.add_argument("--window-s", type=finite_float("--window-s"), default=1.0, help="plan: quiet samples per hold [s] (default 1)")
    p.add_argument("--imu-rate-hz", type=finite_float("--imu-rate-hz"), default=100.0, help="plan: IMU sample rate for the expected errors [Hz]")
    p.add_argument("--with-tensions", action="store_true", help="plan: expected errors with load cells")
    p.add_argument("--rate", type=finite_float("--rate"), default=50.0, help="plan: command rate [Hz] (default 50)")
    p.set_defaults(func=run)


def _side_path(out: Path, given: str | None, suffix: str) -> Path | None:
    if given is not None:
        return None if given.lower() == "none" else Path(given)
    return out.with_name(out.stem + suffix)


def run(args: argparse.Namespace) -> int:
    from cauto_opt.drive.formats import check_output_file

    if args.inputs[0] == "plan":
        if len(args.inputs) > 1:
            raise InputError("plan", " ".join(args.inputs[1:]), "no further arguments after 'plan'")
        return run_plan(args)
    for v, name in ((args.imu_noise_deg, "--imu-noise-deg"), (args.tension_noise_n, "--tension-noise-n")):
        if not v > 0:
            raise InputError(name, v, "a noise > 0")
    design = design_from_args(args)
    out = check_output_file("--out", args.out, (".json",))
    report_path = check_output_file("--report", _side_path(out, args.report, ".report.json"), (".json",))
    plot_path = _side_path(out, args.plot, ".residuals.png")
    if plot_path is not None:
        check_output_file("--plot", plot_path, (".png", ".svg"))
    from cauto_opt.calibration import HoldSettings, NoiseModel, calibrate_logs
    from cauto_opt.model.design import design_to_dict

    for f in args.inputs:
        if not Path(f).is_file():
            raise InputError("LOG", f, "an existing log CSV file")
    fix = tuple(x.strip() for x in (args.fix or "").split(",") if x.strip())
    res = calibrate_logs(design, list(args.inputs), NoiseModel(args.imu_noise_deg, args.tension_noise_n),
                         HoldSettings(args.min_hold_s, args.settle_s, args.gyro_quiet), use_tensions=None if not args.no_tensions else False,
                         fix=fix)  # fmt: skip
    calibrated = res.design
    report = res.report
    if not args.no_dynamics:
        from cauto_opt.calibration.dynamics import identify_first_mode

        dyn = identify_first_mode(calibrated, res.extras["logs"])
        report["dynamics"] = dyn.report
        if dyn.structural_damping_ratio is not None:
            files = ", ".join(Path(s).name for s in args.inputs)
            src = dict(calibrated.sources)
            se = f" (± {dyn.structural_damping_ratio_se:.2g})" if dyn.structural_damping_ratio_se is not None else ""
            src["structural_damping_ratio"] = (f"calibrated from {files}{se}: median over {dyn.report['structural_damping_ratio_stops']} "
                                               "stops, each mapped through the twin at its own pose")  # fmt: skip
            calibrated = calibrated.replace(structural_damping_ratio=dyn.structural_damping_ratio, sources=src)
    out.write_text(json.dumps(design_to_dict(calibrated), indent=2) + "\n", encoding="utf-8")
    report_path.write_text(json.dumps(to_jsonable(report), indent=2) + "\n", encoding="utf-8")
    if plot_path is not None:
        from cauto_opt.calibration.plot import plot_residuals

        plot_residuals(res, plot_path)
    data = {"design_file": str(out), "report_file": str(report_path), "plot_file": str(plot_path) if plot_path else None, **report}
    rows = [("holds", report["holds"]), ("tensions used", report["tensions_used"]),
            ("IMU residual RMS before/after [deg]", f"{report['residual_rms_before']['imu_deg']:.4g} / {report['residual_rms_after']['imu_deg']:.4g}")]  # fmt: skip
    if report["tensions_used"]:
        rows.append(("tension residual RMS before/after [N]",
                     f"{report['residual_rms_before']['tension_N']:.4g} / {report['residual_rms_after']['tension_N']:.4g}"))  # fmt: skip
    for prm in report["parameters"]:
        if prm["determined"]:
            rows.append((prm["name"], f"{prm['value']:.6g} ± {prm['standard_error']:.2g} (prior {prm['prior']:.6g})"))
        else:
            rows.append((prm["name"], f"not determined, prior {prm['prior']:.6g} kept"))
    if "dynamics" in report and report["dynamics"].get("frequency_Hz") is not None:
        dyn_r = report["dynamics"]
        rows.append(("first mode", f"{dyn_r['frequency_Hz']:.4g} Hz, damping ratio {dyn_r['damping_ratio']:.3g}"))
        if dyn_r.get("structural_damping_ratio") is not None:
            se = dyn_r["structural_damping_ratio_se"]
            rows.append(("structural_damping_ratio", f"{dyn_r['structural_damping_ratio']:.4g}" + (f" ± {se:.2g}" if se is not None else "")
                         + f" ({dyn_r['structural_damping_ratio_stops']} stops, {len(dyn_r['excluded_stops'])} excluded)"))  # fmt: skip
    rows.append(("design written", str(out)))
    emit(args, data, rows)
    return 0


def run_plan(args: argparse.Namespace) -> int:
    from cauto_opt.drive.formats import check_output_file

    design = design_from_args(args)
    out = check_output_file("--out", args.out, (".csv",))
    if not args.imu_noise_deg > 0:
        raise InputError("--imu-noise-deg", args.imu_noise_deg, "a noise > 0")
    if not (math.isfinite(args.imu_rate_hz) and args.imu_rate_hz > 0):
        raise InputError("--imu-rate-hz", args.imu_rate_hz, "a rate > 0 Hz")
    from cauto_opt.calibration.calibrate import expected_errors
    from cauto_opt.calibration.plan import PlanSettings, excitation_plan, write_plan_csv
    from cauto_opt.calibration.problem import NoiseModel

    settings = PlanSettings(directions=args.directions, radius_fraction=args.radius_fraction, window_s=args.window_s,
                            hold_s=args.hold_s, rate_hz=args.rate)  # fmt: skip
    plan = excitation_plan(design, settings)
    write_plan_csv(out, design, plan)
    samples = max(1, int(round((plan.hold_s - plan.settle_s) * args.imu_rate_hz)))
    noise = NoiseModel(args.imu_noise_deg, args.tension_noise_n)
    exp = expected_errors(design, plan.hold_commands_rad, samples, noise, args.with_tensions)
    from cauto_opt.calibration.advice import advise

    det = advise(design, settings, plan, samples, args.imu_rate_hz, noise, args.with_tensions)
    data = {"file": str(out), "duration_s": float(plan.time_s[-1]), "holds": int(plan.hold_commands_rad.shape[0]),
            "hold_s": plan.hold_s, "settle_s": plan.settle_s, "first_mode": plan.first_mode, "expected": exp,
            "determination": det}  # fmt: skip
    rows = [("file", str(out)), ("duration [s]", f"{plan.time_s[-1]:.1f}"), ("holds", data["holds"]),
            ("hold / settle [s]", f"{plan.hold_s:.2f} / {plan.settle_s:.2f}"),
            ("expected SE for", f"IMU {args.imu_noise_deg:g} deg RMS at {args.imu_rate_hz:g} Hz"
             + (f", tensions {args.tension_noise_n:g} N" if args.with_tensions else ", no load cells"))]  # fmt: skip
    for k in exp["standard_errors"]:
        rows.append((k, det["parameters"][k]["message"]))
    emit(args, data, rows)
    return 0
