"""Reading calibration logs: the CSV that ``cauto-opt twin replay`` writes (and a robot can log).

Format (one header line, then one row per sample; time strictly increasing; lines starting with
``#`` are comments and are skipped):

=================================  ========================================================  ========
column                             meaning                                                   required
=================================  ========================================================  ========
``time_s``                         time [s]                                                  yes
``cmd1_deg`` .. ``cmdN_deg``       commanded servo angle (what was sent, after pulse          yes
                                   quantisation) [deg]; or ``cmd1_us`` .. ``cmdN_us`` pulse
                                   widths [us] instead
``roll_deg, pitch_deg, yaw_deg``   IMU orientation, Z-Y-X                                    yes
                                   (``R = Rz(yaw) Ry(pitch) Rx(roll)``) of the IMU in the
                                   base frame [deg]
``gyro_x/y/z_rad_s``               IMU angular velocity [rad/s] (hold detection, dynamics)    yes
``tension1_N`` .. ``tensionN_N``   tendon tensions from load cells [N] (>= -0.5: a slack      no
                                   tendon's reading may be slightly negative)
``hold``                           1 on samples of a held pose, 0 otherwise (overrides the    no
                                   automatic hold detection)
``acc_x/y/z_m_s2``                 IMU specific force (accelerometer, +g up at rest), IMU     no
                                   axes [m/s^2]
``bus_V``, ``current_A``,          servo supply: bus voltage [V], current [A], power [W]      no
``power_W``                        (an INA219-class monitor); each on its own
``board_time_us``                  board clock [us] (modulo 2^32: it wraps)                   no
``sample``                         board sample counter (modulo 65536: gaps are samples      no
                                   lost)
=================================  ========================================================  ========

The optional columns of a recording (``acc_*``, ``bus_V``, ``current_A``, ``power_W``,
``board_time_us``, ``sample``) are kept when present; an empty cell, ``-`` or ``nan`` in them means
"not measured on this sample" (a sensor absent or a sample lost) and reads as NaN. Any other
column (``servoI_deg``, ``tip_*`` of the twin) is ignored.

Provenance header (a recording of ``cauto-opt stream --record``): ``#`` lines before the header
of the form ``# key: value`` (``# design_sha256: ...``, ``# firmware: ...``, ``# protocol: 3``,
``# port: ...``, ``# start_utc: ...``, ``# orientation: ...``) are kept in order as
:attr:`CalibrationLog.provenance`; a first comment ``# cauto-opt recording`` marks the file as a
recording (:attr:`CalibrationLog.is_recording`). Other comments are skipped. A column whose name
is a required one with other units (``roll_rad``, ``cmd1_rad``, ``gyro_x_deg_s``) is refused, as is
a header without the required columns, a non-numeric value, a commanded angle outside the servo
range and a time that does not increase; every error names the file and the line.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.model.servo import servo_angles_from_pulse_widths

__all__ = ["CalibrationLog", "read_log"]

_TIME_TOL_S = 1e-9
#: Lowest tension reading accepted [N]: a load cell's noise and zero offset read a slack tendon around
#: 0, a little below it too (kept as measured: clipping would bias the fit); below this it is a sign
#: or wiring error.
TENSION_READING_FLOOR_N = 0.5
_IMU = ("roll_deg", "pitch_deg", "yaw_deg")
_GYRO = ("gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s")
_ACC = ("acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2")
#: Optional single columns of a recording (a sensor absent: the column is missing or its cells empty).
_SUPPLY = ("bus_V", "current_A", "power_W")
_BOARD = ("board_time_us", "sample")
#: Cells of an optional column that mean "not measured on this sample".
_MISSING = frozenset({"", "-", "nan", "NaN", "NAN"})
#: First comment line of a recording (``cauto-opt stream --record``).
RECORDING_MARK = "cauto-opt recording"
_PROVENANCE_LINE = re.compile(r"#\s*([A-Za-z][A-Za-z0-9_.-]*)\s*:\s*(.*?)\s*")
#: Unit suffixes that mean "the right quantity in the wrong unit".
_WRONG_UNITS = {
    "deg": ("rad", "mrad", "us", "pwm"),
    "rad_s": ("deg_s", "dps", "rpm"),
    "N": ("kN", "kgf", "g", "lbf", "n"),
}


@dataclass(frozen=True)
class CalibrationLog:
    """A validated log.

    Attributes
    ----------
    source : str
    time_s : ndarray, shape (K,)
    commands_rad : ndarray, shape (K, n)
        Commanded servo angles [rad].
    imu_rad : ndarray, shape (K, 3)
        Roll, pitch, yaw [rad] (Z-Y-X).
    gyro_rad_s : ndarray, shape (K, 3)
    tensions_N : ndarray, shape (K, n), or None
    hold : ndarray of bool, shape (K,), or None
        Samples the log flags as held poses.
    lines : ndarray of int, shape (K,)
        File line of each sample (1-based).
    acc_m_s2 : ndarray, shape (K, 3), or None
        IMU specific force, IMU axes [m/s^2] (NaN where not measured).
    bus_V, current_A, power_W : ndarray, shape (K,), or None
        Servo supply monitor (NaN where not measured).
    board_time_us : ndarray, shape (K,), or None
        Board clock as logged (modulo 2^32, not unwrapped) [us].
    sample : ndarray, shape (K,), or None
        Board sample counter as logged (modulo 65536).
    provenance : tuple of (str, str)
        ``# key: value`` lines of the header, in file order (empty for a plain log).
    is_recording : bool
        The file starts with the ``# cauto-opt recording`` comment.
    """

    source: str
    time_s: np.ndarray
    commands_rad: np.ndarray
    imu_rad: np.ndarray
    gyro_rad_s: np.ndarray
    tensions_N: np.ndarray | None
    hold: np.ndarray | None
    lines: np.ndarray
    acc_m_s2: np.ndarray | None = None
    bus_V: np.ndarray | None = None
    current_A: np.ndarray | None = None
    power_W: np.ndarray | None = None
    board_time_us: np.ndarray | None = None
    sample: np.ndarray | None = None
    provenance: tuple[tuple[str, str], ...] = field(default=())
    is_recording: bool = False

    @property
    def has_tensions(self) -> bool:
        return self.tensions_N is not None

    def provenance_dict(self) -> dict[str, str]:
        """The provenance header as a dict (a repeated key keeps its last value)."""
        return dict(self.provenance)


def _provenance(text_lines: list[str]) -> tuple[tuple[tuple[str, str], ...], bool]:
    """``# key: value`` lines before the CSV header, and whether the first comment marks a recording."""
    pairs: list[tuple[str, str]] = []
    comments = []
    for raw in text_lines:
        line = raw.strip()
        if not line:
            continue
        if not line.startswith("#"):
            break
        comments.append(line)
        m = _PROVENANCE_LINE.fullmatch(line)
        if m:
            pairs.append((m.group(1), m.group(2)))
    is_recording = bool(comments) and comments[0].lstrip("#").strip() == RECORDING_MARK
    return tuple(pairs), is_recording


def _optional_value(src: str, lineno: int, name: str, cell: str) -> float:
    """A cell of an optional column: a number, or NaN for "not measured" (empty, ``-``, ``nan``)."""
    c = cell.strip()
    if c in _MISSING:
        return math.nan
    try:
        v = float(c)
    except ValueError:
        raise InputError(f"{src}: line {lineno}, column {name}", c[:60], "a number, or empty / - / nan when not measured") from None
    if not math.isfinite(v):
        raise InputError(f"{src}: line {lineno}, column {name}", c[:60], "a finite number, or empty / - / nan when not measured")
    return v


def _unit_error(src: str, lineno: int, header: list[str], wanted: str) -> InputError | None:
    """An error when the header has the quantity of ``wanted`` in another unit (e.g. roll_rad for roll_deg)."""
    for unit, wrong in _WRONG_UNITS.items():
        if not wanted.endswith("_" + unit):
            continue
        stem = wanted[: -len(unit) - 1]
        for w in wrong:
            if f"{stem}_{w}" in header:
                return InputError(f"{src}: line {lineno} (header)", f"{stem}_{w}", f"column {wanted} (unit {unit.replace('_', '/')})")
    return None


def read_log(design: Design, path: str | Path) -> CalibrationLog:
    """Read and validate a calibration log (see the module docstring).

    Raises
    ------
    InputError
        Unreadable file, wrong header or units, bad values, time not strictly increasing; the
        message names the file and the line.
    """
    p = Path(path)
    src = str(p)
    n = design.n_tendons
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("LOG", src, f"a readable UTF-8 CSV file ({e.__class__.__name__})") from None
    all_lines = text.splitlines()
    provenance, is_recording = _provenance(all_lines)
    numbered = [(i + 1, line) for i, line in enumerate(all_lines) if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        raise InputError("LOG", src, "a CSV with a header line")
    hline, htext = numbered[0]
    header = [h.strip() for h in next(csv.reader([htext]))]
    cmd_deg = [f"cmd{i + 1}_deg" for i in range(n)]
    cmd_us = [f"cmd{i + 1}_us" for i in range(n)]
    tension_cols = [f"tension{i + 1}_N" for i in range(n)]
    if not header or header[0] != "time_s":
        bad = header[0] if header else ""
        allowed = "first column time_s (seconds)" if re.fullmatch(r"time(_\w+)?|t", bad) else "a header starting with time_s"
        raise InputError(f"{src}: line {hline} (header)", bad, allowed)
    use_us = set(cmd_us) <= set(header) and not set(cmd_deg) <= set(header)
    cmd_cols = cmd_us if use_us else cmd_deg
    for c in [*cmd_cols, *_IMU, *_GYRO]:
        if c not in header:
            err = _unit_error(src, hline, header, c)
            if err is not None:
                raise err
            raise InputError(f"{src}: line {hline} (header)", c, f"a header with time_s, {', '.join(cmd_deg)} (or cmdI_us), "
                             f"{', '.join(_IMU)}, {', '.join(_GYRO)}[, tensionI_N][, hold]")  # fmt: skip
    for c in tension_cols:
        if c not in header:
            err = _unit_error(src, hline, header, c)
            if err is not None:
                raise err
    has_t = set(tension_cols) <= set(header)
    if any(c in header for c in tension_cols) and not has_t:
        missing = next(c for c in tension_cols if c not in header)
        raise InputError(f"{src}: line {hline} (header)", missing, f"all of {', '.join(tension_cols)} or none")
    has_hold = "hold" in header
    idx = {c: header.index(c) for c in header}
    want = ["time_s", *cmd_cols, *_IMU, *_GYRO, *(tension_cols if has_t else []), *(["hold"] if has_hold else [])]
    cols = [idx[c] for c in want]
    optional = [c for c in (*_ACC, *_SUPPLY, *_BOARD) if c in header]
    acc_cols = [c for c in _ACC if c in header]
    if acc_cols and len(acc_cols) != 3:
        missing = next(c for c in _ACC if c not in header)
        raise InputError(f"{src}: line {hline} (header)", missing, f"all of {', '.join(_ACC)} or none")
    for c in ("acc_x_m_s2", "bus_V", "current_A", "power_W"):
        if c not in header:
            for wrong in {"acc_x_m_s2": ("acc_x_g", "acc_x_mg"), "bus_V": ("bus_mV",), "current_A": ("current_mA",),
                          "power_W": ("power_mW",)}[c]:  # fmt: skip
                if wrong in header:
                    raise InputError(f"{src}: line {hline} (header)", wrong, f"column {c} (SI units)")
    extra: list[list[float]] = []
    values, lines = [], []
    range_deg = design.servo_range_deg
    for lineno, line in numbered[1:]:
        row = next(csv.reader([line]))
        if len(row) != len(header):
            raise InputError(f"{src}: line {lineno}", line.strip()[:60], f"{len(header)} values as the header")
        try:
            vals = [float(row[c]) for c in cols]
        except ValueError:
            raise InputError(f"{src}: line {lineno}", line.strip()[:60], "numbers") from None
        if not all(math.isfinite(v) for v in vals):
            bad_col = want[next(i for i, v in enumerate(vals) if not math.isfinite(v))]
            sensors = dict(provenance).get("sensors")
            if bad_col in (*_IMU, *_GYRO) and sensors is not None and "imu" not in sensors.split("+"):
                raise InputError(f"{src}: line {lineno}, column {bad_col}", row[idx[bad_col]],
                                 f"IMU values; the recording's board has no IMU (# sensors: {sensors}): record with an IMU fitted")  # fmt: skip
            raise InputError(f"{src}: line {lineno}, column {bad_col}", row[idx[bad_col]], "a finite number")
        if values and vals[0] <= values[-1][0] + _TIME_TOL_S:
            raise InputError(f"{src}: line {lineno}", row[cols[0]], f"a time_s > {values[-1][0]:.9g} (strictly increasing)")
        cmds = vals[1 : 1 + n]
        if use_us:
            lo, hi = design.servo_pulse_min_us, design.servo_pulse_max_us
            bad = [v for v in cmds if not lo - 1e-9 <= v <= hi + 1e-9]
            if bad:
                raise InputError(f"{src}: line {lineno}", bad[0], f"a pulse width in [{lo:g}, {hi:g}] us")
        else:
            bad = [v for v in cmds if not -1e-9 <= v <= range_deg + 1e-9]
            if bad:
                raise InputError(f"{src}: line {lineno}", bad[0], f"a commanded servo angle in [0, {range_deg:g}] deg")
        imu = vals[1 + n : 4 + n]
        if any(abs(v) > 180.0 + 1e-9 for v in imu):
            raise InputError(f"{src}: line {lineno}", max(imu, key=abs), "an IMU angle in [-180, 180] deg")
        if has_t and any(v < -TENSION_READING_FLOOR_N for v in vals[7 + n : 7 + 2 * n]):
            raise InputError(f"{src}: line {lineno}", min(vals[7 + n : 7 + 2 * n]),
                             f"a tension >= -{TENSION_READING_FLOOR_N:g} N (tendons only pull; a load cell's noise "
                             "and zero offset may read a slack tendon slightly below 0)")  # fmt: skip
        if has_hold and vals[-1] not in (0.0, 1.0):
            raise InputError(f"{src}: line {lineno}", vals[-1], "hold = 0 or 1")
        if optional:
            extra.append([_optional_value(src, lineno, c, row[idx[c]]) for c in optional])
        values.append(vals)
        lines.append(lineno)
    if len(values) < 2:
        raise InputError("LOG", src, "at least two sample rows")
    a = np.array(values)
    cmd = a[:, 1 : 1 + n]
    cmd_rad = servo_angles_from_pulse_widths(design, cmd) if use_us else np.radians(cmd)
    ex = np.array(extra) if optional else np.empty((len(values), 0))

    def opt(name: str) -> np.ndarray | None:
        return ex[:, optional.index(name)] if name in optional else None
    return CalibrationLog(
        source=src,
        time_s=a[:, 0],
        commands_rad=cmd_rad,
        imu_rad=np.radians(a[:, 1 + n : 4 + n]),
        gyro_rad_s=a[:, 4 + n : 7 + n],
        tensions_N=a[:, 7 + n : 7 + 2 * n] if has_t else None,
        hold=(a[:, -1] > 0.5) if has_hold else None,
        lines=np.array(lines),
        acc_m_s2=np.column_stack([ex[:, optional.index(c)] for c in _ACC]) if acc_cols else None,
        bus_V=opt("bus_V"),
        current_A=opt("current_A"),
        power_W=opt("power_W"),
        board_time_us=opt("board_time_us"),
        sample=opt("sample"),
        provenance=provenance,
        is_recording=is_recording,
    )
