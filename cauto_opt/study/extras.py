"""Report extras computed once per study for its baseline design and stored as artifacts.

``tendon_range``
    The paper's section 3.1 numbers for the baseline: bending limit, tendon length range (paper
    Table 2 prints [120.0; 138.0] mm for the prototype), reach, height, servo angles.
``experiment_trajectory``
    The paper's section 3.2 experiment (centre -> border -> once around -> centre) as
    ``cauto-opt trajectory --path experiment`` plans it by default, and unshaped beside it
    (:mod:`cauto_opt.study.trajectory_extra`), when the trajectory package is installed.
``twin``, ``shaped_trajectories``
    The experiment path replayed in the MuJoCo twin, its modes and error maps; shaped vs unshaped
    (:mod:`cauto_opt.study.twin_extra`).
``calibration``
    A calibrated baseline against the assumed design (:mod:`cauto_opt.study.calibration_extra`).
``experiment_recording``
    The paper's experiment from a recording of the scripted experiment on a co-simulated board (the
    twin of the baseline as plant; :mod:`cauto_opt.study.experiment_extra`), its files in the
    results directory's ``experiment/``.
``closed_loop``
    Closed against open loop on the experiment path on the co-simulated board, on the nominal and
    disturbed plants (payload, base roll, softer backbone, all three, a payload step, a sensor loss;
    :mod:`cauto_opt.study.closed_loop_extra`), its series in the results directory's ``closed_loop/``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.model.servo import servo_angles_from_tendon_lengths
from cauto_opt.progress import NO_PHASES, Phases
from cauto_opt.study.artifacts import (
    TendonRange,
    TendonSpan,
    WorkspaceSummary,
    WrenchGrid,
    WrenchMapArtifact,
    WrenchWorkspaceData,
    from_json,
    to_json,
)
from cauto_opt.study.schema import Extra, Study

__all__ = [
    "PAPER_TENDON_RANGE_MM",
    "WRENCH_MAP_ARTIFACTS",
    "compute_extras",
    "tendon_range",
    "workspace_from_dict",
    "workspace_to_dict",
    "wrench_maps",
    "wrench_workspace_from_dict",
    "wrench_workspace_to_dict",
]

#: Tendon length range of the prototype, paper Table 2 [mm].
PAPER_TENDON_RANGE_MM = (120.0, 138.0)
_TRAJECTORY_MODULE = "cauto_opt.analysis.trajectory"
#: Grid of the stored workspace surface (paper Fig. 5) of the baseline.
_SURFACE_N_THETA = 21
_SURFACE_N_PHI = 73


def workspace_to_dict(ws: Any) -> dict[str, Any]:
    """A :class:`~cauto_opt.analysis.workspace.Workspace` as JSON-ready data (inverse: :func:`workspace_from_dict`)."""
    return {
        "phi": ws.phi.tolist(),
        "theta_max": ws.theta_max.tolist(),
        "limit": [lim.value for lim in ws.limit],
        "theta": ws.theta.tolist(),
        "positions": ws.positions.tolist(),
        "tendon_length_range_m": list(ws.tendon_length_range_m),
        "reach_radius_m": ws.reach_radius_m,
        "height_range_m": list(ws.height_range_m),
        "surface_area_m2": ws.surface_area_m2,
        "orientation_cone_deg": list(ws.orientation_cone_deg),
        "dl_m": ws.dl_m,
    }


def workspace_from_dict(data: Mapping[str, Any]) -> Any:
    """Rebuild the stored :class:`~cauto_opt.analysis.workspace.Workspace` (no recomputation)."""
    from cauto_opt.analysis.workspace import Limit, Workspace

    return Workspace(
        phi=np.asarray(data["phi"], float),
        theta_max=np.asarray(data["theta_max"], float),
        limit=tuple(Limit(v) for v in data["limit"]),
        theta=np.asarray(data["theta"], float),
        positions=np.asarray(data["positions"], float),
        tendon_length_range_m=tuple(data["tendon_length_range_m"]),
        reach_radius_m=float(data["reach_radius_m"]),
        height_range_m=tuple(data["height_range_m"]),
        surface_area_m2=float(data["surface_area_m2"]),
        orientation_cone_deg=tuple(data["orientation_cone_deg"]),
        dl_m=float(data["dl_m"]),
    )


def tendon_range(study: Study) -> dict[str, Any]:
    """Workspace and tendon range of the baseline design (JSON-ready, mm and deg as named): the
    stored :class:`~cauto_opt.study.artifacts.TendonRange`."""
    from cauto_opt.analysis.workspace import geometric_workspace, uniform_forward_kinematics

    design = study.base
    ws = geometric_workspace(design, n_theta=study.evaluation.n_theta, n_phi=study.evaluation.n_phi + 1)
    q = np.stack([ws.theta, np.broadcast_to(ws.phi, ws.theta.shape), np.zeros(ws.theta.shape), np.zeros(ws.theta.shape)], -1)
    lengths = uniform_forward_kinematics(design, q)[1].reshape(-1, design.n_tendons)
    servo = np.degrees(servo_angles_from_tendon_lengths(design, lengths))
    per_tendon = tuple(
        TendonSpan(
            tendon=i + 1,
            length_min_mm=float(1e3 * lengths[:, i].min()),
            length_max_mm=float(1e3 * lengths[:, i].max()),
            servo_min_deg=float(servo[:, i].min()),
            servo_max_deg=float(servo[:, i].max()),
        )
        for i in range(design.n_tendons)
    )
    surf = geometric_workspace(design, n_theta=_SURFACE_N_THETA, n_phi=_SURFACE_N_PHI)
    return TendonRange(
        design=design.name,
        workspace=WorkspaceSummary.of(ws.metrics()),
        surface=workspace_to_dict(surf),
        per_tendon=per_tendon,
        paper_tendon_range_mm=PAPER_TENDON_RANGE_MM,
        paper_source="paper Table 2 (tendon length l_i)",
    ).to_json()


def trajectory_available() -> bool:
    """Whether the trajectory package is installed."""
    try:
        return importlib.util.find_spec(_TRAJECTORY_MODULE) is not None
    except ModuleNotFoundError:
        return False


#: Artifact names of the stored tension-feasibility maps (:class:`~cauto_opt.study.artifacts.WrenchMapArtifact`).
WRENCH_MAP_ARTIFACTS = WrenchMapArtifact.NAMES
_MAP_ARRAYS = tuple(f.name for f in dataclasses.fields(WrenchGrid) if f.name != "binding")


def wrench_workspace_data(ws: Any) -> WrenchWorkspaceData:
    """A :class:`~cauto_opt.analysis.wrench.WrenchWorkspace` as stored (load cases omitted)."""
    m = ws.map
    return WrenchWorkspaceData(
        feasible_fraction=ws.feasible_fraction,
        theta_max_all_directions_rad=ws.theta_max_all_directions_rad,
        theta_feasible_per_direction_rad=np.asarray(ws.theta_feasible_per_direction_rad).tolist(),
        center_feasible=bool(ws.center_feasible),
        map=WrenchGrid(
            **{k: np.asarray(getattr(m, k)).tolist() for k in _MAP_ARRAYS},
            # the limits that set each pose's tension margin (the report shows them on hover)
            binding=np.asarray(m.binding).astype(str).tolist() if m.binding is not None else None,
        ),
    )


def wrench_workspace_to_dict(ws: Any) -> dict[str, Any]:
    """A :class:`~cauto_opt.analysis.wrench.WrenchWorkspace` as JSON-ready data (load cases omitted)."""
    return to_json(wrench_workspace_data(ws))


def wrench_workspace_from_dict(data: Mapping[str, Any] | WrenchWorkspaceData, study: Study) -> Any:
    """Rebuild a stored :class:`~cauto_opt.analysis.wrench.WrenchWorkspace` (no recomputation)
    from its JSON or its :class:`~cauto_opt.study.artifacts.WrenchWorkspaceData`."""
    from cauto_opt.analysis.wrench import WrenchMap, WrenchWorkspace
    from cauto_opt.study.wrench_metrics import wrench_load_case

    d = data if isinstance(data, WrenchWorkspaceData) else from_json(WrenchWorkspaceData, data)
    arrays = {k: np.asarray(getattr(d.map, k), dtype=bool if k in WrenchGrid.BOOLEAN else float) for k in _MAP_ARRAYS}
    binding = np.asarray(d.map.binding, dtype=str) if d.map.binding is not None else None  # absent in older stores
    wmap = WrenchMap(**arrays, load_cases=tuple(wrench_load_case(lc) for lc in study.load_cases), binding=binding)
    return WrenchWorkspace(
        feasible_fraction=float(d.feasible_fraction),
        theta_max_all_directions_rad=float(d.theta_max_all_directions_rad),
        theta_feasible_per_direction_rad=np.asarray(d.theta_feasible_per_direction_rad, float),
        center_feasible=bool(d.center_feasible),
        map=wmap,
    )


def wrench_maps(study: Study, chosen: Mapping[str, Any], have: Mapping[str, Any], phases: Phases = NO_PHASES) -> dict[str, Any]:
    """Tension-feasibility maps of the baseline and the best design (label -> evaluation), as artifacts.

    Computed with :func:`cauto_opt.study.wrench_metrics.wrench_workspace` on the study's pose grid,
    only for designs whose stored map is missing or belongs to another design; each map is a phase
    of ``phases`` named by its label.
    """
    from cauto_opt.study.metrics import METRICS, Provider, provider_available

    if not study.load_cases or not provider_available(Provider.WRENCH):
        return {}
    if not any(METRICS[m].provider is Provider.WRENCH for m in study.metrics_needed):
        return {}
    from cauto_opt.study.wrench_metrics import wrench_workspace

    out: dict[str, Any] = {}
    for label, ev in chosen.items():
        name = WRENCH_MAP_ARTIFACTS[label]
        if ev is None or ev.result.status.value != "ok":
            continue
        stored = WrenchMapArtifact.stored(have, name)
        if stored is not None and stored.key == ev.task.key:
            continue
        design = study.base.replace(**dict(ev.values))
        with phases.phase(label, f"{label} design"):
            ws = wrench_workspace(design, study.load_cases, study.evaluation.n_theta, study.evaluation.n_phi)
        out[name] = WrenchMapArtifact(key=ev.task.key, values=dict(ev.values), workspace=wrench_workspace_data(ws)).to_json()
    return out


def compute_extras(study: Study, have: Mapping[str, Any], phases: Phases = NO_PHASES, directory: str | Path | None = None) -> dict[str, Any]:
    """Extras of ``study`` not yet in ``have`` (name -> JSON-ready value); ``directory``: the results
    directory (where ``experiment_recording`` writes its recording and figures; without it that extra
    is skipped).

    Each step is a phase of ``phases`` (timed, and shown while it runs): ``tendon_range``,
    ``experiment_plans`` (the experiment path planned once for the trajectory and twin extras),
    ``experiment_trajectory``, ``twin`` (with its own phases, :func:`cauto_opt.study.twin_extra.twin_extras`)
    ``calibration`` and ``experiment_recording`` (its phases ``experiment_recording_stream`` and
    ``experiment_recording_section``, :func:`cauto_opt.study.experiment_extra.experiment_recording`)
    and ``closed_loop`` (its phases ``closed_loop_space`` and one per case,
    :func:`cauto_opt.study.closed_loop_extra.closed_loop_comparison`; skipped without ``directory``).
    """
    out: dict[str, Any] = {}
    if Extra.TENDON_RANGE in study.extras and Extra.TENDON_RANGE.value not in have:
        with phases.phase("tendon_range", "tendon range and workspace of the baseline"):
            out[Extra.TENDON_RANGE.value] = tendon_range(study)
    want_trajectory = Extra.EXPERIMENT_TRAJECTORY in study.extras and Extra.EXPERIMENT_TRAJECTORY.value not in have
    want_twin = Extra.TWIN in study.extras and Extra.TWIN.value not in have
    want_shaped = Extra.SHAPED_TRAJECTORIES in study.extras and Extra.SHAPED_TRAJECTORIES.value not in have
    want_twin_extras = (want_twin or want_shaped) and twin_available()
    if trajectory_available() and (want_trajectory or want_twin_extras):
        # the experiment as `cauto-opt trajectory` plans it by default (and unshaped beside it), planned
        # once and shown by the trajectory section and replayed by the twin sections
        from cauto_opt.study.trajectory_extra import experiment_plans, experiment_trajectory

        with phases.phase("experiment_plans", "planning the experiment path (as cauto-opt trajectory --path experiment)"):
            plans = experiment_plans(study.base)
        if want_trajectory:
            with phases.phase("experiment_trajectory", "experiment trajectory section"):
                out[Extra.EXPERIMENT_TRAJECTORY.value] = experiment_trajectory(study, plans)
        if want_twin_extras:
            from cauto_opt.study.twin_extra import twin_extras

            with phases.phase("twin", "twin", show=False):
                out.update(twin_extras(study, want_twin, want_shaped, plans=plans, phases=phases))
    if Extra.CALIBRATION in study.extras and Extra.CALIBRATION.value not in have:
        from cauto_opt.study.calibration_extra import calibration_comparison

        with phases.phase("calibration", "calibrated baseline against the assumed design"):
            out[Extra.CALIBRATION.value] = calibration_comparison(study)
    want_recording = Extra.EXPERIMENT_RECORDING in study.extras and Extra.EXPERIMENT_RECORDING.value not in have
    if want_recording and directory is not None and trajectory_available() and twin_available():
        from cauto_opt.study.experiment_extra import experiment_recording

        with phases.phase("experiment_recording", "the paper's experiment from a co-simulated recording", show=False):
            out[Extra.EXPERIMENT_RECORDING.value] = experiment_recording(study.base, directory, phases=phases)
    want_closed = Extra.CLOSED_LOOP in study.extras and Extra.CLOSED_LOOP.value not in have
    if want_closed and directory is not None and trajectory_available() and twin_available():
        from cauto_opt.study.closed_loop_extra import closed_loop_comparison

        with phases.phase("closed_loop", "closed against open loop on the experiment path, with disturbances", show=False):
            out[Extra.CLOSED_LOOP.value] = closed_loop_comparison(study.base, directory, phases=phases)
    return out


def twin_available() -> bool:
    """Whether MuJoCo (the twin's engine) is installed."""
    return importlib.util.find_spec("mujoco") is not None
