"""The study file (TOML): what to vary, against which loads, to optimise what, by which method.

A study file has these tables (every key is checked; an unknown key is refused with the list of the
allowed ones)::

    [study]                      name (-> results/NAME/), title, description,
                                 method = "grid" | "pareto" | "gradient" | "optuna"
    [base]                       the baseline design: preset = "larmbot" plus any design key as an override
    [[variables]]                field (a scalar design key), lower, upper, points (grid resolution);
                                 or field and values = [...] (a list of choices, any design key, e.g.
                                 field = "backbone_model", values = ["constant_curvature", "vertebrae"])
    [[load_cases]]               name, payload_kg, base_roll_deg, base_pitch_deg, wrench or wrench_box (6 values, N, N m)
    [[objectives]]               metric, sense = "maximize" | "minimize"
    [[constraints]]              metric, min and/or max
    [evaluation]                 n_theta, n_phi (pose grid per design)
    [gradient]                   starts, directions, max_iter (method = "gradient")
    [optuna]                     n_trials (required with method = "optuna"), sampler = "tpe" | "nsga2" | "cmaes"
                                 (default: tpe for one objective, nsga2 for several), seed (default 0),
                                 n_startup_trials (tpe, cmaes), population_size (nsga2)
    [twin]                       the standard excitation of the twin_* metrics: theta_deg, phi_deg,
                                 speed_fraction, shaping, rate_hz, settle_s, payload_kg, model_error_poses_deg
    [report]                     extras = ["tendon_range", "experiment_trajectory", "twin", "shaped_trajectories", "calibration",
                                 "experiment_recording", "closed_loop"]
    [uncertainty]                parameters = [{field, relative} or {field, lower, upper}, ...] (a box of uncertain
                                 scalar design keys around the base's values), robust = "nominal" | "worst_case",
                                 sensitivity = true | false (grid and Pareto methods)

The problem (variables, objectives, constraints) is separate from the method and its options, as in
rockit: the same problem can be swept on a grid, filtered to its Pareto front, optimised by
gradients, or searched by an Optuna sampler (:mod:`cauto_opt.study.optuna_method`; a continuous
variable's ``points`` is then not used: Optuna samples the whole range).
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cauto_opt.errors import InputError
from cauto_opt.model.design import PAYLOAD_KG_MAX, Design, design_from_dict, design_key_fields, design_to_dict
from cauto_opt.study.metrics import METRIC_ALIASES, METRICS, Metric, check_metric_available, metric_alias_note

__all__ = [
    "Constraint",
    "EvaluationSettings",
    "Extra",
    "GradientOptions",
    "LoadCase",
    "Method",
    "Objective",
    "OptunaOptions",
    "OptunaSampler",
    "Robust",
    "Sense",
    "Study",
    "TwinSettings",
    "UncertainParameter",
    "Uncertainty",
    "Variable",
    "load_study",
    "metric_alias_notes",
    "study_from_dict",
]

#: Largest number of grid points per variable (a typo like 1000 would otherwise run for hours).
MAX_POINTS_PER_VARIABLE = 200
#: Largest number of designs a study may define.
MAX_DESIGNS = 20000
#: Defaults of the pose grid of one design evaluation.
DEFAULT_N_THETA = 41
DEFAULT_N_PHI = 72
DEFAULT_POINTS = 5
#: Defaults of the gradient method.
DEFAULT_STARTS = 3
DEFAULT_DIRECTIONS = 24
DEFAULT_MAX_ITER = 300
#: Largest number of trials of the Optuna method (the grid's design limit, :data:`MAX_DESIGNS`).
MAX_TRIALS = 20000
_MIN_GRID = 2
_WRENCH_SIZE = 6
_STUDY_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789_-")
#: Defaults of the twin excitation ([twin] table): the 0 -> 12 deg move toward tendon 1 at the
#: full servo limits that first showed the residual sway.
DEFAULT_TWIN_THETA_DEG = 12.0
DEFAULT_TWIN_PHI_DEG = 0.0
DEFAULT_TWIN_SETTLE_S = 1.0
DEFAULT_TWIN_RATE_HZ = 100.0
DEFAULT_TWIN_SHAPING = "auto"  # the default of ``cauto-opt trajectory --shaping``
DEFAULT_TWIN_MODEL_ERROR_POSES_DEG = ((6.0, 0.0), (12.0, 0.0), (12.0, 45.0))
#: Shortest settle time: the replay counts a stop from 0.2 s unchanged commands on
#: (:data:`cauto_opt.twin.replay.MIN_STOP_S`).
TWIN_SETTLE_RANGE_S = (0.2, 10.0)
#: Command rates of the twin excitation (the twin steps at 1 ms) [Hz].
TWIN_RATE_RANGE_HZ = (1.0, 1000.0)
TWIN_MODEL_ERROR_POSES_MAX = 20
#: Most uncertain parameters of an [uncertainty] box (2^k corners are evaluated per design with
#: robust = "worst_case").
MAX_UNCERTAIN_PARAMETERS = 6
#: Metric-name prefixes of the smallest and largest value of a metric over the uncertainty box
#: (the nominal and every corner), stored beside the nominal value with robust = "worst_case".
BOX_MIN_PREFIX = "box_min:"
BOX_MAX_PREFIX = "box_max:"

# Design keys that a study may vary: the scalar float keys of the design's parts, read off the
# dataclasses (one list of design fields, the parts'; a new float key is a study variable at once).
VARIABLE_FIELDS = tuple(f.name for f in design_key_fields() if f.type in ("float", float))
# Design keys a study may vary over a list of choices (``values = [...]``): every scalar design key
# (numbers, integers and names such as ``backbone_model``; not the per-tendon or 3-vector keys).
CHOICE_FIELDS = tuple(f.name for f in design_key_fields() if not str(f.type).startswith("tuple"))


class Method(enum.Enum):
    """How the design space is explored."""

    GRID = "grid"
    PARETO = "pareto"
    GRADIENT = "gradient"
    OPTUNA = "optuna"


class Sense(enum.Enum):
    """Direction of an objective."""

    MAXIMIZE = "maximize"
    MINIMIZE = "minimize"


class Extra(enum.Enum):
    """Optional report sections computed for the baseline design."""

    TENDON_RANGE = "tendon_range"
    EXPERIMENT_TRAJECTORY = "experiment_trajectory"
    TWIN = "twin"
    SHAPED_TRAJECTORIES = "shaped_trajectories"
    CALIBRATION = "calibration"
    EXPERIMENT_RECORDING = "experiment_recording"
    CLOSED_LOOP = "closed_loop"


@dataclass(frozen=True)
class Variable:
    """A design variable: one scalar design field between bounds.

    Attributes
    ----------
    field : str
        Design key (SI unless the key says otherwise, e.g. ``bending_angle_max_deg``).
    lower, upper : float
        Bounds, in the unit of the key.
    points : int
        Grid points between the bounds (inclusive) for the grid and Pareto methods (method optuna
        samples the whole range and does not use them).
    choices : tuple
        For a variable given by ``values = [...]``: the choices (strings or numbers, in the key's
        unit), in file order; ``lower``/``upper`` are then the smallest and largest numeric choice
        (NaN for text) and ``points`` the number of choices. Grid, Pareto and Optuna methods.
    """

    field: str
    lower: float
    upper: float
    points: int = DEFAULT_POINTS
    choices: tuple[Any, ...] = ()

    @property
    def categorical(self) -> bool:
        """Whether the variable takes a list of choices (``values = [...]``) instead of a range."""
        return bool(self.choices)

    def grid(self) -> tuple[Any, ...]:
        """The grid values: the choices in file order, or ``points`` equally spaced from ``lower`` to ``upper``."""
        if self.choices:
            return self.choices
        if self.points == 1:
            return (self.lower,)
        step = (self.upper - self.lower) / (self.points - 1)
        return tuple(self.lower + k * step for k in range(self.points - 1)) + (self.upper,)


@dataclass(frozen=True)
class LoadCase:
    """A static load on the upper torso.

    Attributes
    ----------
    name : str
    payload_kg : float or None
        Carried mass [kg]; ``None`` uses the design's ``carried_mass_kg``.
    base_roll_pitch_rad : (float, float)
        Tilt of the base [rad] (file keys ``base_roll_deg``, ``base_pitch_deg``).
    wrench : tuple of float, shape (6,)
        Fixed external wrench at {S}, components in {S0} [N, N m].
    wrench_box : tuple of float, shape (6,)
        Half-widths of a box of external wrenches that must all be held [N, N m] (instead of a
        fixed wrench).
    """

    name: str
    payload_kg: float | None = None
    base_roll_pitch_rad: tuple[float, float] = (0.0, 0.0)
    wrench: tuple[float, ...] = (0.0,) * _WRENCH_SIZE
    wrench_box: tuple[float, ...] = (0.0,) * _WRENCH_SIZE


@dataclass(frozen=True)
class Objective:
    """An objective: a metric and whether to maximise or minimise it."""

    metric: Metric
    sense: Sense = Sense.MAXIMIZE

    def score(self, value: float) -> float:
        """Value to *maximise* (the metric, or its negative for a minimised objective)."""
        return value if self.sense is Sense.MAXIMIZE else -value


@dataclass(frozen=True)
class Constraint:
    """A bound on a metric: ``min <= metric <= max`` (either side optional)."""

    metric: Metric
    min: float | None = None
    max: float | None = None

    def violation(self, value: float) -> float:
        """How far ``value`` is outside the bounds (0 when satisfied, inf for NaN)."""
        if not math.isfinite(value):
            return math.inf
        v = 0.0
        if self.min is not None and value < self.min:
            v = max(v, self.min - value)
        if self.max is not None and value > self.max:
            v = max(v, value - self.max)
        return v


@dataclass(frozen=True)
class EvaluationSettings:
    """Pose grid of one design evaluation: ``n_theta`` bending angles x ``n_phi`` directions."""

    n_theta: int = DEFAULT_N_THETA
    n_phi: int = DEFAULT_N_PHI

    @property
    def n_poses(self) -> int:
        """Poses evaluated per design."""
        return self.n_theta * self.n_phi


@dataclass(frozen=True)
class GradientOptions:
    """Options of the gradient method: multi-start count, discretised workspace border, iterations."""

    starts: int = DEFAULT_STARTS
    directions: int = DEFAULT_DIRECTIONS
    max_iter: int = DEFAULT_MAX_ITER


class OptunaSampler(enum.Enum):
    """The Optuna sampler of ``method = "optuna"``: TPE (one or several objectives), NSGA-II
    (several objectives), CMA-ES (one objective, continuous variables only)."""

    TPE = "tpe"
    NSGA2 = "nsga2"
    CMAES = "cmaes"


@dataclass(frozen=True)
class OptunaOptions:
    """Options of the Optuna method (the ``[optuna]`` table).

    Attributes
    ----------
    n_trials : int or None
        Trials of the whole study (a resumed run continues up to it); required with
        ``method = "optuna"``. Editing it keeps the stored results (the definition hash leaves it
        out), so a finished study can be continued to more trials.
    sampler : OptunaSampler
        Default: TPE for one objective, NSGA-II for several.
    seed : int
        Seed of the sampler: the same seed gives the same trials (local serial evaluation).
    n_startup_trials : int or None
        Random trials before TPE or CMA-ES model the results (None: Optuna's default).
    population_size : int or None
        NSGA-II's population (None: Optuna's default, 50).
    """

    n_trials: int | None = None
    sampler: OptunaSampler = OptunaSampler.TPE
    seed: int = 0
    n_startup_trials: int | None = None
    population_size: int | None = None


@dataclass(frozen=True)
class TwinSettings:
    """The standard excitation of the twin metrics (:mod:`cauto_opt.study.twin_metrics`).

    Attributes
    ----------
    theta_rad, phi_rad : float
        Target of the point-to-point move from the straight torso [rad] (file keys ``theta_deg``,
        ``phi_deg``).
    speed_fraction : float
        Fraction in (0, 1] of the servo velocity, acceleration and jerk limits the move is planned with.
    shaping : str
        Input shaper of the plan, as ``cauto-opt trajectory --shaping`` (a
        :class:`~cauto_opt.analysis.trajectory.shaping.ShaperKind` value).
    rate_hz : float
        Command rate [Hz].
    settle_s : float
        Time replayed after the last command [s].
    payload_kg : float or None
        Carried mass of the plan's statics and of the twin [kg]; None: each design's ``carried_mass_kg``.
    model_error_poses_rad : tuple of (float, float)
        (theta, phi) [rad] of the poses of ``twin_model_error_m`` (file key ``model_error_poses_deg``).
    """

    theta_rad: float = math.radians(DEFAULT_TWIN_THETA_DEG)
    phi_rad: float = math.radians(DEFAULT_TWIN_PHI_DEG)
    speed_fraction: float = 1.0
    shaping: str = DEFAULT_TWIN_SHAPING
    rate_hz: float = DEFAULT_TWIN_RATE_HZ
    settle_s: float = DEFAULT_TWIN_SETTLE_S
    payload_kg: float | None = None
    model_error_poses_rad: tuple[tuple[float, float], ...] = tuple(
        (math.radians(t), math.radians(p)) for t, p in DEFAULT_TWIN_MODEL_ERROR_POSES_DEG
    )


class Robust(enum.Enum):
    """What a study with an ``[uncertainty]`` box optimises.

    ``nominal``: each design at the base's values of the uncertain parameters (the box only feeds
    the report's sensitivity section). ``worst_case``: each design is also evaluated at every corner
    of the box, and objectives and constraints are taken at their worst over the nominal and the
    corners (the smallest value of a maximised objective, the largest of a minimised one, the
    largest violation of a constraint). The corners are the exact worst case of a metric that is
    monotone in each uncertain parameter over the box; for any other metric they are an
    approximation (an interior worst case is missed), and reports say so.
    """

    NOMINAL = "nominal"
    WORST_CASE = "worst_case"


@dataclass(frozen=True)
class UncertainParameter:
    """One uncertain design parameter: a scalar design key and its range.

    Attributes
    ----------
    field : str
        Design key (not one of the study's variables).
    relative : float or None
        Half-width of the range relative to the nominal (the base design's value): the range is
        ``nominal (1 - relative) .. nominal (1 + relative)``.
    lower, upper : float or None
        Absolute range in the unit of the key (instead of ``relative``).
    """

    field: str
    relative: float | None = None
    lower: float | None = None
    upper: float | None = None

    def bounds(self, base: Design) -> tuple[float, float]:
        """The range ``(low, high)`` around ``base``'s value of :attr:`field`."""
        if self.relative is not None:
            nominal = float(getattr(base, self.field))
            return nominal * (1.0 - self.relative), nominal * (1.0 + self.relative)
        return float(self.lower), float(self.upper)  # type: ignore[arg-type]

    def text(self, base: Design) -> str:
        """The range in words, e.g. ``axial_stiffness_N_per_m 40000 .. 60000 (nominal 50000 +-20 %)``."""
        lo, hi = self.bounds(base)
        nominal = float(getattr(base, self.field))
        spread = f" +-{100 * self.relative:g} %" if self.relative is not None else ""
        return f"{self.field} {lo:g} .. {hi:g} (nominal {nominal:g}{spread})"


@dataclass(frozen=True)
class Uncertainty:
    """A box of uncertain design parameters (the ``[uncertainty]`` table).

    Attributes
    ----------
    parameters : tuple of UncertainParameter
    robust : Robust
        What the study optimises: nominal values, or the worst case over the box's corners.
    sensitivity : bool
        Re-evaluate every design with each parameter at its low and its high value (one at a time)
        so that the report can show where the method's optimum goes (``2 k`` more evaluations per
        design).
    """

    parameters: tuple[UncertainParameter, ...]
    robust: Robust = Robust.NOMINAL
    sensitivity: bool = True

    def corners(self, base: Design) -> tuple[dict[str, float], ...]:
        """The ``2^k`` corners of the box: corner ``j`` has parameter ``i`` at its high value iff bit
        ``i`` of ``j`` is set (corner 0: every parameter low)."""
        bounds = [p.bounds(base) for p in self.parameters]
        return tuple({p.field: b[(j >> i) & 1] for i, (p, b) in enumerate(zip(self.parameters, bounds, strict=True))}
                     for j in range(1 << len(self.parameters)))  # fmt: skip

    def one_at_a_time(self, base: Design) -> tuple[tuple[int, str, float], ...]:
        """``(parameter index, "low" | "high", value)`` of every single-parameter change, in order."""
        out = []
        for i, p in enumerate(self.parameters):
            lo, hi = p.bounds(base)
            out += [(i, "low", lo), (i, "high", hi)]
        return tuple(out)


def box_min_key(metric: Metric | str) -> str:
    """Name of the smallest value of ``metric`` over the uncertainty box (nominal and corners)."""
    return BOX_MIN_PREFIX + (metric.value if isinstance(metric, Metric) else metric)


def box_max_key(metric: Metric | str) -> str:
    """Name of the largest value of ``metric`` over the uncertainty box (nominal and corners)."""
    return BOX_MAX_PREFIX + (metric.value if isinstance(metric, Metric) else metric)


#: ``[study]`` keys that only describe a study: editing them keeps its stored results valid.
DESCRIPTIVE_KEYS = ("title", "description")
#: Keys of method tables that say how far a method goes, not what it computes: editing them keeps a
#: study's stored results valid (a study continues to more trials).
RESUMABLE_KEYS = {"optuna": ("n_trials",)}


@dataclass(frozen=True)
class Study:
    """A parsed, validated study.

    Attributes
    ----------
    name : str
        Results go to ``results/NAME/``.
    title, description : str
    method : Method
    base : Design
        Baseline design (preset plus overrides).
    variables : tuple of Variable
    load_cases : tuple of LoadCase
    objectives : tuple of Objective
    constraints : tuple of Constraint
    evaluation : EvaluationSettings
    gradient : GradientOptions
    optuna : OptunaOptions
        Options of ``method = "optuna"``.
    extras : tuple of Extra
    twin : TwinSettings
        Excitation of the twin metrics.
    uncertainty : Uncertainty or None
        The box of uncertain parameters (``[uncertainty]``), if any.
    source_text : str
        The study file text (stored with the results; its hash identifies the study).
    """

    name: str
    title: str
    description: str
    method: Method
    base: Design
    variables: tuple[Variable, ...]
    load_cases: tuple[LoadCase, ...]
    objectives: tuple[Objective, ...]
    constraints: tuple[Constraint, ...] = ()
    evaluation: EvaluationSettings = EvaluationSettings()
    gradient: GradientOptions = GradientOptions()
    optuna: OptunaOptions = OptunaOptions()
    extras: tuple[Extra, ...] = ()
    twin: TwinSettings = TwinSettings()
    uncertainty: Uncertainty | None = None
    source_text: str = field(default="", compare=False)

    @property
    def worst_case(self) -> bool:
        """Whether the study optimises the worst case over its uncertainty box."""
        return self.uncertainty is not None and self.uncertainty.robust is Robust.WORST_CASE

    @property
    def source_hash(self) -> str:
        """SHA-256 of the study file text (provenance; stores made before :attr:`definition_hash`
        existed are bound to it)."""
        return hashlib.sha256(self.source_text.encode("utf-8")).hexdigest()

    @property
    def definition_hash(self) -> str:
        """SHA-256 of what the stored results depend on: the study file's data without its comments
        and the ``[study]`` keys that only describe it (:data:`DESCRIPTIVE_KEYS`), plus the base
        design as used (``--design`` and ``--model`` replace it). Editing a comment, the title or the
        description keeps a study's stored results valid, and so does the Optuna method's
        ``n_trials`` (:data:`RESUMABLE_KEYS`: a study continues to more trials); any other change does not. The base
        design enters by its values (:func:`~cauto_opt.model.design.design_to_dict`), without its
        name and free-text ``sources``."""
        try:
            data = tomllib.loads(self.source_text)
        except tomllib.TOMLDecodeError:  # not from a file (built in code): the text is all there is
            data = {"text": self.source_text}
        data["study"] = {k: v for k, v in dict(data.get("study", {})).items() if k not in DESCRIPTIVE_KEYS}
        for table, keys in RESUMABLE_KEYS.items():
            if isinstance(data.get(table), dict):
                data[table] = {k: v for k, v in data[table].items() if k not in keys}
        _metrics_as_first_named(data)
        base = {k: v for k, v in design_to_dict(self.base).items() if k not in ("sources", "name")}
        canonical = json.dumps({"file": data, "base": base}, sort_keys=True, default=str)
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()

    @property
    def metrics_needed(self) -> tuple[Metric, ...]:
        """Metrics named by objectives and constraints, in order, without repeats."""
        seen: dict[Metric, None] = {}
        for m in [o.metric for o in self.objectives] + [c.metric for c in self.constraints]:
            seen[m] = None
        return tuple(seen)

    def base_values(self) -> dict[str, float]:
        """The baseline's value of every variable."""
        return {v.field: getattr(self.base, v.field) if v.categorical else float(getattr(self.base, v.field))
                for v in self.variables}


# ------------------------------------------------------------------------------------------------
# Parsing
# ------------------------------------------------------------------------------------------------
_TOP_KEYS = ("study", "base", "variables", "load_cases", "objectives", "constraints", "evaluation", "gradient", "optuna", "report",
             "twin", "uncertainty")  # fmt: skip
#: Longest study name: RESULTS/NAME__DESIGN-HASH__MODEL/ must stay below the 255-character file-name limit.
STUDY_NAME_LENGTH_MAX = 100
#: Largest study file read [bytes] and deepest nesting of its tables and arrays.
STUDY_FILE_BYTES_MAX = 4 << 20
STUDY_NESTING_MAX = 32

_STUDY_KEYS = ("name", "title", "description", "method")
_VARIABLE_KEYS = ("field", "lower", "upper", "points", "values")
_LOAD_KEYS = ("name", "payload_kg", "base_roll_deg", "base_pitch_deg", "wrench", "wrench_box")
_OBJECTIVE_KEYS = ("metric", "sense")
_CONSTRAINT_KEYS = ("metric", "min", "max")
_EVALUATION_KEYS = ("n_theta", "n_phi")
_GRADIENT_KEYS = ("starts", "directions", "max_iter")
_OPTUNA_KEYS = ("n_trials", "sampler", "seed", "n_startup_trials", "population_size")
#: Largest seed of the Optuna samplers (NumPy's 32-bit seeds).
_SEED_MAX = 2**32 - 1
_REPORT_KEYS = ("extras",)
_UNCERTAINTY_KEYS = ("parameters", "robust", "sensitivity")
_PARAMETER_KEYS = ("field", "relative", "lower", "upper")
_TWIN_KEYS = ("theta_deg", "phi_deg", "speed_fraction", "shaping", "rate_hz", "settle_s", "payload_kg", "model_error_poses_deg")


def _table(data: Any, where: str, allowed: tuple[str, ...], src: str | None) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError(where, data, f"a table with keys {', '.join(allowed)}", src)
    unknown = [k for k in data if k not in allowed]
    if unknown:
        raise InputError(f"{where}.{unknown[0]}", data[unknown[0]], f"one of the keys {', '.join(allowed)}", src)
    return dict(data)


def _array_of_tables(data: Any, where: str, src: str | None) -> list[Any]:
    if not isinstance(data, list):
        raise InputError(where, data, f"an array of tables ([[{where}]])", src)
    return data


def _number(value: Any, where: str, src: str | None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise InputError(where, value, "a finite number", src)
    return float(value)


def _integer(value: Any, where: str, lo: int, hi: int, src: str | None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputError(where, value, f"an integer in [{lo}, {hi}]", src)
    return int(value)


def _text(value: Any, where: str, src: str | None) -> str:
    if not isinstance(value, str):
        raise InputError(where, value, "a string", src)
    return value


def _enum(cls: type[enum.Enum], value: Any, where: str, src: str | None) -> Any:
    allowed = [m.value for m in cls]
    if value not in allowed:
        raise InputError(where, value, f"one of {', '.join(map(str, allowed))}", src)
    return cls(value)


def _metric(value: Any, where: str, src: str | None) -> Metric:
    """The metric named ``value``; a former name (:data:`~cauto_opt.study.metrics.METRIC_ALIASES`)
    is the metric it became (:func:`metric_alias_notes` says so)."""
    m = METRIC_ALIASES[value] if isinstance(value, str) and value in METRIC_ALIASES else _enum(Metric, value, where, src)
    check_metric_available(m, where, src)
    return m


#: The name each renamed metric had first: the definition hash spells metrics so, and a store made
#: before a rename (or a study file still using the former name) resumes.
_FIRST_NAMES = {m: old for old, m in METRIC_ALIASES.items()}


def _metrics_as_first_named(data: dict[str, Any]) -> None:
    """Spell the metrics of ``data``'s objectives and constraints by their first names (in place)."""
    for key in ("objectives", "constraints"):
        tables = data.get(key)
        if not isinstance(tables, list):
            continue
        for t in tables:
            if isinstance(t, dict) and isinstance(t.get("metric"), str):
                try:
                    t["metric"] = _FIRST_NAMES.get(Metric(t["metric"]), t["metric"])
                except ValueError:
                    pass


def metric_alias_notes(study: Study) -> list[str]:
    """One note per objective or constraint of ``study``'s file that names a metric by a former name."""
    try:
        data = tomllib.loads(study.source_text)
    except tomllib.TOMLDecodeError:
        return []
    notes = []
    for key in ("objectives", "constraints"):
        tables = data.get(key)
        for i, t in enumerate(tables if isinstance(tables, list) else []):
            name = t.get("metric") if isinstance(t, dict) else None
            note = metric_alias_note(name, f"{key}[{i}].metric") if isinstance(name, str) else None
            if note:
                notes.append(note)
    return notes


def _parse_variable(i: int, data: Any, src: str | None) -> Variable:
    where = f"variables[{i}]"
    t = _table(data, where, _VARIABLE_KEYS, src)
    if "values" in t:
        return _parse_choice_variable(where, t, src)
    for k in ("field", "lower", "upper"):
        if k not in t:
            raise InputError(f"{where}.{k}", None, "a value (the key is missing)", src)
    fld = t["field"]
    if fld not in VARIABLE_FIELDS:
        raise InputError(f"{where}.field", fld, f"one of the scalar design keys {', '.join(VARIABLE_FIELDS)}", src)
    lo = _number(t["lower"], f"{where}.lower", src)
    hi = _number(t["upper"], f"{where}.upper", src)
    if not lo < hi:
        raise InputError(f"{where}.upper", t["upper"], f"> lower = {lo}", src)
    if lo < 0.0:
        raise InputError(f"{where}.lower", t["lower"], ">= 0 (design values are non-negative)", src)
    points = _integer(t.get("points", DEFAULT_POINTS), f"{where}.points", 1, MAX_POINTS_PER_VARIABLE, src)
    return Variable(field=fld, lower=lo, upper=hi, points=points)


def _parse_choice_variable(where: str, t: Mapping[str, Any], src: str | None) -> Variable:
    mixed = [k for k in ("lower", "upper", "points") if k in t]
    if mixed:
        raise InputError(f"{where}.{mixed[0]}", t[mixed[0]], "absent when values = [...] lists the choices", src)
    fld = t.get("field")
    if fld not in CHOICE_FIELDS:
        raise InputError(f"{where}.field", fld, f"one of the design keys {', '.join(CHOICE_FIELDS)}", src)
    values = t["values"]
    if not isinstance(values, list) or not values or len(values) > MAX_POINTS_PER_VARIABLE:
        raise InputError(f"{where}.values", values, f"a list of 1 to {MAX_POINTS_PER_VARIABLE} choices", src)
    for j, x in enumerate(values):
        if isinstance(x, bool) or not isinstance(x, (int, float, str)) or (isinstance(x, float) and not math.isfinite(x)):
            raise InputError(f"{where}.values[{j}]", x, "a string or a finite number", src)
    if len(set(values)) != len(values):
        dup = next(x for x in values if values.count(x) > 1)
        raise InputError(f"{where}.values", dup, "each choice at most once", src)
    numbers = [float(x) for x in values if not isinstance(x, str)]
    lo, hi = (min(numbers), max(numbers)) if len(numbers) == len(values) else (math.nan, math.nan)
    return Variable(field=fld, lower=lo, upper=hi, points=len(values), choices=tuple(values))


def _check_choices(variables: tuple[Variable, ...], base: Design, src: str | None) -> None:
    """Every choice makes a valid design with the base (named by its position in the file)."""
    for i, v in enumerate(variables):
        for j, x in enumerate(v.choices):
            try:
                base.replace(**{v.field: x})
            except InputError as e:
                raise InputError(f"variables[{i}].values[{j}]", x, f"a valid {v.field} ({e.allowed})", src) from None
            except (TypeError, ValueError) as e:
                raise InputError(f"variables[{i}].values[{j}]", x, f"a valid {v.field} ({e})", src) from None


def _parse_load(i: int, data: Any, src: str | None) -> LoadCase:
    where = f"load_cases[{i}]"
    t = _table(data, where, _LOAD_KEYS, src)
    name = _text(t.get("name", f"load case {i + 1}"), f"{where}.name", src)
    payload = t.get("payload_kg")
    if payload is not None:
        payload = _number(payload, f"{where}.payload_kg", src)
        if not 0.0 <= payload <= PAYLOAD_KG_MAX:
            raise InputError(f"{where}.payload_kg", payload, f"a carried mass in [0, {PAYLOAD_KG_MAX:g}] kg", src)
    roll = math.radians(_number(t.get("base_roll_deg", 0.0), f"{where}.base_roll_deg", src))
    pitch = math.radians(_number(t.get("base_pitch_deg", 0.0), f"{where}.base_pitch_deg", src))
    wrench = t.get("wrench", [0.0] * _WRENCH_SIZE)
    if not isinstance(wrench, list) or len(wrench) != _WRENCH_SIZE:
        raise InputError(f"{where}.wrench", wrench, "6 numbers (Px, Py, Pz [N], Wx, Wy, Wz [N m])", src)
    w = tuple(_number(x, f"{where}.wrench", src) for x in wrench)
    box = t.get("wrench_box", [0.0] * _WRENCH_SIZE)
    if not isinstance(box, list) or len(box) != _WRENCH_SIZE:
        raise InputError(f"{where}.wrench_box", box, "6 half-widths >= 0 (Px, Py, Pz [N], Wx, Wy, Wz [N m])", src)
    wb = tuple(_number(x, f"{where}.wrench_box", src) for x in box)
    if any(x < 0.0 for x in wb):
        raise InputError(f"{where}.wrench_box", box, "half-widths >= 0", src)
    if any(w) and any(wb):
        raise InputError(f"{where}.wrench_box", box, "all zero when a fixed wrench is given (one or the other)", src)
    return LoadCase(name=name, payload_kg=payload, base_roll_pitch_rad=(roll, pitch), wrench=w, wrench_box=wb)


def _parse_objective(i: int, data: Any, src: str | None) -> Objective:
    where = f"objectives[{i}]"
    t = _table(data, where, _OBJECTIVE_KEYS, src)
    if "metric" not in t:
        raise InputError(f"{where}.metric", None, f"a value: one of {', '.join(m.value for m in Metric)}", src)
    return Objective(
        metric=_metric(t["metric"], f"{where}.metric", src),
        sense=_enum(Sense, t.get("sense", Sense.MAXIMIZE.value), f"{where}.sense", src),
    )


def _parse_constraint(i: int, data: Any, src: str | None) -> Constraint:
    where = f"constraints[{i}]"
    t = _table(data, where, _CONSTRAINT_KEYS, src)
    if "metric" not in t:
        raise InputError(f"{where}.metric", None, f"a value: one of {', '.join(m.value for m in Metric)}", src)
    lo = None if "min" not in t else _number(t["min"], f"{where}.min", src)
    hi = None if "max" not in t else _number(t["max"], f"{where}.max", src)
    if lo is None and hi is None:
        raise InputError(where, t, "a min and/or a max", src)
    if lo is not None and hi is not None and lo > hi:
        raise InputError(f"{where}.max", hi, f">= min = {lo}", src)
    return Constraint(metric=_metric(t["metric"], f"{where}.metric", src), min=lo, max=hi)


def _twin_angle(value: Any, where: str, src: str | None) -> float:
    theta = _number(value, where, src)
    if not 0.0 < theta <= 90.0:
        raise InputError(where, value, "a bending angle in (0, 90] deg", src)
    return theta


def _parse_twin(data: Any, base: Design, variables: tuple[Variable, ...], src: str | None) -> TwinSettings:
    t = _table(data, "twin", _TWIN_KEYS, src)
    theta = _twin_angle(t.get("theta_deg", DEFAULT_TWIN_THETA_DEG), "twin.theta_deg", src)
    # the largest bending angle any design of the study may have: the base's, or the variable's upper bound
    limit = max([float(base.bending_angle_max_deg)] + [v.upper for v in variables if v.field == "bending_angle_max_deg"])
    if theta > limit:
        raise InputError("twin.theta_deg", theta, f"a bending angle in (0, {limit:g}] deg (bending_angle_max_deg)", src)
    phi = _number(t.get("phi_deg", DEFAULT_TWIN_PHI_DEG), "twin.phi_deg", src)
    speed = _number(t.get("speed_fraction", 1.0), "twin.speed_fraction", src)
    if not 0.0 < speed <= 1.0:
        raise InputError("twin.speed_fraction", speed, "a fraction in (0, 1] of the servo limits", src)
    shaping = DEFAULT_TWIN_SHAPING
    if "shaping" in t:  # the shaper names are the planner's (imported only when a study sets one)
        from cauto_opt.analysis.trajectory.shaping import ShaperKind

        shaping = _enum(ShaperKind, t["shaping"], "twin.shaping", src).value
    rate = _number(t.get("rate_hz", DEFAULT_TWIN_RATE_HZ), "twin.rate_hz", src)
    lo, hi = TWIN_RATE_RANGE_HZ
    if not lo <= rate <= hi:
        raise InputError("twin.rate_hz", rate, f"a command rate in [{lo:g}, {hi:g}] Hz", src)
    settle = _number(t.get("settle_s", DEFAULT_TWIN_SETTLE_S), "twin.settle_s", src)
    lo, hi = TWIN_SETTLE_RANGE_S
    if not lo <= settle <= hi:
        raise InputError("twin.settle_s", settle, f"a time in [{lo:g}, {hi:g}] s", src)
    payload = t.get("payload_kg")
    if payload is not None:
        payload = _number(payload, "twin.payload_kg", src)
        if not 0.0 <= payload <= PAYLOAD_KG_MAX:
            raise InputError("twin.payload_kg", payload, f"a carried mass in [0, {PAYLOAD_KG_MAX:g}] kg", src)
    poses_raw = t.get("model_error_poses_deg", [list(p) for p in DEFAULT_TWIN_MODEL_ERROR_POSES_DEG])
    shape = f"a list of 1 to {TWIN_MODEL_ERROR_POSES_MAX} [theta_deg, phi_deg] pairs"
    if not isinstance(poses_raw, list) or not 1 <= len(poses_raw) <= TWIN_MODEL_ERROR_POSES_MAX:
        raise InputError("twin.model_error_poses_deg", poses_raw, shape, src)
    poses = []
    for i, pose in enumerate(poses_raw):
        where = f"twin.model_error_poses_deg[{i}]"
        if not isinstance(pose, list) or len(pose) != 2:
            raise InputError(where, pose, "a pair [theta_deg, phi_deg]", src)
        th = _twin_angle(pose[0], where, src)
        poses.append((math.radians(th), math.radians(_number(pose[1], where, src))))
    return TwinSettings(
        theta_rad=math.radians(theta),
        phi_rad=math.radians(phi),
        speed_fraction=speed,
        shaping=shaping,
        rate_hz=rate,
        settle_s=settle,
        payload_kg=payload,
        model_error_poses_rad=tuple(poses),
    )


def _parse_parameter(i: int, data: Any, base: Design, variables: tuple[Variable, ...], src: str | None) -> UncertainParameter:
    where = f"uncertainty.parameters[{i}]"
    t = _table(data, where, _PARAMETER_KEYS, src)
    fld = t.get("field")
    if fld not in VARIABLE_FIELDS:
        raise InputError(f"{where}.field", fld, f"one of the scalar design keys {', '.join(VARIABLE_FIELDS)}", src)
    if fld in {v.field for v in variables}:
        raise InputError(f"{where}.field", fld, "a design key that is not one of the study's [[variables]]", src)
    nominal = float(getattr(base, fld))
    if "relative" in t:
        both = [k for k in ("lower", "upper") if k in t]
        if both:
            raise InputError(f"{where}.{both[0]}", t[both[0]], "absent when relative is given (one or the other)", src)
        rel = _number(t["relative"], f"{where}.relative", src)
        if not 0.0 < rel < 1.0:
            raise InputError(f"{where}.relative", t["relative"], "a fraction in (0, 1) of the nominal value", src)
        if nominal == 0.0:
            raise InputError(f"{where}.relative", t["relative"], f"absent: the nominal {fld} is 0 (give lower and upper)", src)
        return UncertainParameter(field=fld, relative=rel)
    for k in ("lower", "upper"):
        if k not in t:
            raise InputError(f"{where}.{k}", None, "a value (give relative, or lower and upper)", src)
    lo = _number(t["lower"], f"{where}.lower", src)
    hi = _number(t["upper"], f"{where}.upper", src)
    if not lo < hi:
        raise InputError(f"{where}.upper", t["upper"], f"> lower = {lo}", src)
    if lo < 0.0:
        raise InputError(f"{where}.lower", t["lower"], ">= 0 (design values are non-negative)", src)
    if not lo <= nominal <= hi:
        raise InputError(f"{where}.lower", t["lower"], f"a range that holds the nominal {fld} = {nominal:g}", src)
    return UncertainParameter(field=fld, lower=lo, upper=hi)


def _parse_uncertainty(data: Any, base: Design, variables: tuple[Variable, ...], src: str | None) -> Uncertainty:
    t = _table(data, "uncertainty", _UNCERTAINTY_KEYS, src)
    raw = t.get("parameters")
    if not isinstance(raw, list) or not 1 <= len(raw) <= MAX_UNCERTAIN_PARAMETERS:
        raise InputError("uncertainty.parameters", raw, f"a list of 1 to {MAX_UNCERTAIN_PARAMETERS} tables "
                         "{field = KEY, relative = FRACTION} or {field = KEY, lower = LOW, upper = HIGH}", src)  # fmt: skip
    params = tuple(_parse_parameter(i, p, base, variables, src) for i, p in enumerate(raw))
    fields = [p.field for p in params]
    dup = [f for f in fields if fields.count(f) > 1]
    if dup:
        raise InputError("uncertainty.parameters.field", dup[0], "each design key at most once", src)
    robust = _enum(Robust, t.get("robust", Robust.NOMINAL.value), "uncertainty.robust", src)
    sensitivity = t.get("sensitivity", True)
    if not isinstance(sensitivity, bool):
        raise InputError("uncertainty.sensitivity", sensitivity, "true or false", src)
    u = Uncertainty(parameters=params, robust=robust, sensitivity=sensitivity)
    # every corner and every single-parameter change must make a valid design with the base
    changes = [(f"corner {j + 1}", c) for j, c in enumerate(u.corners(base))]
    changes += [(f"{params[i].field} {side}", {params[i].field: x}) for i, side, x in u.one_at_a_time(base)]
    for what, change in changes:
        try:
            base.replace(**change)
        except InputError as e:
            raise InputError("uncertainty.parameters", change, f"a box whose every point is a valid design ({what}: {e.field} "
                             f"{e.allowed})", src) from None  # fmt: skip
        except (TypeError, ValueError) as e:
            raise InputError("uncertainty.parameters", change, f"a box whose every point is a valid design ({what}: {e})",
                             src) from None  # fmt: skip
    return u


def study_from_dict(data: Mapping[str, Any], source_text: str = "", src: str | None = None) -> Study:
    """Build and validate a :class:`Study` from the parsed TOML tables.

    Raises
    ------
    InputError
        Unknown key (naming it and the allowed keys), missing key, bad bound, unknown metric, a
        method that cannot handle the problem.
    """
    top = _table(data, "study file", _TOP_KEYS, src)
    for k in ("study", "base", "variables", "objectives"):
        if k not in top:
            raise InputError(k, None, f"a [{k}] table (the key is missing)", src)
    st = _table(top["study"], "study", _STUDY_KEYS, src)
    if "name" not in st:
        raise InputError("study.name", None, "a name (the results go to results/NAME/)", src)
    name = _text(st["name"], "study.name", src)
    if not name or set(name) - _STUDY_NAME_CHARS or len(name) > STUDY_NAME_LENGTH_MAX or name.startswith("-"):
        shown = name if len(name) <= 60 else name[:40] + f"... ({len(name)} characters)"
        raise InputError("study.name", shown, f"a non-empty name of at most {STUDY_NAME_LENGTH_MAX} lowercase letters, "
                         "digits, '_' and '-' (not starting with '-')", src)  # fmt: skip
    method = _enum(Method, st.get("method", Method.GRID.value), "study.method", src)
    base_table = top["base"]
    if not isinstance(base_table, Mapping):
        raise InputError("base", base_table, "a table: preset = \"larmbot\" plus design keys", src)
    base = design_from_dict(base_table, source=src)

    variables = tuple(_parse_variable(i, v, src) for i, v in enumerate(_array_of_tables(top["variables"], "variables", src)))
    if not variables:
        raise InputError("variables", [], "at least one [[variables]] table", src)
    fields = [v.field for v in variables]
    dup = [f for f in fields if fields.count(f) > 1]
    if dup:
        raise InputError("variables.field", dup[0], "each design key at most once", src)
    _check_choices(variables, base, src)
    loads = tuple(_parse_load(i, v, src) for i, v in enumerate(_array_of_tables(top.get("load_cases", []), "load_cases", src)))
    objectives = tuple(_parse_objective(i, v, src) for i, v in enumerate(_array_of_tables(top["objectives"], "objectives", src)))
    if not objectives:
        raise InputError("objectives", [], "at least one [[objectives]] table", src)
    constraints = tuple(
        _parse_constraint(i, v, src) for i, v in enumerate(_array_of_tables(top.get("constraints", []), "constraints", src))
    )
    ev = _table(top.get("evaluation", {}), "evaluation", _EVALUATION_KEYS, src)
    evaluation = EvaluationSettings(
        n_theta=_integer(ev.get("n_theta", DEFAULT_N_THETA), "evaluation.n_theta", _MIN_GRID, 1000, src),
        n_phi=_integer(ev.get("n_phi", DEFAULT_N_PHI), "evaluation.n_phi", _MIN_GRID + 2, 3600, src),
    )
    gr = _table(top.get("gradient", {}), "gradient", _GRADIENT_KEYS, src)
    gradient = GradientOptions(
        starts=_integer(gr.get("starts", DEFAULT_STARTS), "gradient.starts", 1, 100, src),
        directions=_integer(gr.get("directions", DEFAULT_DIRECTIONS), "gradient.directions", 4, 360, src),
        max_iter=_integer(gr.get("max_iter", DEFAULT_MAX_ITER), "gradient.max_iter", 1, 10000, src),
    )
    optuna = _parse_optuna(top.get("optuna", {}), method, len(objectives), src)
    rep = _table(top.get("report", {}), "report", _REPORT_KEYS, src)
    extras_raw = rep.get("extras", [])
    if not isinstance(extras_raw, list):
        raise InputError("report.extras", extras_raw, f"a list of {', '.join(e.value for e in Extra)}", src)
    extras = tuple(_enum(Extra, e, "report.extras", src) for e in extras_raw)
    twin = _parse_twin(top.get("twin", {}), base, variables, src)
    uncertainty = None if "uncertainty" not in top else _parse_uncertainty(top["uncertainty"], base, variables, src)

    study = Study(
        name=name,
        title=_text(st.get("title", name), "study.title", src),
        description=_text(st.get("description", ""), "study.description", src),
        method=method,
        base=base,
        variables=variables,
        load_cases=loads,
        objectives=objectives,
        constraints=constraints,
        evaluation=evaluation,
        gradient=gradient,
        optuna=optuna,
        extras=extras,
        twin=twin,
        uncertainty=uncertainty,
        source_text=source_text,
    )
    _check_method(study, src)
    return study


def _parse_optuna(data: Any, method: Method, n_objectives: int, src: str | None) -> OptunaOptions:
    """The ``[optuna]`` table (checked whatever the method; ``n_trials`` required with method optuna)."""
    t = _table(data, "optuna", _OPTUNA_KEYS, src)
    n_trials = None
    if "n_trials" in t:
        n_trials = _integer(t["n_trials"], "optuna.n_trials", 1, MAX_TRIALS, src)
    elif method is Method.OPTUNA:
        raise InputError("optuna.n_trials", None, f"an integer in [1, {MAX_TRIALS}]: the number of trials of method = "
                         "\"optuna\" (the key is missing; add an [optuna] table with n_trials = ...)", src)  # fmt: skip
    default = OptunaSampler.TPE if n_objectives == 1 else OptunaSampler.NSGA2
    sampler = _enum(OptunaSampler, t.get("sampler", default.value), "optuna.sampler", src)
    if sampler is OptunaSampler.CMAES and n_objectives > 1:
        raise InputError("optuna.sampler", sampler.value, f"tpe or nsga2 for a study with {n_objectives} [[objectives]] "
                         "(CMA-ES optimises one objective)", src)  # fmt: skip
    seed = _integer(t.get("seed", 0), "optuna.seed", 0, _SEED_MAX, src)
    startup = None
    if "n_startup_trials" in t:
        if sampler is OptunaSampler.NSGA2:
            raise InputError("optuna.n_startup_trials", t["n_startup_trials"], "absent with sampler = \"nsga2\" (its first "
                             "generation is random: set population_size)", src)  # fmt: skip
        startup = _integer(t["n_startup_trials"], "optuna.n_startup_trials", 0, MAX_TRIALS, src)
    population = None
    if "population_size" in t:
        if sampler is not OptunaSampler.NSGA2:
            raise InputError("optuna.population_size", t["population_size"], f"absent with sampler = \"{sampler.value}\" "
                             "(the population of sampler = \"nsga2\")", src)  # fmt: skip
        population = _integer(t["population_size"], "optuna.population_size", 2, MAX_TRIALS, src)
    return OptunaOptions(n_trials=n_trials, sampler=sampler, seed=seed, n_startup_trials=startup, population_size=population)


def _check_method(study: Study, src: str | None) -> None:
    if study.method is Method.PARETO and len(study.objectives) < 2:
        raise InputError("study.method", "pareto", "a study with at least two [[objectives]] (or method = \"grid\")", src)
    n = math.prod(len(v.grid()) for v in study.variables)
    choice = next((v for v in study.variables if v.categorical), None)
    if study.uncertainty is not None and study.method is Method.GRADIENT:
        raise InputError("study.method", "gradient", "grid or pareto for a study with an [uncertainty] table", src)
    if choice is not None and study.method is Method.GRADIENT:
        raise InputError("study.method", "gradient", f"grid or pareto for a variable with values = [...] ({choice.field})", src)
    if choice is not None and study.method is Method.OPTUNA and study.optuna.sampler is OptunaSampler.CMAES:
        raise InputError("optuna.sampler", "cmaes", f"tpe or nsga2 for a variable with values = [...] ({choice.field}; "
                         "CMA-ES samples continuous variables only)", src)  # fmt: skip
    if study.method in (Method.GRID, Method.PARETO) and n > MAX_DESIGNS:
        raise InputError("variables.points", n, f"a grid of at most {MAX_DESIGNS} designs (product of points)", src)
    needs_loads = [m for m in study.metrics_needed if METRICS[m].needs_load]
    if needs_loads and not study.load_cases:
        raise InputError(
            "load_cases", [], f"at least one [[load_cases]] table (metric {needs_loads[0].value} needs a load)", src
        )
    if study.method is Method.GRADIENT:
        from cauto_opt.study.gradient import check_gradient_problem

        check_gradient_problem(study, src)


def study_as_stored(text: str, name: str | None, base_json: str | None, src: str | None = None) -> Study:
    """The study of a results store: its file text, with the name and base design it ran with
    (recorded by :meth:`~cauto_opt.study.storage.StudyStore.bind_run_study`; absent in stores made
    before: the file's own)."""
    study = study_from_dict(tomllib.loads(text), source_text=text, src=src)
    changes: dict[str, Any] = {}
    if name:
        changes["name"] = name
    if base_json:
        changes["base"] = design_from_dict(json.loads(base_json), source=f"{src or 'store'}: base design as run")
    return dataclasses.replace(study, **changes) if changes else study


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (``.toml``)."""
    from cauto_opt.model.design import parse_json_or_toml

    p = Path(path)
    s = str(path)
    shown = s if len(s) <= 80 else f"{s[:24]}...{s[-40:]} ({len(s)} characters)"
    allowed = "an existing study file (.toml), e.g. studies/radius_sweep.toml"
    try:
        is_file = p.is_file()
    except (OSError, ValueError) as e:  # name too long, NUL byte
        raise InputError("STUDY", shown, f"{allowed} ({getattr(e, 'strerror', None) or e})") from None
    if not is_file:
        raise InputError("STUDY", shown, allowed)
    if p.suffix.lower() != ".toml":
        raise InputError("STUDY", shown, "a file ending in .toml")
    try:
        if p.stat().st_size > STUDY_FILE_BYTES_MAX:
            raise InputError("STUDY", shown, f"a study file of at most {STUDY_FILE_BYTES_MAX} bytes")
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError("STUDY", shown, f"a readable study file ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise InputError("STUDY", shown, f"a UTF-8 encoded TOML file (byte {e.start} is not UTF-8)") from None
    data = parse_json_or_toml(text, ".toml", "STUDY", str(p), nesting_max=STUDY_NESTING_MAX)
    return study_from_dict(data, source_text=text, src=shown)
