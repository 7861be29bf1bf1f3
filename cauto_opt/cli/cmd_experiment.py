"""``cauto-opt experiment``: the paper's experiment (Figs. 8-12, Table 3) from a recording.

::

    cauto-opt experiment RECORDING.csv --out DIR [--design D] [--model M] [--accel-window-s 0.05] [--no-twin] [--json]

Writes into DIR the five figures (``fig08_bending_xy.png`` .. ``fig12_power.png``), Table 3 beside
the model's and the twin's prediction of the same commands (``table3.md``, ``table3.csv``) and a
JSON summary (``experiment.json``); prints Table 3.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cauto_opt.cli.common import add_common_arguments, design_from_args, emit, finite_float
from cauto_opt.errors import InputError

_DESCRIPTION = ("Draw the paper's experiment from a recording (cauto-opt stream --record, or any calibration log): "
                "bending about x and y (Fig. 8), bending angle theta and torsion delta-phi (Fig. 9), the IMU points "
                "against the model's workspace border (Fig. 10), the angular accelerations alpha_theta and alpha_z "
                "from the differentiated gyro (Fig. 11) and the power (Fig. 12), and write Table 3 (largest angles, "
                "accelerations and power) beside the paper's values, the model's quasi-static prediction and the "
                "twin's replay of the same commands, with the differences.")  # fmt: skip
_EPILOG = ("Example: cauto-opt stream --port sim --joystick experiment --record exp.csv && "
           "cauto-opt experiment exp.csv --out results/experiment")  # fmt: skip


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="the paper's experiment (Figs. 8-12, Table 3) from a recording, beside the model and the twin",
                       description=_DESCRIPTION, epilog=_EPILOG)  # fmt: skip
    add_common_arguments(p)
    p.add_argument("recording", metavar="RECORDING.csv", help="recording CSV (calibration log format with the sensing columns and a provenance header)")
    p.add_argument("--out", required=True, help="output directory (figures, table3.md/.csv, experiment.json)")
    p.add_argument("--accel-window-s", type=finite_float("--accel-window-s"), default=0.05,
                   help="Savitzky-Golay window differentiating the gyro [s] (default 0.05; order 2)")  # fmt: skip
    p.add_argument("--no-twin", action="store_true", help="skip the twin's replay (the model's prediction only)")
    p.add_argument("--no-figures", action="store_true", help="write the tables and the summary only")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cauto_opt.cli.common import check_output_path
    from cauto_opt.experiment.signals import DerivativeFilter

    flt = DerivativeFilter(args.accel_window_s)
    src = Path(args.recording)
    if not src.is_file():
        raise InputError("RECORDING", args.recording, "an existing recording CSV file")
    out = check_output_path("--out", args.out, "dir")
    design = design_from_args(args)
    from cauto_opt.experiment.analysis import analyse_recording
    from cauto_opt.experiment.tables import row_cells, write_outputs

    res = analyse_recording(design, src, flt, twin=not args.no_twin)
    files = write_outputs(res, out, figures=not args.no_figures)
    data = {**res.summary(), "files": {"table_md": str(files["table_md"]), "table_csv": str(files["table_csv"]),
                                       "summary_json": str(files["summary_json"]),
                                       "figures": {k: str(v) for k, v in files["figures"].items()}}}  # fmt: skip
    rows: list[tuple[str, object]] = [("recording", res.source), ("samples", f"{res.samples} at {res.sample_rate_hz:.4g} Hz"
                                      + (f", {res.lost_samples} lost" if res.lost_samples else ""))]  # fmt: skip
    for r in res.table:
        c = row_cells(r)
        rows.append((f"{r.quantity} [{r.unit}]", f"recording {c[3] or '-'}, model {c[4] or '-'}, twin {c[5] or '-'} (paper {c[2]})"))
    rows.append(("acceleration filter", res.filter_text))
    rows += [("note", n) for n in res.notes]
    rows.append(("written", str(out)))
    emit(args, data, rows)
    return 0
