"""A co-simulated board: the board (Python emulator or, where its harness supports it, the firmware under
simavr) with the twin of the plant design as its plant, in lockstep on simulated time.

Lockstep: board time advances by exactly one host control period per accepted ``P`` line (the twin
stepped at 1 ms, the board's PWM frames and 100 Hz samples in that period), and the line is
acknowledged after it, so the host, the board and the plant share one simulated clock whatever the
wall clock does: the run is deterministic for a seed, and as fast as the host can send when it does
not pace itself (``--no-realtime``). The cost of the simulation is measured on its own
(:meth:`CoSimulation.speed`): simulated time over the wall time spent stepping board and plant.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any

from cauto_opt.cosim.plant import TwinPlant
from cauto_opt.drive.protocol import PROTOCOL_VERSION, SensorSet
from cauto_opt.drive.record import design_sha256
from cauto_opt.drive.sensors import SensorSuite
from cauto_opt.errors import InputError
from cauto_opt.model.design import Design

__all__ = ["BACKENDS", "CoSimulation", "DEFAULT_SENSORS", "start_cosimulation"]

BACKENDS = ("auto", "simavr", "python")
#: Devices of the simulated board unless told (``--sim-sensors``).
DEFAULT_SENSORS = "imu+ina"


@dataclass
class CoSimulation:
    """A running co-simulation.

    Attributes
    ----------
    device : str
        The board's serial port (a pty).
    description : dict
        What runs (port name, backend, plant design, seed), for the summary.
    plant : TwinPlant
    board : Any
        The emulator (or the simavr plant driver).
    sensors : SensorSuite
    """

    device: str
    description: dict[str, Any]
    plant: TwinPlant
    board: Any
    sensors: SensorSuite
    provenance: dict[str, Any] = field(default_factory=dict)

    def prepare(self, first_pulses: Any) -> None:
        """The plant at rest under the first command the host will send."""
        self.plant.prepare(first_pulses)

    def speed(self, stream_wall_s: float | None = None) -> dict[str, Any]:
        """Simulated time, the wall time the simulation took, and their ratio (``realtime_factor``);
        with ``stream_wall_s`` also the whole stream's (host included)."""
        sim_s = (self.board.clock_us - getattr(self.board, "start_us", 0)) / 1e6
        wall = self.board.advance_wall_s
        out = {"simulated_s": sim_s, "simulation_wall_s": wall, "realtime_factor": sim_s / wall if wall > 0 else None,
               "plant_steps": self.plant.steps, "plant_wall_s": self.plant.wall_s}  # fmt: skip
        if stream_wall_s is not None:
            out["stream_wall_s"] = stream_wall_s
            out["stream_realtime_factor"] = sim_s / stream_wall_s if stream_wall_s > 0 else None
        return out


def _simavr_problem() -> str | None:
    """Why the firmware under simavr cannot be the co-simulated board here (None when it can)."""
    from cauto_opt.drive.firmware import simulator

    why = simulator.simulator_problem()
    if why:
        return why
    try:
        from cauto_opt.cosim import simavr_plant
    except ImportError:
        return "the simavr harness has no co-simulation mode in this version"
    return simavr_plant.harness_problem()


def start_cosimulation(host_design: Design, plant_design: Design | None, rate_hz: float, stack: contextlib.ExitStack, seed: int = 0, sensors: str = DEFAULT_SENSORS,
                       backend: str = "auto", noise_scale: float = 1.0, bias_scale: float = 1.0,
                       plant: TwinPlant | None = None) -> CoSimulation:  # fmt: skip
    """Build the plant (the twin of ``plant_design``, default the host's; or ``plant`` as given, e.g. a
    twin with another payload or a tilted base) and the board around it; closed by ``stack``. Put the
    plant at rest under the host's first command with :meth:`CoSimulation.prepare` before streaming (else it comes to rest under the first pulses the board outputs).

    Raises
    ------
    InputError
        A bad sensors token, a plant design with another number of tendons than the host's, or
        ``backend='simavr'`` where it cannot run.
    """
    from cauto_opt.drive.protocol import ProtocolError

    try:
        sset = SensorSet.parse(sensors)
    except ProtocolError as e:
        raise InputError("--sim-sensors", sensors, str(e).split(": ", 1)[-1]) from None
    plant_design = plant_design or host_design
    if plant_design.n_tendons != host_design.n_tendons:
        raise InputError("--plant-design", plant_design.name, f"a design with {host_design.n_tendons} tendons like the host's")
    if sset.loadcells > host_design.n_tendons:
        raise InputError("--sim-sensors", sensors, f"at most lc{host_design.n_tendons} (one load cell per tendon)")
    if backend not in BACKENDS:
        raise InputError("--sim", backend, f"one of {', '.join(BACKENDS)}")
    why = _simavr_problem() if backend != "python" else "not requested (--sim python)"
    if backend == "simavr" and why:
        raise InputError("--sim", "simavr", f"a simavr harness with the co-simulation mode ({why}); or --sim python")
    suite = SensorSuite(seed=int(seed), imu=sset.imu, ina=sset.ina, load_cells=sset.loadcells,
                        noise_scale=noise_scale, bias_scale=bias_scale)  # fmt: skip
    plant = TwinPlant(plant_design) if plant is None else plant
    period = 1.0 / float(rate_hz)
    provenance = {"plant_design_sha256": design_sha256(plant_design), "sensor_seed": int(seed),
                  "sensor_noise_scale": float(noise_scale), "sensor_bias_scale": float(bias_scale)}
    described = {"plant_design": plant_design.name, "plant_design_sha256": provenance["plant_design_sha256"],
                 "sensors": sset.token(), "sensor_seed": int(seed), "lockstep_period_s": period}  # fmt: skip
    if why is None:
        from cauto_opt.cosim import simavr_plant

        board = simavr_plant.start(plant, suite, period, stack)
        provenance["firmware"] = board.firmware
        port = "sim (simavr co-simulation: servo firmware on a simulated ATmega328P, twin as plant)"
        return CoSimulation(board.pty, {"port": port, "sim": {"backend": "simavr", **described}}, plant, board, suite,
                            {**provenance, "port": port})  # fmt: skip
    from cauto_opt.drive.emulator import EMULATOR_NAME, BoardEmulator

    emu = BoardEmulator(sensors=suite, plant=plant, lockstep_period_s=period)
    emu.start()
    stack.callback(emu.close)
    port = f"{EMULATOR_NAME}, co-simulation with the twin as plant"
    provenance.update(firmware=f"python emulator (cauto_opt.drive.emulator, protocol {PROTOCOL_VERSION})", port=port)
    return CoSimulation(emu.device, {"port": port, "sim": {"backend": "python", "why_not_simavr": why, **described}},
                        plant, emu, suite, provenance)  # fmt: skip
