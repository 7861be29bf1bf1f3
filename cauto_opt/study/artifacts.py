"""Typed artifacts: what the study's extras store for the report, one frozen dataclass per kind.

The study writes each artifact by building its dataclass (a misspelt or missing field is a
``TypeError`` where it is written) and stores :meth:`Artifact.to_json`; the report reads it back
with :meth:`Artifact.from_json` and takes attributes (a misspelt name is an ``AttributeError``,
not a figure silently left out). The JSON is the one the untyped dictionaries had, so stores
written before these types load unchanged; a field that an older store lacks takes its default.

Kinds, by the name they are stored under: :class:`TendonRange` (``tendon_range``),
:class:`WrenchMapArtifact` (``wrench_map_baseline``, ``wrench_map_best``),
:class:`ExperimentTrajectory` (``experiment_trajectory``), :class:`TwinReplay` (``twin``),
:class:`ShapedTrajectories` (``shaped_trajectories``), :class:`CalibrationComparison`
(``calibration``), :class:`UncertaintyBox` (``uncertainty``), :class:`ExperimentRecording`
(``experiment_recording``) and :class:`ClosedLoopComparison` (``closed_loop``). A writer that assembles the JSON
itself checks it with :meth:`Artifact.checked` (a key no field names is a ``TypeError``). Parts
another package writes (the twin's replay summary, say) are open records: the fields the report
reads are named, the rest is kept in ``more`` and written back. The conversion is generic
(:func:`from_json`): it follows the dataclass' annotations through nested dataclasses, tuples,
lists, dictionaries and optional values.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

from cauto_opt.errors import InputError

__all__ = [
    "Artifact",
    "BendingBorder",
    "BorderCase",
    "BorderLimits",
    "BoxPoint",
    "CalibratedKey",
    "CalibrationBorder",
    "CalibrationBorders",
    "CalibrationComparison",
    "CalibrationRow",
    "ChainFrames",
    "ClosedLoopCase",
    "ClosedLoopComparison",
    "ClosedLoopRun",
    "DesignBox",
    "ErrorMapGrid",
    "ErrorMapSummary",
    "ErrorMaps",
    "ExperimentFigure",
    "ExperimentRecording",
    "ExperimentTrajectory",
    "ModelError",
    "PayloadErrors",
    "PlanReplayRow",
    "PlannedTrajectory",
    "ReplayStop",
    "ReplaySummary",
    "ShapedTrajectories",
    "Shaper",
    "SwaySeries",
    "TendonRange",
    "TendonSpan",
    "TrajectorySamples",
    "TwinAnimation",
    "TwinMode",
    "TwinModes",
    "TwinReplay",
    "TwinSamples",
    "UncertainParameter",
    "UncertaintyBox",
    "UnshapedReplay",
    "WorkspaceSummary",
    "WrenchGrid",
    "WrenchMapArtifact",
    "WrenchWorkspaceData",
    "from_json",
    "optional",
    "rest",
    "to_json",
]

A = TypeVar("A", bound="Artifact")


#: Field metadata of an optional field that older stores lack: left out of the JSON when None.
OMIT_NONE = {"omit_none": True}


def optional(**kw: Any) -> Any:
    """An optional field (default None) that is not written when None: the key older stores lack."""
    return dataclasses.field(default=None, metadata=OMIT_NONE, **kw)


def rest() -> Any:
    """The field ``more`` of an open record: the stored keys its other fields do not name (a
    summary another package writes, say), kept and written back as they were."""
    return dataclasses.field(default_factory=dict, metadata={"rest": True}, compare=False)


def _rest_field(cls: type[Any]) -> str | None:
    return next((f.name for f in dataclasses.fields(cls) if f.metadata.get("rest")), None)


def to_json(value: Any) -> Any:
    """JSON-ready data of a dataclass (fields by name, tuples as lists), recursively; an
    :func:`optional` field that is None is left out."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {f.name: to_json(v) for f in dataclasses.fields(value)
               if not f.metadata.get("rest") and not ((v := getattr(value, f.name)) is None and f.metadata.get("omit_none"))}  # fmt: skip
        more = _rest_field(type(value))
        return out if more is None else {**to_json(getattr(value, more)), **out}
    if isinstance(value, Mapping):
        return {k: to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    return value


def _convert(tp: Any, data: Any, where: str, strict: bool = False) -> Any:
    if tp is Any or data is None:
        return data
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _convert(args[0], data, where, strict) if len(args) == 1 else data
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return from_json(tp, data, where, strict)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]", strict) for i, v in enumerate(data))
        return tuple(_convert(a, v, f"{where}[{i}]", strict) for i, (a, v) in enumerate(zip(args, data, strict=True)))
    if origin is list:
        (arg,) = typing.get_args(tp)
        return [_convert(arg, v, f"{where}[{i}]", strict) for i, v in enumerate(data)]
    if origin in (dict, Mapping) or tp is dict:
        args = typing.get_args(tp)
        return dict(data) if not args else {k: _convert(args[1], v, f"{where}.{k}", strict) for k, v in data.items()}
    if tp is float and isinstance(data, int) and not isinstance(data, bool):
        return float(data)
    return data


def from_json(cls: type[Any], data: Any, where: str | None = None, strict: bool = False) -> Any:
    """``cls`` (a dataclass) from its JSON (:func:`to_json`); keys it does not know are ignored
    (``strict``: a ``TypeError`` naming them, for a writer that builds the JSON itself; an open
    record, :func:`rest`, keeps them), fields the data lacks take their defaults. A field without a
    default that the data lacks is an :class:`~cauto_opt.errors.InputError` naming it."""
    where = where or cls.__name__
    if not isinstance(data, Mapping):
        raise InputError(where, type(data).__name__, f"a stored {cls.__name__} (a JSON object)")
    hints = typing.get_type_hints(cls)
    kw: dict[str, Any] = {}
    more = _rest_field(cls)
    named = {f.name for f in dataclasses.fields(cls)}
    if more is not None:
        kw[more] = {k: v for k, v in data.items() if k not in named}
    elif strict and (unknown := sorted(set(data) - named)):
        raise TypeError(f"{where}: {cls.__name__} has no field {', '.join(map(repr, unknown))}")
    for f in dataclasses.fields(cls):
        if not f.init or f.name == more:
            continue
        if f.name in data:
            kw[f.name] = _convert(hints[f.name], data[f.name], f"{where}.{f.name}", strict)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise InputError(f"{where}.{f.name}", "missing", f"the stored {cls.__name__} with its field {f.name!r}")
    return cls(**kw)


class Artifact:
    """Base of the stored artifact kinds: JSON out (:meth:`to_json`) and back (:meth:`from_json`)."""

    #: The name the artifact is stored under (None: stored under several names, e.g. one per design).
    NAME: ClassVar[str | None] = None

    def to_json(self) -> dict[str, Any]:
        return to_json(self)

    @classmethod
    def from_json(cls: type[A], data: Mapping[str, Any]) -> A:
        return from_json(cls, data)

    @classmethod
    def checked(cls: type[A], data: Mapping[str, Any]) -> A:
        """``data`` built by a writer as this kind: a key no field names (a misspelling) is a
        ``TypeError`` naming it, a missing required field an :class:`~cauto_opt.errors.InputError`."""
        return from_json(cls, data, strict=True)

    @classmethod
    def coerce(cls: type[A], value: A | Mapping[str, Any]) -> A:
        """``value`` as this kind: itself, or read from its stored JSON."""
        return value if isinstance(value, cls) else cls.from_json(value)

    @classmethod
    def stored(cls: type[A], artifacts: Mapping[str, Any], name: str | None = None) -> A | None:
        """The artifact stored under ``name`` (default: the kind's :attr:`NAME`) in ``artifacts``
        (the store's name -> JSON), typed; None when it is not stored."""
        value = artifacts.get(name or cls.NAME or "")
        return None if value is None else cls.coerce(value)


# --------------------------------------------------------------------------- tendon_range


@dataclasses.dataclass(frozen=True)
class WorkspaceSummary:
    """:meth:`cauto_opt.analysis.workspace.Workspace.metrics` (mm and deg as named); for an empty
    workspace every figure of the reachable set is None."""

    theta_max_deg: float | None = None
    theta_max_all_directions_deg: float | None = None
    tendon_length_range_mm: tuple[float, float] | None = None
    reach_radius_mm: float | None = None
    height_range_mm: tuple[float, float] | None = None
    surface_area_mm2: float | None = None
    orientation_cone_deg: tuple[float, ...] | None = None
    dl_mm: float | None = None
    directions_deg: tuple[float, ...] | None = None
    theta_max_per_direction_deg: tuple[float, ...] | None = None
    empty: bool = False
    empty_reason: str | None = None

    @classmethod
    def of(cls, metrics: Mapping[str, Any]) -> WorkspaceSummary:
        """From the metrics dictionary (a key it does not know is a ``TypeError``: a new metric
        must be added here to be stored)."""
        return cls(**metrics)


@dataclasses.dataclass(frozen=True)
class TendonSpan:
    """One tendon's length and servo-angle range over the baseline's workspace."""

    tendon: int
    length_min_mm: float
    length_max_mm: float
    servo_min_deg: float
    servo_max_deg: float


@dataclasses.dataclass(frozen=True)
class TendonRange(Artifact):
    """Workspace and tendon range of the baseline (paper section 3.1); ``surface`` is the stored
    workspace surface (:func:`cauto_opt.study.extras.workspace_to_dict`, None in older stores)."""

    NAME: ClassVar[str] = "tendon_range"
    design: str
    workspace: WorkspaceSummary
    per_tendon: tuple[TendonSpan, ...]
    paper_tendon_range_mm: tuple[float, float]
    paper_source: str
    surface: dict[str, Any] | None = optional()


# --------------------------------------------------------------------------- wrench maps


@dataclasses.dataclass(frozen=True)
class WrenchGrid:
    """A :class:`~cauto_opt.analysis.wrench.WrenchMap` as nested lists: the grid angles [rad] and a
    value per pose (``theta`` rows, ``phi`` columns); ``binding``: the limits that set each pose's
    tension margin (None in older stores)."""

    theta_rad: list[Any]
    phi_rad: list[Any]
    geometric_theta_max_rad: list[Any]
    in_workspace: list[Any]
    feasible: list[Any]
    wrench_closure: list[Any]
    capacity_margin: list[Any]
    tension_margin_N: list[Any]
    tension_max_N: list[Any]
    tension_min_N: list[Any]
    boundary_capacity_margin: list[Any]
    binding: list[Any] | None = optional()

    #: The arrays of booleans (the others are floats).
    BOOLEAN: ClassVar[tuple[str, ...]] = ("in_workspace", "feasible", "wrench_closure")


@dataclasses.dataclass(frozen=True)
class WrenchWorkspaceData:
    """A :class:`~cauto_opt.analysis.wrench.WrenchWorkspace` as stored (load cases omitted: the study has them)."""

    feasible_fraction: float
    theta_max_all_directions_rad: float
    theta_feasible_per_direction_rad: list[Any]
    center_feasible: bool
    map: WrenchGrid


@dataclasses.dataclass(frozen=True)
class WrenchMapArtifact(Artifact):
    """A design's tension-feasibility map: the design (its task key and variable values) and its
    stored :class:`~cauto_opt.analysis.wrench.WrenchWorkspace` (rebuilt by
    :func:`cauto_opt.study.extras.wrench_workspace_from_dict`)."""

    #: Artifact names by the design's role.
    NAMES: ClassVar[dict[str, str]] = {"baseline": "wrench_map_baseline", "best": "wrench_map_best"}
    key: str | None
    values: dict[str, float]
    workspace: WrenchWorkspaceData

    @classmethod
    def by_role(cls, artifacts: Mapping[str, Any]) -> dict[str, WrenchMapArtifact]:
        """The stored maps by role (``baseline``, ``best``), typed; the roles without a map left out."""
        out = {}
        for role, name in cls.NAMES.items():
            art = cls.stored(artifacts, name)
            if art is not None:
                out[role] = art
        return out


# --------------------------------------------------------------------------- experiment_trajectory


@dataclasses.dataclass(frozen=True)
class TrajectorySamples:
    """A planned trajectory at the stored rate: time [s], bending plane [rad], θ, φ [rad] and the
    servo angles [rad] (one row per sample)."""

    time_s: list[float]
    ux_rad: list[float]
    uy_rad: list[float]
    theta_rad: list[float]
    phi_rad: list[float]
    servo_angles_rad: list[list[float]]


@dataclasses.dataclass(frozen=True)
class BendingBorder:
    """The workspace border in the bending plane [rad]."""

    ux_rad: list[float]
    uy_rad: list[float]


@dataclasses.dataclass(frozen=True)
class PlannedTrajectory:
    """One stored plan: ``command`` (what makes it), ``shaping``, ``pretension_N``, ``summary``
    (what ``--report-json`` prints), ``samples`` and ``border``; a store from before the command
    was recorded has one plan without ``command``, ``shaping`` and ``pretension_N``."""

    summary: dict[str, Any] = dataclasses.field(default_factory=dict)
    samples: TrajectorySamples | None = optional()
    border: BendingBorder | None = optional()
    command: str | None = optional()
    shaping: str | None = optional()
    pretension_N: float | None = optional()


@dataclasses.dataclass(frozen=True)
class ExperimentTrajectory(PlannedTrajectory, Artifact):
    """The experiment trajectory of the baseline (:func:`cauto_opt.study.trajectory_extra.experiment_trajectory`):
    the plan shown (the command's default, the unshaped one where the default failed), what the
    default command is and why it failed (``default_error``, None when it is the one shown), and
    beside a shown default the unshaped plan."""

    NAME: ClassVar[str] = "experiment_trajectory"
    default_command: str | None = optional()
    default_error: str | None = None
    unshaped: PlannedTrajectory | None = optional()

    @property
    def plans(self) -> list[PlannedTrajectory]:
        """The plan shown, then the unshaped one beside it where stored."""
        return [self] + ([self.unshaped] if self.unshaped is not None else [])


# --------------------------------------------------------------------------- calibration


@dataclasses.dataclass(frozen=True)
class CalibrationBorder:
    """A design's wrench-feasible border on the study's grid, with its summary figures."""

    phi_rad: list[float]
    theta_feasible_per_direction_rad: list[float]
    geometric_theta_max_rad: list[float]
    feasible_fraction: float
    theta_max_all_directions_rad: float
    peak_tension_N: float | None = None


@dataclasses.dataclass(frozen=True)
class CalibrationBorders:
    """The border of the assumed and of the calibrated design (None without load cases)."""

    assumed: CalibrationBorder | None = None
    calibrated: CalibrationBorder | None = None


@dataclasses.dataclass(frozen=True)
class CalibrationRow:
    """A design key the calibration changed or labelled: its assumed and calibrated value."""

    key: str
    assumed: Any
    calibrated: Any
    standard_error: str
    labelled_calibrated: bool
    source: str


@dataclasses.dataclass(frozen=True)
class CalibratedKey:
    """A key labelled ``calibrated`` and its source text."""

    key: str
    source: str


@dataclasses.dataclass(frozen=True)
class CalibrationComparison(Artifact):
    """The calibrated baseline against the assumed design (:func:`cauto_opt.study.calibration_extra.calibration_comparison`):
    ``calibrated`` False (with a ``note``) when no key is labelled calibrated; ``rows`` None (with
    the labelled ``keys`` and a ``note``) when the assumed design is unknown."""

    NAME: ClassVar[str] = "calibration"
    calibrated: bool
    note: str | None = optional()
    design: str | None = optional()
    keys: tuple[CalibratedKey, ...] | None = optional()
    assumed_design: str | None = optional()
    rows: tuple[CalibrationRow, ...] | None = optional()
    border: CalibrationBorders | None = optional()
    load_cases: tuple[str, ...] | None = optional()


# --------------------------------------------------------------------------- twin, shaped_trajectories


@dataclasses.dataclass(frozen=True)
class ReplayStop:
    """A stop of a replay (:func:`cauto_opt.twin.replay.replay`'s summary): when it starts [s] and
    the sway frequency after it [Hz]."""

    start_s: float
    frequency_Hz: float | None = None
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class ReplaySummary:
    """The summary of a twin replay (:func:`cauto_opt.twin.replay.replay`): the figures the report
    shows by name, the others kept in ``more``. ``slack_fraction``: the whole-run figure of
    summaries stored before the move and the settling were split."""

    command_duration_s: float | None = None
    tracking_error_mm: dict[str, float | None] | None = None
    model_offset_mm: dict[str, float | None] | None = None
    stops: tuple[ReplayStop, ...] = ()
    move_end_s: float | None = None
    slack_fraction_moving: Any = None
    slack_fraction_settling: Any = None
    slack_fraction: Any = optional()
    tension_peak_N: Any = None
    tension_limit_N: float | None = None
    servo_power_peak_W: float | None = None
    servo_power_mean_W: float | None = None
    wall_s: float | None = None
    realtime_factor: float | None = None
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class PlanReplayRow:
    """The figures of one plan replayed in the twin (:meth:`cauto_opt.twin.shaping.PlanReplay.row`)."""

    stop_s: float
    sway_mm: float
    sway_after_0p5s_mm: float | None = None
    min_tension_moving_N: float | None = None
    slack_fraction_moving: float | None = None
    peak_tension_N: float | None = None
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class TwinSamples:
    """The replay at the stored rate: planned and simulated bending vector [rad], tensions [N],
    distance of {S} from the plan and from the final equilibrium [mm]."""

    time_s: list[float]
    plan_ux_rad: list[float]
    plan_uy_rad: list[float]
    twin_ux_rad: list[float]
    twin_uy_rad: list[float]
    tensions_N: list[list[float]]
    distance_from_plan_mm: list[float]
    distance_from_final_equilibrium_mm: list[float]


@dataclasses.dataclass(frozen=True)
class ChainFrames:
    """Every vertebra disk over the replay (:func:`cauto_opt.study.twin_extra.chain_frames`)."""

    time_s: list[float]
    disks_mm: list[Any]
    note: str = ""


@dataclasses.dataclass(frozen=True)
class UnshapedReplay:
    """The unshaped plan replayed beside the shown default."""

    command: str
    pretension_N: float
    summary: ReplaySummary
    plan_replay: PlanReplayRow


@dataclasses.dataclass(frozen=True)
class TwinMode:
    """One mode of the twin at the straight pose."""

    kind: str
    frequency_Hz: float
    damped_frequency_Hz: float
    damping_ratio: float
    nodes: int
    energy_share: dict[str, float] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class TwinModes:
    """The first modes of the twin, where it is held, and how many over-damped ones are left out."""

    pose: str
    overdamped: int
    modes: tuple[TwinMode, ...]


@dataclasses.dataclass(frozen=True)
class ErrorMapGrid:
    """The grid of ``cauto-opt twin errors`` [deg, kg]."""

    theta_step_deg: float
    phi_step_deg: float
    payloads_kg: list[float]


@dataclasses.dataclass(frozen=True)
class ModelError:
    """One model's error against the twin at one payload."""

    tip_error_max_mm: float | None = None
    tip_error_rms_mm: float | None = None
    tip_error_max_at_deg: dict[str, float] = dataclasses.field(default_factory=dict)
    orientation_error_max_deg: float | None = None
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class PayloadErrors:
    """The models' errors at one payload (None: the model solved no point)."""

    payload_kg: float
    models: dict[str, ModelError | None]
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class ErrorMapSummary:
    """:meth:`cauto_opt.twin.error_maps.ErrorMap.summary`: points of the grid, those held, errors by payload."""

    points: int
    held_points: int
    payloads: tuple[PayloadErrors, ...]
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class ErrorMaps:
    """The error maps of the project models against the twin; ``map``: the stored map
    (:func:`cauto_opt.study.twin_extra.error_map_to_dict`, rebuilt by ``error_map_from_dict``)."""

    grid: ErrorMapGrid
    summary: ErrorMapSummary
    map: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class TwinAnimation:
    """The replay as an animated GIF (:func:`cauto_opt.study.twin_render.render_replay_gif`), or why not."""

    rendered: bool = False
    gif_base64: str | None = None
    note: str | None = None
    frames: int | None = optional()
    fps: float | None = optional()
    more: dict[str, Any] = rest()


@dataclasses.dataclass(frozen=True)
class TwinReplay(Artifact):
    """The experiment path replayed in the MuJoCo twin (:func:`cauto_opt.study.twin_extra.twin_extras`).
    ``command`` and ``pretension_N`` are None in stores from before the plan's command was recorded."""

    NAME: ClassVar[str] = "twin"
    design: str
    vertebrae: int
    settle_s: float
    summary: ReplaySummary
    plan_replay: PlanReplayRow
    samples: TwinSamples
    tension_min_N: float
    tension_max_N: float
    command: str | None = optional()
    pretension_N: float | None = optional()
    chain: ChainFrames | None = optional()
    default_error: str | None = None
    unshaped: UnshapedReplay | None = optional()
    modes: TwinModes | None = optional()
    error_maps: ErrorMaps | None = optional()
    animation: TwinAnimation | None = optional()
    timings: dict[str, float] | None = optional()

    @classmethod
    def chain_of(cls, data: Mapping[str, Any]) -> ChainFrames | None:
        """The stored chain of a twin artifact's JSON (None for one stored before the chain was)."""
        field = "chain"
        chain = data.get(field)
        return None if not isinstance(chain, Mapping) else from_json(ChainFrames, chain, f"{cls.NAME}.{field}")


@dataclasses.dataclass(frozen=True)
class Shaper:
    """The input shaper of the default plan and the plan it shapes."""

    kind: str
    mode_Hz: float
    design_frequency_Hz: float
    damping_ratio: float
    duration_s: float
    mode_period_s: float
    plan_before_shaping_s: float | None = optional()


@dataclasses.dataclass(frozen=True)
class SwaySeries:
    """Sway of {S} from the final equilibrium around the last stop [mm], and the smallest tension [N]."""

    sway_time_s: list[float]
    sway_mm: list[float]
    time_s: list[float]
    min_tension_N: list[float]


@dataclasses.dataclass(frozen=True)
class ShapedTrajectories(Artifact):
    """Shaped (``auto``) against unshaped (``none``) in the twin; only ``design``,
    ``default_command`` and ``default_error`` when the default (shaped) plan fails."""

    NAME: ClassVar[str] = "shaped_trajectories"
    design: str
    default_command: str | None = optional()
    default_error: str | None = optional()
    shaper: Shaper | None = optional()
    commands: dict[str, str] | None = optional()
    pretension_N: float | None = optional()
    default_pretension_N: float | None = optional()
    plans_ok: dict[str, bool] | None = optional()
    rows: dict[str, PlanReplayRow] | None = optional()
    series: dict[str, SwaySeries] | None = optional()
    tension_min_N: float | None = optional()
    elapsed_s: float | None = optional()


# --------------------------------------------------------------------------- uncertainty


@dataclasses.dataclass(frozen=True)
class UncertainParameter:
    """One uncertain parameter of the box: its nominal value and bounds."""

    field: str
    nominal: float
    low: float
    high: float
    relative: float | None = None


@dataclasses.dataclass(frozen=True)
class BoxPoint:
    """A design at one point of the box: ``nominal`` (stored) or a corner (``parameters`` set)."""

    label: str
    status: str
    message: str | None = None
    metrics: dict[str, Any] = dataclasses.field(default_factory=dict)
    parameters: dict[str, float] | None = optional()


@dataclasses.dataclass(frozen=True)
class DesignBox:
    """A design (its task key and variable values) at the nominal and every corner of the box."""

    key: str
    values: dict[str, Any]
    points: tuple[BoxPoint, ...]


@dataclasses.dataclass(frozen=True)
class BorderCase:
    """At a design's border pose, one load case: the equilibrium and the limits that bind."""

    load_case: str
    feasible: bool
    tension_margin_N: float | None
    binding: tuple[str, ...]
    active: tuple[str, ...]
    dl_mm: float
    dphi_deg: float
    axial_load_N: float
    tension_sum_N: float
    tensions_N: tuple[float | None, ...]
    tendon_lengths_mm: tuple[float, ...]
    dl_window_mm: tuple[float, float]
    dl_window_width_mm: float


@dataclasses.dataclass(frozen=True)
class BorderLimits:
    """What binds where a design's wrench-feasible bending angle is smallest
    (:func:`cauto_opt.study.uncertainty.border_limits`)."""

    key: str
    values: dict[str, Any]
    theta_deg: float
    phi_deg: float
    bending_limit_deg: float
    binding_beyond: str | None
    tendon_length_limits_mm: tuple[float, float]
    backbone_length_mm: float
    axial_stiffness_N_per_m: float
    load_cases: tuple[BorderCase, ...]
    worst_load_case: str


@dataclasses.dataclass(frozen=True)
class UncertaintyBox(Artifact):
    """The uncertainty box (:func:`cauto_opt.study.uncertainty.uncertainty_artifact`): the designs it
    was made for (``keys`` by role), the parameters, the robust rule, each design's box and the
    limits at the border of the best design and the baseline."""

    NAME: ClassVar[str] = "uncertainty"
    keys: dict[str, str | None]
    parameters: tuple[UncertainParameter, ...]
    robust: str
    box: dict[str, DesignBox]
    border: dict[str, BorderLimits] = dataclasses.field(default_factory=dict)


# --------------------------------------------------------------------------- experiment_recording


@dataclasses.dataclass(frozen=True)
class ExperimentFigure:
    """One figure of the experiment section: its PNG (path relative to the results directory) and caption."""

    file: str
    caption: str


@dataclasses.dataclass(frozen=True)
class ExperimentRecording(Artifact):
    """The paper's experiment from a simulated recording (:func:`cauto_opt.study.experiment_extra.experiment_recording`):
    the section's text and Table 3 (cells as text, "" = not available), its figures, the files written
    (paths relative to the results directory), the analysis' summary
    (:attr:`cauto_opt.experiment.ExperimentSection.summary`), which board ran (``board``, and the
    stream's summary in ``stream``) and the cost of the two steps (``timings`` [s])."""

    NAME: ClassVar[str] = "experiment_recording"
    title: str
    board: str
    paragraphs: tuple[str, ...]
    table_header: tuple[str, ...]
    table_rows: tuple[tuple[str, ...], ...]
    figures: tuple[ExperimentFigure, ...]
    files: dict[str, str]
    summary: dict[str, Any]
    stream: dict[str, Any] = dataclasses.field(default_factory=dict)
    repetitions: int = 4
    timings: dict[str, float] | None = optional()


# --------------------------------------------------------------------------- closed_loop


@dataclasses.dataclass(frozen=True)
class ClosedLoopRun:
    """One run of a closed-loop case, closed or open loop (:mod:`cauto_opt.study.closed_loop_extra`):
    the tilt error against the reference in force over the steady window (max, mean [deg]); after the
    payload step (None without one) its largest error [deg], the mean error over the half second
    before it [deg] and the time from the step after which
    the error stays within the goal (None: not back within it); the tendon tensions' extremes [N];
    the limits violated (as :meth:`cauto_opt.cosim.closed_loop.CaseResult.limit_violations` says
    them); the residual sway in the second after the reference stops [mm]; the loop's cycles by
    status and the link's outcome. Also, for the path: the error while the stick goes round the rim
    (mean, max [deg]; the integrator holds while the reference moves fast), and after the reference
    stops (up to the step) its largest error [deg] and the time after which it stays within the goal
    (None: not within it before the step or the end)."""

    steady_error_max_deg: float
    steady_error_mean_deg: float
    min_tension_N: float
    max_tension_N: float
    limit_violations: tuple[str, ...] = ()
    rim_error_mean_deg: float | None = None
    rim_error_max_deg: float | None = None
    max_error_after_path_deg: float | None = None
    settle_after_path_s: float | None = None
    max_error_after_step_deg: float | None = None
    error_before_step_deg: float | None = None
    recovery_s: float | None = None
    residual_sway_mm: float | None = None
    reference_stop_s: float | None = None
    cycles_by_status: dict[str, int] = dataclasses.field(default_factory=dict)
    link: str = "completed"


@dataclasses.dataclass(frozen=True)
class ClosedLoopCase:
    """One case: its plant (carried mass, bending stiffness and its factor, base roll), the payload
    step (time [s], mass [kg]), the sensor's loss window [s], both runs, the case whose open run it
    shares (the sensor's loss and offset change nothing open loop), the loop's fallback over the loss
    and the sensor's offset (``bias_scale``, the seeded sensor's drawn ``offset_m_s2``, and where the
    start-up routine calibrated it its summary ``calibration`` and length ``calibration_s``)."""

    name: str
    label: str
    plant: dict[str, float]
    closed_loop: ClosedLoopRun
    open_loop: ClosedLoopRun
    step_time_s: float | None = None
    step_kg: float = 0.0
    sensor_loss_s: tuple[float, float] | None = None
    open_shared_with: str | None = None
    fallback: dict[str, Any] | None = None
    sensor: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ClosedLoopComparison(Artifact):
    """Closed against open loop on the experiment path (:func:`cauto_opt.study.closed_loop_extra.closed_loop_comparison`):
    which board ran (``board``, ``backend``), the sensor seed, the control rate, the path, its timeline
    [s], the goals (tilt [deg], step recovery [s], the design's tension limits [N]), the pretension and
    what chose it, the controller's settings and linear-loop margins, the cases, the per-case series
    file (relative to the results directory) and the cost of each step (``timings`` [s])."""

    NAME: ClassVar[str] = "closed_loop"
    board: str
    backend: str
    seed: int
    rate_hz: float
    path: str
    timeline: dict[str, float]
    goals: dict[str, float]
    pretension: dict[str, Any]
    controller: dict[str, Any]
    cases: tuple[ClosedLoopCase, ...]
    series: str
    timings: dict[str, float] | None = optional()
