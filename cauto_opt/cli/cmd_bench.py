"""``cauto-opt bench``: side-by-side speed measurements."""

from __future__ import annotations

import argparse

from cauto_opt.cli.common import add_common_arguments, design_from_args, emit


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="measure hot paths against the baseline a user would write (on the larmbot preset)",
        description="Side-by-side speed of the package's hot paths against a plain baseline, with agreement "
        "checks. Example: cauto-opt bench --quick --select ik_",
    )
    add_common_arguments(p)
    p.add_argument("--quick", action="store_true", help="smaller problem sizes")
    p.add_argument("--select", default=None, help="run only benchmarks whose name contains this text")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="also write the results with the date, git commit, machine and load to FILE (JSON), e.g. "
                   "docs/measured/bench.json, which the README's performance table is generated from "
                   "(cauto-opt docs render)")
    p.add_argument("--note", default=None, help="free text stored with --out, e.g. what else ran on the machine")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cauto_opt.bench import run_benchmarks

    design_from_args(args)  # validated; the benchmarks themselves measure the larmbot preset
    if args.out is not None:
        from cauto_opt.drive.formats import check_output_file

        check_output_file("--out", args.out, (".json",))
    from cauto_opt.progress import Progress

    if args.out is not None:
        from cauto_opt.report.measure import measurement_meta, write_json

        before = measurement_meta(f"cauto-opt bench{' --quick' if args.quick else ''}"
                                  f"{f' --select {args.select}' if args.select else ''} --out {args.out}", note=args.note)  # fmt: skip
    results = run_benchmarks(quick=args.quick, select=args.select, progress=Progress("bench", 0))
    if args.out is not None:
        write_json(args.out, {"meta": before.finished(), "quick": bool(args.quick), "select": args.select, "results": results})
    rows = [
        (name, f"ours {r['ours_us']:.3g} us  baseline {r['baseline_us']:.3g} us  x{r['speedup']:.3g}  agree={r['agree']}")
        for name, r in results.items()
    ]
    emit(args, results, rows)
    return 0
