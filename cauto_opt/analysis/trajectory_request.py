"""What ``cauto-opt trajectory`` plans: its options as one frozen object, and the plan they make.

The command line, the study report's experiment trajectory and its twin replays all plan through
:func:`plan_request`, so the report shows exactly what the command does. The defaults of
:class:`TrajectoryRequest` *are* the command's defaults (the CLI reads its option defaults from
:data:`DEFAULT_REQUEST`); any other plan the report shows is a request that differs from it in
named fields, printed as the options that select it (:meth:`TrajectoryRequest.cli_options`).

With no pretension given, the pretension is chosen per plan
(:func:`~cauto_opt.analysis.trajectory.tensions.plan_taut`: the smallest, from the static default
on, whose forecast tensions while moving hold the floor); a given pretension is kept and its
forecast reported, with a warning when it falls below that floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from cauto_opt.errors import InputError
from cauto_opt.progress import NO_PHASES, Phases

if TYPE_CHECKING:  # the planner is imported where it is used: the CLI reads the defaults at start-up
    from cauto_opt.analysis.trajectory import (
        PlannerSettings,
        PlanningSpace,
        StaticsSettings,
        TrajectoryResult,
        WaypointPath,
    )
    from cauto_opt.analysis.trajectory.shaping import Shaper
    from cauto_opt.model.design import Design

__all__ = ["DEFAULT_REQUEST", "SHAPINGS", "WAYPOINT_MISSES", "RequestedPlan", "TrajectoryRequest", "plan_request"]

#: Values of ``shaping`` (those of :class:`~cauto_opt.analysis.trajectory.shaping.ShaperKind`).
SHAPINGS = ("none", "zv", "zvd", "ei", "auto")
#: Values of ``waypoint_miss`` (those of :class:`~cauto_opt.analysis.trajectory.planning.WaypointMiss`).
WAYPOINT_MISSES = ("auto", "slow", "stop", "refuse")

#: Command-line option of each request field (the options of ``cauto-opt trajectory``).
_OPTIONS = {
    "rate_hz": "--rate",
    "speed_fraction": "--speed-fraction",
    "stop_at_waypoints": "--stop-at-waypoints",
    "shaping": "--shaping",
    "mode_hz": "--mode-hz",
    "mode_damping": "--mode-damping",
    "payload_kg": "--payload-kg",
    "pretension_N": "--pretension-n",
    "waypoint_miss": "--waypoint-miss",
    "waypoint_tol_deg": "--waypoint-tol-deg",
    "dwell_s": "--dwell-s",
}


@dataclass(frozen=True)
class TrajectoryRequest:
    """The options of one ``cauto-opt trajectory`` plan (defaults: the command's defaults).

    Attributes
    ----------
    rate_hz : float
        Sampling rate of the commands [Hz].
    speed_fraction : float
        Fraction in (0, 1] of the servo velocity, acceleration and jerk limits.
    stop_at_waypoints : bool
        Rest at every waypoint instead of passing through.
    shaping : str
        One of :data:`SHAPINGS`: input shaper against the first bending mode (AUTO: ZVD at the model's mode where the plan
        stops, period rounded down to the sample grid).
    mode_hz, mode_damping : float or None
        Mode the shaper cancels; None: the vertebra-chain model's first bending mode there.
    payload_kg : float or None
        Carried mass the commands hold [kg]; None: the design's.
    pretension_N : float or None
        Pretension of the inverse statics [N]; None: chosen per plan from the tension forecast.
    waypoint_miss : str
        One of :data:`WAYPOINT_MISSES`: what a shaped plan does where its command would miss a
        pass-through waypoint (:class:`~cauto_opt.analysis.trajectory.planning.WaypointMiss`).
    waypoint_tol_deg : float
        Distance within which the command counts as reaching a waypoint [deg].
    dwell_s : float
        Rest at every interior stop once the command is there [s].
    """

    rate_hz: float = 100.0
    speed_fraction: float = 1.0
    stop_at_waypoints: bool = False
    shaping: str = "auto"
    mode_hz: float | None = None
    mode_damping: float | None = None
    payload_kg: float | None = None
    pretension_N: float | None = None
    waypoint_miss: str = "auto"
    waypoint_tol_deg: float = 0.05
    dwell_s: float = 0.0

    def __post_init__(self) -> None:
        # rate, speed fraction, payload and pretension are checked where they are used
        # (PlannerSettings, StaticsSettings), each naming its field
        if self.shaping not in SHAPINGS:
            raise InputError("shaping", self.shaping, f"one of {list(SHAPINGS)}")
        if self.waypoint_miss not in WAYPOINT_MISSES:
            raise InputError("waypoint_miss", self.waypoint_miss, f"one of {list(WAYPOINT_MISSES)}")
        if self.mode_hz is not None and not (isinstance(self.mode_hz, (int, float)) and math.isfinite(self.mode_hz) and self.mode_hz > 0.0):
            raise InputError("mode_hz", self.mode_hz, "a frequency > 0 Hz")

    def planner_settings(self) -> PlannerSettings:
        """The planner's settings of this request."""
        from cauto_opt.analysis.trajectory import PassThrough, PlannerSettings
        from cauto_opt.analysis.trajectory.planning import WaypointMiss

        return PlannerSettings(
            rate_hz=self.rate_hz,
            pass_through=PassThrough.STOP if self.stop_at_waypoints else PassThrough.BLEND,
            speed_fraction=self.speed_fraction,
            waypoint_miss=WaypointMiss(self.waypoint_miss),
            waypoint_tol_deg=self.waypoint_tol_deg,
            dwell_s=self.dwell_s,
        )

    def statics(self) -> StaticsSettings:
        """Load and pretension of the commanded servo angles."""
        from cauto_opt.analysis.trajectory import StaticsSettings

        return StaticsSettings(payload_kg=self.payload_kg, pretension_N=self.pretension_N)

    def shaper(self, space: PlanningSpace, pose: Any) -> Shaper:
        """The shaper of this request, designed at ``pose`` (bending vector where the plan stops)."""
        from cauto_opt.analysis.trajectory.shaping import shaper_for

        return shaper_for(space, self.shaping, pose, self.mode_hz, self.mode_damping, self.rate_hz)

    def cli_options(self) -> list[str]:
        """The ``cauto-opt trajectory`` options that select this request (those differing from the defaults)."""
        out: list[str] = []
        for f in fields(self):
            value, default = getattr(self, f.name), getattr(DEFAULT_REQUEST, f.name)
            if value == default:
                continue
            option = _OPTIONS[f.name]
            if isinstance(value, bool):
                out.append(option)
            elif isinstance(value, str):
                out += [option, value]
            else:
                out += [option, f"{value:.10g}"]
        return out

    def command_line(self, path: str = "experiment") -> str:
        """The command that makes this plan, e.g. ``cauto-opt trajectory --path experiment --shaping none``."""
        return " ".join(["cauto-opt trajectory", "--path", path, *self.cli_options()])


#: ``cauto-opt trajectory`` with no options but ``--path``.
DEFAULT_REQUEST = TrajectoryRequest()


@dataclass(frozen=True)
class RequestedPlan:
    """A plan made by :func:`plan_request`.

    Attributes
    ----------
    request : TrajectoryRequest
    result : TrajectoryResult
    space : PlanningSpace
        Planning space of the pretension planned with.
    shaper : Shaper
        The shaper of the plan (the identity for ``shaping = none``).
    forecast : dict
        The summary's ``tension_forecast`` (figures of the forecast and of the pretension's choice).
    """

    request: TrajectoryRequest
    result: TrajectoryResult
    space: PlanningSpace
    shaper: Shaper
    forecast: dict[str, Any]

    @property
    def pretension_N(self) -> float:
        """The pretension planned with [N]."""
        return float(self.space.commands.pretension_N)

    @property
    def static_default_pretension_N(self) -> float:
        """The first pretension tried: the request's, else the static default (what ``stream`` plans with) [N]."""
        tried = self.forecast.get("tried_pretensions_N")
        return float(tried[0]) if tried else self.pretension_N

    def summary(self) -> dict[str, Any]:
        """What ``cauto-opt trajectory --report-json`` prints about the plan (no file names)."""
        out = self.result.summary()
        out["tension_forecast"] = dict(self.forecast)
        return out


def plan_request(design: Design, request: TrajectoryRequest = DEFAULT_REQUEST, waypoints: WaypointPath | None = None,
                 phases: Phases = NO_PHASES) -> RequestedPlan:
    """Plan ``waypoints`` (None: the paper's experiment path) as ``cauto-opt trajectory`` does.

    ``phases`` times (and shows) the steps: with the pretension chosen per plan all of them inside
    ``pretension_search``, once per pretension tried: ``commands`` (the servo command map),
    ``shaping`` (the shaper, at the model's mode where the plan stops), ``planning``, ``statics``
    and ``checks`` (:func:`~cauto_opt.analysis.trajectory.planning.plan_waypoints`) and
    ``forecast`` (the tension forecast while moving).

    Raises
    ------
    PlanningError
        No pretension keeps the forecast tensions within the limits, or the one needed moves the
        workspace border inside the path (only when the pretension is chosen per plan).
    """
    import numpy as np

    from cauto_opt.analysis.trajectory import experiment_path, plan_waypoints, planning_space
    from cauto_opt.analysis.trajectory.tensions import forecast_tensions, plan_taut

    settings = request.planner_settings()
    shapers: dict[int, Shaper] = {}

    def make_plan(space: PlanningSpace) -> TrajectoryResult:
        path = experiment_path(space) if waypoints is None else waypoints
        path.check_inside(space)  # names a bad waypoint before the shaper's mode is computed there
        with phases.phase("shaping", "shaper design (the mode where the plan stops)"):
            shapers[id(space)] = sh = request.shaper(space, path.points[-1])
        return plan_waypoints(space, path, settings, sh, phases=phases)

    if request.pretension_N is None:
        with phases.phase("pretension_search", "pretension search"):
            taut = plan_taut(design, make_plan, request.statics(), phases=phases)
        return RequestedPlan(request, taut.result, taut.space, shapers[id(taut.space)], taut.summary())
    with phases.phase("commands", f"servo command map at {request.pretension_N:.4g} N"):
        space = planning_space(design, request.statics())
    result = make_plan(space)
    fc = None
    if np.all(np.isfinite(result.trajectory.servo_angles_rad)):
        with phases.phase("forecast", "tension forecast while moving"):
            fc = forecast_tensions(result.trajectory)
    forecast: dict[str, Any] = fc.summary(design) if fc is not None else {}
    forecast["pretension_choice"] = "given (--pretension-n)"
    if fc is not None and fc.min_N < fc.floor_N(design):
        forecast["warning"] = (f"forecast tension {fc.min_N:.3g} N below the floor {fc.floor_N(design):.3g} N while moving: "
                               "tendons may go slack (omit --pretension-n to choose it per plan)")  # fmt: skip
    return RequestedPlan(request, result, space, shapers[id(space)], forecast)
