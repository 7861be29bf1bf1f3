"""``cauto-opt calibrate``: fit a design to logs; ``cauto-opt calibrate plan``: an excitation trajectory.

::

    cauto-opt calibrate LOG.csv [LOG2.csv ...] [--design D] [--model M] --out calibrated.json
    cauto-opt calibrate plan --out excitation.csv [--imu-noise-deg 0.1] [--with-tensions]

Each mode has its own help (``calibrate plan --help``, ``calibrate LOG.csv --help``) listing its own
options; an option of the other mode is refused naming it (exit 2).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from cauto_opt.cli.common import add_common_arguments, design_from_args, emit, finite_float, to_jsonable
from cauto_opt.errors import InputError

#: Options of the fit alone (``calibrate LOG.csv ...``) and of the plan alone (``calibrate plan``), by
#: dest; ``--design``, ``--model``, ``--json``, ``--out``, ``--imu-noise-deg`` and ``--tension-noise-n``
#: belong to both. One parser reads them all; each mode refuses the other's (see :func:`_check_mode`).
_FIT_ONLY: dict[str, str] = {}
_PLAN_ONLY: dict[str, str] = {}
_FIT_USAGE = "cauto-opt calibrate LOG.csv [LOG.csv ...] --out calibrated.json [options]"
_PLAN_USAGE = "cauto-opt calibrate plan --out excitation.csv [options]"
_FIT_DESCRIPTION = ("Fit the design's stiffnesses (and, from the stops, the first mode's damping) to logs of held "
                    "poses: servo commands, IMU and optionally load cells, in the twin replay's log.csv format. "
                    "Writes the calibrated design, a report JSON and a residual plot. 'cauto-opt calibrate plan' "
                    "instead writes an excitation trajectory to run and log first (its options: cauto-opt "
                    "calibrate plan --help).")  # fmt: skip
_FIT_EPILOG = ("Example: cauto-opt calibrate log.csv --design larmbot --fix torsional_stiffness_Nm_per_rad "
               "--out calibrated.json (log.csv: the board's or the twin replay's log of cauto-opt calibrate plan's "
               "trajectory)")  # fmt: skip
_PLAN_DESCRIPTION = ("Write an excitation trajectory for calibration: a servo CSV of held poses in --directions "
                     "directions (each hold long enough for the sway to decay), and print the standard error each "
                     "stiffness would have when it is run and logged with the given IMU (and load cells), or what "
                     "plan would determine it. Run it on the board or in the twin, then fit with cauto-opt "
                     "calibrate LOG.csv (its options: cauto-opt calibrate LOG.csv --help).")  # fmt: skip
_PLAN_EPILOG = "Example: cauto-opt calibrate plan --out excitation.csv --directions 4 --with-tensions --json"


class _Store(argparse.Action):
    """``store`` that also notes the option was given (a mode refuses the other mode's options)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        setattr(namespace, self.dest, values)
        _note_given(namespace, self.option_strings[0], values)


class _Flag(argparse.Action):
    """``store_true`` that also notes the option was given."""

    def __init__(self, option_strings: list[str], dest: str, default: Any = False, required: bool = False,
                 help: str | None = None) -> None:  # fmt: skip
        super().__init__(option_strings, dest, nargs=0, const=True, default=default, required=required, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        setattr(namespace, self.dest, True)
        _note_given(namespace, self.option_strings[0], True)


def _note_given(namespace: argparse.Namespace, option: str, value: Any) -> None:
    given = dict(getattr(namespace, "calibrate_given", None) or {})
    given[option] = value
    namespace.calibrate_given = given


class _ModeHelp(argparse.Action):
    """``-h``: the plan's help after ``plan`` (``calibrate plan --help``), else the fit's."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, default: Any = argparse.SUPPRESS,
                 help: str | None = None, plan_parser: argparse.ArgumentParser | None = None) -> None:  # fmt: skip
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)
        self.plan_parser = plan_parser

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:  # fmt: skip
        inputs = getattr(namespace, "inputs", None) or []
        shown = self.plan_parser if inputs[:1] == ["plan"] and self.plan_parser is not None else parser
        shown.print_help()
        parser.exit()


def _option(parsers: list[argparse.ArgumentParser], only: dict[str, str] | None, *flags: str, **kwargs: Any) -> None:
    """Add an option to the real parser ``parsers[0]`` (which shows the fit's help, so a plan-only option is
    hidden there) and to the help views that follow; ``only`` is the mode table it belongs to, if one."""
    real, *views = parsers
    plan_only = only is _PLAN_ONLY
    flag = kwargs.pop("action", None) == "store_true"
    shown_help = kwargs.get("help")
    action = real.add_argument(*flags, action=_Flag if flag else _Store,
                               **{**kwargs, "help": argparse.SUPPRESS if plan_only else shown_help})  # fmt: skip
    if only is not None:
        only[action.dest] = flags[0]
    for view in views:
        view.add_argument(*flags, **({"action": "store_true"} if flag else {}), **kwargs)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate a design from logs (servo commands, IMU, tensions); 'calibrate plan' writes an excitation trajectory",
                       usage=_FIT_USAGE, description=_FIT_DESCRIPTION, epilog=_FIT_EPILOG, add_help=False)  # fmt: skip
    # the help of 'calibrate plan' (never parses: the real parser ``p`` reads both modes)
    plan = type(p)(prog="cauto-opt calibrate plan", usage=_PLAN_USAGE, description=_PLAN_DESCRIPTION, epilog=_PLAN_EPILOG)
    p.add_argument("-h", "--help", action=_ModeHelp, plan_parser=plan,
                   help="show this help and exit (cauto-opt calibrate plan --help: the plan's)")  # fmt: skip
    add_common_arguments(p)
    add_common_arguments(plan)
    p.add_argument("inputs", nargs="+", metavar="LOG.csv",
                   help="log CSVs (the twin replay's log.csv format, or recordings of cauto-opt stream --record); 'plan' instead writes an excitation trajectory")  # fmt: skip
    p.add_argument("--out", required=True, help="calibrated design (.json)")
    plan.add_argument("--out", required=True, help="servo command CSV of the excitation trajectory (.csv)")
    both, fit_only, plan_only = [p, plan], [p], [p, plan]
    _option(fit_only, _FIT_ONLY, "--report", default=None, help="report JSON (default: OUT with .report.json)")
    _option(fit_only, _FIT_ONLY, "--plot", default=None, help="residual plot (.png/.svg; default: OUT with .residuals.png; 'none' to skip)")
    _option(both, None, "--imu-noise-deg", type=finite_float("--imu-noise-deg"), default=0.1,
            help="IMU noise per sample, RMS per axis [deg] (default 0.1)")  # fmt: skip
    _option(both, None, "--tension-noise-n", type=finite_float("--tension-noise-n"), default=0.05,
            help="load-cell noise per sample, RMS [N] (default 0.05)")  # fmt: skip
    _option(fit_only, _FIT_ONLY, "--no-tensions", action="store_true", help="ignore logged tensions (fit the IMU only)")
    _option(fit_only, _FIT_ONLY, "--fix", default=None, help="comma-separated parameter names held at the design's value")
    _option(fit_only, _FIT_ONLY, "--min-hold-s", type=finite_float("--min-hold-s"), default=1.0, help="shortest hold that counts [s] (default 1)")
    _option(fit_only, _FIT_ONLY, "--settle-s", type=finite_float("--settle-s"), default=0.3,
            help="samples skipped after a command change [s] (default 0.3)")  # fmt: skip
    _option(fit_only, _FIT_ONLY, "--gyro-quiet", type=finite_float("--gyro-quiet"), default=0.05,
            help="gyro magnitude below which a hold is quiet [rad/s]")  # fmt: skip
    _option(fit_only, _FIT_ONLY, "--no-dynamics", action="store_true", help="skip the first-mode identification from the stops")
    _option(plan_only, _PLAN_ONLY, "--directions", type=int, default=8, help="directions of the held poses (default 8)")
    _option(plan_only, _PLAN_ONLY, "--radius-fraction", type=finite_float("--radius-fraction"), default=0.8,
            help="outer poses at this fraction of the bending limit (default 0.8)")  # fmt: skip
    _option(plan_only, _PLAN_ONLY, "--hold-s", type=finite_float("--hold-s"), default=None,
            help="hold duration [s] (default: sway decay to 1 %% + window)")  # fmt: skip
    _option(plan_only, _PLAN_ONLY, "--window-s", type=finite_float("--window-s"), default=1.0, help="quiet samples per hold [s] (default 1)")
    _option(plan_only, _PLAN_ONLY, "--imu-rate-hz", type=finite_float("--imu-rate-hz"), default=100.0,
            help="IMU sample rate for the expected errors [Hz] (default 100)")  # fmt: skip
    _option(plan_only, _PLAN_ONLY, "--with-tensions", action="store_true", help="expected errors with load cells")
    _option(plan_only, _PLAN_ONLY, "--rate", type=finite_float("--rate"), default=50.0, help="command rate [Hz] (default 50)")
    p.set_defaults(func=run, calibrate_given=None)


def _check_mode(args: argparse.Namespace, is_plan: bool) -> None:
    """Refuse an option of the other mode, naming it (exit 2)."""
    given = getattr(args, "calibrate_given", None) or {}
    wrong = _FIT_ONLY if is_plan else _PLAN_ONLY
    for option, value in given.items():
        if option in wrong.values():
            where = ("only when fitting logs (cauto-opt calibrate LOG.csv ... {o}), not with 'plan'; the plan's options: "
                     "cauto-opt calibrate plan --help") if is_plan else \
                    ("only with 'plan' (cauto-opt calibrate plan ... {o}), not when fitting logs; the fit's options: "
                     "cauto-opt calibrate LOG.csv --help")  # fmt: skip
            raise InputError(option, value, where.format(o=option))


def _side_path(out: Path, given: str | None, suffix: str) -> Path | None:
    if given is not None:
        return None if given.lower() == "none" else Path(given)
    return out.with_name(out.stem + suffix)


def run(args: argparse.Namespace) -> int:
    from cauto_opt.drive.formats import check_output_file

    if args.inputs[0] == "plan":
        if len(args.inputs) > 1:
            raise InputError("plan", " ".join(args.inputs[1:]), "no further arguments after 'plan'")
        _check_mode(args, is_plan=True)
        return run_plan(args)
    _check_mode(args, is_plan=False)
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
    # where each log came from: the provenance header of a recording (design hash, firmware, port, start time)
    report["inputs"] = [{"file": lg.source, "recording": lg.is_recording, "provenance": lg.provenance_dict()}
                        for lg in res.extras["logs"]]  # fmt: skip
    recorded = [lg for lg in res.extras["logs"] if lg.provenance]
    if recorded:
        src = dict(calibrated.sources)
        src["calibration_inputs"] = "; ".join(
            f"{Path(lg.source).name}: " + ", ".join(f"{k} {v}" for k, v in lg.provenance) for lg in recorded)
        calibrated = calibrated.replace(sources=src)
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
    from cauto_opt.calibration.advice import advise, check_noise
    from cauto_opt.calibration.calibrate import expected_errors
    from cauto_opt.calibration.plan import PlanSettings, excitation_plan, write_plan_csv
    from cauto_opt.calibration.problem import NoiseModel

    noise = check_noise(NoiseModel(args.imu_noise_deg, args.tension_noise_n))  # before any planning
    settings = PlanSettings(directions=args.directions, radius_fraction=args.radius_fraction, window_s=args.window_s,
                            hold_s=args.hold_s, rate_hz=args.rate)  # fmt: skip
    plan = excitation_plan(design, settings)
    samples = max(1, int(round((plan.hold_s - plan.settle_s) * args.imu_rate_hz)))
    exp = expected_errors(design, plan.hold_commands_rad, samples, noise, args.with_tensions)
    det = advise(design, settings, plan, samples, args.imu_rate_hz, noise, args.with_tensions)  # checks the IMU rate
    write_plan_csv(out, design, plan)  # once every value is checked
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
