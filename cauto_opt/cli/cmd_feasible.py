"""``cauto-opt feasible``: wrench closure and wrench feasibility at one pose.

Example: ``cauto-opt feasible --theta 10 --phi 30 --payload-kg 0.8 --wrench-box 2,2,2,0.1,0.1,0.05 --json``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from typing import Any

from cauto_opt.analysis.wrench.problem import (
    THETA_INPUT_LIMIT_RAD,
    FeasibilityMethod,
    FeasibilitySettings,
    LoadCase,
    VertexModel,
)
from cauto_opt.cli.common import (
    PAYLOAD_ZERO_HELP,
    add_common_arguments,
    add_gravity_argument,
    design_from_args,
    emit,
    gravity_text,
    parse_floats,
)
from cauto_opt.errors import InputError
from cauto_opt.model.bound import configuration_parts

__all__ = ["APPROXIMATION_NOTE", "add_load_arguments", "load_cases_from_args", "parse_finite", "register", "settings_from_args"]

_MM = 1e3
#: Largest --theta accepted as input [deg] (beyond the design's limit the status is outside_workspace).
THETA_INPUT_LIMIT_DEG = math.degrees(THETA_INPUT_LIMIT_RAD)
#: How an approximate answer is labelled in every output.
APPROXIMATION_NOTE = ("linearised: the wrench box enters linearly about the nominal equilibrium (one linearisation, "
                      "not each vertex at its own equilibrium); error against the exact default in the README")
_BOX_HELP = "half-widths of a symmetric box of external wrenches at {S}, in {S0}: Px,Py,Pz [N],Wx,Wy,Wz [N m]"


def parse_finite(text: str | float | None, option: str, unit: str) -> float | None:
    """A finite float from a CLI value, or :class:`InputError` naming the option (None passes)."""
    if text is None:
        return None
    if isinstance(text, str):  # the one number grammar: ASCII digits, bounded length, no underflow to 0
        from cauto_opt.inputs import number_problem

        problem = number_problem(text)
        if problem is not None:
            raise InputError(option, text if len(text) <= 40 else f"{text[:20]}... ({len(text)} characters)",
                             f"{problem} ({unit})")  # fmt: skip
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise InputError(option, text, f"a number ({unit})") from None
    if not math.isfinite(v):
        raise InputError(option, text, f"a finite number ({unit}), not NaN or infinity")
    return v


def add_load_arguments(p: argparse.ArgumentParser, multiple_payloads: bool = False) -> None:
    """``--payload-kg``, ``--wrench-box``, tension limits and ``--method`` (shared with ``map``)."""
    if multiple_payloads:
        p.add_argument("--payload-kg", nargs="+", default=None,
                       help=f"carried mass(es) at the design's centre of mass [kg], one load case each; {PAYLOAD_ZERO_HELP}; "
                       "default the design's")  # fmt: skip
    else:
        p.add_argument("--payload-kg", default=None,
                       help=f"carried mass at the design's centre of mass [kg]; {PAYLOAD_ZERO_HELP}; default the design's")
    add_gravity_argument(p)
    p.add_argument("--wrench-box", default=None, help=_BOX_HELP)
    p.add_argument("--tension-min", default=None, help="smallest admissible tension [N] (default: the design's)")
    p.add_argument("--tension-max", default=None, help="largest admissible tension [N] (default: the design's)")
    p.add_argument("--method", default=FeasibilityMethod.CLOSED_FORM.value, choices=[m.value for m in FeasibilityMethod],
                   help="closed_form (default): zonotope certificate + exact enumeration LP; clarabel: the conic LP (reference)")  # fmt: skip
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--approximate", action="store_true",
                      help="APPROXIMATION: linearise the wrench box about the nominal equilibrium (faster; error in the README); "
                           "outputs are labelled approximate")  # fmt: skip
    mode.add_argument("--exact-vertices", action="store_true",
                      help="every vertex of the wrench box at its own equilibrium (the default; kept for compatibility)")


def _box(args: argparse.Namespace) -> tuple[float, ...]:
    if args.wrench_box is None:
        return (0.0,) * 6
    box = parse_floats(args.wrench_box, 6, "--wrench-box", "N and N m")
    if any(x < 0 for x in box):
        raise InputError("--wrench-box", args.wrench_box, "6 half-widths >= 0 (a symmetric box)")
    return box


def load_cases_from_args(args: argparse.Namespace) -> list[LoadCase]:
    """Load cases from ``--payload-kg`` (one or several) and ``--wrench-box``."""
    box = _box(args)
    raw = args.payload_kg
    payloads: Sequence[str | None] = [None] if raw is None else ([raw] if isinstance(raw, str) else list(raw))
    gravity = not getattr(args, "no_gravity", False)
    cases = []
    for text in payloads:
        m = parse_finite(text, "--payload-kg", "kg")
        name = ("design mass" if m is None else f"{m:g} kg") + ("" if gravity else ", no gravity")
        cases.append(LoadCase(payload_kg=m, wrench_box=box, name=name, gravity=gravity))
    return cases


def settings_from_args(args: argparse.Namespace) -> FeasibilitySettings:
    """Tension limits and method from the CLI options."""
    return FeasibilitySettings(
        tension_min_N=parse_finite(args.tension_min, "--tension-min", "N"),
        tension_max_N=parse_finite(args.tension_max, "--tension-max", "N"),
        method=FeasibilityMethod(args.method),
        vertex_model=VertexModel.LINEARISED if getattr(args, "approximate", False) else VertexModel.EXACT,
    )


def _limit_value(design: Any, kind: str) -> str:
    return {"tension min": f"{design.tension_min_N:g} N", "tension max": f"{design.tension_max_N:g} N",
            "tendon length min": f"{_MM * design.tendon_length_min_m:g} mm",
            "tendon length max": f"{_MM * design.tendon_length_max_m:g} mm",
            "bending limit": f"{design.bending_angle_max_deg:g} deg"}.get(kind, "")  # fmt: skip


def reason(design: Any, r: Any) -> str:
    """One sentence on the verdict: for an infeasible pose, which limits cannot all hold and by how much."""
    from cauto_opt.analysis.wrench.labels import binding_label
    from cauto_opt.analysis.wrench.problem import FeasibilityStatus

    if r.status is FeasibilityStatus.OUTSIDE_WORKSPACE:
        return f"theta beyond the bending limit ({design.bending_angle_max_deg:g} deg)"
    if r.status is FeasibilityStatus.NO_WRENCH_CLOSURE:
        return "no wrench closure: the tendons cannot pull in every direction the load needs"
    named = []
    for part in binding_label("+".join(r.binding)).split(" + ") if r.binding else []:
        kind = part.split(",")[0]
        value = _limit_value(design, kind)
        named.append(f"{part} ({value})" if value else part)
    limits = "; ".join(named) or "the limits"
    margin = float(r.tension_margin_N)
    if r.feasible:
        return f"held; the closest limits: {limits}, {margin:.3g} N of tension margin"
    if not r.tension_margin_exact:
        return (f"no tensions hold every wrench of the set within: {limits} (short by about {-margin:.3g} N of tension "
                "margin: an estimate, its equilibrium taken at tensions clipped to their limits)")  # fmt: skip
    return f"no tensions hold every wrench of the set within: {limits} (short by {-margin:.3g} N of tension margin)"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "feasible",
        help="wrench closure and wrench feasibility at one pose (tensions within limits)",
        description="Whether the tendons can hold a pose under the carried mass and a set of external wrenches "
        "(every vertex of the --wrench-box at its own equilibrium, exact by default; --approximate linearises): "
        "verdict, tension and capacity margins, and the limits that bind.",
        epilog="Example: cauto-opt feasible --theta 10 --phi 30 --payload-kg 0.8 --wrench-box 2,2,2,0.1,0.1,0.05 --json",
    )
    add_common_arguments(p)
    p.add_argument("--theta", required=True, help="bending angle [deg]")
    p.add_argument("--phi", required=True, help="bending direction [deg]")
    add_load_arguments(p)
    p.set_defaults(func=run)


def _tension_rows(tensions_N: Sequence[float], lengths_mm: Sequence[float], lo: float, hi: float) -> list[tuple[str, object]]:
    """The table rows of the reported tensions and lengths; where no tensions hold the nominal load
    (the JSON then has nulls) the table says so instead of printing NaN."""
    if all(math.isfinite(float(t)) for t in tensions_N):
        return [("tensions [N]", list(tensions_N)), ("tendon lengths [mm]", list(lengths_mm))]
    return [("tensions [N]", f"none hold: no tensions within [{lo:g}, {hi:g}] N and the length limits hold "
                             "the nominal load here (see why)"),
            ("tendon lengths [mm]", "- (no tensions hold)")]  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from cauto_opt.analysis.wrench.feasibility import wrench_feasibility  # loads the solvers

    design = design_from_args(args)
    theta = parse_finite(args.theta, "--theta", "deg")
    phi = parse_finite(args.phi, "--phi", "deg")
    if theta is None or not 0.0 <= theta < THETA_INPUT_LIMIT_DEG:
        raise InputError("--theta", args.theta, f"a bending angle in [0, {THETA_INPUT_LIMIT_DEG:g}) deg")
    (case,) = load_cases_from_args(args)
    settings = settings_from_args(args)
    r = wrench_feasibility(design, math.radians(theta), math.radians(phi or 0.0), case, settings)
    _, _, dl, dphi = configuration_parts(r.configuration)
    lo, hi, _ = settings.limits(design)
    approx = settings.vertex_model is not VertexModel.EXACT
    # An approximation never prints under the names the README defines (tension_margin_N, capacity_margin).
    suffix = "_approximate" if approx else ""
    data = {
        "feasible" + suffix: r.feasible,
        "approximation": APPROXIMATION_NOTE if approx else None,
        "wrench_closure": r.wrench_closure,
        "capacity_margin" + suffix: r.capacity_margin,
        "tension_margin_N" + suffix: r.tension_margin_N,
        "tension_margin_exact": r.tension_margin_exact,
        "binding": list(r.binding),
        "tensions_N": list(r.tensions_N),
        "tendon_lengths_mm": [_MM * x for x in r.tendon_lengths_m],
        "active": list(r.active),
        "limiting_facet": list(r.limiting_facet),
        "stroke_limited": r.stroke_limited,
        "status": r.status.value,
        "tension_source": r.tension_source.value,
        "worst_wrench": None if approx else list(r.worst_wrench),
        "configuration": {
            "theta_deg": theta,
            "phi_deg": phi,
            "dl_mm": _MM * dl,
            "dphi_deg": math.degrees(dphi),
        },
        "load": {"payload_kg": case.mass_kg(design), "gravity": case.nominal_load(design).gravity_loads(design),
                 "wrench_box": list(case.wrench_box), "tension_limits_N": [lo, hi],
                 "tendon_length_limits_mm": [_MM * design.tendon_length_min_m, _MM * design.tendon_length_max_m],
                 "bending_angle_max_deg": design.bending_angle_max_deg,
                 "vertex_model": settings.vertex_model.value, "method": settings.method.value},
        "units": {"capacity_margin" + suffix: "N m (bending moment; tension limits only)", "tension_margin_N" + suffix: "N",
                  "tensions_N": "N", "tendon_lengths_mm": "mm", "worst_wrench": "N, N m (Px,Py,Pz,Wx,Wy,Wz)"},
        "meaning": {"tension_margin_exact": "false where no tensions satisfy every limit for some vertex (an infeasible pose) "
                                            "or its equilibrium did not converge: the margin is then an estimate, its "
                                            "equilibrium taken at tensions clipped to their limits",
                    "active": "limits active at the reported (minimum sum of squares) tensions",
                    "binding": "limits that set the tension margin (at the worst vertex of the wrench set)",
                    "worst_wrench": "the external wrench of the box vertex with the smallest tension margin",
                    "limiting_facet": "tension limits of the available-set facet that sets the capacity margin"},
    }
    data["why"] = reason(design, r)
    tag = " (APPROXIMATE: linearised)" if approx else ""
    rows = [
        ("status" + tag, r.status.value),
        ("feasible" + tag, r.feasible),
        ("wrench_closure", r.wrench_closure),
        ("capacity_margin [N m]" + tag, r.capacity_margin),
        ("tension_margin [N]" + tag, r.tension_margin_N),
        ("why", data["why"]),
        ("binding (sets the margin)", ", ".join(r.binding) or "-"),
        *_tension_rows(r.tensions_N, data["tendon_lengths_mm"], lo, hi),
        ("active at these tensions", ", ".join(r.active) or "-"),
        ("limiting facet", ", ".join(r.limiting_facet) or "-"),
        ("dl [mm], dphi [deg]", [data["configuration"]["dl_mm"], data["configuration"]["dphi_deg"]]),
        ("gravity", gravity_text(data["load"]["gravity"])),
    ]
    emit(args, data, rows)
    return 0
