"""The paper's experiment trajectory (section 3.2) for the study's baseline, planned by
:mod:`cauto_opt.analysis.trajectory` (centre -> border -> once around -> centre, four times).

The plan shown is exactly what ``cauto-opt trajectory --path experiment`` plans by default
(:data:`~cauto_opt.analysis.trajectory_request.DEFAULT_REQUEST`: shaped, pretension chosen per plan);
beside it, labelled with its options, the unshaped plan at the same pretension (``--shaping none
--pretension-n P``), so that the two differ by the shaping alone. The twin extras replay the same two
plans (:mod:`cauto_opt.study.twin_extra`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from cauto_opt.analysis.trajectory import PlanningError
from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST, RequestedPlan, plan_request
from cauto_opt.study.artifacts import BendingBorder, ExperimentTrajectory, PlannedTrajectory, TrajectorySamples

__all__ = ["TRAJECTORY_STORED_RATE_HZ", "ExperimentPlans", "experiment_plans", "experiment_trajectory"]

#: Rate at which the planned samples are stored for the report figure [Hz].
TRAJECTORY_STORED_RATE_HZ = 50.0
_BORDER_SAMPLES = 361
#: The ``--path`` of the experiment.
EXPERIMENT_PATH = "experiment"


@dataclass(frozen=True)
class ExperimentPlans:
    """The experiment planned as ``cauto-opt trajectory`` does by default, and unshaped beside it.

    Attributes
    ----------
    default : RequestedPlan or None
        ``cauto-opt trajectory --path experiment``; None when that command fails (``error``).
    unshaped : RequestedPlan
        ``--shaping none`` at the default plan's pretension (at the static default pretension when
        the default plan failed).
    error : str or None
        Why the default plan failed (the command's message).
    """

    default: RequestedPlan | None
    unshaped: RequestedPlan
    error: str | None = None

    @property
    def shown(self) -> RequestedPlan:
        """The plan the report replays first: the default, else the unshaped one."""
        return self.default if self.default is not None else self.unshaped


def command_line(plan: RequestedPlan) -> str:
    """The command that makes ``plan`` (its options beyond the defaults)."""
    return plan.request.command_line(EXPERIMENT_PATH)


def experiment_plans(design: Any) -> ExperimentPlans:
    """Plan the experiment for ``design`` with the default request, and unshaped at its pretension."""
    from cauto_opt.analysis.trajectory import planning_space

    try:
        default, error = plan_request(design, DEFAULT_REQUEST), None
    except PlanningError as e:
        default, error = None, str(e)
    if default is not None:
        pretension = default.pretension_N
    else:
        pretension = planning_space(design, DEFAULT_REQUEST.statics()).commands.pretension_N  # the static default
    unshaped = plan_request(design, dataclasses.replace(DEFAULT_REQUEST, shaping="none", pretension_N=float(pretension)))
    return ExperimentPlans(default=default, unshaped=unshaped, error=error)


def _stored_plan(plan: RequestedPlan) -> PlannedTrajectory:
    tr = plan.result.trajectory
    step = max(1, int(round(tr.rate_hz / TRAJECTORY_STORED_RATE_HZ)))
    sl = slice(None, None, step)
    phi = np.linspace(0.0, 2.0 * np.pi, _BORDER_SAMPLES)
    rad = np.asarray(plan.space.radial_limit(phi), float)
    return PlannedTrajectory(
        command=command_line(plan),
        shaping=plan.request.shaping,
        pretension_N=plan.pretension_N,
        summary=plan.summary(),
        samples=TrajectorySamples(
            time_s=tr.time_s[sl].tolist(),
            ux_rad=tr.position[sl, 0].tolist(),
            uy_rad=tr.position[sl, 1].tolist(),
            theta_rad=tr.theta_rad[sl].tolist(),
            phi_rad=tr.phi_rad[sl].tolist(),
            servo_angles_rad=tr.servo_angles_rad[sl].tolist(),
        ),
        border=BendingBorder(ux_rad=(rad * np.cos(phi)).tolist(), uy_rad=(rad * np.sin(phi)).tolist()),
    )


def experiment_trajectory(study: Any, plans: ExperimentPlans | None = None) -> dict[str, Any]:
    """The experiment for ``study.base`` as ``cauto-opt trajectory`` plans it, for the report (JSON-ready).

    ``plans``: already made for ``study.base`` (shared with the twin extras), else planned here.

    Returns
    -------
    dict
        The stored :class:`~cauto_opt.study.artifacts.ExperimentTrajectory`: the plan shown (the default; the unshaped one if the default failed): ``command`` (what
        makes it), ``shaping``, ``pretension_N``, ``summary`` (what ``--report-json`` prints: the
        planner's scalar results, paper Table 3 comparisons, ``tension_forecast``), ``samples``
        (``time_s``, ``ux_rad``, ``uy_rad``, ``theta_rad``, ``phi_rad``, ``servo_angles_rad`` at
        :data:`TRAJECTORY_STORED_RATE_HZ`), ``border`` (workspace border ``ux_rad``, ``uy_rad`` at
        that pretension); ``default_command`` and ``default_error`` (None when the default plan is
        the one shown); ``unshaped``: the same keys for the unshaped plan, when the default is shown.
    """
    plans = plans if plans is not None else experiment_plans(study.base)
    shown = _stored_plan(plans.shown)
    return ExperimentTrajectory(
        **{f.name: getattr(shown, f.name) for f in dataclasses.fields(shown)},
        default_command=DEFAULT_REQUEST.command_line(EXPERIMENT_PATH),
        default_error=plans.error,
        unshaped=_stored_plan(plans.unshaped) if plans.default is not None else None,
    ).to_json()
