"""Twin metrics of one design: how it really moves, from the MuJoCo twin.

Each design of a study that names a ``twin_*`` metric gets the same standard excitation (the
study's ``[twin]`` table, :class:`~cauto_opt.study.schema.TwinSettings`): a rest-to-rest point-to-point
move from the straight torso to the bending vector ``(theta, phi)``, planned by the project's
trajectory planner (:func:`cauto_opt.analysis.trajectory.plan_waypoints` with two waypoints, at ``speed_fraction``
of the servo limits, input-shaped as ``cauto-opt trajectory --shaping`` would shape it, the servo
commands of the planner's inverse statics under the payload), quantised to pulse widths as the servos
receive them and replayed in the twin of the design (:func:`cauto_opt.twin.shaping.replay_plan`:
servo slew on, 1 ms steps, ``settle_s`` after the last command). The planner's own after-sampling
statics checks are skipped: the twin is the check here.

From that replay (:class:`cauto_opt.twin.shaping.PlanReplay`, its summary
:attr:`cauto_opt.twin.replay.ReplayResult.summary`):

``twin_residual_sway_m``
    Largest distance of {S} from the twin's static equilibrium under the final command after the
    move has stopped (the summary's stop at the end of the move, ``amplitude_mm``).
``twin_slack_fraction_moving``
    Fraction of the 1 ms steps of the move (first command to the instant the commands stop
    changing, the replay summary's ``move_end_s``; the settle time is not counted) during which at
    least one tendon is slack (tension below ``tension_min_N``). Former name: ``twin_slack_fraction``.
``twin_peak_tension_N``
    Largest tendon tension over the whole replay (the summary's ``tension_peak_N``, all tendons).
``twin_tracking_error_m``
    Largest distance of {S} from the project's quasi-static plan at the command instants (the
    summary's ``tracking_error_mm`` ``max``).

``twin_model_error_m`` is static and needs no replay: at each pose of ``model_error_poses_deg`` the
planner's inverse statics (the design's backbone model, the same payload, the planner's pretension
level) gives the tendon tensions that hold it; the twin is solved with those tensions as fixed loads
(:func:`cauto_opt.twin.statics.twin_statics`) and the design's backbone model with the same tensions
and load (:func:`cauto_opt.twin.compare.compare_with_models`), as ``cauto-opt twin errors`` does.
The metric is the largest distance of the model's {S} from the twin's over the poses the tendons can
hold; a pose they cannot hold is skipped, and a design that holds none of them fails.

MuJoCo is imported only here, and this module only for a study that names a twin metric.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.model.design import Design
from cauto_opt.study.metrics import METRICS, Metric, Provider

__all__ = ["REPLAY_METRICS", "TWIN_METRICS", "TwinMetricError", "twin_excitation", "twin_metrics"]

#: Every metric of the twin provider.
TWIN_METRICS = tuple(m for m, info in METRICS.items() if info.provider is Provider.TWIN)
#: The twin metrics read off the replay of the excitation (the others need no replay).
REPLAY_METRICS = (Metric.TWIN_RESIDUAL_SWAY, Metric.TWIN_SLACK_FRACTION_MOVING, Metric.TWIN_PEAK_TENSION, Metric.TWIN_TRACKING_ERROR)
_MM = 1e-3


class TwinMetricError(RuntimeError):
    """The twin evaluation of a design failed (planning, the MuJoCo run, or no pose held); the
    design is recorded as failed with this message."""


def _bending_vector(theta_rad: float, phi_rad: float) -> np.ndarray:
    return theta_rad * np.array([np.cos(phi_rad), np.sin(phi_rad)])


def _space(design: Design, settings: Any) -> Any:
    from cauto_opt.analysis.trajectory import PlanningError, planning_space
    from cauto_opt.analysis.trajectory.commands import StaticsSettings

    try:
        return planning_space(design, StaticsSettings(payload_kg=settings.payload_kg))
    except PlanningError as e:
        raise TwinMetricError(f"the planning space of the twin excitation failed: {e}") from None


def twin_excitation(design: Design, settings: Any, space: Any = None) -> Any:
    """The servo commands of the standard excitation (see the module docstring).

    Parameters
    ----------
    design : Design
    settings : TwinSettings
    space : PlanningSpace, optional
        The design's planning space under ``settings.payload_kg`` (built when not given).

    Returns
    -------
    ServoCommands
        Times (K,) [s] and pulse-quantised servo angles (K, n) [rad].
    """
    from cauto_opt.analysis.trajectory import PlannerSettings, PlanningError, WaypointPath, plan_waypoints
    from cauto_opt.analysis.trajectory.shaping import shaper_for
    from cauto_opt.twin.shaping import commands_of

    space = space or _space(design, settings)
    target = _bending_vector(settings.theta_rad, settings.phi_rad)
    path = WaypointPath(np.stack([np.zeros(2), target]))
    try:  # before the shaper's mode is computed at the target (as cauto-opt trajectory does)
        path.check_inside(space)
    except InputError as e:
        theta, phi = np.degrees(settings.theta_rad), np.degrees(settings.phi_rad)
        raise InputError("twin.theta_deg", float(theta), f"{e.allowed} at twin.phi_deg = {phi:g} for this design") from None
    planner = PlannerSettings(rate_hz=settings.rate_hz, speed_fraction=settings.speed_fraction, check_tensions=False)
    try:
        shaper = shaper_for(space, settings.shaping, target, rate_hz=settings.rate_hz)
        plan = plan_waypoints(space, path, planner, shaper=shaper)
    except PlanningError as e:
        raise TwinMetricError(f"planning the twin excitation failed: {e}") from None
    tr = plan.trajectory
    angles = np.asarray(tr.servo_angles_rad, float)
    if not np.all(np.isfinite(angles)):
        raise TwinMetricError("the twin excitation has undefined servo commands (the inverse statics failed at some samples)")
    return commands_of(design, np.asarray(tr.time_s, float), angles, source="study twin excitation")


def _replay_metrics(design: Design, settings: Any, space: Any) -> dict[str, float]:
    from cauto_opt.twin.engine import SimulationError
    from cauto_opt.twin.shaping import replay_plan

    commands = twin_excitation(design, settings, space)
    try:
        pr = replay_plan(design, commands, payload_kg=settings.payload_kg, settle_s=settings.settle_s)
    except SimulationError as e:
        raise TwinMetricError(str(e)) from None
    return {
        Metric.TWIN_RESIDUAL_SWAY.value: _MM * pr.sway_mm,
        Metric.TWIN_SLACK_FRACTION_MOVING.value: pr.slack_fraction_moving,
        Metric.TWIN_PEAK_TENSION.value: pr.peak_tension_N,
        Metric.TWIN_TRACKING_ERROR.value: _MM * float(pr.result.summary["tracking_error_mm"]["max"]),
    }


def _model_error(design: Design, settings: Any, space: Any) -> float:
    from cauto_opt.twin.compare import compare_with_models, project_load
    from cauto_opt.twin.engine import SimulationError, Twin
    from cauto_opt.twin.mjcf import twin_spec
    from cauto_opt.twin.statics import twin_statics

    u = np.array([_bending_vector(t, p) for t, p in settings.model_error_poses_rad])
    ik = space.commands.exact(u)
    held = np.flatnonzero(np.asarray(ik.ok, bool))
    if held.size == 0:
        shown = [[round(float(np.degrees(t)), 6), round(float(np.degrees(p)), 6)] for t, p in settings.model_error_poses_rad]
        raise TwinMetricError(f"no pose of twin.model_error_poses_deg {shown} can be held by the tendons of this design")
    load = project_load(design, settings.payload_kg, None, None)
    model = design.backbone_model
    errors = []
    try:
        twin = Twin(design, twin_spec(design, payload_kg=settings.payload_kg))
        for k in held:
            st = twin_statics(design, tensions=ik.tensions_N[k], twin=twin)
            res = compare_with_models(design, st, load, models=(model,))[model]
            if "error" in res:
                raise TwinMetricError(f"backbone model {model}: {res['error']}")
            errors.append(res["tip_error_mm"])
    except SimulationError as e:
        raise TwinMetricError(str(e)) from None
    return _MM * float(max(errors))


def twin_metrics(design: Design, settings: Any, wanted: Collection[Metric] = TWIN_METRICS) -> dict[str, float]:
    """The twin metrics of ``design`` (see the module docstring).

    Parameters
    ----------
    design : Design
    settings : TwinSettings
        The study's excitation.
    wanted : collection of Metric
        Metrics the study names: the replay runs if one of :data:`REPLAY_METRICS` is among them (and
        then yields all four), the model error is computed if it is.

    Returns
    -------
    dict
        Metric value -> float (SI).

    Raises
    ------
    TwinMetricError
        Planning or the MuJoCo run failed, or no model-error pose is held.
    InputError
        The excitation does not fit the design (e.g. its target is outside the design's workspace).
    """
    wanted = set(wanted)
    out: dict[str, float] = {}
    if not wanted & set(TWIN_METRICS):
        return out
    space = _space(design, settings)
    if wanted & set(REPLAY_METRICS):
        out.update(_replay_metrics(design, settings, space))
    if Metric.TWIN_MODEL_ERROR in wanted:
        out[Metric.TWIN_MODEL_ERROR.value] = _model_error(design, settings, space)
    return out
