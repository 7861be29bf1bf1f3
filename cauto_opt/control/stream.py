"""``stream --closed-loop``: the tilt controller (:mod:`cauto_opt.control.tilt`) in the live stream.

The loop runs on the host at the stream rate: every cycle the streaming planner's reference (the
same shaped, jerk-limited reference as open loop) goes through :meth:`TiltController.pulse_widths`,
and every IMU sample the link hands on (:class:`~cauto_opt.drive.serial_link.ServoLink`'s
``on_sample``) goes to :meth:`TiltController.on_sample` as it arrives.

* :class:`ClosedLoopCommands`: the commands; the first reference held ``still_s`` (the controller's
  gyro bias and initial tilt, loop open meanwhile), then, unless opted out, the accelerometer offset
  calibration's start-up poses (:class:`cauto_opt.control.imu_calibration.OffsetCalibration`, open
  loop, on the routine's own planner at the speed its tension forecast allows; the estimate becomes the controller's offset; a failed one leaves it uncalibrated and says
  why), then the planner's cycles; before the first command it refuses a board whose handshake
  announced no IMU (:class:`NoImu`).
* :class:`LoopRecording`: a recorder (:class:`cauto_opt.drive.record.Recorder`) with the loop's
  columns appended to every row (:data:`LOOP_COLUMNS`): the state of the cycle in force when the
  sample arrived, matched to its row by the sample's board time and counter. With the calibration
  its header gets a line ``# acc_offset_calibration: ...`` (what was estimated, with its standard
  deviations, or why not): the file is held back until the routine is over.
* :func:`controller_settings`: the tuning rule (:func:`cauto_opt.control.tilt.tuning_rule`) at the
  design's first bending mode and the stream rate.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from cauto_opt.control.tilt import ControllerSettings, TiltController, tuning_rule
from cauto_opt.errors import InputError

__all__ = ["LOOP_COLUMNS", "ClosedLoopCommands", "LoopRecording", "NoImu", "controller_settings"]

#: The loop's columns appended to a recording's rows.
LOOP_COLUMNS = ("loop_status", "loop_saturated", "loop_error_x_deg", "loop_error_y_deg", "loop_integral_x_deg",
                "loop_integral_y_deg")  # fmt: skip


class NoImu(InputError):
    """The board's handshake announced no IMU: the loop cannot close."""


def controller_settings(design: Any, rate_hz: float, still_s: float, **overrides: Any) -> ControllerSettings:
    """The tuning rule's settings at the first bending mode of ``design`` (the vertebra-chain model's,
    :func:`cauto_opt.analysis.modes.first_bending_mode`) and ``rate_hz``, with the still phase
    ``still_s`` (> 0: the gyro bias and the initial tilt come from it)."""
    from cauto_opt.analysis.modes import first_bending_mode

    if not (math.isfinite(still_s) and still_s > 0):
        raise InputError("--still-s", still_s, "a still phase > 0 s with --closed-loop (the gyro bias and the initial tilt come from it)")
    m = first_bending_mode(design)
    return tuning_rule(m.frequency_Hz, m.damping_ratio, rate_hz, still_s=float(still_s), **overrides)


class ClosedLoopCommands:
    """Pulse widths per cycle: ``controller`` closed around ``source``'s planner (module docstring).

    Parameters
    ----------
    source : JoystickStream
        The open-loop stream (its planner gives the reference; its own pulse widths are not sent).
    controller : TiltController
    link : ServoLink or None
        Checked before the first command: its handshake must have announced an IMU.
    """

    def __init__(self, source: Any, controller: TiltController, link: Any = None, calibration: Any = None) -> None:
        self.source, self.controller, self.link = source, controller, link
        self.still_cycles = int(round(controller.settings.still_s * controller.settings.rate_hz))
        #: the start-up routine (:class:`~cauto_opt.control.imu_calibration.OffsetCalibration`) or None
        self.calibration = calibration
        self._recordings: list[LoopRecording] = []

    def on_sample(self, sample: Any) -> None:
        self.controller.on_sample(sample.acc_m_s2, sample.gyro_rad_s, sample.board_time_us)
        if self.calibration is not None and not self.calibration.done:
            self.calibration.on_sample(sample.acc_m_s2, sample.gyro_rad_s, sample.board_time_us)

    def recording(self, path: str | Path, *args: Any, **kwargs: Any) -> LoopRecording:
        """``Recorder(path, *args, **kwargs)`` with the loop's columns (:class:`LoopRecording`)."""
        rec = LoopRecording(self.controller, path, *args, calibration=self.calibration, **kwargs)
        self._recordings.append(rec)
        return rec

    def summary(self) -> dict[str, Any]:
        """The controller's summary with the calibration's (``acc_calibration``: None when opted out)."""
        out = self.controller.summary()
        out["acc_calibration"] = self.calibration.summary() if self.calibration is not None else None
        return out

    def on_link_sample(self, recorder: Any = None) -> Any:
        """The link's ``on_sample`` callback: the sample to the controller, then to ``recorder``."""

        def on_sample(sample: Any, host_time_s: float, pulses: Any) -> None:
            if recorder is not None:
                recorder.on_sample(sample, host_time_s, pulses)
            self.on_sample(sample)

        return on_sample

    def first(self) -> list[float]:
        """The first command (the reference at rest, no correction): the plant's start."""
        return self.source.planner.pulse_widths()

    def __iter__(self) -> Iterator[list[float]]:
        sensors = getattr(self.link, "sensors", None)
        if self.link is not None and (sensors is None or not sensors.imu):
            token = sensors.token() if sensors is not None else "no handshake"
            raise NoImu("--closed-loop", f"board sensors: {token}", "a board whose handshake announces an IMU (imu)")
        ctl, p = self.controller, self.source.planner
        for _ in range(self.still_cycles):
            yield ctl.pulse_widths(p.position)
        cal = self.calibration
        if cal is not None:
            ctl.begin_calibration()
            for position in cal.positions(p):  # the routine's own quasi-static planner; the stream's waits at rest
                yield ctl.pulse_widths(position)
            est = cal.finish()
            ctl.end_calibration(est.offset_m_s2 if est is not None else None, cal.last_acc_m_s2)
            ctl.note = cal.describe()
            for rec in self._recordings:
                rec.release(cal.describe())
        for _ in self.source:
            yield ctl.pulse_widths(p.position)


class _LazyFile:
    """A text file opened at its first write (a refused stream leaves no empty recording)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._f: IO[str] | None = None

    def write(self, text: str) -> int:
        if self._f is None:
            self._f = self.path.open("w", encoding="utf-8", newline="")
        return self._f.write(text)

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


class _LoopColumns:
    """The file a recorder writes: its column line and rows extended by the loop's columns."""

    def __init__(self, out: Any, snapshots: dict[tuple[int, int], str], hold: bool = False) -> None:
        self.out, self.snapshots = out, snapshots
        self._held: list[str] | None = [] if hold else None
        self._buf = ""
        self._cols: list[str] | None = None
        self._keys: tuple[int, int] | None = None

    def write(self, text: str) -> int:
        self._buf += text
        *lines, self._buf = self._buf.split("\n")
        out = []
        for line in lines:
            if line.startswith("#") or not line:
                out.append(line)
            elif self._cols is None:
                self._cols = line.split(",")
                self._keys = (self._cols.index("board_time_us"), self._cols.index("sample"))
                out.append(line + "," + ",".join(LOOP_COLUMNS))
            else:
                f = line.split(",")
                key = (int(f[self._keys[0]]), int(f[self._keys[1]])) if self._keys else None
                out.append(line + "," + self.snapshots.pop(key, _EMPTY))
        if out and self._held is not None:
            self._held.extend(out)
        elif out:
            self.out.write("\n".join(out) + "\n")
        return len(text)

    def release(self, header_line: str) -> None:
        """Write what was held back, ``# header_line`` last among the header's comment lines."""
        if self._held is None:
            return
        held, self._held = self._held, None
        at = next((i for i, line in enumerate(held) if line and not line.startswith("#")), len(held))
        held.insert(at, "# " + header_line)
        self.out.write("\n".join(held) + "\n")
        self.out.flush()

    def flush(self) -> None:
        if self._held is None:
            self.out.flush()


_EMPTY = ",".join([""] + ["nan"] * (len(LOOP_COLUMNS) - 1))


def _deg(v: float) -> str:
    return f"{math.degrees(v):.5f}" if math.isfinite(v) else "nan"


class LoopRecording:
    """A :class:`~cauto_opt.drive.record.Recorder` (``Recorder(path, *args, **kwargs)``) whose rows
    get :data:`LOOP_COLUMNS` appended (module docstring). Everything else is the recorder's."""

    def __init__(self, controller: TiltController, path: str | Path, *args: Any, calibration: Any = None, **kwargs: Any) -> None:
        from cauto_opt.drive.record import Recorder

        self.controller = controller
        self.path = Path(path)
        self.calibration = calibration
        self._file = _LazyFile(self.path)
        self._snapshots: dict[tuple[int, int], str] = {}
        self._columns = _LoopColumns(self._file, self._snapshots, hold=calibration is not None)
        self.recorder = Recorder(self._columns, *args, **kwargs)

    def release(self, calibration_text: str) -> None:
        """The calibration is over: the header's ``# acc_offset_calibration:`` line, then everything held."""
        try:
            self._columns.release(f"acc_offset_calibration: {calibration_text}")
        except OSError as e:
            if self.recorder.failure is None:
                self.recorder.failure = f"writing {self.path} failed: {e.strerror or e}"

    def __getattr__(self, name: str) -> Any:
        return getattr(self.recorder, name)

    def snapshot(self) -> str:
        st = self.controller.state
        return ",".join((st.status.value, "1" if st.saturated else "0", _deg(st.error[0]), _deg(st.error[1]),
                         _deg(st.integrator[0]), _deg(st.integrator[1])))  # fmt: skip

    def on_sample(self, sample: Any, host_time_s: float, pulses: Any) -> None:
        if pulses is not None:
            self._snapshots[(int(sample.board_time_us), int(sample.counter))] = self.snapshot()
        self.recorder.on_sample(sample, host_time_s, pulses)

    def finish(self) -> None:
        self.recorder.finish()
        if self.calibration is not None:
            self.release(self.calibration.describe())  # a stream stopped during the routine: says so
        try:
            self._file.close()
        except OSError as e:
            if self.recorder.failure is None:
                self.recorder.failure = f"closing {self.path} failed: {e.strerror or e}"
        self._snapshots.clear()

    def summary(self) -> dict[str, Any]:
        return {**self.recorder.summary(), "file": str(self.path), "loop_columns": list(LOOP_COLUMNS)}
