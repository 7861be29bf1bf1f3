"""Shared pieces of the CLI: ``--design``/``--json`` options, parsing helpers and output."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.backbone import parse_model_spec
from cauto_opt.model.design import Design, load_design
from cauto_opt.model.registry import model_names

__all__ = [
    "PAYLOAD_ZERO_HELP",
    "add_common_arguments",
    "add_gravity_argument",
    "gravity_text",
    "add_model_argument",
    "apply_model_option",
    "joint_profile_table",
    "profile_rows",
    "tip_tilt_deg", "design_from_args", "emit", "format_value", "table_resolution", "limit_violations", "parse_floats", "to_jsonable"]


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--design NAME|FILE``, ``--model MODEL[:N]`` and ``--json`` to a subcommand parser."""
    parser.add_argument("--design", default="larmbot", help="preset name (larmbot) or design file (.json/.toml)")
    add_model_argument(parser)
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON")


#: What ``--payload-kg 0`` means, in the help of every command that takes a payload.
PAYLOAD_ZERO_HELP = "0 = no carried mass (the vertebra disks still weigh; --no-gravity removes all gravity)"


def add_gravity_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--no-gravity`` (the weightless case) to a command that takes a payload."""
    parser.add_argument(
        "--no-gravity",
        action="store_true",
        help="no gravity at all: neither the carried mass nor the vertebra disks weigh (--payload-kg 0 removes the "
        "carried mass only)",
    )


def gravity_text(loads: dict[str, Any]) -> str:
    """One line on the gravity loads applied (:meth:`cauto_opt.model.statics.Load.gravity_loads`)."""
    if not loads["gravity"]:
        return "off (--no-gravity): neither the carried mass nor the disks weigh"
    g = math.sqrt(sum(x * x for x in loads["gravity_m_s2"]))
    return (f"on (|g| = {g:.6g} m/s^2): carried mass {loads['carried_mass_kg']:g} kg ({loads['carried_weight_N']:.4g} N), "
            f"{loads['disk_count']} disks x {loads['disk_mass_kg']:g} kg ({loads['disk_weight_N']:.4g} N)")  # fmt: skip


def add_model_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--model MODEL[:N]`` (the backbone model; default: the design's ``backbone_model``)."""
    parser.add_argument(
        "--model",
        default=None,
        metavar="MODEL[:N]",
        help=f"backbone model: {', '.join(model_names())}, optionally :N (N vertebra disks); default: the design's backbone_model",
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
    from cauto_opt.model.bound import bending_angle_and_direction  # the model's conversion

    p = np.asarray(profile, dtype=float).reshape(-1, 4)
    bend, direction = bending_angle_and_direction(p[:, :2])
    return [
        {
            "joint": k,
            "bending_deg": math.degrees(float(bend[k - 1])),
            "direction_deg": math.degrees(float(direction[k - 1])),
            "slide_mm": 1e3 * float(s),
            "twist_deg": math.degrees(float(tau)),
        }
        for k, (_vx, _vy, s, tau) in enumerate(p, start=1)
    ]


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
    from cauto_opt.inputs import number_problem  # the one number grammar

    parts = [p.strip() for p in str(text).split(",")]
    for p in parts:
        problem = number_problem(p)
        if problem is not None:
            shown = p if len(p) <= 40 else f"{p[:20]}... ({len(p)} characters)"
            raise InputError(option, text if len(str(text)) <= 80 else f"{str(text)[:60]}...",
                             f"{count} comma-separated numbers ({unit}); {shown!r} is not one: {problem}")  # fmt: skip
    values = tuple(float(p) for p in parts)
    if len(values) != count:
        raise InputError(option, text, f"{count} comma-separated finite numbers ({unit})")
    return values


def finite_float(option: str) -> Any:
    """argparse ``type=`` that accepts finite floats only (:func:`cauto_opt.inputs.number_problem`:
    ASCII digits, no underscores, bounded length, no underflow to 0), with a message naming the option."""

    def conv(text: str) -> float:
        from cauto_opt.inputs import number_problem  # the one number grammar

        problem = number_problem(text)
        if problem is not None:
            shown = text if len(text) <= 40 else f"{text[:20]}...{text[-8:]} ({len(text)} characters)"
            raise argparse.ArgumentTypeError(f"{option} = {shown!r}: expected {problem}")
        return float(text)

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


#: Resolution of a text-table value per unit, the unit read from the row's name (``*_mm``,
#: ``[N]``, ``dl [mm], dphi [deg]``; see :func:`table_resolution`). Finer digits are round-off, or
#: far below what the torso's sensors and servos resolve; ``--json`` keeps every digit.
TABLE_RESOLUTION: dict[str, float] = {
    "mm": 1e-3, "m": 1e-6, "deg": 1e-3, "rad": 1e-5, "N": 1e-3, "N m": 1e-4, "Nm": 1e-4, "kg": 1e-6,
}  # fmt: skip

#: Noise floor of a text-table vector or matrix, relative to its largest entry: an entry smaller
#: than this fraction of it is round-off of the computation (a unit vector's 1e-17) and printed 0.
TABLE_NOISE_FLOOR = 1e-9

#: Magnitude from which a value with a unit is printed in significant digits instead of decimals.
_FIXED_POINT_MAX = 1e7


def table_resolution(key: str | None) -> float | None:
    """The print resolution of a row named ``key``: the finest of the units it names, or None.

    A unit is a bracket (``tension_margin [N]``, ``capacity_margin [N m]``) or the last part of a
    snake-case name (``position_mm``, ``theta_deg, phi_deg``); a rate (``*_per_m``, ``*_rad_s2``)
    names no unit here, so its value keeps six significant digits.
    """
    if not key:
        return None
    units = re.findall(r"\[([^\]]+)\]", key)
    for word in re.split(r"[^A-Za-z0-9_]+", re.sub(r"\[[^\]]*\]", " ", key)):
        if "_" in word and "_per_" not in word:
            units.append(word.rsplit("_", 1)[1])
    found = [TABLE_RESOLUTION[u] for u in units if u in TABLE_RESOLUTION]
    return min(found) if found else None


def _largest(v: Any) -> float:
    """Largest finite magnitude among the numbers of ``v`` (nested lists), 0 if none."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return max((_largest(x) for x in v), default=0.0)
    if isinstance(v, (float, np.floating)) and math.isfinite(float(v)):
        return abs(float(v))
    return 0.0


def _format_float(x: float, resolution: float | None, scale: float) -> str:
    if not math.isfinite(x):
        return str(x)
    if abs(x) < TABLE_NOISE_FLOOR * scale:
        x = 0.0
    if resolution is not None and abs(x) < _FIXED_POINT_MAX:
        text = f"{x:.{max(0, round(-math.log10(resolution)))}f}"
        if "." in text:
            text = text.rstrip("0").rstrip(".")
    else:
        text = f"{x:.6g}"
    return "0" if text == "-0" else text


def _same_decimals(cells: list[str]) -> list[str]:
    """Pad fixed-point numbers with zeros to the most decimals among them (others unchanged)."""
    fixed = [c for c in cells if re.fullmatch(r"-?\d+(\.\d+)?", c)]
    decimals = max((len(c.partition(".")[2]) for c in fixed), default=0)
    if decimals == 0:
        return cells
    out = []
    for c in cells:
        if c in fixed:
            whole, _dot, frac = c.partition(".")
            c = f"{whole}.{frac.ljust(decimals, '0')}"
        out.append(c)
    return out


def format_value(v: Any, key: str | None = None, _scale: float = 0.0) -> str:
    """A value as the text tables print it; ``key`` is its row name, whose unit sets the precision.

    One rule for every command: a number with a unit (:func:`table_resolution`) is rounded to that
    unit's resolution (mm, deg and N to 1e-3), any other to six significant digits; in a vector
    or matrix an entry below :data:`TABLE_NOISE_FLOOR` times its largest is 0, and -0 is 0. Dicts
    print as ``k=v`` (each value by its own key's unit, else the row's), lists bracketed.
    """
    if isinstance(v, dict):
        return ", ".join(f"{k}={format_value(x, k if table_resolution(str(k)) else key)}" for k, x in v.items()) or "-"
    if isinstance(v, (list, tuple, np.ndarray)):
        scale = max(_scale, _largest(v))
        cells = [format_value(x, key, scale) for x in v]
        if table_resolution(key) is not None and all(isinstance(x, (float, np.floating)) for x in v):
            cells = _same_decimals(cells)  # a vector with a unit: its entries to one number of decimals
        return "[" + ", ".join(cells) + "]"
    if isinstance(v, (float, np.floating)):
        return _format_float(float(v), table_resolution(key), _scale)
    return str(v)


def emit(args: argparse.Namespace, data: dict[str, Any], rows: Iterable[tuple[str, Any]] | None = None) -> None:
    """Print ``data`` as JSON with ``--json``, else a short two-column table of ``rows`` (default: data)."""
    if getattr(args, "json", False):  # valid JSON: no NaN (to_jsonable writes null)
        json.dump(to_jsonable(data), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
        return
    items: Sequence[tuple[str, Any]] = list(rows) if rows is not None else list(data.items())
    width = max((len(k) for k, _ in items), default=0)
    for k, v in items:
        print(f"{k:<{width}}  {format_value(v, k)}")


# --------------------------------------------------------------------------------------------------
# Hardening: output paths checked before computing, bounded sizes, empty values refused.

#: Longest path the CLI accepts for an output or input file (Linux PATH_MAX is 4096, a name 255).
PATH_LENGTH_MAX = 4096
NAME_LENGTH_MAX = 255

#: Output options of each command: (command, dest) -> "file" or "dir" (see :func:`check_output_path`;
#: ``study run --results`` is a "parent"). ``--json`` is an output file only where it takes a value
#: (``trajectory --json FILE``, the deprecated form of ``--ros-json FILE``). ``twin error-maps --out``
#: is checked by the command itself.
OUTPUT_OPTIONS: dict[tuple[str, str], str] = {
    ("workspace", "plot"): "file",
    ("map", "out"): "dir",
    ("study", "results"): "dir",
    ("trajectory", "csv"): "file",
    ("trajectory", "json"): "file",
    ("trajectory", "ros_json"): "file",
    ("trajectory", "plot"): "file",
    ("twin", "out"): "file",  # export (file) or replay (dir): see _output_kind
    ("calibrate", "out"): "file",
    ("calibrate", "report"): "file",
    ("calibrate", "plot"): "file",  # 'none': no plot (see _output_kind)
    ("firmware", "out"): "dir",
    ("study", "out"): "file",  # study compare --out FIGURE
}

#: Sizes and rates that would make a computation degenerate: (command, dest) -> (low, high, unit, why).
SIZE_BOUNDS: dict[tuple[str, str], tuple[float, float, str, str]] = {
    ("stream", "rate"): (1.0, 1000.0, "Hz", "a control rate in [1, 1000] Hz"),
    ("stream", "ack_timeout"): (1e-3, 60.0, "s", "an acknowledgement timeout in [0.001, 60] s"),
}


def option_name(dest: str) -> str:
    """``speed_fraction`` -> ``--speed-fraction``."""
    return "--" + dest.replace("_", "-")


def _output_kind(command: str, args: argparse.Namespace, dest: str) -> str | None:
    if command == "twin" and dest == "out":
        return "dir" if getattr(args, "twin_command", None) == "replay" else "file"
    if command == "study" and dest == "results":
        if getattr(args, "study_command", None) != "run":
            return None  # report/check read the results directory; they never create it
        return "parent"  # holds NAME/, which the run checks itself (study_directory, the store, the report)
    if command == "calibrate" and dest == "plot" and str(getattr(args, dest, "")).lower() == "none":
        return None
    if command == "trajectory" and dest == "json" and not isinstance(getattr(args, dest, None), str):
        return None
    return OUTPUT_OPTIONS.get((command, dest))


def check_path_text(option: str, text: Any) -> Path:
    """A non-empty path of sane length; raise :class:`InputError` naming ``option`` otherwise."""
    s = str(text)
    if not s.strip():
        raise InputError(option, s, "a non-empty path")
    if "\x00" in s:
        raise InputError(option, s, "a path without NUL characters")
    if len(s) > PATH_LENGTH_MAX or any(len(part) > NAME_LENGTH_MAX for part in Path(s).parts):
        raise InputError(
            option, s[:40] + "..." if len(s) > 40 else s,
            f"a path of at most {PATH_LENGTH_MAX} characters with file names of at most {NAME_LENGTH_MAX}",
        )  # fmt: skip
    return Path(s)


def check_output_path(option: str, text: Any, kind: str = "file") -> Path:
    """Check, before any computation, that ``text`` can be written as a ``kind`` ("file", "dir" or "parent").

    A file: its parent directory exists and is writable, the path is not a directory, and the file
    can be opened for appending (created and removed again if it did not exist; a pseudo file
    system such as ``/sys`` or ``/dev/null`` as a directory is found here). A directory ("dir": the
    command writes its own files into it; "parent": it holds the command's own directory): it is a
    directory or can be created, and a file can be created in it. Symbolic links are refused by the
    project's one rule, :func:`cauto_opt.inputs.check_output_path` (no link in any component, nor,
    for "dir", among the directory's entries).
    """
    import os
    import tempfile

    from cauto_opt.inputs import check_output_path as check_no_symlinks

    p = check_path_text(option, text)
    check_no_symlinks(option, p, owned_dir=kind == "dir")
    if kind in ("dir", "parent"):
        if p.exists() and not p.is_dir():
            raise InputError(option, str(p), "a directory (created if missing), not an existing file")
        try:
            p.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=p, prefix=".write_test_"):
                pass
        except OSError as e:
            raise InputError(option, str(p), f"a writable directory ({e.strerror or e})") from None
        return p
    if p.is_dir():
        raise InputError(option, str(p), "a file path, not a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(option, str(p), f"a writable file in an existing directory ({str(parent)!r} does not exist)")
    existed = p.exists()
    if existed and not p.is_file():
        raise InputError(option, str(p), "a regular file path (not a device or pipe)")
    if not os.access(parent, os.W_OK | os.X_OK) and not existed:
        raise InputError(option, str(p), f"a file in a writable directory ({str(parent)!r} is not writable)")
    from cauto_opt.drive.formats import check_output_file  # the one open-for-append probe

    return check_output_file(option, p)


#: Serial-device options checked before any planning: (command, dest).
DEVICE_OPTIONS = frozenset({("stream", "port")})


def check_device_path(option: str, text: str) -> str:
    """A serial device that exists (a path such as ``/dev/ttyACM0``; pyserial URLs pass unchecked)."""
    if "://" in text:
        return text
    p = check_path_text(option, text)
    if not p.exists():
        raise InputError(option, text, "an existing serial device, e.g. /dev/ttyACM0 (checked before planning)")
    if p.is_dir():
        raise InputError(option, text, "a serial device, not a directory")
    return text


def _as_float(option: str, value: Any, allowed: str) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    if not math.isfinite(v):
        raise InputError(option, value, allowed)
    return v


def precheck_args(args: argparse.Namespace) -> None:
    """Checks of a parsed command line run before the command computes anything.

    Refuses empty option values (``--wrench=``), unwritable output paths (see
    :func:`check_output_path`), sizes and rates that make a computation degenerate
    (:data:`SIZE_BOUNDS`); a carried mass is checked by the model's load (``model.statics.check_payload_kg``).
    """
    command = getattr(args, "command", "")
    for dest, value in sorted(vars(args).items()):
        if dest in ("func", "command") or value is None:
            continue
        option = option_name(dest)
        if isinstance(value, str) and not value.strip():
            raise InputError(option, value, "a value (an empty value is not a default; leave the option out instead)")
        kind = _output_kind(command, args, dest)
        if kind is not None and isinstance(value, (str, Path)):
            check_output_path(option, value, kind)
            continue
        if (command, dest) in DEVICE_OPTIONS and isinstance(value, str):
            check_device_path(option, value)
            continue
        bound = SIZE_BOUNDS.get((command, dest))
        if bound is not None and not isinstance(value, bool):
            lo, hi, _unit, allowed = bound
            v = _as_float(option, value, allowed)
            if v is not None and not lo <= v <= hi:
                raise InputError(option, value, allowed)
            continue


def check_load_bounds(design: Design, option: str, text: Any, forces_n: Sequence[float] = (),
                      moments_nm: Sequence[float] = ()) -> None:  # fmt: skip
    """Refuse forces and moments the backbone model cannot represent: the library's one rule,
    :func:`cauto_opt.model.statics.check_representable_load` (axial stiffness x backbone length,
    the force that would compress the backbone to zero length), naming ``option`` and ``text``."""
    from cauto_opt.model.statics import check_representable_load

    check_representable_load(design, option, text, forces_n, moments_nm)


def mathtext_safe(text: Any) -> str:
    """``text`` safe for matplotlib (see :func:`cauto_opt.report.text.mpl_text`)."""
    from cauto_opt.report.text import mpl_text

    return mpl_text(text)


def check_elongation_mm(design: Design, option: str, dl_mm: float) -> None:
    """Refuse a backbone elongation outside (-L, +L), stated in mm: the model's one rule,
    :func:`cauto_opt.model.statics.check_elongation` (the library states it in m)."""
    from cauto_opt.model.statics import check_elongation

    check_elongation(design, dl_mm, option, "mm")
