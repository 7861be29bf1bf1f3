"""Report extras of the MuJoCo twin (replay and shaped trajectories), computed once per study for its baseline.

``twin``
    The paper's experiment path as ``cauto-opt trajectory --path experiment`` plans it by default
    (the plan of the ``experiment_trajectory`` extra, :func:`cauto_opt.study.trajectory_extra.experiment_plans`)
    replayed in the twin (:func:`cauto_opt.twin.shaping.replay_plan`, servo slew on, 1.5 s settle):
    the replay summary, planned vs simulated bending, tensions and the distance of {S} from the
    plan and from the twin's equilibrium under the final command, stored at
    :data:`TWIN_STORED_RATE_HZ`; the twin's first modes at the servo-held straight pose
    (:func:`cauto_opt.twin.modes.twin_modes`); the error maps of the project models against the
    twin on the default grid of ``cauto-opt twin errors`` (:func:`cauto_opt.twin.error_maps.error_map`);
    optionally an animation of the replay (``animation``, :mod:`cauto_opt.study.twin_render`); the
    positions of every vertebra disk at up to :data:`CHAIN_MAX_FRAMES` instants of the replay
    (``chain``, :func:`chain_frames`: the report's 3D view; stores made before it have none); and
    the replay summary of the unshaped plan beside it (``unshaped``: ``--shaping none`` at the same
    pretension).
``shaped_trajectories``
    The same two replays side by side: the default plan (``--shaping auto``: ZVD at the model's
    first bending mode where the plan stops) against the unshaped one: stop time, residual sway,
    smallest tension and slack fraction while moving (:class:`cauto_opt.twin.shaping.PlanReplay`),
    and sway and smallest tension over time for the plot.

Everything is JSON-ready and stored as study artifacts: ``cauto-opt study report`` redraws it
without running the twin.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from cauto_opt.model.configuration import bending_coordinates_from_configuration
from cauto_opt.model.orientation import bending_from_rotation, rotation_from_euler_zyx
from cauto_opt.progress import NO_PHASES, Phases
from cauto_opt.study.artifacts import ShapedTrajectories, TwinReplay

__all__ = [
    "CHAIN_MAX_FRAMES",
    "TWIN_STORED_RATE_HZ",
    "chain_frames",
    "error_map_from_dict",
    "error_map_to_dict",
    "twin_extras",
]

#: Rate at which the replay samples are stored for the report figures [Hz].
TWIN_STORED_RATE_HZ = 50.0
#: Modes listed in the report.
TWIN_MODES_SHOWN = 6
#: Time after the last command the replays continue [s] (as :func:`replay_plan`).
SETTLE_S = 1.5
#: The sway plots start this long before the final stop [s].
SWAY_WINDOW_BEFORE_S = 0.3
#: At most this many instants of the replay's vertebra chain are stored (``chain``: the report's 3D view).
CHAIN_MAX_FRAMES = 200


def _bending_vector_from_log(res: Any) -> np.ndarray:
    """Bending vector u = theta (cos phi, sin phi) of {S} from the logged IMU orientation [rad], (S, 2)."""
    rpy = np.radians(np.stack([res.column(c) for c in ("roll_deg", "pitch_deg", "yaw_deg")], -1))
    theta, phi, dphi = np.moveaxis(bending_from_rotation(rotation_from_euler_zyx(rpy)), -1, 0)
    return bending_coordinates_from_configuration(np.stack([theta, phi, np.zeros_like(theta), dphi], -1))[:, :2]


def _plan_at(tr: Any, t: np.ndarray) -> np.ndarray:
    """Planned bending vector at times ``t`` (zero-order hold of the samples, last sample after the end)."""
    k = np.clip(np.searchsorted(tr.time_s, t + 1e-9, side="right") - 1, 0, tr.time_s.size - 1)
    return tr.position[k]


def _stored_rows(res: Any) -> np.ndarray:
    t = res.column("time_s")
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    step = max(1, int(round(1.0 / (TWIN_STORED_RATE_HZ * dt))))
    return np.arange(0, t.size, step)


def _tip_m(res: Any) -> np.ndarray:
    return 1e-3 * np.column_stack([res.column(c) for c in ("tip_x_mm", "tip_y_mm", "tip_z_mm")])


def _final_equilibrium_m(design: Any, commands: Any) -> np.ndarray:
    from cauto_opt.twin.statics import twin_statics

    return np.asarray(twin_statics(design, servo_angles_rad=commands.angles_rad[-1]).position, float)


def _replay(design: Any, tr: Any) -> tuple[Any, Any, np.ndarray]:
    from cauto_opt.twin.shaping import commands_of, replay_plan

    cmds = commands_of(design, tr.time_s, tr.servo_angles_rad, source="experiment path")
    pr = replay_plan(design, cmds, settle_s=SETTLE_S)
    return pr, cmds, _final_equilibrium_m(design, cmds)


def _twin_section(design: Any, space: Any, tr: Any, pr: Any, eq: np.ndarray) -> dict[str, Any]:
    from cauto_opt.model.statics import batch_forward_kinematics

    res = pr.result
    n = design.n_tendons
    rows = _stored_rows(res)
    t = res.column("time_s")[rows]
    u_twin = _bending_vector_from_log(res)[rows]
    u_plan = _plan_at(tr, t)
    plan_tip = batch_forward_kinematics(design, space.coordinates(u_plan))[0][..., :3, 3]  # the design's model, the plan's shape
    tip = _tip_m(res)[rows]
    tensions = np.column_stack([res.column(f"tension{i + 1}_N")[rows] for i in range(n)])
    return {
        "design": design.name,
        "vertebrae": design.vertebra_count,
        "settle_s": SETTLE_S,
        "summary": res.summary,
        "plan_replay": pr.row(),
        "samples": {
            "time_s": t.tolist(),
            "plan_ux_rad": u_plan[:, 0].tolist(),
            "plan_uy_rad": u_plan[:, 1].tolist(),
            "twin_ux_rad": u_twin[:, 0].tolist(),
            "twin_uy_rad": u_twin[:, 1].tolist(),
            "tensions_N": tensions.tolist(),
            "distance_from_plan_mm": (1e3 * np.linalg.norm(tip - plan_tip, axis=1)).tolist(),
            "distance_from_final_equilibrium_mm": (1e3 * np.linalg.norm(tip - eq, axis=1)).tolist(),
        },
        "tension_min_N": design.tension_min_N,
        "tension_max_N": design.tension_max_N,
    }


def chain_frames(design: Any, commands: Any, settle_s: float = SETTLE_S, max_frames: int = CHAIN_MAX_FRAMES) -> dict[str, Any]:
    """Positions of every vertebra disk over the replay of ``commands`` (the twin as
    :func:`cauto_opt.twin.replay.replay` runs it: at rest under the first command, servo slew, 1 ms
    steps, ``settle_s`` after the last command), at ``max_frames`` instants at most, evenly spaced
    from the start to the end: ``time_s`` (F,) and ``disks_mm`` (F, N + 1, 3), disk 0 the base, disk N
    {S}, in {S0} [mm]."""
    import mujoco
    from mujoco import rollout

    from cauto_opt.twin.engine import Twin
    from cauto_opt.twin.mjcf import twin_spec
    from cauto_opt.twin.replay import slew_limited, start_at_rest

    twin = Twin(design, twin_spec(design))
    m, d = twin.model, twin.data
    t_cmd, ang = commands.time_s, commands.angles_rad
    ctrl_all, _ = start_at_rest(design, twin, ang)
    dt = float(m.opt.timestep)
    n_steps = int(math.floor((float(t_cmd[-1]) + float(settle_s)) / dt + 1e-9))
    step_cmd = np.searchsorted(t_cmd, np.arange(n_steps + 1) * dt + 1e-9, side="right") - 1
    step_ctrl = slew_limited(ctrl_all[step_cmd[:-1]], ctrl_all[0], design.servo_max_velocity_rad_s * design.spool_radius_m * dt)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)
    qpos0 = np.array(d.qpos)
    if n_steps:
        states = rollout.rollout(m, d, state0[None, :], step_ctrl[None, :, :])[0][0]
        qpos = np.vstack([qpos0[None, :], states[:, 1 : 1 + m.nq]])  # the full-physics state: time, then qpos
    else:
        qpos = qpos0[None, :]
    rows = np.unique(np.linspace(0, qpos.shape[0] - 1, min(int(max_frames), qpos.shape[0])).round().astype(int))
    disks = np.empty((rows.size, len(twin.disk_bodies), 3))
    for i, k in enumerate(rows):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(m, d)
        disks[i] = d.xpos[twin.disk_bodies]
    return {"time_s": (rows * dt).tolist(), "disks_mm": (1e3 * disks).tolist(),
            "note": "vertebra disk positions of the replay (disk 0 the base, the last {S}), evenly spaced instants"}  # fmt: skip


def _sway_series(pr: Any, eq: np.ndarray) -> dict[str, Any]:
    res = pr.result
    rows = _stored_rows(res)
    t = res.column("time_s")
    keep = rows[t[rows] >= pr.stop_s - SWAY_WINDOW_BEFORE_S]
    ten = np.column_stack([res.column(f"tension{i + 1}_N") for i in range(res.n_tendons)])
    return {
        "sway_time_s": t[keep].tolist(),
        "sway_mm": (1e3 * np.linalg.norm(_tip_m(res)[keep] - eq, axis=1)).tolist(),
        "time_s": t[rows].tolist(),
        "min_tension_N": np.min(ten[rows], axis=1).tolist(),
    }


def _modes(design: Any) -> dict[str, Any]:
    from cauto_opt.twin.modes import twin_modes

    mr = twin_modes(design)
    return {
        "pose": "servo-held straight torso, every tendon at 4 x tension_min_N (cauto-opt twin modes default)",
        "overdamped": int(mr.overdamped),
        "modes": [
            {"kind": m.kind, "frequency_Hz": float(m.frequency_Hz), "damped_frequency_Hz": float(m.damped_frequency_Hz),
             "damping_ratio": float(m.damping_ratio), "nodes": int(m.nodes),
             "energy_share": {k: float(v) for k, v in m.energy_share.items()}}  # fmt: skip
            for m in mr.modes[:TWIN_MODES_SHOWN]
        ],
    }


_EMAP_BOOL = ("held", "twin_stable", "twin_converged")
_EMAP_FLOAT = ("payloads_kg", "theta_deg", "phi_deg", "tensions_N", "twin_position_mm", "twin_configuration_deg")


def error_map_to_dict(emap: Any) -> dict[str, Any]:
    """An :class:`~cauto_opt.twin.error_maps.ErrorMap` as JSON-ready data (NaN as None)."""

    def fl(a: Any) -> Any:
        a = np.asarray(a, float)
        return np.where(np.isfinite(a), a, None).tolist()

    out: dict[str, Any] = {k: fl(getattr(emap, k)) for k in _EMAP_FLOAT}
    out.update({k: np.asarray(getattr(emap, k), bool).tolist() for k in _EMAP_BOOL})
    out["binding"] = np.asarray(emap.binding).astype(str).tolist()
    for k in ("tip_error_mm", "orientation_error_deg"):
        out[k] = {m: fl(v) for m, v in getattr(emap, k).items()}
    out["model_converged"] = {m: np.asarray(v, bool).tolist() for m, v in emap.model_converged.items()}
    out["vertebra_count"] = int(emap.vertebra_count)
    out["gravity"] = bool(emap.gravity)
    return out


def error_map_from_dict(data: Mapping[str, Any]) -> Any:
    """Rebuild the stored error map (no recomputation)."""
    from cauto_opt.twin.error_maps import ErrorMap

    def fa(v: Any) -> np.ndarray:
        return np.array(v, dtype=float)  # None -> nan

    return ErrorMap(
        **{k: fa(data[k]) for k in _EMAP_FLOAT},
        **{k: np.asarray(data[k], bool) for k in _EMAP_BOOL},
        binding=np.asarray(data["binding"], dtype=str),
        tip_error_mm={m: fa(v) for m, v in data["tip_error_mm"].items()},
        orientation_error_deg={m: fa(v) for m, v in data["orientation_error_deg"].items()},
        model_converged={m: np.asarray(v, bool) for m, v in data["model_converged"].items()},
        vertebra_count=int(data["vertebra_count"]),
        gravity=bool(data["gravity"]),
    )


def _error_maps(design: Any) -> dict[str, Any]:
    from cauto_opt.twin.error_maps import DEFAULT_PHI_STEP_DEG, DEFAULT_THETA_STEP_DEG, error_map

    emap = error_map(design)
    return {
        "grid": {"theta_step_deg": DEFAULT_THETA_STEP_DEG, "phi_step_deg": DEFAULT_PHI_STEP_DEG,
                 "payloads_kg": np.asarray(emap.payloads_kg, float).tolist()},  # fmt: skip
        "summary": emap.summary(),
        "map": error_map_to_dict(emap),
    }


def twin_extras(study: Any, want_twin: bool, want_shaped: bool, animate: bool = True, plans: Any = None,
                phases: Phases = NO_PHASES) -> dict[str, Any]:  # fmt: skip
    """The ``twin`` and/or ``shaped_trajectories`` extras of ``study.base`` (name -> JSON-ready value).

    ``plans`` (:class:`~cauto_opt.study.trajectory_extra.ExperimentPlans` of ``study.base``): the
    default and the unshaped experiment plan, made here when not given; each is replayed once and
    shared by both extras. The steps are phases of ``phases``: ``replays``, ``chain``, ``modes``,
    ``error_maps`` and ``animation``.
    """
    from cauto_opt.study.trajectory_extra import command_line, experiment_plans

    design = study.base
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if plans is None:
        with phases.phase("experiment_plans", "planning the experiment path"):
            plans = experiment_plans(design)
    n_replays = 1 + (plans.default is not None)
    with phases.phase("replays", "replaying the experiment in the twin (shaped and unshaped)", total=n_replays) as progress:
        replays = {"none": _replay(design, plans.unshaped.result.trajectory)}
        progress.advance(note="unshaped")
        if plans.default is not None:
            replays["auto"] = _replay(design, plans.default.result.trajectory)
            progress.advance(note="shaped")
    shown_key = "auto" if plans.default is not None else "none"
    timings["plan_and_replay_s"] = time.perf_counter() - t0
    out: dict[str, Any] = {}
    if want_twin:
        t1 = time.perf_counter()
        pr, cmds, eq = replays[shown_key]
        twin = _twin_section(design, plans.shown.space, plans.shown.result.trajectory, pr, eq)
        twin["command"] = command_line(plans.shown)
        twin["pretension_N"] = plans.shown.pretension_N
        with phases.phase("chain", "vertebra chain of the replay (for the report's 3D view)"):
            twin["chain"] = chain_frames(design, cmds)
        twin["default_error"] = plans.error
        if plans.default is not None:
            pr_u = replays["none"][0]
            twin["unshaped"] = {"command": command_line(plans.unshaped), "pretension_N": plans.unshaped.pretension_N,
                                "summary": pr_u.result.summary, "plan_replay": pr_u.row()}  # fmt: skip
        with phases.phase("modes", "modes of the twin at the straight pose"):
            twin["modes"] = _modes(design)
        with phases.phase("error_maps", "error maps of the project models against the twin"):
            twin["error_maps"] = _error_maps(design)
        timings["modes_and_error_maps_s"] = time.perf_counter() - t1
        if animate:
            from cauto_opt.study.twin_render import render_replay_gif

            t2 = time.perf_counter()
            with phases.phase("animation", "rendering the replay animation"):
                twin["animation"] = render_replay_gif(design, cmds)
            timings["animation_s"] = time.perf_counter() - t2
        twin["timings"] = timings
        out["twin"] = twin
    if want_shaped and plans.default is None:
        from cauto_opt.analysis.trajectory_request import DEFAULT_REQUEST

        out["shaped_trajectories"] = {"design": design.name, "default_command": DEFAULT_REQUEST.command_line("experiment"),
                                      "default_error": plans.error}  # fmt: skip
    elif want_shaped:
        sh = plans.default.shaper
        period = 1.0 / (sh.mode_Hz * math.sqrt(1.0 - sh.damping_ratio**2))
        out["shaped_trajectories"] = {
            "design": design.name,
            "shaper": {"kind": sh.kind, "mode_Hz": float(sh.mode_Hz), "design_frequency_Hz": float(sh.frequency_Hz),
                       "damping_ratio": float(sh.damping_ratio), "duration_s": float(sh.duration_s),
                       "mode_period_s": period,
                       # the plan it shapes: it rests at the stops and slows down where the shaped
                       # command would miss a waypoint, so it is longer than the unshaped plan
                       "plan_before_shaping_s": plans.default.result.unshaped_duration_s},  # fmt: skip
            "commands": {"none": command_line(plans.unshaped), "auto": command_line(plans.default)},
            "pretension_N": plans.default.pretension_N,
            "default_pretension_N": plans.default.static_default_pretension_N,  # the static default (what stream plans with)
            "plans_ok": {"none": bool(plans.unshaped.result.checks.ok), "auto": bool(plans.default.result.checks.ok)},
            "rows": {k: replays[k][0].row() for k in ("none", "auto")},
            "series": {k: _sway_series(replays[k][0], replays[k][2]) for k in ("none", "auto")},
            "tension_min_N": design.tension_min_N,
            "elapsed_s": timings["plan_and_replay_s"],
        }
    for kind in (TwinReplay, ShapedTrajectories):  # as their artifact kinds: a misspelt or missing key fails here
        if kind.NAME in out:
            out[kind.NAME] = kind.checked(out[kind.NAME]).to_json()
    return out
