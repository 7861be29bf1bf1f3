"""Report extra ``experiment_recording``: the paper's experiment from a simulated recording.

The recording is made as ``cauto-opt stream --port sim --joystick experiment --record FILE
--no-realtime`` makes it, from the same library pieces in the same order: the co-simulated board
(:func:`cauto_opt.cosim.start_cosimulation`: the Python emulator of the board, or the firmware under
simavr where asked for and installed, the twin of the baseline as its plant, in lockstep on simulated
time), the scripted stick (:func:`cauto_opt.analysis.trajectory.joystick.experiment_stick_script`),
the planner and shaper of the stream's defaults, the serial link
(:class:`cauto_opt.drive.serial_link.ServoLink`, :func:`~cauto_opt.drive.serial_link.stream_commands`
without pacing) and the recorder (:class:`cauto_opt.drive.record.Recorder`, the first command held
``still_s`` first). The sensors are seeded: the recording is the same for the same seed and board.

The recording is then analysed by :func:`cauto_opt.experiment.experiment_section` (recording against
the model and the twin: the paper's Figs. 8-12 and Table 3); its text, table, figure files and
summary are stored as :class:`~cauto_opt.study.artifacts.ExperimentRecording`. The files (the
recording, the five PNGs, the tables) are written under ``<results directory>/experiment/``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.progress import NO_PHASES, Phases
from cauto_opt.study.artifacts import ExperimentFigure, ExperimentRecording

__all__ = ["EXPERIMENT_DIR", "RECORDING_NAME", "REPETITIONS", "experiment_recording", "record_experiment"]

#: Subdirectory of the results directory with the recording and the section's files.
EXPERIMENT_DIR = "experiment"
RECORDING_NAME = "recording.csv"
#: The stream's defaults (``cauto-opt stream``'s options): control rate [Hz], stick dead zone, held start [s].
RATE_HZ = 100.0
DEAD_ZONE = 0.05
STILL_S = 1.0
SENSORS = "imu+ina"
BAUD = 115200
ACK_TIMEOUT_S = 0.2
#: Loops of the scripted stick the study records (the stream's experiment: 4; a test may record fewer).
REPETITIONS = 4


def _cycles(commands: Any, still: int, recorder: Any, link: Any) -> Iterator[Sequence[float]]:
    """The commands as the stream sends them while recording: the first one held ``still`` extra
    cycles; the recorder starts on the board's announced sensors; stops when the recording fails."""
    import itertools

    it = iter(commands)
    first = next(it, None)
    if first is None:
        return
    if link.sensors is not None:
        recorder.begin(link.sensors)
    for cmd in itertools.chain(itertools.repeat(first, still + 1), it):
        if recorder.failure is not None:
            break
        yield cmd


def record_experiment(design: Design, path: str | Path, seed: int = 0, backend: str = "python", repetitions: int = 4) -> dict[str, Any]:
    """Record the scripted experiment on a co-simulated board into ``path`` (a calibration log CSV).

    ``backend``: ``python`` (the board's Python emulator, deterministic), ``simavr`` or ``auto`` as
    ``stream --sim``. ``repetitions``: loops of the scripted stick (the stream's experiment: 4).
    Returns the stream's summary (board, link status, recorder summary, simulation speed).

    Raises
    ------
    InputError
        The link failed or nothing was recorded (names the board and the link's message).
    """
    import serial

    from cauto_opt.analysis.trajectory import JoystickMapping, planning_space
    from cauto_opt.analysis.trajectory.commands import StaticsSettings
    from cauto_opt.analysis.trajectory.joystick import experiment_stick_script
    from cauto_opt.analysis.trajectory.planning import PlannerSettings
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST as D
    from cauto_opt.cosim import start_cosimulation
    from cauto_opt.drive.live import JoystickStream
    from cauto_opt.drive.record import Recorder
    from cauto_opt.drive.serial_link import (
        LOCKSTEP_STALL_S,
        CommandLimits,
        LinkSettings,
        LinkStatus,
        ServoLink,
        stream_commands,
    )

    settings = PlannerSettings(rate_hz=RATE_HZ, speed_fraction=1.0)
    sticks = experiment_stick_script(settings.rate_hz, repetitions=repetitions)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)  # a recording left by an interrupted run is made again
    with contextlib.ExitStack() as stack:
        cosim = start_cosimulation(design, None, settings.rate_hz, stack, seed=seed, sensors=SENSORS, backend=backend)
        try:
            port = serial.Serial(cosim.device, baudrate=BAUD, timeout=ACK_TIMEOUT_S, write_timeout=ACK_TIMEOUT_S)
        except (serial.SerialException, OSError, ValueError) as e:
            raise InputError("experiment_recording", cosim.device, f"a co-simulated board whose port opens ({e})") from None
        stack.callback(port.close)
        space = planning_space(design, StaticsSettings(payload_kg=D.payload_kg, pretension_N=D.pretension_N))
        period = 1.0 / settings.rate_hz
        source = JoystickStream(JoystickMapping(space, dead_zone=DEAD_ZONE), sticks, settings.rate_hz, settings.speed_fraction)
        source.planner.set_shaper(shaper_for(space, D.shaping, (0.0, 0.0), D.mode_hz, D.mode_damping, settings.rate_hz))
        first = source.planner.pulse_widths()
        recorder = Recorder(path, design, dict(cosim.provenance), simulated_clock=True, still_s=STILL_S, host_start=time.monotonic(),
                            truth=getattr(cosim.plant, "true_orientation_at", None))  # fmt: skip
        link = ServoLink(port, CommandLimits.from_space(space, period),
                         LinkSettings(baudrate=BAUD, ack_timeout_s=ACK_TIMEOUT_S, lockstep_stall_s=LOCKSTEP_STALL_S),
                         on_sample=recorder.on_sample)  # fmt: skip
        cosim.prepare(first)
        still = int(round(STILL_S * settings.rate_hz))
        wall0 = time.perf_counter()
        report = stream_commands(link, _cycles(source, still, recorder, link), period, realtime=False)
        wall = time.perf_counter() - wall0
        recorder.finish()
        summary = {**cosim.description, "link_status": report.status.value, "frames_acknowledged": report.frames_acknowledged,
                   "message": report.message, "record": recorder.summary(), "cosim": cosim.speed(wall)}  # fmt: skip
    if report.status is not LinkStatus.COMPLETED or recorder.rows_written == 0 or recorder.failure is not None:
        why = recorder.failure or report.message or "no sample line arrived"
        raise InputError("experiment_recording", summary["port"], f"a co-simulated recording that completes ({why})")
    return summary


def _board_text(summary: dict[str, Any]) -> str:
    """Which board ran, for the section."""
    sim = summary.get("sim", {})
    speed = summary.get("cosim", {})
    if sim.get("backend") == "python":
        board = "the Python emulator of the board (cauto_opt.drive.emulator"
        why = sim.get("why_not_simavr") or ""
        board += ", deterministic for the seed; the firmware under simavr was not asked for)" if why.startswith("not requested") \
            else f"; the firmware under simavr could not run: {why})"
    else:
        board = "the servo firmware on a simulated ATmega328P (simavr)"
    return (f"Recorded as cauto-opt stream --port sim --joystick experiment --record makes it, on {board}, with the twin of "
            f"the baseline as its plant, sensor seed {sim.get('sensor_seed')}, in lockstep on simulated time without pacing "
            f"({speed.get('simulated_s', float('nan')):.1f} s simulated, {summary.get('frames_acknowledged')} command lines).")  # fmt: skip


def experiment_recording(design: Design, directory: str | Path, seed: int = 0, backend: str = "python", repetitions: int | None = None,
                         phases: Phases = NO_PHASES) -> dict[str, Any]:  # fmt: skip
    """Record the experiment (:func:`record_experiment`) into ``directory/experiment/recording.csv``,
    analyse it (:func:`cauto_opt.experiment.experiment_section`, files in ``directory/experiment/``)
    and return the stored :class:`~cauto_opt.study.artifacts.ExperimentRecording` as JSON
    (``repetitions``: loops of the scripted stick, default :data:`REPETITIONS`).
    Phases: ``experiment_recording_stream`` (the co-simulation) and ``experiment_recording_section``
    (the analysis, the twin's replay and the figures)."""
    from cauto_opt.experiment import experiment_section

    repetitions = REPETITIONS if repetitions is None else repetitions
    directory = Path(directory)
    out = directory / EXPERIMENT_DIR
    rec = out / RECORDING_NAME
    with phases.phase("experiment_recording_stream", "recording the experiment on the co-simulated board"):
        t0 = time.perf_counter()
        stream = record_experiment(design, rec, seed=seed, backend=backend, repetitions=repetitions)
        stream_s = time.perf_counter() - t0
    with phases.phase("experiment_recording_section", "the experiment from the recording: model, twin, Figs. 8-12"):
        t0 = time.perf_counter()
        sec = experiment_section(rec, design, out)
        section_s = time.perf_counter() - t0

    def rel(p: Path) -> str:
        return Path(p).resolve().relative_to(directory.resolve()).as_posix()

    return ExperimentRecording(
        title=sec.title,
        board=_board_text(stream),
        paragraphs=tuple(sec.paragraphs),
        table_header=tuple(sec.table_header),
        table_rows=tuple(tuple(r) for r in sec.table_rows),
        figures=tuple(ExperimentFigure(file=rel(p), caption=c) for p, c in sec.figures),
        files={"recording": rel(rec), **{k: rel(v) for k, v in sec.files.items()}},
        summary=sec.summary,
        stream={k: stream[k] for k in ("port", "sim", "link_status", "frames_acknowledged", "record", "cosim") if k in stream},
        repetitions=int(repetitions),
        timings={"stream_s": stream_s, "section_s": section_s},
    ).to_json()
