"""Waypoint and joystick input files.

Waypoint file (``.csv``): a header with ``theta_deg`` and ``phi_deg`` (any order; other columns
are refused), one configuration per row, ``#`` starts a comment line::

    theta_deg,phi_deg
    0,0
    12,45
    0,0

or ``.json``: ``{"waypoints": [{"theta_deg": 0, "phi_deg": 0}, ...]}``.

Joystick file (``.csv``): header ``time_s,x,y``; deflections in [-1, 1], times increasing from 0 and at
most :data:`MAX_JOYSTICK_DURATION_S` (one hour).
It is resampled (sample and hold) onto the control grid.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from cauto_opt.analysis.trajectory.planning import WaypointPath
from cauto_opt.errors import InputError

__all__ = ["MAX_JOYSTICK_DURATION_S", "WAYPOINT_COLUMNS", "read_joystick_file", "read_waypoint_file"]

WAYPOINT_COLUMNS = ("theta_deg", "phi_deg")
JOYSTICK_COLUMNS = ("time_s", "x", "y")
_MIN_WAYPOINTS = 2
#: Largest accepted stick deflection magnitude (a square gate reaches sqrt(2)).
_MAX_DEFLECTION = math.sqrt(2.0) + 1e-9
#: Longest joystick recording accepted [s]: the file is resampled onto one row per control cycle,
#: so its last time sizes the result (one hour at the highest stream rate, 1 kHz, is 58 MB).
MAX_JOYSTICK_DURATION_S = 3600.0


def _read_text(path: Path, what: str) -> str:
    """The file's text; :class:`InputError` for a missing, unreadable or non-UTF-8 file."""
    src = str(path)
    if not path.is_file():
        raise InputError(what, src, "an existing file")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(what, src, f"a UTF-8 text file (undecodable byte at offset {e.start})") from None
    except OSError as e:
        raise InputError(what, src, f"a readable file ({e.strerror or e})") from None


def _numbered_rows(path: Path, columns: tuple[str, ...], what: str) -> list[tuple[int, list[float]]]:
    """``(line number in the file, values in the order of columns)`` per data row."""
    src = str(path)
    numbered = [
        (n, ln) for n, ln in enumerate(_read_text(path, what).splitlines(), start=1)
        if ln.strip() and not ln.lstrip().startswith("#")
    ]
    if not numbered:
        raise InputError(what, src, f"a CSV file with a header {','.join(columns)} and data rows")
    header = [h.strip() for h in next(csv.reader([numbered[0][1]]))]
    if sorted(header) != sorted(columns):
        raise InputError("header", ",".join(header), f"exactly the columns {','.join(columns)}", src)
    order = [header.index(c) for c in columns]
    out = []
    for lineno, line in numbered[1:]:
        row = next(csv.reader([line]), [])
        if len(row) != len(header):
            raise InputError(f"row {lineno}", ",".join(row), f"{len(header)} comma-separated numbers", src)
        try:
            vals = [float(row[i]) for i in order]
        except ValueError:
            raise InputError(f"row {lineno}", ",".join(row), "numbers only", src) from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"row {lineno}", ",".join(row), "finite numbers (no NaN or infinity)", src)
        out.append((lineno, vals))
    return out


def _rows(path: Path, columns: tuple[str, ...], what: str) -> list[list[float]]:
    return [vals for _n, vals in _numbered_rows(path, columns, what)]


def read_waypoint_file(path: str | Path) -> WaypointPath:
    """Read a waypoint file (``.csv`` or ``.json``) of configurations in degrees.

    Raises
    ------
    InputError
        Missing file, wrong header, non-numeric or non-finite value, negative bending angle,
        fewer than two waypoints (the message names the row).
    """
    p = Path(path)
    src = str(p)
    if p.suffix.lower() == ".json":
        if not p.is_file():
            raise InputError("--path", src, "an existing file or 'experiment'")
        try:
            data = json.loads(_read_text(p, "--path"))
        except json.JSONDecodeError as e:
            raise InputError("--path", src, f"well-formed JSON ({e})") from None
        items = data.get("waypoints") if isinstance(data, dict) else None
        if not isinstance(items, list):
            raise InputError("waypoints", type(items).__name__, 'a list [{"theta_deg": .., "phi_deg": ..}, ...]', src)
        rows = []
        for i, it in enumerate(items):
            if not isinstance(it, dict) or sorted(it) != sorted(WAYPOINT_COLUMNS):
                raise InputError(f"waypoints[{i}]", it, "an object with exactly theta_deg and phi_deg", src)
            vals = [it[c] for c in WAYPOINT_COLUMNS]
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in vals):
                raise InputError(f"waypoints[{i}]", it, "finite numbers", src)
            rows.append([float(v) for v in vals])
    elif p.suffix.lower() == ".csv":
        rows = _rows(p, WAYPOINT_COLUMNS, "--path")
    else:
        raise InputError("--path", src, "'experiment' or a waypoint file ending in .csv or .json")
    if len(rows) < _MIN_WAYPOINTS:
        raise InputError("waypoints", len(rows), f"at least {_MIN_WAYPOINTS} rows", src)
    arr = np.array(rows)
    neg = np.nonzero(arr[:, 0] < 0.0)[0]
    if neg.size:
        raise InputError(f"waypoint[{int(neg[0])}].theta_deg", float(arr[neg[0], 0]), "a bending angle >= 0 deg", src)
    return WaypointPath.from_configurations_deg(arr[:, 0], arr[:, 1])


def read_joystick_file(path: str | Path, rate_hz: float) -> np.ndarray:
    """Stick deflections resampled onto the control grid ``k / rate_hz`` (sample and hold).

    Returns
    -------
    ndarray, shape (N, 2)
        ``(x, y)`` per control cycle, N = floor(last time * rate) + 1.
    """
    p = Path(path)
    src = str(p)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError("--rate", rate_hz, "a positive control rate [Hz]")
    numbered = _numbered_rows(p, JOYSTICK_COLUMNS, "--joystick")
    if not numbered:
        raise InputError("--joystick", src, "at least one data row")
    lines = [n for n, _vals in numbered]
    rows = np.array([vals for _n, vals in numbered])
    t = rows[:, 0]
    # before anything is sized by the times: one sample per control cycle up to the last time
    beyond = np.nonzero((t < 0.0) | (t > MAX_JOYSTICK_DURATION_S))[0]
    if beyond.size:
        i = int(beyond[0])
        raise InputError(f"line {lines[i]} time_s", float(t[i]),
                         f"a time in [0, {MAX_JOYSTICK_DURATION_S:g}] s (a recording of at most one hour)", src)
    back = np.nonzero(np.diff(t) <= 0.0)[0]
    if back.size:
        i = int(back[0]) + 1
        raise InputError(f"line {lines[i]} time_s", float(t[i]),
                         f"times strictly increasing (the previous row has {float(t[i - 1])!r})", src)
    mag = np.hypot(rows[:, 1], rows[:, 2])
    bad = np.nonzero(mag > _MAX_DEFLECTION)[0]
    if bad.size:
        raise InputError(f"row {lines[int(bad[0])]}", rows[bad[0], 1:].tolist(), "deflections x, y in [-1, 1]", src)
    grid = np.arange(int(math.floor(t[-1] * rate_hz)) + 1) / rate_hz
    idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
    out = rows[idx, 1:].copy()
    out[grid < t[0]] = 0.0
    return out
