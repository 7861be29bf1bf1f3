"""``cauto-opt workspace``: geometric workspace metrics and the paper's Fig. 5."""

from __future__ import annotations

import argparse

from cauto_opt.analysis.workspace import DEFAULT_N_PHI, DEFAULT_N_THETA, geometric_workspace
from cauto_opt.cli.common import (
    add_common_arguments,
    check_elongation_mm,
    design_from_args,
    emit,
    finite_float,
    mathtext_safe,
)

_MM = 1e3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "workspace",
        help="reachable workspace of the endpoint (paper Fig. 5)",
        description="Reachable workspace of the endpoint over the bending angle and direction at one backbone "
        "elongation: area, extent, tendon length range; --plot draws Fig. 5. An elongation whose straight pose "
        "already breaks a tendon-length limit has an empty workspace: the answer says so (empty: true, with the "
        "reason and the elongations that are not empty) and exits 0. "
        "Example: cauto-opt workspace --json --plot fig5.png",
    )
    add_common_arguments(p)
    p.add_argument("--plot", default=None, help="write Fig. 5 (3D surface and top view) to FILE.png or FILE.svg")
    p.add_argument("--n-theta", type=int, default=DEFAULT_N_THETA, help="radial grid size")
    p.add_argument("--n-phi", type=int, default=DEFAULT_N_PHI, help="angular grid size")
    p.add_argument("--dl", type=finite_float("--dl"), default=0.0, help="backbone elongation [mm]")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    design = design_from_args(args)
    check_elongation_mm(design, "--dl", args.dl)
    if args.plot:
        from cauto_opt.analysis.workspace_plot import check_figure_path

        check_figure_path(args.plot)
    ws = geometric_workspace(design, n_theta=args.n_theta, n_phi=args.n_phi, dl=args.dl / _MM)
    data = ws.metrics()
    if ws.empty:
        # an empty answer to a valid question (exit 0): said first, and no figure of the reachable set is
        # printed as if there were one
        if args.plot:
            data["plot"] = None
        rows = [("empty", f"yes: {ws.empty_reason}"), ("dl_mm", data["dl_mm"])]
        if args.plot:
            rows.append(("plot", f"not written ({args.plot}): the workspace is empty"))
        emit(args, data, rows)
        return 0
    if args.plot:
        from cauto_opt.analysis.workspace_plot import plot_workspace

        data["plot"] = str(plot_workspace(ws, args.plot, title=f"Workspace of '{mathtext_safe(design.name)}'"))
    emit(args, data, [(k, v) for k, v in data.items() if k != "empty_reason"])
    return 0
