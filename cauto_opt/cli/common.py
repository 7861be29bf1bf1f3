"""Shared pieces of the CLI: ``--design``/``--json`` options, parsing helpers and output."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.backbone import parse_model_spec
from cauto_opt.model.design import Design, load_design

__all__ = [
    "add_common_arguments",
    "add_model_argument",
    "apply_model_option",
    "joint_profile_table",
    "profile_rows",
    "tip_tilt_deg", "design_from_args", "emit", "limit_violations", "parse_floats", "to_jsonable"]


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--design NAME|FILE``, ``--model MODEL[:N]`` and ``--json`` to a subcommand parser."""
    parser.add_argument("--design", default="larmbot", help="preset name (larmbot) or design file (.json/.toml)")
    add_model_argument(parser)
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON")


def add_model_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--model MODEL[:N]`` (the backbone model; default: the design's ``backbone_model``)."""
    parser.add_argument(
        "--model",
        default=None,
        metavar="MODEL[:N]",
        help="backbone model: constant_curvature or vertebrae[:N] (N vertebrae); default: the design's backbone_model",
    )


def apply_model_option(design: Design, spec: str | None) -> Design:
    """The design with the backbone model of a ``--model`` value (``None``: unchanged)."""
    if spec is None:
        return design
    name, count = parse_model_spec(spec, "--model")
    changes: dict[str, Any] = {"backbone_model": name}
    if count is not None:
        changes["vertebra_count"] = count
    return design.replace(**changes)


def design_from_args(args: argparse.Namespace) -> Design:
    """The design named by ``--design``, with the backbone model of ``--model`` when given."""
    return apply_model_option(load_design(args.design), getattr(args, "model", None))


def tip_tilt_deg(rotation: Any) -> dict[str, float]:
    """Tilt of {S}: angle of its z axis from z0 and the direction it leans toward, from x0 [deg]."""
    r = np.asarray(rotation, dtype=float)
    tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(r[2, 2])))))
    direction = math.degrees(math.atan2(float(r[1, 2]), float(r[0, 2]))) % 360.0 if tilt > 0.0 else 0.0
    return {"tilt_deg": tilt, "direction_deg": direction}


def joint_profile_table(profile: Any) -> list[dict[str, float]]:
    """Per-joint deflection (``(N, 4)``: bending vector x, y [rad], slide [m], twist [rad]) in deg/mm."""
    out = []
    for k, (vx, vy, s, tau) in enumerate(np.asarray(profile, dtype=float), start=1):
        bend = math.hypot(vx, vy)
        out.append(
            {
                "joint": k,
                "bending_deg": math.degrees(bend),
                "direction_deg": math.degrees(math.atan2(vy, vx)) % 360.0 if bend > 0.0 else 0.0,
                "slide_mm": 1e3 * s,
                "twist_deg": math.degrees(tau),
            }
        )
    return out


def profile_rows(model_spec: str, profile: Any) -> list[tuple[str, Any]]:
    """Table rows: the model and the per-joint bending angles [deg]."""
    table = joint_profile_table(profile)
    return [("model", model_spec), ("joint_bending_deg", [j["bending_deg"] for j in table])]


def limit_violations(
    design: Design, theta_rad: float, lengths_m: Sequence[float], tensions_n: Sequence[float] | None = None
) -> list[str]:
    """Names of the design limits a pose violates (1-based tendon numbers), e.g. ``tendon_length_min[1]``."""
    out = []
    if theta_rad > design.bending_angle_max_rad * (1 + 1e-12):
        out.append("bending_angle_max")
    for i, length in enumerate(lengths_m, start=1):
        if length < design.tendon_length_min_m:
            out.append(f"tendon_length_min[{i}]")
        if length > design.tendon_length_max_m:
            out.append(f"tendon_length_max[{i}]")
    for i, f in enumerate(tensions_n if tensions_n is not None else (), start=1):
        if f < design.tension_min_N:
            out.append(f"tension_min[{i}]")
        if f > design.tension_max_N:
            out.append(f"tension_max[{i}]")
    return out


def parse_floats(text: str, count: int, option: str, unit: str) -> tuple[float, ...]:
    """Parse ``"a,b,c"`` into ``count`` finite floats, or raise :class:`InputError` naming ``option``."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise InputError(option, text, f"{count} comma-separated numbers ({unit})") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise InputError(option, text, f"{count} comma-separated finite numbers ({unit})")
    return values


def finite_float(option: str) -> Any:
    """argparse ``type=`` that accepts finite floats only, with a message naming the option."""

    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} = {text!r}: expected a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{option} = {text!r}: expected a finite number")
        return v

    return conv


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and enums into JSON-ready values."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if hasattr(obj, "value") and hasattr(obj, "name"):  # Enum
        return obj.value
    return obj


def _fmt(v: Any) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    return str(v)


def emit(args: argparse.Namespace, data: dict[str, Any], rows: Iterable[tuple[str, Any]] | None = None) -> None:
    """Print ``data`` as JSON with ``--json``, else a short two-column table of ``rows`` (default: data)."""
    if getattr(args, "json", False):
        json.dump(to_jsonable(data), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return
    items: Sequence[tuple[str, Any]] = list(rows) if rows is not None else list(data.items())
    width = max((len(k) for k, _ in items), default=0)
    for k, v in items:
        print(f"{k:<{width}}  {_fmt(v)}")
