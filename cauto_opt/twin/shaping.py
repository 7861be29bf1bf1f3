"""Shaped vs unshaped plans replayed in the twin: residual sway, tendon slack, duration.

For each plan the servo commands (pulse widths quantised as the controller receives them, as
``trajectory --csv`` writes them) are replayed (:func:`cauto_opt.twin.replay.replay`, servo slew
on) and reduced to

* ``stop_s``: the instant the commands stop changing (the end of the move, the replay summary's
  ``move_end_s``);
* ``sway_mm``: largest distance of {S} from the twin's static equilibrium under the final command
  after that instant (the replay's last stop, ``amplitude_mm``), and ``sway_after_0p5s_mm``;
* ``min_tension_moving_N`` and ``slack_fraction_moving``: the smallest tendon tension and the
  fraction of steps with some tendon below ``tension_min_N``, from the first command to ``stop_s``
  (the summary's ``slack_fraction_moving`` is the same window per tendon).

:func:`perturbed_twin_design` builds the twin of a design whose stiffnesses (backbone, tendons,
servo loop) and damping ratio differ from the ones the plan and its shaper assumed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.model.design import Design, design_with_scaled_stiffness
from cauto_opt.model.servo import pulse_widths_from_servo_angles, servo_angles_from_pulse_widths
from cauto_opt.twin.replay import ReplayResult, ServoCommands, log_header, replay

__all__ = ["PlanReplay", "commands_of", "perturbed_twin_design", "replay_plan"]


@dataclass(frozen=True)
class PlanReplay:
    """Figures of one replayed plan (see the module docstring)."""

    stop_s: float
    sway_mm: float
    sway_after_0p5s_mm: float | None
    min_tension_moving_N: float
    slack_fraction_moving: float
    peak_tension_N: float
    result: ReplayResult

    def row(self) -> dict[str, Any]:
        """JSON-ready figures (no log)."""
        return {"stop_s": self.stop_s, "sway_mm": self.sway_mm, "sway_after_0p5s_mm": self.sway_after_0p5s_mm,
                "min_tension_moving_N": self.min_tension_moving_N, "slack_fraction_moving": self.slack_fraction_moving,
                "peak_tension_N": self.peak_tension_N}  # fmt: skip


def commands_of(design: Design, time_s: np.ndarray, servo_angles_rad: np.ndarray, source: str = "") -> ServoCommands:
    """Servo commands as the controller receives them: angles quantised to pulse widths."""
    pulses = pulse_widths_from_servo_angles(design, np.asarray(servo_angles_rad, float), quantise=True)
    ang = np.clip(servo_angles_from_pulse_widths(design, pulses), 0.0, np.radians(design.servo_range_deg))
    return ServoCommands(time_s=np.asarray(time_s, float) - float(time_s[0]), angles_rad=ang, source=source)


def perturbed_twin_design(design: Design, stiffness_scale: float = 1.0, damping_scale: float = 1.0) -> Design:
    """The design with every stiffness times ``stiffness_scale`` and the damping ratio times ``damping_scale``."""
    return design_with_scaled_stiffness(design, stiffness_scale, damping_scale)


def replay_plan(design: Design, commands: ServoCommands, payload_kg: float | None = None, settle_s: float = 1.5) -> PlanReplay:
    """Replay commands in the twin of ``design`` and reduce them (see the module docstring)."""
    res = replay(design, commands, payload_kg=payload_kg, settle_s=settle_s)
    stop = float(res.summary["move_end_s"])
    stops = [s for s in res.summary["stops"] if abs(s["start_s"] - stop) < 1e-9]
    last = stops[-1] if stops else res.summary["stops"][-1]
    hdr = log_header(design.n_tendons)
    ten = res.log[:, [hdr.index(f"tension{i + 1}_N") for i in range(design.n_tendons)]]
    moving = res.log[:, 0] <= stop + 1e-9
    low = np.any(ten[moving] < design.tension_min_N, axis=1)
    return PlanReplay(
        stop_s=stop,
        sway_mm=float(last["amplitude_mm"]),
        sway_after_0p5s_mm=last["amplitude_after_0p5s_mm"],
        min_tension_moving_N=float(np.min(ten[moving])),
        slack_fraction_moving=float(np.mean(low)),
        peak_tension_N=float(np.max(ten)),
        result=res,
    )
