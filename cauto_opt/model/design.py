"""The torso design: one immutable object of four parts holding every parameter.

The parts are :class:`TendonRouting` (where the tendons run, their tension range and stiffness),
:class:`Backbone` (length, bending limit, stiffness and the backbone model), :class:`Servos`
(spools, ranges, limits, PWM, servo stiffness) and :class:`Payload` (the carried mass). The design
file is flat: its keys are the parts' field names (:func:`design_keys`, derived from the
dataclasses, never retyped), each readable directly on the design. All quantities are SI unless the
key says otherwise (``*_deg``, ``*_us``), so a design printed with ``cauto-opt design --json`` is
itself a valid design file.

Presets
-------
``larmbot``
    The paper's prototype (Applied Sciences 11(6) 2607, 2021, Table 2). Values the paper does not
    give are assumptions from ``shared/notes/paper-notes.md``; :attr:`Design.sources` records which
    is which.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cauto_opt.errors import InputError
from cauto_opt.inputs import number_problem
from cauto_opt.model.registry import model_names

__all__ = [
    "DESIGN_PARTS",
    "Backbone",
    "Design",
    "Payload",
    "Servos",
    "TendonRouting",
    "design_key_fields",
    "design_keys",
    "PRESETS",
    "STANDARD_GRAVITY_M_S2",
    "STIFFNESS_FACTOR_MAX",
    "STIFFNESS_FACTOR_MIN",
    "check_design",
    "design_from_dict",
    "design_from_file",
    "design_to_dict",
    "design_to_toml",
    "load_design",
    "stiffness_bounds",
]

#: Standard gravity [m/s^2] (ISO 80000-3).
STANDARD_GRAVITY_M_S2 = 9.80665

_PAPER = "paper Table 2"
_INFERRED = "inferred from paper Table 2 (garbled cell), see docs/assumptions.md"
_ASSUMED = "assumed (paper gives none), see docs/assumptions.md"


_POSITIVE = "a finite number > 0"
_NONNEG = "a finite number >= 0"


def _key(kind: str, default: Any = dataclasses.MISSING) -> Any:
    """A design key of a part: ``kind`` says how the validator and the file reader treat it.

    Kinds: ``positive`` and ``nonneg`` (finite numbers), ``vector`` (list of finite numbers),
    ``text``, ``count`` (integer), ``stiffness`` (a number > 0 or ``inf`` for rigid).
    """
    return field(default=default, metadata={"kind": kind})


@dataclass(frozen=True)
class TendonRouting:
    """Where the tendons run and what they may carry.

    Attributes
    ----------
    tendon_radius_m : float
        Distance r of every tendon from the backbone axis [m].
    tendon_angles_deg : tuple of float, shape (n,)
        Angle alpha_i of tendon i from x0 about z0 [deg]; default (0, 90, 180, 270).
    tendon_length_min_m, tendon_length_max_m : float
        Admissible tendon length range [m].
    tension_min_N, tension_max_N : float
        Admissible tendon tension range [N]; ``tension_min_N`` keeps tendons taut.
    tendon_stiffness_N_per_m : float
        Axial stiffness of one tendon together with its spool [N/m]; ``inf`` means rigid.
    """

    tendon_radius_m: float = _key("positive")
    tendon_angles_deg: tuple[float, ...] = _key("vector")
    tendon_length_min_m: float = _key("positive")
    tendon_length_max_m: float = _key("positive")
    tension_min_N: float = _key("nonneg")
    tension_max_N: float = _key("positive")
    tendon_stiffness_N_per_m: float = _key("stiffness", math.inf)


@dataclass(frozen=True)
class Backbone:
    """The flexible backbone and the model that describes it.

    Attributes
    ----------
    backbone_length_m : float
        Neutral backbone length ell [m].
    bending_angle_max_deg : float
        Largest admissible bending angle theta [deg].
    bending_stiffness_Nm_per_rad : float
        k_b in M_theta = k_b theta [N m/rad].
    axial_stiffness_N_per_m : float
        k_c in F_z = k_c dl [N/m].
    torsional_stiffness_Nm_per_rad : float
        k_t in M_z = k_t dphi [N m/rad].
    backbone_model : str
        Which backbone model the analyses use: ``"constant_curvature"`` (single arc) or
        ``"vertebrae"`` (rigid disks joined by spring joints); see :mod:`cauto_opt.model.backbone`.
    vertebra_count : int
        Number N of vertebra disks above the base disk (the chain's bodies; where the disks'
        weights act; the twin).
    vertebra_mass_kg : float
        Mass of each vertebra disk [kg]; its weight is counted when > 0.
    structural_damping_ratio : float
        Damping ratio of the backbone on its first bending mode (stiffness-proportional; the twin).
    """

    backbone_length_m: float = _key("positive")
    bending_angle_max_deg: float = _key("positive")
    bending_stiffness_Nm_per_rad: float = _key("positive")
    axial_stiffness_N_per_m: float = _key("positive")
    torsional_stiffness_Nm_per_rad: float = _key("positive")
    backbone_model: str = _key("text", "constant_curvature")
    vertebra_count: int = _key("count", 8)
    vertebra_mass_kg: float = _key("nonneg", 0.0)
    structural_damping_ratio: float = _key("nonneg", 0.05)


@dataclass(frozen=True)
class Servos:
    """The actuators: spools, servo ranges and limits, PWM commands.

    Attributes
    ----------
    spool_radius_m : float
        Servo spool (pulley) radius [m]: one radian of servo winds ``spool_radius_m`` of tendon.
    servo_zero_offsets_deg : tuple of float, shape (n,)
        Servo angle at which tendon i has the neutral length ``backbone_length_m`` [deg].
    servo_directions : tuple of int, shape (n,)
        +1 if increasing the servo angle shortens (winds) the tendon, -1 otherwise.
    servo_range_deg : float
        Servo angle range [0, servo_range_deg] [deg].
    servo_max_velocity_rad_s, servo_max_acceleration_rad_s2, servo_max_jerk_rad_s3 : float
        Servo kinematic limits [rad/s, rad/s^2, rad/s^3].
    servo_pulse_min_us, servo_pulse_max_us : float
        PWM pulse widths at servo angle 0 and ``servo_range_deg`` [microseconds].
    servo_pulse_resolution_us : float
        Command resolution of the servo controller [microseconds].
    servo_stiffness_Nm_per_rad : float
        Stiffness of the servo position loop at the shaft [N m/rad]; in series with the tendon it
        adds ``spool_radius_m^2 / k`` to the compliance of a servo-held tendon. ``inf``: rigid.
    """

    spool_radius_m: float = _key("positive")
    servo_zero_offsets_deg: tuple[float, ...] = _key("vector")
    servo_directions: tuple[int, ...] = _key("vector")
    servo_range_deg: float = _key("positive")
    servo_max_velocity_rad_s: float = _key("positive")
    servo_max_acceleration_rad_s2: float = _key("positive")
    servo_max_jerk_rad_s3: float = _key("positive")
    servo_pulse_min_us: float = _key("nonneg")
    servo_pulse_max_us: float = _key("positive")
    servo_pulse_resolution_us: float = _key("positive")
    servo_stiffness_Nm_per_rad: float = _key("stiffness", math.inf)


@dataclass(frozen=True)
class Payload:
    """What the torso carries above {S}.

    Attributes
    ----------
    carried_mass_kg : float
        Mass carried above {S} (upper torso, arms, head) [kg]; 0 means no gravity load.
    carried_com_m : tuple of float, shape (3,)
        Centre of mass of the carried mass, in {S} [m].
    carried_inertia_kg_m2 : tuple of float, shape (3,)
        Principal moments of inertia of the carried mass about its centre of mass, axes of {S}
        [kg m^2] (the twin).
    """

    carried_mass_kg: float = _key("nonneg")
    carried_com_m: tuple[float, float, float] = _key("vector")
    carried_inertia_kg_m2: tuple[float, float, float] = _key("vector", (0.0, 0.0, 0.0))


#: The parts of a design, in file order: attribute name -> part class.
DESIGN_PARTS: dict[str, type] = {"routing": TendonRouting, "backbone": Backbone, "servos": Servos, "payload": Payload}
#: Design-file key -> the part that holds it (derived from the part dataclasses, never retyped).
_KEY_PART: dict[str, str] = {f.name: part for part, cls in DESIGN_PARTS.items() for f in dataclasses.fields(cls)}


@dataclass(frozen=True)
class Design:
    """A tendon-driven compliant torso design: a name, its four parts and the sources of its values.

    Every design-file key is readable directly (``design.tendon_radius_m`` is
    ``design.routing.tendon_radius_m``); :func:`design_keys` lists them, derived from the parts.
    Build one from flat keys with :meth:`from_keys`; change keys with :meth:`replace`.

    Attributes
    ----------
    name : str
        Label used in reports.
    routing : TendonRouting
    backbone : Backbone
    servos : Servos
    payload : Payload
    sources : dict
        Key -> where its value comes from (paper table, assumption, calibration). Informational.
    """

    name: str
    routing: TendonRouting
    backbone: Backbone
    servos: Servos
    payload: Payload
    sources: Mapping[str, str] = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        check_design(self)

    def __getattr__(self, name: str) -> Any:
        part = _KEY_PART.get(name)
        if part is None:
            raise AttributeError(f"{type(self).__name__!r} has no attribute {name!r}")
        return getattr(object.__getattribute__(self, part), name)

    @classmethod
    def from_keys(cls, name: str, sources: Mapping[str, str] | None = None, **keys: Any) -> Design:
        """Build a design from design-file keys (each part's keys; defaults where a part has them)."""
        unknown = sorted(set(keys) - set(_KEY_PART))
        if unknown:
            raise InputError(unknown[0], keys[unknown[0]], f"a known design key: {', '.join(design_keys())}")
        parts: dict[str, Any] = {}
        for part, part_cls in DESIGN_PARTS.items():
            own = {k: v for k, v in keys.items() if _KEY_PART[k] == part}
            try:
                parts[part] = part_cls(**own)
            except TypeError:
                missing = [f.name for f in dataclasses.fields(part_cls) if f.name not in own and f.default is dataclasses.MISSING]
                raise InputError(missing[0] if missing else part, None, "a value (the key is missing)") from None
        return cls(name=name, sources=dict(sources or {}), **parts)

    # Derived quantities -------------------------------------------------------------------
    @property
    def n_tendons(self) -> int:
        """Number of tendons n."""
        return len(self.tendon_angles_deg)

    @property
    def tendon_angles_rad(self) -> np.ndarray:
        """Tendon angles alpha_i [rad], shape (n,)."""
        return np.deg2rad(np.asarray(self.tendon_angles_deg, dtype=float))

    @property
    def bending_angle_max_rad(self) -> float:
        """Largest admissible bending angle [rad]."""
        return math.radians(self.bending_angle_max_deg)

    @property
    def stiffness_diagonal(self) -> np.ndarray:
        """Diagonal of the stiffness matrix in bending-vector coordinates (ux, uy, dl, dphi), shape (4,)."""
        kb = self.bending_stiffness_Nm_per_rad
        return np.array([kb, kb, self.axial_stiffness_N_per_m, self.torsional_stiffness_Nm_per_rad])

    def geometry_vector(self) -> np.ndarray:
        """Kinematic parameters ``[ell, r, alpha_1..alpha_n]`` (SI), shape (2 + n,)."""
        return np.concatenate([[self.backbone_length_m, self.tendon_radius_m], self.tendon_angles_rad])

    def replace(self, **changes: Any) -> Design:
        """Return a copy with some design keys (or ``name``, ``sources``, whole parts) changed, validated again."""
        top = {k: changes.pop(k) for k in list(changes) if k in ("name", "sources", *DESIGN_PARTS)}
        unknown = sorted(set(changes) - set(_KEY_PART))
        if unknown:
            raise InputError(unknown[0], changes[unknown[0]], f"a known design key: {', '.join(design_keys())}")
        for part in DESIGN_PARTS:
            own = {k: v for k, v in changes.items() if _KEY_PART[k] == part}
            if own:
                top[part] = dataclasses.replace(top.get(part, getattr(self, part)), **own)
        return dataclasses.replace(self, **top)


def design_key_fields() -> tuple[dataclasses.Field, ...]:
    """The dataclass fields of every design key, part by part (name, type and ``metadata["kind"]``)."""
    return tuple(f for cls in DESIGN_PARTS.values() for f in dataclasses.fields(cls))


def design_keys() -> tuple[str, ...]:
    """Every design-file key, in file order: ``name``, the parts' keys, ``sources``."""
    return ("name", *(f.name for f in design_key_fields()), "sources")


def _keys_of_kind(*kinds: str) -> tuple[str, ...]:
    return tuple(f.name for f in design_key_fields() if f.metadata["kind"] in kinds)


# Field specification: derived from the parts, used by the validator and by the file reader ----------
_SCALAR_POSITIVE = _keys_of_kind("positive")
_SCALAR_NONNEG = _keys_of_kind("nonneg")
_VECTOR_KEYS = _keys_of_kind("vector")
#: Backbone model names accepted by ``backbone_model``: those of the registry
#: (:mod:`cauto_opt.model.registry`), read from it.
BACKBONE_MODEL_NAMES = model_names()
#: Largest vertebra count accepted (the CasADi expressions grow linearly with it).
VERTEBRA_COUNT_MAX = 200
_MIN_TENDONS = 3
_FIELD_NAMES = design_keys()
#: Keys a design file may leave out: they take the part's default (rigid tendons, single arc).
_OPTIONAL = ("sources",) + tuple(f.name for f in design_key_fields() if f.default is not dataclasses.MISSING)


def _short_number(value: Any) -> Any:
    """A huge integer as ``'1000...000 (401 digits)'`` for messages; anything else unchanged."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        digits = len(str(abs(value))) if abs(value) < 10**4000 else "4000+"
        return f"an integer of {digits} digits"
    return value


def _finite(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(key, value, "a number")
    try:
        v = float(value)
    except OverflowError:
        raise InputError(key, _short_number(value), "a finite number (this integer is too large for a float)") from None
    if not math.isfinite(v):
        raise InputError(key, value, "a finite number (not NaN or infinity)")
    return v


#: The design's stiffness keys: backbone (bending, torsion, axial), tendon plus spool, servo loop.
STIFFNESS_KEYS = ("bending_stiffness_Nm_per_rad", "torsional_stiffness_Nm_per_rad", "axial_stiffness_N_per_m",
                  "tendon_stiffness_N_per_m", "servo_stiffness_Nm_per_rad")


def design_with_scaled_stiffness(design: Design, stiffness_scale: float = 1.0, damping_scale: float = 1.0) -> Design:
    """The design with every stiffness (:data:`STIFFNESS_KEYS`) times ``stiffness_scale`` and the
    structural damping ratio times ``damping_scale`` (model-error studies: ±20 % cases)."""
    if stiffness_scale == 1.0 and damping_scale == 1.0:
        return design
    s = float(stiffness_scale)
    return design.replace(**{k: s * getattr(design, k) for k in STIFFNESS_KEYS},
                          structural_damping_ratio=float(damping_scale) * design.structural_damping_ratio)


#: Largest carried mass any input may give [kg] (designs, loads, CLI options): the model represents
#: nothing beyond, and larger values only reach the solvers as overflow.
PAYLOAD_KG_MAX = 1e4


#: Sanity bounds of the design's stiffnesses, as factors of a reference stiffness that the design's
#: own loads define (:func:`stiffness_bounds`): softer than ``STIFFNESS_FACTOR_MIN`` times the
#: reference, the design's own full load would bend or compress it by a thousand radians or
#: lengths (no model here represents that, and the solvers stop converging far before); stiffer
#: than ``STIFFNESS_FACTOR_MAX`` times, that load deflects it by less than a billionth: rigid for
#: every computation, and only the conditioning of the equations suffers (write ``inf`` where a
#: tendon or servo is meant to be rigid).
STIFFNESS_FACTOR_MIN = 1e-3
STIFFNESS_FACTOR_MAX = 1e9


def stiffness_bounds(d: Design) -> dict[str, tuple[float, float, str]]:
    """Allowed range of each stiffness of ``d``: key -> (low, high, what the reference is).

    The reference stiffness of each key, from the design's own loads (each one's deflection under
    its reference load is one radian or one length):

    - ``bending_stiffness_Nm_per_rad``, ``torsional_stiffness_Nm_per_rad``: the larger of the
      moment of one tendon at full tension, ``tension_max_N * tendon_radius_m``, and the gravity
      load of the carried mass at the straight pose, ``m g (L/3 + c_z)`` -- the destabilising
      stiffness of the single arc (the straight torso stands on its own above it);
    - ``axial_stiffness_N_per_m``: every tendon at full tension plus the carried weight, divided
      by the backbone length;
    - ``tendon_stiffness_N_per_m``: full tension over the shortest tendon length;
    - ``servo_stiffness_Nm_per_rad``: the spool torque at full tension, ``tension_max_N *
      spool_radius_m`` (``inf``, rigid, is allowed for the last two).

    The bounds are :data:`STIFFNESS_FACTOR_MIN` and :data:`STIFFNESS_FACTOR_MAX` times the reference.
    """
    weight = float(d.carried_mass_kg) * STANDARD_GRAVITY_M_S2
    lever = max(0.0, float(d.backbone_length_m) / 3.0 + float(d.carried_com_m[2]))
    moment = max(float(d.tension_max_N) * float(d.tendon_radius_m), weight * lever)
    refs = {
        "bending_stiffness_Nm_per_rad": (moment, "N m/rad", "max(tension_max x tendon_radius, carried weight x (L/3 + com_z))"),
        "torsional_stiffness_Nm_per_rad": (moment, "N m/rad", "max(tension_max x tendon_radius, carried weight x (L/3 + com_z))"),
        "axial_stiffness_N_per_m": ((d.n_tendons * float(d.tension_max_N) + weight) / float(d.backbone_length_m), "N/m",
                                    "(n_tendons x tension_max + carried weight) / backbone_length"),
        "tendon_stiffness_N_per_m": (float(d.tension_max_N) / float(d.tendon_length_min_m), "N/m", "tension_max / tendon_length_min"),
        "servo_stiffness_Nm_per_rad": (float(d.tension_max_N) * float(d.spool_radius_m), "N m/rad", "tension_max x spool_radius"),
    }  # fmt: skip
    out = {}
    for key, (ref, unit, what) in refs.items():
        lo, hi = STIFFNESS_FACTOR_MIN * ref, STIFFNESS_FACTOR_MAX * ref
        out[key] = (lo, hi, f"a stiffness in [{lo:.3g}, {hi:.3g}] {unit} ({STIFFNESS_FACTOR_MIN:g} to {STIFFNESS_FACTOR_MAX:g} "
                             f"times the design's own load scale {what} = {ref:.4g} {unit})")  # fmt: skip
    return out


def _check_stiffness_bounds(d: Design) -> None:
    for key, (lo, hi, allowed) in stiffness_bounds(d).items():
        v = float(getattr(d, key))
        if math.isinf(v) and key in ("tendon_stiffness_N_per_m", "servo_stiffness_Nm_per_rad"):
            continue  # rigid
        if not lo <= v <= hi:
            rigid = ", or inf for rigid" if key in ("tendon_stiffness_N_per_m", "servo_stiffness_Nm_per_rad") else ""
            raise InputError(key, getattr(d, key), allowed + rigid)


def check_design(d: Design) -> None:
    """Validate a design; raise :class:`InputError` naming the key, the value and what is allowed.

    Checks sign and finiteness of every number, and the geometry: at least three tendons whose
    angles positively span the plane (largest gap < 180 deg), a straight pose inside the tendon
    length range and tendons of positive length at the largest bending angle. A servo range that
    does not cover the whole tendon stroke is allowed (it then limits the stroke: the IK reports
    ``servo_angle_min[i]``/``servo_angle_max[i]``, studies constrain ``servo_range_excess_rad``).
    Each stiffness lies within the sanity bounds of :func:`stiffness_bounds`.
    """
    if not isinstance(d.name, str) or not d.name:
        raise InputError("name", d.name, "a non-empty string")
    for key in _SCALAR_POSITIVE:
        v = _finite(key, getattr(d, key))
        if v <= 0.0:
            raise InputError(key, getattr(d, key), _POSITIVE)
    for key in _SCALAR_NONNEG:
        v = _finite(key, getattr(d, key))
        if v < 0.0:
            raise InputError(key, getattr(d, key), _NONNEG)
    n = len(d.tendon_angles_deg)
    if n < _MIN_TENDONS:
        raise InputError("tendon_angles_deg", list(d.tendon_angles_deg), f"at least {_MIN_TENDONS} angles")
    for key in _VECTOR_KEYS:
        for v in getattr(d, key):
            _finite(key, v)
    for key in ("servo_zero_offsets_deg", "servo_directions"):
        if len(getattr(d, key)) != n:
            raise InputError(key, list(getattr(d, key)), f"{n} values, one per tendon (as tendon_angles_deg)")
    if d.carried_mass_kg > PAYLOAD_KG_MAX:
        raise InputError("carried_mass_kg", d.carried_mass_kg, f"a carried mass in [0, {PAYLOAD_KG_MAX:g}] kg")
    if len(d.carried_com_m) != 3:
        raise InputError("carried_com_m", list(d.carried_com_m), "3 values (x, y, z in {S}, m)")
    if len(d.carried_inertia_kg_m2) != 3 or any(v < 0.0 for v in d.carried_inertia_kg_m2):
        raise InputError("carried_inertia_kg_m2", list(d.carried_inertia_kg_m2), "3 finite values >= 0 (kg m^2)")
    if d.backbone_model not in BACKBONE_MODEL_NAMES:
        raise InputError("backbone_model", d.backbone_model, f"one of {', '.join(BACKBONE_MODEL_NAMES)}")
    if isinstance(d.vertebra_count, bool) or not isinstance(d.vertebra_count, int) or not 1 <= d.vertebra_count <= VERTEBRA_COUNT_MAX:
        raise InputError("vertebra_count", d.vertebra_count, f"an integer in [1, {VERTEBRA_COUNT_MAX}]")
    for key, unit in (("tendon_stiffness_N_per_m", "N/m"), ("servo_stiffness_Nm_per_rad", "N m/rad")):
        ks = getattr(d, key)
        if isinstance(ks, bool) or not isinstance(ks, (int, float, np.floating, np.integer)) or math.isnan(ks) or ks <= 0.0:
            raise InputError(key, ks, f"a number > 0 {unit}, or inf for rigid")
    if any(s not in (1, -1) for s in d.servo_directions):
        raise InputError("servo_directions", list(d.servo_directions), "each +1 or -1")
    ang = np.sort(np.mod(np.asarray(d.tendon_angles_deg, float), 360.0))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 360.0]]))
    if np.min(gaps) <= 0.0:
        raise InputError("tendon_angles_deg", list(d.tendon_angles_deg), "distinct angles (mod 360)")
    if np.max(gaps) >= 180.0:
        raise InputError(
            "tendon_angles_deg",
            list(d.tendon_angles_deg),
            "angles that positively span the plane (every gap between neighbours < 180 deg)",
        )
    if d.bending_angle_max_deg > 180.0:
        raise InputError("bending_angle_max_deg", d.bending_angle_max_deg, "a value in (0, 180]")
    if d.tension_min_N >= d.tension_max_N:
        raise InputError("tension_min_N", d.tension_min_N, f"< tension_max_N = {d.tension_max_N}")
    if d.tendon_length_min_m >= d.tendon_length_max_m:
        raise InputError(
            "tendon_length_min_m", d.tendon_length_min_m, f"< tendon_length_max_m = {d.tendon_length_max_m}"
        )
    ell = d.backbone_length_m
    if not d.tendon_length_min_m <= ell <= d.tendon_length_max_m:
        raise InputError(
            "backbone_length_m",
            ell,
            f"within [tendon_length_min_m, tendon_length_max_m] = [{d.tendon_length_min_m}, "
            f"{d.tendon_length_max_m}] so the straight pose is reachable",
        )
    shortest = ell - math.radians(d.bending_angle_max_deg) * d.tendon_radius_m
    if shortest <= 0.0:
        raise InputError(
            "tendon_radius_m",
            d.tendon_radius_m,
            f"< backbone_length_m / bending_angle_max = {ell / math.radians(d.bending_angle_max_deg):.6g} m "
            "(tendons would have non-positive length)",
        )
    if d.servo_pulse_min_us >= d.servo_pulse_max_us:
        raise InputError("servo_pulse_min_us", d.servo_pulse_min_us, f"< servo_pulse_max_us = {d.servo_pulse_max_us}")
    for i, z in enumerate(d.servo_zero_offsets_deg):
        if not 0.0 <= z <= d.servo_range_deg:
            raise InputError(f"servo_zero_offsets_deg[{i + 1}]", z, f"within [0, servo_range_deg = {d.servo_range_deg}]")
    _check_stiffness_bounds(d)


# Serialisation ----------------------------------------------------------------------------------
def design_to_dict(d: Design) -> dict[str, Any]:
    """Design as a JSON/TOML-ready dict whose keys are the design-file keys (SI), in :func:`design_keys` order."""
    out: dict[str, Any] = {}
    for key in design_keys():
        v = getattr(d, key)
        if isinstance(v, tuple):
            v = list(v)
        elif isinstance(v, float) and math.isinf(v):
            v = "inf"  # strict JSON and TOML both lack a portable infinity literal
        elif isinstance(v, Mapping):
            v = dict(v)
        out[key] = v
    return out


def design_to_toml(d: Design) -> str:
    """Design as TOML text with the same keys as :func:`design_to_dict` (round-trips through the reader)."""
    lines = []
    tables = []
    for k, v in design_to_dict(d).items():
        if isinstance(v, dict):
            tables.append(f"\n[{k}]")
            tables.extend(f"{json.dumps(a)} = {json.dumps(b)}" for a, b in v.items())
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines + tables) + "\n"


def design_from_dict(data: Mapping[str, Any], source: str | None = None) -> Design:
    """Build a design from a mapping of design-file keys.

    A key ``preset`` (e.g. ``"larmbot"``) takes every key not given from that preset; without it,
    every key except ``sources`` is required. Unknown keys are refused.

    Raises
    ------
    InputError
        Unknown key, missing key, wrong type or value, impossible geometry.
    """
    if not isinstance(data, Mapping):
        raise InputError("design", type(data).__name__, "a table/object of design keys", source)
    data = dict(data)
    base: dict[str, Any] = {}
    if "preset" in data:
        preset = data.pop("preset")
        if not isinstance(preset, str) or preset not in PRESETS:
            raise InputError("preset", preset, f"one of {sorted(PRESETS)}", source)
        base = design_to_dict(PRESETS[preset])
        base["sources"] = {}
    unknown = sorted(set(data) - set(_FIELD_NAMES))
    if unknown:
        raise InputError(unknown[0], data[unknown[0]], f"a known design key: {', '.join(_FIELD_NAMES)}, preset", source)
    merged = {**base, **data}
    missing = [k for k in _FIELD_NAMES if k not in merged and k not in _OPTIONAL]
    if missing:
        raise InputError(missing[0], None, "a value (the key is missing; or give preset = \"larmbot\")", source)
    kwargs: dict[str, Any] = {}
    for k in _FIELD_NAMES:
        if k not in merged:
            continue
        v = merged[k]
        if k in _VECTOR_KEYS:
            if not isinstance(v, (list, tuple)):
                raise InputError(k, v, "a list of numbers", source)
            for x in v:
                _finite(k, x)
            if k == "servo_directions":
                if any(float(x) not in (1.0, -1.0) for x in v):
                    raise InputError(k, list(v), "each +1 or -1", source)
                v = tuple(int(x) for x in v)
            else:
                v = tuple(float(x) for x in v)
        elif k in ("name", "backbone_model"):
            if not isinstance(v, str):
                raise InputError(k, v, "a string", source)
        elif k == "vertebra_count":
            if (isinstance(v, bool) or not isinstance(v, (int, float)) or not -1e9 < v < 1e9
                    or not math.isfinite(float(v)) or float(v) != int(v)):  # fmt: skip
                raise InputError(k, _short_number(v), f"an integer in [1, {VERTEBRA_COUNT_MAX}]", source)
            v = int(v)
        elif k in ("tendon_stiffness_N_per_m", "servo_stiffness_Nm_per_rad"):
            if isinstance(v, str) and v.strip().lower() in ("inf", "infinity", "rigid"):
                v = math.inf
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(k, v, "a number > 0, or \"inf\" for rigid", source)
            v = float(v)
        elif k == "sources":
            if not isinstance(v, Mapping):
                raise InputError(k, v, "a table of key -> text", source)
            v = {str(a): str(b) for a, b in v.items()}
        else:
            v = _finite(k, v)
        kwargs[k] = v
    try:
        return Design.from_keys(**kwargs)
    except InputError as e:
        raise InputError(e.field, e.value, e.allowed, source) from None


#: Largest design file read [bytes]: a design is a few kB.
DESIGN_FILE_BYTES_MAX = 1 << 20
#: Deepest nesting accepted in a design file (a design needs 2 levels: the table and a list).
DESIGN_NESTING_MAX = 32


def _short_path(path: Any) -> str:
    s = str(path)
    return s if len(s) <= 80 else f"{s[:24]}...{s[-40:]} ({len(s)} characters)"


def _nesting_depth_exceeds(text: str, limit: int) -> bool:
    """Whether brackets/braces nest deeper than ``limit`` (strings ignored roughly: a cheap guard)."""
    depth = 0
    in_string: str | None = None
    escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == in_string:
                in_string = None
            continue
        if ch in "\"'":
            in_string = ch
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return True
        elif ch in "]}":
            depth -= 1
    return False


def _refuse_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise InputError(k, v, "each key once (this key is given twice; JSON would keep the last silently)")
        out[k] = v
    return out


class _BadNumber:
    """Placeholder of a number literal the number grammar refuses (found and named after parsing)."""

    def __init__(self, text: str, problem: str) -> None:
        self.text, self.problem = text, problem


def _json_float(text: str) -> float | _BadNumber:
    problem = number_problem(text)
    return float(text) if problem is None else _BadNumber(text, problem)


_TOML_SPECIAL = ("inf", "+inf", "-inf", "nan", "+nan", "-nan")


def _toml_float(text: str) -> float | _BadNumber:
    if text in _TOML_SPECIAL:  # TOML's own literals: the readers refuse them where a finite number is needed
        return float(text)
    problem = number_problem(text.replace("_", ""))  # TOML allows 1_000.5; the range rules still apply
    return float(text) if problem is None else _BadNumber(text, problem)


def _first_bad_number(obj: Any, where: str = "") -> tuple[str, _BadNumber] | None:
    if isinstance(obj, _BadNumber):
        return where, obj
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        found = _first_bad_number(v, f"{where}[{k}]" if isinstance(k, int) else f"{where}.{k}" if where else str(k))
        if found is not None:
            return found
    return None


def parse_json_or_toml(text: str, suffix: str, field: str, path: str, nesting_max: int = DESIGN_NESTING_MAX) -> Any:
    """Parse ``text`` as JSON or TOML for a file option, refusing duplicate JSON keys, nesting
    deeper than ``nesting_max`` and integers beyond Python's digit limit, with :class:`InputError`
    naming ``field`` (e.g. ``design``). Every float literal passes the project's number grammar
    (:func:`cauto_opt.inputs.number_problem`: bounded length, no underflow to 0, no overflow to
    infinity; TOML keeps its own ``_`` separators and ``inf``/``nan``); a refused one is named by
    its key (``bending_stiffness_Nm_per_rad``, ``variables[0].lower``)."""
    if _nesting_depth_exceeds(text, nesting_max):
        raise InputError(field, _short_path(path), f"a file nested at most {nesting_max} levels deep")
    try:
        if suffix == ".toml":
            data = tomllib.loads(text, parse_float=_toml_float)
        else:
            data = json.loads(text, object_pairs_hook=_refuse_duplicate_keys, parse_float=_json_float)
        bad = _first_bad_number(data)
        if bad is not None:
            raise InputError(bad[0], bad[1].text, bad[1].problem)
        return data
    except InputError as e:
        raise InputError(e.field, _short_number(e.value), e.allowed, _short_path(path)) from None
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise InputError(field, _short_path(path), f"a well-formed {suffix[1:].upper()} file ({e})") from None
    except RecursionError:
        raise InputError(field, _short_path(path), f"a file nested at most {nesting_max} levels deep") from None
    except ValueError as e:  # int-string digit limit, out-of-range numbers
        reason = str(e).split(":")[0]
        raise InputError(field, _short_path(path), f"a file whose numbers fit a float ({reason})") from None


def design_from_file(path: str | Path) -> Design:
    """Read a design from a ``.json`` or ``.toml`` file (keys as :func:`design_to_dict`).

    Errors name ``--design``: a missing, unreadable or over-long path, a file that is not UTF-8,
    malformed, nested too deeply, with duplicate keys or with numbers too large for a float.
    """
    p = Path(path)
    allowed_file = f"a preset name ({', '.join(sorted(PRESETS))}) or an existing .json/.toml file"
    try:
        is_file = p.is_file()
    except (OSError, ValueError) as e:  # name too long, NUL byte
        reason = getattr(e, "strerror", None) or str(e)
        raise InputError("design", _short_path(path), f"{allowed_file} ({reason})") from None
    if not is_file:
        raise InputError("design", _short_path(path), allowed_file)
    if p.suffix.lower() not in (".toml", ".json"):
        raise InputError("design", _short_path(path), "a file ending in .json or .toml")
    try:
        if p.stat().st_size > DESIGN_FILE_BYTES_MAX:
            raise InputError("design", _short_path(path), f"a design file of at most {DESIGN_FILE_BYTES_MAX} bytes")
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = getattr(e, "strerror", None) or e.__class__.__name__
        raise InputError("design", _short_path(path), f"a readable UTF-8 .json or .toml file ({reason})") from None
    data = parse_json_or_toml(text, p.suffix.lower(), "design", str(p))
    return design_from_dict(data, source=_short_path(p))


def load_design(name_or_path: str | Path | Design | None = None) -> Design:
    """Resolve a preset name, a file path or a design; ``None`` gives the ``larmbot`` preset."""
    if isinstance(name_or_path, Design):
        return name_or_path
    if name_or_path is None:
        return PRESETS["larmbot"]
    if str(name_or_path) in PRESETS:
        return PRESETS[str(name_or_path)]
    return design_from_file(name_or_path)


def _box_inertia(mass_kg: float, size_m: tuple[float, float, float]) -> tuple[float, float, float]:
    """Principal moments of inertia of a uniform box [kg m^2] about its centre."""
    a, b, c = size_m
    return (mass_kg * (b * b + c * c) / 12.0, mass_kg * (a * a + c * c) / 12.0, mass_kg * (a * a + b * b) / 12.0)


def _larmbot() -> Design:
    n_tendons = 4
    return Design.from_keys(
        name="larmbot",
        backbone_length_m=0.129,
        tendon_radius_m=0.034,
        tendon_angles_deg=tuple(90.0 * i for i in range(n_tendons)),
        tendon_length_min_m=0.1200,
        tendon_length_max_m=0.1380,
        bending_angle_max_deg=15.0,
        bending_stiffness_Nm_per_rad=2.5,
        axial_stiffness_N_per_m=5.0e4,
        torsional_stiffness_Nm_per_rad=10.0,
        tension_min_N=0.5,
        tension_max_N=50.0,
        spool_radius_m=0.010,
        servo_zero_offsets_deg=(90.0,) * n_tendons,
        servo_directions=(1,) * n_tendons,
        servo_range_deg=180.0,
        servo_max_velocity_rad_s=6.0,
        servo_max_acceleration_rad_s2=120.0,
        servo_max_jerk_rad_s3=4000.0,
        servo_pulse_min_us=500.0,
        servo_pulse_max_us=2500.0,
        servo_pulse_resolution_us=1.0,
        carried_mass_kg=0.8,
        carried_com_m=(0.0, 0.0, 0.080),
        backbone_model="constant_curvature",
        vertebra_count=8,
        vertebra_mass_kg=0.02,
        tendon_stiffness_N_per_m=2.0e4,
        servo_stiffness_Nm_per_rad=10.0,
        structural_damping_ratio=0.05,
        carried_inertia_kg_m2=_box_inertia(0.8, (0.200, 0.150, 0.160)),
        sources={
            "backbone_length_m": _INFERRED,
            "tendon_radius_m": _PAPER,
            "tendon_angles_deg": "paper Fig. 3b (two antagonistic pairs at 90 deg)",
            "tendon_length_min_m": _PAPER,
            "tendon_length_max_m": _PAPER,
            "bending_angle_max_deg": _INFERRED,
            "bending_stiffness_Nm_per_rad": _ASSUMED,
            "axial_stiffness_N_per_m": _ASSUMED,
            "torsional_stiffness_Nm_per_rad": _ASSUMED,
            "tension_min_N": _ASSUMED,
            "tension_max_N": _ASSUMED,
            "spool_radius_m": _ASSUMED,
            "servo_zero_offsets_deg": "assumed: mid-range at the neutral length",
            "servo_directions": "assumed",
            "servo_range_deg": _ASSUMED,
            "servo_max_velocity_rad_s": _ASSUMED,
            "servo_max_acceleration_rad_s2": _ASSUMED,
            "servo_max_jerk_rad_s3": _ASSUMED,
            "servo_pulse_min_us": _ASSUMED,
            "servo_pulse_max_us": _ASSUMED,
            "servo_pulse_resolution_us": "assumed (1 us PWM timer)",
            "carried_mass_kg": _ASSUMED,
            "carried_com_m": _ASSUMED,
            "backbone_model": "default: the single-arc model of the paper (Eq. 1-4)",
            "vertebra_count": "assumed (paper Fig. 2 shows the disks, gives no count), see docs/assumptions.md",
            "vertebra_mass_kg": _ASSUMED,
            "tendon_stiffness_N_per_m": _ASSUMED,
            "servo_stiffness_Nm_per_rad": _ASSUMED,
            "structural_damping_ratio": _ASSUMED,
            "carried_inertia_kg_m2": "assumed: uniform box of the carried mass, 200 x 150 x 160 mm (paper Table 1 envelope)",
        },
    )


#: Named designs. ``larmbot`` is the paper's prototype.
PRESETS: dict[str, Design] = {"larmbot": _larmbot()}
