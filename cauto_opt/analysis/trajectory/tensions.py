"""Tendon tensions while moving, and a pretension chosen per plan so that no tendon goes slack.

Why tendons go slack
--------------------
The commanded servo angles hold every tendon at the inverse statics' tensions
(:mod:`~cauto_opt.analysis.trajectory.commands`: closest to the pretension that balance the load).
Accelerating the torso needs a torque the statics does not provide: the antagonistic pair
adds it as a tension *difference*, one tendon pulling harder and its antagonist less. Where the
static tensions are lowest -- at the straight pose, where the pair only holds the pretension --
the decelerating tendon reaches zero when the inertial swing exceeds the pretension. Shaping does
not remove this swing (it removes the residual vibration, not the acceleration of the move).

Forecast
--------
:func:`forecast_tensions`: quasi-static tensions of the inverse statics at every sample plus what
the motion adds, from the linearised vertebra chain with elastic servo-held tendons
(:func:`cauto_opt.analysis.modes.tendon_dynamics`) at the straight pose under the plan's load and
pretension, driven by the plan's commanded servo angles as the servos play them: each command held
until the next, the servo slewing toward it at its velocity limit (at full servo speed that ramp
kicks the tendons at the command rate, a ripple between the samples the forecast resolves in steps
of :data:`FORECAST_STEP_S`). The linear model is taken where the slack
arises (the straight pose); away from it the geometry changes little over the workspace, and the
twin (an independent engine) is the proof (``tests/test_shaping_twin.py``). By default the forecast
also covers a torso :data:`MODEL_ERROR` stiffer or softer and more or less damped than assumed,
under the same commands (the four corners): the smallest tension over those models is the one
that must hold.

Pretension per plan
-------------------
:func:`plan_taut` plans, forecasts, and, if the forecast minimum is below the floor
``tension_min_N + TENSION_MARGIN_FRACTION * swing`` (``swing``: the largest dynamic part of any
tension), raises the pretension by the shortfall (raising the pretension raises every statics
tension by about as much, the swing stays; from the second raise on, by a secant step on the
pretensions and minima seen) and plans again in the planning space of the new pretension, until
the forecast holds the floor. The pretension is never lowered below the default.
It costs: a higher pretension compresses the backbone more, which shortens the tendons and
moves the workspace border inward near the tendon directions (the experiment's loop follows the
inscribed circle), and raises the peak tension; the forecast maximum must stay within
``tension_max_N``. The servo limits are checked after sampling, as for every plan.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory.commands import StaticsSettings
from cauto_opt.analysis.trajectory.errors import PlanningError
from cauto_opt.analysis.trajectory.results import SampledTrajectory, TrajectoryResult
from cauto_opt.analysis.trajectory.space import PlanningSpace, planning_space
from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.progress import NO_PHASES, Phases

__all__ = ["FORECAST_STEP_S", "MAX_PRETENSION_STEPS", "MODEL_ERROR", "TENSION_MARGIN_FRACTION", "TautPlan", "TensionForecast", "forecast_tensions", "plan_taut"]

#: Relative error of the torso's stiffnesses and damping the forecast covers by default (+-20 %).
MODEL_ERROR = 0.2
#: The forecast minimum must exceed ``tension_min_N`` by this fraction of the forecast swing.
TENSION_MARGIN_FRACTION = 0.1
#: Time step of the forecast [s]: each command period is resolved into steps of about this (the
#: servos slew toward each held command, which ripples the tensions at the command rate).
FORECAST_STEP_S = 1e-3
#: Pretension raises tried before giving up.
MAX_PRETENSION_STEPS = 6
#: Each raise adds this much beyond the shortfall [N] (float safety; the iteration then ends).
_RAISE_EXTRA_N = 0.05
#: Largest pretension raise per newton of shortfall the secant step may take.
_MAX_SLOPE = 3.0


@dataclass(frozen=True, eq=False)
class TensionForecast:
    """Forecast tensions of a sampled plan, for the assumed model and the model errors considered.

    Attributes
    ----------
    tensions_N : ndarray, shape (M, n)
        Assumed model: quasi-static (inverse statics of the command in force) plus dynamic tension
        every ``step_s`` from the first sample to the last [N].
    low_N, high_N : ndarray, shape (M, n)
        Smallest and largest of each tension over the assumed model and the perturbed ones [N].
    dynamic_N : ndarray, shape (M, n)
        The dynamic part of the assumed model [N].
    pretension_N : float
        Pretension of the plan's statics.
    step_s : float
        Time step of the forecast [s] (the sample period split into about :data:`FORECAST_STEP_S`).
    model_error : float
        Relative error of the stiffness and the damping covered (0: the assumed model only).
    swing_N : float
        Largest |dynamic part| of any tension over the models [N].
    """

    tensions_N: np.ndarray
    low_N: np.ndarray
    high_N: np.ndarray
    dynamic_N: np.ndarray
    pretension_N: float
    step_s: float
    model_error: float
    swing_N: float

    @property
    def min_N(self) -> float:
        """Smallest forecast tension over the models [N]."""
        return float(np.min(self.low_N))

    @property
    def max_N(self) -> float:
        """Largest forecast tension over the models [N]."""
        return float(np.max(self.high_N))

    def floor_N(self, design: Design, margin_fraction: float = TENSION_MARGIN_FRACTION) -> float:
        """``tension_min_N + margin_fraction * swing`` [N]."""
        return float(design.tension_min_N + margin_fraction * self.swing_N)

    def summary(self, design: Design, margin_fraction: float = TENSION_MARGIN_FRACTION) -> dict[str, float]:
        """JSON-ready figures."""
        return {"pretension_N": self.pretension_N, "forecast_min_N": self.min_N, "forecast_max_N": self.max_N,
                "forecast_swing_N": self.swing_N, "floor_N": self.floor_N(design, margin_fraction),
                "model_error": self.model_error, "tension_min_N": design.tension_min_N,
                "tension_max_N": design.tension_max_N}  # fmt: skip


def forecast_tensions(tr: SampledTrajectory, model_error: float = MODEL_ERROR) -> TensionForecast:
    """Forecast tensions of a sampled plan (module docstring).

    With ``model_error`` e > 0 the forecast also covers a torso whose stiffnesses and damping ratio
    are off by ``1 +- e`` (the four corners), played the same commands: the inverse statics'
    tensions plus the change of the linear model's quasi-static tensions, plus its dynamic part.

    Raises
    ------
    PlanningError
        Commands undefined at some sample (the inverse statics failed there).
    """
    from cauto_opt.analysis.modes import tendon_dynamics

    if not (isinstance(model_error, (int, float)) and math.isfinite(model_error) and 0.0 <= model_error < 1.0):
        raise InputError("model_error", model_error, "a relative error in [0, 1)")
    space = tr.space
    cm = space.commands
    ang = tr.servo_angles_rad
    if not np.all(np.isfinite(ang)):
        raise PlanningError("commands undefined at some samples: no tension forecast")
    exact = cm.exact(tr.position)
    if not bool(np.all(exact.ok)):
        raise PlanningError("inverse statics failed at some samples: no tension forecast")
    centre = cm.exact(np.zeros((1, 2))).servo_angles_rad[0]
    sub = max(1, int(round(1.0 / (tr.rate_hz * FORECAST_STEP_S))))
    dt = 1.0 / tr.rate_hz

    def held(x: np.ndarray) -> np.ndarray:  # sample values while each command is held, on the forecast grid
        return np.repeat(x, sub, axis=0)[: (x.shape[0] - 1) * sub + 1]

    nominal = tendon_dynamics(space.design, centre, cm.load)
    static = held(exact.tensions_N)
    d_nom = nominal.dynamic_tensions(ang, dt, substeps=sub, slew=True)
    f_nom = static + d_nom
    low, high, swing = f_nom.copy(), f_nom.copy(), float(np.max(np.abs(d_nom)))
    if model_error > 0.0:
        base = nominal.static_tensions(ang)
        for ks in (1.0 - model_error, 1.0 + model_error):
            for kd in (1.0 - model_error, 1.0 + model_error):
                pert = tendon_dynamics(space.design, centre, cm.load, stiffness_scale=ks, damping_scale=kd)
                d_p = pert.dynamic_tensions(ang, dt, substeps=sub, slew=True)
                f_p = static + held(pert.static_tensions(ang) - base) + d_p
                low, high = np.minimum(low, f_p), np.maximum(high, f_p)
                swing = max(swing, float(np.max(np.abs(d_p))))
    return TensionForecast(tensions_N=f_nom, low_N=low, high_N=high, dynamic_N=d_nom, pretension_N=float(cm.pretension_N),
                           step_s=dt / sub, model_error=float(model_error), swing_N=swing)  # fmt: skip


@dataclass(frozen=True, eq=False)
class TautPlan:
    """A plan whose forecast tensions hold the floor, with its planning space.

    Attributes
    ----------
    result : TrajectoryResult
    space : PlanningSpace
        Planning space of the chosen pretension.
    forecast : TensionForecast
    history : tuple of (float, float)
        ``(pretension [N], forecast minimum [N])`` of every plan made, in order.
    """

    result: TrajectoryResult
    space: PlanningSpace
    forecast: TensionForecast
    history: tuple[tuple[float, float], ...]

    @property
    def pretension_N(self) -> float:
        """The chosen pretension [N]."""
        return self.forecast.pretension_N

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures of the choice."""
        d = self.space.design
        out: dict[str, Any] = self.forecast.summary(d)
        out["pretension_choice"] = "per plan (tension forecast)"
        out["tried_pretensions_N"] = [p for p, _ in self.history]
        return out


def _commands_label(pretension_N: float | None) -> str:
    """What the ``commands`` phase shows: the servo command map of a pretension (None: the default)."""
    at = "the default pretension" if pretension_N is None else f"{pretension_N:.4g} N"
    return f"servo command map at {at}"


def plan_taut(
    design: Design,
    make_plan: Callable[[PlanningSpace], TrajectoryResult],
    statics: StaticsSettings | None = None,
    margin_fraction: float = TENSION_MARGIN_FRACTION,
    model_error: float = MODEL_ERROR,
    phases: Phases = NO_PHASES,
) -> TautPlan:
    """Plan with the smallest pretension (not below the default) whose forecast holds the floor.

    Parameters
    ----------
    design : Design
    make_plan : callable
        ``make_plan(space) -> TrajectoryResult``: path, shaper and plan in a planning space (called
        once per pretension tried; the path may depend on the space, e.g. the experiment's loop).
    statics : StaticsSettings, optional
        Payload and IK method; its pretension, if given, is the first one tried.
    margin_fraction : float
        Floor ``tension_min_N + margin_fraction * swing``; in [0, 10].
    model_error : float
        Relative stiffness and damping error the forecast covers (:func:`forecast_tensions`).
    phases : Phases, optional
        Times (and shows) each pretension tried: ``commands`` (its servo command map) and
        ``forecast`` (its tension forecast), labelled with the pretension; ``make_plan`` may time
        its own steps on the same phases.

    Raises
    ------
    PlanningError
        No pretension within ``tension_max_N`` keeps the forecast within [floor, tension_max_N], or
        the pretension needed moves the workspace border inside the path.
    """
    if not (isinstance(margin_fraction, (int, float)) and math.isfinite(margin_fraction) and 0.0 <= margin_fraction <= 10.0):
        raise InputError("margin_fraction", margin_fraction, "a fraction in [0, 10] of the tension swing")
    statics = statics or StaticsSettings()
    with phases.phase("commands", _commands_label(statics.pretension_N)):
        space = planning_space(design, statics)
    history: list[tuple[float, float]] = []
    for _ in range(MAX_PRETENSION_STEPS + 1):
        try:
            result = make_plan(space)
        except InputError as e:
            if not history:
                raise
            # a higher pretension compresses the backbone more and moves the border inward
            raise PlanningError(
                f"the pretension of {space.commands.pretension_N:.4g} N that the tension forecast asks for moves the "
                f"workspace border inside the path ({e}); plan slower (speed fraction) or give the pretension"
            ) from None
        with phases.phase("forecast", f"tension forecast at {space.commands.pretension_N:.4g} N"):
            fc = forecast_tensions(result.trajectory, model_error)
        history.append((fc.pretension_N, fc.min_N))
        floor = fc.floor_N(design, margin_fraction)
        if fc.max_N > design.tension_max_N:
            raise PlanningError(
                f"forecast tension {fc.max_N:.4g} N above tension_max_N {design.tension_max_N:g} N at pretension "
                f"{fc.pretension_N:.4g} N (tried {[round(p, 4) for p, _ in history]} N)"
            )
        if fc.min_N >= floor:
            return TautPlan(result=result, space=space, forecast=fc, history=tuple(history))
        # secant on (pretension, forecast minimum) once two plans are known: a minimum over perturbed
        # models rises a little slower than the pretension; never less than the shortfall itself
        slope = 1.0
        if len(history) >= 2 and history[-1][1] > history[-2][1]:
            slope = min(_MAX_SLOPE, max(1.0, (history[-1][0] - history[-2][0]) / (history[-1][1] - history[-2][1])))
        pre = fc.pretension_N + slope * (floor - fc.min_N) + _RAISE_EXTRA_N
        if pre > design.tension_max_N:
            break
        with phases.phase("commands", _commands_label(pre)):
            space = planning_space(design, StaticsSettings(payload_kg=statics.payload_kg, pretension_N=pre, method=statics.method))
    raise PlanningError(
        f"no pretension up to tension_max_N {design.tension_max_N:g} N keeps the forecast tensions above the floor "
        f"(pretension, forecast minimum: {[(round(p, 4), round(m, 4)) for p, m in history]} N)"
    )
