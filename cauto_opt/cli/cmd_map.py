"""``cauto-opt map``: tension-feasibility maps over the workspace (CSV, polar heat maps PNG + SVG).

Example: ``cauto-opt map --payload-kg 0.8 3 --wrench-box 2,2,2,0.1,0.1,0.05 --out results/wrench``.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from cauto_opt.analysis.wrench.problem import DEFAULT_PHI_STEP_RAD, DEFAULT_THETA_STEP_RAD, check_map_steps
from cauto_opt.cli.cmd_feasible import add_load_arguments, load_cases_from_args, parse_finite, settings_from_args
from cauto_opt.cli.common import add_common_arguments, design_from_args, emit, gravity_text, to_jsonable
from cauto_opt.errors import InputError
from cauto_opt.progress import Progress

__all__ = ["binding_rows", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "map",
        help="tension-feasibility maps and wrench-feasible workspace metrics",
        description="Feasibility over the whole workspace for one or more carried masses (every one must hold): "
        "CSV of every pose, the feasible border per direction, polar maps of the verdict, margins and tensions, "
        "and the limit that binds in each direction.",
        epilog="Example: cauto-opt map --payload-kg 0.8 5 --wrench-box 2,2,2,0.2,0.2,0.1 --out results/maps",
    )
    add_common_arguments(p)
    add_load_arguments(p, multiple_payloads=True)
    p.add_argument("--theta-step", default=str(math.degrees(DEFAULT_THETA_STEP_RAD)), help="largest theta step [deg] (default 0.5)")
    p.add_argument("--phi-step", default=str(math.degrees(DEFAULT_PHI_STEP_RAD)), help="largest phi step [deg] (default 2)")
    p.add_argument("--out", required=True, help="output directory (created): wrench_map.csv, wrench_boundary.csv, wrench_*.png/.svg, wrench_summary.json")
    p.add_argument("--no-plots", action="store_true", help="write the CSV and summary only")
    p.set_defaults(func=run)


_OUT_ALLOWED = "a writable directory (created if missing)"


def _writable_directory(text: str) -> Path:
    """Create ``--out`` now and check that a file can be written in it (before any computation)."""
    if not text or not str(text).strip():
        raise InputError("--out", text, _OUT_ALLOWED + ", not empty")
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise InputError("--out", str(out), _OUT_ALLOWED + " (it exists as a file)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write_test_"):
            pass
    except OSError as e:
        raise InputError("--out", str(out), f"{_OUT_ALLOWED} ({e.strerror or e})") from None
    return out


def run(args: argparse.Namespace) -> int:
    from cauto_opt.analysis.wrench.maps import wrench_feasible_workspace, write_map_csv  # loads the solvers

    design = design_from_args(args)
    cases = load_cases_from_args(args)
    settings = settings_from_args(args)
    settings.limits(design)  # validate before any work
    theta_step = parse_finite(args.theta_step, "--theta-step", "deg")
    phi_step = parse_finite(args.phi_step, "--phi-step", "deg")
    # the library's bounds of the steps, stated in the options' deg (the analysis states them in rad)
    theta_step_rad, phi_step_rad = check_map_steps(design, theta_step, phi_step, "deg", ("theta_step", "phi_step"))
    out = _writable_directory(args.out)
    t0 = time.perf_counter()
    ws = wrench_feasible_workspace(design, cases, theta_step_rad, phi_step_rad, settings,
                                   progress=Progress("map", 0))  # fmt: skip
    elapsed = time.perf_counter() - t0
    files = [str(p) for p in write_map_csv(ws, out)]
    if not args.no_plots:
        from cauto_opt.analysis.wrench.plots import plot_binding_limits, plot_wrench_maps

        title = f"{design.name}, {' + '.join(c.name for c in cases)}: "
        files += [str(p) for p in plot_wrench_maps(ws, out, title=title)]
        files += [str(p) for p in plot_binding_limits(ws, out, title=f"{design.name}: ")]  # why each direction stops
    gravity = [c.nominal_load(design).gravity_loads(design) for c in cases]
    data = {**ws.metrics(), "gravity": gravity, "analysis_time_s": elapsed, "files": files}
    summary = out / "wrench_summary.json"
    summary.write_text(json.dumps(to_jsonable(data), indent=2) + "\n", encoding="utf-8")
    data["files"].append(str(summary))
    rows = [(k, v) for k, v in data.items() if k not in ("files", "gravity", "binding_directions")]
    rows += binding_rows(ws.binding_per_direction, [math.degrees(p) for p in ws.phi_rad])  # the full list: --json
    rows += [(f"gravity ({c.name})", gravity_text(g)) for c, g in zip(cases, gravity, strict=True)]
    rows += [("files", f"{len(data['files'])} in {out}")]
    emit(args, data, rows)
    return 0


#: Most φ ranges listed per binding limit in the text table (the rest are counted).
_RANGES_SHOWN = 4


def _limit_family(label: str) -> tuple[str, int | None]:
    """``"tension_min[3]"`` -> ``("tension_min", 3)``; ``"bending_limit"`` -> ``("bending_limit", None)``."""
    name, _bracket, rest = label.partition("[")
    index = rest.rstrip("]")
    return name, int(index) if index.isdigit() else None


def _phi_ranges(hits: list[bool], phi_deg: list[float]) -> list[str]:
    """Contiguous runs of the directions where ``hits`` is true, as ``"a-b"`` [deg] (runs wrap at 360)."""
    n = len(hits)
    if all(hits):
        return ["all"]
    start = next(i for i in range(n) if not hits[i])  # begin after a miss: no run is split at index 0
    runs: list[tuple[int, int]] = []
    for k in range(1, n + 1):
        i = (start + k) % n
        if hits[i]:
            if runs and runs[-1][1] == (i - 1) % n and hits[(i - 1) % n]:
                runs[-1] = (runs[-1][0], i)
            else:
                runs.append((i, i))
    return [f"{phi_deg[a]:.4g}" if a == b else f"{phi_deg[a]:.4g}-{phi_deg[b]:.4g}" for a, b in sorted(runs)]


def binding_rows(labels: tuple[str, ...] | list[str], phi_deg: list[float]) -> list[tuple[str, str]]:
    """Text summary of what stops each direction: per limit (tendon indices pooled), how many
    directions it binds, for which tendons, and their φ ranges. A direction stopped by a tie counts
    for every limit of the tie; the full per-direction list is the JSON's ``binding_directions``."""
    n = len(labels)
    families: dict[str, tuple[list[bool], set[int]]] = {}
    for i, label in enumerate(labels):
        for part in (label or "unknown").split("+"):
            name, index = _limit_family(part)
            hits, tendons = families.setdefault(name, ([False] * n, set()))
            hits[i] = True
            if index is not None:
                tendons.add(index)
    rows = []
    for name, (hits, tendons) in sorted(families.items(), key=lambda kv: (-sum(kv[1][0]), kv[0])):
        ranges = _phi_ranges(hits, phi_deg)
        shown = ", ".join(ranges[:_RANGES_SHOWN]) + (f" and {len(ranges) - _RANGES_SHOWN} more" if len(ranges) > _RANGES_SHOWN else "")
        who = f" (tendon{'s' if len(tendons) > 1 else ''} {', '.join(map(str, sorted(tendons)))})" if tendons else ""
        rows.append((f"binding: {name}", f"{sum(hits)} of {n} directions{who}; phi [deg] {shown}"))
    return rows or [("binding", "-")]
