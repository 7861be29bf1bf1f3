"""``cauto-opt design``: print the resolved design (SI; a valid design file)."""

from __future__ import annotations

import argparse

from cauto_opt.cli.common import add_common_arguments, design_from_args, emit
from cauto_opt.model.design import design_to_dict


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design",
        help="print the resolved design in SI units (JSON is a valid design file)",
        description="Print a preset or a design file resolved to every key, in SI units; the JSON output is itself "
        "a valid design file. Example: cauto-opt design --json > my_design.json",
    )
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    data = design_to_dict(design)
    rows = [(k, v) for k, v in data.items() if k != "sources"]
    emit(args, data, rows)
    return 0
