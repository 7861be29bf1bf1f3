"""The pretension of a live stream: chosen from the worst motion the streaming planner admits.

A planned path's pretension is chosen per plan (:func:`~cauto_opt.analysis.trajectory.tensions.plan_taut`:
the tension forecast of the plan). A live stick's motion is not known ahead, but the streaming
planner bounds it: every move is a jerk-limited Ruckig move at the speed fraction's velocity,
acceleration and jerk limits, inside the workspace. The tendons go slack where the static tensions
are lowest (the straight pose) while the torso accelerates or brakes hardest there
(:mod:`~cauto_opt.analysis.trajectory.tensions`). :func:`worst_stick_targets` builds the stick motions
that do that, in every tendon direction and midway between (``2 n`` directions), each played by the
same streaming planner (and shaper) as the stream:

* a full push from rest at the centre to the border (the start at full acceleration at the centre),
* from there a full push to the opposite border (through the centre at its top speed), reversed
  again at top speed (the hardest braking and re-acceleration the planner makes),
* and a release while crossing the centre at top speed (braking to rest *at* the centre).

:func:`stream_pretension` forecasts the tensions of that plan (:func:`~cauto_opt.analysis.trajectory.
tensions.forecast_tensions`, with its +-20 % stiffness and damping corners) and raises the pretension
by :func:`~cauto_opt.analysis.trajectory.tensions.plan_taut` until the forecast holds the floor: the
same forecast and the same rule as a planned path, on the worst motion instead of the given one. Any
stick motion of the stream is a sequence of such moves, none harder at the centre than these.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory.commands import StaticsSettings
from cauto_opt.analysis.trajectory.results import TrajectoryResult
from cauto_opt.analysis.trajectory.space import PlanningSpace
from cauto_opt.analysis.trajectory.streaming import StreamingPlanner, stream_targets
from cauto_opt.model.design import Design
from cauto_opt.progress import NO_PHASES, Phases

__all__ = ["stream_pretension", "worst_stick_targets"]

#: Longest a single move of the worst motion may take to come to rest [s] (a guard; moves take < 1 s).
_REST_MAX_S = 5.0


def _side(planner: StreamingPlanner, d: tuple[float, float], sign: float) -> bool:
    """Whether the planner's position is past the centre on the ``sign`` side of direction ``d``."""
    return sign * (planner.position[0] * d[0] + planner.position[1] * d[1]) > 0.0


def worst_stick_targets(space: PlanningSpace, rate_hz: float, speed_fraction: float = 1.0, shaper: Any = None) -> np.ndarray:
    """Bending-vector targets, one per control cycle (module docstring), shape (N, 2) [rad]. Targets
    beyond the border are the stick at full deflection (the planner projects them onto the border)."""
    planner = StreamingPlanner(space, rate_hz, speed_fraction, shaper=shaper)
    far = 4.0 * math.radians(space.design.bending_angle_max_deg)
    n = space.design.n_tendons
    out: list[tuple[float, float]] = []
    cap = int(_REST_MAX_S * rate_hz)

    def play(target: tuple[float, float], until: Callable[[], bool]) -> None:
        for _ in range(cap):
            out.append(target)
            planner.step(*target)
            if until():
                return

    def at_rest() -> bool:
        return planner.finished

    for k in range(2 * n):
        phi = math.pi * k / n
        d = (math.cos(phi), math.sin(phi))
        a, b = (far * d[0], far * d[1]), (-far * d[0], -far * d[1])
        play(a, at_rest)  # push from rest at the centre
        behind = partial(_side, planner, d, -1.0)
        play(b, behind)  # through the centre
        play(a, partial(_side, planner, d, 1.0))  # reversed at top speed
        play(b, behind)  # and back through
        play((0.0, 0.0), at_rest)  # released while crossing the centre
    return np.array(out)


def stream_pretension(design: Design, rate_hz: float, speed_fraction: float, statics: StaticsSettings | None = None,
                      shaper_for: Callable[[PlanningSpace], Any] | None = None, phases: Phases = NO_PHASES) -> Any:  # fmt: skip
    """The pretension of a live stream (module docstring): the
    :class:`~cauto_opt.analysis.trajectory.tensions.TautPlan` of the worst stick motion at
    ``speed_fraction``; its ``space`` is the planning space to stream in, its ``summary()`` says what
    was chosen. ``shaper_for(space)`` is the stream's shaper in a space (None: unshaped).

    Raises
    ------
    PlanningError
        No pretension within ``tension_max_N`` keeps the forecast of the worst motion taut.
    """
    from cauto_opt.analysis.trajectory.tensions import plan_taut

    def make_plan(space: PlanningSpace) -> TrajectoryResult:
        shaper = shaper_for(space) if shaper_for is not None else None
        targets = worst_stick_targets(space, rate_hz, speed_fraction, shaper)
        return stream_targets(space, targets, rate_hz, speed_fraction, check_tensions=False, shaper=shaper)[0]

    return plan_taut(design, make_plan, statics, phases=phases)
